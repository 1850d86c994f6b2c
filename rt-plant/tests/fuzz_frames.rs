//! Fuzzing frames off the bus: random frames (the rig's ids and any other, standard
//! and extended, classic, FD and remote, every length, random payloads, some with a
//! correct checksum so they reach the counter and range checks) and bus error events,
//! fed to the VDC node and to the plant loop's receive path. Never a panic; a frame
//! of a watched message is either used or counted as rejected, frames of other ids
//! are ignored (counted as unknown by the loop); the outputs stay finite and within
//! what the messages can carry.
//!
//! `PROPTEST_CASES` overrides the case count of every property here.

use std::collections::VecDeque;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use can_port::e2e::{ChecksumKind, e2e_checksum};
use can_port::frame::FD_LENGTHS;
use can_port::{
    BusEvent, CanFrame, CanPort, PortCounters, PortError, Received, SendError, VirtualClock,
};
use proptest::prelude::*;
use rt_plant::ecu::VdcNode;
use rt_plant::ecu::params::{PA_PER_BAR, VdcParams};
use rt_plant::ecu::wire::{MessagePlan, rig_dbc};
use rt_plant::maneuver::Maneuver;
use rt_plant::params::VehicleParams;
use rt_plant::plant_loop::{
    ActuatorValues, DEFAULT_MAP_TOML, LoopConfig, PlantIo, PlantLoop, RxStats, map,
};
use test_support::mutate::cases;

/// The rig's message ids: SAS_Data, YRS_Data, WSS_Data, VDC_BrakeRequest,
/// VDC_Status, ABS_Status.
const RIG_IDS: [u32; 6] = [0xC2, 0x130, 0x1A0, 0x220, 0x221, 0x230];
/// Messages with a CRC8 J1850 checksum in byte 7 (their E2E data id is their id).
const CHECKSUMMED: [u32; 3] = [0xC2, 0x130, 0x220];
/// Longest brake request VDC_BrakeRequest's 12-bit, 0.1 bar signals carry [Pa].
const MAX_BRAKE_REQUEST_PA: f64 = 4095.0 * 0.1 * PA_PER_BAR;

/// What the bus hands up, as generated.
#[derive(Debug, Clone)]
enum Item {
    Frame(FrameSpec),
    /// An error frame: class bits and data.
    Event(u32, [u8; 8]),
}

#[derive(Debug, Clone)]
struct FrameSpec {
    id: u32,
    extended: bool,
    /// 0 classic, 1 FD, 2 remote.
    kind: u8,
    len_code: usize,
    data: [u8; 64],
    /// Write the correct checksum byte, so the frame gets past the E2E check.
    fix_checksum: bool,
}

impl FrameSpec {
    fn build(&self) -> CanFrame {
        let id = if self.extended {
            self.id & 0x1FFF_FFFF
        } else {
            self.id & 0x7FF
        };
        let id = CanFrame::make_id(id, self.extended).expect("masked id fits");
        let mut frame = match self.kind {
            0 => CanFrame::classic(id, &self.data[..self.len_code % 9]).unwrap(),
            1 => {
                let len = usize::from(FD_LENGTHS[self.len_code % FD_LENGTHS.len()]);
                CanFrame::fd(id, &self.data[..len], self.len_code.is_multiple_of(2))
                    .unwrap()
                    .with_esi(self.len_code.is_multiple_of(3))
            }
            _ => CanFrame::remote(id, (self.len_code % 9) as u8).unwrap(),
        };
        let raw = frame.raw_id();
        if self.fix_checksum && !self.extended && CHECKSUMMED.contains(&raw) && frame.len() >= 8 {
            let data = frame.data_mut();
            if data.len() >= 8 {
                data[7] = e2e_checksum(ChecksumKind::Crc8J1850, Some(raw as u16), &data[..8], 7);
            }
        }
        frame
    }
}

fn frame_spec() -> impl Strategy<Value = FrameSpec> {
    let id = prop_oneof![
        3 => prop::sample::select(RIG_IDS.to_vec()),
        1 => any::<u32>(),
    ];
    (
        id,
        prop::bool::weighted(0.15),
        prop_oneof![6 => Just(0u8), 2 => Just(1u8), 1 => Just(2u8)],
        prop_oneof![3 => Just(8usize), 2 => 0usize..64],
        prop::array::uniform32(any::<u8>()),
        prop::array::uniform32(any::<u8>()),
        prop::bool::weighted(0.6),
    )
        .prop_map(|(id, extended, kind, len_code, lo, hi, fix_checksum)| {
            let mut data = [0u8; 64];
            data[..32].copy_from_slice(&lo);
            data[32..].copy_from_slice(&hi);
            FrameSpec {
                id,
                extended,
                kind,
                len_code,
                data,
                fix_checksum,
            }
        })
}

fn item() -> impl Strategy<Value = Item> {
    prop_oneof![
        9 => frame_spec().prop_map(Item::Frame),
        1 => (any::<u32>(), any::<[u8; 8]>()).prop_map(|(c, d)| Item::Event(c, d)),
    ]
}

/// A port that hands up queued items and keeps what is sent.
#[derive(Default)]
struct ScriptedPort {
    incoming: VecDeque<Received>,
    sent: Vec<CanFrame>,
    counters: PortCounters,
}

impl ScriptedPort {
    fn push(&mut self, item: &Item, at: Duration) {
        self.incoming.push_back(match item {
            Item::Frame(f) => Received::Frame {
                frame: f.build(),
                timestamp: at,
            },
            Item::Event(classes, data) => Received::Event {
                event: BusEvent::from_error_frame(*classes, data),
                timestamp: at,
            },
        });
    }
}

impl CanPort for ScriptedPort {
    fn try_recv(&mut self) -> Result<Option<Received>, PortError> {
        Ok(self.incoming.pop_front())
    }
    fn try_send(&mut self, frame: &CanFrame) -> Result<(), SendError> {
        self.sent.push(*frame);
        Ok(())
    }
    fn name(&self) -> &str {
        "scripted"
    }
    fn counters(&self) -> PortCounters {
        self.counters
    }
}

fn is_standard(frame: &CanFrame, id: u32) -> bool {
    !frame.is_extended() && frame.raw_id() == id
}

fn check_vdc_output(out: &rt_plant::ecu::VdcOutput, max_pa: f64) -> Result<(), TestCaseError> {
    prop_assert!(
        out.brake_pa
            .iter()
            .all(|p| p.is_finite() && *p >= 0.0 && *p <= max_pa),
        "{:?}",
        out.brake_pa
    );
    let u = &out.used;
    for v in [
        out.yaw_rate_target,
        u.steer_sw,
        u.yaw_rate,
        u.lateral_acceleration,
        u.speed,
        u.sideslip,
        u.yaw_moment,
    ] {
        prop_assert!(v.is_finite(), "{out:?}");
    }
    Ok(())
}

fn node_rejections(s: &rt_plant::ecu::vdc_node::NodeStats) -> u64 {
    s.bad_length + s.bad_checksum + s.bad_counter + s.invalid
}

/// Decodes a VDC_BrakeRequest the node sent: checksum good, pressures in the DBC range.
fn check_brake_request(plan: &MessagePlan, frame: &CanFrame) -> Result<(), TestCaseError> {
    let mut out = [None; 4];
    let decoded = plan.decode(frame.data(), &mut out);
    prop_assert!(decoded.is_ok(), "{frame:?}: {decoded:?}");
    for bar in out {
        prop_assert!(bar.is_some_and(|b| (0.0..=250.0).contains(&b)), "{out:?}");
    }
    Ok(())
}

fn brake_plan() -> MessagePlan {
    MessagePlan::brake_pressures(&rig_dbc(), "bench.dbc").unwrap()
}

fn default_io() -> PlantIo {
    map::compile(
        DEFAULT_MAP_TOML,
        "plant-map.toml",
        &rig_dbc(),
        Duration::from_millis(1),
    )
    .unwrap()
}

fn rx_of(io: &PlantIo, name: &str) -> RxStats {
    io.rx_stats().find(|(n, _)| *n == name).unwrap().1
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: cases(256),
        // Failures print their minimal input; no regression files in the tree.
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    /// Frame by frame into the VDC node: each frame of SAS_Data, YRS_Data or WSS_Data
    /// is used or counted as rejected (short ones as bad length, wrong checksums as
    /// such), others change nothing; every control step's output is finite and
    /// within the calibration's limits, and its brake request decodes.
    #[test]
    fn vdc_node_takes_any_frame_and_counts_the_bad_ones(
        frames in prop::collection::vec(frame_spec(), 1..96),
    ) {
        let dbc = rig_dbc();
        let params = VdcParams::default();
        let max_pa = params.brakes.max_front_bar.max(params.brakes.max_rear_bar) * PA_PER_BAR;
        let mut node = VdcNode::new(&dbc, "bench.dbc", params).unwrap();
        let plan = brake_plan();
        for (k, spec) in frames.iter().enumerate() {
            let frame = spec.build();
            let before = node.stats();
            node.receive(&frame);
            let after = node.stats();
            let input = [0xC2, 0x130, 0x1A0].iter().any(|&id| is_standard(&frame, id));
            let seen = |s: &rt_plant::ecu::vdc_node::NodeStats| s.accepted + node_rejections(s);
            if input {
                prop_assert!(seen(&after) > seen(&before), "{frame:?}: {after:?}");
                if frame.data().len() < 8 {
                    prop_assert_eq!(after.bad_length, before.bad_length + 1, "{:?}", frame);
                } else if frame.raw_id() != 0x1A0
                    && frame.data()[7]
                        != e2e_checksum(ChecksumKind::Crc8J1850, Some(frame.raw_id() as u16), &frame.data()[..8], 7)
                {
                    prop_assert_eq!(after.bad_checksum, before.bad_checksum + 1, "{:?}", frame);
                }
            } else {
                prop_assert_eq!(after, before, "{:?} is not an input of the node", frame);
            }
            let now = Duration::from_millis(2 * k as u64);
            let mut sent = Vec::new();
            if let Some(out) = node.poll(now, |f| sent.push(*f)) {
                check_vdc_output(&out, max_pa)?;
            }
            for f in sent.iter().filter(|f| is_standard(f, 0x220)) {
                check_brake_request(&plan, f)?;
            }
        }
    }

    /// Through a port, with bus error events mixed in: `run_port` never fails or
    /// panics on what the bus hands up, counts every input frame once (accepted or
    /// rejected; a used frame may also count an invalid value), and its outputs stay
    /// within limits.
    #[test]
    fn vdc_node_on_a_port_survives_any_traffic(
        batches in prop::collection::vec(prop::collection::vec(item(), 0..12), 1..40),
    ) {
        let dbc = rig_dbc();
        let params = VdcParams::default();
        let max_pa = params.brakes.max_front_bar.max(params.brakes.max_rear_bar) * PA_PER_BAR;
        let mut node = VdcNode::new(&dbc, "bench.dbc", params).unwrap();
        let plan = brake_plan();
        let mut port = ScriptedPort::default();
        let mut inputs = 0u64;
        for (k, batch) in batches.iter().enumerate() {
            let now = Duration::from_millis(10 * k as u64);
            for item in batch {
                port.push(item, now);
                if let Item::Frame(f) = item {
                    let frame = f.build();
                    inputs += u64::from([0xC2, 0x130, 0x1A0].iter().any(|&id| is_standard(&frame, id)));
                }
            }
            let out = node.run_port(&mut port, now);
            prop_assert!(out.is_ok(), "{out:?}");
            if let Ok(Some(out)) = out {
                check_vdc_output(&out, max_pa)?;
            }
            prop_assert!(port.incoming.is_empty());
        }
        let s = node.stats();
        prop_assert!(s.accepted + node_rejections(&s) >= inputs, "{s:?} for {inputs} inputs");
        prop_assert!(
            s.accepted + s.bad_length + s.bad_checksum + s.bad_counter <= inputs,
            "{s:?} for {inputs} inputs"
        );
        prop_assert_eq!(s.steps as usize, batches.len());
        for f in port.sent.iter().filter(|f| is_standard(f, 0x220)) {
            check_brake_request(&plan, f)?;
        }
    }

    /// The plant's receive path frame by frame: mapped messages (VDC_BrakeRequest,
    /// VDC_Status as standard frames) give `Some`, each counted once as accepted or
    /// rejected; other ids give `None` and count nothing; the actuator values stay
    /// finite and within what the brake request's signals carry.
    #[test]
    fn plant_receive_takes_any_frame_and_counts_the_bad_ones(
        frames in prop::collection::vec(frame_spec(), 1..96),
    ) {
        let mut io = default_io();
        let mut out = ActuatorValues {
            recorded: [f64::NAN; rt_plant::plant_loop::MAX_RECORDED],
            ..ActuatorValues::default()
        };
        for spec in &frames {
            let frame = spec.build();
            let before = [rx_of(&io, "VDC_BrakeRequest"), rx_of(&io, "VDC_Status")];
            let taken = io.receive(&frame, &mut out);
            let after = [rx_of(&io, "VDC_BrakeRequest"), rx_of(&io, "VDC_Status")];
            let mapped = [0x220, 0x221].iter().position(|&id| is_standard(&frame, id));
            match mapped {
                Some(m) => {
                    prop_assert!(taken.is_some(), "{frame:?}");
                    let (b, a) = (&before[m], &after[m]);
                    prop_assert_eq!(a.frames, b.frames + 1);
                    prop_assert_eq!(
                        a.accepted + a.rejected(),
                        b.accepted + b.rejected() + 1,
                        "{:?}: {:?}", frame, a
                    );
                    prop_assert_eq!(taken == Some(true), a.accepted == b.accepted + 1);
                    let size = if m == 0 { 8 } else { 4 };
                    if frame.data().len() < size {
                        prop_assert_eq!(a.short, b.short + 1, "{:?}", frame);
                    }
                }
                None => {
                    prop_assert_eq!(taken, None, "{:?}", frame);
                    prop_assert_eq!(&after, &before);
                }
            }
            prop_assert!(
                out.brake_pa.iter().all(|p| p.is_finite() && (0.0..=MAX_BRAKE_REQUEST_PA).contains(p)),
                "{:?}", out.brake_pa
            );
            prop_assert!(out.recorded.iter().all(|v| v.is_nan() || (0.0..=1.0).contains(v)), "{:?}", out.recorded);
        }
    }

    /// The whole plant loop on a port that hands up random traffic and bus events:
    /// it runs every period, counts every frame (mapped ones in their message's stats,
    /// the rest as unknown) and every event, and its sensor values stay finite.
    #[test]
    fn plant_loop_runs_through_any_traffic(
        batches in prop::collection::vec(prop::collection::vec(item(), 0..8), 1..60),
    ) {
        let mut plant = PlantLoop::new(
            LoopConfig::default(),
            default_io(),
            VehicleParams::default(),
            &Maneuver::default_step_steer(),
        );
        let mut clock = VirtualClock::new();
        let mut port = ScriptedPort::default();
        let stop = AtomicBool::new(false);
        let (mut mapped, mut unknown, mut events) = (0u64, 0u64, 0u64);
        for (k, batch) in batches.iter().enumerate() {
            let now = Duration::from_millis(k as u64);
            for item in batch {
                port.push(item, now);
                match item {
                    Item::Frame(f) => {
                        let frame = f.build();
                        if is_standard(&frame, 0x220) || is_standard(&frame, 0x221) {
                            mapped += 1;
                        } else {
                            unknown += 1;
                        }
                    }
                    Item::Event(..) => events += 1,
                }
            }
            let ran = plant.run(&mut clock, &mut port, 1, None, &stop);
            prop_assert!(matches!(ran, Ok(1)), "{ran:?}");
            let b = plant.actuators().brake_pa;
            prop_assert!(b.iter().all(|p| p.is_finite() && (0.0..=MAX_BRAKE_REQUEST_PA).contains(p)), "{b:?}");
            let s = plant.sensors();
            prop_assert!(
                [s.steering_wheel_angle, s.steering_wheel_speed, s.yaw_rate, s.lateral_acceleration,
                 s.longitudinal_acceleration, s.vehicle_speed].iter().chain(&s.wheel_speed).all(|v| v.is_finite()),
                "{s:?}"
            );
        }
        let summary = plant.summary(None);
        let c = summary.counters;
        prop_assert_eq!(c.rx_frames, mapped + unknown);
        prop_assert_eq!(c.rx_unknown, unknown);
        prop_assert_eq!(c.rx_events, events);
        let rx_frames: u64 = summary.rx.iter().map(|r| r.stats.frames).sum();
        let settled: u64 = summary.rx.iter().map(|r| r.stats.accepted + r.stats.rejected()).sum();
        prop_assert_eq!(rx_frames, mapped);
        prop_assert_eq!(settled, mapped);
    }
}

#[test]
fn frames_with_the_checksum_fixed_reach_the_counter_and_value_checks() {
    // The generator's checksum repair works: such frames are used, so the properties
    // also cover the decoding behind the E2E check.
    let spec = |id: u32, counter_byte: usize, counter: u8| {
        let mut data = [0u8; 64];
        data[counter_byte] = counter;
        FrameSpec {
            id,
            extended: false,
            kind: 0,
            len_code: 8,
            data,
            fix_checksum: true,
        }
    };
    let mut node = VdcNode::new(&rig_dbc(), "bench.dbc", VdcParams::default()).unwrap();
    // SAS_AliveCounter is bits 48..52: byte 6, low nibble.
    node.receive(&spec(0xC2, 6, 3).build());
    node.receive(&spec(0xC2, 6, 3).build());
    let s = node.stats();
    assert_eq!(
        (s.accepted, s.bad_counter, s.bad_checksum),
        (1, 1, 0),
        "{s:?}"
    );

    let mut io = default_io();
    let mut out = ActuatorValues::default();
    // VDC_BrkAliveCounter: big-endian, start bit 51, 4 bits: byte 6, low nibble.
    assert_eq!(io.receive(&spec(0x220, 6, 5).build(), &mut out), Some(true));
    let mut broken = spec(0x220, 6, 6);
    broken.fix_checksum = false;
    broken.data[7] = 0x5A;
    let frame = broken.build();
    assert_ne!(
        frame.data()[7],
        e2e_checksum(ChecksumKind::Crc8J1850, Some(0x220), &frame.data()[..8], 7)
    );
    assert_eq!(io.receive(&frame, &mut out), Some(false));
    assert_eq!(rx_of(&io, "VDC_BrakeRequest").bad_checksum, 1);
}
