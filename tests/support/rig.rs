//! The rig as the in-process tests build it: its DBC, the checksum recomputed
//! independently, closed-loop runs of the rig library (the one loop of plant, gateway
//! and VDC on the simulated buses) with chosen ECUs, the plant loop on a simulated bus,
//! and the paper's four indicators printed and compared.

use std::time::Duration;

use can_port::{SimBus, SimConfig};
use rig::ecu::{ecu_setup, run_closed_loop};
use rig::{SimRun, Withhold, withhold_script};
use rt_plant::ecu::sensors::SensorParams;
use rt_plant::ecu::vdc::VdcOutput;
use rt_plant::ecu::wire::rig_dbc;
use rt_plant::ecu::{AbsParams, VdcParams};
use rt_plant::metrics::PaperIndicators;
use rt_plant::plant_loop::{DEFAULT_MAP_TOML, LoopConfig, OverrunPolicy, PlantLoop, map};
use rt_plant::{Maneuver, VehicleParams};

/// `deploy/rig/bench.dbc` loaded from disk (not the copy embedded in rt_plant), so a
/// test checks the file the bench ships.
pub fn bench_dbc_from_disk() -> dbc::Dbc {
    let path = crate::workspace_root().join("deploy/rig/bench.dbc");
    dbc::load(&path).expect("deploy/rig/bench.dbc loads").dbc
}

/// CRC8 SAE J1850 bit by bit (poly 0x1D, init 0xFF, xor-out 0xFF), independent of
/// can_port::e2e's table: the rig's E2E checksum recomputed by a second implementation.
pub fn crc8_j1850_bitwise(bytes: &[u8]) -> u8 {
    let mut crc = 0xFFu8;
    for &b in bytes {
        crc ^= b;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ 0x1D
            } else {
                crc << 1
            };
        }
    }
    crc ^ 0xFF
}

/// What runs around the vehicle in a closed-loop test (by default nothing: the car
/// alone).
#[derive(Debug, Clone, Default)]
pub struct Ecus {
    /// The emulated VDC on B1.
    pub vdc: Option<VdcParams>,
    /// The ABS at the hydraulic unit.
    pub abs: Option<AbsParams>,
    /// Sensor models.
    pub sensors: Option<SensorParams>,
    /// Frames the gateway keeps from the VDC (connector cuts).
    pub withhold: Vec<Withhold>,
    /// Keep every frame on the buses.
    pub record_buses: bool,
}

/// A closed-loop run of the rig library on the rig DBC with `ecus`.
pub fn rig_closed_loop(params: &VehicleParams, maneuver: &Maneuver, ecus: &Ecus) -> SimRun {
    let mut setup = ecu_setup(
        (rig_dbc(), "bench.dbc".into()),
        params.clone(),
        maneuver.clone(),
        ecus.vdc.clone(),
        ecus.abs.clone(),
        ecus.sensors,
    )
    .expect("the rig builds");
    setup.record_buses = ecus.record_buses;
    let script = withhold_script(&ecus.withhold).expect("withhold windows");
    run_closed_loop(&setup, &script).expect("the run")
}

/// [`rig_closed_loop`] of the paper's step steer on the default vehicle.
pub fn step_steer_closed_loop(ecus: &Ecus) -> SimRun {
    rig_closed_loop(
        &VehicleParams::default(),
        &Maneuver::default_step_steer(),
        ecus,
    )
}

/// The ECUs' view of one VDC cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EcuSample {
    /// Time of the VDC step [s].
    pub t: f64,
    /// The VDC's output.
    pub vdc: VdcOutput,
    /// The ABS had a wheel under slip control in a plant period since the previous
    /// VDC step.
    pub abs_active: bool,
}

/// The run's VDC steps, each with the ABS activity since the previous one.
pub fn ecu_samples(run: &SimRun) -> Vec<EcuSample> {
    let records = &run.outcome.records;
    let mut k = 0;
    run.outcome
        .vdc_steps
        .iter()
        .map(|s| {
            let t = s.t.as_secs_f64();
            let mut abs_active = false;
            while k < records.len() && records[k].t <= t + 1e-9 {
                abs_active |= records[k].abs_active;
                k += 1;
            }
            EcuSample {
                t,
                vdc: s.out,
                abs_active,
            }
        })
        .collect()
}

/// A simulated classic CAN bus at the rig's 500 kbit/s.
pub fn rig_sim_bus() -> SimBus {
    SimBus::new(SimConfig::classic(500_000).unwrap())
}

/// The rig's plant loop (`bench rig plant`: the default signal map over `dbc`, the
/// default vehicle) running the paper's step steer at `period`.
pub fn step_steer_plant_loop(
    dbc: &dbc::Dbc,
    period: Duration,
    overrun: OverrunPolicy,
    brakes_from_can: bool,
) -> PlantLoop {
    let io = map::compile(DEFAULT_MAP_TOML, "plant-map.toml", dbc, period).expect("map");
    let config = LoopConfig {
        period,
        overrun,
        brakes_from_can,
    };
    PlantLoop::new(
        config,
        io,
        VehicleParams::default(),
        &Maneuver::default_step_steer(),
    )
}

/// Prints the paper's four indicators of two runs side by side under `title`, the
/// columns headed `left` and `right`. Rows of the same layout can follow:
/// `println!("  {:<26}{:<8}{:9.3} {:9.3}", name, unit, a, b)`.
pub fn print_indicators(
    title: &str,
    (left, a): (&str, &PaperIndicators),
    (right, b): (&str, &PaperIndicators),
) {
    println!("{title}");
    println!("  {:<34}{left:>9} {right:>9}", "");
    type Indicator = fn(&PaperIndicators) -> f64;
    let rows: [(&str, &str, Indicator); 4] = [
        ("max yaw rate", "[deg/s]", |p| p.max_yaw_rate.to_degrees()),
        ("max sideslip", "[deg]", |p| p.max_sideslip.to_degrees()),
        ("min sideslip", "[deg]", |p| p.min_sideslip.to_degrees()),
        ("max lateral acceleration", "[m/s^2]", |p| {
            p.max_lateral_acceleration
        }),
    ];
    for (name, unit, value) in rows {
        println!("  {name:<26}{unit:<8}{:9.3} {:9.3}", value(a), value(b));
    }
}

/// Asserts that `a` (of the run called `left`) is within 5 % of `scale` of `b` (of
/// the run called `right`).
pub fn assert_within_5_percent(
    name: &str,
    (left, a): (&str, f64),
    (right, b): (&str, f64),
    scale: f64,
) {
    let rel = (a - b).abs() / scale;
    assert!(
        rel <= 0.05,
        "{name}: {left} {a:.4} vs {right} {b:.4} differ by {:.1} % of {scale:.4}",
        100.0 * rel
    );
}

/// Asserts that the paper's four indicators of run `left` agree within 5 % with those
/// of run `right`: the yaw rate and the lateral acceleration each of its own
/// magnitude in `right`, both sideslip extremes of the peak sideslip magnitude in
/// `right` (the positive lobe is a fraction of a degree, so 5 % of it alone would be
/// below the DBC's resolution).
pub fn assert_indicators_agree(
    (left, a): (&str, &PaperIndicators),
    (right, b): (&str, &PaperIndicators),
) {
    assert_within_5_percent(
        "max yaw rate",
        (left, a.max_yaw_rate),
        (right, b.max_yaw_rate),
        b.max_yaw_rate.abs(),
    );
    assert_within_5_percent(
        "max lateral acceleration",
        (left, a.max_lateral_acceleration),
        (right, b.max_lateral_acceleration),
        b.max_lateral_acceleration.abs(),
    );
    let peak = b.min_sideslip.abs().max(b.max_sideslip.abs());
    assert_within_5_percent(
        "min sideslip",
        (left, a.min_sideslip),
        (right, b.min_sideslip),
        peak,
    );
    assert_within_5_percent(
        "max sideslip",
        (left, a.max_sideslip),
        (right, b.max_sideslip),
        peak,
    );
}
