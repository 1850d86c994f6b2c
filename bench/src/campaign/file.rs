//! The campaign file: a maneuver, one fault template, a grid and thresholds.
//!
//! `[fault]` is one fault-scripts `[[fault]]` table without its window: every key the
//! fault language knows is accepted (`action`, its parameters, `messages`, `signal`,
//! `when`, ...), and nothing here knows what an action means. For each grid point the
//! template is rendered back to fault-script TOML, with the point's `start`,
//! `duration` and swept parameter appended, and read by [`fault_scripts::parse`]
//! against the rig's DBC; the parser's checks are the campaign's checks.
//!
//! Each template value is copied from the campaign file byte for byte, and the
//! rendered script keeps a map from its bytes back to the campaign's, so an error the
//! parser reports at a line and column of the script is reported at the line and
//! column of the campaign file where that text came from (an error in a swept value
//! points at its grid axis and names the grid point). A value whose text does not
//! read back as itself (dotted keys, a `[fault.when]` sub-table) is rendered from its
//! parsed form instead; its errors point at where it starts.
//!
//! `[[extra_fault]]` tables (optional) are whole fault-script faults added to every
//! run after the swept one, with their own window (default: the whole run), e.g. a
//! `checksum_recompute` so that a corrupted signal passes the receiver's E2E check.
//!
//! `[grid]` has up to three axes, run in this order (the first outer, the last inner):
//! `start` and `duration` (seconds) and at most one more key, the name of a numeric
//! parameter of the fault (`delay`, `probability`, `value`, ...). Each axis is a number
//! (fixed), an increasing array of numbers, or `{ from, to, step }` (inclusive).
//! Without `start` the fault starts at 0, without `duration` it lasts to the end of the
//! run.

use std::collections::BTreeMap;
use std::ops::Range;
use std::time::Duration;

use anyhow::Result;
use fault_scripts::{Script, ScriptError};
use serde::Deserialize;
use toml::Spanned;

/// Most grid points of a campaign, all axes together (the limit of one axis, too).
const MAX_GRID_POINTS: usize = 1_000_000;

/// Template keys the campaign sets itself.
const WINDOW_KEYS: [&str; 2] = ["start", "duration"];
/// Template keys that name things rather than quantities; they cannot be swept.
const NOT_SWEEPABLE: [&str; 6] = [
    "name",
    "direction",
    "messages",
    "message",
    "action",
    "signal",
];

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CampaignFile {
    name: String,
    #[serde(default)]
    maneuver: Option<Spanned<String>>,
    #[serde(default = "default_seed")]
    seed: Spanned<u64>,
    #[serde(default = "default_period_us")]
    period_us: Spanned<u64>,
    fault: FaultTable,
    #[serde(default)]
    extra_fault: Vec<FaultTable>,
    #[serde(default)]
    grid: BTreeMap<Spanned<String>, Spanned<toml::Value>>,
    #[serde(default)]
    thresholds: Thresholds,
}

/// A fault-script `[[fault]]` table as written, each key and value with its span.
type FaultTable = BTreeMap<Spanned<String>, Spanned<toml::Value>>;

fn default_seed() -> Spanned<u64> {
    Spanned::new(0..0, 0)
}

fn default_period_us() -> Spanned<u64> {
    Spanned::new(0..0, 1000)
}

/// Thresholds in percent of performance loss against the fault-free run.
#[derive(Deserialize, Clone, Copy, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub(super) struct Threshold {
    pub(super) warning_pct: f64,
    pub(super) error_pct: f64,
}

/// Default thresholds: warning at 5 %, error at 20 % loss (the paper omits its own).
const DEFAULT_THRESHOLD: Threshold = Threshold {
    warning_pct: 5.0,
    error_pct: 20.0,
};

fn default_threshold() -> Spanned<Threshold> {
    Spanned::new(0..0, DEFAULT_THRESHOLD)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Thresholds {
    #[serde(default = "default_threshold")]
    max_yaw_rate: Spanned<Threshold>,
    #[serde(default = "default_threshold")]
    max_sideslip: Spanned<Threshold>,
    #[serde(default = "default_threshold")]
    min_sideslip: Spanned<Threshold>,
    #[serde(default = "default_threshold")]
    max_lateral_acceleration: Spanned<Threshold>,
}

impl Default for Thresholds {
    fn default() -> Self {
        Thresholds {
            max_yaw_rate: default_threshold(),
            max_sideslip: default_threshold(),
            min_sideslip: default_threshold(),
            max_lateral_acceleration: default_threshold(),
        }
    }
}

/// One grid axis: its values as the outputs name them and as the script gets them.
#[derive(Debug, Clone)]
pub(super) struct Axis {
    /// Column name in results.csv and the maps: `start_s`, `duration_s` or the key.
    pub(super) column: String,
    /// Value labels, one per point (`1.000`; empty: the fault lasts to the end).
    pub(super) labels: Vec<String>,
    /// The script text of each value (`None`: the key is left out).
    script_values: Vec<Option<String>>,
    /// The key in the fault script.
    key: String,
    /// Where the axis is in the campaign file (for errors at a grid point).
    span: usize,
}

impl Axis {
    /// Whether the axis has more than one value.
    pub(super) fn is_swept(&self) -> bool {
        self.labels.len() > 1
    }

    /// Number of values.
    pub(super) fn len(&self) -> usize {
        self.labels.len()
    }
}

/// One grid point: an index into each axis (start, duration, parameter).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct FaultPoint {
    pub(super) at: [usize; 3],
}

/// A checked campaign: every grid point's script is parsed.
pub(super) struct Campaign {
    pub(super) name: String,
    pub(super) maneuver: Option<String>,
    pub(super) seed: u64,
    pub(super) period: Duration,
    pub(super) fault_name: String,
    pub(super) action: String,
    /// start, duration and (when swept) the parameter; the parameter axis of a campaign
    /// without one has one empty label.
    pub(super) axes: Vec<Axis>,
    pub(super) thresholds: [Threshold; 4],
    /// Points in fault order with their scripts.
    pub(super) faults: Vec<(FaultPoint, Script)>,
}

impl Campaign {
    /// The swept parameter's axis, if the grid has one.
    pub(super) fn parameter(&self) -> Option<&Axis> {
        self.axes.get(2)
    }

    /// `start 1.000 s, duration 0.050 s, delay 0.02` for a point.
    pub(super) fn describe(&self, p: FaultPoint) -> String {
        describe(&self.axes, p)
    }
}

fn describe(axes: &[Axis], p: FaultPoint) -> String {
    let mut parts = Vec::new();
    for (axis, &i) in axes.iter().zip(&p.at) {
        let label = &axis.labels[i];
        parts.push(match axis.column.as_str() {
            "start_s" => format!("start {label} s"),
            "duration_s" if label.is_empty() => "to the end".to_string(),
            "duration_s" => format!("duration {label} s"),
            _ => format!("{} {label}", axis.key),
        });
    }
    parts.join(", ")
}

/// `file:line:col: message` for a byte offset into `text` (main adds the one `error: `).
pub(super) fn located(file: &str, text: &str, offset: usize, message: &str) -> anyhow::Error {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    anyhow::anyhow!("{file}:{line}:{column}: {message}")
}

/// Whole nanoseconds of a time in seconds, if it is one.
fn seconds_to_ns(s: f64) -> Option<u64> {
    (s.is_finite() && (0.0..1e6).contains(&s)).then(|| (s * 1e9).round() as u64)
}

fn as_number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Integer(i) => Some(*i as f64),
        toml::Value::Float(f) => Some(*f),
        _ => None,
    }
}

/// An axis as written: one number, an array of numbers, or `{ from, to, step }`.
enum AxisSpec {
    Values(Vec<toml::Value>),
    Range {
        from: toml::Value,
        to: toml::Value,
        step: toml::Value,
    },
}

fn axis_spec(key: &str, v: &toml::Value) -> Result<AxisSpec, String> {
    let need = || {
        format!(
            "grid.{key} must be a number, an array of numbers or {{ from = .., to = .., step = .. }}"
        )
    };
    match v {
        toml::Value::Integer(_) | toml::Value::Float(_) => Ok(AxisSpec::Values(vec![v.clone()])),
        toml::Value::Array(items) => {
            if items.is_empty() || items.iter().any(|i| as_number(i).is_none()) {
                return Err(need());
            }
            Ok(AxisSpec::Values(items.clone()))
        }
        toml::Value::Table(t) => {
            if let Some(k) = t
                .keys()
                .find(|k| !["from", "to", "step"].contains(&k.as_str()))
            {
                return Err(format!(
                    "grid.{key}: unknown key `{k}` (expected from, to, step)"
                ));
            }
            let get = |k: &str| {
                t.get(k)
                    .filter(|v| as_number(v).is_some())
                    .cloned()
                    .ok_or_else(|| format!("grid.{key}.{k} must be a number"))
            };
            Ok(AxisSpec::Range {
                from: get("from")?,
                to: get("to")?,
                step: get("step")?,
            })
        }
        _ => Err(need()),
    }
}

/// Fewest decimals (at least 3, at most 9) that show every time exactly.
fn time_decimals(ns: &[u64]) -> usize {
    (3..=9)
        .find(|&d| ns.iter().all(|v| v % 10u64.pow(9 - d as u32) == 0))
        .unwrap_or(9)
}

/// A time axis (`start` or `duration`), computed in whole nanoseconds so that 1.0..2.3
/// step 0.01 has exactly 131 points.
fn time_axis(key: &str, v: &Spanned<toml::Value>, positive: bool) -> Result<Vec<u64>, String> {
    let secs = |x: &toml::Value, what: &str| {
        as_number(x)
            .and_then(seconds_to_ns)
            .ok_or_else(|| format!("grid.{key}{what}: times must be finite, non-negative seconds"))
    };
    let points = match axis_spec(key, v.get_ref())? {
        AxisSpec::Values(values) => {
            let mut out = Vec::with_capacity(values.len());
            for x in &values {
                out.push(secs(x, "")?);
            }
            if out.windows(2).any(|w| w[1] <= w[0]) {
                return Err(format!("grid.{key}: the values must increase"));
            }
            out
        }
        AxisSpec::Range { from, to, step } => {
            let (from_ns, to_ns, step_ns) = (
                secs(&from, ".from")?,
                secs(&to, ".to")?,
                secs(&step, ".step")?,
            );
            if step_ns == 0 {
                return Err(format!("grid.{key}.step must be positive"));
            }
            if to_ns < from_ns {
                return Err(format!("grid.{key}: to ({to} s) is before from ({from} s)"));
            }
            let count = (to_ns - from_ns) / step_ns + 1;
            if count > 1_000_000 {
                return Err(format!("grid.{key} has {count} points (limit 1000000)"));
            }
            (0..count).map(|k| from_ns + k * step_ns).collect()
        }
    };
    if positive && points.contains(&0) {
        return Err(format!("grid.{key}: a duration must be positive"));
    }
    Ok(points)
}

/// A float as a TOML float literal, rounded to 1e-9 (the grid's resolution; a value
/// like 0.030000000000000002 would otherwise read as "finer than 1 ns").
fn float_text(v: f64) -> String {
    let r = (v * 1e9).round() / 1e9;
    let r = if r == 0.0 { 0.0 } else { r };
    let s = format!("{r}");
    if s.contains(['.', 'e', 'E', 'n', 'i']) {
        s
    } else {
        s + ".0"
    }
}

/// The swept parameter's values as script text: integers when every number of the
/// axis is written as one (`copies`, `count` need integers), floats otherwise.
fn parameter_axis(key: &str, v: &Spanned<toml::Value>) -> Result<Vec<String>, String> {
    let spec = axis_spec(key, v.get_ref())?;
    let all_integers = match &spec {
        AxisSpec::Values(values) => values.iter().all(toml::Value::is_integer),
        AxisSpec::Range { from, to, step } => {
            from.is_integer() && to.is_integer() && step.is_integer()
        }
    };
    let texts: Vec<String> = match spec {
        AxisSpec::Values(values) => {
            let nums: Vec<f64> = values.iter().filter_map(as_number).collect();
            if nums.windows(2).any(|w| w[1] <= w[0]) {
                return Err(format!("grid.{key}: the values must increase"));
            }
            if nums.iter().any(|x| !x.is_finite()) {
                return Err(format!("grid.{key}: the values must be finite"));
            }
            values
                .iter()
                .map(|x| match x {
                    toml::Value::Integer(i) => i.to_string(),
                    other => float_text(as_number(other).unwrap_or(0.0)),
                })
                .collect()
        }
        AxisSpec::Range { from, to, step } if all_integers => {
            let (Some(from), Some(to), Some(step)) =
                (from.as_integer(), to.as_integer(), step.as_integer())
            else {
                return Err(format!("grid.{key}: from, to and step must be integers"));
            };
            if step <= 0 {
                return Err(format!("grid.{key}.step must be positive"));
            }
            if to < from {
                return Err(format!("grid.{key}: to ({to}) is before from ({from})"));
            }
            let count = (to - from) / step + 1;
            if count > 1_000_000 {
                return Err(format!("grid.{key} has {count} points (limit 1000000)"));
            }
            (0..count).map(|k| (from + k * step).to_string()).collect()
        }
        AxisSpec::Range { from, to, step } => {
            let (from, to, step) = (
                as_number(&from).unwrap_or(f64::NAN),
                as_number(&to).unwrap_or(f64::NAN),
                as_number(&step).unwrap_or(f64::NAN),
            );
            if !(from.is_finite() && to.is_finite() && step.is_finite()) {
                return Err(format!("grid.{key}: from, to and step must be finite"));
            }
            if step <= 0.0 {
                return Err(format!("grid.{key}.step must be positive"));
            }
            if to < from {
                return Err(format!("grid.{key}: to ({to}) is before from ({from})"));
            }
            // The last point counts when it is within rounding of `to`.
            let count = ((to - from) / step + 1e-9).floor() + 1.0;
            if count > 1e6 {
                return Err(format!("grid.{key} has {count} points (limit 1000000)"));
            }
            (0..count as u64)
                .map(|k| float_text(from + k as f64 * step))
                .collect()
        }
    };
    Ok(texts)
}

fn check_threshold(file: &str, text: &str, key: &str, t: &Spanned<Threshold>) -> Result<Threshold> {
    let v = *t.get_ref();
    if !(v.warning_pct.is_finite() && v.error_pct.is_finite())
        || v.warning_pct < 0.0
        || v.error_pct < v.warning_pct
    {
        return Err(located(
            file,
            text,
            t.span().start,
            &format!(
                "thresholds.{key}: need 0 <= warning_pct <= error_pct, found warning_pct {} \
                 error_pct {}",
                v.warning_pct, v.error_pct
            ),
        ));
    }
    Ok(v)
}

/// A piece of the rendered script and where it came from in the campaign file.
struct Segment {
    /// Byte range in the script.
    script: Range<usize>,
    /// Byte offset in the campaign file of the segment's first byte.
    campaign: usize,
    /// Whether the script bytes are the campaign's bytes (so offsets inside map 1:1).
    verbatim: bool,
}

/// One `[fault]` entry, in source order.
struct Entry {
    /// The key as it goes into the script.
    key: String,
    key_offset: usize,
    /// The value's script text.
    value: String,
    value_offset: usize,
    /// Whether `value` is the campaign's own text (it is unless re-parsing it gave
    /// another value, as for a `[fault.when]` sub-table).
    verbatim: bool,
}

/// The template and the grid, ready to render one script per point.
struct Table {
    entries: Vec<Entry>,
    /// Offset of the table's header, for errors that belong to the whole table.
    header: usize,
    /// The fault's name when the table gives none.
    default_name: String,
}

/// The swept fault and the extra faults, ready to render one script per point.
struct Template {
    fault: Table,
    extras: Vec<Table>,
    seed: u64,
}

fn is_bare_key(k: &str) -> bool {
    !k.is_empty()
        && k.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

/// Whether `text` reads as the TOML value `v`.
fn reads_as(text: &str, v: &toml::Value) -> bool {
    #[derive(Deserialize)]
    struct One {
        v: toml::Value,
    }
    toml::from_str::<One>(&format!("v = {text}\n")).is_ok_and(|one| one.v == *v)
}

impl Template {
    /// The script of one point and the map back to the campaign file.
    /// The script of one point (the swept fault first, then the extra faults, so they
    /// act after it) and the map back to the campaign file.
    fn render(&self, axes: &[Axis], p: FaultPoint) -> (String, Vec<Segment>) {
        let mut s = format!("version = 1\nseed = {}\n", self.seed);
        let mut segments = Vec::new();
        for (k, table) in std::iter::once(&self.fault).chain(&self.extras).enumerate() {
            push_line(&mut s, &mut segments, &[("[[fault]]", table.header, false)]);
            for e in &table.entries {
                // Key and value map separately; the value byte for byte when verbatim.
                push_line(
                    &mut s,
                    &mut segments,
                    &[
                        (&e.key, e.key_offset, false),
                        (" = ", e.value_offset, false),
                        (&e.value, e.value_offset, e.verbatim),
                    ],
                );
            }
            if !table.entries.iter().any(|e| e.key == "name") {
                let name = toml::Value::String(table.default_name.clone());
                let line = format!("name = {name}");
                push_line(&mut s, &mut segments, &[(&line, table.header, false)]);
            }
            if k == 0 {
                for (axis, &i) in axes.iter().zip(&p.at) {
                    if let Some(value) = &axis.script_values[i] {
                        let line = format!("{} = {value}", axis.key);
                        push_line(&mut s, &mut segments, &[(&line, axis.span, false)]);
                    }
                }
            }
        }
        (s, segments)
    }
}

/// Appends one script line made of `(text, campaign offset, verbatim)` pieces.
fn push_line(s: &mut String, segments: &mut Vec<Segment>, pieces: &[(&str, usize, bool)]) {
    for &(text, campaign, verbatim) in pieces {
        let start = s.len();
        s.push_str(text);
        segments.push(Segment {
            script: start..s.len(),
            campaign,
            verbatim,
        });
    }
    s.push('\n');
}

/// The campaign offset of a script error.
fn error_offset(e: &ScriptError, script: &str, segments: &[Segment], fallback: usize) -> usize {
    let line_start: usize = script
        .split_inclusive('\n')
        .take(e.line.saturating_sub(1) as usize)
        .map(str::len)
        .sum();
    let line = script[line_start.min(script.len())..]
        .split('\n')
        .next()
        .unwrap_or("");
    let in_line: usize = line
        .chars()
        .take(e.column.saturating_sub(1) as usize)
        .map(char::len_utf8)
        .sum();
    let at = line_start + in_line;
    segments
        .iter()
        .find(|s| s.script.contains(&at))
        .or_else(|| {
            // Past the end of a line: the last segment on it.
            segments
                .iter()
                .rev()
                .find(|s| s.script.start >= line_start && s.script.start <= at)
        })
        .map_or(fallback, |s| {
            if s.verbatim {
                s.campaign + (at - s.script.start).min(s.script.len())
            } else {
                s.campaign
            }
        })
}

/// The offset of the `n`-th table header `header` (`[fault]`, `[[extra_fault]]`; lines
/// may have spaces and comments).
fn table_header(text: &str, header: &str, n: usize) -> Option<usize> {
    let mut offset = 0;
    let mut seen = 0;
    for line in text.split_inclusive('\n') {
        let t = line.trim_start();
        let compact: String = t
            .split('#')
            .next()
            .unwrap_or("")
            .chars()
            .filter(|c| !c.is_whitespace())
            .collect();
        if compact == header {
            if seen == n {
                return Some(offset + (line.len() - t.len()));
            }
            seen += 1;
        }
        offset += line.len();
    }
    None
}

/// A table's entries in source order, each value copied from the campaign text when it
/// reads back as the same value.
fn table_entries(text: &str, table: &FaultTable) -> Vec<Entry> {
    let mut keys: Vec<_> = table.iter().collect();
    keys.sort_by_key(|(k, _)| k.span().start);
    keys.into_iter()
        .map(|(key, value)| {
            let k = key.get_ref();
            let span = value.span();
            let source = text.get(span.clone()).unwrap_or("");
            let verbatim = !source.is_empty() && reads_as(source, value.get_ref());
            Entry {
                key: if is_bare_key(k) {
                    k.clone()
                } else {
                    toml::Value::String(k.clone()).to_string()
                },
                key_offset: key.span().start,
                value: if verbatim {
                    source.to_string()
                } else {
                    value.get_ref().to_string()
                },
                value_offset: span.start,
                verbatim,
            }
        })
        .collect()
}

/// Reads and checks a campaign; `file` names it in errors. Every grid point's script is
/// parsed here, before any run.
pub(super) fn load_campaign(text: &str, file: &str, rig_dbc: &dbc::Dbc) -> Result<Campaign> {
    let at = |offset: usize, message: &str| located(file, text, offset, message);
    let c: CampaignFile = toml::from_str(text).map_err(|e| {
        at(
            e.span().map_or(0, |s| s.start),
            &e.message().trim().replace('\n', " "),
        )
    })?;
    let period_us = *c.period_us.get_ref();
    if period_us == 0 {
        return Err(at(c.period_us.span().start, "period_us must be at least 1"));
    }
    // The rig's own checks, said here at the campaign's value rather than later at
    // the embedded files they would name: the plant map's message cycles must be
    // whole numbers of the period, and the maneuver must exist.
    if let Err(e) = rt_plant::plant_loop::map::compile(
        rt_plant::plant_loop::DEFAULT_MAP_TOML,
        "deploy/rig/plant-map.toml",
        rig_dbc,
        Duration::from_micros(period_us),
    ) {
        let reason = match e {
            rt_plant::plant_loop::MapError::Invalid { message, .. } => message,
            other => other.to_string(),
        };
        return Err(at(
            c.period_us.span().start,
            &format!("period_us: the rig cannot run at {period_us} us: {reason}"),
        ));
    }
    if let Some(m) = &c.maneuver {
        let name = m.get_ref();
        if !std::path::Path::new(name).exists()
            && rt_plant::maneuver::Maneuver::built_in(name).is_none()
        {
            let names: Vec<&str> = rt_plant::maneuver::BUILT_IN
                .iter()
                .map(|(n, _)| *n)
                .collect();
            return Err(at(
                m.span().start,
                &format!(
                    "maneuver {name:?}: no such file and no built-in maneuver of that name \
                     (built-ins: {})",
                    names.join(", ")
                ),
            ));
        }
    }
    let seed = *c.seed.get_ref();
    if i64::try_from(seed).is_err() {
        return Err(at(
            c.seed.span().start,
            &format!("seed must be at most {} (a TOML integer)", i64::MAX),
        ));
    }
    let t = &c.thresholds;
    let thresholds = [
        check_threshold(file, text, "max_yaw_rate", &t.max_yaw_rate)?,
        check_threshold(file, text, "max_sideslip", &t.max_sideslip)?,
        check_threshold(file, text, "min_sideslip", &t.min_sideslip)?,
        check_threshold(
            file,
            text,
            "max_lateral_acceleration",
            &t.max_lateral_acceleration,
        )?,
    ];

    // The grid: start, duration, at most one parameter.
    let mut start_axis = None;
    let mut duration_axis = None;
    let mut parameter_axis_spec: Option<(&Spanned<String>, &Spanned<toml::Value>)> = None;
    let mut grid: Vec<_> = c.grid.iter().collect();
    grid.sort_by_key(|(k, _)| k.span().start);
    for (key, value) in grid {
        match key.get_ref().as_str() {
            "start" => start_axis = Some((value, time_axis("start", value, false))),
            "duration" => duration_axis = Some((value, time_axis("duration", value, true))),
            other => {
                if let Some((first, _)) = parameter_axis_spec {
                    return Err(at(
                        key.span().start,
                        &format!(
                            "grid: one fault parameter may be swept besides start and \
                             duration; found `{}` and `{other}`",
                            first.get_ref()
                        ),
                    ));
                }
                if NOT_SWEEPABLE.contains(&other) {
                    return Err(at(
                        key.span().start,
                        &format!("grid.{other}: only a numeric fault parameter can be swept"),
                    ));
                }
                parameter_axis_spec = Some((key, value));
            }
        }
    }
    let mut axes = Vec::with_capacity(3);
    let first_key = |t: &FaultTable| t.keys().map(|k| k.span().start).min();
    let header = table_header(text, "[fault]", 0)
        .or_else(|| first_key(&c.fault))
        .unwrap_or_default();
    let grid_header = table_header(text, "[grid]", 0).unwrap_or(header);
    for (key, axis, absent_label) in [
        ("start", start_axis, format!("{:.3}", 0.0)),
        ("duration", duration_axis, String::new()),
    ] {
        let column = format!("{key}_s");
        axes.push(match axis {
            Some((value, points)) => {
                let ns = points.map_err(|m| at(value.span().start, &m))?;
                let decimals = time_decimals(&ns);
                Axis {
                    column,
                    labels: ns
                        .iter()
                        .map(|&v| format!("{:.decimals$}", v as f64 / 1e9))
                        .collect(),
                    script_values: ns.iter().map(|v| Some(format!("\"{v} ns\""))).collect(),
                    key: key.into(),
                    span: value.span().start,
                }
            }
            // Left out of the script: the fault language's defaults (start 0, to the end).
            None => Axis {
                column,
                labels: vec![absent_label],
                script_values: vec![None],
                key: key.into(),
                span: grid_header,
            },
        });
    }
    if let Some((key, value)) = parameter_axis_spec {
        let texts = parameter_axis(key.get_ref(), value).map_err(|m| at(value.span().start, &m))?;
        let k = key.get_ref().clone();
        if !is_bare_key(&k) {
            return Err(at(
                key.span().start,
                &format!("grid: {k:?} is not a fault parameter name"),
            ));
        }
        axes.push(Axis {
            column: k.clone(),
            labels: texts.clone(),
            script_values: texts.into_iter().map(Some).collect(),
            key: k,
            span: value.span().start,
        });
    }

    // The template: the window and the swept parameter come from the grid.
    for key in c.fault.keys() {
        let k = key.get_ref();
        if WINDOW_KEYS.contains(&k.as_str()) {
            return Err(at(
                key.span().start,
                &format!("fault.{k} is set by the grid (grid.{k}); remove it here"),
            ));
        }
        if axes.get(2).is_some_and(|a| &a.key == k) {
            return Err(at(
                key.span().start,
                &format!("fault.{k} is swept by grid.{k}; remove it here"),
            ));
        }
    }
    let extras = c
        .extra_fault
        .iter()
        .enumerate()
        .map(|(n, t)| Table {
            entries: table_entries(text, t),
            header: table_header(text, "[[extra_fault]]", n)
                .or_else(|| first_key(t))
                .unwrap_or(header),
            default_name: format!("extra_fault_{}", n + 1),
        })
        .collect();
    let fault_name = c
        .fault
        .get("name")
        .and_then(|v| v.get_ref().as_str())
        .unwrap_or("campaign_fault")
        .to_string();
    let action = c
        .fault
        .get("action")
        .and_then(|v| v.get_ref().as_str())
        .unwrap_or("")
        .to_string();
    let template = Template {
        fault: Table {
            entries: table_entries(text, &c.fault),
            header,
            default_name: fault_name.clone(),
        },
        extras,
        seed,
    };

    // Each axis is limited, and so is their product: every point's script is parsed
    // and kept here, before any run.
    let sizes: Vec<usize> = axes.iter().map(Axis::len).collect();
    let points = sizes.iter().try_fold(1usize, |n, &k| n.checked_mul(k));
    if points.is_none_or(|n| n > MAX_GRID_POINTS) {
        let product: Vec<String> = sizes.iter().map(usize::to_string).collect();
        return Err(at(
            grid_header,
            &format!(
                "grid: {} points in all (limit {MAX_GRID_POINTS})",
                product.join(" x ")
            ),
        ));
    }
    let mut faults = Vec::new();
    for s in 0..axes[0].len() {
        for d in 0..axes[1].len() {
            for q in 0..axes.get(2).map_or(1, Axis::len) {
                faults.push(FaultPoint { at: [s, d, q] });
            }
        }
    }
    let mut parsed = Vec::with_capacity(faults.len());
    for (i, &p) in faults.iter().enumerate() {
        let (script_text, segments) = template.render(&axes, p);
        let script = fault_scripts::parse(&script_text, Some(rig_dbc)).map_err(|e| {
            let offset = error_offset(&e, &script_text, &segments, header);
            // The template's own errors show at the first point; an error at a later
            // point or in a grid value names the point.
            if i == 0 && !axes.iter().any(|a| a.span == offset) {
                at(offset, &format!("fault: {}", e.message))
            } else {
                at(
                    offset,
                    &format!("fault at {}: {}", describe(&axes, p), e.message),
                )
            }
        })?;
        parsed.push((p, script));
    }
    Ok(Campaign {
        name: c.name,
        maneuver: c.maneuver.map(Spanned::into_inner),
        seed,
        period: Duration::from_micros(period_us),
        fault_name,
        action,
        axes,
        thresholds,
        faults: parsed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn float_axis_has_its_last_point_and_short_texts() {
        let v = Spanned::new(
            0..0,
            toml::Value::Table({
                let mut t = toml::Table::new();
                t.insert("from".into(), toml::Value::Float(0.01));
                t.insert("to".into(), toml::Value::Float(0.2));
                t.insert("step".into(), toml::Value::Float(0.01));
                t
            }),
        );
        let texts = parameter_axis("delay", &v).unwrap();
        assert_eq!(texts.len(), 20);
        assert_eq!(texts[2], "0.03");
        assert_eq!(texts[19], "0.2");
    }

    #[test]
    fn integer_axis_stays_integer() {
        let v = Spanned::new(0..0, toml::Value::Array(vec![1.into(), 2.into(), 4.into()]));
        assert_eq!(parameter_axis("copies", &v).unwrap(), ["1", "2", "4"]);
        let v = Spanned::new(0..0, toml::Value::Array(vec![2.into(), 1.into()]));
        assert!(parameter_axis("copies", &v).is_err());
    }

    #[test]
    fn the_whole_grid_is_limited_not_only_each_axis() {
        // Found by the campaign fuzz (fuzz_tests.rs): 11 starts x 250006 values, each
        // axis within its limit, loaded 2750066 scripts for 40 s before any run.
        let text = include_str!("../../../deploy/campaigns/yrs_yaw_offset.toml").replacen(
            "value = { from = -20.0, to = 20.0, step = 4.0 }",
            "value = { from = -20.0, to = 1000000.0, step = 4.0 }",
            1,
        );
        assert!(text.contains("to = 1000000.0"));
        let err = load_campaign(&text, "c.toml", &rt_plant::ecu::wire::rig_dbc())
            .err()
            .expect("refused")
            .to_string();
        let line = text.lines().position(|l| l == "[grid]").unwrap() + 1;
        assert_eq!(
            err,
            format!("c.toml:{line}:1: grid: 11 x 1 x 250006 points in all (limit 1000000)")
        );
    }

    #[test]
    fn rig_errors_point_at_the_campaign_value() {
        // Found by running mutated campaigns through the binary: these were refused
        // only when the rig was built, naming the embedded plant map, the maneuver
        // name alone, or the [fault] header.
        let seed = include_str!("../../../deploy/campaigns/yrs_counter_freeze.toml");
        let dbc = rt_plant::ecu::wire::rig_dbc();
        for (from, to, message) in [
            (
                "period_us = 1000",
                "period_us = 20000",
                "period_us: the rig cannot run at 20000 us: the 10 ms cycle of SAS_Data is not \
                 a whole number of 20000 us loop periods",
            ),
            (
                "maneuver = \"iso7401_step\"",
                "maneuver = \"nope\"",
                "maneuver \"nope\": no such file and no built-in maneuver of that name",
            ),
            (
                "seed = 0",
                "seed = 18446744073709551615",
                "seed must be at most 9223372036854775807 (a TOML integer)",
            ),
        ] {
            assert!(seed.contains(from), "{from}");
            let text = seed.replacen(from, to, 1);
            let err = load_campaign(&text, "c.toml", &dbc)
                .err()
                .expect("refused")
                .to_string();
            let line = text.lines().position(|l| l == to).unwrap() + 1;
            let column = to.find('=').unwrap() + 3;
            let want = format!("c.toml:{line}:{column}: {message}");
            assert!(err.starts_with(&want), "{err}\nwanted {want}");
        }
        let text = seed.replacen("period_us = 1000", "period_us = 10000", 1);
        assert!(load_campaign(&text, "c.toml", &dbc).is_ok());
    }

    #[test]
    fn time_labels_show_every_point_exactly() {
        assert_eq!(time_decimals(&[1_000_000_000, 1_010_000_000]), 3);
        assert_eq!(time_decimals(&[1_000_500_000]), 4);
        assert_eq!(float_text(1.0), "1.0");
        assert_eq!(float_text(0.1 + 0.2), "0.3");
    }
}
