//! ISO 3888-2 double lane change (the built-in maneuver: the path-following driver,
//! throttle released at the first gate) with the emulated VDC off and on, in-process on
//! the rig DBC. At the standard's 80 km/h the car alone spins on the way back (this
//! car's grip is short of what the lanes ask at that speed); the VDC keeps it from
//! spinning. At 67 km/h the car alone slides out of a lane by 0.2 m, and with the VDC
//! it stays inside every lane. The runs are the rig library's closed loop (plant,
//! gateway and VDC on the simulated buses).
//! `cargo test -p integration-tests --test vdc_lane_change -- --nocapture` prints the
//! numbers.

use integration_tests::rig::{Ecus, print_indicators, rig_closed_loop};
use rig::SimRun;
use rt_plant::Maneuver;
use rt_plant::ecu::{AbsParams, VdcParams};
use rt_plant::maneuver::SteerSpec;
use rt_plant::metrics::{self, GateResult, PaperIndicators};
use rt_plant::params::VehicleParams;

fn lane_change_at(speed_kmh: f64) -> Maneuver {
    let mut m = Maneuver::built_in("iso3888_2_lane_change").expect("built-in lane change");
    m.initial_speed_kmh = speed_kmh;
    m.speed.as_mut().expect("a speed hold").target_kmh = speed_kmh;
    m
}

fn run(maneuver: &Maneuver, vdc: Option<VdcParams>) -> SimRun {
    let ecus = Ecus {
        vdc,
        abs: Some(AbsParams::default()),
        ..Ecus::default()
    };
    rig_closed_loop(&VehicleParams::default(), maneuver, &ecus)
}

fn gates(maneuver: &Maneuver, run: &SimRun) -> Option<GateResult> {
    let SteerSpec::Path { gates, .. } = &maneuver.steer else {
        panic!("the lane change is a path")
    };
    metrics::gates(&run.trace(), gates)
}

fn peak_sideslip_deg(p: &PaperIndicators) -> f64 {
    p.max_sideslip.abs().max(p.min_sideslip.abs()).to_degrees()
}

fn compare(speed_kmh: f64) -> [(PaperIndicators, Option<GateResult>); 2] {
    let m = lane_change_at(speed_kmh);
    let off = run(&m, None);
    let on = run(&m, Some(VdcParams::default()));
    let (a, b) = (off.indicators(), on.indicators());
    print_indicators(
        &format!("ISO 3888-2 double lane change entered at {speed_kmh} km/h"),
        ("VDC off", &a),
        ("VDC on", &b),
    );
    let (ga, gb) = (gates(&m, &off), gates(&m, &on));
    let show = |g: &Option<GateResult>| {
        g.as_ref()
            .map_or("did not reach the last gate".to_string(), |g| {
                format!(
                    "{} (worst margin {:+.3} m)",
                    if g.passed { "passed" } else { "hit a cone" },
                    g.worst_margin
                )
            })
    };
    println!("  gates: VDC off {}, VDC on {}", show(&ga), show(&gb));
    [(a, ga), (b, gb)]
}

#[test]
fn at_80_kmh_the_vdc_keeps_the_car_from_spinning() {
    let [(off, _), (on, _)] = compare(80.0);
    assert!(
        peak_sideslip_deg(&off) > 20.0,
        "the car alone no longer spins at 80 km/h: peak sideslip {:.1} deg",
        peak_sideslip_deg(&off)
    );
    assert!(
        peak_sideslip_deg(&on) < 10.0,
        "with the VDC the peak sideslip is {:.1} deg",
        peak_sideslip_deg(&on)
    );
    assert!(
        on.max_yaw_rate < 0.5 * off.max_yaw_rate,
        "VDC on: max yaw rate {:.1} deg/s, off {:.1} deg/s",
        on.max_yaw_rate.to_degrees(),
        off.max_yaw_rate.to_degrees()
    );
}

#[test]
fn at_67_kmh_only_the_car_with_the_vdc_stays_inside_the_lanes() {
    let [(off, off_gates), (on, on_gates)] = compare(67.0);
    let off_gates = off_gates.expect("the car alone reaches the last gate at 67 km/h");
    let on_gates = on_gates.expect("the car with the VDC reaches the last gate");
    assert!(
        !off_gates.passed,
        "the car alone now passes at 67 km/h (worst margin {} m)",
        off_gates.worst_margin
    );
    assert!(
        on_gates.passed,
        "with the VDC a cone is hit (worst margin {} m)",
        on_gates.worst_margin
    );
    assert!(peak_sideslip_deg(&on) < peak_sideslip_deg(&off));
}
