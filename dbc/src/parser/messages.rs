//! Messages and signals: `BO_`, `SG_` and the `SGTYPE_` that shares its scaling,
//! `BO_TX_BU_` (further senders) and `SIG_VALTYPE_` (float signals).

use super::cursor::is_name_byte;
use super::resolve::Pending;
use super::{NO_NODE, PResult, Parser};
use crate::model::*;

impl<'a> Parser<'a> {
    /// `BO_ id name : size transmitter`.
    pub(super) fn message(&mut self, start: usize) -> PResult<()> {
        let id = self.u32("message id (a decimal number)")?;
        let name = self.name("message name")?.to_string();
        self.expect(b':', "':' after the message name")?;
        let size = self.u32("message length in bytes")?;
        self.skip_inline_ws();
        let transmitter = if self.peek().is_some_and(is_name_byte) {
            self.name("transmitter node")?.to_string()
        } else {
            self.warn(
                start,
                format!("message {name} has no transmitter; {NO_NODE} assumed"),
            );
            NO_NODE.to_string()
        };
        self.dbc.messages.push(Message {
            id: MessageId(id),
            name,
            size,
            transmitter,
            extra_transmitters: Vec::new(),
            signals: Vec::new(),
            comment: None,
        });
        self.message_positions.push((start, Vec::new()));
        Ok(())
    }

    /// `SG_ name [M|mN|mNM] : start|size@order sign (factor,offset) [min|max] "unit" receivers`.
    pub(super) fn signal(&mut self, start: usize) -> PResult<()> {
        let name = self.name("signal name")?.to_string();
        self.skip_ws();
        let multiplexing = if self.peek() == Some(b':') {
            Multiplexing::None
        } else {
            let mux_start = self.pos;
            let indicator = self.word();
            if indicator == "m" {
                self.warn(
                    mux_start,
                    format!("signal {name} has multiplexer indicator `m` without a value; read as the multiplexor `M`"),
                );
                Multiplexing::Multiplexor
            } else {
                self.multiplexer_indicator(indicator).ok_or_else(|| {
                    self.error_at(mux_start, "multiplexer indicator (M, mN or mNM) or ':'")
                })?
            }
        };
        self.expect(b':', "':' after the signal name")?;
        let start_bit = self.u32("start bit")?;
        self.expect(b'|', "'|' between start bit and length")?;
        let size = self.u32("signal length in bits")?;
        let Scaling {
            byte_order,
            value_type,
            factor,
            offset,
            min,
            max,
        } = self.scaling()?;
        let unit = self.string("quoted unit")?;
        let receivers = self.receivers()?;
        let Some(message) = self.dbc.messages.last_mut() else {
            return Ok(());
        };
        message.signals.push(Signal {
            name,
            multiplexing,
            start_bit,
            size,
            byte_order,
            value_type,
            factor,
            offset,
            min,
            max,
            unit,
            receivers,
            comment: None,
            value_descriptions: Vec::new(),
            extended_multiplexing: Vec::new(),
        });
        if let Some((_, positions)) = self.message_positions.last_mut() {
            positions.push(start);
        }
        Ok(())
    }

    /// Receiver names after the unit, separated by `,` or blanks, up to the end of the line.
    fn receivers(&mut self) -> PResult<Vec<String>> {
        let mut receivers = Vec::new();
        loop {
            self.skip_inline_ws();
            match self.peek() {
                Some(b',') => self.pos += 1,
                Some(b) if is_name_byte(b) => {
                    receivers.push(self.name("receiver node")?.to_string());
                }
                _ => break,
            }
        }
        if receivers.is_empty() {
            receivers.push(NO_NODE.to_string());
        }
        Ok(receivers)
    }

    /// `BO_TX_BU_ id : node, node;`.
    pub(super) fn transmitters(&mut self, start: usize) -> PResult<()> {
        let id = self.u32("message id after BO_TX_BU_")?;
        self.expect(b':', "':' after the message id")?;
        let nodes = self.name_list("transmitter node", "BO_TX_BU_")?;
        self.pending.push((start, Pending::Transmitters(id, nodes)));
        Ok(())
    }

    /// `@order sign (factor,offset) [min|max]`, as in SG_ and SGTYPE_ after the length.
    fn scaling(&mut self) -> PResult<Scaling> {
        self.expect(b'@', "'@' before the byte order")?;
        self.skip_inline_ws();
        let byte_order = match self.peek() {
            Some(b'0') => ByteOrder::BigEndian,
            Some(b'1') => ByteOrder::LittleEndian,
            _ => return Err(self.error("byte order 0 (Motorola) or 1 (Intel) after '@'")),
        };
        self.pos += 1;
        self.skip_inline_ws();
        let value_type = match self.peek() {
            Some(b'+') => ValueType::Unsigned,
            Some(b'-') => ValueType::Signed,
            _ => return Err(self.error("'+' (unsigned) or '-' (signed) after the byte order")),
        };
        self.pos += 1;
        self.expect(b'(', "'(' before the factor")?;
        let factor = self.float("factor")?;
        self.expect(b',', "',' between factor and offset")?;
        let offset = self.float("offset")?;
        self.expect(b')', "')' after the offset")?;
        let (min, max) = self.range()?;
        Ok(Scaling {
            byte_order,
            value_type,
            factor,
            offset,
            min,
            max,
        })
    }

    /// `SGTYPE_ name : size@order sign (factor,offset) [min|max] "unit" default, table;`.
    pub(super) fn signal_type(&mut self, start: usize) -> PResult<()> {
        let name = self.name("signal type name")?.to_string();
        if !self.eat(b':') {
            // `SGTYPE_ message signal : type;` references a type; the model keeps no
            // such link.
            self.warn(start, "SGTYPE_ reference form is not supported; skipped");
            self.skip_statement();
            return Ok(());
        }
        let size = self.u32("signal length in bits")?;
        let Scaling {
            byte_order,
            value_type,
            factor,
            offset,
            min,
            max,
        } = self.scaling()?;
        let unit = self.string("quoted unit")?;
        let default = self.float("default value")?;
        let mut value_table = String::new();
        if self.eat(b',') {
            self.skip_ws();
            if self.peek().is_some_and(is_name_byte) {
                value_table = self.name("value table name")?.to_string();
            }
        }
        self.end_statement("SGTYPE_")?;
        self.dbc.signal_types.push(SignalType {
            name,
            size,
            byte_order,
            value_type,
            factor,
            offset,
            min,
            max,
            unit,
            default,
            value_table,
        });
        Ok(())
    }

    /// `SIG_VALTYPE_ id signal : 0|1|2;`.
    pub(super) fn signal_value_type(&mut self, start: usize) -> PResult<()> {
        let id = self.u32("message id")?;
        let signal = self.name("signal name")?;
        if !self.eat(b':') {
            self.warn(self.pos, "SIG_VALTYPE_ lacks ':' before the type; accepted");
        }
        self.skip_ws();
        let type_start = self.pos;
        let value_type = match self.unsigned("value type 0 (integer), 1 (float) or 2 (double)")? {
            0 => None,
            1 => Some(ValueType::Float32),
            2 => Some(ValueType::Float64),
            _ => {
                return Err(self.error_at(
                    type_start,
                    "value type 0 (integer), 1 (float) or 2 (double)",
                ));
            }
        };
        self.end_statement("SIG_VALTYPE_")?;
        if let Some(value_type) = value_type {
            self.pending
                .push((start, Pending::SignalValueType(id, signal, value_type)));
        }
        Ok(())
    }
}

/// The byte order, signedness and scaling shared by SG_ and SGTYPE_.
struct Scaling {
    byte_order: ByteOrder,
    value_type: ValueType,
    factor: f64,
    offset: f64,
    min: f64,
    max: f64,
}
