//! The VDC on CAN: decodes SAS_Data, YRS_Data and WSS_Data through the DBC (a bad
//! checksum, a repeated counter, a status other than OK or a value outside its range
//! count as missing), steps the [`Vdc`] core on its cycle, and encodes
//! VDC_BrakeRequest (every cycle) and VDC_Status (on its DBC cycle) with alive
//! counters and CRC8 J1850 checksums.
//!
//! The same node runs in-process against the simulated bus or frames handed over
//! directly, and as the `bench ecu vdc` process on SocketCAN: [`VdcNode::receive`]
//! takes frames as they come, [`VdcNode::poll`] runs the cycle when due and hands the
//! frames to send to a closure, and [`VdcNode::run_port`] does both on a
//! [`CanPort`]. Time comes in as an argument; nothing here reads a clock.

use core::time::Duration;

use can_port::{CanFrame, CanPort, PortError, SendError};
use dbc::model::Dbc;

use super::params::{PA_PER_BAR, VdcParams};
use super::vdc::{Vdc, VdcInputs, VdcOutput};
use super::wire::{MessagePlan, Reject, RxCounter, TxCounter, WireError};

/// Frame counts of a node.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NodeStats {
    /// Frames whose data was used.
    pub accepted: u64,
    /// Frames shorter than their message.
    pub bad_length: u64,
    /// Frames failing their checksum.
    pub bad_checksum: u64,
    /// Frames with a repeated or out-of-range counter.
    pub bad_counter: u64,
    /// Frames whose status signal said "not OK", or with a value out of range.
    pub invalid: u64,
    /// Control steps run.
    pub steps: u64,
    /// Frames sent.
    pub sent: u64,
    /// Frames the port refused (queue full).
    pub send_dropped: u64,
}

impl NodeStats {
    fn reject(&mut self, why: Reject) {
        match why {
            Reject::Length => self.bad_length += 1,
            Reject::Checksum => self.bad_checksum += 1,
            Reject::Counter => self.bad_counter += 1,
            Reject::Status => self.invalid += 1,
        }
    }
}

/// The VDC ECU with its CAN interface.
#[derive(Debug, Clone)]
pub struct VdcNode {
    vdc: Vdc,
    sas: MessagePlan,
    yrs: MessagePlan,
    wss: MessagePlan,
    brake: MessagePlan,
    status: MessagePlan,
    sas_counter: RxCounter,
    yrs_counter: RxCounter,
    wss_counter: RxCounter,
    brake_counter: TxCounter,
    status_counter: TxCounter,
    pending: VdcInputs,
    cycle: Duration,
    status_cycle: Duration,
    next_step: Option<Duration>,
    next_status: Duration,
    last: VdcOutput,
    stats: NodeStats,
}

impl VdcNode {
    /// A node on the messages of `dbc` (`file` names it in errors). The control cycle
    /// is the calibration's; VDC_Status goes out on its `GenMsgCycleTime` (20 ms when
    /// the DBC gives none).
    pub fn new(dbc: &Dbc, file: &str, params: VdcParams) -> Result<Self, WireError> {
        let sas = MessagePlan::new(
            dbc,
            file,
            "SAS_Data",
            &["SteeringWheelAngle", "SAS_Status"],
            Some("SAS_AliveCounter"),
            Some("SAS_Checksum"),
        )?;
        let yrs = MessagePlan::new(
            dbc,
            file,
            "YRS_Data",
            &["YawRate", "LateralAcceleration", "YRS_Status"],
            Some("YRS_AliveCounter"),
            Some("YRS_Checksum"),
        )?;
        let wss = MessagePlan::new(
            dbc,
            file,
            "WSS_Data",
            &[
                "WheelSpeedFL",
                "WheelSpeedFR",
                "WheelSpeedRL",
                "WheelSpeedRR",
                "WSS_Status",
            ],
            Some("WSS_AliveCounter"),
            None,
        )?;
        let brake = MessagePlan::new(
            dbc,
            file,
            "VDC_BrakeRequest",
            &[
                "BrakePressureReqFL",
                "BrakePressureReqFR",
                "BrakePressureReqRL",
                "BrakePressureReqRR",
                "VDC_BrakeReqActive",
            ],
            Some("VDC_BrkAliveCounter"),
            Some("VDC_BrkChecksum"),
        )?;
        let status = MessagePlan::new(
            dbc,
            file,
            "VDC_Status",
            &[
                "VDC_Active",
                "VDC_Intervention",
                "VDC_Degraded",
                "VDC_Mode",
                "VDC_YawRateTarget",
            ],
            Some("VDC_StatusAliveCounter"),
            None,
        )?;
        let cycle = Duration::from_secs_f64(params.cycle_s);
        let status_cycle = Duration::from_millis(u64::from(status.cycle_ms().unwrap_or(20)));
        Ok(Self {
            vdc: Vdc::new(params),
            sas,
            yrs,
            wss,
            brake,
            status,
            sas_counter: RxCounter::default(),
            yrs_counter: RxCounter::default(),
            wss_counter: RxCounter::default(),
            brake_counter: TxCounter::default(),
            status_counter: TxCounter::default(),
            pending: VdcInputs::default(),
            cycle,
            status_cycle,
            next_step: None,
            next_status: Duration::ZERO,
            last: VdcOutput::default(),
            stats: NodeStats::default(),
        })
    }

    /// The core.
    pub fn vdc(&self) -> &Vdc {
        &self.vdc
    }

    /// The last step's output.
    pub fn last_output(&self) -> &VdcOutput {
        &self.last
    }

    /// Frame and step counts.
    pub fn stats(&self) -> NodeStats {
        self.stats
    }

    /// The control cycle.
    pub fn cycle(&self) -> Duration {
        self.cycle
    }

    /// Takes one received frame; frames of other messages are ignored.
    pub fn receive(&mut self, frame: &CanFrame) {
        let mut out = [None; 5];
        let data = frame.data();
        let (plan, counter) = if self.sas.matches(frame) {
            (&self.sas, &mut self.sas_counter)
        } else if self.yrs.matches(frame) {
            (&self.yrs, &mut self.yrs_counter)
        } else if self.wss.matches(frame) {
            (&self.wss, &mut self.wss_counter)
        } else {
            return;
        };
        let checked = plan.decode(data, &mut out).and_then(|c| match c {
            Some(c) if !counter.accept(c) => Err(Reject::Counter),
            _ => Ok(()),
        });
        if let Err(why) = checked {
            self.stats.reject(why);
            return;
        }
        let is_sas = self.sas.matches(frame);
        let is_yrs = self.yrs.matches(frame);
        // Status signal last in each plan: 0 = OK.
        let status_index = if is_sas {
            1
        } else if is_yrs {
            2
        } else {
            4
        };
        if out[status_index] != Some(0.0) {
            self.stats.reject(Reject::Status);
            return;
        }
        self.stats.accepted += 1;
        if is_sas {
            match out[0] {
                Some(deg) => self.pending.steer_sw = Some(deg.to_radians()),
                None => self.stats.invalid += 1,
            }
        } else if is_yrs {
            match out[0] {
                Some(deg_s) => self.pending.yaw_rate = Some(deg_s.to_radians()),
                None => self.stats.invalid += 1,
            }
            match out[1] {
                Some(a) => self.pending.lateral_acceleration = Some(a),
                None => self.stats.invalid += 1,
            }
        } else {
            let radius = self.vdc.params().vehicle.wheel_radius_m;
            if let [Some(fl), Some(fr), Some(rl), Some(rr)] = [out[0], out[1], out[2], out[3]] {
                self.pending.wheel_speeds = Some([fl, fr, rl, rr].map(|kmh| kmh / 3.6 / radius));
            } else {
                self.stats.invalid += 1;
            }
        }
    }

    /// Runs the control step when one is due at `now` and hands the frames to send to
    /// `send`; returns the step's output when a step ran. The first call starts the
    /// schedule.
    pub fn poll(&mut self, now: Duration, mut send: impl FnMut(&CanFrame)) -> Option<VdcOutput> {
        let due = *self.next_step.get_or_insert(now);
        if now < due {
            return None;
        }
        // Behind by more than a cycle (a stalled process): skip, do not burst.
        let mut next = due + self.cycle;
        if next <= now {
            next = now + self.cycle;
        }
        self.next_step = Some(next);
        let out = self.vdc.step(now, &self.pending);
        self.pending = VdcInputs::default();
        self.stats.steps += 1;
        self.last = out;
        let bar = out.brake_pa.map(|pa| pa / PA_PER_BAR);
        let frame = self.brake.encode(
            &[
                bar[0],
                bar[1],
                bar[2],
                bar[3],
                f64::from(u8::from(out.intervention)),
            ],
            self.brake_counter.next_value(),
        );
        send(&frame);
        self.stats.sent += 1;
        if now >= self.next_status {
            self.next_status = now + self.status_cycle;
            let frame = self.status.encode(
                &[
                    f64::from(u8::from(out.active)),
                    f64::from(u8::from(out.intervention)),
                    f64::from(u8::from(out.degraded)),
                    f64::from(out.mode.raw()),
                    out.yaw_rate_target.to_degrees(),
                ],
                self.status_counter.next_value(),
            );
            send(&frame);
            self.stats.sent += 1;
        }
        Some(out)
    }

    /// Drains `port`, runs a due step and sends its frames. A full transmit queue
    /// drops the frame (counted): the next cycle's frame supersedes it.
    pub fn run_port<P: CanPort + ?Sized>(
        &mut self,
        port: &mut P,
        now: Duration,
    ) -> Result<Option<VdcOutput>, PortError> {
        while let Some(rx) = port.try_recv()? {
            if let Some(frame) = rx.frame() {
                self.receive(frame);
            }
        }
        let mut outgoing = [None; 2];
        let mut n = 0;
        let out = self.poll(now, |f| {
            if n < outgoing.len() {
                outgoing[n] = Some(*f);
                n += 1;
            }
        });
        for frame in outgoing.iter().flatten() {
            match port.try_send(frame) {
                Ok(()) => {}
                Err(SendError::QueueFull) => {
                    self.stats.send_dropped += 1;
                    self.stats.sent -= 1;
                }
                Err(SendError::Unsupported { .. }) => {
                    self.stats.send_dropped += 1;
                    self.stats.sent -= 1;
                }
                Err(SendError::Port(e)) => return Err(e),
            }
        }
        Ok(out)
    }

    /// A VDC_BrakeRequest with every pressure zero and the request inactive: what the
    /// process sends once when it stops, so the hydraulic unit releases at once.
    pub fn release_frame(&mut self) -> CanFrame {
        self.brake
            .encode(&[0.0, 0.0, 0.0, 0.0, 0.0], self.brake_counter.next_value())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ecu::wire::rig_dbc;

    fn frames_for(
        dbc: &Dbc,
        steer_deg: f64,
        yaw_deg_s: f64,
        wheel_kmh: f64,
        counter: u8,
    ) -> [CanFrame; 3] {
        let sas = MessagePlan::new(
            dbc,
            "t",
            "SAS_Data",
            &["SteeringWheelAngle", "SAS_Status"],
            Some("SAS_AliveCounter"),
            Some("SAS_Checksum"),
        )
        .unwrap();
        let yrs = MessagePlan::new(
            dbc,
            "t",
            "YRS_Data",
            &["YawRate", "LateralAcceleration", "YRS_Status"],
            Some("YRS_AliveCounter"),
            Some("YRS_Checksum"),
        )
        .unwrap();
        let wss = MessagePlan::new(
            dbc,
            "t",
            "WSS_Data",
            &[
                "WheelSpeedFL",
                "WheelSpeedFR",
                "WheelSpeedRL",
                "WheelSpeedRR",
                "WSS_Status",
            ],
            Some("WSS_AliveCounter"),
            None,
        )
        .unwrap();
        [
            sas.encode(&[steer_deg, 0.0], counter),
            yrs.encode(&[yaw_deg_s, 0.0, 0.0], counter),
            wss.encode(
                &[wheel_kmh; 4]
                    .iter()
                    .copied()
                    .chain([0.0])
                    .collect::<Vec<_>>(),
                counter,
            ),
        ]
    }

    #[test]
    fn decodes_inputs_and_sends_brake_request_and_status_on_their_cycles() {
        let dbc = rig_dbc();
        let mut node = VdcNode::new(&dbc, "bench.dbc", VdcParams::default()).unwrap();
        let mut sent = Vec::new();
        for k in 0..4u8 {
            for f in frames_for(&dbc, 30.0, 60.0, 90.0, k) {
                node.receive(&f);
            }
            let now = Duration::from_millis(10 * u64::from(k));
            let out = node.poll(now, |f| sent.push((now, *f))).unwrap();
            assert!((out.used.steer_sw.to_degrees() - 30.0).abs() < 1e-9);
            assert!((out.used.yaw_rate.to_degrees() - 60.0).abs() < 1e-9);
            assert!((out.used.speed * 3.6 - 90.0).abs() < 1e-9);
        }
        assert!(
            node.poll(Duration::from_millis(35), |_| panic!("not due"))
                .is_none()
        );
        let brake: Vec<_> = sent.iter().filter(|(_, f)| f.raw_id() == 0x220).collect();
        let status: Vec<_> = sent.iter().filter(|(_, f)| f.raw_id() == 0x221).collect();
        assert_eq!(brake.len(), 4);
        assert_eq!(status.len(), 2, "20 ms cycle: at 0 and 20 ms");
        // 60 deg/s at 90 km/h with 30 deg of steering is heavy oversteer to the left:
        // the right front is braked, and the frame checks out.
        let plan = MessagePlan::brake_pressures(&dbc, "t").unwrap();
        let mut out = [None; 4];
        let counter = plan.decode(brake[3].1.data(), &mut out).unwrap();
        assert_eq!(counter, Some(3));
        assert!(out[1].unwrap() > 10.0, "{out:?}");
        assert_eq!(out[0], Some(0.0));
    }

    #[test]
    fn corrupted_and_repeated_frames_count_as_missing() {
        let dbc = rig_dbc();
        let mut node = VdcNode::new(&dbc, "bench.dbc", VdcParams::default()).unwrap();
        let [sas, yrs, wss] = frames_for(&dbc, 0.0, 5.0, 90.0, 0);
        node.receive(&sas);
        node.receive(&yrs);
        node.receive(&wss);
        let out = node.poll(Duration::ZERO, |_| {}).unwrap();
        assert!(out.held.is_empty());
        // Same counter again: repeated. Flipped bit: checksum.
        node.receive(&yrs);
        let mut bad = frames_for(&dbc, 0.0, 5.0, 90.0, 1)[1];
        bad.data_mut()[1] ^= 0x40;
        node.receive(&bad);
        let out = node.poll(Duration::from_millis(10), |_| {}).unwrap();
        assert!(out.held.contains(crate::ecu::vdc::SignalSet::YAW_RATE));
        let s = node.stats();
        assert_eq!((s.bad_counter, s.bad_checksum), (1, 1), "{s:?}");
    }
}
