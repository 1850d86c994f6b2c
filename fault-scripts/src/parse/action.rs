//! The action families of a fault: loss, delay and copies, bit and byte changes,
//! signal changes through the DBC, alive counters and checksums.

use std::time::Duration;

use std::ops::Range;

use toml::de::DeValue;

use super::{Ctx, Res, Table, Value};
use crate::e2e::{ChecksumKind, ChecksumLayout, CounterLayout};
use crate::script::*;
use crate::signal::SignalRef;

use super::check::{checksum_byte, intel_bits};

impl<'s> Ctx<'s> {
    pub(super) fn required<'t, 'i>(
        &self,
        t: &mut Table<'t, 'i>,
        key: &str,
        action: &str,
        at: &Value<'_>,
    ) -> Res<&'t Value<'i>> {
        match t.get(key) {
            Some(v) => Ok(v),
            None => self.err(at.span(), format!("action `{action}` needs `{key}`")),
        }
    }

    pub(super) fn bit_op(&self, v: &Value<'_>) -> Res<BitOp> {
        let s = self.string("op", v)?;
        match s.to_ascii_lowercase().as_str() {
            "and" => Ok(BitOp::And),
            "or" => Ok(BitOp::Or),
            "xor" => Ok(BitOp::Xor),
            "set" => Ok(BitOp::Set),
            _ => self.err(
                v.span(),
                format!("unknown op {s:?} (expected \"and\", \"or\", \"xor\", \"set\")"),
            ),
        }
    }

    pub(super) fn action(
        &self,
        name: &str,
        av: &Value<'_>,
        t: &mut Table<'_, '_>,
        selected: &Option<(Targets, Range<usize>)>,
        fault: &str,
    ) -> Res<(Action, Option<u32>)> {
        let within = selected.as_ref().map(|(t, _)| t);
        let mut implied: Option<u32> = None;
        let action = match name {
            "cut" => Action::Cut,
            "drop" => Action::Drop,
            "loss" => {
                let p = self.required(t, "probability", name, av)?;
                Action::Loss {
                    probability: self.probability("probability", p)?,
                }
            }
            "burst_loss" => {
                let enter = self.required(t, "enter_burst", name, av)?;
                let leave = self.required(t, "leave_burst", name, av)?;
                let enter_burst = self.probability("enter_burst", enter)?;
                let leave_burst = self.probability("leave_burst", leave)?;
                let loss_in_burst = match t.get("loss_in_burst") {
                    Some(v) => self.probability("loss_in_burst", v)?,
                    None => 1.0,
                };
                let loss_outside_burst = match t.get("loss_outside_burst") {
                    Some(v) => self.probability("loss_outside_burst", v)?,
                    None => 0.0,
                };
                Action::BurstLoss {
                    enter_burst,
                    leave_burst,
                    loss_in_burst,
                    loss_outside_burst,
                }
            }
            "delay" => {
                let delay = match t.get("delay") {
                    Some(v) => self.duration("delay", v)?,
                    None => Duration::ZERO,
                };
                let jitter = match t.get("jitter") {
                    Some(v) => self.duration("jitter", v)?,
                    None => Duration::ZERO,
                };
                if delay.is_zero() && jitter.is_zero() {
                    return self.err(
                        av.span(),
                        format!(
                            "fault `{fault}`: a delay needs `delay` and/or `jitter` above zero"
                        ),
                    );
                }
                let distribution = match t.get("distribution") {
                    Some(v) => match self.string("distribution", v)? {
                        "uniform" => JitterDistribution::Uniform,
                        "normal" => JitterDistribution::Normal,
                        "exponential" => JitterDistribution::Exponential,
                        other => {
                            return self.err(
                                v.span(),
                                format!("unknown distribution {other:?} (expected \"uniform\", \"normal\", \"exponential\")"),
                            );
                        }
                    },
                    None => JitterDistribution::Uniform,
                };
                Action::Delay {
                    delay,
                    jitter,
                    distribution,
                }
            }
            "duplicate" => {
                let copies = match t.get("copies") {
                    Some(v) => {
                        self.integer_in("copies", v, 1, i64::from(crate::engine::MAX_COPIES))? as u8
                    }
                    None => 1,
                };
                let spacing = match t.get("spacing") {
                    Some(v) => self.duration("spacing", v)?,
                    None => Duration::ZERO,
                };
                Action::Duplicate { copies, spacing }
            }
            "flip_bits" => match (t.get("count"), t.get("bits")) {
                (Some(c), None) => Action::FlipRandomBits {
                    count: self.integer_in("count", c, 1, 64)? as u8,
                },
                (None, Some(b)) => {
                    let items = self.array("bits", b)?;
                    if items.is_empty() {
                        return self.err(b.span(), "`bits` is empty");
                    }
                    let mut bits = Vec::with_capacity(items.len());
                    for item in items {
                        bits.push(self.integer_in("bits", item, 0, 511)? as u16);
                    }
                    Action::FlipBits { bits }
                }
                (Some(_), Some(b)) => {
                    return self.err(
                        b.span(),
                        "give either `count` (random bits) or `bits` (given bits), not both",
                    );
                }
                (None, None) => {
                    return self.err(
                        av.span(),
                        "action `flip_bits` needs `count` (random bits) or `bits` (given bits)",
                    );
                }
            },
            "bytes" => {
                let op = self.bit_op(self.required(t, "op", name, av)?)?;
                let byte = match t.get("byte") {
                    Some(v) => self.integer_in("byte", v, 0, 63)? as u8,
                    None => 0,
                };
                let vv = self.required(t, "value", name, av)?;
                let values: Vec<u8> = match vv.get_ref() {
                    DeValue::Array(items) => {
                        let mut out = Vec::with_capacity(items.len());
                        for item in items.iter() {
                            out.push(self.integer_in("value", item, 0, 255)? as u8);
                        }
                        out
                    }
                    _ => vec![self.integer_in("value", vv, 0, 255)? as u8],
                };
                if values.is_empty() || usize::from(byte) + values.len() > 64 {
                    return self.err(
                        vv.span(),
                        "`value` must give 1 to 64 bytes that end within a 64-byte payload",
                    );
                }
                Action::Bytes { op, byte, values }
            }
            "dlc" => Action::Dlc {
                op: self.bit_op(self.required(t, "op", name, av)?)?,
                value: self.integer_in("value", self.required(t, "value", name, av)?, 0, 15)? as u8,
            },
            "id" => Action::Id {
                op: self.bit_op(self.required(t, "op", name, av)?)?,
                value: self.integer_in(
                    "value",
                    self.required(t, "value", name, av)?,
                    0,
                    0x1FFF_FFFF,
                )? as u32,
            },
            "signal_set" | "signal_offset" | "signal_scale" | "signal_freeze" | "signal_noise"
            | "signal_invalid" => {
                let signal =
                    self.signal("signal", self.required(t, "signal", name, av)?, within)?;
                let change = match name {
                    "signal_set" => SignalChange::Set(
                        self.number("value", self.required(t, "value", name, av)?)?,
                    ),
                    "signal_offset" => SignalChange::Offset(
                        self.number("value", self.required(t, "value", name, av)?)?,
                    ),
                    "signal_scale" => SignalChange::Scale(
                        self.number("factor", self.required(t, "factor", name, av)?)?,
                    ),
                    "signal_freeze" => SignalChange::Freeze,
                    "signal_noise" => {
                        let sv = self.required(t, "sigma", name, av)?;
                        let sigma = self.number("sigma", sv)?;
                        if sigma <= 0.0 {
                            return self.err(sv.span(), "`sigma` must be above zero");
                        }
                        SignalChange::Noise(sigma)
                    }
                    _ => {
                        let raw = match t.get("raw") {
                            Some(rv) => {
                                let n = self.integer("raw", rv)?;
                                let raw = signal.raw_from_i64(n);
                                if !signal.raw_fits(raw) {
                                    return self.err(
                                        rv.span(),
                                        format!(
                                            "raw value {n} does not fit signal `{}`",
                                            signal.qualified_name()
                                        ),
                                    );
                                }
                                raw
                            }
                            None => signal.invalid_raw(),
                        };
                        SignalChange::Invalid(crate::signal::raw_to_bits(raw))
                    }
                };
                implied = Some(signal.message_id.raw());
                Action::Signal { signal, change }
            }
            "counter_freeze" | "counter_skip" | "counter_offset" => {
                let (counter, signal) = self.counter(t, av, name, within)?;
                implied = signal.map(|s| s.message_id.raw());
                let change = match name {
                    "counter_freeze" => CounterChange::Freeze,
                    "counter_skip" => CounterChange::Skip(match t.get("step") {
                        Some(v) => {
                            self.integer_in("step", v, 1, i64::from(counter.modulus) - 1)? as u32
                        }
                        None => 1,
                    }),
                    _ => CounterChange::Offset(self.integer_in(
                        "value",
                        self.required(t, "value", name, av)?,
                        1,
                        i64::from(counter.modulus) - 1,
                    )? as u32),
                };
                Action::Counter { counter, change }
            }
            "checksum_break" | "checksum_recompute" => {
                let (layout, key) = self.checksum(t, av, name, within)?;
                implied = key;
                if name == "checksum_break" {
                    let xor = match t.get("xor") {
                        Some(v) => self.integer_in("xor", v, 1, 255)? as u8,
                        None => 0xFF,
                    };
                    Action::ChecksumBreak { layout, xor }
                } else {
                    Action::ChecksumRecompute { layout }
                }
            }
            "inject" | "babble" => Action::Inject(self.injection(t, av, name)?),
            other => {
                return self.err(
                    av.span(),
                    format!(
                        "unknown action {other:?} (expected one of: cut, drop, loss, burst_loss, delay, duplicate, flip_bits, bytes, dlc, id, signal_set, signal_offset, signal_scale, signal_freeze, signal_noise, signal_invalid, counter_freeze, counter_skip, counter_offset, checksum_break, checksum_recompute, inject, babble)"
                    ),
                );
            }
        };
        Ok((action, implied))
    }

    /// `counter = "Signal"` or `counter_bits = [start, length]`, plus `modulus`.
    pub(super) fn counter(
        &self,
        t: &mut Table<'_, '_>,
        av: &Value<'_>,
        name: &str,
        within: Option<&Targets>,
    ) -> Res<(CounterLayout, Option<SignalRef>)> {
        let (start_bit, length, signal) = match (t.get("counter"), t.get("counter_bits")) {
            (Some(sv), None) => {
                let s = self.signal("counter", sv, within)?;
                let Some((start, len)) = intel_bits(&s.signal) else {
                    return self.err(
                        sv.span(),
                        format!("counter `{}` must be an unsigned integer of 1 to 16 bits, Intel order or within one byte", s.qualified_name()),
                    );
                };
                (start, len, Some(s))
            }
            (None, Some(bv)) => {
                let items = self.array("counter_bits", bv)?;
                let [start, len] = items else {
                    return self.err(bv.span(), "`counter_bits` is [start_bit, length]");
                };
                let start = self.integer_in("counter_bits", start, 0, 511)? as u16;
                let len = self.integer_in("counter_bits", len, 1, 16)? as u8;
                if usize::from(start) + usize::from(len) > 512 {
                    return self.err(bv.span(), "`counter_bits` ends beyond a 64-byte payload");
                }
                (start, len, None)
            }
            (Some(_), Some(bv)) => return self.err(bv.span(), "give either `counter` or `counter_bits`, not both"),
            (None, None) => return self.err(av.span(), format!("action `{name}` needs `counter` (a signal) or `counter_bits` = [start_bit, length]")),
        };
        let full = 1u32 << length;
        let modulus = match t.get("modulus") {
            Some(v) => self.integer_in("modulus", v, 2, i64::from(full))? as u32,
            None => full,
        };
        Ok((
            CounterLayout {
                start_bit,
                length,
                modulus,
            },
            signal,
        ))
    }

    /// `checksum = "Signal"` or `checksum_byte = n`, `algorithm`, `data_id`.
    pub(super) fn checksum(
        &self,
        t: &mut Table<'_, '_>,
        av: &Value<'_>,
        name: &str,
        within: Option<&Targets>,
    ) -> Res<(ChecksumLayout, Option<u32>)> {
        let mut implied = None;
        let (byte, message) = match (t.get("checksum"), t.get("checksum_byte")) {
            (Some(sv), None) => {
                let s = self.signal("checksum", sv, within)?;
                let Some(byte) = checksum_byte(&s.signal) else {
                    return self.err(
                        sv.span(),
                        format!(
                            "checksum `{}` must be an 8-bit unsigned signal on a byte boundary",
                            s.qualified_name()
                        ),
                    );
                };
                let dbc = self.dbc.expect("a signal was resolved");
                implied = Some(s.message_id.raw());
                (byte, dbc.message_by_id(s.message_id))
            }
            (None, Some(bv)) => {
                let byte = self.integer_in("checksum_byte", bv, 0, 63)? as u8;
                // The data id default comes from the message when exactly one is selected.
                let message = within
                    .filter(|t| t.ids.len() == 1 && t.ids[0].mask == u32::MAX)
                    .and_then(|t| {
                        self.dbc
                            .and_then(|d| d.message_by_id(dbc::MessageId(t.ids[0].value)))
                    });
                (byte, message)
            }
            (Some(_), Some(bv)) => {
                return self.err(
                    bv.span(),
                    "give either `checksum` or `checksum_byte`, not both",
                );
            }
            (None, None) => {
                return self.err(
                    av.span(),
                    format!("action `{name}` needs `checksum` (a signal) or `checksum_byte`"),
                );
            }
        };
        let kind = match t.get("algorithm") {
            Some(v) => {
                let s = self.string("algorithm", v)?;
                match ChecksumKind::from_name(s) {
                    Some(k) => k,
                    None => return self.err(v.span(), format!("unknown algorithm {s:?} (expected \"crc8_j1850\", \"crc8_h2f\", \"xor\")")),
                }
            }
            None => ChecksumKind::Crc8J1850,
        };
        let data_id = match t.get("data_id") {
            Some(v) => {
                // Profile 2 feeds one data id byte.
                let max = if kind == ChecksumKind::Crc8H2f {
                    0xFF
                } else {
                    0xFFFF
                };
                Some(self.integer_in("data_id", v, 0, max)? as u16)
            }
            None => message
                .and_then(|m| self.dbc?.e2e_data_id(m.id))
                .filter(|&id| kind != ChecksumKind::Crc8H2f || id <= 0xFF),
        };
        Ok((
            ChecksumLayout {
                kind,
                byte,
                data_id,
            },
            implied,
        ))
    }
}
