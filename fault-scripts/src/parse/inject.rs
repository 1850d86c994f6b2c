//! Frames the engine sends of its own: `inject` (spoofed messages, optionally with
//! valid E2E) and `babble`.

use can_port::CanFrame;
use dbc::codec::RawValue;

use std::ops::Range;

use super::{Ctx, Res, Table, Value};
use crate::script::*;
use crate::signal::SignalRef;

impl<'s> Ctx<'s> {
    pub(super) fn injection(
        &self,
        t: &mut Table<'_, '_>,
        av: &Value<'_>,
        name: &str,
    ) -> Res<Injection> {
        let babble = name == "babble";
        let period = match t.get("period") {
            Some(v) => Some(self.positive_duration("period", v)?),
            None if babble => {
                return self.err(
                    av.span(),
                    "action `babble` needs `period` (how often the node sends)",
                );
            }
            None => None,
        };
        let frame = if let Some(mv) = t.get("message") {
            let mname = self.string("message", mv)?;
            let m = self.message(mname, mv.span())?;
            let codec = self.codec(m);
            let mut values = Vec::new();
            if let Some(sv) = t.get("signals") {
                let st = self.table("signals", sv)?;
                for (k, v) in st.entries.iter() {
                    let sname = k.get_ref().as_ref();
                    let Some(index) = codec.signal_index(sname) else {
                        return self.err(
                            k.span(),
                            format!("message `{mname}` has no signal `{sname}`"),
                        );
                    };
                    let value = self.number(sname, v)?;
                    let r = SignalRef::new(m, codec.clone(), index).expect("index from the codec");
                    let Some(raw) = r.physical_to_raw(value) else {
                        return self
                            .err(v.span(), format!("`{sname}` = {value} cannot be encoded"));
                    };
                    values.push((index, raw, v.span()));
                }
            }
            let raw: Vec<(usize, RawValue)> = values.iter().map(|(i, r, _)| (*i, *r)).collect();
            let payload = match codec.encode_raw(&raw) {
                Ok(p) => p,
                Err(e) => {
                    return self.err(mv.span(), format!("cannot build message `{mname}`: {e}"));
                }
            };
            let id = CanFrame::make_id(m.id.id(), m.id.is_extended())
                .or_else(|e| self.err(mv.span(), format!("message `{mname}`: {e}")))?;
            self.frame(id, &payload, mv.span())?
        } else {
            let (raw_id, id_span) = match t.get("id") {
                Some(v) => (self.integer("id", v)?, v.span()),
                None if babble => (0, av.span()),
                None => {
                    return self.err(
                        av.span(),
                        "action `inject` needs `message` (a DBC name) or `id` and `data`",
                    );
                }
            };
            let extended = match t.get("extended") {
                Some(v) => Some(self.boolean("extended", v)?),
                None => None,
            };
            let key = self.raw_key(raw_id, extended, id_span.clone())?;
            let id = CanFrame::make_id(key & !EXTENDED_KEY_FLAG, key & EXTENDED_KEY_FLAG != 0)
                .or_else(|e| self.err(id_span.clone(), e.to_string()))?;
            let data = match t.get("data") {
                Some(v) => self.hex_bytes("data", v)?,
                None if babble => vec![0; 8],
                None => {
                    return self.err(
                        av.span(),
                        "action `inject` with `id` needs `data` (hex bytes, e.g. \"DEADBEEF\")",
                    );
                }
            };
            self.frame(id, &data, t.key_span("data").unwrap_or(id_span))?
        };
        // Optional E2E protection of the spoof, located in the injected message.
        let own = Targets {
            ids: vec![IdMatch::exact(frame_key(&frame))],
        };
        let counter = if t.key_span("counter").is_some() || t.key_span("counter_bits").is_some() {
            Some(self.counter(t, av, name, Some(&own))?.0)
        } else {
            if let Some(span) = t.key_span("modulus") {
                return self.err(span, "`modulus` needs `counter` or `counter_bits`");
            }
            None
        };
        let checksum = if t.key_span("checksum").is_some() || t.key_span("checksum_byte").is_some()
        {
            Some(self.checksum(t, av, name, Some(&own))?.0)
        } else {
            None
        };
        Ok(Injection {
            frame,
            period,
            counter,
            checksum,
        })
    }

    pub(super) fn frame(
        &self,
        id: embedded_can::Id,
        data: &[u8],
        span: Range<usize>,
    ) -> Res<CanFrame> {
        let built = if data.len() <= 8 {
            CanFrame::classic(id, data)
        } else {
            CanFrame::fd(id, data, true)
        };
        built.or_else(|e| self.err(span, e.to_string()))
    }

    pub(super) fn hex_bytes(&self, key: &str, v: &Value<'_>) -> Res<Vec<u8>> {
        let text: String = self
            .string(key, v)?
            .chars()
            .filter(|c| !c.is_whitespace())
            .collect();
        if !text.len().is_multiple_of(2) || !text.chars().all(|c| c.is_ascii_hexdigit()) {
            return self.err(
                v.span(),
                format!("`{key}` must be hex bytes like \"DEADBEEF\""),
            );
        }
        if text.len() > 128 {
            return self.err(v.span(), format!("`{key}` holds more than 64 bytes"));
        }
        Ok((0..text.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&text[i..i + 2], 16).expect("checked hex"))
            .collect())
    }
}
