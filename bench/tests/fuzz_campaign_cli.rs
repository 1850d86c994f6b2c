//! Fuzzing `bench campaign` as the binary: the shipped campaigns, mutated (byte flips,
//! truncation, TOML-significant text, duplicated and deleted lines, huge/NaN/negative
//! numbers; the bytes as they are, so also invalid UTF-8), run with `--limit 1`. The
//! process never panics and exits 0 (ran) or 2 (refused); a refused file's error is
//! one `error: FILE:LINE:COLUMN: ...` line with the position inside the text (a file
//! that is not UTF-8 at all: `error: cannot read FILE`).
//!
//! The file-level property with many more cases is bench/src/campaign/fuzz_tests.rs;
//! this one covers what only the binary does (reading the file, building the rig for
//! the campaign's maneuver and period, running). `PROPTEST_CASES` overrides the 64.

use std::io::Read as _;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use proptest::prelude::*;

// rt-plant's test mutator (it allows the helpers a target leaves unused).
use test_support::mutate::{self, cases};

const SEEDS: [&str; 4] = [
    include_str!("../../deploy/campaigns/c1_paper.toml"),
    include_str!("../../deploy/campaigns/c1_delay.toml"),
    include_str!("../../deploy/campaigns/yrs_yaw_offset.toml"),
    include_str!("../../deploy/campaigns/yrs_counter_freeze.toml"),
];

/// Longest a mutated campaign may take (two short runs in virtual time, or a refusal).
const TIMEOUT: Duration = Duration::from_secs(60);

fn scratch_dir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bench_fuzz_campaign_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// Runs `bench campaign FILE --limit 1`: (exit code, stderr).
fn run_campaign(path: &std::path::Path) -> (Option<i32>, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_bench"))
        .args(["campaign", "--limit", "1", "--progress", "never"])
        .arg(path)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start bench");
    let mut stderr = child.stderr.take().expect("stderr");
    let reader = std::thread::spawn(move || {
        let mut text = String::new();
        stderr.read_to_string(&mut text).map(|_| text)
    });
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().expect("wait") {
            break status;
        }
        if started.elapsed() > TIMEOUT {
            child.kill().expect("kill");
            child.wait().expect("reap");
            panic!(
                "bench campaign {} ran longer than {TIMEOUT:?}",
                path.display()
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let stderr = reader.join().expect("reader").expect("stderr text");
    (status.code(), stderr)
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: cases(64),
        // Failures print their minimal input; no regression files in the tree.
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn mutated_campaigns_run_or_are_refused_with_a_location(
        which in 0..SEEDS.len(),
        edits in mutate::mutations(),
    ) {
        let bytes = mutate::apply_bytes(SEEDS[which], &edits);
        let dir = scratch_dir();
        let path = dir.join("campaign.toml");
        std::fs::write(&path, &bytes).expect("write campaign");
        let (code, stderr) = run_campaign(&path);
        let shown = String::from_utf8_lossy(&bytes);
        prop_assert!(!stderr.contains("panicked"), "{}\n--- input ---\n{}", stderr, shown);
        match code {
            Some(0) => {}
            Some(2) => {
                let file = path.display().to_string();
                let line = stderr.lines().next().unwrap_or("");
                let message = line.strip_prefix("error: ").unwrap_or("");
                match std::str::from_utf8(&bytes) {
                    Ok(text) => {
                        let at = mutate::location(message, &file);
                        prop_assert!(
                            at.is_some_and(|at| mutate::location_in_text(text, at)),
                            "not `error: {}:LINE:COLUMN: ...` inside the text: {:?}\n--- input ---\n{}",
                            file, stderr, text
                        );
                    }
                    Err(_) => prop_assert!(
                        message.starts_with(&format!("cannot read {file}")),
                        "{:?}", stderr
                    ),
                }
            }
            other => prop_assert!(false, "exit {:?}: {}\n--- input ---\n{}", other, stderr, shown),
        }
    }
}
