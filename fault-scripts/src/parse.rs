//! Reading and checking a fault script (TOML) against a DBC.
//!
//! The TOML is read into a tree that keeps the byte span of every key and value, then
//! walked here by hand, so every problem, syntax or meaning, is reported at the line
//! and column of the key or value at fault.

use std::collections::HashMap;
use std::ops::Range;
use std::sync::Arc;
use std::time::Duration;

use can_port::CanFrame;
use dbc::codec::{MessageCodec, RawValue};
use dbc::{ByteOrder, Dbc, Message, ValueType};
use toml::Spanned;
use toml::de::{DeTable, DeValue};

use crate::e2e::{ChecksumKind, ChecksumLayout, CounterLayout};
use crate::script::*;
use crate::signal::SignalRef;
use crate::time::{DurationTextError, format_duration, parse_duration};

/// The only language version this crate reads.
pub const LANGUAGE_VERSION: u32 = 1;

/// A problem in a fault script, at a line and column (both 1-based; columns count
/// characters).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}{line}:{column}: {message}", file.as_ref().map(|f| format!("{f}:")).unwrap_or_default())]
pub struct ScriptError {
    /// The script's file name, when the caller gave one.
    pub file: Option<String>,
    /// Line, from 1.
    pub line: u32,
    /// Column in characters, from 1.
    pub column: u32,
    /// What is wrong, naming the key or value.
    pub message: String,
}

impl ScriptError {
    /// The same error, naming the file it came from.
    pub fn in_file(mut self, file: impl Into<String>) -> Self {
        self.file = Some(file.into());
        self
    }
}

/// Reads a script. `dbc` resolves message and signal names; without it only raw ids
/// and byte-level actions are accepted.
pub fn parse(source: &str, dbc: Option<&Dbc>) -> Result<Script, ScriptError> {
    let ctx = Ctx {
        src: source,
        dbc,
        codecs: std::cell::RefCell::new(HashMap::new()),
    };
    let root = DeTable::parse(source).map_err(|e| {
        let at = e.span().map_or(0, |s| s.start);
        ctx.error_at(at, format!("TOML syntax: {}", e.message().trim_end()))
    })?;
    ctx.script(root.get_ref(), root.span())
}

type Value<'i> = Spanned<DeValue<'i>>;
type Res<T> = Result<T, ScriptError>;

struct Ctx<'s> {
    src: &'s str,
    dbc: Option<&'s Dbc>,
    codecs: std::cell::RefCell<HashMap<u32, Arc<MessageCodec>>>,
}

/// A table being read: remembers which keys were used so the rest can be refused.
struct Table<'t, 'i> {
    entries: &'t DeTable<'i>,
    span: Range<usize>,
    used: Vec<&'t str>,
}

impl<'t, 'i> Table<'t, 'i> {
    fn new(entries: &'t DeTable<'i>, span: Range<usize>) -> Self {
        Table {
            entries,
            span,
            used: Vec::new(),
        }
    }

    fn get(&mut self, key: &str) -> Option<&'t Value<'i>> {
        let (k, v) = self
            .entries
            .iter()
            .find(|(k, _)| k.get_ref().as_ref() == key)?;
        self.used.push(k.get_ref().as_ref());
        Some(v)
    }

    fn key_span(&self, key: &str) -> Option<Range<usize>> {
        self.entries
            .iter()
            .find(|(k, _)| k.get_ref().as_ref() == key)
            .map(|(k, _)| k.span())
    }

    /// The first key (in file order) that was never asked for.
    fn unused(&self) -> Option<(&'t str, Range<usize>)> {
        self.entries
            .iter()
            .filter(|(k, _)| !self.used.contains(&k.get_ref().as_ref()))
            .map(|(k, _)| (k.get_ref().as_ref(), k.span()))
            .min_by_key(|(_, span)| span.start)
    }
}

impl<'s> Ctx<'s> {
    fn error_at(&self, offset: usize, message: impl Into<String>) -> ScriptError {
        let mut at = offset.min(self.src.len());
        while !self.src.is_char_boundary(at) {
            at -= 1;
        }
        let before = &self.src[..at];
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |p| p + 1);
        let column = before[line_start..].chars().count() + 1;
        ScriptError {
            file: None,
            line: u32::try_from(line).unwrap_or(u32::MAX),
            column: u32::try_from(column).unwrap_or(u32::MAX),
            message: message.into(),
        }
    }

    fn err<T>(&self, span: Range<usize>, message: impl Into<String>) -> Res<T> {
        Err(self.error_at(span.start, message))
    }

    fn line_of(&self, offset: usize) -> u32 {
        self.error_at(offset, "").line
    }

    // ---------------------------------------------------------------- values

    fn string<'v>(&self, key: &str, v: &'v Value<'_>) -> Res<&'v str> {
        match v.get_ref() {
            DeValue::String(s) => Ok(s.as_ref()),
            other => self.err(
                v.span(),
                format!("`{key}` must be a string, found {}", other.type_str()),
            ),
        }
    }

    fn integer(&self, key: &str, v: &Value<'_>) -> Res<i64> {
        match v.get_ref() {
            DeValue::Integer(i) => i64::from_str_radix(i.as_str(), i.radix())
                .or_else(|_| self.err(v.span(), format!("`{key}`: integer {i} is too large"))),
            other => self.err(
                v.span(),
                format!("`{key}` must be an integer, found {}", other.type_str()),
            ),
        }
    }

    fn integer_in(&self, key: &str, v: &Value<'_>, lo: i64, hi: i64) -> Res<i64> {
        let n = self.integer(key, v)?;
        if n < lo || n > hi {
            return self.err(
                v.span(),
                format!("`{key}` = {n} is out of range {lo}..={hi}"),
            );
        }
        Ok(n)
    }

    fn number(&self, key: &str, v: &Value<'_>) -> Res<f64> {
        let x = match v.get_ref() {
            DeValue::Integer(_) => self.integer(key, v)? as f64,
            DeValue::Float(f) => f.as_str().parse::<f64>().unwrap_or(f64::NAN),
            other => {
                return self.err(
                    v.span(),
                    format!("`{key}` must be a number, found {}", other.type_str()),
                );
            }
        };
        if !x.is_finite() {
            return self.err(v.span(), format!("`{key}` must be a finite number"));
        }
        Ok(x)
    }

    fn probability(&self, key: &str, v: &Value<'_>) -> Res<f64> {
        let p = self.number(key, v)?;
        if !(0.0..=1.0).contains(&p) {
            return self.err(
                v.span(),
                format!("`{key}` = {p} is not a probability in [0, 1]"),
            );
        }
        Ok(p)
    }

    fn duration(&self, key: &str, v: &Value<'_>) -> Res<Duration> {
        let text = match v.get_ref() {
            DeValue::Integer(i) if i.radix() == 10 => i.as_str(),
            DeValue::Float(f) => f.as_str(),
            DeValue::String(s) => s.as_ref(),
            other => {
                return self.err(
                    v.span(),
                    format!(
                        "`{key}` must be a time in seconds (1.5) or with a unit (\"20 ms\"), found {}",
                        other.type_str()
                    ),
                );
            }
        };
        parse_duration(text).or_else(|e| {
            let why = match e {
                DurationTextError::Negative => format!(
                    "negative time `{key}` = {text}: times and durations are never negative"
                ),
                DurationTextError::Malformed => format!(
                    "`{key}` = {text:?} is not a time (write 1.5, \"1.5 s\", \"20 ms\", \"250 us\")"
                ),
                DurationTextError::UnknownUnit => {
                    format!("`{key}` = {text:?}: unknown unit (use s, ms, us or ns)")
                }
                DurationTextError::OutOfRange => {
                    format!("`{key}` = {text} is finer than 1 ns or too large")
                }
            };
            self.err(v.span(), why)
        })
    }

    fn positive_duration(&self, key: &str, v: &Value<'_>) -> Res<Duration> {
        let d = self.duration(key, v)?;
        if d.is_zero() {
            return self.err(v.span(), format!("`{key}` must be longer than zero"));
        }
        Ok(d)
    }

    fn boolean(&self, key: &str, v: &Value<'_>) -> Res<bool> {
        match v.get_ref() {
            DeValue::Boolean(b) => Ok(*b),
            other => self.err(
                v.span(),
                format!("`{key}` must be true or false, found {}", other.type_str()),
            ),
        }
    }

    fn array<'v, 'i>(&self, key: &str, v: &'v Value<'i>) -> Res<&'v [Value<'i>]> {
        match v.get_ref() {
            DeValue::Array(a) => Ok(a),
            other => self.err(
                v.span(),
                format!("`{key}` must be an array, found {}", other.type_str()),
            ),
        }
    }

    fn table<'v, 'i>(&self, key: &str, v: &'v Value<'i>) -> Res<Table<'v, 'i>> {
        match v.get_ref() {
            DeValue::Table(t) => Ok(Table::new(t, v.span())),
            other => self.err(
                v.span(),
                format!("`{key}` must be a table, found {}", other.type_str()),
            ),
        }
    }

    fn refuse_unused(&self, table: &Table<'_, '_>, context: &str) -> Res<()> {
        if let Some((key, span)) = table.unused() {
            return self.err(span, format!("unknown key `{key}` {context}"));
        }
        Ok(())
    }

    // ---------------------------------------------------------------- script

    fn script(&self, root: &DeTable<'_>, span: Range<usize>) -> Res<Script> {
        let mut top = Table::new(root, span);
        let Some(version_value) = top.get("version") else {
            return self.err(0..0, "missing `version = 1` header");
        };
        let version = self.integer("version", version_value)?;
        if version != i64::from(LANGUAGE_VERSION) {
            return self.err(
                version_value.span(),
                format!(
                    "unsupported version {version}: this bench reads version {LANGUAGE_VERSION}"
                ),
            );
        }
        let seed = match top.get("seed") {
            Some(v) => {
                let s = self.integer("seed", v)?;
                if s < 0 {
                    return self.err(v.span(), "`seed` must not be negative");
                }
                s as u64
            }
            None => 0,
        };
        let mut faults = Vec::new();
        let mut action_spans = Vec::new();
        if let Some(list) = top.get("fault") {
            let items = self.array("fault", list)?;
            for (index, item) in items.iter().enumerate() {
                let DeValue::Table(t) = item.get_ref() else {
                    return self.err(item.span(), "each `[[fault]]` must be a table");
                };
                let (fault, action_span) =
                    self.fault(index, Table::new(t, item.span()), &faults)?;
                faults.push(fault);
                action_spans.push(action_span);
            }
        }
        self.refuse_unused(
            &top,
            "at the top level (expected `version`, `seed`, `[[fault]]`)",
        )?;
        self.check_contradictions(&faults, &action_spans)?;
        Ok(Script {
            version: LANGUAGE_VERSION,
            seed,
            faults,
        })
    }

    fn fault(
        &self,
        index: usize,
        mut t: Table<'_, '_>,
        earlier: &[Fault],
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
            None => format!("fault{}", index + 1),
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
    fn targets(&self, t: &mut Table<'_, '_>, action: &str) -> Res<Option<(Targets, Range<usize>)>> {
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

    fn id_match(&self, item: &Value<'_>) -> Res<IdMatch> {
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
    fn raw_key(&self, id: i64, extended: Option<bool>, span: Range<usize>) -> Res<u32> {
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

    fn need_dbc(&self, span: Range<usize>, what: &str) -> Res<&'s Dbc> {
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

    fn message(&self, name: &str, span: Range<usize>) -> Res<&'s Message> {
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

    fn codec(&self, m: &Message) -> Arc<MessageCodec> {
        self.codecs
            .borrow_mut()
            .entry(m.id.raw())
            .or_insert_with(|| Arc::new(MessageCodec::new(m)))
            .clone()
    }

    /// `"Message.Signal"` or a signal name unique among `within` (or the whole DBC).
    fn signal(&self, key: &str, v: &Value<'_>, within: Option<&Targets>) -> Res<SignalRef> {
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

    fn trigger(&self, t: &mut Table<'_, '_>, name: &str) -> Res<Trigger> {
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

    fn condition(&self, v: &Value<'_>) -> Res<Condition> {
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

    // ---------------------------------------------------------------- actions

    fn required<'t, 'i>(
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

    fn bit_op(&self, v: &Value<'_>) -> Res<BitOp> {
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

    fn action(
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
    fn counter(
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
    fn checksum(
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

    fn injection(&self, t: &mut Table<'_, '_>, av: &Value<'_>, name: &str) -> Res<Injection> {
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

    fn frame(&self, id: embedded_can::Id, data: &[u8], span: Range<usize>) -> Res<CanFrame> {
        let built = if data.len() <= 8 {
            CanFrame::classic(id, data)
        } else {
            CanFrame::fd(id, data, true)
        };
        built.or_else(|e| self.err(span, e.to_string()))
    }

    fn hex_bytes(&self, key: &str, v: &Value<'_>) -> Res<Vec<u8>> {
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

    // ---------------------------------------------------------------- contradictions

    fn check_contradictions(&self, faults: &[Fault], action_spans: &[Range<usize>]) -> Res<()> {
        for (j, b) in faults.iter().enumerate() {
            for a in &faults[..j] {
                if !(unconditional(a) && unconditional(b)) {
                    continue;
                }
                let Some(what) = contradiction(&a.action, &b.action) else {
                    continue;
                };
                if a.directions.overlaps(b.directions)
                    && a.targets.overlaps(&b.targets)
                    && a.trigger.window.overlaps(&b.trigger.window)
                {
                    return self.err(
                        action_spans[j].clone(),
                        format!(
                            "fault `{}` contradicts fault `{}` (line {}): {what} on the same frames while both are active",
                            b.name, a.name, a.line
                        ),
                    );
                }
            }
        }
        Ok(())
    }
}

fn unconditional(f: &Fault) -> bool {
    f.trigger.condition.is_none() && f.trigger.every_nth == 1
}

/// Why two actions cannot both apply to one frame, if they cannot.
fn contradiction(a: &Action, b: &Action) -> Option<String> {
    use SignalChange::*;
    match (a, b) {
        (
            Action::Signal {
                signal: sa,
                change: ca,
            },
            Action::Signal {
                signal: sb,
                change: cb,
            },
        ) if sa == sb
            && matches!(ca, Set(_) | Freeze | Invalid(_))
            && matches!(cb, Set(_) | Freeze | Invalid(_))
            && ca != cb =>
        {
            Some(format!(
                "both replace signal `{}` with different values",
                sa.qualified_name()
            ))
        }
        (
            Action::Counter {
                counter: la,
                change: ca,
            },
            Action::Counter {
                counter: lb,
                change: cb,
            },
        ) if la.start_bit == lb.start_bit && ca != cb => {
            Some("both change the same alive counter differently".to_string())
        }
        (Action::ChecksumBreak { layout: la, .. }, Action::ChecksumRecompute { layout: lb })
        | (Action::ChecksumRecompute { layout: la }, Action::ChecksumBreak { layout: lb, .. })
            if la.byte == lb.byte =>
        {
            Some(format!(
                "one breaks and one recomputes the checksum in byte {}",
                la.byte
            ))
        }
        (
            Action::Dlc {
                op: BitOp::Set,
                value: va,
            },
            Action::Dlc {
                op: BitOp::Set,
                value: vb,
            },
        ) if va != vb => Some(format!("both set the DLC, to {va} and to {vb}")),
        (
            Action::Id {
                op: BitOp::Set,
                value: va,
            },
            Action::Id {
                op: BitOp::Set,
                value: vb,
            },
        ) if va != vb => Some(format!("both set the id, to {va:#X} and to {vb:#X}")),
        _ => None,
    }
}

/// A counter signal's bits as an Intel range: Intel signals, or Motorola ones that
/// stay within one byte (where both orders name the same bits).
fn intel_bits(s: &dbc::Signal) -> Option<(u16, u8)> {
    if s.value_type != ValueType::Unsigned || s.size == 0 || s.size > 16 {
        return None;
    }
    let start = match s.byte_order {
        ByteOrder::LittleEndian => s.start_bit,
        ByteOrder::BigEndian => {
            // Motorola start bit is the MSB; within one byte the LSB is start - size + 1.
            let lsb = s.start_bit.checked_sub(s.size - 1)?;
            if lsb / 8 != s.start_bit / 8 {
                return None;
            }
            lsb
        }
    };
    if start + s.size > 512 {
        return None;
    }
    Some((start as u16, s.size as u8))
}

/// The byte index of an 8-bit, byte-aligned checksum signal.
fn checksum_byte(s: &dbc::Signal) -> Option<u8> {
    if s.size != 8 || s.value_type != ValueType::Unsigned {
        return None;
    }
    let byte = match s.byte_order {
        ByteOrder::LittleEndian if s.start_bit.is_multiple_of(8) => s.start_bit / 8,
        ByteOrder::BigEndian if s.start_bit % 8 == 7 => s.start_bit / 8,
        _ => return None,
    };
    u8::try_from(byte).ok().filter(|&b| b < 64)
}

/// The candidate closest to `name` by edit distance, when it is close enough to help.
fn closest<'a>(name: &str, candidates: impl Iterator<Item = &'a str>) -> Option<&'a str> {
    let limit = (name.chars().count() / 3).max(2);
    candidates
        .map(|c| {
            (
                edit_distance(&name.to_ascii_lowercase(), &c.to_ascii_lowercase()),
                c,
            )
        })
        .filter(|(d, _)| *d <= limit)
        .min_by_key(|(d, _)| *d)
        .map(|(_, c)| c)
}

fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let cur = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != cb)).min(row[j] + 1).min(cur + 1);
            prev = cur;
        }
    }
    row[b.len()]
}
