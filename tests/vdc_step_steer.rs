//! The paper's maneuver, ISO 7401 step steer (100 deg in 0.25 s at 100 km/h), with the
//! emulated VDC off and on (in-process, every input through a rig-DBC frame): the
//! paper's four indicators side by side. The VDC must reduce the peak sideslip, and
//! the ABS stays idle (nobody brakes hard enough to lock a wheel).
//! `cargo test -p integration-tests --test vdc_step_steer -- --nocapture` prints them.

use integration_tests::rig::{print_indicators, step_steer_closed_loop};
use rt_plant::ecu::closed_loop::{ClosedLoopOptions, ClosedLoopRun};
use rt_plant::ecu::sensors::{ChannelParams, SensorParams};
use rt_plant::ecu::{AbsParams, VdcParams};
use rt_plant::metrics::{self, PaperIndicators};

fn run(vdc: Option<VdcParams>) -> ClosedLoopRun {
    run_with(vdc, SensorParams::default())
}

fn run_with(vdc: Option<VdcParams>, sensors: SensorParams) -> ClosedLoopRun {
    let options = ClosedLoopOptions {
        vdc,
        abs: Some(AbsParams::default()),
        sensors,
        ..ClosedLoopOptions::default()
    };
    step_steer_closed_loop(&options)
}

fn peak_sideslip(p: &PaperIndicators) -> f64 {
    p.max_sideslip.abs().max(p.min_sideslip.abs())
}

#[test]
fn vdc_reduces_peak_sideslip_in_the_papers_step_steer() {
    let off = run(None);
    let on = run(Some(VdcParams::default()));
    let a = metrics::paper_indicators(&off.trace);
    let b = metrics::paper_indicators(&on.trace);
    print_indicators(
        "ISO 7401 step steer, 100 deg in 0.25 s at 100 km/h",
        ("VDC off", &a),
        ("VDC on", &b),
    );
    let interventions = on.ecu.iter().filter(|s| s.vdc.intervention).count();
    let peak_bar = on
        .ecu
        .iter()
        .flat_map(|s| s.vdc.brake_pa)
        .fold(0.0f64, f64::max)
        / 1e5;
    println!(
        "  VDC intervening in {interventions} of {} cycles, peak request {peak_bar:.1} bar",
        on.ecu.len()
    );
    let final_speed = |r: &ClosedLoopRun| r.trace.samples.last().unwrap().out.sensors.speed * 3.6;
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
        !on.ecu.iter().any(|s| s.vdc.degraded),
        "no input was missing"
    );
    // Without the VDC nobody brakes: the ABS is idle, as in the paper. With it, the
    // ABS may only act on the wheel the VDC brakes (slip control of its request).
    assert!(
        !off.ecu.iter().any(|s| s.abs_active),
        "the ABS must stay idle in a step steer without braking"
    );
    let abs_cycles = on.ecu.iter().filter(|s| s.abs_active).count();
    println!("  ABS slip control in {abs_cycles} cycles (on the VDC's braked wheel)");
    assert!(
        on.ecu
            .windows(2)
            .all(|w| !w[1].abs_active || w[0].vdc.intervention || w[1].vdc.intervention),
        "the ABS acted while the VDC was not braking"
    );
    assert_eq!(on.vdc_stats.bad_checksum + on.vdc_stats.bad_counter, 0);
    assert_eq!(on.brake_request_rejected, 0);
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
    let off = metrics::paper_indicators(&run(None).trace);
    let noisy = run_with(Some(VdcParams::default()), sensors);
    let on = metrics::paper_indicators(&noisy.trace);
    println!(
        "with sensor noise: peak sideslip {:.3} deg (no VDC {:.3} deg), max yaw rate {:.3} deg/s",
        peak_sideslip(&on).to_degrees(),
        peak_sideslip(&off).to_degrees(),
        on.max_yaw_rate.to_degrees()
    );
    assert!(peak_sideslip(&on) < 0.8 * peak_sideslip(&off));
    // No false interventions on the straight before the steer.
    assert!(
        noisy
            .ecu
            .iter()
            .filter(|s| s.t < 1.0)
            .all(|s| !s.vdc.intervention),
        "the VDC braked on the straight"
    );
    // Deterministic: same seed, same run.
    let again = run_with(Some(VdcParams::default()), sensors);
    assert_eq!(noisy.trace, again.trace);
}
