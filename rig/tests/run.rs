//! `bench run --sim` in-process (`rig::run::run` on the simulated buses): the default
//! rig (plant on B2, VDC on B1, the gateway between) in virtual time, and its files.
//!
//! - Pass-through: every frame crosses untouched, the VDC brakes and never degrades,
//!   no fault log is written.
//! - A cut of YRS_Data and SAS_Data B2->B1 for 0.2 s from t = 1.1 s (inside the step
//!   steer): the fault log shows drops of exactly those frames, in the window only;
//!   the VDC runs degraded; the car yaws and slips more than with the connector intact.
//! - The example script c1_cut.toml (50 ms from 1.0 s) drops in its window only.
//! - Two runs give identical files.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use fault_scripts::Script;
use rig::RigSetup;
use rig::inputs::load_script;
use rig::run::{Mode, run};
use rt_plant::metrics::PaperIndicators;
use serde_json::Value;

const CUT_SCRIPT: &str = r#"
version = 1
seed = 1

[[fault]]
name = "c1_cut_200ms"
direction = "B2->B1"
messages = ["YRS_Data", "SAS_Data"]
action = "drop"
start = 1.1
duration = 0.2
"#;

fn out_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rig_run_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// The default rig through `script` (none: pass everything), its files in `out`;
/// returns its report's text and summary.json.
fn run_sim(script: Option<&Path>, out: &Path) -> (String, Value) {
    let setup = RigSetup::default_rig(None).expect("the default rig");
    let parsed = match script {
        Some(p) => load_script(p, &setup.dbc).expect("the script"),
        None => Script::empty(),
    };
    let seed = parsed.seed;
    let report = run(
        &setup,
        &parsed,
        script,
        seed,
        Mode::Sim,
        &AtomicBool::new(false),
    )
    .expect("the run");
    report.write_files(out).expect("the files");
    let text = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    (
        report.text(),
        serde_json::from_str(&text).expect("summary.json is JSON"),
    )
}

fn indicators(summary: &Value) -> PaperIndicators {
    let i = &summary["indicators"];
    let f = |k: &str| {
        i[k].as_f64()
            .unwrap_or_else(|| panic!("summary.json has no indicators.{k}: {i}"))
    };
    PaperIndicators {
        max_yaw_rate: f("max_yaw_rate_deg_s").to_radians(),
        max_sideslip: f("max_sideslip_deg").to_radians(),
        min_sideslip: f("min_sideslip_deg").to_radians(),
        max_lateral_acceleration: f("max_lateral_acceleration_m_s2"),
    }
}

fn u(v: &Value, path: &[&str]) -> u64 {
    let mut x = v;
    for k in path {
        x = &x[*k];
    }
    x.as_u64()
        .unwrap_or_else(|| panic!("summary.json has no {}: {v}", path.join(".")))
}

/// The fault log's lines.
fn fault_log(dir: &Path) -> Vec<Value> {
    let text = std::fs::read_to_string(dir.join("faults.jsonl")).expect("faults.jsonl");
    text.lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect()
}

/// Asserts every logged action is a drop of SAS_Data or YRS_Data B2->B1 inside
/// `[from, until)`; returns the count per id (SAS, YRS).
fn assert_drops_in_window(log: &[Value], from: f64, until: f64) -> (usize, usize) {
    let (mut sas, mut yrs) = (0, 0);
    for line in log {
        let t = line["time_s"].as_f64().expect("time_s");
        assert!(
            (from..until).contains(&t),
            "fault action outside [{from}, {until}): {line}"
        );
        assert_eq!(line["dropped"], Value::Bool(true), "{line}");
        assert_eq!(line["direction"], "B2->B1", "{line}");
        match line["id"].as_str() {
            Some("0xC2") => sas += 1,
            Some("0x130") => yrs += 1,
            _ => panic!("dropped a frame that is neither SAS_Data nor YRS_Data: {line}"),
        }
    }
    (sas, yrs)
}

fn files_of(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .expect("out dir")
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().to_string(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    files.sort();
    files
}

fn assert_same_files(a: &Path, b: &Path) {
    let (fa, fb) = (files_of(a), files_of(b));
    let names = |f: &[(String, Vec<u8>)]| f.iter().map(|x| x.0.clone()).collect::<Vec<_>>();
    assert_eq!(names(&fa), names(&fb));
    for ((name, x), (_, y)) in fa.iter().zip(&fb) {
        assert!(x == y, "{name} differs between two runs of the same inputs");
    }
}

#[test]
fn pass_through_touches_nothing_and_a_cut_makes_the_car_yaw_more() {
    // (a) pass-through: everything crosses untouched.
    let pass_dir = out_dir("pass");
    let (text, pass) = run_sim(None, &pass_dir);
    println!("{text}");
    assert!(text.contains("max yaw rate"), "{text}");
    let on_rig = indicators(&pass);
    // Everything crossed, nothing was touched, the VDC braked and never degraded.
    for dir in ["B1->B2", "B2->B1"] {
        let received = u(&pass, &["gateway", dir, "received"]);
        assert!(received > 500, "{dir}: only {received} frames");
        assert_eq!(u(&pass, &["gateway", dir, "forwarded"]), received, "{dir}");
        assert_eq!(u(&pass, &["gateway", dir, "dropped"]), 0, "{dir}");
    }
    assert!(
        u(&pass, &["vdc", "interventions"]) > 0,
        "the VDC never braked"
    );
    assert_eq!(u(&pass, &["vdc", "degraded"]), 0);
    assert_eq!(u(&pass, &["vdc", "bad_checksum"]), 0);
    assert_eq!(u(&pass, &["vdc", "bad_counter"]), 0);
    assert!(!pass_dir.join("faults.jsonl").exists());

    // (b) the connector cut for 0.2 s inside the steer.
    let cut_dir = out_dir("cut");
    std::fs::create_dir_all(&cut_dir).unwrap();
    let script = cut_dir.join("cut.toml");
    std::fs::write(&script, CUT_SCRIPT).unwrap();
    let cut_out = cut_dir.join("out");
    let (text, cut) = run_sim(Some(&script), &cut_out);
    println!("{text}");
    let log = fault_log(&cut_out);
    let (sas, yrs) = assert_drops_in_window(&log, 1.1, 1.3);
    println!("cut: dropped {sas} SAS_Data, {yrs} YRS_Data frames");
    // Both are sent every 10 ms: 20 of each fall into 0.2 s.
    assert_eq!((sas, yrs), (20, 20));
    assert_eq!(u(&cut, &["gateway", "B2->B1", "dropped"]), 40);
    assert_eq!(u(&cut, &["gateway", "B1->B2", "dropped"]), 0);
    assert_eq!(
        u(&cut, &["gateway", "B2->B1", "forwarded"]) + 40,
        u(&cut, &["gateway", "B2->B1", "received"])
    );
    assert!(
        u(&cut, &["vdc", "degraded"]) > 0,
        "the VDC did not notice the cut"
    );
    let with_cut = indicators(&cut);
    assert!(
        with_cut.max_yaw_rate > 1.05 * on_rig.max_yaw_rate,
        "the cut should let the car yaw more: {:.3} vs {:.3} deg/s",
        with_cut.max_yaw_rate.to_degrees(),
        on_rig.max_yaw_rate.to_degrees()
    );
    let slip = |p: &PaperIndicators| p.min_sideslip.abs().max(p.max_sideslip.abs());
    assert!(
        slip(&with_cut) > 1.05 * slip(&on_rig),
        "the cut should let the car slip more: {:.3} vs {:.3} deg",
        slip(&with_cut).to_degrees(),
        slip(&on_rig).to_degrees()
    );

    // The paper's example fault: 50 ms from 1.0 s, drops in its window only.
    let example =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../fault-scripts/examples/c1_cut.toml");
    let example_out = out_dir("example");
    run_sim(Some(&example), &example_out);
    let (sas, yrs) = assert_drops_in_window(&fault_log(&example_out), 1.0, 1.05);
    assert_eq!((sas, yrs), (5, 5), "50 ms of two 10 ms messages");

    // (c) determinism: the same runs again give the same bytes.
    let again = out_dir("pass_again");
    run_sim(None, &again);
    assert_same_files(&pass_dir, &again);
    let cut_again = out_dir("cut_again");
    run_sim(Some(&script), &cut_again);
    let cut_files = files_of(&cut_out);
    assert_eq!(
        cut_files.iter().map(|f| f.0.as_str()).collect::<Vec<_>>(),
        ["faults.jsonl", "summary.json", "trace.csv", "vdc.csv"]
    );
    assert_same_files(&cut_out, &cut_again);

    for d in [pass_dir, cut_dir, example_out, again, cut_again] {
        let _ = std::fs::remove_dir_all(d);
    }
}
