//! Reading and checking a fault script (TOML) against a DBC.
//!
//! The TOML is read into a tree that keeps the byte span of every key and value, then
//! walked here by hand, so every problem, syntax or meaning, is reported at the line
//! and column of the key or value at fault.

use std::collections::HashMap;
use std::ops::Range;
use std::sync::Arc;
use std::time::Duration;

use dbc::Dbc;
use dbc::codec::MessageCodec;
use toml::Spanned;
use toml::de::{DeTable, DeValue};

use crate::script::*;
use crate::time::{DurationTextError, parse_duration};

mod action;
mod check;
mod fault;
mod inject;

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

/// A TOML value with its span in the document.
pub type Value<'i> = Spanned<DeValue<'i>>;
type Res<T> = Result<T, ScriptError>;

struct Ctx<'s> {
    src: &'s str,
    dbc: Option<&'s Dbc>,
    codecs: std::cell::RefCell<HashMap<u32, Arc<MessageCodec>>>,
}

/// A key a caller sets in a fault table that the table itself does not have (a
/// campaign grid point's `start`, `duration` or swept parameter): its value, spanned
/// where errors about it should point in the document.
#[derive(Debug, Clone)]
pub struct Setting<'i> {
    /// The key.
    pub key: String,
    /// The value, as TOML (e.g. from [`DeValue::parse`] of `"20 ms"` or `0.05`), its
    /// span set to where the value comes from in the document.
    pub value: Value<'i>,
}

/// A table being read: remembers which keys were used so the rest can be refused.
struct Table<'t, 'i> {
    entries: &'t DeTable<'i>,
    /// Keys set by the caller, read before the table's own.
    settings: &'t [Setting<'i>],
    span: Range<usize>,
    used: Vec<&'t str>,
}

impl<'t, 'i> Table<'t, 'i> {
    fn new(entries: &'t DeTable<'i>, span: Range<usize>) -> Self {
        Table {
            entries,
            settings: &[],
            span,
            used: Vec::new(),
        }
    }

    fn get(&mut self, key: &str) -> Option<&'t Value<'i>> {
        if let Some(s) = self.settings.iter().find(|s| s.key == key) {
            self.used.push(s.key.as_str());
            return Some(&s.value);
        }
        let (k, v) = self
            .entries
            .iter()
            .find(|(k, _)| k.get_ref().as_ref() == key)?;
        self.used.push(k.get_ref().as_ref());
        Some(v)
    }

    fn key_span(&self, key: &str) -> Option<Range<usize>> {
        if let Some(s) = self.settings.iter().find(|s| s.key == key) {
            return Some(s.value.span());
        }
        self.entries
            .iter()
            .find(|(k, _)| k.get_ref().as_ref() == key)
            .map(|(k, _)| k.span())
    }

    /// The first key (in file order) that was never asked for.
    fn unused(&self) -> Option<(&'t str, Range<usize>)> {
        let settings = self
            .settings
            .iter()
            .map(|s| (s.key.as_str(), s.value.span()));
        self.entries
            .iter()
            .map(|(k, _)| (k.get_ref().as_ref(), k.span()))
            .chain(settings)
            .filter(|(k, _)| !self.used.contains(k))
            .min_by_key(|(_, span)| span.start)
    }
}

/// A script built fault by fault from tables of a TOML document that is not itself a
/// fault script (a campaign file's `[fault]` template with a grid point's values):
/// each fault is read with the parser's own checks, times as exact decimals, and
/// errors are located in that document (give the file with [`ScriptError::in_file`]).
pub struct ScriptBuilder<'s> {
    ctx: Ctx<'s>,
    faults: Vec<Fault>,
    action_spans: Vec<Range<usize>>,
}

impl<'s> ScriptBuilder<'s> {
    /// A builder reading tables of `source`; `dbc` resolves names as for [`parse`].
    pub fn new(source: &'s str, dbc: Option<&'s Dbc>) -> Self {
        ScriptBuilder {
            ctx: Ctx {
                src: source,
                dbc,
                codecs: std::cell::RefCell::new(HashMap::new()),
            },
            faults: Vec::new(),
            action_spans: Vec::new(),
        }
    }

    /// Adds the fault of `table`, a table of the source spanning `span`, as a
    /// `[[fault]]` table would be read, with `settings` read before the table's own
    /// keys; `default_name` names it when it has no `name`.
    pub fn add(
        &mut self,
        table: &DeTable<'_>,
        span: Range<usize>,
        settings: &[Setting<'_>],
        default_name: &str,
    ) -> Result<(), ScriptError> {
        let mut t = Table::new(table, span);
        t.settings = settings;
        let (fault, action_span) =
            self.ctx
                .fault(self.faults.len(), t, &self.faults, Some(default_name))?;
        self.faults.push(fault);
        self.action_spans.push(action_span);
        Ok(())
    }

    /// The script of the faults added so far (checked against each other), seeded
    /// `seed`; the builder is then empty again (it keeps what it resolved in the DBC).
    pub fn finish(&mut self, seed: u64) -> Result<Script, ScriptError> {
        let faults = std::mem::take(&mut self.faults);
        let spans = std::mem::take(&mut self.action_spans);
        self.ctx.check_contradictions(&faults, &spans)?;
        Ok(Script {
            version: LANGUAGE_VERSION,
            seed,
            faults,
        })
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
                    self.fault(index, Table::new(t, item.span()), &faults, None)?;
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
}
