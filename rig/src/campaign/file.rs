//! The campaign file: a maneuver, one fault template, a grid and thresholds.
//!
//! `[fault]` is one fault-scripts `[[fault]]` table without its window: every key the
//! fault language knows is accepted (`action`, its parameters, `messages`, `signal`,
//! `when`, ...), and nothing here knows what an action means. Each grid point's fault
//! is read from the campaign file's own table by the fault-scripts parser
//! ([`fault_scripts::ScriptBuilder`]), with the point's `start`, `duration` and swept
//! parameter set as values spanned at their grid axis: the parser's checks are the
//! campaign's checks, its times are exact decimals, and its errors point at the
//! campaign file's line and column (an error in a swept value at its grid axis, naming
//! the grid point).
//!
//! `[[extra_fault]]` tables (optional) are whole fault-script faults added to every
//! run after the swept one, with their own window (default: the whole run), e.g. a
//! `checksum_recompute` so that a corrupted signal passes the receiver's E2E check.
//!
//! `[grid]` has up to three axes, run in this order (the first outer, the last inner):
//! `start` and `duration` (seconds) and at most one more key, the name of a numeric
//! parameter of the fault (`delay`, `probability`, `value`, ...); see [`super::grid`].
//! Without `start` the fault starts at 0, without `duration` it lasts to the end of the
//! run.

use std::ops::Range;
use std::time::Duration;

use fault_scripts::parse::Value;
use fault_scripts::{Script, ScriptBuilder, ScriptError, Setting};
use serde::Deserialize;
use toml::Spanned;
use toml::de::{DeTable, DeValue};

use super::grid::{self, MAX_AXIS_POINTS};
use crate::error::{Result, RigError};

/// Most grid points of a campaign, all axes together.
pub const MAX_GRID_POINTS: usize = MAX_AXIS_POINTS as usize;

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

/// The typed part of the file (unknown keys refused); the fault tables and the grid
/// are read from the spanned document itself.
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
    #[allow(
        dead_code,
        reason = "read from the spanned document; here for its type"
    )]
    fault: toml::Table,
    #[serde(default)]
    #[allow(
        dead_code,
        reason = "read from the spanned document; here for its type"
    )]
    extra_fault: Vec<toml::Table>,
    #[serde(default)]
    #[allow(
        dead_code,
        reason = "read from the spanned document; here for its type"
    )]
    grid: toml::Table,
    #[serde(default)]
    thresholds: Thresholds,
}

fn default_seed() -> Spanned<u64> {
    Spanned::new(0..0, 0)
}

fn default_period_us() -> Spanned<u64> {
    Spanned::new(0..0, 1000)
}

/// Thresholds in percent of performance loss against the fault-free run.
#[derive(Deserialize, Clone, Copy, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Threshold {
    /// A loss at or above this raises the indicator's warning flag.
    pub warning_pct: f64,
    /// A loss at or above this raises its error flag.
    pub error_pct: f64,
}

/// Default thresholds: warning at 5 %, error at 20 % loss (the paper omits its own).
pub const DEFAULT_THRESHOLD: Threshold = Threshold {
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

/// One grid axis: its values as the outputs name them and as the fault gets them.
#[derive(Debug, Clone)]
pub struct Axis {
    /// Column name in results.csv and the maps: `start_s`, `duration_s` or the key.
    pub column: String,
    /// Value labels, one per point (`1.000`; empty: the fault lasts to the end).
    pub labels: Vec<String>,
    /// The TOML text of each value (`None`: the key is left out).
    values: Vec<Option<String>>,
    /// The key in the fault.
    pub key: String,
    /// Where the axis is in the campaign file (for errors at a grid point).
    span: Range<usize>,
}

impl Axis {
    /// Whether the axis has more than one value.
    pub fn is_swept(&self) -> bool {
        self.labels.len() > 1
    }

    /// Number of values.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    /// Whether the axis has no values (never, once loaded).
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }
}

/// One grid point: an index into each axis (start, duration, parameter).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FaultPoint {
    /// The index into each axis.
    pub at: [usize; 3],
}

/// A checked campaign: every grid point's script is read.
#[derive(Debug, Clone)]
pub struct Campaign {
    /// The campaign's name.
    pub name: String,
    /// The maneuver (a file or built-in name; `None`: the step steer).
    pub maneuver: Option<String>,
    /// The seed of every run.
    pub seed: u64,
    /// The plant period.
    pub period: Duration,
    /// The swept fault's name.
    pub fault_name: String,
    /// The swept fault's action.
    pub action: String,
    /// start, duration and (when swept) the parameter.
    pub axes: Vec<Axis>,
    /// Per indicator, in [`super::report::INDICATORS`] order.
    pub thresholds: [Threshold; 4],
    /// Points in fault order with their scripts.
    pub faults: Vec<(FaultPoint, Script)>,
}

impl Campaign {
    /// The swept parameter's axis, if the grid has one.
    pub fn parameter(&self) -> Option<&Axis> {
        self.axes.get(2)
    }

    /// `start 1.000 s, duration 0.050 s, delay 0.02` for a point.
    pub fn describe(&self, p: FaultPoint) -> String {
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

fn check_threshold(file: &str, text: &str, key: &str, t: &Spanned<Threshold>) -> Result<Threshold> {
    let v = *t.get_ref();
    if !(v.warning_pct.is_finite() && v.error_pct.is_finite())
        || v.warning_pct < 0.0
        || v.error_pct < v.warning_pct
    {
        return Err(RigError::located(
            file,
            text,
            t.span().start,
            format!(
                "thresholds.{key}: need 0 <= warning_pct <= error_pct, found warning_pct {} \
                 error_pct {}",
                v.warning_pct, v.error_pct
            ),
        ));
    }
    Ok(v)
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

/// The entry `key` of a spanned table.
fn entry<'a, 'i>(
    t: &'a DeTable<'i>,
    key: &str,
) -> Option<(&'a Spanned<std::borrow::Cow<'i, str>>, &'a Value<'i>)> {
    t.iter().find(|(k, _)| k.get_ref().as_ref() == key)
}

/// The table `key` of a spanned table.
fn sub_table<'a, 'i>(t: &'a DeTable<'i>, key: &str) -> Option<&'a DeTable<'i>> {
    entry(t, key).and_then(|(_, v)| v.get_ref().as_table())
}

/// One fault table of the document: its entries, where errors about the whole table
/// point, and its name when it gives none.
struct FaultTable<'a, 'i> {
    table: &'a DeTable<'i>,
    header: usize,
    default_name: String,
}

/// Reads and checks a campaign; `file` names it in errors. Every grid point's script is
/// read here, before any run.
pub fn load_campaign(text: &str, file: &str, rig_dbc: &dbc::Dbc) -> Result<Campaign> {
    let at = |offset: usize, message: &str| RigError::located(file, text, offset, message);
    let c: CampaignFile = toml::from_str(text).map_err(|e| {
        at(
            e.span().map_or(0, |s| s.start),
            &e.message().trim().replace('\n', " "),
        )
    })?;
    // The same document with every span, for the fault tables and the grid.
    let doc = DeTable::parse(text).map_err(|e| {
        at(
            e.span().map_or(0, |s| s.start),
            &e.message().trim().replace('\n', " "),
        )
    })?;
    let doc = doc.get_ref();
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
            return Err(at(
                m.span().start,
                &format!(
                    "maneuver {name:?}: no such file and no built-in maneuver of that name \
                     (built-ins: {})",
                    crate::inputs::built_in_names()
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

    let empty = DeTable::new();
    let fault_table = sub_table(doc, "fault").unwrap_or(&empty);
    let grid_table = sub_table(doc, "grid").unwrap_or(&empty);
    let first_key = |t: &DeTable<'_>| t.keys().map(|k| k.span().start).min();
    let header = table_header(text, "[fault]", 0)
        .or_else(|| first_key(fault_table))
        .unwrap_or_default();
    let grid_header = table_header(text, "[grid]", 0).unwrap_or(header);

    // The grid: start, duration, at most one parameter.
    let mut start_axis = None;
    let mut duration_axis = None;
    let mut parameter: Option<(&Spanned<std::borrow::Cow<'_, str>>, &Value<'_>)> = None;
    let mut grid_entries: Vec<_> = grid_table.iter().collect();
    grid_entries.sort_by_key(|(k, _)| k.span().start);
    for (key, value) in grid_entries {
        match key.get_ref().as_ref() {
            "start" => start_axis = Some((value, grid::time_axis("start", value, false))),
            "duration" => {
                duration_axis = Some((value, grid::time_axis("duration", value, true)));
            }
            other => {
                if let Some((first, _)) = parameter {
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
                parameter = Some((key, value));
            }
        }
    }
    let mut axes = Vec::with_capacity(3);
    for (key, axis, absent_label) in [
        ("start", start_axis, format!("{:.3}", 0.0)),
        ("duration", duration_axis, String::new()),
    ] {
        let column = format!("{key}_s");
        axes.push(match axis {
            Some((value, points)) => {
                let ns = points.map_err(|m| at(value.span().start, &m))?;
                let decimals = grid::time_decimals(&ns);
                Axis {
                    column,
                    labels: ns
                        .iter()
                        .map(|&v| format!("{:.decimals$}", v as f64 / 1e9))
                        .collect(),
                    values: ns.iter().map(|&v| Some(grid::time_value_text(v))).collect(),
                    key: key.into(),
                    span: value.span(),
                }
            }
            // Left out of the fault: the fault language's defaults (start 0, to the end).
            None => Axis {
                column,
                labels: vec![absent_label],
                values: vec![None],
                key: key.into(),
                span: grid_header..grid_header,
            },
        });
    }
    if let Some((key, value)) = parameter {
        let k = key.get_ref().to_string();
        let texts = grid::parameter_axis(&k, value).map_err(|m| at(value.span().start, &m))?;
        axes.push(Axis {
            column: k.clone(),
            labels: texts.clone(),
            values: texts.into_iter().map(Some).collect(),
            key: k,
            span: value.span(),
        });
    }

    // The template: the window and the swept parameter come from the grid.
    for key in fault_table.keys() {
        let k = key.get_ref().as_ref();
        if WINDOW_KEYS.contains(&k) {
            return Err(at(
                key.span().start,
                &format!("fault.{k} is set by the grid (grid.{k}); remove it here"),
            ));
        }
        if axes.get(2).is_some_and(|a| a.key == k) {
            return Err(at(
                key.span().start,
                &format!("fault.{k} is swept by grid.{k}; remove it here"),
            ));
        }
    }
    let fault_name = entry(fault_table, "name")
        .and_then(|(_, v)| v.get_ref().as_str())
        .unwrap_or("campaign_fault")
        .to_string();
    let action = entry(fault_table, "action")
        .and_then(|(_, v)| v.get_ref().as_str())
        .unwrap_or("")
        .to_string();
    let swept = FaultTable {
        table: fault_table,
        header,
        default_name: fault_name.clone(),
    };
    let extras: Vec<FaultTable<'_, '_>> = match entry(doc, "extra_fault") {
        Some((_, v)) => match v.get_ref().as_array() {
            Some(items) => items
                .iter()
                .enumerate()
                .filter_map(|(n, item)| {
                    item.get_ref().as_table().map(|t| FaultTable {
                        table: t,
                        header: table_header(text, "[[extra_fault]]", n)
                            .or_else(|| first_key(t))
                            .unwrap_or(header),
                        default_name: format!("extra_fault_{}", n + 1),
                    })
                })
                .collect(),
            None => Vec::new(),
        },
        None => Vec::new(),
    };

    // Each axis is limited, and so is their product: every point's script is read and
    // kept here, before any run.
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
    let mut points = Vec::new();
    for s in 0..axes[0].len() {
        for d in 0..axes[1].len() {
            for q in 0..axes.get(2).map_or(1, Axis::len) {
                points.push(FaultPoint { at: [s, d, q] });
            }
        }
    }
    let axis_positions: Vec<(u32, u32)> = axes
        .iter()
        .map(|a| {
            let (line, column) = crate::error::line_col(text, a.span.start);
            (line as u32, column as u32)
        })
        .collect();
    let mut builder = ScriptBuilder::new(text, Some(rig_dbc));
    let mut faults = Vec::with_capacity(points.len());
    for (i, &p) in points.iter().enumerate() {
        let script = point_script(&mut builder, &axes, p, &swept, &extras, seed).map_err(|e| {
            let at_axis = axis_positions.contains(&(e.line, e.column));
            // The template's own errors show at the first point; an error at a later
            // point or in a grid value names the point.
            let message = if i == 0 && !at_axis {
                format!("fault: {}", e.message)
            } else {
                format!("fault at {}: {}", describe(&axes, p), e.message)
            };
            RigError::Located {
                file: file.to_string(),
                line: e.line as usize,
                column: e.column as usize,
                message,
            }
        })?;
        faults.push((p, script));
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
        faults,
    })
}

/// The script of one grid point: the swept fault with the point's values, then the
/// extra faults (so they act after it).
fn point_script(
    builder: &mut ScriptBuilder<'_>,
    axes: &[Axis],
    p: FaultPoint,
    swept: &FaultTable<'_, '_>,
    extras: &[FaultTable<'_, '_>],
    seed: u64,
) -> std::result::Result<Script, ScriptError> {
    let texts: Vec<(&Axis, &str)> = axes
        .iter()
        .zip(&p.at)
        .filter_map(|(axis, &i)| axis.values[i].as_deref().map(|t| (axis, t)))
        .collect();
    let mut settings = Vec::with_capacity(texts.len());
    for (axis, text) in &texts {
        let value = DeValue::parse(text).map_err(|e| ScriptError {
            file: None,
            line: 1,
            column: 1,
            message: format!("grid.{}: value {text}: {}", axis.key, e.message()),
        })?;
        settings.push(Setting {
            key: axis.key.clone(),
            value: Spanned::new(axis.span.clone(), value.into_inner()),
        });
    }
    let whole = |t: &FaultTable<'_, '_>| t.header..t.header;
    builder.add(swept.table, whole(swept), &settings, &swept.default_name)?;
    for extra in extras {
        builder.add(extra.table, whole(extra), &[], &extra.default_name)?;
    }
    builder.finish(seed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_whole_grid_is_limited_not_only_each_axis() {
        // Found by the campaign fuzz: 11 starts x 250006 values, each axis within its
        // limit, loaded 2750066 scripts for 40 s before any run.
        let text = include_str!("../../../deploy/campaigns/yrs_yaw_offset.toml").replacen(
            "value = { from = -20.0, to = 20.0, step = 4.0 }",
            "value = { from = -20.0, to = 1000000.0, step = 4.0 }",
            1,
        );
        assert!(text.contains("to = 1000000.0"));
        let err = load_campaign(&text, "c.toml", &crate::inputs::rig_dbc())
            .expect_err("refused")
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
        let dbc = crate::inputs::rig_dbc();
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
                .expect_err("refused")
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
    fn each_point_gets_its_exact_window_and_value() {
        let text = include_str!("../../../deploy/campaigns/c1_delay.toml");
        let c = load_campaign(text, "c1_delay.toml", &crate::inputs::rig_dbc()).unwrap();
        let (p, script) = &c.faults[3];
        let f = &script.faults[0];
        let start_ns = c.axes[0].labels[p.at[0]]
            .replace('.', "")
            .parse::<u64>()
            .unwrap()
            * 1_000_000;
        assert_eq!(f.trigger.window.start, Duration::from_nanos(start_ns));
        match &f.action {
            fault_scripts::Action::Delay { delay, .. } => {
                let label = &c.axes[2].labels[p.at[2]];
                assert_eq!(label, "0.04");
                assert_eq!(*delay, Duration::from_millis(40));
            }
            other => panic!("{other:?}"),
        }
    }
}
