//! `bench campaign` as the binary: what only the command line does. The engine's
//! behaviour (tables, maps, shards, errors at file:line:col) is tested in-process in
//! rig/tests/campaign.rs.
//!
//! - The progress line shows only when asked for (stderr is not a terminal here), and
//!   `--limit` runs only the first faults.
//! - A bad campaign exits 2 with one `error: FILE:LINE:COL: ...` and writes nothing.
//! - Ctrl-C (SIGINT) writes the finished runs in fault order, marked partial, exit 130.
//! - A closed stdout (EPIPE) loses the printed tables, not the files, and exits 0.
//! - `--merge` prints what tables.txt holds; bad `--shard` specs and conflicting
//!   options are refused by the argument parser (exit 2); an unsharded run's folder
//!   is not a shard.

use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;
use test_support::campaign_files::{cell, output_files, read_rows, temp_dir, write_campaign};

const SMALL: &str = r#"name = "test_small"
maneuver = "iso7401_step"

[fault]
direction = "B2->B1"
messages = ["YRS_Data", "SAS_Data"]
action = "drop"

[grid]
start = { from = 1.0, to = 1.1, step = 0.05 }
duration = { from = 0.01, to = 0.1, step = 0.03 }
"#;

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

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// results.csv's fault column, the fault-free run ("none") first.
fn fault_column(dir: &Path) -> Vec<String> {
    let (_, rows) = read_rows(dir);
    rows.iter().map(|r| cell(r, "fault").to_string()).collect()
}

#[test]
fn progress_shows_only_when_asked_and_limit_runs_the_first_faults() {
    let dir = temp_dir("progress");
    let file = write_campaign(&dir, SMALL);
    let out = dir.join("o");
    let run = ok(&["campaign", &file, "--out", out.to_str().unwrap()]);
    let err = stderr(&run);
    assert!(
        !err.contains("runs/s"),
        "progress without a terminal: {err}"
    );
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(stdout.contains("Table 2"), "{stdout}");
    assert!(
        stdout.contains(&format!("files in {}", out.display())),
        "{stdout}"
    );
    let all = fault_column(&out);
    assert_eq!(all.len(), 1 + 12);

    let limited = dir.join("limit");
    let run = ok(&[
        "campaign",
        &file,
        "--limit",
        "5",
        "--progress",
        "always",
        "--out",
        limited.to_str().unwrap(),
    ]);
    let err = stderr(&run);
    assert!(
        err.contains("5/5 runs") && err.contains("runs/s") && err.contains("done in"),
        "{err}"
    );
    assert_eq!(fault_column(&limited), all[..6]);
    let out = bench(&["campaign", &file, "--threads", "0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("--threads must be at least 1"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_bad_campaign_exits_2_with_one_located_error_and_writes_nothing() {
    let dir = temp_dir("bad");
    let file = write_campaign(&dir, &SMALL.replace("\"SAS_Data\"", "\"NoSuchMessage\""));
    let o = dir.join("o");
    let out = bench(&["campaign", &file, "--out", o.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(!o.exists(), "files written for a bad campaign");
    let err = stderr(&out);
    assert!(err.starts_with(&format!("error: {file}:6:25: ")), "{err}");
    assert_eq!(err.matches("error:").count(), 1, "{err}");
    let out = bench(&["campaign", "no/such/campaign.toml"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("cannot read no/such/campaign.toml"));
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
    let faults = fault_column(&out);
    assert_eq!(faults.len() as u64, 1 + run);
    let indices: Vec<u64> = faults[1..].iter().map(|f| f.parse().unwrap()).collect();
    assert!(
        indices.windows(2).all(|w| w[0] < w[1]),
        "rows not in fault order"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_closed_stdout_loses_the_tables_not_the_files() {
    use std::process::Stdio;
    let dir = temp_dir("pipe");
    let file = write_campaign(&dir, SMALL);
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
    let err = stderr(&out);
    assert!(out.status.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(output_files(&normal), output_files(&closed));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn merge_prints_the_tables_and_bad_shard_options_are_refused() {
    let dir = temp_dir("shards");
    let campaign = write_campaign(&dir, SMALL);
    let shard = |spec: &str| {
        let d = dir.join(spec.replace('/', "of"));
        ok(&[
            "campaign",
            &campaign,
            "--shard",
            spec,
            "--out",
            d.to_str().unwrap(),
        ]);
        d.display().to_string()
    };
    let (a, b) = (shard("0/2"), shard("1/2"));
    let merged = dir.join("merged");
    let out = ok(&[
        "campaign",
        "--merge",
        &a,
        &b,
        "--out",
        merged.to_str().unwrap(),
    ]);
    let tables = std::fs::read_to_string(merged.join("tables.txt")).unwrap();
    assert!(String::from_utf8_lossy(&out.stdout).starts_with(&tables));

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
    let out = bench(&["campaign", "--merge", &out_dir]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("not the output of `bench campaign --shard K/N`"),
        "{}",
        stderr(&out)
    );
    assert!(!Path::new(&out_dir).join("campaign.toml").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
