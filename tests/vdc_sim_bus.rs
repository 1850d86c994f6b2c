//! The rig library's closed loop on the simulated buses, in virtual time: the plant on
//! B2, the VDC node (the same node as the `bench ecu vdc` process) on B1 and the
//! gateway between them, driven from one thread by one `SimClock`. The paper's step
//! steer: every frame the VDC gets is good, the VDC brakes, the frames on the buses and
//! the counters of the ports, the gateway and the fault engine agree with each other,
//! and two runs give the same bytes (virtual time is deterministic).

use integration_tests::rig::{Ecus, step_steer_closed_loop};
use rt_plant::ecu::VdcParams;

#[test]
fn the_closed_loop_on_the_sim_buses_is_consistent_and_deterministic() {
    let ecus = Ecus {
        vdc: Some(VdcParams::default()),
        record_buses: true,
        ..Ecus::default()
    };
    let run = step_steer_closed_loop(&ecus);
    let o = &run.outcome;
    assert!(run.complete);
    assert_eq!(o.records.len(), 5000);
    let s = o.vdc_stats.expect("a VDC");
    assert_eq!(
        s.bad_checksum + s.bad_counter + s.invalid + s.bad_length,
        0,
        "{s:?}"
    );
    // SAS_Data and YRS_Data every 10 ms, WSS_Data every 20 ms, for 5 s.
    assert_eq!(s.accepted, 500 + 500 + 250, "{s:?}");
    assert!(o.vdc_interventions() > 0, "the VDC never braked");
    assert_eq!(o.vdc_port.queue_full, 0);

    // What crossed: the gateway forwarded every frame it received (an empty script),
    // each frame of one bus appears on the other, and the engine counted them.
    let [b1, b2] = run.bus_frames.as_ref().expect("recorded");
    let g = &o.gateway;
    assert_eq!(o.faults[1].received, g.received[1]);
    assert_eq!(o.faults[1].forwarded, g.received[1]);
    assert_eq!(o.faults[0].forwarded, g.received[0]);
    assert_eq!(g.sent[0], g.received[1]);
    assert_eq!(g.sent[1], g.received[0]);
    assert_eq!(o.faults[0].dropped + o.faults[1].dropped, 0);
    // B1 carries the VDC's frames and the sensor frames the gateway sent; B2 the
    // plant's and the forwarded VDC frames.
    assert_eq!(b1.len() as u64, o.vdc_port.sent + g.sent[0]);
    assert_eq!(b2.len() as u64, o.plant_port.sent + g.sent[1]);
    let sensor_ids = [0x0C2, 0x130, 0x1A0];
    let on_b2: Vec<_> = b2
        .iter()
        .filter(|(_, f)| sensor_ids.contains(&f.raw_id()))
        .map(|(_, f)| *f)
        .collect();
    let on_b1: Vec<_> = b1
        .iter()
        .filter(|(_, f)| sensor_ids.contains(&f.raw_id()))
        .map(|(_, f)| *f)
        .collect();
    assert_eq!(
        on_b1[..],
        on_b2[..on_b1.len()],
        "forwarded in order, untouched"
    );

    // Byte for byte: the records as trace.csv (NaN before the first brake request
    // would not compare equal as a number).
    let again = step_steer_closed_loop(&ecus);
    let csv = |r: &rig::SimRun| rig::files::trace_csv(r.plant.io(), &r.outcome.records);
    assert!(csv(&run) == csv(&again), "two runs gave different traces");
    assert!(o.vdc_steps == again.outcome.vdc_steps);
    assert!(run.bus_frames == again.bus_frames);
}
