//! The closed loop on real SocketCAN (the vcan VM): `bench ecu vdc --can vcan0` as one
//! process, `bench rig plant --can vcan0` as another, on a single bus (no gateway),
//! running the paper's step steer in wall time. The same maneuver then runs in-process
//! in virtual time (the rig library's closed loop: the same plant and VDC node on the
//! simulated buses, through the gateway) and the paper's four indicators must agree
//! within 5 %.
//!
//! The plant's trace.csv has the inputs the vehicle got each period (steering,
//! throttle, brake pressures) and its yaw rate but not its sideslip, so the run is
//! replayed through the vehicle model from those inputs: the model is deterministic,
//! and the replay must give the recorded yaw rate bit for bit before its sideslip is
//! used.
//!
//! The plant runs at a 5 ms period here (the emulated guest's wake-up latency makes
//! 1 ms miss periods; see `integration_tests::vcan::PERIOD_US`). The in-process run is
//! the rig as shipped, at 1 ms: its gateway forwards once per plant period, so at 5 ms
//! each of the two hops (sensors to VDC, request to brakes) would add 5 ms that one
//! bus on vcan does not have; at 1 ms they add 2 ms in all, and the 5 ms integration
//! step of the vcan plant changes the indicators far less than the 5 % tolerance. Built only with the `vcan-tests` feature; runs in
//! deploy/vcan-vm.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use integration_tests::rig::{Ecus, assert_indicators_agree, print_indicators, rig_closed_loop};
use integration_tests::vcan::{
    MAX_STEP_GAP_S, PERIOD_US, assert_interfaces, bench_bin, first_undisturbed_run, period_s,
};
use rt_plant::ecu::VdcParams;
use rt_plant::metrics::{self, PaperIndicators};
use rt_plant::trace::{Sample, Trace};
use rt_plant::vehicle::{Input, Vehicle};
use rt_plant::{Maneuver, VehicleParams};

/// The plant's trace.csv replayed through the vehicle model.
fn replay(trace_csv: &Path, params: &VehicleParams, speed: f64) -> Trace {
    let text = std::fs::read_to_string(trace_csv)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", trace_csv.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("trace.csv has no column {name}: {header:?}"))
    };
    let (t, steer, throttle, yaw) = (
        col("t_s"),
        col("steer_sw_rad"),
        col("throttle"),
        col("yaw_rate_rad_s"),
    );
    let brakes = [
        col("brake_fl_pa"),
        col("brake_fr_pa"),
        col("brake_rl_pa"),
        col("brake_rr_pa"),
    ];
    let skipped = col("skipped");
    let rows: Vec<Vec<f64>> = lines
        .filter(|l| !l.is_empty())
        .map(|l| {
            l.split(',')
                .map(|v| v.parse::<f64>().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    assert!(rows.len() > 100, "trace.csv has {} rows", rows.len());
    assert!(
        rows.iter().all(|r| r[skipped] == 0.0),
        "the plant skipped periods: the replay would not match"
    );
    // The plant steps its model by exactly one period each time.
    let dt = period_s();
    let mut vehicle = Vehicle::new(params.clone(), speed);
    let mut trace = Trace::with_capacity(rows.len());
    let mut worst: f64 = 0.0;
    for r in &rows {
        worst = worst.max((vehicle.sensors().yaw_rate - r[yaw]).abs());
        let input = Input {
            steer_sw: r[steer],
            throttle: r[throttle],
            brake_pa: brakes.map(|c| r[c]),
        };
        let out = vehicle.step(&input, dt);
        trace.samples.push(Sample {
            t: r[t],
            input,
            out,
        });
    }
    assert!(
        worst < 1e-9,
        "the replay departs from the recorded yaw rate by {worst} rad/s"
    );
    trace
}

/// What the VDC saw, from its step log: mode changes and the longest gap between
/// accepted-fresh cycles, so a failing comparison says why.
/// Prints the VDC's state changes and returns the longest gap between its steps (s).
fn print_vdc_log(path: &Path) -> f64 {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let mut last_key = String::new();
    let mut changes = 0;
    let mut prev_t: Option<f64> = None;
    let mut worst_gap: (f64, f64) = (0.0, 0.0);
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let t: f64 = f[0].parse().unwrap_or(0.0);
        if let Some(p) = prev_t
            && t - p > worst_gap.0
        {
            worst_gap = (t - p, p);
        }
        prev_t = Some(t);
        let key = format!("mode {} missing {} held {}", f[1], f[5], f[6]);
        if key != last_key {
            changes += 1;
            if changes <= 40 {
                println!("  vdc t={t:.3}: {key}");
            }
            last_key = key;
        }
    }
    println!(
        "  vdc: {changes} state changes; longest gap between steps {:.1} ms (after {:.3} s)",
        worst_gap.0 * 1e3,
        worst_gap.1
    );
    worst_gap.0
}

#[test]
fn vdc_process_on_vcan_matches_the_in_process_closed_loop() {
    assert_interfaces(&["vcan0"]);
    first_undisturbed_run(run_and_compare);
}

/// One run on vcan compared with the in-process run; `Err(gap)` when the guest
/// stalled the VDC beyond [`MAX_STEP_GAP_S`]. Mismatches panic.
fn run_and_compare(attempt: usize) -> Result<(), f64> {
    let dir = std::env::temp_dir().join(format!("vcan_ecu_{attempt}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let vdc_log = dir.join("vdc.csv");
    let plant_out = dir.join("plant");

    let vdc = Command::new(bench_bin())
        .args(["ecu", "vdc", "--can", "vcan0", "--log"])
        .arg(&vdc_log)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start bench ecu vdc");
    std::thread::sleep(Duration::from_millis(500));
    let plant = Command::new(bench_bin())
        .args([
            "rig",
            "plant",
            "--can",
            "vcan0",
            "--period-us",
            PERIOD_US,
            "--overrun",
            "warn",
            "--out",
        ])
        .arg(&plant_out)
        .output()
        .expect("run bench rig plant");
    assert!(
        plant.status.success(),
        "bench rig plant failed: {}\n{}",
        String::from_utf8_lossy(&plant.stdout),
        String::from_utf8_lossy(&plant.stderr)
    );
    println!(
        "bench rig plant:\n{}{}",
        String::from_utf8_lossy(&plant.stdout),
        String::from_utf8_lossy(&plant.stderr)
    );
    // Stop the VDC as an operator would, with Ctrl-C (SIGINT): it must send its
    // zero-pressure release frame and exit cleanly.
    let interrupted = Command::new("kill")
        .args(["-INT", &vdc.id().to_string()])
        .status()
        .expect("run kill");
    assert!(interrupted.success(), "kill -INT failed");
    let vdc = vdc.wait_with_output().expect("bench ecu vdc");
    let vdc_stdout = String::from_utf8_lossy(&vdc.stdout);
    println!(
        "bench ecu vdc: {vdc_stdout}{}",
        String::from_utf8_lossy(&vdc.stderr)
    );
    assert!(vdc.status.success(), "bench ecu vdc failed");
    assert!(
        vdc_stdout.contains("release sent"),
        "no release frame: {vdc_stdout}"
    );
    assert!(
        vdc_stdout.contains("bad checksum 0, bad counter 0"),
        "the VDC rejected frames: {vdc_stdout}"
    );

    let gap = print_vdc_log(&vdc_log);
    if gap > MAX_STEP_GAP_S {
        return Err(gap);
    }

    let params = VehicleParams::default();
    let maneuver = Maneuver::default_step_steer();
    let on_can = replay(
        &plant_out.join("trace.csv"),
        &params,
        maneuver.initial_speed_kmh / 3.6,
    );
    let ecus = Ecus {
        vdc: Some(VdcParams::default()),
        // The rig's plant applies the VDC's requests as they come (no ABS there).
        abs: None,
        ..Ecus::default()
    };
    let in_process = rig_closed_loop(&params, &maneuver, &ecus);
    let a: PaperIndicators = metrics::paper_indicators(&on_can);
    let b = in_process.indicators();
    print_indicators(
        "paper's step steer, VDC and plant processes on vcan0 vs in-process",
        ("vcan", &a),
        ("in-process", &b),
    );
    let braked = on_can
        .samples
        .iter()
        .any(|s| s.input.brake_pa.iter().any(|&p| p > 1e5));
    assert!(braked, "the VDC never braked the plant over vcan");
    assert_indicators_agree(("vcan", &a), ("in-process", &b));
    Ok(())
}
