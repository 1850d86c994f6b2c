//! `bench run` on real SocketCAN (the vcan VM): the default rig with vcan0 as branch B1
//! (the VDC's side) and vcan1 as B2 (the plant's side), the gateway passing everything
//! through, in wall time, as one process. An independent `candump -L vcan0` must see
//! the sensor frames the gateway forwarded from vcan1 and the VDC's brake requests, and
//! the paper's four indicators must agree within 5 % with `bench run --sim` at the same
//! plant period.
//!
//! The plant runs at 5 ms here (the VM runs under TCG; see tests/vcan_ecu.rs). The
//! emulated guest sometimes stalls for tens of milliseconds, which no real bus does:
//! when the VDC's longest gap between two steps (10 ms apart) exceeds 40 ms its input
//! diagnostics may fire, and the run is repeated (up to 3 runs); the test fails when
//! none is undisturbed. Built only with the `vcan-tests` feature; runs in deploy/vcan-vm.

use std::path::{Path, PathBuf};
use std::process::Command;

use integration_tests::candump::{Candump, LINGER};
use integration_tests::rig::assert_within_5_percent;
use integration_tests::vcan::{
    MAX_STEP_GAP_S, PERIOD_US, assert_interfaces, bench_bin, first_undisturbed_run,
};
use serde_json::Value;

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vcan_rig_run_{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// `bench run ARGS --period-us 5000 --out DIR`; returns stdout and summary.json.
fn bench_run(args: &[&str], out: &Path) -> (String, Value) {
    let output = Command::new(bench_bin())
        .arg("run")
        .args(args)
        .args(["--period-us", PERIOD_US, "--out"])
        .arg(out)
        .output()
        .expect("run bench");
    let stdout = String::from_utf8_lossy(&output.stdout).to_string();
    let stderr = String::from_utf8_lossy(&output.stderr);
    println!("bench run {args:?}:\n{stdout}{stderr}");
    assert!(output.status.success(), "bench run {args:?} failed");
    let text = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    (
        stdout,
        serde_json::from_str(&text).expect("summary.json is JSON"),
    )
}

fn f(v: &Value, path: &[&str]) -> f64 {
    let mut x = v;
    for k in path {
        x = &x[*k];
    }
    x.as_f64()
        .unwrap_or_else(|| panic!("summary.json has no {}: {v}", path.join(".")))
}

/// Frames per id in a candump log: (SAS_Data, YRS_Data, WSS_Data, VDC_BrakeRequest).
fn count_by_id(dump: Candump) -> [u64; 4] {
    let mut counts = [0u64; 4];
    for frame in dump.finish(LINGER) {
        match frame.id {
            0x0C2 => counts[0] += 1,
            0x130 => counts[1] += 1,
            0x1A0 => counts[2] += 1,
            0x220 => counts[3] += 1,
            _ => {}
        }
    }
    counts
}

const INDICATORS: [&str; 4] = [
    "max_yaw_rate_deg_s",
    "max_sideslip_deg",
    "min_sideslip_deg",
    "max_lateral_acceleration_m_s2",
];

#[test]
fn rig_run_on_vcan_forwards_and_matches_the_simulated_rig() {
    assert_interfaces(&["vcan0", "vcan1"]);
    let (_, sim) = bench_run(&["--sim"], &tmp("sim"));
    first_undisturbed_run(|attempt| run_and_compare(attempt, &sim));
}

/// One run on vcan against the simulated one; `Err(gap)` when the guest stalled the
/// VDC beyond [`MAX_STEP_GAP_S`]. Mismatches panic.
fn run_and_compare(attempt: usize, sim: &Value) -> Result<(), f64> {
    let dir = tmp(&format!("can_{attempt}"));
    std::fs::create_dir_all(&dir).unwrap();
    // candump must be listening before frames flow.
    let dump = Candump::start_listening(&["vcan0"]);
    let (_, can) = bench_run(
        &["--b1", "vcan0", "--b2", "vcan1", "--rt-priority", "10"],
        &dir.join("out"),
    );
    let [sas, yrs, wss, brake] = count_by_id(dump);
    // The guest runs as root: the loop got what --rt-priority asks for.
    assert_eq!(can["rt"]["fifo_priority"], 10, "rt setup: {}", can["rt"]);
    assert_eq!(can["rt"]["memory_locked"], true, "rt setup: {}", can["rt"]);
    println!(
        "candump vcan0: SAS_Data {sas}, YRS_Data {yrs}, WSS_Data {wss}, VDC_BrakeRequest {brake}"
    );
    assert_eq!(
        can["periods_run"], sim["periods_run"],
        "the run stopped early"
    );

    // The sensors reached B1 only through the gateway: each frame it forwarded B2->B1
    // is on vcan0 once, and the 5 s run has 500 of each 10 ms message.
    let forwarded = f(&can, &["gateway", "B2->B1", "forwarded"]) as u64;
    assert_eq!(f(&can, &["gateway", "B2->B1", "dropped"]), 0.0);
    assert_eq!(
        sas + yrs + wss,
        forwarded,
        "candump's sensor frames on vcan0 vs the gateway's count"
    );
    assert!(sas >= 450 && yrs >= 450, "SAS {sas}, YRS {yrs} of 500 each");
    let steps = f(&can, &["vdc", "steps"]) as u64;
    assert!(steps >= 450, "only {steps} VDC steps in 5 s");
    // A brake request every VDC step, plus the release at the end.
    assert!(
        brake >= steps,
        "candump saw {brake} VDC_BrakeRequest frames for {steps} VDC steps"
    );
    assert_eq!(f(&can, &["vdc", "bad_checksum"]), 0.0);
    assert_eq!(f(&can, &["vdc", "bad_counter"]), 0.0);

    let gap = f(&can, &["vdc", "max_step_gap_s"]);
    println!(
        "attempt {attempt}: longest gap between VDC steps {:.1} ms",
        gap * 1e3
    );
    if gap > MAX_STEP_GAP_S {
        return Err(gap);
    }
    let value = |v: &Value, k: &str| f(v, &["indicators", k]);
    println!("paper indicators          vcan        sim");
    for k in INDICATORS {
        println!("  {k:<30} {:9.3} {:9.3}", value(&can, k), value(sim, k));
    }
    let peak = value(sim, "min_sideslip_deg")
        .abs()
        .max(value(sim, "max_sideslip_deg").abs());
    for k in INDICATORS {
        let (a, b) = (value(&can, k), value(sim, k));
        let scale = if k.contains("sideslip") {
            peak
        } else {
            b.abs()
        };
        assert_within_5_percent(k, ("vcan", a), ("sim", b), scale);
    }
    assert!(
        f(&can, &["vdc", "interventions"]) > 0.0,
        "the VDC never braked on vcan"
    );
    Ok(())
}
