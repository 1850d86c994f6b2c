//! `bench campaign`, run as the binary on small grids.
//!
//! The C1 cut (YRS_Data and SAS_Data dropped B2->B1) on 3 start times inside the step
//! steer's ramp (1.0, 1.05, 1.1 s; the steer starts at 1.0 s) x 4 durations (0.01,
//! 0.04, 0.07, 0.1 s):
//! - The fault-free row has the indicators `bench run --sim` prints in summary.json.
//! - At every start the 0.1 s cut deviates more (largest loss over the four
//!   indicators) than the 0.01 s one; no 0.01 s cut raises a warning, some 0.1 s does.
//! - `--threads 1` and `--threads 2` write the same bytes in every file (summary.json
//!   but for its timing and thread count).
//! - Each loss map has one cell per grid point, holding that fault's loss in
//!   results.csv; each SVG heatmap is well-formed XML with one classed cell per point.
//! - The terminal names the worst faults (largest loss first) and the survivors.
//! - `--limit` runs only the first faults.
//!
//! Other actions through the same template:
//! - A third swept axis (every_nth) is folded into each map cell by its worst loss.
//! - A C1 delay: the loss grows with the delay swept by the grid (0.01 .. 0.1 s).
//! - `loss` with probability 0 changes nothing (zero loss, nothing dropped); 0.5 drops.
//! - A frozen YRS alive counter: nothing is dropped, the VDC rejects the frames.
//! - A yaw-rate offset (with an extra fault repairing the checksum) of 0 changes nothing;
//!   10 deg/s changes the run and is accepted; without the repair the VDC rejects it.
//!
//! Errors and interruption:
//! - Ctrl-C (SIGINT) writes the finished runs in fault order, marked partial, exit 130.
//! - An unknown key, an unknown message, a bad step, a bad action parameter (in the
//!   template or swept by the grid) fail with file:line:col.
//! - The progress line shows only when asked for (stderr is not a terminal here).
//! - A closed stdout (EPIPE) loses the printed tables, not the files, and exits 0.
//!
//! Shards (`--shard K/N`, `--merge DIR...`):
//! - Shards 0/2 and 1/2 (and 0..2/3, given in any order) merge into the same bytes as
//!   one run in every file (summary.json but for its timing); each shard holds only
//!   its faults, in fault order, and its summary names the shard, hash and fault count.
//! - A missing shard is an error naming the missing faults; a shard given twice names
//!   the faults present twice; nothing is written then.
//! - Shards of two campaign files refuse to merge, and so does an edited row.
//! - Bad `--shard` specs and conflicting options are refused by the argument parser.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

const SMALL: &str = r#"name = "test_small"
maneuver = "iso7401_step"
seed = 0

[fault]
direction = "B2->B1"
messages = ["YRS_Data", "SAS_Data"]
action = "drop"

[grid]
start = { from = 1.0, to = 1.1, step = 0.05 }
duration = { from = 0.01, to = 0.1, step = 0.03 }

[thresholds]
max_sideslip = { warning_pct = 5.0, error_pct = 20.0 }
"#;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bench_campaign_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn bench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bench"))
        .args(args)
        .output()
        .expect("run bench")
}

fn ok(args: &[&str]) -> Output {
    let out = bench(args);
    assert!(
        out.status.success(),
        "bench {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn write_campaign(dir: &Path, text: &str) -> String {
    let path = dir.join("campaign.toml");
    std::fs::write(&path, text).expect("write campaign");
    path.display().to_string()
}

/// results.csv as rows of column name -> text.
fn read_rows(dir: &Path) -> (String, Vec<Vec<(String, String)>>) {
    let text = std::fs::read_to_string(dir.join("results.csv")).expect("results.csv");
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .expect("header")
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            assert_eq!(cells.len(), header.len(), "ragged row: {l}");
            header
                .iter()
                .cloned()
                .zip(cells.iter().map(|c| c.to_string()))
                .collect()
        })
        .collect();
    (text, rows)
}

fn cell<'a>(row: &'a [(String, String)], key: &str) -> &'a str {
    row.iter()
        .find(|(k, _)| k == key)
        .map(|(_, v)| v.as_str())
        .unwrap_or_else(|| panic!("no column {key}"))
}

fn num(row: &[(String, String)], key: &str) -> f64 {
    let v = cell(row, key);
    v.parse()
        .unwrap_or_else(|e| panic!("column {key} = {v:?} is not a number: {e}"))
}

const LOSS_COLUMNS: [&str; 4] = [
    "max_yaw_rate_loss_pct",
    "max_sideslip_loss_pct",
    "min_sideslip_loss_pct",
    "max_lateral_acceleration_loss_pct",
];

fn largest_loss(row: &[(String, String)]) -> f64 {
    LOSS_COLUMNS
        .iter()
        .map(|k| num(row, k).abs())
        .fold(0.0, f64::max)
}

/// Every output file but summary.json, by name.
fn output_files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .expect("out dir")
        .map(|e| e.expect("dir entry").path())
        .filter(|p| p.file_name().is_some_and(|n| n != "summary.json"))
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).expect("read output"),
            )
        })
        .collect();
    files.sort();
    files
}

/// summary.json without what may differ between equal runs (timing, thread count).
fn summary_without_timing(dir: &Path) -> Value {
    let mut v: Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("summary.json")).expect("summary.json"),
    )
    .expect("JSON");
    for key in ["wall_time_s", "runs_per_s", "threads"] {
        v.as_object_mut().expect("object").remove(key);
    }
    v
}

/// A loss map CSV: (x values, y values, cells[y][x]).
type Matrix = (Vec<String>, Vec<String>, Vec<Vec<Option<f64>>>);

fn read_map(path: &Path) -> Matrix {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .expect("map header")
        .split(',')
        .map(str::to_string)
        .collect();
    let xs = header[1..].to_vec();
    let mut ys = Vec::new();
    let mut cells = Vec::new();
    for l in lines {
        let c: Vec<&str> = l.split(',').collect();
        assert_eq!(c.len(), header.len(), "ragged map row: {l}");
        ys.push(c[0].to_string());
        cells.push(
            c[1..]
                .iter()
                .map(|v| (!v.is_empty()).then(|| v.parse::<f64>().expect("map cell")))
                .collect(),
        );
    }
    (xs, ys, cells)
}

/// Checks that `text` is one well-formed XML element (tags nest and close, attributes
/// are quoted, `&` starts a known entity, no stray `<`); returns the element names seen.
fn check_xml(text: &str) -> Vec<String> {
    fn check_entities(s: &str, at: &str) {
        let mut rest = s;
        while let Some(i) = rest.find('&') {
            let tail = &rest[i + 1..];
            let end = tail
                .find(';')
                .unwrap_or_else(|| panic!("unterminated entity in {at}"));
            let name = &tail[..end];
            let known = ["amp", "lt", "gt", "quot", "apos"].contains(&name)
                || name.strip_prefix('#').is_some_and(|n| {
                    n.strip_prefix('x').map_or_else(
                        || n.parse::<u32>().is_ok(),
                        |h| u32::from_str_radix(h, 16).is_ok(),
                    )
                });
            assert!(known, "unknown entity &{name}; in {at}");
            rest = &tail[end + 1..];
        }
        assert!(!s.contains('<'), "stray '<' in {at}");
    }
    let mut stack: Vec<String> = Vec::new();
    let mut names = Vec::new();
    let mut rest = text.trim();
    let mut roots = 0;
    while !rest.is_empty() {
        let Some(lt) = rest.find('<') else {
            assert!(!stack.is_empty(), "text outside the root: {rest:.40}");
            check_entities(rest, "text");
            break;
        };
        let (content, tail) = rest.split_at(lt);
        if !content.trim().is_empty() {
            assert!(!stack.is_empty(), "text outside the root: {content:.40}");
        }
        check_entities(content, "text");
        let gt = tail.find('>').expect("unclosed tag");
        let tag = &tail[1..gt];
        rest = &tail[gt + 1..];
        if let Some(name) = tag.strip_prefix('/') {
            let open = stack
                .pop()
                .unwrap_or_else(|| panic!("</{name}> without a start"));
            assert_eq!(open, name.trim(), "</{name}> closes <{open}>");
            continue;
        }
        let self_closing = tag.ends_with('/');
        let body = tag.trim_end_matches('/');
        let name_end = body.find(char::is_whitespace).unwrap_or(body.len());
        let name = &body[..name_end];
        assert!(
            !name.is_empty()
                && name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_:.".contains(c)),
            "bad element name {name:?}"
        );
        // Attributes: name="value" pairs, each name once.
        let mut attrs = body[name_end..].trim();
        let mut seen = Vec::new();
        while !attrs.is_empty() {
            let eq = attrs
                .find('=')
                .unwrap_or_else(|| panic!("attribute without value in <{name}>"));
            let attr = attrs[..eq].trim();
            assert!(
                !attr.is_empty() && !attr.contains(char::is_whitespace),
                "bad attribute {attr:?}"
            );
            assert!(!seen.contains(&attr), "attribute {attr} twice in <{name}>");
            seen.push(attr);
            let after = attrs[eq + 1..].trim_start();
            let quote = after.chars().next().expect("attribute value");
            assert!(
                quote == '"' || quote == '\'',
                "unquoted attribute {attr} in <{name}>"
            );
            let close = after[1..]
                .find(quote)
                .expect("unterminated attribute value");
            check_entities(&after[1..1 + close], "an attribute");
            attrs = after[close + 2..].trim_start();
        }
        if stack.is_empty() {
            roots += 1;
        }
        names.push(name.to_string());
        if !self_closing {
            stack.push(name.to_string());
        }
    }
    assert!(stack.is_empty(), "unclosed elements: {stack:?}");
    assert_eq!(roots, 1, "one root element");
    names
}

#[test]
fn xml_checker_refuses_broken_xml() {
    assert_eq!(
        check_xml("<svg a=\"1\"><g><title>x &amp; y</title></g></svg>").len(),
        3
    );
    for broken in [
        "<svg><g></svg>",
        "<svg a=1></svg>",
        "<svg><title>a & b</title></svg>",
        "<svg></svg><svg></svg>",
        "<svg a=\"1\" a=\"2\"></svg>",
    ] {
        assert!(
            std::panic::catch_unwind(|| check_xml(broken)).is_err(),
            "accepted {broken}"
        );
    }
}

#[test]
fn small_campaign_reference_deviations_maps_and_thread_independence() {
    let dir = temp_dir("small");
    let file = write_campaign(&dir, SMALL);
    let out1 = dir.join("t1");
    let out2 = dir.join("t2");
    let run1 = ok(&[
        "campaign",
        &file,
        "--threads",
        "1",
        "--out",
        out1.to_str().unwrap(),
    ]);
    let run2 = ok(&[
        "campaign",
        &file,
        "--threads",
        "2",
        "--out",
        out2.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&run2.stdout).into_owned();
    let without_timing = |s: &str| -> String {
        s.lines()
            .filter(|l| !l.starts_with("wall time") && !l.starts_with("files in"))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(
        without_timing(&String::from_utf8_lossy(&run1.stdout)),
        without_timing(&stdout),
        "the printed tables differ between --threads 1 and 2"
    );
    assert!(
        stdout.contains("Table 1") && stdout.contains("Table 2"),
        "{stdout}"
    );
    // Not a terminal, no --progress: no progress line.
    let stderr = String::from_utf8_lossy(&run2.stderr);
    assert!(
        !stderr.contains("runs/s"),
        "progress without a terminal: {stderr}"
    );

    // Same bytes whatever the thread count.
    let files1 = output_files(&out1);
    let files2 = output_files(&out2);
    let names: Vec<&str> = files1.iter().map(|(n, _)| n.as_str()).collect();
    for expected in [
        "results.csv",
        "tables.txt",
        "loss_map_max_yaw_rate.csv",
        "loss_map_max_yaw_rate.svg",
        "loss_map_max_sideslip.csv",
        "loss_map_max_sideslip.svg",
        "loss_map_min_sideslip.csv",
        "loss_map_min_sideslip.svg",
        "loss_map_max_lateral_acceleration.csv",
        "loss_map_max_lateral_acceleration.svg",
    ] {
        assert!(names.contains(&expected), "no {expected} in {names:?}");
    }
    assert_eq!(files1.len(), files2.len());
    for ((n1, b1), (n2, b2)) in files1.iter().zip(&files2) {
        assert_eq!(n1, n2);
        assert!(b1 == b2, "{n1} differs between --threads 1 and 2");
    }
    assert_eq!(summary_without_timing(&out1), summary_without_timing(&out2));

    let (_, rows) = read_rows(&out1);
    assert_eq!(rows.len(), 1 + 12, "reference + 3 x 4 faults");

    // The fault-free row against `bench run --sim`.
    let run_dir = dir.join("run");
    ok(&["run", "--sim", "--out", run_dir.to_str().unwrap()]);
    let summary: Value = serde_json::from_str(
        &std::fs::read_to_string(run_dir.join("summary.json")).expect("summary.json"),
    )
    .expect("JSON");
    let reference = &rows[0];
    assert_eq!(cell(reference, "fault"), "none");
    for (csv_key, json_key) in [
        ("max_yaw_rate_deg_s", "max_yaw_rate_deg_s"),
        ("max_sideslip_deg", "max_sideslip_deg"),
        ("min_sideslip_deg", "min_sideslip_deg"),
        (
            "max_lateral_acceleration_m_s2",
            "max_lateral_acceleration_m_s2",
        ),
    ] {
        let expected = summary["indicators"][json_key]
            .as_f64()
            .unwrap_or_else(|| panic!("bench run summary has no {json_key}"));
        let got = num(reference, csv_key);
        assert!(
            (got - expected).abs() <= 1e-12 * expected.abs().max(1.0),
            "{csv_key}: campaign reference {got}, bench run {expected}"
        );
    }

    // Longer cuts inside the steer deviate more than tiny ones.
    let faults = &rows[1..];
    let mut warned_long = 0;
    for start in ["1.000", "1.050", "1.100"] {
        let at = |d: &str| {
            faults
                .iter()
                .find(|r| cell(r, "start_s") == start && cell(r, "duration_s") == d)
                .unwrap_or_else(|| panic!("no fault at start {start} duration {d}"))
        };
        let short = at("0.010");
        let long = at("0.100");
        assert!(
            largest_loss(long) > largest_loss(short) + 0.1,
            "start {start}: 0.1 s cut loss {} % not above 0.01 s cut loss {} %",
            largest_loss(long),
            largest_loss(short)
        );
        assert_eq!(
            cell(short, "warnings"),
            "0",
            "start {start}: 0.01 s cut warns"
        );
        assert!(num(long, "dropped_b2_b1") > num(short, "dropped_b2_b1"));
        warned_long += usize::from(cell(long, "warnings") != "0");
    }
    assert!(warned_long > 0, "no 0.1 s cut raised a warning");

    // Loss maps: x = start (3), y = duration (4), each cell the fault's loss.
    for (key, loss_col) in [
        ("max_yaw_rate", "max_yaw_rate_loss_pct"),
        ("max_sideslip", "max_sideslip_loss_pct"),
        ("min_sideslip", "min_sideslip_loss_pct"),
        (
            "max_lateral_acceleration",
            "max_lateral_acceleration_loss_pct",
        ),
    ] {
        let (xs, ys, cells) = read_map(&out1.join(format!("loss_map_{key}.csv")));
        assert_eq!(xs, ["1.000", "1.050", "1.100"], "{key} map columns");
        assert_eq!(ys, ["0.010", "0.040", "0.070", "0.100"], "{key} map rows");
        assert_eq!(cells.iter().map(Vec::len).sum::<usize>(), 12);
        for r in faults {
            let x = xs.iter().position(|v| v == cell(r, "start_s")).unwrap();
            let y = ys.iter().position(|v| v == cell(r, "duration_s")).unwrap();
            let in_map = cells[y][x].expect("every cell ran");
            assert!(
                (in_map - num(r, loss_col)).abs() < 1e-6,
                "{key} map cell ({x}, {y}) = {in_map}, results.csv {}",
                num(r, loss_col)
            );
        }
        let svg = std::fs::read_to_string(out1.join(format!("loss_map_{key}.svg"))).unwrap();
        let elements = check_xml(&svg);
        assert_eq!(elements[0], "svg");
        let classed = svg.matches("class=\"cell ").count();
        assert_eq!(classed, 12, "{key} heatmap cells");
        // Each cell's class agrees with the flags in results.csv.
        let warn_col = loss_col.replace("loss_pct", "warning");
        let err_col = loss_col.replace("loss_pct", "error");
        let expected_warnings = faults
            .iter()
            .filter(|r| cell(r, &warn_col) == "1" && cell(r, &err_col) == "0")
            .count();
        assert_eq!(
            svg.matches("class=\"cell warning\"").count(),
            expected_warnings,
            "{key} warning cells"
        );
        assert_eq!(
            svg.matches("<title>").count(),
            12 + 1,
            "{key}: one tooltip per cell and the document title"
        );
    }

    // The terminal's worst faults: the largest loss first; survivors counted.
    let mut by_loss: Vec<(f64, &str)> = faults
        .iter()
        .map(|r| {
            let worst = LOSS_COLUMNS
                .iter()
                .map(|k| num(r, k))
                .fold(f64::NEG_INFINITY, f64::max);
            (worst, cell(r, "fault"))
        })
        .collect();
    by_loss.sort_by(|a, b| b.0.total_cmp(&a.0));
    let listed: Vec<&str> = stdout
        .lines()
        .skip_while(|l| !l.starts_with("Worst faults"))
        .skip(1)
        .take_while(|l| l.starts_with("  #"))
        .collect();
    assert_eq!(listed.len(), 5, "{stdout}");
    assert!(
        listed[0].starts_with(&format!("  #{:<5} ", by_loss[0].1)),
        "worst fault is #{} ({} %), printed: {}",
        by_loss[0].1,
        by_loss[0].0,
        listed[0]
    );
    assert!(
        listed[0].contains(&format!("{:+.2} %", by_loss[0].0)),
        "{}",
        listed[0]
    );
    let survivors = faults.iter().filter(|r| cell(r, "error") == "0").count();
    assert!(
        stdout.contains(&format!("Survived: {survivors} of 12 faults")),
        "{stdout}"
    );

    // --limit: the first faults only, same rows; --progress always shows progress.
    let out3 = dir.join("limit");
    let limited_run = ok(&[
        "campaign",
        &file,
        "--limit",
        "5",
        "--progress",
        "always",
        "--out",
        out3.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&limited_run.stderr);
    assert!(
        stderr.contains("5/5 runs") && stderr.contains("runs/s") && stderr.contains("ETA"),
        "{stderr}"
    );
    let (_, limited) = read_rows(&out3);
    assert_eq!(limited.len(), 1 + 5);
    assert_eq!(limited[..], rows[..6]);
    let _ = std::fs::remove_dir_all(&dir);
}

const DELAY: &str = r#"name = "test_delay"
maneuver = "iso7401_step"

[fault]
name = "c1_delay"
direction = "B2->B1"
messages = ["YRS_Data", "SAS_Data"]
action = "delay"

[grid]
start = 1.0
duration = 0.5
delay = [0.01, 0.03, 0.06, 0.1]
"#;

#[test]
fn delay_campaign_loses_more_with_a_longer_delay() {
    let dir = temp_dir("delay");
    let file = write_campaign(&dir, DELAY);
    let out = dir.join("o");
    ok(&["campaign", &file, "--out", out.to_str().unwrap()]);
    let (_, rows) = read_rows(&out);
    assert_eq!(rows.len(), 1 + 4);
    let faults = &rows[1..];
    let delays: Vec<&str> = faults.iter().map(|r| cell(r, "delay")).collect();
    assert_eq!(delays, ["0.01", "0.03", "0.06", "0.1"]);
    // Delayed, not dropped.
    for r in faults {
        assert_eq!(num(r, "dropped_b2_b1"), 0.0);
    }
    let yaw: Vec<f64> = faults
        .iter()
        .map(|r| num(r, "max_yaw_rate_loss_pct"))
        .collect();
    assert!(
        yaw.windows(2).all(|w| w[1] > w[0]),
        "yaw-rate loss does not grow with the delay: {yaw:?}"
    );
    assert!(yaw[0] > 0.0 && yaw[3] > yaw[0] + 5.0, "{yaw:?}");
    // Beyond the VDC's sensor timeout the VDC runs degraded, longer for longer delays.
    let degraded: Vec<f64> = faults
        .iter()
        .map(|r| num(r, "vdc_degraded_steps"))
        .collect();
    assert_eq!(degraded[0], 0.0, "{degraded:?}");
    assert!(degraded[3] > degraded[2], "{degraded:?}");
    // One swept axis: the map is one row (the fixed start) of four delays.
    let (xs, ys, cells) = read_map(&out.join("loss_map_max_yaw_rate.csv"));
    assert_eq!(xs, delays);
    assert_eq!(ys, ["1.000"]);
    assert_eq!(cells[0].len(), 4);
    let summary = summary_without_timing(&out);
    assert_eq!(summary["action"], "delay");
    assert_eq!(summary["parameter"], "delay");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn zero_probability_loss_changes_nothing_and_a_frozen_counter_is_rejected() {
    let dir = temp_dir("zero");
    let loss = r#"name = "test_loss"
[fault]
direction = "B2->B1"
messages = ["YRS_Data", "SAS_Data"]
action = "loss"
[grid]
start = 1.0
duration = 0.3
probability = [0.0, 0.5]
"#;
    let file = write_campaign(&dir, loss);
    let out = dir.join("loss");
    ok(&["campaign", &file, "--out", out.to_str().unwrap()]);
    let (_, rows) = read_rows(&out);
    assert_eq!(rows.len(), 1 + 2);
    let (reference, none, half) = (&rows[0], &rows[1], &rows[2]);
    assert_eq!(cell(none, "probability"), "0.0");
    for k in LOSS_COLUMNS {
        assert_eq!(num(none, k), 0.0, "{k} with probability 0");
    }
    for k in ["max_yaw_rate_deg_s", "min_sideslip_deg"] {
        assert_eq!(cell(none, k), cell(reference, k), "{k}");
    }
    assert_eq!(num(none, "dropped_b2_b1"), 0.0);
    assert_eq!(cell(none, "warnings"), "0");
    assert!(
        num(half, "dropped_b2_b1") > 10.0,
        "probability 0.5 dropped too few"
    );
    assert!(largest_loss(half) > 0.0);

    let freeze = r#"name = "test_freeze"
[fault]
direction = "B2->B1"
messages = ["YRS_Data"]
action = "counter_freeze"
counter = "YRS_AliveCounter"
[grid]
start = 1.2
duration = [0.02, 0.2]
"#;
    let file = write_campaign(&dir, freeze);
    let out = dir.join("freeze");
    ok(&["campaign", &file, "--out", out.to_str().unwrap()]);
    let (_, rows) = read_rows(&out);
    assert_eq!(rows.len(), 1 + 2);
    let long = &rows[2];
    assert_eq!(num(long, "dropped_b2_b1"), 0.0, "the gateway forwards them");
    assert!(
        num(long, "vdc_degraded_steps") > 0.0,
        "the VDC accepted frames with a frozen counter"
    );
    assert!(largest_loss(long) > largest_loss(&rows[1]));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_campaign_files_name_file_line_and_column() {
    let dir = temp_dir("bad");
    let fails = |text: &str| {
        let file = write_campaign(&dir, text);
        let out = bench(&["campaign", &file, "--out", dir.join("o").to_str().unwrap()]);
        assert!(!out.status.success(), "accepted:\n{text}");
        assert!(!dir.join("o").exists(), "files written for a bad campaign");
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        // One `error: ` in front of the position, not a second one after it.
        assert!(err.starts_with(&format!("error: {file}:")), "{err}");
        assert_eq!(err.matches("error:").count(), 1, "{err}");
        (file, err)
    };

    let (file, err) = fails(&SMALL.replace("seed = 0", "seed = 0\nspeed = 3"));
    assert!(err.contains(&format!("{file}:4:1:")), "{err}");
    assert!(err.contains("speed"), "{err}");

    // The message name itself, inside the array.
    let (file, err) = fails(&SMALL.replace("\"SAS_Data\"", "\"NoSuchMessage\""));
    assert!(err.contains(&format!("{file}:7:25:")), "{err}");
    assert!(err.contains("NoSuchMessage"), "{err}");

    let (file, err) = fails(&SMALL.replace("step = 0.03", "step = 0.0"));
    assert!(err.contains(&format!("{file}:12:12:")), "{err}");

    // A bad action parameter in the template: at its value.
    let (file, err) =
        fails(&SMALL.replace("action = \"drop\"", "action = \"loss\"\nprobability = 1.5"));
    assert!(err.contains(&format!("{file}:9:15:")), "{err}");
    assert!(err.contains("probability"), "{err}");

    // A required parameter missing: at the action.
    let (file, err) = fails(&SMALL.replace("action = \"drop\"", "action = \"loss\""));
    assert!(err.contains(&format!("{file}:8:10:")), "{err}");
    assert!(err.contains("needs `probability`"), "{err}");

    // A swept value the action refuses: at the grid axis, naming the point.
    let (file, err) = fails(
        &SMALL
            .replace("action = \"drop\"", "action = \"loss\"")
            .replace(
                "[thresholds]",
                "probability = { from = 0.5, to = 1.5, step = 0.5 }\n\n[thresholds]",
            ),
    );
    assert!(err.contains(&format!("{file}:14:15:")), "{err}");
    assert!(err.contains("probability 1.5"), "{err}");

    // Window keys belong to the grid.
    let (file, err) = fails(&SMALL.replace("action = \"drop\"", "action = \"drop\"\nstart = 1.0"));
    assert!(err.contains(&format!("{file}:9:1:")), "{err}");
    assert!(err.contains("grid.start"), "{err}");

    // Two swept parameters.
    let (file, err) = fails(&SMALL.replace(
        "[thresholds]",
        "delay = [0.01]\njitter = [0.01]\n\n[thresholds]",
    ));
    assert!(err.contains(&format!("{file}:15:1:")), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ctrl_c_writes_the_finished_runs_marked_partial() {
    use std::io::Read;
    use std::process::Stdio;
    let dir = temp_dir("interrupt");
    let out = dir.join("o");
    let mut child = Command::new(env!("CARGO_BIN_EXE_bench"))
        .args([
            "campaign",
            "--threads",
            "1",
            "--progress",
            "always",
            "--out",
            out.to_str().unwrap(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start bench campaign");
    // Wait for the first progress line (the fault-free run is done), then Ctrl-C.
    let mut stderr = child.stderr.take().expect("stderr");
    let mut seen = Vec::new();
    let mut buf = [0u8; 256];
    while !String::from_utf8_lossy(&seen).contains(" runs") {
        let n = stderr.read(&mut buf).expect("read stderr");
        assert!(
            n > 0,
            "bench ended before any progress: {}",
            String::from_utf8_lossy(&seen)
        );
        seen.extend_from_slice(&buf[..n]);
    }
    let pid = i32::try_from(child.id()).expect("pid");
    // SAFETY: signals the child this test started.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGINT) }, 0);
    let mut rest = String::new();
    stderr.read_to_string(&mut rest).expect("read stderr");
    let status = child.wait().expect("wait");
    assert_eq!(status.code(), Some(130), "stderr: {rest}");
    assert!(rest.contains("partial"), "{rest}");
    let summary: Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("summary.json")).expect("summary.json"),
    )
    .expect("JSON");
    assert_eq!(summary["partial"], Value::Bool(true));
    let run = summary["faults_run"].as_u64().expect("faults_run");
    assert!(run < 1310, "all {run} faults ran despite Ctrl-C");
    let (_, rows) = read_rows(&out);
    assert_eq!(rows.len() as u64, 1 + run);
    let indices: Vec<u64> = rows[1..].iter().map(|r| num(r, "fault") as u64).collect();
    assert!(
        indices.windows(2).all(|w| w[0] < w[1]),
        "rows not in fault order"
    );
    // The maps hold the finished runs; the rest are marked not run.
    let (xs, ys, cells) = read_map(&out.join("loss_map_max_yaw_rate.csv"));
    assert_eq!((xs.len(), ys.len()), (131, 10));
    let filled = cells.iter().flatten().filter(|c| c.is_some()).count() as u64;
    assert_eq!(filled, run);
    let svg = std::fs::read_to_string(out.join("loss_map_max_yaw_rate.svg")).unwrap();
    check_xml(&svg);
    assert_eq!(
        svg.matches("class=\"cell not-run\"").count() as u64,
        1310 - run
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_third_swept_axis_is_folded_into_each_map_cell_by_its_worst_loss() {
    let dir = temp_dir("fold");
    let text = SMALL
        .replace(
            "start = { from = 1.0, to = 1.1, step = 0.05 }",
            "start = [1.0, 1.1]",
        )
        .replace(
            "duration = { from = 0.01, to = 0.1, step = 0.03 }",
            "duration = [0.04, 0.1]\nevery_nth = [1, 3]",
        );
    let file = write_campaign(&dir, &text);
    let out = dir.join("o");
    ok(&["campaign", &file, "--out", out.to_str().unwrap()]);
    let (_, rows) = read_rows(&out);
    let faults = &rows[1..];
    assert_eq!(faults.len(), 2 * 2 * 2);
    // Fault order: start outer, duration, then the parameter inner.
    let order: Vec<(&str, &str, &str)> = faults
        .iter()
        .map(|r| {
            (
                cell(r, "start_s"),
                cell(r, "duration_s"),
                cell(r, "every_nth"),
            )
        })
        .collect();
    assert_eq!(order[0], ("1.000", "0.040", "1"));
    assert_eq!(order[1], ("1.000", "0.040", "3"));
    assert_eq!(order[2], ("1.000", "0.100", "1"));
    assert_eq!(order[7], ("1.100", "0.100", "3"));
    // Every third frame dropped: fewer drops than all of them.
    assert!(num(&faults[1], "dropped_b2_b1") < num(&faults[0], "dropped_b2_b1"));
    let (xs, ys, cells) = read_map(&out.join("loss_map_max_yaw_rate.csv"));
    assert_eq!(xs, ["1.000", "1.100"]);
    assert_eq!(ys, ["0.040", "0.100"]);
    for (y, d) in ys.iter().enumerate() {
        for (x, s) in xs.iter().enumerate() {
            let worst = faults
                .iter()
                .filter(|r| cell(r, "start_s") == s && cell(r, "duration_s") == d)
                .map(|r| num(r, "max_yaw_rate_loss_pct"))
                .fold(f64::NEG_INFINITY, f64::max);
            let got = cells[y][x].expect("cell ran");
            assert!((got - worst).abs() < 1e-6, "cell {s} {d}: {got} vs {worst}");
        }
    }
    let svg = std::fs::read_to_string(out.join("loss_map_max_yaw_rate.svg")).unwrap();
    check_xml(&svg);
    assert_eq!(svg.matches("class=\"cell ").count(), 4);
    assert!(svg.contains("worst over 2 every_nth values"), "{svg}");
    let _ = std::fs::remove_dir_all(&dir);
}

const YAW_OFFSET: &str = r#"name = "test_yaw_offset"
[fault]
name = "yaw_offset"
direction = "B2->B1"
action = "signal_offset"
signal = "YRS_Data.YawRate"

[[extra_fault]]
name = "yrs_checksum_repair"
direction = "B2->B1"
message = "YRS_Data"
action = "checksum_recompute"
checksum = "YRS_Checksum"

[grid]
start = 1.2
duration = 0.3
value = [0.0, 10.0]
"#;

#[test]
fn a_corrupted_yaw_rate_reaches_the_vdc_only_with_its_checksum_repaired() {
    let dir = temp_dir("offset");
    let file = write_campaign(&dir, YAW_OFFSET);
    let out = dir.join("repaired");
    ok(&["campaign", &file, "--out", out.to_str().unwrap()]);
    let (_, rows) = read_rows(&out);
    assert_eq!(rows.len(), 1 + 2);
    let (zero, ten) = (&rows[1], &rows[2]);
    assert_eq!(cell(zero, "value"), "0.0");
    for k in LOSS_COLUMNS {
        assert_eq!(
            cell(zero, k),
            "0.000000",
            "{k}: an offset of 0 changed the run"
        );
    }
    assert_eq!(
        num(ten, "vdc_degraded_steps"),
        0.0,
        "repaired frames rejected"
    );
    assert!(largest_loss(ten) > 1.0, "a 10 deg/s offset changed nothing");

    // Without the extra fault the offset breaks the checksum: the VDC rejects the frames.
    let unrepaired = YAW_OFFSET.replace(
        &YAW_OFFSET
            [YAW_OFFSET.find("[[extra_fault]]").unwrap()..YAW_OFFSET.find("[grid]").unwrap()],
        "",
    );
    let file = write_campaign(&dir, &unrepaired);
    let out = dir.join("broken");
    ok(&["campaign", &file, "--out", out.to_str().unwrap()]);
    let (_, rows) = read_rows(&out);
    assert!(
        num(&rows[2], "vdc_degraded_steps") > 0.0,
        "broken checksums accepted"
    );
    assert_eq!(cell(&rows[1], "warnings"), "0");

    // An extra fault's mistake is located in its own table.
    let bad = YAW_OFFSET.replace("checksum = \"YRS_Checksum\"", "checksum = \"YRS_Chksum\"");
    let file = write_campaign(&dir, &bad);
    let out = bench(&["campaign", &file]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&format!("{file}:13:12:")), "{err}");
    assert!(err.contains("YRS_Chksum"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_closed_stdout_loses_the_tables_not_the_files() {
    use std::process::Stdio;
    let dir = temp_dir("pipe");
    let file = write_campaign(&dir, DELAY);
    let normal = dir.join("normal");
    ok(&["campaign", &file, "--out", normal.to_str().unwrap()]);
    let closed = dir.join("closed");
    let (reader, writer) = std::io::pipe().expect("pipe");
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_bench"))
        .args(["campaign", &file, "--out", closed.to_str().unwrap()])
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .expect("run bench");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(output_files(&normal), output_files(&closed));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs `bench campaign FILE --shard K/N --out DIR` for each spec; returns the dirs.
fn run_shards(campaign: &str, root: &Path, tag: &str, specs: &[&str]) -> Vec<String> {
    specs
        .iter()
        .map(|spec| {
            let dir = root.join(format!("{tag}_{}", spec.replace('/', "of")));
            let dir = dir.display().to_string();
            ok(&[
                "campaign",
                campaign,
                "--shard",
                spec,
                "--out",
                &dir,
                "--threads",
                "2",
            ]);
            dir
        })
        .collect()
}

fn merge(dirs: &[String], out: &Path) -> Output {
    let mut args = vec!["campaign", "--merge"];
    args.extend(dirs.iter().map(String::as_str));
    let out = out.display().to_string();
    args.extend(["--out", &out]);
    bench(&args)
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn shards_merge_into_the_bytes_of_one_run() {
    let dir = temp_dir("shards_merge");
    let campaign = write_campaign(&dir, SMALL);
    let single = dir.join("single");
    ok(&[
        "campaign",
        &campaign,
        "--out",
        &single.display().to_string(),
        "--threads",
        "1",
    ]);
    let (single_csv, single_rows) = read_rows(&single);
    assert_eq!(single_rows.len(), 13, "12 faults and the fault-free run");

    let halves = run_shards(&campaign, &dir, "half", &["0/2", "1/2"]);
    for (k, shard) in halves.iter().enumerate() {
        let shard = Path::new(shard);
        let (_, rows) = read_rows(shard);
        assert_eq!(cell(&rows[0], "fault"), "none", "the fault-free run first");
        let faults: Vec<usize> = rows[1..]
            .iter()
            .map(|r| cell(r, "fault").parse().expect("fault index"))
            .collect();
        let expected: Vec<usize> = (0..12).filter(|i| i % 2 == k).collect();
        assert_eq!(
            faults, expected,
            "shard {k}/2 holds its faults in fault order"
        );
        // Each of its rows is the single run's row of that fault.
        for line in std::fs::read_to_string(shard.join("results.csv"))
            .unwrap()
            .lines()
        {
            assert!(
                single_csv.lines().any(|l| l == line),
                "shard row not in the single run: {line}"
            );
        }
        let summary = summary_without_timing(shard);
        assert_eq!(summary["shard"]["index"], k);
        assert_eq!(summary["shard"]["count"], 2);
        assert_eq!(summary["shard"]["faults_total"], 12);
        assert_eq!(summary["faults_run"], 6);
        let hash = summary["campaign_hash"].as_str().expect("campaign_hash");
        assert!(
            hash.starts_with("fnv1a64:") && hash.len() == 8 + 16,
            "hash {hash}"
        );
        assert_eq!(
            std::fs::read_to_string(shard.join("campaign.toml")).unwrap(),
            SMALL,
            "the shard carries its campaign"
        );
    }

    let merged = dir.join("merged");
    let out = merge(&halves, &merged);
    assert!(out.status.success(), "merge failed: {}", stderr(&out));
    let single_files = output_files(&single);
    assert_eq!(single_files.len(), 10, "results, tables and 8 map files");
    let merged_files = output_files(&merged);
    let names = |f: &[(String, Vec<u8>)]| f.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>();
    assert_eq!(names(&merged_files), names(&single_files));
    for ((name, a), (_, b)) in single_files.iter().zip(&merged_files) {
        assert!(
            a == b,
            "{name} differs between the single run and the merge"
        );
    }
    assert_eq!(
        summary_without_timing(&merged),
        summary_without_timing(&single)
    );
    // The terminal shows what tables.txt holds.
    let tables = std::fs::read_to_string(merged.join("tables.txt")).unwrap();
    assert!(String::from_utf8_lossy(&out.stdout).starts_with(&tables));

    // Three shards, named in another order, merge into the same bytes too.
    let mut thirds = run_shards(&campaign, &dir, "third", &["0/3", "1/3", "2/3"]);
    thirds.reverse();
    let merged3 = dir.join("merged3");
    let out = merge(&thirds, &merged3);
    assert!(out.status.success(), "merge failed: {}", stderr(&out));
    assert!(
        output_files(&merged3) == single_files,
        "3-shard merge differs"
    );
    assert_eq!(
        summary_without_timing(&merged3),
        summary_without_timing(&single)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_missing_or_repeated_shard_names_the_faults() {
    let dir = temp_dir("shards_missing");
    let campaign = write_campaign(&dir, SMALL);
    let shards = run_shards(&campaign, &dir, "s", &["0/2", "1/2"]);
    let merged = dir.join("merged");

    let out = merge(&shards[..1], &merged);
    assert!(!out.status.success(), "a missing shard must fail");
    let err = stderr(&out);
    assert!(
        err.contains("6 of the 12 faults are in no shard: 1, 3, 5, 7, 9, 11"),
        "the missing faults are named: {err}"
    );
    assert!(
        err.contains("no shard 1/2"),
        "the missing shard is named: {err}"
    );
    assert!(!merged.exists(), "nothing is written");

    let out = merge(
        &[shards[0].clone(), shards[1].clone(), shards[1].clone()],
        &merged,
    );
    assert!(!out.status.success(), "a repeated shard must fail");
    let err = stderr(&out);
    assert!(
        err.contains("6 faults are in more than one shard: 1, 3, 5, 7, 9, 11"),
        "the repeated faults are named: {err}"
    );
    assert!(!merged.exists(), "nothing is written");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn shards_of_different_campaigns_or_edited_rows_refuse_to_merge() {
    let dir = temp_dir("shards_different");
    let campaign = write_campaign(&dir, SMALL);
    let a = run_shards(&campaign, &dir, "a", &["0/2"]);
    // The same grid with another threshold: same faults, another campaign.
    let other_text = SMALL.replace("error_pct = 20.0", "error_pct = 30.0");
    assert_ne!(other_text, SMALL);
    let other = dir.join("other.toml");
    std::fs::write(&other, &other_text).unwrap();
    let b = run_shards(&other.display().to_string(), &dir, "b", &["1/2"]);
    let merged = dir.join("merged");
    let out = merge(&[a[0].clone(), b[0].clone()], &merged);
    assert!(!out.status.success(), "different campaigns must not merge");
    let err = stderr(&out);
    assert!(
        err.contains("different campaign files") && err.contains(&a[0]) && err.contains(&b[0]),
        "the error names both shards: {err}"
    );
    assert!(!merged.exists(), "nothing is written");

    // A shard whose results.csv was edited (one indicator value) is refused at its line.
    let good = run_shards(&campaign, &dir, "a", &["1/2"]);
    let csv_path = Path::new(&good[0]).join("results.csv");
    let text = std::fs::read_to_string(&csv_path).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let mut cells: Vec<String> = lines[2].split(',').map(str::to_string).collect();
    let value: f64 = cells[3].parse().expect("max yaw rate");
    cells[3] = (value * 1.5).to_string();
    lines[2] = cells.join(",");
    std::fs::write(&csv_path, lines.join("\n") + "\n").unwrap();
    let out = merge(&[a[0].clone(), good[0].clone()], &merged);
    assert!(!out.status.success(), "an edited row must not merge");
    let err = stderr(&out);
    assert!(
        err.contains("results.csv:3:") && err.contains("is not what this campaign reports"),
        "the edited line is named: {err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_shard_specs_and_conflicting_options_are_refused() {
    let dir = temp_dir("shards_bad_spec");
    let campaign = write_campaign(&dir, SMALL);
    let out_dir = dir.join("out").display().to_string();
    for (spec, expected) in [
        ("2/2", "K must be below N"),
        ("5/3", "K must be below N"),
        ("0/0", "N must be at least 1"),
        ("1", "expected K/N"),
        ("a/2", "not a whole number"),
        ("1/-2", "not a whole number"),
        ("", "expected K/N"),
    ] {
        let out = bench(&["campaign", &campaign, "--shard", spec, "--out", &out_dir]);
        assert_eq!(
            out.status.code(),
            Some(2),
            "--shard {spec:?} is a usage error"
        );
        let err = stderr(&out);
        assert!(
            err.contains(&format!("invalid value '{spec}' for '--shard <K/N>'"))
                && err.contains(expected),
            "--shard {spec:?}: {err}"
        );
    }
    let out = bench(&["campaign", &campaign, "--shard", "0/2"]);
    assert_eq!(out.status.code(), Some(2), "a shard needs --out");
    assert!(stderr(&out).contains("--out <DIR>"), "{}", stderr(&out));
    let out = bench(&["campaign", &campaign, "--merge", &out_dir]);
    assert_eq!(out.status.code(), Some(2), "--merge takes no campaign file");
    assert!(
        stderr(&out).contains("cannot be used with"),
        "{}",
        stderr(&out)
    );
    // An unsharded run's directory is not a shard.
    ok(&["campaign", &campaign, "--out", &out_dir, "--limit", "1"]);
    let out = merge(std::slice::from_ref(&out_dir), &dir.join("merged"));
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("not the output of `bench campaign --shard K/N`"),
        "{}",
        stderr(&out)
    );
    assert!(!Path::new(&out_dir).join("campaign.toml").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
