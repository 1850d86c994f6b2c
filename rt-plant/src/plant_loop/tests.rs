//! Unit tests of the mapping and the actuator side; the loop itself is tested end to
//! end in tests/plant_loop_sim.rs (simulated bus) and tests/vcan_plant.rs (vcan).

use std::time::Duration;

use can_port::CanFrame;
use can_port::e2e::{ChecksumKind, Crc8, e2e_checksum};

use super::map::{DEFAULT_MAP_TOML, MapError, compile};
use super::*;

const BENCH_DBC: &str = include_str!("../../../deploy/rig/bench.dbc");

fn rig_dbc() -> dbc::Dbc {
    dbc::parse(BENCH_DBC, "bench.dbc")
        .expect("the rig DBC parses")
        .dbc
}

fn default_io() -> PlantIo {
    compile(
        DEFAULT_MAP_TOML,
        "plant-map.toml",
        &rig_dbc(),
        Duration::from_millis(1),
    )
    .expect("the default map compiles")
}

fn invalid(text: &str, period: Duration) -> (usize, usize, String) {
    match compile(text, "m.toml", &rig_dbc(), period) {
        Err(MapError::Invalid {
            file,
            line,
            column,
            message,
        }) => {
            assert_eq!(file, "m.toml");
            (line, column, message)
        }
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("mapping accepted:\n{text}"),
    }
}

#[test]
fn default_map_schedules_each_message_on_its_dbc_cycle_spread_over_periods() {
    let io = default_io();
    let schedule: Vec<(String, u32, u64)> = io
        .tx_schedule()
        .map(|(n, c, p)| (n.to_string(), c, p))
        .collect();
    assert_eq!(
        schedule,
        [
            ("SAS_Data".to_string(), 10, 0),
            ("YRS_Data".to_string(), 10, 1),
            ("WSS_Data".to_string(), 20, 0),
        ]
    );
    assert_eq!(
        io.recorded_names(),
        ["VDC_Status.VDC_Active", "VDC_Status.VDC_Degraded"]
    );
    // At 2 ms the same cycles still fit; at 3 ms they do not.
    let two = compile(DEFAULT_MAP_TOML, "m", &rig_dbc(), Duration::from_millis(2)).unwrap();
    assert_eq!(two.tx_schedule().nth(1).unwrap().2, 1);
    let (line, _, msg) = invalid(DEFAULT_MAP_TOML, Duration::from_millis(3));
    assert!(msg.contains("10 ms cycle of SAS_Data"), "{msg}");
    assert_eq!(
        DEFAULT_MAP_TOML.lines().nth(line - 1).unwrap(),
        "message = \"SAS_Data\""
    );
}

#[test]
fn errors_name_line_column_and_the_unknown_name() {
    let ms = Duration::from_millis(1);
    let text = "[[send]]\nmessage = \"SAS_Dat\"\nsignals = []\n";
    let (line, column, msg) = invalid(text, ms);
    assert_eq!((line, column), (2, 11));
    assert!(msg.contains("unknown message `SAS_Dat`"), "{msg}");

    let text = "[[send]]\nmessage = \"SAS_Data\"\nsignals = [\n  { signal = \"SteerAngle\", quantity = \"steering_wheel_angle\", unit = \"deg\" },\n]\n";
    let (line, column, msg) = invalid(text, ms);
    assert_eq!((line, column), (4, 14));
    assert!(
        msg.contains("unknown signal `SAS_Data.SteerAngle`"),
        "{msg}"
    );

    let text = "[[send]]\nmessage = \"SAS_Data\"\nsignals = [\n  { signal = \"SteeringWheelAngle\", quantity = \"steering_wheel_angle\", unit = \"rad\" },\n]\n";
    let (line, _, msg) = invalid(text, ms);
    assert_eq!(line, 4);
    assert!(msg.contains("not the DBC's unit"), "{msg}");

    let text = "[[send]]\nmessage = \"SAS_Data\"\nsignals = [\n  { signal = \"SteeringWheelAngle\", quantity = \"yaw_rate\", unit = \"deg\" },\n]\n";
    assert!(invalid(text, ms).2.contains("does not measure"));

    let text = "[[receive]]\nmessage = \"VDC_BrakeRequest\"\nchecksum = { signal = \"BrakePressureReqFL\", kind = \"crc8_j1850\" }\nsignals = []\n";
    let (line, _, msg) = invalid(text, ms);
    assert_eq!(line, 3);
    assert!(msg.contains("one whole unsigned byte"), "{msg}");

    let text = "[[receive]]\nmessage = \"VDC_BrakeRequest\"\nchecksum = { signal = \"VDC_BrkChecksum\", kind = \"crc16\" }\nsignals = []\n";
    assert!(
        invalid(text, ms)
            .2
            .contains("unknown checksum kind `crc16`")
    );

    let text = "[[send]]\nmessage = \"SAS_Data\"\nsignal = []\n";
    let (line, _, msg) = invalid(text, ms);
    assert!(line >= 1 && msg.contains("signal"), "{msg}");
}

/// A VDC_BrakeRequest payload built by hand (Motorola 12-bit pressures at 0.1 bar),
/// with counter and checksum.
fn brake_request(bar: [f64; 4], counter: u8) -> CanFrame {
    let raw: Vec<u16> = bar.iter().map(|b| (b * 10.0).round() as u16).collect();
    let mut p = [0u8; 8];
    // FL: start 7, 12 bits: byte0 = bits 11..4, byte1 high nibble = bits 3..0.
    p[0] = (raw[0] >> 4) as u8;
    p[1] = ((raw[0] & 0xF) << 4) as u8 | (raw[1] >> 8) as u8;
    p[2] = raw[1] as u8;
    p[3] = (raw[2] >> 4) as u8;
    p[4] = ((raw[2] & 0xF) << 4) as u8 | (raw[3] >> 8) as u8;
    p[5] = raw[3] as u8;
    // Counter: start 51 (byte 6, bits 3..0), BrakeReqActive start 55 (byte 6 bit 7).
    p[6] = 0x80 | (counter & 0xF);
    let mut crc = Crc8::J1850.start();
    crc.update(&544u16.to_le_bytes());
    crc.update(&p[..7]);
    p[7] = crc.finish();
    assert_eq!(
        p[7],
        e2e_checksum(ChecksumKind::Crc8J1850, Some(544), &p, 7)
    );
    CanFrame::classic(CanFrame::make_id(0x220, false).unwrap(), &p).unwrap()
}

#[test]
fn brake_requests_beyond_the_dbc_range_are_taken_at_its_limit() {
    // The 12-bit signal carries up to 409.5 bar; the DBC's range is [0|250].
    let mut io = default_io();
    let mut act = ActuatorValues::default();
    assert_eq!(
        io.receive(&brake_request([409.5, 250.0, 300.0, 0.0], 1), &mut act),
        Some(true)
    );
    for (got, want) in act.brake_pa.iter().zip([250.0e5, 250.0e5, 250.0e5, 0.0]) {
        assert!((got - want).abs() < 1e-3, "{:?}", act.brake_pa);
    }
}

#[test]
fn brake_requests_are_checked_and_the_last_good_value_kept() {
    let mut io = default_io();
    let mut act = ActuatorValues::default();
    assert_eq!(
        io.receive(&brake_request([12.5, 0.0, 250.0, 3.1], 4), &mut act),
        Some(true)
    );
    let want = [12.5e5, 0.0, 250.0e5, 3.1e5];
    for (w, want) in want.iter().enumerate() {
        assert!(
            (act.brake_pa[w] - want).abs() < 1e-6,
            "wheel {w}: {:?}",
            act.brake_pa
        );
    }
    // Bad checksum: rejected, values kept.
    let mut bad = brake_request([99.0; 4], 5);
    bad.data_mut()[7] ^= 0x01;
    assert_eq!(io.receive(&bad, &mut act), Some(false));
    // Repeated counter: rejected.
    assert_eq!(
        io.receive(&brake_request([99.0; 4], 4), &mut act),
        Some(false)
    );
    assert!((act.brake_pa[0] - 12.5e5).abs() < 1e-6);
    // Next counter, one lost (allowed jump 2): accepted.
    assert_eq!(
        io.receive(&brake_request([1.0; 4], 6), &mut act),
        Some(true)
    );
    assert!((act.brake_pa[3] - 1.0e5).abs() < 1e-6);
    // Jump of 3: wrong sequence, rejected; the one after it is accepted again.
    assert_eq!(
        io.receive(&brake_request([2.0; 4], 9), &mut act),
        Some(false)
    );
    assert_eq!(
        io.receive(&brake_request([3.0; 4], 10), &mut act),
        Some(true)
    );
    assert!((act.brake_pa[1] - 3.0e5).abs() < 1e-6);
    // Counter 15 is never sent on this network.
    assert_eq!(
        io.receive(&brake_request([4.0; 4], 15), &mut act),
        Some(false)
    );
    // Too short: rejected.
    let short = CanFrame::classic(CanFrame::make_id(0x220, false).unwrap(), &[0; 4]).unwrap();
    assert_eq!(io.receive(&short, &mut act), Some(false));
    // Another id: not ours.
    let other = CanFrame::classic(CanFrame::make_id(0x123, false).unwrap(), &[0; 8]).unwrap();
    assert_eq!(io.receive(&other, &mut act), None);
    let stats: Vec<(String, RxStats)> = io.rx_stats().map(|(n, s)| (n.to_string(), s)).collect();
    let s = stats[0].1;
    assert_eq!(stats[0].0, "VDC_BrakeRequest");
    assert_eq!(
        (
            s.frames,
            s.accepted,
            s.bad_checksum,
            s.repeated,
            s.wrong_sequence,
            s.counter_out_of_range,
            s.short,
            s.some_lost
        ),
        (8, 3, 1, 1, 1, 1, 1, 1)
    );
}

/// A port that logs what it is given and can refuse with a full queue.
#[derive(Default)]
struct LogPort {
    sent: Vec<(Duration, CanFrame)>,
    now: Duration,
    full: bool,
    down: bool,
    counters: can_port::PortCounters,
}

impl can_port::CanPort for LogPort {
    fn try_recv(&mut self) -> Result<Option<can_port::Received>, can_port::PortError> {
        if self.down {
            return Err(can_port::PortError::InterfaceDown {
                name: "log0".into(),
            });
        }
        Ok(None)
    }
    fn try_send(&mut self, frame: &CanFrame) -> Result<(), can_port::SendError> {
        if self.full {
            self.counters.queue_full += 1;
            return Err(can_port::SendError::QueueFull);
        }
        self.counters.sent += 1;
        self.sent.push((self.now, *frame));
        Ok(())
    }
    fn name(&self) -> &str {
        "log"
    }
    fn counters(&self) -> can_port::PortCounters {
        self.counters
    }
}

/// Virtual time that stalls once: the sleep to `at` wakes at `until` instead.
struct StallClock {
    now: Duration,
    at: Duration,
    until: Duration,
}

impl can_port::Clock for StallClock {
    fn now(&self) -> Duration {
        self.now
    }
    fn sleep_until(&mut self, deadline: Duration) {
        self.now = self.now.max(if deadline == self.at {
            self.until
        } else {
            deadline
        });
    }
}

fn step_steer_loop(overrun: OverrunPolicy) -> PlantLoop {
    let config = LoopConfig {
        period: Duration::from_millis(1),
        overrun,
        brakes_from_can: true,
    };
    PlantLoop::new(
        config,
        default_io(),
        crate::VehicleParams::default(),
        &crate::Maneuver::default_step_steer(),
    )
}

fn sas_periods(port: &LogPort) -> Vec<u64> {
    port.sent
        .iter()
        .filter(|(_, f)| f.raw_id() == 0xC2)
        .map(|(t, _)| t.as_millis() as u64)
        .collect()
}

#[test]
fn a_stall_is_skipped_on_the_grid_and_a_skipped_due_frame_goes_out_once() {
    let stop = std::sync::atomic::AtomicBool::new(false);
    let mut l = step_steer_loop(OverrunPolicy::Skip);
    let mut clock = StallClock {
        now: Duration::ZERO,
        at: Duration::from_millis(51),
        until: Duration::from_micros(73_500),
    };
    let mut port = LogPort::default();
    // Feed the port the clock's time: run period by period.
    let mut ran = 0;
    while l.next_period() < 100 {
        port.now = Duration::from_millis(l.next_period());
        ran += l.run(&mut clock, &mut port, 1, None, &stop).unwrap();
    }
    let t = l.timing();
    assert_eq!((t.missed_deadlines, t.skipped_periods), (22, 22));
    assert_eq!(ran, 100 - 22);
    // SAS every 10 ms; the due points 60 and 70 fell into the stall: one frame at 73.
    assert_eq!(sas_periods(&port), [0, 10, 20, 30, 40, 50, 73, 80, 90]);
    // The model stayed on the grid: same state as a run without the stall.
    let mut plain = step_steer_loop(OverrunPolicy::Skip);
    let mut vclock = can_port::VirtualClock::new();
    plain
        .run(&mut vclock, &mut LogPort::default(), 100, None, &stop)
        .unwrap();
    assert_eq!(l.sensors(), plain.sensors());
}

#[test]
fn the_warn_policy_catches_up_and_the_stop_policy_stops() {
    let stop = std::sync::atomic::AtomicBool::new(false);
    let stall = || StallClock {
        now: Duration::ZERO,
        at: Duration::from_millis(51),
        until: Duration::from_micros(73_500),
    };
    let mut warn = step_steer_loop(OverrunPolicy::Warn);
    let mut port = LogPort::default();
    assert_eq!(
        warn.run(&mut stall(), &mut port, 100, None, &stop).unwrap(),
        100
    );
    assert_eq!(warn.timing().missed_deadlines, 22);
    assert_eq!(warn.timing().skipped_periods, 0);
    assert_eq!(
        port.sent.iter().filter(|(_, f)| f.raw_id() == 0xC2).count(),
        10
    );

    let mut halt = step_steer_loop(OverrunPolicy::Stop);
    let err = halt
        .run(&mut stall(), &mut LogPort::default(), 100, None, &stop)
        .unwrap_err();
    assert!(
        matches!(
            err,
            LoopError::MissedDeadline {
                period: 51,
                missed: 22,
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn a_full_queue_is_retried_and_the_counter_only_advances_on_success() {
    let stop = std::sync::atomic::AtomicBool::new(false);
    let mut l = step_steer_loop(OverrunPolicy::Skip);
    let mut clock = can_port::VirtualClock::new();
    let mut port = LogPort::default();
    l.run(&mut clock, &mut port, 5, None, &stop).unwrap(); // SAS #0 at 0
    port.full = true;
    l.run(&mut clock, &mut port, 20, None, &stop).unwrap(); // SAS due at 10 and 20: refused
    port.full = false;
    port.now = Duration::from_millis(25);
    l.run(&mut clock, &mut port, 1, None, &stop).unwrap(); // the one of period 20 goes out
    let sas: Vec<&CanFrame> = port
        .sent
        .iter()
        .filter(|(_, f)| f.raw_id() == 0xC2)
        .map(|(_, f)| f)
        .collect();
    assert_eq!(sas.len(), 2);
    // Counter bits 48..52: 0 then 1, though two frames were built in between.
    assert_eq!(sas[0].data()[6] & 0x0F, 0);
    assert_eq!(sas[1].data()[6] & 0x0F, 1);
    let summary = l.summary(Some(can_port::CanPort::counters(&port)));
    let s = summary.tx[0].stats;
    assert_eq!(summary.tx[0].name, "SAS_Data");
    assert_eq!((s.sent, s.replaced_unsent), (2, 1));
    assert!(s.queue_full >= 2, "{s:?}");
}

#[test]
fn an_interface_going_down_stops_the_loop_with_a_clear_error() {
    let stop = std::sync::atomic::AtomicBool::new(false);
    let mut l = step_steer_loop(OverrunPolicy::Skip);
    let mut clock = can_port::VirtualClock::new();
    let mut port = LogPort::default();
    assert_eq!(l.run(&mut clock, &mut port, 30, None, &stop).unwrap(), 30);
    port.down = true;
    let err = l.run(&mut clock, &mut port, 30, None, &stop).unwrap_err();
    assert!(
        matches!(&err, LoopError::InterfaceDown { name, period: 30, .. } if name == "log0"),
        "{err:?}"
    );
    assert!(err.to_string().contains("log0 went down"), "{err}");
    let sent = port.sent.len();
    // Stopped means stopped: the period that saw it sent nothing.
    assert_eq!(sent, 3 + 3 + 2);
    // The stop flag ends a run at a period boundary.
    port.down = false;
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    assert_eq!(l.run(&mut clock, &mut port, 30, None, &stop).unwrap(), 0);
}

/// Runs `periods` of the step steer period by period, collecting the sensor values.
fn sensor_series(
    model: Option<&crate::ecu::sensors::SensorParams>,
    periods: u64,
) -> Vec<SensorValues> {
    let stop = std::sync::atomic::AtomicBool::new(false);
    let mut l = step_steer_loop(OverrunPolicy::Skip);
    if let Some(p) = model {
        l = l.with_sensor_model(p);
    }
    let mut clock = can_port::VirtualClock::new();
    let mut port = LogPort::default();
    (0..periods)
        .map(|_| {
            l.run(&mut clock, &mut port, 1, None, &stop).unwrap();
            *l.sensors()
        })
        .collect()
}

#[test]
fn sensor_models_offset_delay_and_seeded_noise_reach_the_sensor_values() {
    use crate::ecu::sensors::{ChannelParams, SensorParams};
    let truth = sensor_series(None, 1500);
    // A perfect model is the identity.
    assert_eq!(sensor_series(Some(&SensorParams::default()), 1500), truth);

    let params = SensorParams {
        seed: 7,
        yaw_rate: ChannelParams {
            offset: 0.01,
            delay_s: 0.005,
            noise_std: 0.0,
        },
        lateral_acceleration: ChannelParams {
            noise_std: 0.05,
            ..ChannelParams::default()
        },
        ..SensorParams::default()
    };
    let sensed = sensor_series(Some(&params), 1500);
    // Yaw rate: the truth of 5 periods (5 ms) earlier plus the offset.
    for k in 5..truth.len() {
        let want = truth[k - 5].yaw_rate + 0.01;
        assert!(
            (sensed[k].yaw_rate - want).abs() < 1e-12,
            "period {k}: {} vs {want}",
            sensed[k].yaw_rate
        );
    }
    // Lateral acceleration: zero-mean noise of the given spread, not a copy.
    let errors: Vec<f64> = sensed
        .iter()
        .zip(&truth)
        .map(|(s, t)| s.lateral_acceleration - t.lateral_acceleration)
        .collect();
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    let std = (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / errors.len() as f64).sqrt();
    assert!(mean.abs() < 0.01, "noise mean {mean}");
    assert!((std - 0.05).abs() < 0.005, "noise std {std}");
    // Untouched channels stay exact; the same seed gives the same noise.
    for (s, t) in sensed.iter().zip(&truth) {
        assert_eq!(s.steering_wheel_angle, t.steering_wheel_angle);
        assert_eq!(s.wheel_speed, t.wheel_speed);
    }
    assert_eq!(sensor_series(Some(&params), 1500), sensed);
}
