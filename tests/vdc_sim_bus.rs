//! The VDC node on the simulated bus in virtual time against the rig's own plant
//! (rt_plant::plant_loop, the code behind `bench rig plant`): the same node as the
//! `bench ecu vdc` process, on a `SimPort` instead of SocketCAN, driven from one
//! thread with one `SimClock`. The paper's step steer: the four indicators agree
//! within 5 % with the in-process closed loop (frames handed over directly), and two
//! runs give the same bytes (virtual time is deterministic).
//!
//! The plant's records carry the inputs the vehicle got, not its sideslip, so the run
//! is replayed through the vehicle model; the replay must give the recorded yaw rate
//! exactly.

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use can_port::{CanPort, Clock, SimClock};
use integration_tests::rig::{
    assert_indicators_agree, print_indicators, rig_sim_bus, step_steer_closed_loop,
    step_steer_plant_loop,
};
use rt_plant::ecu::closed_loop::ClosedLoopOptions;
use rt_plant::ecu::wire::rig_dbc;
use rt_plant::ecu::{VdcNode, VdcParams};
use rt_plant::metrics::{self, PaperIndicators};
use rt_plant::plant_loop::{OverrunPolicy, Record};
use rt_plant::trace::{Sample, Trace};
use rt_plant::vehicle::{Input, Vehicle};
use rt_plant::{Maneuver, VehicleParams};

const PERIOD: Duration = Duration::from_millis(1);

/// One run: plant loop and VDC node on one simulated bus. Returns the plant's records
/// and the number of VDC steps that intervened.
fn run_on_sim_bus() -> (Vec<Record>, u64) {
    let dbc = rig_dbc();
    let maneuver = Maneuver::default_step_steer();
    let mut plant = step_steer_plant_loop(&dbc, PERIOD, OverrunPolicy::Warn, true);
    let bus = rig_sim_bus();
    let mut plant_port = bus.add_node("plant");
    let mut vdc_port = bus.add_node("vdc");
    let mut clock = SimClock::new(bus);
    let mut node = VdcNode::new(&dbc, "bench.dbc", VdcParams::default()).expect("rig DBC");
    let (tx, rx) = crossbeam_channel::unbounded();
    let stop = AtomicBool::new(false);
    let periods = (maneuver.duration_s / PERIOD.as_secs_f64()).round() as u64;
    let mut interventions = 0;
    for _ in 0..periods {
        plant
            .run(&mut clock, &mut plant_port, 1, Some(&tx), &stop)
            .expect("plant period");
        if let Some(out) = node.run_port(&mut vdc_port, clock.now()).expect("sim port") {
            interventions += u64::from(out.intervention);
        }
    }
    drop(tx);
    let s = node.stats();
    assert_eq!(
        s.bad_checksum + s.bad_counter + s.invalid + s.bad_length,
        0,
        "{s:?}"
    );
    assert!(s.accepted >= 1200, "{s:?}");
    assert_eq!(vdc_port.counters().queue_full, 0);
    (rx.iter().collect(), interventions)
}

fn replay(records: &[Record]) -> Trace {
    let maneuver = Maneuver::default_step_steer();
    let mut vehicle = Vehicle::new(VehicleParams::default(), maneuver.initial_speed_kmh / 3.6);
    let mut trace = Trace::with_capacity(records.len());
    for r in records {
        assert_eq!(
            vehicle.sensors().yaw_rate,
            r.sensors.yaw_rate,
            "period {}",
            r.period
        );
        let input: Input = r.input;
        let out = vehicle.step(&input, PERIOD.as_secs_f64());
        trace.samples.push(Sample { t: r.t, input, out });
    }
    trace
}

#[test]
fn vdc_on_the_sim_bus_matches_the_in_process_closed_loop_and_is_deterministic() {
    let (records, interventions) = run_on_sim_bus();
    assert!(interventions > 0, "the VDC never braked");
    let on_bus = replay(&records);
    let options = ClosedLoopOptions {
        vdc: Some(VdcParams::default()),
        abs: None,
        ..ClosedLoopOptions::default()
    };
    let direct = step_steer_closed_loop(&options);
    let a: PaperIndicators = metrics::paper_indicators(&on_bus);
    let b = metrics::paper_indicators(&direct.trace);
    print_indicators(
        "paper's step steer, VDC node on the sim bus vs in-process",
        ("sim bus", &a),
        ("in-process", &b),
    );
    assert_indicators_agree(("sim bus", &a), ("in-process", &b));

    let (again, _) = run_on_sim_bus();
    assert_eq!(records.len(), again.len());
    for (x, y) in records.iter().zip(&again) {
        assert_eq!(x.input, y.input, "period {}", x.period);
        assert_eq!(x.tx_counters, y.tx_counters, "period {}", x.period);
    }
}
