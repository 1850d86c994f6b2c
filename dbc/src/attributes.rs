//! Typed access to what a bench needs from a DBC: attribute values resolved against
//! `BA_DEF_DEF_` defaults and `ENUM` definitions, senders and receivers, frame
//! format and baud rate.
//!
//! The look-ups scan the attribute list; call them at set-up, not per frame.

use std::collections::HashMap;

use crate::layout::needs_extended_frame;
use crate::model::*;
use crate::parser::{NO_NODE, target_object};

/// The frame format of a message (`VFrameFormat`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameFormat {
    /// `StandardCAN`: classic CAN, 11-bit id.
    StandardCan,
    /// `ExtendedCAN`: classic CAN, 29-bit id.
    ExtendedCan,
    /// `J1939PG`: J1939 parameter group (29-bit id).
    J1939Pg,
    /// `StandardCAN_FD`: CAN FD, 11-bit id.
    StandardCanFd,
    /// `ExtendedCAN_FD`: CAN FD, 29-bit id.
    ExtendedCanFd,
}

impl FrameFormat {
    /// Reads the `VFrameFormat` enum text.
    pub fn from_dbc_name(name: &str) -> Option<Self> {
        match name {
            "StandardCAN" => Some(FrameFormat::StandardCan),
            "ExtendedCAN" => Some(FrameFormat::ExtendedCan),
            "J1939PG" => Some(FrameFormat::J1939Pg),
            "StandardCAN_FD" => Some(FrameFormat::StandardCanFd),
            "ExtendedCAN_FD" => Some(FrameFormat::ExtendedCanFd),
            _ => None,
        }
    }

    /// The `VFrameFormat` enum text.
    pub fn dbc_name(self) -> &'static str {
        match self {
            FrameFormat::StandardCan => "StandardCAN",
            FrameFormat::ExtendedCan => "ExtendedCAN",
            FrameFormat::J1939Pg => "J1939PG",
            FrameFormat::StandardCanFd => "StandardCAN_FD",
            FrameFormat::ExtendedCanFd => "ExtendedCAN_FD",
        }
    }

    /// Whether frames of this format carry a 29-bit id.
    pub fn is_extended(self) -> bool {
        matches!(
            self,
            FrameFormat::ExtendedCan | FrameFormat::J1939Pg | FrameFormat::ExtendedCanFd
        )
    }

    /// Whether frames of this format are CAN FD frames.
    pub fn is_fd(self) -> bool {
        matches!(
            self,
            FrameFormat::StandardCanFd | FrameFormat::ExtendedCanFd
        )
    }
}

/// Where attribute assignments, definitions and defaults come from: the model itself
/// (linear scans) or an [`AttributeIndex`] (hash look-ups).
trait Lookup {
    fn assigned(&self, name: &str, target: &AttributeTarget) -> Option<&AttributeValue>;
    fn definition(&self, name: &str) -> Option<&AttributeDefinition>;
    fn default_value(&self, name: &str) -> Option<&AttributeValue>;
}

impl Lookup for Dbc {
    fn assigned(&self, name: &str, target: &AttributeTarget) -> Option<&AttributeValue> {
        self.attributes
            .iter()
            .rev()
            .find(|a| a.name == name && a.target == *target)
            .map(|a| &a.value)
    }

    fn definition(&self, name: &str) -> Option<&AttributeDefinition> {
        self.attribute_definitions.iter().find(|d| d.name == name)
    }

    fn default_value(&self, name: &str) -> Option<&AttributeValue> {
        self.attribute_defaults
            .iter()
            .rev()
            .find(|d| d.name == name)
            .map(|d| &d.value)
    }
}

fn resolve<'a, L: Lookup>(
    lookup: &'a L,
    name: &str,
    target: &AttributeTarget,
) -> Option<&'a AttributeValue> {
    if let Some(value) = lookup.assigned(name, target) {
        return Some(value);
    }
    let applies = lookup
        .definition(name)
        .is_none_or(|d| d.object == target_object(target));
    if applies {
        lookup.default_value(name)
    } else {
        None
    }
}

fn number<L: Lookup>(lookup: &L, name: &str, target: &AttributeTarget) -> Option<f64> {
    match resolve(lookup, name, target)? {
        AttributeValue::Integer(i) => Some(*i as f64),
        AttributeValue::Float(f) => Some(*f),
        AttributeValue::String(s) => {
            s.trim()
                .parse::<f64>()
                .ok()
                .or_else(|| match &lookup.definition(name)?.kind {
                    AttributeKind::Enum(values) => {
                        values.iter().position(|v| v == s).map(|i| i as f64)
                    }
                    _ => None,
                })
        }
    }
}

fn text<L: Lookup>(lookup: &L, name: &str, target: &AttributeTarget) -> Option<String> {
    let value = resolve(lookup, name, target)?;
    let enum_values = match lookup.definition(name).map(|d| &d.kind) {
        Some(AttributeKind::Enum(values)) => Some(values),
        _ => None,
    };
    match (value, enum_values) {
        (AttributeValue::Integer(i), Some(values)) => usize::try_from(*i)
            .ok()
            .and_then(|i| values.get(i))
            .cloned(),
        (AttributeValue::Integer(i), None) => Some(i.to_string()),
        (AttributeValue::Float(f), Some(values)) if f.fract() == 0.0 && *f >= 0.0 => {
            values.get(*f as usize).cloned()
        }
        (AttributeValue::Float(f), _) => Some(f.to_string()),
        (AttributeValue::String(s), _) => Some(s.clone()),
    }
}

fn cycle_time<L: Lookup>(lookup: &L, id: MessageId) -> Option<u32> {
    let ms = number(lookup, "GenMsgCycleTime", &AttributeTarget::Message(id))?;
    if ms.is_finite() && ms > 0.0 && ms <= f64::from(u32::MAX) {
        Some(ms.round() as u32)
    } else {
        None
    }
}

fn e2e_data_id<L: Lookup>(lookup: &L, id: MessageId) -> Option<u16> {
    let value = number(lookup, "E2EDataID", &AttributeTarget::Message(id))?;
    (value.fract() == 0.0 && (0.0..=65535.0).contains(&value)).then_some(value as u16)
}

fn frame_format<L: Lookup>(lookup: &L, id: MessageId) -> FrameFormat {
    let format = text(lookup, "VFrameFormat", &AttributeTarget::Message(id))
        .and_then(|name| FrameFormat::from_dbc_name(&name))
        .unwrap_or(FrameFormat::StandardCan);
    match format {
        FrameFormat::StandardCan if needs_extended_frame(id) => FrameFormat::ExtendedCan,
        FrameFormat::StandardCanFd if needs_extended_frame(id) => FrameFormat::ExtendedCanFd,
        other => other,
    }
}

/// Generates the typed accessors once for [`Dbc`] and [`AttributeIndex`].
macro_rules! typed_accessors {
    () => {
        /// The value of attribute `name` on `target`: its `BA_` / `BA_REL_` assignment
        /// (the last one when repeated), else the `BA_DEF_DEF_` default when the
        /// attribute is defined for this kind of object (or not defined at all).
        pub fn attribute_value(
            &self,
            name: &str,
            target: &AttributeTarget,
        ) -> Option<&AttributeValue> {
            resolve(self, name, target)
        }

        /// The attribute as a number: integers, floats, enum indices; a string is read
        /// as a number when it is one, as an enum value's index when the attribute is
        /// an `ENUM`.
        pub fn attribute_number(&self, name: &str, target: &AttributeTarget) -> Option<f64> {
            number(self, name, target)
        }

        /// The attribute as text: strings as they are, `ENUM` indices resolved to the
        /// enum value's name, numbers formatted.
        pub fn attribute_text(&self, name: &str, target: &AttributeTarget) -> Option<String> {
            text(self, name, target)
        }

        /// `GenMsgCycleTime` in ms; `None` when missing, not a positive number, or 0
        /// (0 means the message is not sent periodically).
        pub fn message_cycle_time(&self, id: MessageId) -> Option<u32> {
            cycle_time(self, id)
        }

        /// `GenMsgSendType` as its enum text (e.g. `Cyclic`, `Event`).
        pub fn message_send_type(&self, id: MessageId) -> Option<String> {
            text(self, "GenMsgSendType", &AttributeTarget::Message(id))
        }

        /// `GenSigStartValue` of a signal, as a raw value (not scaled).
        pub fn signal_start_value(&self, id: MessageId, signal: &str) -> Option<f64> {
            number(
                self,
                "GenSigStartValue",
                &AttributeTarget::Signal(id, signal.to_string()),
            )
        }

        /// `E2EDataID` of a message: the data id its E2E checksum covers (assigned, else
        /// the `BA_DEF_DEF_` default, read as [`attribute_number`](Self::attribute_number)
        /// reads it). `None` when there is none or it is not a whole number in
        /// 0..=65535 (negative, too large, a fraction, not a number).
        pub fn e2e_data_id(&self, id: MessageId) -> Option<u16> {
            e2e_data_id(self, id)
        }

        /// The frame format from `VFrameFormat` (assigned or default); without it,
        /// classic CAN.
        ///
        /// An id that only fits a 29-bit frame (bit 31 set, or a "standard" id above
        /// 0x7FF as some files write them) is always reported extended: a standard
        /// format, typically inherited from a `BA_DEF_DEF_` default, is upgraded to
        /// its extended counterpart (CAN FD stays CAN FD).
        pub fn frame_format(&self, id: MessageId) -> FrameFormat {
            frame_format(self, id)
        }
    };
}

impl Dbc {
    typed_accessors!();

    /// The `BA_DEF_` / `BA_DEF_REL_` definition of an attribute.
    pub fn attribute_definition(&self, name: &str) -> Option<&AttributeDefinition> {
        self.definition(name)
    }

    /// The `BA_DEF_DEF_` default of an attribute (the last one when repeated).
    pub fn attribute_default(&self, name: &str) -> Option<&AttributeValue> {
        self.default_value(name)
    }

    /// A hashed index of the attributes, for many look-ups: the same answers as the
    /// methods on [`Dbc`] (which scan the attribute list), in constant time each.
    pub fn attribute_index(&self) -> AttributeIndex<'_> {
        AttributeIndex::new(self)
    }

    /// The bus baud rate in bit/s: the network attribute `Baudrate`, else a non-zero
    /// `BS_:` baud rate.
    pub fn baudrate(&self) -> Option<u32> {
        let from_attribute = self
            .attribute_number("Baudrate", &AttributeTarget::Network)
            .filter(|b| b.is_finite() && *b > 0.0 && *b <= f64::from(u32::MAX))
            .map(|b| b.round() as u32);
        from_attribute.or_else(|| self.bit_timing.map(|b| b.baudrate).filter(|&b| b != 0))
    }

    /// The node with this name.
    pub fn node(&self, name: &str) -> Option<&Node> {
        self.nodes.iter().find(|n| n.name == name)
    }

    /// Who sends a message: the `BO_` transmitter and the `BO_TX_BU_` senders, without
    /// `Vector__XXX` and without repeats. Empty when the message does not exist.
    pub fn message_senders(&self, id: MessageId) -> Vec<&str> {
        let Some(message) = self.message_by_id(id) else {
            return Vec::new();
        };
        let mut senders: Vec<&str> = Vec::new();
        for name in std::iter::once(&message.transmitter).chain(&message.extra_transmitters) {
            if name != NO_NODE && !senders.contains(&name.as_str()) {
                senders.push(name);
            }
        }
        senders
    }

    /// Who receives a signal, without `Vector__XXX`. Empty when the signal does not exist.
    pub fn signal_receivers(&self, id: MessageId, signal: &str) -> Vec<&str> {
        self.message_by_id(id)
            .and_then(|m| m.signal(signal))
            .map(|s| {
                s.receivers
                    .iter()
                    .map(String::as_str)
                    .filter(|r| *r != NO_NODE)
                    .collect()
            })
            .unwrap_or_default()
    }

    /// The messages a node sends (as transmitter or through `BO_TX_BU_`).
    pub fn messages_sent_by<'a>(&'a self, node: &'a str) -> impl Iterator<Item = &'a Message> + 'a {
        self.messages.iter().filter(move |m| {
            m.transmitter == node || m.extra_transmitters.iter().any(|t| t == node)
        })
    }
}

/// Attribute look-ups through hash maps, built once from a [`Dbc`] with
/// [`Dbc::attribute_index`]; answers exactly as the methods of the same names on
/// [`Dbc`].
#[derive(Debug, Clone)]
pub struct AttributeIndex<'a> {
    assigned: HashMap<(&'a str, &'a AttributeTarget), &'a AttributeValue>,
    definitions: HashMap<&'a str, &'a AttributeDefinition>,
    defaults: HashMap<&'a str, &'a AttributeValue>,
}

impl<'a> AttributeIndex<'a> {
    fn new(dbc: &'a Dbc) -> Self {
        // Later entries overwrite earlier ones: the last assignment and default win,
        // the first definition wins (as the scans on `Dbc` do).
        let assigned = dbc
            .attributes
            .iter()
            .map(|a| ((a.name.as_str(), &a.target), &a.value))
            .collect();
        let mut definitions = HashMap::with_capacity(dbc.attribute_definitions.len());
        for d in &dbc.attribute_definitions {
            definitions.entry(d.name.as_str()).or_insert(d);
        }
        let defaults = dbc
            .attribute_defaults
            .iter()
            .map(|d| (d.name.as_str(), &d.value))
            .collect();
        AttributeIndex {
            assigned,
            definitions,
            defaults,
        }
    }

    typed_accessors!();
}

impl Lookup for AttributeIndex<'_> {
    fn assigned(&self, name: &str, target: &AttributeTarget) -> Option<&AttributeValue> {
        self.assigned.get(&(name, target)).copied()
    }

    fn definition(&self, name: &str) -> Option<&AttributeDefinition> {
        self.definitions.get(name).copied()
    }

    fn default_value(&self, name: &str) -> Option<&AttributeValue> {
        self.defaults.get(name).copied()
    }
}
