//! The campaign engine in-process (`rig::campaign`), on small grids.
//!
//! The C1 cut (YRS_Data and SAS_Data dropped B2->B1) on 3 start times inside the step
//! steer's ramp (1.0, 1.05, 1.1 s; the steer starts at 1.0 s) x 4 durations (0.01,
//! 0.04, 0.07, 0.1 s):
//! - The fault-free row has the indicators `bench run --sim` reports.
//! - At every start the 0.1 s cut deviates more (largest loss over the four
//!   indicators) than the 0.01 s one; no 0.01 s cut raises a warning, some 0.1 s does.
//! - 1 and 2 worker threads write the same bytes in every file (summary.json but for
//!   its timing and thread count).
//! - Each loss map has one cell per grid point, holding that fault's loss in
//!   results.csv; each SVG heatmap is well-formed XML with one classed cell per point.
//! - The report names the worst faults (largest loss first) and the survivors.
//! - A limit runs only the first faults; progress is reported run by run.
//! - A stop request keeps the finished runs in fault order, marked partial.
//!
//! Other actions through the same template:
//! - A third swept axis (every_nth) is folded into each map cell by its worst loss.
//! - A C1 delay: the loss grows with the delay swept by the grid (0.01 .. 0.1 s).
//! - `loss` with probability 0 changes nothing (zero loss, nothing dropped); 0.5 drops.
//! - A frozen YRS alive counter: nothing is dropped, the VDC rejects the frames.
//! - A yaw-rate offset (with an extra fault repairing the checksum) of 0 changes nothing;
//!   10 deg/s changes the run and is accepted; without the repair the VDC rejects it.
//! - An unknown key, an unknown message, a bad step, a bad action parameter (in the
//!   template or swept by the grid) fail with file:line:col.
//!
//! Shards:
//! - Shards 0/2 and 1/2 (and 0..2/3, given in any order) merge into the same bytes as
//!   one run in every file (summary.json but for its timing); each shard holds only
//!   its faults, in fault order, and its summary names the shard, hash and fault count.
//! - A missing shard is an error naming the missing faults; a shard given twice names
//!   the faults present twice; nothing is written then.
//! - Shards of two campaign files refuse to merge, and so does an edited row.
//!
//! What only the command line does (arguments, exit statuses, signals, the progress
//! line, stdout) is tested in bench/tests/campaign_cli.rs.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

use fault_scripts::Script;
use rig::RigSetup;
use rig::campaign::CampaignRun;
use rig::campaign::shard::{self, ShardSpec};
use rig::run::Mode;
use test_support::campaign_files::*;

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

/// Loads, runs (on `threads`, `shard` of the campaign) and writes the campaign `file`
/// into `out`; returns what the terminal shows.
fn run_campaign(file: &str, out: &Path, threads: usize, shard: Option<ShardSpec>) -> String {
    let text = std::fs::read_to_string(file).expect("campaign file");
    let run = CampaignRun::load(text, file.to_string()).unwrap_or_else(|e| panic!("{e}"));
    let o = run
        .run(threads, shard, &AtomicBool::new(false), &mut |_, _| {})
        .unwrap_or_else(|e| panic!("{e}"))
        .expect("not stopped");
    o.write_files(out).unwrap_or_else(|e| panic!("{e}"));
    o.text()
}

/// The error loading the campaign `file` gives.
fn load_error(file: &str) -> String {
    let text = std::fs::read_to_string(file).expect("campaign file");
    match CampaignRun::load(text, file.to_string()) {
        Ok(_) => panic!("accepted:\n{file}"),
        Err(e) => e.to_string(),
    }
}

/// Runs shard `spec` of `campaign` into a folder of `root` for each spec; returns the
/// folders.
fn run_shards(campaign: &str, root: &Path, tag: &str, specs: &[&str]) -> Vec<String> {
    specs
        .iter()
        .map(|spec| {
            let dir = root.join(format!("{tag}_{}", spec.replace('/', "of")));
            let spec = shard::parse_spec(spec).expect("a shard spec");
            run_campaign(campaign, &dir, 2, Some(spec));
            dir.display().to_string()
        })
        .collect()
}

/// Merges the shard folders into `out`; the report's text, or the error.
fn merge(dirs: &[String], out: &Path) -> Result<String, String> {
    let dirs: Vec<std::path::PathBuf> = dirs.iter().map(Into::into).collect();
    let merged = shard::merge(&dirs).map_err(|e| e.to_string())?;
    let o = merged.outcome();
    o.write_files(out).map_err(|e| e.to_string())?;
    Ok(o.text())
}

#[test]
fn small_campaign_reference_deviations_maps_and_thread_independence() {
    let dir = temp_dir("small");
    let file = write_campaign(&dir, SMALL);
    let out1 = dir.join("t1");
    let out2 = dir.join("t2");
    let text1 = run_campaign(&file, &out1, 1, None);
    let stdout = run_campaign(&file, &out2, 2, None);
    assert_eq!(
        text1, stdout,
        "the printed tables differ between 1 and 2 threads"
    );
    assert!(
        stdout.contains("Table 1") && stdout.contains("Table 2"),
        "{stdout}"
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

    // The fault-free row against `bench run --sim` (rig::run::run in virtual time).
    let setup = RigSetup::default_rig(Some("iso7401_step")).unwrap();
    let run = rig::run::run(
        &setup,
        &Script::empty(),
        None,
        0,
        Mode::Sim,
        &AtomicBool::new(false),
    )
    .unwrap();
    let summary = run.summary_json().unwrap();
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

    // A limit runs the first faults only: the same rows.
    let out3 = dir.join("limit");
    let mut limited = CampaignRun::load(SMALL.to_string(), file.clone()).unwrap();
    limited.limit(5);
    let mut progress = Vec::new();
    let o = limited
        .run(1, None, &AtomicBool::new(false), &mut |done, total| {
            progress.push((done, total))
        })
        .unwrap()
        .expect("not stopped");
    o.write_files(&out3).unwrap();
    assert_eq!(progress.first(), Some(&(0, 5)));
    assert_eq!(progress.last(), Some(&(5, 5)));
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
    run_campaign(&file, &out, 2, None);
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
    run_campaign(&file, &out, 2, None);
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
    run_campaign(&file, &out, 2, None);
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
        let err = load_error(&file);
        assert!(err.starts_with(&format!("{file}:")), "{err}");
        assert!(!err.contains("error:"), "{err}");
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
    run_campaign(&file, &out, 2, None);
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
    run_campaign(&file, &out, 2, None);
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
    run_campaign(&file, &out, 2, None);
    let (_, rows) = read_rows(&out);
    assert!(
        num(&rows[2], "vdc_degraded_steps") > 0.0,
        "broken checksums accepted"
    );
    assert_eq!(cell(&rows[1], "warnings"), "0");

    // An extra fault's mistake is located in its own table.
    let bad = YAW_OFFSET.replace("checksum = \"YRS_Checksum\"", "checksum = \"YRS_Chksum\"");
    let file = write_campaign(&dir, &bad);
    let err = load_error(&file);
    assert!(err.contains(&format!("{file}:13:12:")), "{err}");
    assert!(err.contains("YRS_Chksum"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn shards_merge_into_the_bytes_of_one_run() {
    let dir = temp_dir("shards_merge");
    let campaign = write_campaign(&dir, SMALL);
    let single = dir.join("single");
    run_campaign(&campaign, &single, 1, None);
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
    let text = merge(&halves, &merged).expect("the halves merge");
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
    let tables = std::fs::read_to_string(merged.join("tables.txt")).unwrap();
    assert_eq!(text, tables);

    // Three shards, named in another order, merge into the same bytes too.
    let mut thirds = run_shards(&campaign, &dir, "third", &["0/3", "1/3", "2/3"]);
    thirds.reverse();
    let merged3 = dir.join("merged3");
    merge(&thirds, &merged3).expect("the thirds merge");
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

    let err = merge(&shards[..1], &merged).expect_err("a missing shard must fail");
    assert!(
        err.contains("6 of the 12 faults are in no shard: 1, 3, 5, 7, 9, 11"),
        "the missing faults are named: {err}"
    );
    assert!(
        err.contains("no shard 1/2"),
        "the missing shard is named: {err}"
    );
    assert!(!merged.exists(), "nothing is written");

    let err = merge(
        &[shards[0].clone(), shards[1].clone(), shards[1].clone()],
        &merged,
    )
    .expect_err("a repeated shard must fail");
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
    let err = merge(&[a[0].clone(), b[0].clone()], &merged)
        .expect_err("different campaigns must not merge");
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
    let err =
        merge(&[a[0].clone(), good[0].clone()], &merged).expect_err("an edited row must not merge");
    assert!(
        err.contains("results.csv:3:") && err.contains("is not what this campaign reports"),
        "the edited line is named: {err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_stop_request_keeps_the_finished_runs_in_fault_order_marked_partial() {
    let dir = temp_dir("stop");
    let run = CampaignRun::default_campaign().unwrap();
    let stop = AtomicBool::new(false);
    // Stop once 20 faults have finished (after the fault-free run).
    let o = run
        .run(2, None, &stop, &mut |done, _| {
            if done >= 20 {
                stop.store(true, Ordering::Relaxed);
            }
        })
        .unwrap()
        .expect("the fault-free run finished");
    assert!(o.partial);
    let done = o.rows.len();
    assert!((20..1310).contains(&done), "{done}");
    o.write_files(&dir).unwrap();
    let summary = summary_without_timing(&dir);
    assert_eq!(summary["partial"], serde_json::Value::Bool(true));
    assert_eq!(summary["faults_run"], done);
    let (_, rows) = read_rows(&dir);
    assert_eq!(rows.len(), 1 + done);
    let indices: Vec<u64> = rows[1..].iter().map(|r| num(r, "fault") as u64).collect();
    assert!(
        indices.windows(2).all(|w| w[0] < w[1]),
        "rows not in fault order"
    );
    // The maps hold the finished runs; the rest are marked not run.
    let (xs, ys, cells) = read_map(&dir.join("loss_map_max_yaw_rate.csv"));
    assert_eq!((xs.len(), ys.len()), (131, 10));
    let filled = cells.iter().flatten().filter(|c| c.is_some()).count();
    assert_eq!(filled, done);
    let svg = std::fs::read_to_string(dir.join("loss_map_max_yaw_rate.svg")).unwrap();
    check_xml(&svg);
    assert_eq!(svg.matches("class=\"cell not-run\"").count(), 1310 - done);
    // Stopped before the fault-free run finished: nothing to report.
    let stopped = AtomicBool::new(true);
    assert!(
        run.run(2, None, &stopped, &mut |_, _| {})
            .unwrap()
            .is_none()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
