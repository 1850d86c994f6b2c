//! `bench run --sim` as the binary: what only the command line does. The run itself
//! (files, faults, determinism) is tested in-process in rig/tests/run.rs.
//!
//! - The shipped rig files given with `--dbc`, `--map` and `--vehicle` give the bytes
//!   of the embedded defaults, and another vehicle file changes the run.
//! - A DBC without the rig's messages is a located error, exit 2.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

fn out_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rig_run_sim_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Runs `bench run --sim ARGS --out DIR`; returns stdout and summary.json.
fn bench_run(args: &[&str], out: &Path) -> (String, Value) {
    let output = Command::new(env!("CARGO_BIN_EXE_bench"))
        .args(["run", "--sim"])
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .expect("run bench");
    let stdout = String::from_utf8_lossy(&output.stdout).to_string();
    assert!(
        output.status.success(),
        "bench run {args:?} failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let text = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    (
        stdout,
        serde_json::from_str(&text).expect("summary.json is JSON"),
    )
}

fn repo_file(rel: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(rel)
        .to_string_lossy()
        .into_owned()
}

#[test]
fn rig_files_given_explicitly_run_as_the_embedded_defaults_and_a_vehicle_file_counts() {
    let embedded = out_dir("embedded");
    let explicit = out_dir("explicit");
    bench_run(&[], &embedded);
    let (dbc, map, vehicle) = (
        repo_file("deploy/rig/bench.dbc"),
        repo_file("deploy/rig/plant-map.toml"),
        repo_file("rt-plant/data/bmw_320i.toml"),
    );
    bench_run(
        &["--dbc", &dbc, "--map", &map, "--vehicle", &vehicle],
        &explicit,
    );
    for name in ["trace.csv", "vdc.csv"] {
        assert!(
            std::fs::read(embedded.join(name)).unwrap()
                == std::fs::read(explicit.join(name)).unwrap(),
            "{name}: the shipped files given explicitly differ from the embedded ones"
        );
    }
    // A heavier car through --vehicle: the run must change.
    let text = std::fs::read_to_string(&vehicle).unwrap();
    let heavier = text
        .lines()
        .map(|l| {
            if l.trim_start().starts_with("sprung_kg") {
                "sprung_kg = 1400.0".to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    assert_ne!(heavier, text, "no sprung_kg line in {vehicle}");
    let dir = out_dir("heavier");
    std::fs::create_dir_all(&dir).unwrap();
    let heavier_path = dir.join("heavier.toml");
    std::fs::write(&heavier_path, heavier).unwrap();
    let (_, base) = bench_run(&[], &out_dir("base"));
    let (_, heavy) = bench_run(
        &["--vehicle", heavier_path.to_str().unwrap()],
        &dir.join("out"),
    );
    assert_ne!(
        base["indicators"], heavy["indicators"],
        "--vehicle had no effect"
    );
}

#[test]
fn a_dbc_without_the_rig_messages_is_a_located_error() {
    let dir = out_dir("foreign_dbc");
    std::fs::create_dir_all(&dir).unwrap();
    let dbc = dir.join("foreign.dbc");
    std::fs::write(
        &dbc,
        "VERSION \"\"\n\nBU_: A\n\nBO_ 256 Foo: 8 A\n SG_ X : 0|8@1+ (1,0) [0|255] \"\" A\n",
    )
    .unwrap();
    let output = Command::new(env!("CARGO_BIN_EXE_bench"))
        .args(["run", "--sim", "--no-vdc", "--dbc"])
        .arg(&dbc)
        .output()
        .expect("run bench");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("plant-map.toml>:") && stderr.contains("unknown message `SAS_Data`"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}
