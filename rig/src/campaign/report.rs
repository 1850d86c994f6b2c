//! What a campaign reports: each run's losses and flags (results.csv), Tables 1 and 2,
//! the worst faults, and per-indicator loss maps over the grid (CSV matrix and SVG
//! heatmap).

use std::fmt::Write as _;

use rt_plant::metrics::PaperIndicators;

use super::file::{Axis, Campaign, FaultPoint, Threshold};
use crate::sim::SimRun;

/// The four indicators in the paper's order: key, label, unit of the raw value.
pub const INDICATORS: [(&str, &str, &str); 4] = [
    ("max_yaw_rate", "MAX Yaw rate", "deg_s"),
    ("max_sideslip", "MAX Sideslip angle", "deg"),
    ("min_sideslip", "MIN Sideslip angle", "deg"),
    (
        "max_lateral_acceleration",
        "MAX Lateral acceleration",
        "m_s2",
    ),
];

/// The indicators as numbers at the edge (degrees, deg/s, m/s^2), in INDICATORS order.
pub fn edge_values(i: &PaperIndicators) -> [f64; 4] {
    [
        i.max_yaw_rate.to_degrees(),
        i.max_sideslip.to_degrees(),
        i.min_sideslip.to_degrees(),
        i.max_lateral_acceleration,
    ]
}

/// What a campaign keeps of one run: the indicators at the edge and two counters.
/// Everything reported is computed from these, and results.csv writes them exactly
/// (shortest round-trip decimals), so a row read back from a shard's results.csv
/// reports the same bytes as the run itself.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunValues {
    /// [`edge_values`] of the run's indicators.
    pub edge: [f64; 4],
    /// Frames the gateway dropped B2->B1 (the sensor direction).
    pub dropped_b2_to_b1: u64,
    /// VDC steps run degraded (sensor timeouts).
    pub vdc_degraded_steps: u64,
}

impl RunValues {
    /// What a campaign keeps of a finished run.
    pub fn of(run: &SimRun) -> RunValues {
        RunValues {
            edge: edge_values(&run.indicators()),
            dropped_b2_to_b1: run.outcome.faults[1].dropped,
            vdc_degraded_steps: run.outcome.vdc_degraded() as u64,
        }
    }
}

/// Performance loss [%] of each indicator against the reference; positive is less
/// stable (the minimum sideslip counts downwards).
fn losses_pct(x: &[f64; 4], r: &[f64; 4]) -> [f64; 4] {
    let mut out = [0.0; 4];
    for k in 0..4 {
        let sign = if k == 2 { -1.0 } else { 1.0 };
        let denominator = r[k].abs().max(1e-12);
        // `+ 0.0` turns -0 (an unchanged minimum) into 0.
        out[k] = sign * (x[k] - r[k]) / denominator * 100.0 + 0.0;
    }
    out
}

/// The threshold manager's verdict on one loss.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Class {
    /// No threshold reached.
    Correct,
    /// The warning threshold reached.
    Warning,
    /// The error threshold reached.
    Error,
}

impl Class {
    /// The class of a loss [%] against a threshold.
    pub fn of(loss_pct: f64, th: &Threshold) -> Class {
        if loss_pct >= th.error_pct {
            Class::Error
        } else if loss_pct >= th.warning_pct {
            Class::Warning
        } else {
            Class::Correct
        }
    }

    /// `correct`, `warning` or `error`.
    pub fn name(self) -> &'static str {
        match self {
            Class::Correct => "correct",
            Class::Warning => "warning",
            Class::Error => "error",
        }
    }

    fn colour(self) -> &'static str {
        match self {
            Class::Correct => "#43a047",
            Class::Warning => "#ffb300",
            Class::Error => "#e53935",
        }
    }
}

/// Colour of a cell whose faults did not run (Ctrl-C).
const NOT_RUN_COLOUR: &str = "#bdbdbd";

/// One fault's outcome.
#[derive(Debug, Clone, Copy)]
pub struct Row {
    /// Index of the fault in the campaign.
    pub index: usize,
    /// Its grid point.
    pub point: FaultPoint,
    /// What its run gave.
    pub run: RunValues,
    /// Loss per indicator [%] against the fault-free run.
    pub loss_pct: [f64; 4],
    /// Warning flag per indicator.
    pub warning: [bool; 4],
    /// Error flag per indicator.
    pub error: [bool; 4],
}

impl Row {
    /// The outcome of fault `index` at `point` whose run gave `run`, against `reference`.
    pub fn new(
        index: usize,
        point: FaultPoint,
        run: RunValues,
        reference: &RunValues,
        th: &[Threshold; 4],
    ) -> Row {
        let loss_pct = losses_pct(&run.edge, &reference.edge);
        let mut warning = [false; 4];
        let mut error = [false; 4];
        for k in 0..4 {
            let class = Class::of(loss_pct[k], &th[k]);
            warning[k] = class >= Class::Warning;
            error[k] = class == Class::Error;
        }
        Row {
            index,
            point,
            run,
            loss_pct,
            warning,
            error,
        }
    }

    /// How many indicators raised a warning.
    pub fn warnings(&self) -> usize {
        self.warning.iter().filter(|w| **w).count()
    }

    /// Whether an indicator crossed its error threshold.
    pub fn has_error(&self) -> bool {
        self.error.iter().any(|e| *e)
    }

    /// The indicator with the largest loss, and that loss (first one on ties).
    pub fn worst(&self) -> (usize, f64) {
        let mut k = 0;
        for i in 1..4 {
            if self.loss_pct[i] > self.loss_pct[k] {
                k = i;
            }
        }
        (k, self.loss_pct[k])
    }
}

/// results.csv's header line.
pub fn csv_header(axes: &[Axis]) -> String {
    let mut h = String::from("fault,start_s,duration_s");
    if let Some(p) = axes.get(2) {
        let _ = write!(h, ",{}", p.column);
    }
    for (col, _, unit) in INDICATORS {
        let _ = write!(h, ",{col}_{unit}");
    }
    for (key, _, _) in INDICATORS {
        let _ = write!(h, ",{key}_loss_pct");
    }
    for (key, _, _) in INDICATORS {
        let _ = write!(h, ",{key}_warning");
    }
    for (key, _, _) in INDICATORS {
        let _ = write!(h, ",{key}_error");
    }
    h.push_str(",warnings,error,dropped_b2_b1,vdc_degraded_steps\n");
    h
}

/// One results.csv line: the fault-free run (`row` None) or a fault's.
pub fn csv_line(out: &mut String, axes: &[Axis], run: &RunValues, row: Option<&Row>) {
    match row {
        Some(r) => {
            let _ = write!(out, "{}", r.index);
            for (axis, &i) in axes.iter().zip(&r.point.at) {
                let _ = write!(out, ",{}", axis.labels[i]);
            }
        }
        None => {
            out.push_str("none");
            for _ in axes {
                out.push(',');
            }
        }
    }
    for v in run.edge {
        let _ = write!(out, ",{v}");
    }
    let loss = row.map_or([0.0; 4], |r| r.loss_pct);
    for v in loss {
        let _ = write!(out, ",{v:.6}");
    }
    let flag = |b: bool| if b { 1 } else { 0 };
    let (w, e) = row.map_or(([false; 4], [false; 4]), |r| (r.warning, r.error));
    for b in w {
        let _ = write!(out, ",{}", flag(b));
    }
    for b in e {
        let _ = write!(out, ",{}", flag(b));
    }
    let _ = writeln!(
        out,
        ",{},{},{},{}",
        row.map_or(0, Row::warnings),
        flag(row.is_some_and(Row::has_error)),
        run.dropped_b2_to_b1,
        run.vdc_degraded_steps
    );
}

/// Table 1 and Table 2 counts.
#[derive(Debug, Default, Clone, Copy)]
pub struct Tables {
    /// Warnings per indicator (Table 1).
    pub warnings: [u64; 4],
    /// Errors per indicator (Table 1).
    pub errors: [u64; 4],
    /// Runs by number of warnings raised (0..=4); index 0 are the correct executions.
    pub by_warnings: [u64; 5],
    /// Runs with at least one error (Table 2).
    pub runs_with_error: u64,
}

/// Tables 1 and 2 of these rows.
pub fn tables<'a>(rows: impl Iterator<Item = &'a Row>) -> Tables {
    let mut t = Tables::default();
    for r in rows {
        for k in 0..4 {
            t.warnings[k] += u64::from(r.warning[k]);
            t.errors[k] += u64::from(r.error[k]);
        }
        t.by_warnings[r.warnings()] += 1;
        t.runs_with_error += u64::from(r.has_error());
    }
    t
}

/// Tables 1 and 2 as the terminal shows them.
pub fn tables_text(t: &Tables) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "Table 1: statistics of the fault injection campaign");
    let _ = writeln!(s, "  {:<26} {:>9} {:>7}", "indicator", "warnings", "errors");
    for (k, (_, label, _)) in INDICATORS.iter().enumerate() {
        let _ = writeln!(s, "  {:<26} {:>9} {:>7}", label, t.warnings[k], t.errors[k]);
    }
    let _ = writeln!(s, "Table 2: statistics of errors/warnings occurrences");
    let _ = writeln!(
        s,
        "  {:>18} {:>9} {:>10} {:>10} {:>10} {:>7}",
        "correct executions", "1 warning", "2 warnings", "3 warnings", "4 warnings", "errors"
    );
    let _ = writeln!(
        s,
        "  {:>18} {:>9} {:>10} {:>10} {:>10} {:>7}",
        t.by_warnings[0],
        t.by_warnings[1],
        t.by_warnings[2],
        t.by_warnings[3],
        t.by_warnings[4],
        t.runs_with_error
    );
    s
}

/// The `n` faults with the largest loss of any indicator, worst first (ties: fault
/// order).
pub fn worst_faults<'a>(rows: &[&'a Row], n: usize) -> Vec<&'a Row> {
    let mut v: Vec<&Row> = rows.to_vec();
    v.sort_by(|a, b| {
        b.worst()
            .1
            .total_cmp(&a.worst().1)
            .then(a.index.cmp(&b.index))
    });
    v.truncate(n);
    v
}

/// The terminal's verdict: the worst faults and how many the vehicle survives.
pub fn verdict_text(campaign: &Campaign, rows: &[&Row]) -> String {
    let mut s = String::new();
    let survived = rows.iter().filter(|r| !r.has_error()).count();
    let warned = rows
        .iter()
        .filter(|r| !r.has_error() && r.warnings() > 0)
        .count();
    let worst = worst_faults(rows, 5);
    if !worst.is_empty() {
        let _ = writeln!(
            s,
            "Worst faults (largest loss of an indicator against the fault-free run):"
        );
    }
    for r in &worst {
        let (k, loss) = r.worst();
        let _ = writeln!(
            s,
            "  #{:<5} {}: {} {:+.2} % ({})",
            r.index,
            campaign.describe(r.point),
            INDICATORS[k].1,
            loss,
            Class::of(loss, &campaign.thresholds[k]).name()
        );
    }
    let _ = writeln!(
        s,
        "Survived: {survived} of {} faults (no error threshold crossed); {warned} of them with \
         a warning, {} correct",
        rows.len(),
        survived - warned
    );
    s
}

/// One indicator's worst loss over a two-axis grid (the other axes folded by taking
/// the largest loss).
pub struct LossMap {
    /// The horizontal axis (index into the campaign's axes).
    pub x: usize,
    /// The vertical axis.
    pub y: usize,
    /// Axes folded into each cell.
    pub folded: Vec<usize>,
    /// `cells[y * nx + x]`; `None`: no fault of the cell ran.
    pub cells: Vec<Option<f64>>,
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
}

/// The map's axes: the first two swept axes in the order start, duration, parameter
/// (filled up with unswept ones), x first.
pub fn map_axes(axes: &[Axis]) -> (usize, usize, Vec<usize>) {
    let mut order: Vec<usize> = (0..axes.len()).filter(|&i| axes[i].is_swept()).collect();
    order.extend((0..axes.len()).filter(|&i| !axes[i].is_swept()));
    (order[0], order[1], order[2..].to_vec())
}

/// The loss map of `indicator` over the map's two axes.
pub fn loss_map(axes: &[Axis], rows: &[&Row], indicator: usize) -> LossMap {
    let (x, y, folded) = map_axes(axes);
    let (nx, ny) = (axes[x].len(), axes[y].len());
    let mut cells: Vec<Option<f64>> = vec![None; nx * ny];
    for r in rows {
        let cell = &mut cells[r.point.at[y] * nx + r.point.at[x]];
        let loss = r.loss_pct[indicator];
        *cell = Some(cell.map_or(loss, |c: f64| c.max(loss)));
    }
    LossMap {
        x,
        y,
        folded,
        cells,
        nx,
        ny,
    }
}

fn axis_label(axis: &Axis, i: usize) -> &str {
    let l = axis.labels[i].as_str();
    if l.is_empty() { "to end" } else { l }
}

/// An axis as its heatmap names it.
fn axis_title(axis: &Axis) -> String {
    match axis.column.as_str() {
        "start_s" => "fault start [s]".to_string(),
        "duration_s" => "fault duration [s]".to_string(),
        key => format!("{key} (as in the fault script)"),
    }
}

/// What the folded axes are, for titles: `worst over 3 delay values`.
fn folded_text(map: &LossMap, axes: &[Axis]) -> Option<String> {
    let swept: Vec<String> = map
        .folded
        .iter()
        .filter(|&&i| axes[i].is_swept())
        .map(|&i| format!("{} {}", axes[i].len(), axes[i].column))
        .collect();
    (!swept.is_empty()).then(|| format!("worst over {} values", swept.join(" x ")))
}

/// The map as a CSV matrix: the first row names the axes (`y\x`) and holds the x
/// values, each further row is one y value and its losses [%] (empty: not run).
pub fn map_csv(map: &LossMap, axes: &[Axis]) -> String {
    let (xa, ya) = (&axes[map.x], &axes[map.y]);
    let mut s = format!("{}\\{}", ya.column, xa.column);
    for i in 0..map.nx {
        let _ = write!(s, ",{}", axis_label(xa, i));
    }
    s.push('\n');
    for j in 0..map.ny {
        s.push_str(axis_label(ya, j));
        for i in 0..map.nx {
            match map.cells[j * map.nx + i] {
                Some(v) => {
                    let _ = write!(s, ",{v:.6}");
                }
                None => s.push(','),
            }
        }
        s.push('\n');
    }
    s
}

/// Text with the five XML special characters escaped.
fn xml(text: &str) -> String {
    let mut s = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => s.push_str("&amp;"),
            '<' => s.push_str("&lt;"),
            '>' => s.push_str("&gt;"),
            '"' => s.push_str("&quot;"),
            '\'' => s.push_str("&apos;"),
            c => s.push(c),
        }
    }
    s
}

/// The map as a self-contained SVG heatmap: one rectangle per cell coloured by its
/// class, its loss in a `<title>` tooltip; x to the right, y upwards.
pub fn map_svg(campaign: &Campaign, map: &LossMap, indicator: usize, th: &Threshold) -> String {
    let axes = &campaign.axes;
    let (xa, ya) = (&axes[map.x], &axes[map.y]);
    let cell_w = (960.0 / map.nx as f64).clamp(4.0, 48.0);
    let cell_h = (360.0 / map.ny as f64).clamp(10.0, 48.0);
    let (left, top) = (110.0, 70.0);
    let plot_w = cell_w * map.nx as f64;
    let plot_h = cell_h * map.ny as f64;
    let width = left + plot_w + 210.0;
    let height = top + plot_h + 70.0;
    let label = INDICATORS[indicator].1;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width:.0}\" height=\"{height:.0}\" \
         viewBox=\"0 0 {width:.0} {height:.0}\" font-family=\"sans-serif\" \
         shape-rendering=\"crispEdges\">"
    );
    let title = format!(
        "{}: {label} loss vs the fault-free run, {} fault",
        campaign.name, campaign.action
    );
    let _ = writeln!(s, "<title>{}</title>", xml(&title));
    let _ = writeln!(
        s,
        "<rect width=\"{width:.0}\" height=\"{height:.0}\" fill=\"#ffffff\"/>"
    );
    let _ = writeln!(
        s,
        "<text x=\"{left}\" y=\"24\" font-size=\"16\" font-weight=\"bold\">{}</text>",
        xml(&title)
    );
    let mut sub = format!(
        "warning at {} %, error at {} % loss; hover a cell for its loss",
        th.warning_pct, th.error_pct
    );
    if let Some(f) = folded_text(map, axes) {
        let _ = write!(sub, "; each cell: {f}");
    }
    let _ = writeln!(
        s,
        "<text x=\"{left}\" y=\"46\" font-size=\"12\" fill=\"#444444\">{}</text>",
        xml(&sub)
    );
    let stroke = if cell_w >= 8.0 && cell_h >= 8.0 {
        " stroke=\"#ffffff\" stroke-width=\"1\""
    } else {
        ""
    };
    let mut counts = [0usize; 4];
    for j in 0..map.ny {
        let y = top + (map.ny - 1 - j) as f64 * cell_h;
        for i in 0..map.nx {
            let x = left + i as f64 * cell_w;
            let where_ = format!(
                "{} {}, {} {}",
                xa.column,
                axis_label(xa, i),
                ya.column,
                axis_label(ya, j)
            );
            let (class, fill, tip) = match map.cells[j * map.nx + i] {
                Some(v) => {
                    let c = Class::of(v, th);
                    counts[c as usize] += 1;
                    (
                        c.name(),
                        c.colour(),
                        format!("{where_}: {label} loss {v:.3} % ({})", c.name()),
                    )
                }
                None => {
                    counts[3] += 1;
                    ("not-run", NOT_RUN_COLOUR, format!("{where_}: not run"))
                }
            };
            let _ = writeln!(
                s,
                "<rect class=\"cell {class}\" x=\"{x:.2}\" y=\"{y:.2}\" width=\"{cell_w:.2}\" \
                 height=\"{cell_h:.2}\" fill=\"{fill}\"{stroke}><title>{}</title></rect>",
                xml(&tip)
            );
        }
    }
    // Axis ticks: every k-th value, so labels do not overlap.
    let x_every = (56.0 / cell_w).ceil().max(1.0) as usize;
    for i in (0..map.nx).step_by(x_every) {
        let x = left + (i as f64 + 0.5) * cell_w;
        let _ = writeln!(
            s,
            "<text x=\"{x:.2}\" y=\"{:.2}\" font-size=\"11\" text-anchor=\"middle\">{}</text>",
            top + plot_h + 16.0,
            xml(axis_label(xa, i))
        );
    }
    let y_every = (14.0 / cell_h).ceil().max(1.0) as usize;
    for j in (0..map.ny).step_by(y_every) {
        let y = top + (map.ny - 1 - j) as f64 * cell_h + cell_h / 2.0 + 4.0;
        let _ = writeln!(
            s,
            "<text x=\"{:.2}\" y=\"{y:.2}\" font-size=\"11\" text-anchor=\"end\">{}</text>",
            left - 6.0,
            xml(axis_label(ya, j))
        );
    }
    let _ = writeln!(
        s,
        "<text x=\"{:.2}\" y=\"{:.2}\" font-size=\"13\" text-anchor=\"middle\">{}</text>",
        left + plot_w / 2.0,
        top + plot_h + 40.0,
        xml(&axis_title(xa))
    );
    let _ = writeln!(
        s,
        "<text x=\"20\" y=\"{:.2}\" font-size=\"13\" text-anchor=\"middle\" \
         transform=\"rotate(-90 20 {:.2})\">{}</text>",
        top + plot_h / 2.0,
        top + plot_h / 2.0,
        xml(&axis_title(ya))
    );
    // Legend with the cell counts.
    let lx = left + plot_w + 20.0;
    let entries = [
        (
            Class::Correct.colour(),
            format!("correct (< {} %)", th.warning_pct),
            counts[0],
        ),
        (
            Class::Warning.colour(),
            format!("warning (>= {} %)", th.warning_pct),
            counts[1],
        ),
        (
            Class::Error.colour(),
            format!("error (>= {} %)", th.error_pct),
            counts[2],
        ),
        (NOT_RUN_COLOUR, "not run".to_string(), counts[3]),
    ];
    for (n, (fill, text, count)) in entries.iter().enumerate() {
        if n == 3 && *count == 0 {
            continue;
        }
        let y = top + n as f64 * 22.0;
        let _ = writeln!(
            s,
            "<rect x=\"{lx:.2}\" y=\"{y:.2}\" width=\"14\" height=\"14\" fill=\"{fill}\"/>"
        );
        let _ = writeln!(
            s,
            "<text x=\"{:.2}\" y=\"{:.2}\" font-size=\"12\">{}: {count}</text>",
            lx + 20.0,
            y + 11.0,
            xml(text)
        );
    }
    s.push_str("</svg>\n");
    s
}
