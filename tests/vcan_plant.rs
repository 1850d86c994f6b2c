//! `bench rig plant --can vcan0` on real SocketCAN (the vcan VM), watched by
//! `candump -L vcan0` as an independent peer.
//!
//! The open-loop ISO 7401 step steer runs 3 s in wall time (at a 5 ms period, see
//! `integration_tests::vcan::PERIOD_US`). From candump's log: only
//! the three sensor ids appear; each frame decodes (DBC codec) to the values the run's
//! trace.csv gives for the period it was sent in (matched in order, and the times
//! agree within a tolerance); mean and median intervals per message are within 1 ms of
//! the DBC's GenMsgCycleTime (p99 is printed: TCG is slow); counters count 0..14 and
//! wrap; checksums verify with a bitwise CRC of the test crate's own. Then the same
//! maneuver in virtual time (`--sim`) gives the same sensor values at the same periods.
//!
//! The host running the VM is shared, so the guest also stalls for tens to hundreds of
//! ms at times: the run keeps the default skip policy (periods already passed are
//! integrated without I/O, frames stay on the grid), and the test asserts on the
//! median of all intervals and the mean of those one cycle apart on the grid
//! (printing the rest).
//!
//! Built only with the `vcan-tests` feature; runs in the VM of deploy/vcan-vm.

use std::collections::HashMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use dbc::codec::DatabaseCodec;
use integration_tests::candump::{Candump, LINGER, LoggedFrame, parse_candump_log, send_until};
use integration_tests::rig::{bench_dbc_from_disk, crc8_j1850_bitwise};
use integration_tests::vcan::{PERIOD_US, bench_bin, period_s};

/// Sent until candump shows it: its socket is bound then.
const MARKER_ID: u32 = 0x7FF;

/// (id, message, cycle [ms], trace column, checksum data id)
const MESSAGES: [(u32, &str, f64, &str, Option<u16>); 3] = [
    (0xC2, "SAS_Data", 10.0, "tx_SAS_Data", Some(194)),
    (0x130, "YRS_Data", 10.0, "tx_YRS_Data", Some(304)),
    (0x1A0, "WSS_Data", 20.0, "tx_WSS_Data", None),
];

/// A CSV file as header → column index and rows of fields.
struct Csv {
    columns: HashMap<String, usize>,
    rows: Vec<Vec<String>>,
}

impl Csv {
    fn read(path: &Path) -> Csv {
        let text = std::fs::read_to_string(path)
            .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
        let mut lines = text.lines();
        let header = lines.next().expect("a header line");
        let columns = header
            .split(',')
            .enumerate()
            .map(|(i, n)| (n.to_string(), i))
            .collect();
        let rows = lines
            .map(|l| l.split(',').map(str::to_string).collect())
            .collect();
        Csv { columns, rows }
    }

    fn col(&self, name: &str) -> usize {
        *self
            .columns
            .get(name)
            .unwrap_or_else(|| panic!("trace.csv has no column {name}"))
    }

    fn num(&self, row: &[String], name: &str) -> f64 {
        let v = &row[self.col(name)];
        v.parse()
            .unwrap_or_else(|_| panic!("column {name}: {v:?} is not a number"))
    }

    /// Rows in which message column `tx` has a counter (the message went out).
    fn sent_rows(&self, tx: &str) -> Vec<&Vec<String>> {
        let c = self.col(tx);
        self.rows.iter().filter(|r| !r[c].is_empty()).collect()
    }
}

fn run_bench(args: &[&str]) {
    let out = Command::new(bench_bin())
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", bench_bin().display()));
    println!(
        "bench {}:\n{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(
        out.status.success(),
        "bench {} failed ({}): {}",
        args.join(" "),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

/// (signal, trace column, unit factor from SI, quantisation step)
fn expected_signals(id: u32) -> Vec<(&'static str, &'static str, f64, f64)> {
    let deg = 180.0 / std::f64::consts::PI;
    match id {
        0xC2 => vec![
            ("SteeringWheelAngle", "steering_wheel_angle_rad", deg, 0.1),
            ("SteeringWheelSpeed", "steering_wheel_speed_rad_s", deg, 0.1),
        ],
        0x130 => vec![
            ("YawRate", "yaw_rate_rad_s", deg, 0.01),
            (
                "LateralAcceleration",
                "lateral_acceleration_m_s2",
                1.0,
                0.001,
            ),
            (
                "LongitudinalAcceleration",
                "longitudinal_acceleration_m_s2",
                1.0,
                0.001,
            ),
        ],
        _ => vec![
            ("WheelSpeedFL", "wheel_speed_fl_m_s", 3.6, 0.03125),
            ("WheelSpeedFR", "wheel_speed_fr_m_s", 3.6, 0.03125),
            ("WheelSpeedRL", "wheel_speed_rl_m_s", 3.6, 0.03125),
            ("WheelSpeedRR", "wheel_speed_rr_m_s", 3.6, 0.03125),
        ],
    }
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    let i = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i]
}

#[test]
fn plant_on_vcan_sends_the_models_values_on_the_dbc_cycles() {
    let dbc = bench_dbc_from_disk();
    let codec = DatabaseCodec::new(&dbc);
    let can_dir = Path::new("/tmp/vcan_plant_can");
    let sim_dir = Path::new("/tmp/vcan_plant_sim");
    let _ = std::fs::remove_dir_all(can_dir);
    let _ = std::fs::remove_dir_all(sim_dir);

    let dump = Candump::start(&["vcan0"]);
    send_until("vcan0", &format!("{MARKER_ID:03X}#01"), || {
        dump.saw(MARKER_ID)
    });
    run_bench(&[
        "rig",
        "plant",
        "--can",
        "vcan0",
        "--duration",
        "3",
        "--period-us",
        PERIOD_US,
        "--out",
        can_dir.to_str().unwrap(),
    ]);
    let logged: Vec<LoggedFrame> = dump
        .finish(LINGER)
        .into_iter()
        .filter(|f| f.id != MARKER_ID)
        .collect();
    let trace = Csv::read(&can_dir.join("trace.csv"));
    let summary = std::fs::read_to_string(can_dir.join("summary.json")).expect("summary.json");
    assert!(summary.contains("\"wakeup_latency\""), "{summary}");
    // 3 s of grid periods: each one either ran or was skipped (the default skip
    // policy, when the guest stalled). The rows say how many were skipped before each
    // of them; a stall over the last periods ends the run with skips no row follows,
    // which only the summary's count has.
    let grid_periods = (3.0 / period_s()).round() as usize;
    let skipped_before_rows: f64 = trace.rows.iter().map(|r| trace.num(r, "skipped")).sum();
    let summary_json: serde_json::Value =
        serde_json::from_str(&summary).expect("summary.json is JSON");
    let skipped = summary_json["timing"]["skipped_periods"]
        .as_u64()
        .unwrap_or_else(|| panic!("no timing.skipped_periods in {summary}"))
        as usize;
    assert!(
        skipped >= skipped_before_rows as usize,
        "summary skipped {skipped}, rows say {skipped_before_rows} before them"
    );
    assert_eq!(
        trace.rows.len() + skipped,
        grid_periods,
        "periods run + skipped"
    );
    assert!(
        trace.rows.len() * 2 >= grid_periods,
        "the guest was too slow to say anything: {} of {grid_periods} periods ran",
        trace.rows.len()
    );

    for f in &logged {
        assert!(
            MESSAGES.iter().any(|m| m.0 == f.id),
            "unexpected id 0x{:X} on vcan0",
            f.id
        );
    }
    for (id, name, cycle_ms, column, data_id) in MESSAGES {
        let frames: Vec<&LoggedFrame> = logged.iter().filter(|f| f.id == id).collect();
        let rows = trace.sent_rows(column);
        assert_eq!(
            frames.len(),
            rows.len(),
            "{name}: candump saw {} frames, the trace says {} went out",
            frames.len(),
            rows.len()
        );
        assert!(
            frames.len() as f64 >= 0.5 * 3000.0 / cycle_ms,
            "{name}: too few frames"
        );
        let m = codec.by_name(name).expect(name);
        let counter_name = match id {
            0xC2 => "SAS_AliveCounter",
            0x130 => "YRS_AliveCounter",
            _ => "WSS_AliveCounter",
        };
        let value = |data: &[u8], signal: &str| {
            m.decode_signal(data, m.signal_index(signal).expect(signal))
                .expect(signal)
                .1
        };
        let mut max_time_error: f64 = 0.0;
        for (n, (f, row)) in frames.iter().zip(&rows).enumerate() {
            assert_eq!(f.data.len(), 8, "{name} #{n}");
            for (signal, col, scale, step) in expected_signals(id) {
                let got = value(&f.data, signal);
                let want = trace.num(row, col) * scale;
                assert!(
                    (got - want).abs() <= step / 2.0 + 1e-9,
                    "{name} #{n} (period {}): {signal} = {got}, trace {want}",
                    row[0]
                );
            }
            let counter = value(&f.data, counter_name);
            assert_eq!(counter, (n % 15) as f64, "{name} #{n}: counter");
            assert_eq!(
                counter,
                trace.num(row, column),
                "{name} #{n}: trace counter"
            );
            if let Some(data_id) = data_id {
                let mut covered = data_id.to_le_bytes().to_vec();
                covered.extend_from_slice(&f.data[..7]);
                assert_eq!(
                    f.data[7],
                    crc8_j1850_bitwise(&covered),
                    "{name} #{n}: checksum"
                );
            }
            // Times: candump's kernel timestamp vs the loop's wake-up, both from the
            // first frame of the message.
            let t_dump = f.time - frames[0].time;
            let t_loop = trace.num(row, "woke_s") - trace.num(rows[0], "woke_s");
            max_time_error = max_time_error.max((t_dump - t_loop).abs());
        }
        assert!(
            max_time_error < 0.1,
            "{name}: candump and trace times differ by up to {max_time_error} s"
        );
        // Intervals between frames sent one cycle apart on the grid; those around a
        // stall of the guest (a due point served late, or several collapsed into one
        // by the skip policy) are reported but left out of the mean.
        let cycle_periods = (cycle_ms * 1e-3 / period_s()).round() as u64;
        let mut all = Vec::new();
        let mut clean = Vec::new();
        for (w, r) in frames.windows(2).zip(rows.windows(2)) {
            let interval = (w[1].time - w[0].time) * 1e3;
            all.push(interval);
            let grid_gap = trace.num(r[1], "period") as u64 - trace.num(r[0], "period") as u64;
            if grid_gap == cycle_periods {
                clean.push(interval);
            }
        }
        all.sort_by(f64::total_cmp);
        let mean = clean.iter().sum::<f64>() / clean.len().max(1) as f64;
        let median = quantile(&all, 0.5);
        let p99 = quantile(&all, 0.99);
        let mean_all = all.iter().sum::<f64>() / all.len() as f64;
        println!(
            "{name}: {} frames; intervals one cycle apart on the grid: {} of {}, mean {mean:.3} ms; \
             all intervals: mean {mean_all:.3} ms, median {median:.3} ms, p99 {p99:.3} ms, \
             max {:.3} ms (DBC {cycle_ms} ms); candump vs trace time within {:.3} ms",
            frames.len(),
            clean.len(),
            all.len(),
            all.last().unwrap(),
            max_time_error * 1e3
        );
        assert!(
            clean.len() * 3 >= all.len(),
            "{name}: only {} of {} intervals undisturbed by stalls of the guest",
            clean.len(),
            all.len()
        );
        assert!(
            (mean - cycle_ms).abs() <= 1.0,
            "{name}: mean interval {mean} ms"
        );
        assert!(
            (median - cycle_ms).abs() <= 1.0,
            "{name}: median interval {median} ms"
        );
    }

    // The same run in virtual time: the same sensor values at the same periods.
    run_bench(&[
        "rig",
        "plant",
        "--sim",
        "--duration",
        "3",
        "--period-us",
        PERIOD_US,
        "--out",
        sim_dir.to_str().unwrap(),
    ]);
    let sim = Csv::read(&sim_dir.join("trace.csv"));
    let by_period: HashMap<&str, &Vec<String>> =
        sim.rows.iter().map(|r| (r[0].as_str(), r)).collect();
    let sensor_columns = [
        "steering_wheel_angle_rad",
        "yaw_rate_rad_s",
        "lateral_acceleration_m_s2",
        "longitudinal_acceleration_m_s2",
        "wheel_speed_fl_m_s",
        "wheel_speed_rr_m_s",
        "vehicle_speed_m_s",
    ];
    let mut compared = 0;
    let mut worst: f64 = 0.0;
    for row in &trace.rows {
        let sim_row = by_period
            .get(row[0].as_str())
            .unwrap_or_else(|| panic!("period {} missing from the --sim trace", row[0]));
        for col in sensor_columns {
            let a = trace.num(row, col);
            let b = sim.num(sim_row, col);
            worst = worst.max((a - b).abs());
            assert!(
                (a - b).abs() <= 1e-9 * (1.0 + b.abs()),
                "period {}: {col} on vcan {a}, in virtual time {b}",
                row[0]
            );
        }
        compared += 1;
    }
    println!("vcan vs sim: {compared} periods compared, largest difference {worst:e}");
    // And the frames: the sim's frames.log, decoded, at the same periods.
    let sim_frames: Vec<LoggedFrame> = parse_candump_log(
        &std::fs::read_to_string(sim_dir.join("frames.log")).expect("frames.log"),
        "frames.log",
    );
    for (id, name, _, column, _) in MESSAGES {
        let m = codec.by_name(name).unwrap();
        let sim_of: HashMap<String, &LoggedFrame> = sim
            .sent_rows(column)
            .into_iter()
            .map(|r| r[0].clone())
            .zip(sim_frames.iter().filter(|f| f.id == id))
            .collect();
        let can_frames: Vec<&LoggedFrame> = logged.iter().filter(|f| f.id == id).collect();
        // A due point the vcan run served late (after a skip) has no sim frame in the
        // same period; those frames were checked against the trace above.
        let mut same_period = 0;
        for (row, f) in trace.sent_rows(column).into_iter().zip(&can_frames) {
            let Some(s) = sim_of.get(&row[0]) else {
                continue;
            };
            same_period += 1;
            for (signal, _, _, _) in expected_signals(id) {
                let i = m.signal_index(signal).unwrap();
                assert_eq!(
                    m.decode_signal(&f.data, i).unwrap().1,
                    m.decode_signal(&s.data, i).unwrap().1,
                    "{name} period {}: {signal} on vcan vs in virtual time",
                    row[0]
                );
            }
        }
        println!(
            "{name}: {same_period} of {} vcan frames sent in the same period as in virtual time, all equal",
            can_frames.len()
        );
        assert!(
            same_period * 2 >= can_frames.len(),
            "{name}: too few to compare"
        );
    }
}

#[test]
fn plant_stops_safely_with_a_clear_error_when_the_interface_goes_down() {
    let dir = Path::new("/tmp/vcan_plant_down");
    let _ = std::fs::remove_dir_all(dir);
    let child = Command::new(bench_bin())
        .args(["rig", "plant", "--can", "vcan1", "--duration", "30"])
        .args(["--period-us", PERIOD_US, "--out", dir.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("bench starts");
    // Let it run 2 s, then pull the interface.
    let trace = dir.join("trace.csv");
    let start = Instant::now();
    std::thread::sleep(Duration::from_secs(2));
    let status = Command::new("ip")
        .args(["link", "set", "vcan1", "down"])
        .status()
        .expect("ip runs");
    assert!(status.success(), "ip link set vcan1 down failed");
    let out = child.wait_with_output().expect("bench ends");
    let _ = Command::new("ip")
        .args(["link", "set", "vcan1", "up"])
        .status();
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("bench stderr: {stderr}");
    assert_eq!(out.status.code(), Some(1), "exit status; stderr: {stderr}");
    assert!(
        stderr.contains("CAN interface vcan1 went down"),
        "stderr: {stderr}"
    );
    assert!(
        start.elapsed() < Duration::from_secs(25),
        "the plant did not stop at once"
    );
    // Nothing lost: the trace and the summary were written, and say where it stopped.
    let summary = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    assert!(summary.contains("went down"), "{summary}");
    let rows = Csv::read(&trace).rows.len();
    assert!(rows > 50, "{rows} trace rows");
    assert!(
        summary.contains(&format!("\"trace_rows\": {rows}")),
        "{summary}"
    );
}
