//! FMVSS 126 sine with dwell at 80 km/h on the default vehicle, without and with the
//! emulated VDC (the rig library's closed loop: plant, gateway and VDC on the simulated
//! buses, every VDC input through a rig-DBC frame, 10 ms cycle). The standard's amplitude series:
//! 1.5 A in steps of 0.5 A up to 6.5 A (or 270 deg), A = the 0.3 g angle of the slowly
//! increasing steer. Prints the table; `cargo test -p integration-tests --test
//! vdc_fmvss126 -- --nocapture` shows it.

use integration_tests::rig::{Ecus, rig_closed_loop};
use rt_plant::VehicleParams;
use rt_plant::ecu::fmvss::{self, SwdResult};
use rt_plant::ecu::{AbsParams, VdcParams};

fn run(params: &VehicleParams, a: f64, factor: f64, vdc: Option<VdcParams>) -> SwdResult {
    let m = fmvss::sine_with_dwell(factor * a.to_degrees());
    let ecus = Ecus {
        vdc,
        abs: Some(AbsParams::default()),
        ..Ecus::default()
    };
    let r = rig_closed_loop(params, &m, &ecus);
    fmvss::evaluate(&r.trace(), &m, a).expect("a sine-with-dwell trace")
}

fn row(tag: &str, r: &SwdResult) -> String {
    format!(
        "{tag:<7} {:5.2} A {:7.1} deg  peak {:7.2} deg/s  r(1.00) {:6.1} %  r(1.75) {:6.1} %  y(1.07) {:5.2} m  {}",
        r.factor,
        r.amplitude_deg,
        r.first_peak_deg_s,
        100.0 * r.ratio_1_00,
        100.0 * r.ratio_1_75,
        r.displacement_m,
        if r.pass() { "pass" } else { "FAIL" }
    )
}

#[test]
fn vdc_makes_the_default_vehicle_pass_fmvss126_at_every_amplitude() {
    let params = VehicleParams::default();
    let a = fmvss::reference_angle(&params).expect("the slowly increasing steer reaches 0.3 g");
    println!(
        "reference angle A = {:.2} deg (0.3 g in the slowly increasing steer)",
        a.to_degrees()
    );
    let mut failed_without = Vec::new();
    let mut failed_with = Vec::new();
    for factor in fmvss::amplitude_series(a) {
        let off = run(&params, a, factor, None);
        let on = run(&params, a, factor, Some(VdcParams::default()));
        println!("{}", row("no VDC", &off));
        println!("{}", row("VDC", &on));
        if !off.pass() {
            failed_without.push(factor);
        }
        if !on.pass() {
            failed_with.push(factor);
        }
    }
    assert!(
        !failed_without.is_empty(),
        "the default vehicle passes without VDC at every amplitude: nothing for the VDC to show"
    );
    assert!(
        failed_with.is_empty(),
        "with the VDC it fails at {failed_with:?} A"
    );
}
