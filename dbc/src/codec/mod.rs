//! Signal codec: raw and physical values in and out of frame payloads.
//!
//! [`DatabaseCodec::new`] compiles every message of a [`Dbc`] once into a flat plan
//! (per signal: a byte window, a shift and a mask; see `layout`), and indexes the
//! messages by id in an open-addressing table. Decoding then touches no map, no
//! string and no allocator:
//!
//! ```
//! use dbc::codec::{DatabaseCodec, RawValue};
//! use dbc::model::*;
//! let signal = Signal {
//!     name: "Speed".into(), multiplexing: Multiplexing::None, start_bit: 0, size: 16,
//!     byte_order: ByteOrder::LittleEndian, value_type: ValueType::Unsigned,
//!     factor: 0.01, offset: 0.0, min: 0.0, max: 655.35, unit: "km/h".into(),
//!     receivers: vec![], comment: None, value_descriptions: vec![],
//!     extended_multiplexing: vec![],
//! };
//! let dbc = Dbc { messages: vec![Message {
//!     id: MessageId::standard(0x100), name: "Wheel".into(), size: 8,
//!     transmitter: "ABS".into(), extra_transmitters: vec![], signals: vec![signal],
//!     comment: None }], ..Dbc::default() };
//! let codec = DatabaseCodec::new(&dbc);
//! let wheel = codec.message(MessageId::standard(0x100)).unwrap();
//! let speed = wheel.signal_index("Speed").unwrap();
//! let payload = wheel.encode(&[(speed, 27.5)]).unwrap();
//! let mut out = Vec::with_capacity(wheel.signal_count());
//! wheel.decode(&payload, &mut out);
//! assert_eq!(out[0].raw, RawValue::Unsigned(2750));
//! assert!((out[0].physical - 27.5).abs() < 1e-9);
//! ```
//!
//! # Semantics
//!
//! - physical = raw × factor + offset, computed as `raw as f64 * factor + offset`.
//! - Encoding rounds physical to raw **half away from zero**: raw =
//!   `((physical - offset) / factor).round()` (`f64::round`), so 0.5 → 1, -0.5 → -1,
//!   2.5 → 3. Float signals are not rounded: raw = `(physical - offset) / factor` as
//!   `f32`/`f64`.
//! - A signal is decoded only when the payload holds all of its bytes; bits outside
//!   the decoded signals are never looked at.
//! - Multiplexing: a signal `mN` is active when the message's single `M`/`mNM` switch
//!   has raw value N; a signal with `SG_MUL_VAL_` entries is active when the named
//!   switch's raw value is in one of the ranges (entries naming the same switch are
//!   merged; with a single switch in the message `N` itself also selects, as cantools
//!   does). A switch is only read when it is active itself (extended multiplexing
//!   nests). Signals whose multiplexing cannot be resolved (a switch that does not
//!   exist, several switches and no `SG_MUL_VAL_`, a loop) are never active and
//!   refuse to encode.
//! - Signals with an impossible layout (length 0 or above 64, a float of the wrong
//!   length, bits beyond 64 bytes) are never decoded and refuse to encode.
//! - When several messages share an id, the first one in the file answers lookups.
//!
//! The code follows the life of a message: `compile` turns a `Message` into the
//! plan, `decode` and `encode` run it, `layout` holds the per-signal shifts and
//! masks, `id_table` the id look-up.

mod compile;
mod decode;
mod encode;
mod error;
mod id_table;
mod layout;
#[cfg(test)]
mod tests;

use std::sync::Arc;

use compile::{Condition, Hot, Kind, SignalPlan};
pub use error::EncodeError;
use id_table::IdTable;
pub use layout::MAX_PAYLOAD;

use crate::model::{Dbc, MessageId};

/// Most multiplexor switches one message can have; signals behind further switches
/// are never active.
pub const MAX_SWITCHES: usize = 8;

/// A raw signal value as it sits in the payload.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RawValue {
    /// An unsigned integer signal.
    Unsigned(u64),
    /// A two's-complement signed integer signal, sign-extended.
    Signed(i64),
    /// An IEEE float signal (`f32` signals widened to `f64`).
    Float(f64),
}

impl RawValue {
    /// The value as `f64` (exact for integers up to 2^53).
    pub fn as_f64(self) -> f64 {
        match self {
            RawValue::Unsigned(u) => u as f64,
            RawValue::Signed(i) => i as f64,
            RawValue::Float(f) => f,
        }
    }
}

impl std::fmt::Display for RawValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RawValue::Unsigned(u) => write!(f, "{u}"),
            RawValue::Signed(i) => write!(f, "{i}"),
            RawValue::Float(x) => write!(f, "{x}"),
        }
    }
}

/// One decoded signal: its index in [`Message::signals`](crate::model::Message::signals),
/// raw and physical value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodedSignal {
    /// Index of the signal in the message's signal list (DBC order).
    pub index: usize,
    /// The raw value.
    pub raw: RawValue,
    /// raw × factor + offset.
    pub physical: f64,
}

/// An encoded payload: up to 64 bytes, no allocation.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Payload {
    bytes: [u8; MAX_PAYLOAD],
    len: u8,
}

impl Payload {
    /// The payload bytes.
    pub fn as_slice(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }

    /// The payload bytes, writable.
    pub fn as_mut_slice(&mut self) -> &mut [u8] {
        &mut self.bytes[..usize::from(self.len)]
    }
}

impl std::ops::Deref for Payload {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        self.as_slice()
    }
}

impl std::fmt::Debug for Payload {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for b in self.as_slice() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

/// The compiled codec of one message.
#[derive(Debug, Clone)]
pub struct MessageCodec {
    id: MessageId,
    name: Arc<str>,
    size: usize,
    signals: Vec<SignalPlan>,
    hot: Vec<Hot>,
    ranges: Vec<(u64, u64)>,
    /// Indices of the switch signals, each after the switch it depends on.
    switch_order: Vec<u16>,
    /// Every decodable signal lies in bytes 0..8: read the payload as two u64 words.
    word_path: bool,
}

impl MessageCodec {
    /// The message id (with bit 31 for extended ids).
    pub fn id(&self) -> MessageId {
        self.id
    }

    /// The message name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Payload length in bytes from the DBC (capped at 64).
    pub fn size(&self) -> usize {
        self.size
    }

    /// Number of signals (decoded or not), as in the DBC.
    pub fn signal_count(&self) -> usize {
        self.signals.len()
    }

    /// The name of signal `index`.
    pub fn signal_name(&self, index: usize) -> Option<&str> {
        self.signals.get(index).map(|s| &*s.name)
    }

    /// The index of the signal with this name.
    pub fn signal_index(&self, name: &str) -> Option<usize> {
        self.signals.iter().position(|s| &*s.name == name)
    }

    /// Whether signal `index` is a float (its raw value is [`RawValue::Float`]).
    pub fn is_float(&self, index: usize) -> bool {
        self.signals
            .get(index)
            .is_some_and(|s| matches!(s.kind, Kind::Float32 | Kind::Float64))
    }

    /// Why signal `index` can never be decoded or encoded, when it cannot.
    pub fn signal_problem(&self, index: usize) -> Option<&'static str> {
        match self.signals.get(index)?.condition {
            Condition::Never(why) => Some(why),
            _ => None,
        }
    }
}

/// Every message of a DBC compiled for decoding and encoding.
#[derive(Debug, Clone)]
pub struct DatabaseCodec {
    messages: Vec<MessageCodec>,
    by_id: IdTable,
    by_name: Vec<(Arc<str>, usize)>,
}

impl DatabaseCodec {
    /// Compiles every message of `dbc`.
    pub fn new(dbc: &Dbc) -> Self {
        let messages: Vec<MessageCodec> = dbc.messages.iter().map(MessageCodec::new).collect();
        let by_id = IdTable::new(messages.iter().map(|m| m.id.raw()), messages.len());
        let mut by_name: Vec<(Arc<str>, usize)> = messages
            .iter()
            .enumerate()
            .map(|(i, m)| (m.name.clone(), i))
            .collect();
        // Stable sort keeps the first of equal names first.
        by_name.sort_by(|a, b| a.0.cmp(&b.0));
        by_name.dedup_by(|b, a| a.0 == b.0);
        DatabaseCodec {
            messages,
            by_id,
            by_name,
        }
    }

    /// The message with this DBC id (bit 31 set for extended ids).
    #[inline]
    pub fn message(&self, id: MessageId) -> Option<&MessageCodec> {
        self.by_id.get(id.raw()).map(|i| &self.messages[i])
    }

    /// The message for a frame's bus id and format. An extended frame also finds a
    /// message whose DBC id is above 0x7FF but lacks the extended flag (files that
    /// write 29-bit ids plainly; such an id only fits an extended frame).
    #[inline]
    pub fn frame_message(&self, raw_id: u32, extended: bool) -> Option<&MessageCodec> {
        if extended {
            self.message(MessageId::extended(raw_id)).or_else(|| {
                (raw_id > 0x7FF)
                    .then(|| self.message(MessageId(raw_id)))
                    .flatten()
            })
        } else if raw_id <= 0x7FF {
            self.message(MessageId(raw_id))
        } else {
            None
        }
    }

    /// The message with this name.
    pub fn by_name(&self, name: &str) -> Option<&MessageCodec> {
        self.by_name
            .binary_search_by(|(n, _)| (**n).cmp(name))
            .ok()
            .map(|k| &self.messages[self.by_name[k].1])
    }

    /// All messages, in DBC order (indices match [`Dbc::messages`]).
    pub fn messages(&self) -> &[MessageCodec] {
        &self.messages
    }
}
