//! The plant loop on the simulated bus in virtual time: the open-loop ISO 7401 step
//! steer, with a second node on the bus recording every frame.
//!
//! Checked independently of the loop's own bookkeeping: the recorded frames are
//! decoded with the DBC codec and compared with a plain open-loop simulation of the
//! same maneuver (`rt_plant::sim::simulate`), cycle times are measured from the
//! frames' bus timestamps, counters are read from the payload bits, and checksums are
//! recomputed with a bit-by-bit CRC written here. Plus: brake requests from another
//! node reach the model (bad ones do not), two runs give identical frame logs, and the
//! steady-state loop does not allocate.

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use can_port::{CanFrame, CanPort, NodeOptions, SimClock, SimPort};
use dbc::codec::DatabaseCodec;
use integration_tests::rig::{
    bench_dbc_from_disk as rig_dbc, crc8_j1850_bitwise, rig_sim_bus, step_steer_plant_loop,
};
use rt_plant::Maneuver;
use rt_plant::params::VehicleParams;
use rt_plant::plant_loop::{OverrunPolicy, PlantLoop, Record, RunSummary};
use rt_plant::vehicle::Integrator;
use test_support::counting_alloc::{CountingAllocator, allocations_during};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

// ---- The rig. ----

const PERIOD: Duration = Duration::from_millis(1);

struct Rig {
    plant_loop: PlantLoop,
    clock: SimClock,
    plant: SimPort,
    recorder: SimPort,
    other: SimPort,
}

fn rig(brakes_from_can: bool) -> Rig {
    let plant_loop =
        step_steer_plant_loop(&rig_dbc(), PERIOD, OverrunPolicy::Skip, brakes_from_can);
    let bus = rig_sim_bus();
    let plant = bus.add_node("plant");
    let recorder = bus.add_node_with(
        "recorder",
        NodeOptions {
            rx_queue_len: Some(200_000),
            ..NodeOptions::default()
        },
    );
    let other = bus.add_node("vdc");
    Rig {
        plant_loop,
        clock: SimClock::new(bus),
        plant,
        recorder,
        other,
    }
}

fn drain(port: &mut SimPort) -> Vec<(Duration, CanFrame)> {
    let mut out = Vec::new();
    while let Some(rx) = port.try_recv().unwrap() {
        if let Some(frame) = rx.frame() {
            out.push((rx.timestamp(), *frame));
        }
    }
    out
}

/// Runs the step steer open loop for `periods`; returns the frames the recorder saw,
/// the loop's records and its summary.
fn open_loop_run(periods: u64) -> (Vec<(Duration, CanFrame)>, Vec<Record>, RunSummary) {
    let mut r = rig(false);
    let (tx, rx) = crossbeam_channel::bounded(periods as usize + 8);
    let stop = AtomicBool::new(false);
    let n = r
        .plant_loop
        .run(&mut r.clock, &mut r.plant, periods, Some(&tx), &stop)
        .expect("the loop runs");
    assert_eq!(n, periods);
    // Let the last period's frames finish on the wire.
    use can_port::Clock as _;
    let end = r.clock.now() + Duration::from_millis(5);
    r.clock.sleep_until(end);
    drop(tx);
    let records: Vec<Record> = rx.iter().collect();
    let summary = r.plant_loop.summary(Some(r.plant.counters()));
    (drain(&mut r.recorder), records, summary)
}

/// The longest classic 8-byte frame with standard id on the wire at 500 kbit/s, worst
/// case stuffing (135 bits) plus intermission (3): what one arbitration loss can cost.
const MAX_FRAME_TIME: Duration = Duration::from_micros(138 * 2);

#[test]
fn step_steer_frames_carry_the_models_values_on_the_dbc_cycles() {
    let periods = 3000; // 3 s: the step starts at 1.0 s and is complete at 1.25 s.
    let (frames, records, summary) = open_loop_run(periods);
    let dbc = rig_dbc();
    let codec = DatabaseCodec::new(&dbc);
    let params = VehicleParams::default();
    let reference = rt_plant::sim::simulate(
        &params,
        &Maneuver::default_step_steer(),
        Integrator::default(),
    );
    let radius = params.geometry.wheel_radius_m;
    assert_eq!(records.len() as u64, periods);
    assert_eq!(summary.counters.records_dropped, 0);
    assert_eq!(summary.timing.overruns, 0);
    assert_eq!(
        summary.timing.wakeup_latency.max_us, 0.0,
        "virtual time has no latency"
    );

    // (id, cycle, bit in the tx mask, expected count)
    let messages = [(0xC2u32, 10u64, 0usize), (0x130, 10, 1), (0x1A0, 20, 2)];
    let mut total = 0;
    for &(id, cycle_ms, bit) in &messages {
        let of_id: Vec<&(Duration, CanFrame)> =
            frames.iter().filter(|(_, f)| f.raw_id() == id).collect();
        let sent_in: Vec<&Record> = records
            .iter()
            .filter(|r| r.tx_mask & (1 << bit) != 0)
            .collect();
        assert_eq!(
            of_id.len() as u64,
            periods / cycle_ms,
            "0x{id:X}: frames on the bus"
        );
        assert_eq!(of_id.len(), sent_in.len(), "0x{id:X}: frames vs records");
        total += of_id.len();
        let m = codec.frame_message(id, false).expect("in the DBC");

        // Cycle times: exact on average, each interval within one frame time of the
        // cycle (an arbitration loss against a frame queued in the same period).
        let cycle = Duration::from_millis(cycle_ms);
        for w in of_id.windows(2) {
            let interval = w[1].0 - w[0].0;
            let off = interval.abs_diff(cycle);
            assert!(off <= MAX_FRAME_TIME, "0x{id:X}: interval {interval:?}");
        }
        let span = of_id.last().unwrap().0 - of_id[0].0;
        let mean = span / (of_id.len() as u32 - 1);
        assert!(
            mean.abs_diff(cycle) < Duration::from_micros(1),
            "0x{id:X}: mean interval {mean:?}"
        );

        for (n, ((ts, frame), rec)) in of_id.iter().zip(&sent_in).enumerate() {
            let k = rec.period as usize;
            // The frame left in the period it was built in, within the bus time of
            // at most two frames (its own and one that won arbitration).
            let after = ts.saturating_sub(rec.deadline);
            assert!(
                *ts > rec.deadline && after <= 2 * MAX_FRAME_TIME,
                "0x{id:X} #{n}: on the bus at {ts:?}, period {k} began {:?}",
                rec.deadline
            );
            assert_eq!(frame.len(), 8);
            let data = frame.data();
            let value = |name: &str| {
                let i = m.signal_index(name).expect(name);
                m.decode_signal(data, i).expect(name).1
            };
            // The model's values at the send time, from an independent simulation.
            let sample = &reference.samples[k];
            let s = &sample.out.sensors;
            let close = |name: &str, want: f64, step: f64| {
                let got = value(name);
                assert!(
                    (got - want).abs() <= step / 2.0 + 1e-9,
                    "0x{id:X} period {k}: {name} = {got}, model {want} (step {step})"
                );
            };
            let counter_name = match id {
                0xC2 => {
                    close(
                        "SteeringWheelAngle",
                        sample.input.steer_sw.to_degrees(),
                        0.1,
                    );
                    assert_eq!(value("SAS_Status"), 0.0);
                    "SAS_AliveCounter"
                }
                0x130 => {
                    close("YawRate", s.yaw_rate.to_degrees(), 0.01);
                    close("LateralAcceleration", s.lateral_acceleration, 0.001);
                    close(
                        "LongitudinalAcceleration",
                        s.longitudinal_acceleration,
                        0.001,
                    );
                    assert_eq!(value("YRS_Status"), 0.0);
                    "YRS_AliveCounter"
                }
                _ => {
                    for (w, name) in [
                        "WheelSpeedFL",
                        "WheelSpeedFR",
                        "WheelSpeedRL",
                        "WheelSpeedRR",
                    ]
                    .into_iter()
                    .enumerate()
                    {
                        close(name, s.wheel_speed[w] * radius * 3.6, 0.03125);
                    }
                    assert_eq!(value("WSS_Status"), 0.0);
                    "WSS_AliveCounter"
                }
            };
            // Counters count 0..=14 and wrap (15 is reserved on this network).
            assert_eq!(value(counter_name), (n % 15) as f64, "0x{id:X} #{n}");
            assert_eq!(rec.tx_counters[bit] as usize, n % 15);
            // Checksums: CRC8 J1850 over the E2EDataID (low byte first) and bytes 0..6.
            if id != 0x1A0 {
                let data_id = (id as u16).to_le_bytes();
                let mut covered = data_id.to_vec();
                covered.extend_from_slice(&data[..7]);
                assert_eq!(data[7], crc8_j1850_bitwise(&covered), "0x{id:X} #{n}");
            }
        }
    }
    assert_eq!(
        total,
        frames.len(),
        "only the three sensor messages were sent"
    );
    // The step is in there: 100 deg at the wheel from 1.25 s on, yaw rate built up.
    let sas = codec.frame_message(0xC2, false).unwrap();
    let last_sas = frames
        .iter()
        .rev()
        .find(|(_, f)| f.raw_id() == 0xC2)
        .unwrap();
    let angle = sas
        .decode_signal(
            last_sas.1.data(),
            sas.signal_index("SteeringWheelAngle").unwrap(),
        )
        .unwrap()
        .1;
    assert!(
        (angle - 100.0).abs() < 0.051,
        "final steering angle {angle}"
    );
    assert!(records.last().unwrap().sensors.yaw_rate > 0.1);
}

#[test]
fn two_runs_give_identical_frame_logs() {
    let (a, ra, _) = open_loop_run(400);
    let (b, rb, _) = open_loop_run(400);
    assert!(!a.is_empty());
    assert_eq!(a, b);
    // Records hold NaN (recorded signals before their first frame): compare them
    // through their exact text form.
    assert_eq!(format!("{ra:?}"), format!("{rb:?}"));
}

/// A VDC_BrakeRequest from the "VDC" node: `bar` on every wheel.
fn brake_request(bar: f64, counter: u8, corrupt: bool) -> CanFrame {
    let dbc = rig_dbc();
    let codec = DatabaseCodec::new(&dbc);
    let m = codec.by_name("VDC_BrakeRequest").unwrap();
    let mut values: Vec<(usize, f64)> = [
        "BrakePressureReqFL",
        "BrakePressureReqFR",
        "BrakePressureReqRL",
        "BrakePressureReqRR",
    ]
    .iter()
    .map(|n| (m.signal_index(n).unwrap(), bar))
    .collect();
    values.push((
        m.signal_index("VDC_BrkAliveCounter").unwrap(),
        f64::from(counter),
    ));
    values.push((m.signal_index("VDC_BrakeReqActive").unwrap(), 1.0));
    let mut payload = m.encode(&values).unwrap();
    let mut covered = 544u16.to_le_bytes().to_vec();
    covered.extend_from_slice(&payload[..7]);
    payload.as_mut_slice()[7] = crc8_j1850_bitwise(&covered) ^ u8::from(corrupt);
    CanFrame::classic(CanFrame::make_id(0x220, false).unwrap(), &payload).unwrap()
}

#[test]
fn brake_requests_over_the_bus_reach_the_model_and_bad_ones_do_not() {
    let mut r = rig(true);
    let (tx, rx) = crossbeam_channel::bounded(1000);
    let stop = AtomicBool::new(false);
    // 10 ms chunks; the VDC sends one request per chunk: 20 bar, then a corrupted
    // 80 bar, then 30 bar with a repeated counter, then 40 bar.
    let plan = [
        (20.0, 0, false),
        (80.0, 1, true),
        (30.0, 0, false),
        (40.0, 1, false),
    ];
    for &(bar, counter, corrupt) in &plan {
        r.other
            .try_send(&brake_request(bar, counter, corrupt))
            .unwrap();
        r.plant_loop
            .run(&mut r.clock, &mut r.plant, 10, Some(&tx), &stop)
            .unwrap();
    }
    drop(tx);
    let records: Vec<Record> = rx.iter().collect();
    assert_eq!(records.len(), 40);
    let brakes_are = |k: usize, pa: f64| {
        records[k]
            .input
            .brake_pa
            .iter()
            .all(|p| (p - pa).abs() < 1e-6)
    };
    // Nothing before the first frame arrives (it is on the wire in period 0).
    assert!(brakes_are(0, 0.0), "{:?}", records[0].input);
    for k in [5, 15, 25] {
        assert!(
            brakes_are(k, 20e5),
            "period {k}: the last good request holds: {:?}",
            records[k].input
        );
    }
    assert!(brakes_are(35, 40e5), "{:?}", records[35].input);
    let summary = r.plant_loop.summary(None);
    let brakes = &summary.rx[0];
    assert_eq!(brakes.name, "VDC_BrakeRequest");
    assert_eq!(
        (
            brakes.stats.frames,
            brakes.stats.accepted,
            brakes.stats.bad_checksum,
            brakes.stats.repeated
        ),
        (4, 2, 1, 1)
    );
    // The model felt it: the car slows down under 40 bar.
    let v0 = records[0].sensors.vehicle_speed;
    let v1 = records[39].sensors.vehicle_speed;
    assert!(v1 < v0 - 0.05, "speed {v0} -> {v1}");
}

#[test]
fn steady_state_periods_do_not_allocate_and_a_full_record_channel_counts_drops() {
    let mut r = rig(true);
    // A small channel nobody reads: it fills during the warm-up, then every record is
    // a counted drop (and must not allocate either).
    let (tx, _rx) = crossbeam_channel::bounded(16);
    let stop = AtomicBool::new(false);
    r.plant_loop
        .run(&mut r.clock, &mut r.plant, 100, Some(&tx), &stop)
        .unwrap();
    // Requests arrive during the measured part too.
    let mut counter = 0u8;
    let requests: Vec<CanFrame> = (0..40)
        .map(|i| {
            let f = brake_request(f64::from(i % 5), counter, i % 7 == 3);
            counter = (counter + 1) % 15;
            f
        })
        .collect();
    let mut allocations = 0;
    for request in &requests {
        r.other.try_send(request).unwrap();
        allocations += allocations_during(|| {
            r.plant_loop
                .run(&mut r.clock, &mut r.plant, 50, Some(&tx), &stop)
                .unwrap();
        });
    }
    assert_eq!(
        allocations, 0,
        "the loop allocated in steady state (2000 periods)"
    );
    let summary = r.plant_loop.summary(None);
    assert_eq!(summary.counters.records_dropped, 2100 - 16);
    assert!(summary.rx[0].stats.bad_checksum > 0);
    assert!(summary.tx[0].stats.sent >= 210);
    // The counting itself works: a Vec allocates.
    assert!(allocations_during(|| drop(std::hint::black_box(vec![1u8; 10]))) > 0);
}
