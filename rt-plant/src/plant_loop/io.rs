//! The plant's CAN I/O: sensor values into frames, brake-request frames into actuator
//! values, with alive counters and checksums. Built by [`super::map::compile`]; every
//! buffer is made there, so encoding and decoding in the loop never allocate.

use can_port::e2e::{AliveCounter, ChecksumKind, CounterCheck, e2e_checksum};
use can_port::{CanFrame, CanPort, SendError};
use dbc::codec::{MessageCodec, RawValue};
use embedded_can::Id;
use serde::Serialize;

/// Most messages the plant sends (a bit each in [`super::Record::tx_mask`]).
pub const MAX_TX_MESSAGES: usize = 16;
/// Most messages the plant receives.
pub const MAX_RX_MESSAGES: usize = 16;
/// Most received signals recorded in the trace (`record = true`).
pub const MAX_RECORDED: usize = 8;

/// A plant quantity a sensor message carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SensorQuantity {
    /// Steering-wheel angle [rad], positive to the left.
    SteeringWheelAngle,
    /// Steering-wheel angular speed [rad/s].
    SteeringWheelSpeed,
    /// Yaw rate [rad/s], positive to the left.
    YawRate,
    /// Lateral acceleration [m/s^2], positive to the left.
    LateralAcceleration,
    /// Longitudinal acceleration [m/s^2], positive forward.
    LongitudinalAcceleration,
    /// Circumferential wheel speed (spin rate times rolling radius) [m/s], wheel
    /// 0..4 = FL, FR, RL, RR.
    WheelSpeed(usize),
    /// Speed over ground [m/s].
    VehicleSpeed,
}

/// A plant input an actuator message carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActuatorQuantity {
    /// Brake pressure [Pa] of wheel 0..4 = FL, FR, RL, RR.
    BrakePressure(usize),
}

/// The sensor view of one period, SI units.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct SensorValues {
    /// Steering-wheel angle [rad].
    pub steering_wheel_angle: f64,
    /// Steering-wheel speed [rad/s].
    pub steering_wheel_speed: f64,
    /// Yaw rate [rad/s].
    pub yaw_rate: f64,
    /// Lateral acceleration [m/s^2].
    pub lateral_acceleration: f64,
    /// Longitudinal acceleration [m/s^2].
    pub longitudinal_acceleration: f64,
    /// Circumferential wheel speeds [m/s], FL, FR, RL, RR.
    pub wheel_speed: [f64; 4],
    /// Speed over ground [m/s].
    pub vehicle_speed: f64,
}

impl SensorValues {
    /// The value of one quantity.
    pub fn get(&self, q: SensorQuantity) -> f64 {
        match q {
            SensorQuantity::SteeringWheelAngle => self.steering_wheel_angle,
            SensorQuantity::SteeringWheelSpeed => self.steering_wheel_speed,
            SensorQuantity::YawRate => self.yaw_rate,
            SensorQuantity::LateralAcceleration => self.lateral_acceleration,
            SensorQuantity::LongitudinalAcceleration => self.longitudinal_acceleration,
            SensorQuantity::WheelSpeed(i) => self.wheel_speed[i & 3],
            SensorQuantity::VehicleSpeed => self.vehicle_speed,
        }
    }
}

/// The actuator values last received in good frames, SI units.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ActuatorValues {
    /// Brake pressure requests [Pa], FL, FR, RL, RR.
    pub brake_pa: [f64; 4],
    /// Recorded signals (`record = true`), physical values in the DBC's unit; NaN
    /// until the first good frame.
    pub recorded: [f64; MAX_RECORDED],
}

/// An alive counter signal.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Counter {
    pub(crate) signal: usize,
    pub(crate) counter: AliveCounter,
}

/// A checksum byte.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Checksum {
    pub(crate) signal: usize,
    pub(crate) kind: ChecksumKind,
    pub(crate) byte: usize,
    pub(crate) data_id: Option<u16>,
}

#[derive(Debug, Clone, Copy)]
pub(crate) enum TxSource {
    Quantity {
        quantity: SensorQuantity,
        scale: f64,
    },
    Constant(f64),
}

#[derive(Debug, Clone, Copy)]
pub(crate) struct TxSignal {
    pub(crate) index: usize,
    pub(crate) source: TxSource,
    pub(crate) lo: f64,
    pub(crate) hi: f64,
}

/// What happened to one sent message over the run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct TxStats {
    /// Frames the port accepted.
    pub sent: u64,
    /// `try_send` refusals with a full queue (each retried later).
    pub queue_full: u64,
    /// Frames still unsent when the next one of the message was due (replaced by it).
    pub replaced_unsent: u64,
    /// Periods in which a value had to be clamped to its signal's range.
    pub clamped: u64,
    /// Values that were not finite (sent as the range's nearest end to zero).
    pub non_finite: u64,
    /// Encodes the codec refused (should stay 0: ranges are clamped before).
    pub encode_errors: u64,
}

#[derive(Debug)]
pub(crate) struct TxMessage {
    pub(crate) name: String,
    codec: MessageCodec,
    id: Id,
    pub(crate) cycle_ms: u32,
    pub(crate) cycle_periods: u64,
    pub(crate) phase: u64,
    counter: Option<Counter>,
    checksum: Option<Checksum>,
    signals: Vec<TxSignal>,
    /// The next grid period at which a frame is due.
    next_due: u64,
    /// A built frame not yet accepted by the port, and its counter value.
    pending: Option<(CanFrame, u8)>,
    pub(crate) stats: TxStats,
}

impl TxMessage {
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        name: String,
        codec: MessageCodec,
        id: Id,
        cycle_ms: u32,
        cycle_periods: u64,
        phase: u64,
        counter: Option<Counter>,
        checksum: Option<Checksum>,
        signals: Vec<TxSignal>,
    ) -> Self {
        Self {
            name,
            codec,
            id,
            cycle_ms,
            cycle_periods,
            phase,
            counter,
            checksum,
            signals,
            next_due: phase,
            pending: None,
            stats: TxStats::default(),
        }
    }

    /// Whether a frame is due in `period`; when it is, the next one is due at the
    /// first grid point of the message's cycle after `period`. A due point the loop
    /// skipped (overrun policy skip) is served once, late, by the next period run.
    fn take_due(&mut self, period: u64) -> bool {
        if period < self.next_due {
            return false;
        }
        let cycles_done = (period - self.phase) / self.cycle_periods + 1;
        self.next_due = self.phase + cycles_done * self.cycle_periods;
        true
    }

    /// Builds this period's frame from `sensors` (replacing an unsent one).
    fn build(&mut self, sensors: &SensorValues) {
        if self.pending.is_some() {
            self.stats.replaced_unsent += 1;
        }
        let mut data = [0u8; 8];
        let len = self.codec.size().min(8);
        let payload = &mut data[..len];
        let mut clamped = false;
        for s in &self.signals {
            let v = match s.source {
                TxSource::Quantity { quantity, scale } => sensors.get(quantity) * scale,
                TxSource::Constant(v) => v,
            };
            let v = if v.is_finite() {
                let c = v.clamp(s.lo, s.hi);
                clamped |= c != v;
                c
            } else {
                self.stats.non_finite += 1;
                0f64.clamp(s.lo, s.hi)
            };
            if self.codec.write_signal(payload, s.index, v).is_err() {
                self.stats.encode_errors += 1;
            }
        }
        if clamped {
            self.stats.clamped += 1;
        }
        let mut counter_value = 0;
        if let Some(c) = &self.counter {
            counter_value = c.counter.value();
            let raw = RawValue::Unsigned(u64::from(counter_value));
            if self.codec.write_raw(payload, c.signal, raw).is_err() {
                self.stats.encode_errors += 1;
            }
        }
        if let Some(c) = &self.checksum {
            payload[c.byte] = e2e_checksum(c.kind, c.data_id, payload, c.byte);
        }
        // The id and length were checked when the map was compiled.
        if let Ok(frame) = CanFrame::classic(self.id, payload) {
            self.pending = Some((frame, counter_value));
        } else {
            self.stats.encode_errors += 1;
        }
    }

    /// Offers the pending frame to the port. `Ok(Some(counter))` when it went out.
    fn flush<P: CanPort + ?Sized>(&mut self, port: &mut P) -> Result<Option<u8>, SendError> {
        let Some((frame, counter_value)) = self.pending else {
            return Ok(None);
        };
        match port.try_send(&frame) {
            Ok(()) => {
                self.pending = None;
                self.stats.sent += 1;
                if let Some(c) = &mut self.counter {
                    c.counter.advance();
                }
                Ok(Some(counter_value))
            }
            Err(SendError::QueueFull) => {
                self.stats.queue_full += 1;
                Ok(None)
            }
            Err(e) => Err(e),
        }
    }
}

#[derive(Debug, Clone, Copy)]
pub(crate) enum RxTarget {
    Actuator {
        quantity: ActuatorQuantity,
        to_si: f64,
        /// The DBC's physical range of the signal, in SI (min, max): a request beyond
        /// it is taken as its limit, as a hydraulic unit delivers no more than it can.
        /// Unbounded when the DBC gives none (`[0|0]`).
        range_si: (f64, f64),
    },
    Record(usize),
}

/// What happened to one received message over the run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct RxStats {
    /// Frames with this id.
    pub frames: u64,
    /// Frames whose values were used.
    pub accepted: u64,
    /// Frames shorter than the message (rejected).
    pub short: u64,
    /// Frames with a wrong checksum (rejected).
    pub bad_checksum: u64,
    /// Frames repeating the last counter (rejected).
    pub repeated: u64,
    /// Frames whose counter jumped too far (rejected; the next frame is checked
    /// against this one's counter).
    pub wrong_sequence: u64,
    /// Frames whose counter took a value beyond the modulus (rejected).
    pub counter_out_of_range: u64,
    /// Accepted frames after which some were lost (counter jump within the limit).
    pub some_lost: u64,
}

impl RxStats {
    /// Frames rejected for any reason.
    pub fn rejected(&self) -> u64 {
        self.short
            + self.bad_checksum
            + self.repeated
            + self.wrong_sequence
            + self.counter_out_of_range
    }
}

#[derive(Debug)]
pub(crate) struct RxMessage {
    pub(crate) name: String,
    codec: MessageCodec,
    raw_id: u32,
    extended: bool,
    counter: Option<Counter>,
    checksum: Option<Checksum>,
    max_jump: u8,
    /// Per signal index: where its value goes.
    targets: Vec<Option<RxTarget>>,
    last_counter: Option<u8>,
    pub(crate) stats: RxStats,
}

impl RxMessage {
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        name: String,
        codec: MessageCodec,
        raw_id: u32,
        extended: bool,
        counter: Option<Counter>,
        checksum: Option<Checksum>,
        max_jump: u8,
        targets: Vec<Option<RxTarget>>,
    ) -> Self {
        Self {
            name,
            codec,
            raw_id,
            extended,
            counter,
            checksum,
            max_jump,
            targets,
            last_counter: None,
            stats: RxStats::default(),
        }
    }

    /// Checks a frame of this message and, when good, takes its values.
    fn take(&mut self, data: &[u8], out: &mut ActuatorValues) -> bool {
        self.stats.frames += 1;
        if data.len() < self.codec.size() {
            self.stats.short += 1;
            return false;
        }
        if let Some(c) = &self.checksum
            && data[c.byte] != e2e_checksum(c.kind, c.data_id, &data[..self.codec.size()], c.byte)
        {
            self.stats.bad_checksum += 1;
            return false;
        }
        if let Some(c) = &self.counter {
            let received = match self.codec.decode_signal(data, c.signal) {
                Some((raw, _)) => raw.as_f64() as u8,
                None => {
                    self.stats.short += 1;
                    return false;
                }
            };
            let check = c.counter.check(self.last_counter, received, self.max_jump);
            match check {
                CounterCheck::Initial | CounterCheck::Ok => {}
                CounterCheck::SomeLost => self.stats.some_lost += 1,
                CounterCheck::Repeated => self.stats.repeated += 1,
                CounterCheck::WrongSequence => self.stats.wrong_sequence += 1,
                CounterCheck::OutOfRange => self.stats.counter_out_of_range += 1,
            }
            if check != CounterCheck::OutOfRange && check != CounterCheck::Repeated {
                // Resynchronise on a wrong sequence: the next frame is judged from here.
                self.last_counter = Some(received);
            }
            if !check.accepted() {
                return false;
            }
        }
        self.stats.accepted += 1;
        let targets = &self.targets;
        self.codec.decode_with(data, |index, _, physical| {
            match targets.get(index).copied().flatten() {
                Some(RxTarget::Actuator {
                    quantity: ActuatorQuantity::BrakePressure(w),
                    to_si,
                    range_si: (min, max),
                }) => {
                    let pa = physical * to_si;
                    // A NaN (a float signal) leaves the last request standing.
                    if !pa.is_nan() {
                        out.brake_pa[w & 3] = pa.clamp(min, max);
                    }
                }
                Some(RxTarget::Record(slot)) => out.recorded[slot] = physical,
                None => {}
            }
        });
        true
    }
}

/// The compiled mapping: every sent and received message with its buffers.
#[derive(Debug)]
pub struct PlantIo {
    tx: Vec<TxMessage>,
    rx: Vec<RxMessage>,
    recorded: Vec<String>,
}

/// What one period's sending did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct SendOutcome {
    pub(crate) mask: u32,
    pub(crate) counters: [u8; MAX_TX_MESSAGES],
    pub(crate) frames: u16,
}

impl PlantIo {
    pub(crate) fn new(tx: Vec<TxMessage>, rx: Vec<RxMessage>, recorded: Vec<String>) -> Self {
        Self { tx, rx, recorded }
    }

    /// Names of the sent messages, in mapping order (bit i of the trace's tx mask).
    pub fn tx_names(&self) -> impl Iterator<Item = &str> {
        self.tx.iter().map(|t| t.name.as_str())
    }

    /// (name, cycle in ms, phase in loop periods) of each sent message.
    pub fn tx_schedule(&self) -> impl Iterator<Item = (&str, u32, u64)> {
        self.tx
            .iter()
            .map(|t| (t.name.as_str(), t.cycle_ms, t.phase))
    }

    /// Names of the recorded received signals (`Message.Signal`), in slot order.
    pub fn recorded_names(&self) -> &[String] {
        &self.recorded
    }

    /// Takes a received frame: `Some(accepted)` when it is one of the mapped
    /// messages, `None` for any other id.
    pub fn receive(&mut self, frame: &CanFrame, out: &mut ActuatorValues) -> Option<bool> {
        let (raw, ext) = (frame.raw_id(), frame.is_extended());
        let msg = self
            .rx
            .iter_mut()
            .find(|m| m.raw_id == raw && m.extended == ext)?;
        Some(msg.take(frame.data(), out))
    }

    /// Builds the frames due in `period` and offers them, with any still pending from
    /// before, to the port. Frames refused with a full queue stay pending.
    pub(crate) fn send_due<P: CanPort + ?Sized>(
        &mut self,
        period: u64,
        sensors: &SensorValues,
        port: &mut P,
    ) -> Result<SendOutcome, SendError> {
        let mut outcome = SendOutcome::default();
        for (i, m) in self.tx.iter_mut().enumerate() {
            if m.take_due(period) {
                m.build(sensors);
            }
            if let Some(counter) = m.flush(port)? {
                outcome.mask |= 1 << i;
                outcome.counters[i] = counter;
                outcome.frames += 1;
            }
        }
        Ok(outcome)
    }

    /// Offers the frames still pending to the port again.
    pub(crate) fn retry_pending<P: CanPort + ?Sized>(
        &mut self,
        port: &mut P,
        outcome: &mut SendOutcome,
    ) -> Result<(), SendError> {
        for (i, m) in self.tx.iter_mut().enumerate() {
            if let Some(counter) = m.flush(port)? {
                outcome.mask |= 1 << i;
                outcome.counters[i] = counter;
                outcome.frames += 1;
            }
        }
        Ok(())
    }

    /// Whether any frame waits for the port.
    pub(crate) fn has_pending(&self) -> bool {
        self.tx.iter().any(|m| m.pending.is_some())
    }

    /// Per sent message: (name, stats).
    pub fn tx_stats(&self) -> impl Iterator<Item = (&str, TxStats)> {
        self.tx.iter().map(|t| (t.name.as_str(), t.stats))
    }

    /// Per received message: (name, stats).
    pub fn rx_stats(&self) -> impl Iterator<Item = (&str, RxStats)> {
        self.rx.iter().map(|r| (r.name.as_str(), r.stats))
    }
}
