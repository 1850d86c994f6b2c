//! Messages of the rig DBC as the ECUs see them: compiled once from a [`Dbc`] by
//! message and signal name, then encoded and decoded without allocation.
//!
//! Encoding clamps each physical value to its signal's `[min|max]` (a sensor
//! saturates) and lets the DBC scaling quantise it; then the alive counter and the
//! CRC8 J1850 checksum (over the E2E data id, low byte first, and the other payload
//! bytes; `can_port::e2e`) are written. Decoding checks length and checksum; the
//! receiver checks the counter ([`RxCounter`]) and, per signal, the `[min|max]` range
//! (a raw value outside it, like the DBC's "Invalid" -32768, is reported as `None`).

use can_port::CanFrame;
use can_port::e2e::{AliveCounter, ChecksumKind, e2e_checksum};
use dbc::codec::MessageCodec;
use dbc::model::{Dbc, MessageId};

/// Most data signals a [`MessagePlan`] carries.
pub const MAX_SIGNALS: usize = 8;

/// Alive counters on the rig network count 0..=14 (15 reserved).
pub const COUNTER_MODULUS: u8 = 15;

/// A DBC that lacks what an ECU needs.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    /// No message of that name.
    #[error("{file}: no message {message} (the rig DBC, deploy/rig/bench.dbc, has it)")]
    MissingMessage {
        /// The DBC file.
        file: String,
        /// The message.
        message: String,
    },
    /// The message lacks a signal.
    #[error("{file}: message {message} has no signal {signal}")]
    MissingSignal {
        /// The DBC file.
        file: String,
        /// The message.
        message: String,
        /// The signal.
        signal: String,
    },
    /// A signal the ECU cannot use as laid out.
    #[error("{file}: {message}.{signal}: {reason}")]
    Layout {
        /// The DBC file.
        file: String,
        /// The message.
        message: String,
        /// The signal.
        signal: String,
        /// Why.
        reason: String,
    },
}

/// Why a received frame was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reject {
    /// Shorter than the message.
    Length,
    /// Checksum mismatch.
    Checksum,
    /// Repeated or out-of-range alive counter.
    Counter,
    /// The sender's status signal says the data is not valid.
    Status,
}

/// One message's compiled plan: its codec, data signals, counter and checksum.
#[derive(Debug, Clone)]
pub struct MessagePlan {
    codec: MessageCodec,
    id: embedded_can::Id,
    size: usize,
    signals: [usize; MAX_SIGNALS],
    ranges: [(f64, f64); MAX_SIGNALS],
    count: usize,
    counter: Option<usize>,
    checksum: Option<(usize, u16)>,
    cycle_ms: Option<u32>,
}

impl MessagePlan {
    /// The rig's VDC_BrakeRequest as its receivers read it: the four wheel pressures
    /// (FL, FR, RL, RR) with its alive counter and checksum.
    pub fn brake_pressures(dbc: &Dbc, file: &str) -> Result<Self, WireError> {
        Self::new(
            dbc,
            file,
            "VDC_BrakeRequest",
            &[
                "BrakePressureReqFL",
                "BrakePressureReqFR",
                "BrakePressureReqRL",
                "BrakePressureReqRR",
            ],
            Some("VDC_BrkAliveCounter"),
            Some("VDC_BrkChecksum"),
        )
    }

    /// Compiles `message` of `dbc` with its data `signals` (in this order), and
    /// optional counter and checksum signals. `file` names the DBC in errors.
    pub fn new(
        dbc: &Dbc,
        file: &str,
        message: &str,
        signals: &[&str],
        counter: Option<&str>,
        checksum: Option<&str>,
    ) -> Result<Self, WireError> {
        let m = dbc
            .message_by_name(message)
            .ok_or_else(|| WireError::MissingMessage {
                file: file.into(),
                message: message.into(),
            })?;
        let codec = MessageCodec::new(m);
        let missing = |s: &str| WireError::MissingSignal {
            file: file.into(),
            message: message.into(),
            signal: s.into(),
        };
        let layout = |s: &str, reason: String| WireError::Layout {
            file: file.into(),
            message: message.into(),
            signal: s.into(),
            reason,
        };
        assert!(
            signals.len() <= MAX_SIGNALS,
            "at most {MAX_SIGNALS} signals"
        );
        let mut plan_signals = [0; MAX_SIGNALS];
        let mut ranges = [(0.0, 0.0); MAX_SIGNALS];
        for (k, &name) in signals.iter().enumerate() {
            let index = codec.signal_index(name).ok_or_else(|| missing(name))?;
            if let Some(why) = codec.signal_problem(index) {
                return Err(layout(name, why.into()));
            }
            let s = &m.signals[index];
            plan_signals[k] = index;
            // A DBC with [0|0] means "no range given": take what the bits can hold.
            ranges[k] = if s.min == 0.0 && s.max == 0.0 {
                (f64::NEG_INFINITY, f64::INFINITY)
            } else {
                (s.min.min(s.max), s.max.max(s.min))
            };
        }
        let counter = match counter {
            Some(name) => Some(codec.signal_index(name).ok_or_else(|| missing(name))?),
            None => None,
        };
        let checksum = match checksum {
            Some(name) => {
                let index = codec.signal_index(name).ok_or_else(|| missing(name))?;
                let s = &m.signals[index];
                if s.size != 8
                    || s.start_bit % 8
                        != if s.byte_order == dbc::model::ByteOrder::LittleEndian {
                            0
                        } else {
                            7
                        }
                {
                    return Err(layout(name, "a checksum must fill one whole byte".into()));
                }
                let byte = (s.start_bit / 8) as usize;
                if byte >= m.size as usize {
                    return Err(layout(name, "checksum byte beyond the message".into()));
                }
                let data_id = dbc.e2e_data_id(m.id).unwrap_or(0);
                Some((byte, data_id))
            }
            None => None,
        };
        let id = CanFrame::make_id(m.id.id(), m.id.is_extended()).map_err(|e| {
            layout(
                signals.first().copied().unwrap_or(""),
                format!("bad id: {e}"),
            )
        })?;
        Ok(Self {
            codec,
            id,
            size: m.size as usize,
            signals: plan_signals,
            ranges,
            count: signals.len(),
            counter,
            checksum,
            cycle_ms: dbc.message_cycle_time(MessageId(m.id.raw())),
        })
    }

    /// The frame id.
    pub fn id(&self) -> embedded_can::Id {
        self.id
    }

    /// The raw frame id (without the extended flag).
    pub fn raw_id(&self) -> u32 {
        match self.id {
            embedded_can::Id::Standard(s) => u32::from(s.as_raw()),
            embedded_can::Id::Extended(e) => e.as_raw(),
        }
    }

    /// `GenMsgCycleTime` [ms], when the DBC gives one.
    pub fn cycle_ms(&self) -> Option<u32> {
        self.cycle_ms
    }

    /// Whether `frame` is this message.
    pub fn matches(&self, frame: &CanFrame) -> bool {
        frame.id() == self.id
    }

    /// Encodes the data signals' physical values (clamped to their ranges), the
    /// counter and the checksum.
    pub fn encode(&self, values: &[f64], counter: u8) -> CanFrame {
        let mut pairs = [(0usize, 0.0f64); MAX_SIGNALS + 1];
        let n = values.len().min(self.count);
        for k in 0..n {
            let (lo, hi) = self.ranges[k];
            let v = if values[k].is_finite() {
                values[k]
            } else {
                0.0
            };
            pairs[k] = (self.signals[k], v.clamp(lo, hi));
        }
        let mut used = n;
        if let Some(c) = self.counter {
            pairs[used] = (c, f64::from(counter));
            used += 1;
        }
        // Clamped values and counters within range always encode; fall back to an
        // all-zero payload rather than panic if a DBC says otherwise.
        let payload = self.codec.encode(&pairs[..used]).ok();
        let mut data = [0u8; 64];
        if let Some(p) = &payload {
            data[..p.len()].copy_from_slice(p);
        }
        let data = &mut data[..self.size];
        if let Some((byte, id)) = self.checksum {
            data[byte] = e2e_checksum(ChecksumKind::Crc8J1850, Some(id), data, byte);
        }
        // The id came from CanFrame::make_id and the size from the DBC (<= 64).
        if self.size <= 8 {
            CanFrame::classic(self.id, data).expect("classic frame of at most 8 bytes")
        } else {
            CanFrame::fd(self.id, data, false).expect("FD frame of at most 64 bytes")
        }
    }

    /// Decodes a frame of this message: data signals into `out` (`None` for a value
    /// outside its range), the counter's raw value when there is one.
    pub fn decode(&self, data: &[u8], out: &mut [Option<f64>]) -> Result<Option<u8>, Reject> {
        if data.len() < self.size {
            return Err(Reject::Length);
        }
        if let Some((byte, id)) = self.checksum
            && data[byte]
                != e2e_checksum(ChecksumKind::Crc8J1850, Some(id), &data[..self.size], byte)
        {
            return Err(Reject::Checksum);
        }
        for (k, slot) in out.iter_mut().enumerate().take(self.count) {
            let (lo, hi) = self.ranges[k];
            *slot = self
                .codec
                .decode_signal(data, self.signals[k])
                .map(|(_, phys)| phys)
                .filter(|v| *v >= lo - 1e-9 && *v <= hi + 1e-9);
        }
        Ok(self
            .counter
            .and_then(|c| self.codec.decode_signal(data, c))
            .map(|(raw, _)| raw.as_f64() as u8))
    }
}

/// The receive side of an alive counter: rejects repeated and out-of-range values.
#[derive(Debug, Clone, Copy)]
pub struct RxCounter {
    counter: AliveCounter,
    last: Option<u8>,
}

impl Default for RxCounter {
    fn default() -> Self {
        Self {
            counter: AliveCounter::new(COUNTER_MODULUS),
            last: None,
        }
    }
}

impl RxCounter {
    /// Whether a frame with `value` carries new data; remembers it when it does. Any
    /// forward jump is accepted (frames lost in a fault leave a gap, and the data
    /// after it is fresh).
    pub fn accept(&mut self, value: u8) -> bool {
        let ok = self
            .counter
            .check(self.last, value, COUNTER_MODULUS - 1)
            .accepted();
        if ok {
            self.last = Some(value);
        }
        ok
    }
}

/// The transmit side of an alive counter.
#[derive(Debug, Clone, Copy)]
pub struct TxCounter(AliveCounter);

impl Default for TxCounter {
    fn default() -> Self {
        Self(AliveCounter::new(COUNTER_MODULUS))
    }
}

impl TxCounter {
    /// The value for the next frame, then advances.
    pub fn next_value(&mut self) -> u8 {
        let v = self.0.value();
        self.0.advance();
        v
    }
}

/// The rig DBC, embedded, so the emulated ECUs run with no files around.
pub const RIG_DBC: &str = include_str!("../../../deploy/rig/bench.dbc");

/// Parses the embedded rig DBC.
pub fn rig_dbc() -> Dbc {
    dbc::parse(RIG_DBC, "deploy/rig/bench.dbc")
        .expect("the embedded rig DBC parses")
        .dbc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encode_decode_round_trip_quantises_and_clamps() {
        let dbc = rig_dbc();
        let yrs = MessagePlan::new(
            &dbc,
            "bench.dbc",
            "YRS_Data",
            &["YawRate", "LateralAcceleration", "YRS_Status"],
            Some("YRS_AliveCounter"),
            Some("YRS_Checksum"),
        )
        .unwrap();
        assert_eq!(yrs.raw_id(), 0x130);
        assert_eq!(yrs.cycle_ms(), Some(10));
        let frame = yrs.encode(&[12.3456, 99.0, 0.0], 7);
        let mut out = [None; 3];
        let counter = yrs.decode(frame.data(), &mut out).unwrap();
        assert_eq!(counter, Some(7));
        assert!((out[0].unwrap() - 12.35).abs() < 1e-9, "{out:?}");
        assert!((out[1].unwrap() - 32.767).abs() < 1e-9, "clamped: {out:?}");
        // A flipped bit fails the checksum.
        let mut bad = frame;
        bad.data_mut()[0] ^= 1;
        assert_eq!(yrs.decode(bad.data(), &mut out), Err(Reject::Checksum));
        assert_eq!(
            yrs.decode(&frame.data()[..7], &mut out),
            Err(Reject::Length)
        );
        // The checksum is CRC8 J1850 over data id 304 (low byte first) and bytes 0..6.
        let mut bytes = vec![0x30, 0x01];
        bytes.extend_from_slice(&frame.data()[..7]);
        assert_eq!(frame.data()[7], can_port::e2e::Crc8::J1850.checksum(&bytes));
    }

    #[test]
    fn invalid_raw_value_decodes_as_none() {
        let dbc = rig_dbc();
        let sas = MessagePlan::new(
            &dbc,
            "bench.dbc",
            "SAS_Data",
            &["SteeringWheelAngle"],
            Some("SAS_AliveCounter"),
            Some("SAS_Checksum"),
        )
        .unwrap();
        let codec = MessageCodec::new(dbc.message_by_name("SAS_Data").unwrap());
        let idx = codec.signal_index("SteeringWheelAngle").unwrap();
        let mut payload = codec
            .encode_raw(&[(idx, dbc::codec::RawValue::Signed(-32768))])
            .unwrap();
        let data = payload.as_mut_slice();
        data[7] = e2e_checksum(ChecksumKind::Crc8J1850, Some(194), data, 7);
        let mut out = [Some(1.0)];
        sas.decode(data, &mut out).unwrap();
        assert_eq!(out[0], None);
    }

    #[test]
    fn missing_names_are_clear_errors() {
        let dbc = rig_dbc();
        let err = MessagePlan::new(&dbc, "x.dbc", "Nope", &[], None, None).unwrap_err();
        assert!(err.to_string().contains("x.dbc: no message Nope"), "{err}");
        let err = MessagePlan::new(&dbc, "x.dbc", "SAS_Data", &["Nope"], None, None).unwrap_err();
        assert!(
            err.to_string().contains("SAS_Data has no signal Nope"),
            "{err}"
        );
    }

    #[test]
    fn counters_reject_repeats() {
        let mut rx = RxCounter::default();
        assert!(rx.accept(3));
        assert!(!rx.accept(3));
        assert!(rx.accept(4));
        assert!(rx.accept(12));
        assert!(!rx.accept(15));
        let mut tx = TxCounter::default();
        let seq: Vec<u8> = (0..16).map(|_| tx.next_value()).collect();
        assert_eq!(seq[14], 14);
        assert_eq!(seq[15], 0);
    }
}
