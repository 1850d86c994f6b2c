//! The ABS makes braking maneuvers meaningful: a full brake application (150 bar on
//! every wheel, 0.1 s ramp) from 100 km/h straight ahead, without and with the
//! emulated ABS. Without it the wheels lock (slip ratio near 1); with it every wheel's
//! slip stays near the calibrated band after the first cycle of control, and the car
//! stops in a shorter distance (the Magic Formula tyre gives less force sliding than
//! at its peak slip). `-- --nocapture` prints the numbers.

use integration_tests::rig::{Ecus, rig_closed_loop};
use rig::SimRun;
use rt_plant::ecu::AbsParams;
use rt_plant::trace::Trace;
use rt_plant::{Maneuver, VehicleParams};

const BRAKING: &str = r#"
name = "full braking from 100 km/h"
duration_s = 6.0
initial_speed_kmh = 100.0
[steer]
kind = "step"
start_s = 0.0
amplitude_deg = 0.0
ramp_s = 0.1
[brake]
points = [[0.5, 0.0, 0.0, 0.0, 0.0], [0.6, 15e6, 15e6, 15e6, 15e6]]
"#;

fn run(abs: Option<AbsParams>) -> SimRun {
    let m = Maneuver::from_toml_str(BRAKING, "braking.toml").expect("valid maneuver");
    let ecus = Ecus {
        abs,
        ..Ecus::default()
    };
    rig_closed_loop(&VehicleParams::default(), &m, &ecus)
}

/// (distance from the start of braking to standstill [m], largest slip ratio while
/// faster than 5 m/s after the first 0.3 s of braking).
fn stop_and_slip(r: &Trace) -> (f64, f64) {
    let start = r.samples.iter().find(|s| s.t >= 0.5).expect("samples");
    let stop = r
        .samples
        .iter()
        .find(|s| s.t > 0.5 && s.out.sensors.speed < 0.1)
        .expect("the car stops within the run");
    let slip = r
        .samples
        .iter()
        .filter(|s| s.t > 0.9 && s.out.sensors.speed > 5.0)
        .flat_map(|s| s.out.slip_ratio)
        .fold(0.0f64, |m, k| m.max(-k));
    (stop.out.x - start.out.x, slip)
}

#[test]
fn abs_keeps_the_wheels_turning_and_shortens_the_stop() {
    let off = run(None);
    let on = run(Some(AbsParams::default()));
    let (d_off, slip_off) = stop_and_slip(&off.trace());
    let (d_on, slip_on) = stop_and_slip(&on.trace());
    let active = on.abs_active_periods();
    println!("full braking from 100 km/h     no ABS     ABS");
    println!("  stopping distance [m]   {d_off:9.2} {d_on:9.2}");
    println!("  largest slip ratio      {slip_off:9.3} {slip_on:9.3}");
    println!(
        "  ABS active in {active} of {} periods",
        on.outcome.records.len()
    );
    assert!(
        slip_off > 0.9,
        "without ABS the wheels lock: slip {slip_off}"
    );
    assert!(slip_on < 0.35, "with ABS the slip stays bounded: {slip_on}");
    assert!(active > 100, "the ABS controlled");
    assert_eq!(off.abs_active_periods(), 0);
    assert!(d_on < d_off, "ABS stop {d_on:.2} m, locked {d_off:.2} m");
}
