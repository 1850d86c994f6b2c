//! Every `bench` command with its stdout on a pipe whose reader is gone
//! (`bench plant run | head -1`): no panic, exit 0 when the command succeeded (the
//! status bench/src/output.rs documents), and the files it was asked for complete,
//! byte for byte the files of the same run with a working stdout.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

const BENCH: &str = env!("CARGO_BIN_EXE_bench");

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("broken_pipe_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create the test's temp dir");
    dir
}

/// Runs bench with stdout on a pipe whose read end is closed before bench starts, so
/// its first write to stdout already fails (EPIPE): deterministic, unlike a `head`
/// that may close after the text is written.
fn with_closed_stdout(args: &[&str]) -> Output {
    let (reader, writer) = std::io::pipe().expect("pipe");
    drop(reader);
    Command::new(BENCH)
        .args(args)
        .stdin(Stdio::null())
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .expect("run bench")
}

/// Runs bench normally; panics with its stderr when it fails.
fn with_stdout(args: &[&str]) -> String {
    let out = Command::new(BENCH)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("run bench");
    assert!(
        out.status.success(),
        "bench {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("UTF-8 stdout")
}

/// No panic, nothing about the pipe on stderr, exit 0.
fn assert_quiet_success(args: &[&str], out: &Output) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("panicked") && !stderr.contains("Broken pipe"),
        "bench {args:?} with a closed stdout:\n{stderr}"
    );
    assert_eq!(
        out.status.code(),
        Some(0),
        "bench {args:?} with a closed stdout exits 0 (documented in bench/src/output.rs); stderr:\n{stderr}"
    );
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn path_str(p: &Path) -> &str {
    p.to_str().expect("UTF-8 temp path")
}

#[test]
fn plant_run_writes_the_whole_trace_with_stdout_closed() {
    let dir = temp_dir("plant");
    let (reference, closed) = (dir.join("reference.csv"), dir.join("closed.csv"));
    let text = with_stdout(&[
        "plant",
        "run",
        "iso7401_step",
        "--out",
        path_str(&reference),
    ]);
    assert!(text.starts_with("vehicle:"), "{text}");
    let args = ["plant", "run", "iso7401_step", "--out", path_str(&closed)];
    let out = with_closed_stdout(&args);
    assert_quiet_success(&args, &out);
    let want = read(&reference);
    let rows = want.iter().filter(|&&b| b == b'\n').count();
    // The step steer runs several seconds at a millisecond-scale step: thousands of rows.
    assert!(rows > 1000, "reference trace has only {rows} lines");
    assert!(
        read(&closed) == want,
        "the trace written with stdout closed differs from the reference ({rows} lines)"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn run_sim_writes_every_file_with_stdout_closed() {
    let dir = temp_dir("run");
    let (reference, closed) = (dir.join("reference"), dir.join("closed"));
    let text = with_stdout(&["run", "--sim", "--out", path_str(&reference)]);
    assert!(text.contains("files in"), "{text}");
    let args = ["run", "--sim", "--out", path_str(&closed)];
    let out = with_closed_stdout(&args);
    assert_quiet_success(&args, &out);
    // A --sim run is deterministic: the files must be the reference's, every one.
    let mut names: Vec<String> = std::fs::read_dir(&reference)
        .expect("reference files")
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    for expected in ["summary.json", "trace.csv", "vdc.csv"] {
        assert!(
            names.iter().any(|n| n == expected),
            "{expected} in {names:?}"
        );
    }
    for name in &names {
        assert!(
            read(&closed.join(name)) == read(&reference.join(name)),
            "{name} written with stdout closed differs from the reference"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ecu_sim_writes_its_traces_with_stdout_closed() {
    let dir = temp_dir("ecu");
    let files = |tag: &str| {
        (
            dir.join(format!("{tag}.csv")),
            dir.join(format!("{tag}-ecu.csv")),
        )
    };
    let (ref_trace, ref_ecu) = files("reference");
    let (trace, ecu) = files("closed");
    with_stdout(&[
        "ecu",
        "sim",
        "iso7401_step",
        "--out",
        path_str(&ref_trace),
        "--ecu-out",
        path_str(&ref_ecu),
    ]);
    let args = [
        "ecu",
        "sim",
        "iso7401_step",
        "--out",
        path_str(&trace),
        "--ecu-out",
        path_str(&ecu),
    ];
    let out = with_closed_stdout(&args);
    assert_quiet_success(&args, &out);
    assert!(read(&trace) == read(&ref_trace), "vehicle trace differs");
    assert!(read(&ecu) == read(&ref_ecu), "VDC steps differ");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn rig_plant_sim_writes_its_files_with_stdout_closed() {
    let dir = temp_dir("rig");
    let (reference, closed) = (dir.join("reference"), dir.join("closed"));
    with_stdout(&["rig", "plant", "--sim", "--out", path_str(&reference)]);
    let args = ["rig", "plant", "--sim", "--out", path_str(&closed)];
    let out = with_closed_stdout(&args);
    assert_quiet_success(&args, &out);
    // summary.json holds the wall time; the trace and the bus log are deterministic.
    for name in ["trace.csv", "frames.log"] {
        assert!(
            read(&closed.join(name)) == read(&reference.join(name)),
            "{name} written with stdout closed differs from the reference"
        );
    }
    let summary: serde_json::Value =
        serde_json::from_slice(&read(&closed.join("summary.json"))).expect("summary.json");
    let csv_rows = read(&closed.join("trace.csv"))
        .iter()
        .filter(|&&b| b == b'\n')
        .count() as u64;
    assert_eq!(
        summary["trace_rows"].as_u64(),
        Some(csv_rows - 1),
        "{summary}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn dbc_commands_end_quietly_on_a_closed_stdout() {
    let dbc = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/rig/bench.dbc");
    for args in [
        vec!["dbc", "dump", dbc],
        vec!["dbc", "check", dbc],
        vec!["dbc", "encode", dbc, "YRS_Data"],
    ] {
        let out = with_closed_stdout(&args);
        assert_quiet_success(&args, &out);
    }
}

#[test]
fn an_error_stays_an_error_with_stdout_closed() {
    let args = ["plant", "run", "no_such_maneuver"];
    let out = with_closed_stdout(&args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("no_such_maneuver"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}
