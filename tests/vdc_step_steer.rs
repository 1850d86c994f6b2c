//! The paper's maneuver, ISO 7401 step steer (100 deg in 0.25 s at 100 km/h), with the
//! emulated VDC off and on (the rig library's closed loop on the simulated buses,
//! every input through a rig-DBC frame): the paper's four indicators side by side. The VDC must reduce the peak sideslip, and
//! the ABS stays idle (nobody brakes hard enough to lock a wheel).
//! `cargo test -p integration-tests --test vdc_step_steer -- --nocapture` prints them.

use integration_tests::rig::{Ecus, ecu_samples, print_indicators, step_steer_closed_loop};
use rig::SimRun;
use rt_plant::ecu::sensors::{ChannelParams, SensorParams};
use rt_plant::ecu::{AbsParams, VdcParams};
use rt_plant::metrics::PaperIndicators;

fn run(vdc: Option<VdcParams>) -> SimRun {
    run_with(vdc, None)
}

fn run_with(vdc: Option<VdcParams>, sensors: Option<SensorParams>) -> SimRun {
    let ecus = Ecus {
        vdc,
        abs: Some(AbsParams::default()),
        sensors,
        ..Ecus::default()
    };
    step_steer_closed_loop(&ecus)
}

fn peak_sideslip(p: &PaperIndicators) -> f64 {
    p.max_sideslip.abs().max(p.min_sideslip.abs())
}

#[test]
fn vdc_reduces_peak_sideslip_in_the_papers_step_steer() {
    let off = run(None);
    let on = run(Some(VdcParams::default()));
    let a = off.indicators();
    let b = on.indicators();
    let on_ecu = ecu_samples(&on);
    print_indicators(
        "ISO 7401 step steer, 100 deg in 0.25 s at 100 km/h",
        ("VDC off", &a),
        ("VDC on", &b),
    );
    let interventions = on_ecu.iter().filter(|s| s.vdc.intervention).count();
    let peak_bar = on_ecu
        .iter()
        .flat_map(|s| s.vdc.brake_pa)
        .fold(0.0f64, f64::max)
        / 1e5;
    println!(
        "  VDC intervening in {interventions} of {} cycles, peak request {peak_bar:.1} bar",
        on_ecu.len()
    );
    let final_speed = |r: &SimRun| r.outcome.records.last().unwrap().out.sensors.speed * 3.6;
    println!(
        "  final speed               [km/h]  {:9.2} {:9.2}",
        final_speed(&off),
        final_speed(&on)
    );
    assert!(
        peak_sideslip(&b) < 0.8 * peak_sideslip(&a),
        "VDC must cut the peak sideslip by at least 20 %: off {:.2} deg, on {:.2} deg",
        peak_sideslip(&a).to_degrees(),
        peak_sideslip(&b).to_degrees()
    );
    assert!(interventions > 0, "the VDC never braked");
    assert!(
        !on_ecu.iter().any(|s| s.vdc.degraded),
        "no input was missing"
    );
    // Without the VDC nobody brakes: the ABS is idle, as in the paper. With it, the
    // ABS may only act on the wheel the VDC brakes (slip control of its request).
    assert_eq!(
        off.abs_active_periods(),
        0,
        "the ABS must stay idle in a step steer without braking"
    );
    let abs_cycles = on_ecu.iter().filter(|s| s.abs_active).count();
    println!("  ABS slip control in {abs_cycles} VDC cycles (on the VDC's braked wheel)");
    assert!(
        on_ecu
            .windows(2)
            .all(|w| !w[1].abs_active || w[0].vdc.intervention || w[1].vdc.intervention),
        "the ABS acted while the VDC was not braking"
    );
    let stats = on.outcome.vdc_stats.expect("a VDC");
    assert_eq!(stats.bad_checksum + stats.bad_counter, 0);
    // The hydraulic unit accepted every brake request.
    let summary = on.plant.summary(None);
    let brakes = summary
        .rx
        .iter()
        .find(|m| m.name == "VDC_BrakeRequest")
        .expect("the plant receives the brake requests");
    assert!(brakes.stats.accepted > 400, "{:?}", brakes.stats);
    assert_eq!(
        brakes.stats.accepted, brakes.stats.frames,
        "{:?}",
        brakes.stats
    );
}

#[test]
fn vdc_copes_with_sensor_noise_offset_and_delay() {
    // Sensor imperfections of a plausible MEMS cluster and steering sensor: yaw-rate
    // noise 0.3 deg/s with a 0.5 deg/s offset, lateral acceleration noise 0.1 m/s^2,
    // steering noise 0.2 deg, one sample (10 ms) of yaw-rate delay, wheel-speed noise.
    let ch = |offset: f64, noise_std: f64, delay_s: f64| ChannelParams {
        offset,
        noise_std,
        delay_s,
    };
    let sensors = SensorParams {
        seed: 42,
        steer_sw: ch(0.0, 0.2f64.to_radians(), 0.0),
        yaw_rate: ch(0.5f64.to_radians(), 0.3f64.to_radians(), 0.01),
        lateral_acceleration: ch(0.0, 0.1, 0.0),
        longitudinal_acceleration: ch(0.0, 0.1, 0.0),
        wheel_speed: ch(0.0, 0.05, 0.0),
    };
    let off = run(None).indicators();
    let noisy = run_with(Some(VdcParams::default()), Some(sensors));
    let on = noisy.indicators();
    println!(
        "with sensor noise: peak sideslip {:.3} deg (no VDC {:.3} deg), max yaw rate {:.3} deg/s",
        peak_sideslip(&on).to_degrees(),
        peak_sideslip(&off).to_degrees(),
        on.max_yaw_rate.to_degrees()
    );
    assert!(peak_sideslip(&on) < 0.8 * peak_sideslip(&off));
    // No false interventions on the straight before the steer.
    assert!(
        ecu_samples(&noisy)
            .iter()
            .filter(|s| s.t < 1.0)
            .all(|s| !s.vdc.intervention),
        "the VDC braked on the straight"
    );
    // Deterministic: same seed, same run.
    let again = run_with(Some(VdcParams::default()), Some(sensors));
    assert_eq!(noisy.trace(), again.trace());
}
