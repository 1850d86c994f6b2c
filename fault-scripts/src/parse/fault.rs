//! A fault's frame: the fault table itself, its targets (messages, ids, signals) and
//! its trigger (window, condition, every n-th).

use std::sync::Arc;
use std::time::Duration;

use dbc::codec::MessageCodec;
use dbc::{Dbc, Message};

use std::ops::Range;

use toml::de::DeValue;

use super::{Ctx, Res, Table, Value};
use crate::script::*;
use crate::signal::SignalRef;
use crate::time::format_duration;

use super::check::closest;

impl<'s> Ctx<'s> {
    pub(super) fn fault(
        &self,
        index: usize,
        mut t: Table<'_, '_>,
        earlier: &[Fault],
        default_name: Option<&str>,
    ) -> Res<(Fault, Range<usize>)> {
        let header = t.span.clone();
        let name = match t.get("name") {
            Some(v) => {
                let n = self.string("name", v)?;
                if n.trim().is_empty() {
                    return self.err(v.span(), "`name` must not be empty");
                }
                if let Some(f) = earlier.iter().find(|f| f.name == n) {
                    return self.err(
                        v.span(),
                        format!(
                            "fault name `{n}` is already used by the fault on line {}",
                            f.line
                        ),
                    );
                }
                n.to_string()
            }
            None => match default_name {
                Some(n) => n.to_string(),
                None => format!("fault{}", index + 1),
            },
        };
        let Some(action_value) = t.get("action") else {
            return self.err(header, format!("fault `{name}` has no `action`"));
        };
        let action_name = self.string("action", action_value)?;
        let directions = match t.get("direction") {
            Some(v) => {
                let text = self.string("direction", v)?;
                match text.trim().to_ascii_uppercase().replace(' ', "").as_str() {
                    "B1->B2" => Directions::B1ToB2,
                    "B2->B1" => Directions::B2ToB1,
                    "BOTH" | "B1<->B2" | "B2<->B1" => Directions::Both,
                    _ => {
                        return self.err(
                            v.span(),
                            format!("unknown direction {text:?} (expected \"B1->B2\", \"B2->B1\" or \"both\")"),
                        );
                    }
                }
            }
            None => Directions::Both,
        };
        let selected = self.targets(&mut t, action_name)?;
        let trigger = self.trigger(&mut t, &name)?;
        let (action, mut implied) =
            self.action(action_name, action_value, &mut t, &selected, &name)?;
        // A frame-level action may name a signal as its target: the message carrying it.
        if !t.used.contains(&"signal")
            && !matches!(action, Action::Cut | Action::Inject(_))
            && let Some(sv) = t.get("signal")
        {
            if let Some((_, span)) = &selected {
                return self.err(
                    span.clone(),
                    "give either `messages` or `signal` as the target, not both",
                );
            }
            implied = Some(self.signal("signal", sv, None)?.message_id.raw());
        }

        // The targets an action implies (a signal names its message).
        let targets = match (&action, &selected) {
            (Action::Cut, Some((_, span))) => {
                return self.err(
                    span.clone(),
                    "`cut` removes every frame through the connector; select messages with `action = \"drop\"`",
                );
            }
            (Action::Inject(_), Some((_, span))) => {
                return self.err(
                    span.clone(),
                    "`inject` and `babble` send frames; they do not select any (name the frame with `message` or `id`)",
                );
            }
            (Action::Inject(_), None) => Targets::default(),
            (_, Some((t, _))) => t.clone(),
            (_, None) => match implied {
                Some(key) => Targets {
                    ids: vec![IdMatch::exact(key)],
                },
                None => Targets::default(),
            },
        };
        if let (Action::Inject(_), true) = (&action, trigger.every_nth != 1) {
            let span = t.key_span("every_nth").unwrap_or(header.clone());
            return self.err(
                span,
                "`every_nth` counts frames; an injection has none to count",
            );
        }
        self.refuse_unused(&t, &format!("in fault `{name}` (action `{action_name}`)"))?;
        let fault = Fault {
            name,
            line: self.line_of(header.start),
            directions,
            targets,
            action,
            trigger,
        };
        Ok((fault, action_value.span()))
    }

    // ---------------------------------------------------------------- targets

    /// `messages = [...]` or `message = ...`: the selected frames and the key's span.
    pub(super) fn targets(
        &self,
        t: &mut Table<'_, '_>,
        action: &str,
    ) -> Res<Option<(Targets, Range<usize>)>> {
        // `message = X` is short for `messages = [X]`, except for injections, where it
        // names the frame sent.
        let injects = matches!(action, "inject" | "babble");
        if !injects && let Some(one) = t.get("message") {
            if let Some(span) = t.key_span("messages") {
                return self.err(span, "give either `message` or `messages`, not both");
            }
            let ids = vec![self.id_match(one)?];
            let span = t.key_span("message").unwrap_or(one.span());
            return Ok(Some((Targets { ids }, span)));
        }
        let Some(list) = t.get("messages") else {
            return Ok(None);
        };
        let items = self.array("messages", list)?;
        if items.is_empty() {
            return self.err(
                list.span(),
                "`messages` is empty: leave it out to select every frame",
            );
        }
        let mut ids = Vec::with_capacity(items.len());
        for item in items {
            ids.push(self.id_match(item)?);
        }
        Ok(Some((
            Targets { ids },
            t.key_span("messages").unwrap_or(list.span()),
        )))
    }

    pub(super) fn id_match(&self, item: &Value<'_>) -> Res<IdMatch> {
        match item.get_ref() {
            DeValue::String(name) => {
                let m = self.message(name, item.span())?;
                Ok(IdMatch::exact(m.id.raw()))
            }
            DeValue::Integer(_) => {
                let id = self.integer("messages", item)?;
                Ok(IdMatch::exact(self.raw_key(id, None, item.span())?))
            }
            DeValue::Table(_) => {
                let mut t = self.table("messages", item)?;
                let Some(idv) = t.get("id") else {
                    return self.err(
                        item.span(),
                        "an id selector needs `id` (and optionally `mask`, `extended`)",
                    );
                };
                let id = self.integer("id", idv)?;
                let extended = match t.get("extended") {
                    Some(v) => Some(self.boolean("extended", v)?),
                    None => None,
                };
                let key = self.raw_key(id, extended, idv.span())?;
                let id_bits = if key & EXTENDED_KEY_FLAG != 0 {
                    0x1FFF_FFFF
                } else {
                    0x7FF
                };
                let mask = match t.get("mask") {
                    Some(v) => {
                        let m = self.integer("mask", v)?;
                        if m < 0 || m as u64 > u64::from(id_bits) {
                            return self.err(
                                v.span(),
                                format!(
                                    "`mask` = {m:#X} has bits outside the id (at most {id_bits:#X})"
                                ),
                            );
                        }
                        m as u32
                    }
                    None => id_bits,
                };
                self.refuse_unused(&t, "in an id selector (expected `id`, `mask`, `extended`)")?;
                let mask = mask | EXTENDED_KEY_FLAG;
                Ok(IdMatch {
                    value: key & mask,
                    mask,
                })
            }
            other => self.err(
                item.span(),
                format!(
                    "a message is a DBC name, an id or {{ id, mask }}, found {}",
                    other.type_str()
                ),
            ),
        }
    }

    /// A raw id as a frame key; ids above 0x7FF are extended unless told otherwise.
    pub(super) fn raw_key(&self, id: i64, extended: Option<bool>, span: Range<usize>) -> Res<u32> {
        if id < 0 {
            return self.err(span, format!("id {id} is negative"));
        }
        let extended = extended.unwrap_or(id > 0x7FF);
        let limit = if extended { 0x1FFF_FFFF } else { 0x7FF };
        if id > limit {
            return self.err(
                span,
                format!(
                    "id {id:#X} does not fit a {} id",
                    if extended {
                        "29-bit extended"
                    } else {
                        "11-bit standard"
                    }
                ),
            );
        }
        Ok(id as u32 | if extended { EXTENDED_KEY_FLAG } else { 0 })
    }

    pub(super) fn need_dbc(&self, span: Range<usize>, what: &str) -> Res<&'s Dbc> {
        match self.dbc {
            Some(d) => Ok(d),
            None => self.err(
                span,
                format!(
                    "{what} needs a DBC to resolve names; load the script with a DBC or use raw ids"
                ),
            ),
        }
    }

    pub(super) fn message(&self, name: &str, span: Range<usize>) -> Res<&'s Message> {
        let dbc = self.need_dbc(span.clone(), &format!("message `{name}`"))?;
        match dbc.message_by_name(name) {
            Some(m) => Ok(m),
            None => {
                let hint = closest(name, dbc.messages.iter().map(|m| m.name.as_str()))
                    .map(|c| format!(" (did you mean `{c}`?)"))
                    .unwrap_or_default();
                self.err(span, format!("unknown message `{name}` in this DBC{hint}"))
            }
        }
    }

    pub(super) fn codec(&self, m: &Message) -> Arc<MessageCodec> {
        self.codecs
            .borrow_mut()
            .entry(m.id.raw())
            .or_insert_with(|| Arc::new(MessageCodec::new(m)))
            .clone()
    }

    /// `"Message.Signal"` or a signal name unique among `within` (or the whole DBC).
    pub(super) fn signal(
        &self,
        key: &str,
        v: &Value<'_>,
        within: Option<&Targets>,
    ) -> Res<SignalRef> {
        let text = self.string(key, v)?;
        let span = v.span();
        let dbc = self.need_dbc(span.clone(), &format!("signal `{text}`"))?;
        let (message, index) = if let Some((m, s)) = text.split_once('.') {
            let message = self.message(m, span.clone())?;
            match message.signals.iter().position(|x| x.name == s) {
                Some(i) => (message, i),
                None => {
                    let hint = closest(s, message.signals.iter().map(|x| x.name.as_str()))
                        .map(|c| format!(" (did you mean `{c}`?)"))
                        .unwrap_or_default();
                    return self.err(span, format!("message `{m}` has no signal `{s}`{hint}"));
                }
            }
        } else {
            let found: Vec<(&Message, usize)> = dbc
                .messages
                .iter()
                .filter(|m| within.is_none_or(|t| t.matches(m.id.raw())))
                .filter_map(|m| {
                    m.signals
                        .iter()
                        .position(|x| x.name == text)
                        .map(|i| (m, i))
                })
                .collect();
            match found.as_slice() {
                [one] => *one,
                [] => {
                    let all = dbc
                        .messages
                        .iter()
                        .flat_map(|m| m.signals.iter().map(|s| s.name.as_str()));
                    let hint = closest(text, all)
                        .map(|c| format!(" (did you mean `{c}`?)"))
                        .unwrap_or_default();
                    let scope = if within.is_some() {
                        "the selected messages"
                    } else {
                        "this DBC"
                    };
                    return self.err(span, format!("unknown signal `{text}` in {scope}{hint}"));
                }
                many => {
                    let names: Vec<String> =
                        many.iter().map(|(m, _)| format!("`{}`", m.name)).collect();
                    return self.err(
                        span,
                        format!(
                            "signal `{text}` is in several messages ({}); write `Message.{text}`",
                            names.join(", ")
                        ),
                    );
                }
            }
        };
        if let Some(t) = within
            && !t.matches(message.id.raw())
        {
            return self.err(
                span,
                format!(
                    "signal `{text}` is in message `{}`, which `messages` does not select",
                    message.name
                ),
            );
        }
        let r = SignalRef::new(message, self.codec(message), index).expect("index found above");
        if let Some(problem) = r.problem() {
            return self.err(
                span,
                format!("signal `{text}` cannot be decoded: {problem}"),
            );
        }
        Ok(r)
    }

    // ---------------------------------------------------------------- trigger

    pub(super) fn trigger(&self, t: &mut Table<'_, '_>, name: &str) -> Res<Trigger> {
        let start = match t.get("start") {
            Some(v) => self.duration("start", v)?,
            None => Duration::ZERO,
        };
        let duration = match t.get("duration") {
            Some(v) => Some(self.positive_duration("duration", v)?),
            None => None,
        };
        let repeat = match t.get("repeat_every") {
            Some(v) => {
                let period = self.positive_duration("repeat_every", v)?;
                let Some(d) = duration else {
                    return self.err(
                        v.span(),
                        format!("fault `{name}`: `repeat_every` needs a `duration`"),
                    );
                };
                if d > period {
                    return self.err(
                        v.span(),
                        format!(
                            "`repeat_every` = {} is shorter than `duration` = {}: occurrences would overlap",
                            format_duration(period),
                            format_duration(d)
                        ),
                    );
                }
                let count = match t.get("repeat_count") {
                    Some(c) => {
                        Some(self.integer_in("repeat_count", c, 1, i64::from(u32::MAX))? as u32)
                    }
                    None => None,
                };
                Some((period, count))
            }
            None => {
                if let Some(span) = t.key_span("repeat_count") {
                    return self.err(span, "`repeat_count` needs `repeat_every`");
                }
                None
            }
        };
        let every_nth = match t.get("every_nth") {
            Some(v) => self.integer_in("every_nth", v, 1, i64::from(u32::MAX))? as u32,
            None => 1,
        };
        let condition = match t.get("when") {
            Some(v) => Some(self.condition(v)?),
            None => None,
        };
        Ok(Trigger {
            window: Window {
                start,
                duration,
                repeat,
            },
            condition,
            every_nth,
        })
    }

    pub(super) fn condition(&self, v: &Value<'_>) -> Res<Condition> {
        let mut t = self.table("when", v)?;
        let Some(sv) = t.get("signal") else {
            return self.err(
                v.span(),
                "`when` needs a `signal` (and `above` and/or `below`)",
            );
        };
        let signal = self.signal("signal", sv, None)?;
        let above = match t.get("above") {
            Some(a) => Some(self.number("above", a)?),
            None => None,
        };
        let below = match t.get("below") {
            Some(b) => Some(self.number("below", b)?),
            None => None,
        };
        match (above, below) {
            (None, None) => return self.err(v.span(), "`when` needs `above` and/or `below`"),
            (Some(a), Some(b)) if a >= b => {
                return self.err(
                    v.span(),
                    format!("`when` can never hold: above {a} and below {b}"),
                );
            }
            _ => {}
        }
        self.refuse_unused(&t, "in `when` (expected `signal`, `above`, `below`)")?;
        Ok(Condition {
            signal,
            above,
            below,
        })
    }
}
