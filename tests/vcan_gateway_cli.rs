//! `bench gateway` on real SocketCAN, as a process: vcan0 is B1 (the VDC's side, watched
//! by an independent `candump`), vcan1 is B2 (the sensors, played by a generator in this
//! test). Built only with the `vcan-tests` feature; `bash deploy/vcan-vm/run-tests` runs
//! it inside the qemu VM with `bench` at $BENCH_BIN. Fails, never skips, without vcan.
//!
//! The checks compare three independent records of one run: what the generator put on
//! vcan1 and what reached vcan0 (both from candump's kernel timestamps), and the
//! gateway's JSONL fault log.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

use can_port::{CanFrame, CanPort, Clock, SendError, SocketCanPort, WallClock};
use integration_tests::candump::{Candump, LINGER, LoggedFrame, parse_frame};
use integration_tests::vcan::bench_bin;

/// SAS_Data, YRS_Data and WSS_Data of the bench DBC.
const SAS: u32 = 0x0C2;
const YRS: u32 = 0x130;
const WSS: u32 = 0x1A0;

/// Byte 0 of each generated frame: tells the ids apart and is what the `bytes` fault
/// changes; bytes 1..3 carry the frame's sequence number.
fn tag(id: u32) -> u8 {
    match id {
        SAS => 0x5A,
        YRS => 0x3C,
        _ => 0x96,
    }
}

fn tmp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("vcan-gateway-cli-{name}"))
}

/// The sequence number a generated frame carries in bytes 1..3.
fn seq(frame: &LoggedFrame) -> u16 {
    u16::from_be_bytes([frame.data[1], frame.data[2]])
}

/// A running `bench gateway`.
struct GatewayProcess {
    child: Child,
    stdout: PathBuf,
    stderr: PathBuf,
}

struct Finished {
    status: ExitStatus,
    stdout: String,
    stderr: String,
}

impl GatewayProcess {
    /// Starts `bench gateway --b1 vcan0 --b2 vcan1 ARGS` and waits for its start line.
    fn start(name: &str, args: &[&str]) -> GatewayProcess {
        let stdout = tmp(&format!("{name}.stdout"));
        let stderr = tmp(&format!("{name}.stderr"));
        let child = Command::new(bench_bin())
            .args(["gateway", "--b1", "vcan0", "--b2", "vcan1"])
            .args(args)
            .stdout(File::create(&stdout).unwrap())
            .stderr(File::create(&stderr).unwrap())
            .spawn()
            .expect("cannot start bench");
        let p = GatewayProcess {
            child,
            stdout,
            stderr,
        };
        let t0 = Instant::now();
        loop {
            let err = std::fs::read_to_string(&p.stderr).unwrap_or_default();
            if err.contains("gateway: B1 vcan0") {
                break;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "bench gateway did not start: {err}"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        p
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    fn wait(mut self, limit: Duration) -> Finished {
        let t0 = Instant::now();
        let status = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break s;
            }
            if t0.elapsed() > limit {
                let _ = self.child.kill();
                let _ = self.child.wait();
                panic!(
                    "bench gateway still running after {limit:?}; stderr: {}",
                    std::fs::read_to_string(&self.stderr).unwrap_or_default()
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        let mut stdout = String::new();
        File::open(&self.stdout)
            .unwrap()
            .read_to_string(&mut stdout)
            .unwrap();
        Finished {
            status,
            stdout,
            stderr: std::fs::read_to_string(&self.stderr).unwrap(),
        }
    }
}

/// The sensor node on vcan1: SAS_Data and YRS_Data every 10 ms, WSS_Data every 20 ms,
/// each with its own sequence number, for `length`; SAS_Data only from `sas_from` on.
fn play_sensors(length: Duration, sas_from: Duration) {
    let mut clock = WallClock::new();
    let mut port = SocketCanPort::open_default("vcan1", clock.epoch())
        .unwrap_or_else(|e| panic!("vcan1 must be up (run via deploy/vcan-vm/run-tests): {e}"));
    let mut seq: BTreeMap<u32, u16> = BTreeMap::new();
    let tick = Duration::from_millis(10);
    let mut n = 0u32;
    loop {
        let due = tick * n;
        if due >= length {
            break;
        }
        clock.sleep_until(due);
        let mut ids = vec![YRS];
        if due >= sas_from {
            ids.insert(0, SAS);
        }
        if n.is_multiple_of(2) {
            ids.push(WSS);
        }
        for id in ids {
            let s = seq.entry(id).or_insert(0);
            let [hi, lo] = s.to_be_bytes();
            let frame = CanFrame::classic(
                CanFrame::make_id(id, false).unwrap(),
                &[tag(id), hi, lo, 0x11, 0x22, 0x33, 0x44, 0x55],
            )
            .unwrap();
            loop {
                match port.try_send(&frame) {
                    Ok(()) => break,
                    Err(SendError::QueueFull) => std::thread::sleep(Duration::from_micros(100)),
                    Err(e) => panic!("sending on vcan1: {e}"),
                }
            }
            *s += 1;
        }
        n += 1;
    }
}

/// Runs `bench gateway --b1 vcan0 --b2 vcan1 ARGS` (files named after `name`) while
/// the sensors play for `length` (SAS_Data from `sas_from` on), watched by
/// `candump -L vcan0 vcan1`; fails the test unless the gateway exits successfully.
/// Returns how it ended and every frame candump saw on either interface.
fn watched_run(
    name: &str,
    args: &[&str],
    length: Duration,
    sas_from: Duration,
) -> (Finished, Vec<LoggedFrame>) {
    // candump must be listening (and kernel stamping switched on) before frames flow.
    let dump = Candump::start_listening(&["vcan0", "vcan1"]);
    let gw = GatewayProcess::start(name, args);
    play_sensors(length, sas_from);
    let done = gw.wait(Duration::from_secs(30));
    let frames = dump.finish(LINGER);
    assert!(done.status.success(), "{}\n{}", done.stdout, done.stderr);
    (done, frames)
}

/// One JSONL fault-log line.
fn read_log(path: &Path) -> Vec<serde_json::Value> {
    let file = File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    BufReader::new(file)
        .lines()
        .map(|l| serde_json::from_str(&l.unwrap()).expect("each log line is JSON"))
        .collect()
}

fn write_script(name: &str, text: &str) -> PathBuf {
    let path = tmp(&format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

fn summary(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Frames of one interface by (id, sequence number), each with its count.
fn by_seq<'a>(
    frames: &'a [LoggedFrame],
    interface: &str,
) -> BTreeMap<(u32, u16), Vec<&'a LoggedFrame>> {
    let mut map: BTreeMap<(u32, u16), Vec<&LoggedFrame>> = BTreeMap::new();
    for f in frames.iter().filter(|f| f.interface == interface) {
        map.entry((f.id, seq(f))).or_default().push(f);
    }
    map
}

/// Script time (s) of a candump stamp, from the log: each logged record's time is the
/// kernel receive stamp of a frame candump also saw on vcan1, so their difference is the
/// offset between the two time axes (the same for every record, up to the port's
/// stamp conversion).
fn offset_from_log(log: &[serde_json::Value], b2: &BTreeMap<(u32, u16), Vec<&LoggedFrame>>) -> f64 {
    let mut offsets: Vec<f64> = log
        .iter()
        .map(|r| {
            let (id, before) =
                parse_frame(r["before"].as_str().unwrap()).expect("the log's before is a frame");
            let seq = u16::from_be_bytes([before[1], before[2]]);
            let seen = &b2[&(id, seq)];
            assert_eq!(seen.len(), 1, "{id:X} seq {seq} sent once");
            seen[0].time - r["time_s"].as_f64().unwrap()
        })
        .collect();
    offsets.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let spread = offsets.last().unwrap() - offsets[0];
    assert!(
        spread < 0.001,
        "log times and candump stamps disagree by up to {spread} s"
    );
    offsets[offsets.len() / 2]
}

/// Edge tolerance: frames this close to a window edge may fall either side (the
/// gateway's stamp conversion and candump's agree to ~15 us; this is generous).
const EDGE: f64 = 0.002;

#[test]
fn a_c1_cut_drops_exactly_the_sensor_frames_inside_its_window() {
    let script = write_script(
        "cut",
        "version = 1\n[[fault]]\nname = \"c1_cut\"\ndirection = \"B2->B1\"\n\
         messages = [\"YRS_Data\", \"SAS_Data\"]\naction = \"drop\"\nstart = 0.5\nduration = 0.3\n",
    );
    let log = tmp("cut.jsonl");
    let sum = tmp("cut.summary.json");
    let (done, frames) = watched_run(
        "cut",
        &[
            "--script",
            script.to_str().unwrap(),
            "--start-now",
            "--duration",
            "2",
            "--log",
            log.to_str().unwrap(),
            "--summary",
            sum.to_str().unwrap(),
        ],
        Duration::from_millis(1500),
        Duration::ZERO,
    );
    assert!(
        done.stdout.contains("ended by duration elapsed"),
        "{}",
        done.stdout
    );
    println!("bench gateway (cut):\n{}", done.stdout);

    let b2 = by_seq(&frames, "vcan1");
    let b1 = by_seq(&frames, "vcan0");
    let records = read_log(&log);
    assert!(!records.is_empty(), "the cut dropped something");
    for r in &records {
        assert_eq!(r["fault"], "c1_cut");
        assert_eq!(r["action"], "drop");
        assert_eq!(r["change"], "dropped");
        assert_eq!(r["direction"], "B2->B1");
        assert!(r["after"].is_null());
        let t = r["time_s"].as_f64().unwrap();
        assert!((0.5..0.8).contains(&t), "drop at script time {t}");
    }
    let offset = offset_from_log(&records, &b2);
    // The summary's own statement of script time zero agrees with the log's.
    let zero = summary(&sum)["script_zero_realtime_s"].as_f64().unwrap();
    assert!(
        (zero - offset).abs() < 0.002,
        "summary says zero at {zero}, the log at {offset}"
    );

    let logged: BTreeSet<String> = records
        .iter()
        .map(|r| r["before"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(logged.len(), records.len(), "each frame logged once");
    let mut missing = BTreeSet::new();
    let mut in_window = 0;
    for ((id, seq), sent) in &b2 {
        assert_eq!(sent.len(), 1, "{id:X} seq {seq} sent once");
        let arrived = b1.get(&(*id, *seq)).map_or(0, Vec::len);
        assert!(arrived <= 1, "{id:X} seq {seq} arrived {arrived} times");
        if arrived == 0 {
            missing.insert(sent[0].candump());
        } else {
            assert_eq!(b1[&(*id, *seq)][0].data, sent[0].data, "payload untouched");
        }
        let t = sent[0].time - offset;
        if *id == WSS {
            assert_eq!(
                arrived, 1,
                "WSS seq {seq} (t = {t:.4} s) arrives exactly once"
            );
        } else if !(0.5 - EDGE..0.8 + EDGE).contains(&t) {
            assert_eq!(
                arrived, 1,
                "{id:X} seq {seq} at t = {t:.4} s is outside the cut"
            );
        } else if (0.5 + EDGE..0.8 - EDGE).contains(&t) {
            assert_eq!(
                arrived, 0,
                "{id:X} seq {seq} at t = {t:.4} s is inside the cut"
            );
            in_window += 1;
        }
    }
    // What the log says was dropped is exactly what never reached vcan0.
    assert_eq!(logged, missing);
    // 0.3 s of two 10 ms streams is about 60 frames, but under emulation the player
    // stalls and catches up in bursts: count against what vcan1 carried in the window
    // (frames within EDGE of its edges may fall either way).
    let sent_in_cut = b2
        .iter()
        .filter(|((id, _), sent)| *id != WSS && (0.5..0.8).contains(&(sent[0].time - offset)))
        .count();
    assert!(
        sent_in_cut >= 40,
        "only {sent_in_cut} sensor frames in the cut window"
    );
    assert!(
        records.len().abs_diff(sent_in_cut) <= 2,
        "{} drops, {sent_in_cut} sensor frames sent inside the window",
        records.len()
    );
    assert!(
        in_window + 4 >= sent_in_cut,
        "{in_window} of {sent_in_cut} frames well inside the window"
    );
    let wss = b2.keys().filter(|(id, _)| *id == WSS).count();
    assert!(wss >= 70, "{wss} WSS frames sent");

    let s = summary(&sum);
    assert_eq!(s["B2->B1"]["dropped"], records.len() as u64);
    assert_eq!(
        s["B2->B1"]["forwarded"],
        frames.iter().filter(|f| f.interface == "vcan0").count() as u64
    );
    assert_eq!(s["log"]["dropped"], 0);
    assert_eq!(s["log"]["written"], records.len() as u64);
    assert_eq!(s["engine"]["dropped"], records.len() as u64);
    assert!(done.stdout.contains("forwarding latency (receive -> send)"));
}

#[test]
fn a_bytes_fault_corrupts_the_payloads_on_vcan0_exactly_as_specified() {
    let script = write_script(
        "bytes",
        "version = 1\n[[fault]]\nname = \"wss_xor\"\ndirection = \"B2->B1\"\n\
         message = \"WSS_Data\"\naction = \"bytes\"\nop = \"xor\"\nbyte = 0\nvalue = 0xFF\n",
    );
    let log = tmp("bytes.jsonl");
    let (_, frames) = watched_run(
        "bytes",
        &[
            "--script",
            script.to_str().unwrap(),
            "--duration",
            "1.5",
            "--log",
            log.to_str().unwrap(),
        ],
        Duration::from_millis(1000),
        Duration::ZERO,
    );
    let b2 = by_seq(&frames, "vcan1");
    let b1 = by_seq(&frames, "vcan0");
    let records = read_log(&log);
    let mut by_before: BTreeMap<String, &serde_json::Value> = BTreeMap::new();
    for r in &records {
        assert_eq!(r["fault"], "wss_xor");
        assert_eq!(r["change"], "bytes_changed");
        assert_eq!(r["changed_bytes"], serde_json::json!([0]));
        by_before.insert(r["before"].as_str().unwrap().to_string(), r);
    }
    assert_eq!(by_before.len(), records.len());
    let mut wss = 0;
    for ((id, seq), sent) in &b2 {
        let got = b1
            .get(&(*id, *seq))
            .unwrap_or_else(|| panic!("{id:X} seq {seq} never reached vcan0"));
        assert_eq!(got.len(), 1, "{id:X} seq {seq} once");
        let mut expected = sent[0].data.clone();
        if *id == WSS {
            expected[0] ^= 0xFF;
            wss += 1;
            let r = by_before
                .get(&sent[0].candump())
                .unwrap_or_else(|| panic!("WSS seq {seq} has no log record"));
            assert_eq!(
                r["after"],
                got[0].candump(),
                "the log's after is what vcan0 saw"
            );
        }
        assert_eq!(got[0].data, expected, "{id:X} seq {seq}");
    }
    assert_eq!(wss, records.len(), "one record per WSS frame, no other");
    assert!(wss >= 45, "{wss} WSS frames");
}

#[test]
fn start_on_a_frame_starts_script_time_at_its_arrival() {
    // The cut starts 0.1 s after the first SAS_Data, which comes 0.3 s into the play.
    let script = write_script(
        "trigger",
        "version = 1\n[[fault]]\nname = \"yrs_cut\"\ndirection = \"B2->B1\"\n\
         message = \"YRS_Data\"\naction = \"drop\"\nstart = 0.1\nduration = 0.1\n",
    );
    let log = tmp("trigger.jsonl");
    let sum = tmp("trigger.summary.json");
    let (_, frames) = watched_run(
        "trigger",
        &[
            "--script",
            script.to_str().unwrap(),
            "--start-on",
            "0x0C2",
            "--duration",
            "0.6",
            "--log",
            log.to_str().unwrap(),
            "--summary",
            sum.to_str().unwrap(),
        ],
        Duration::from_millis(800),
        Duration::from_millis(300),
    );
    let b2 = by_seq(&frames, "vcan1");
    let b1 = by_seq(&frames, "vcan0");
    let first_sas = b2[&(SAS, 0)][0].time;
    let zero = summary(&sum)["script_zero_realtime_s"].as_f64().unwrap();
    assert!(
        (zero - first_sas).abs() < 0.001,
        "script zero {zero} is the first SAS_Data's arrival {first_sas}"
    );
    let records = read_log(&log);
    // About 10 YRS frames in 0.1 s; counted against what vcan1 carried (see above).
    let yrs_in_cut = b2
        .iter()
        .filter(|((id, _), sent)| *id == YRS && (0.1..0.2).contains(&(sent[0].time - first_sas)))
        .count();
    assert!(
        yrs_in_cut >= 5,
        "only {yrs_in_cut} YRS frames in the cut window"
    );
    assert!(
        records.len().abs_diff(yrs_in_cut) <= 1,
        "{} drops, {yrs_in_cut} YRS frames sent inside the window",
        records.len()
    );
    let offset = offset_from_log(&records, &b2);
    assert!((offset - first_sas).abs() < 0.001);
    for ((id, seq), sent) in &b2 {
        let t = sent[0].time - first_sas;
        let arrived = b1.get(&(*id, *seq)).map_or(0, Vec::len);
        if *id == YRS && (0.1 + EDGE..0.2 - EDGE).contains(&t) {
            assert_eq!(arrived, 0, "YRS seq {seq} at t = {t:.4}");
        } else if *id != YRS || !(0.1 - EDGE..0.2 + EDGE).contains(&t) {
            // Before the trigger (t < 0) everything crosses untouched, too.
            assert_eq!(arrived, 1, "{id:X} seq {seq} at t = {t:.4}");
        }
    }
}

#[test]
fn ctrl_c_stops_the_run_and_flushes_the_log() {
    let script = write_script(
        "ctrlc",
        "version = 1\n[[fault]]\nname = \"wss_xor\"\nmessage = \"WSS_Data\"\n\
         action = \"bytes\"\nop = \"xor\"\nvalue = 0x01\n",
    );
    let log = tmp("ctrlc.jsonl");
    let sum = tmp("ctrlc.summary.json");
    let gw = GatewayProcess::start(
        "ctrlc",
        &[
            "--script",
            script.to_str().unwrap(),
            "--log",
            log.to_str().unwrap(),
            "--summary",
            sum.to_str().unwrap(),
        ],
    );
    play_sensors(Duration::from_millis(500), Duration::ZERO);
    let status = Command::new("kill")
        .args(["-INT", &gw.pid().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let done = gw.wait(Duration::from_secs(10));
    assert!(done.status.success(), "{}\n{}", done.stdout, done.stderr);
    assert!(done.stdout.contains("ended by Ctrl-C"), "{}", done.stdout);
    let records = read_log(&log);
    assert!(records.len() >= 20, "{} records", records.len());
    let s = summary(&sum);
    assert_eq!(s["log"]["written"], records.len() as u64);
    assert_eq!(s["B2->B1"]["modified"], records.len() as u64);
}

/// Brings vcan0 back up even when the test fails half-way.
struct LinkUp;
impl Drop for LinkUp {
    fn drop(&mut self) {
        let _ = Command::new("ip")
            .args(["link", "set", "vcan0", "up"])
            .status();
    }
}

#[test]
fn an_interface_going_down_stops_the_gateway_cleanly_with_a_clear_error() {
    let script = write_script(
        "down",
        "version = 1\n[[fault]]\nname = \"wss_xor\"\nmessage = \"WSS_Data\"\n\
         action = \"bytes\"\nop = \"xor\"\nvalue = 0x01\n",
    );
    let log = tmp("down.jsonl");
    let gw = GatewayProcess::start(
        "down",
        &[
            "--script",
            script.to_str().unwrap(),
            "--duration",
            "20",
            "--log",
            log.to_str().unwrap(),
        ],
    );
    let _restore = LinkUp;
    let player = std::thread::spawn(|| play_sensors(Duration::from_millis(800), Duration::ZERO));
    std::thread::sleep(Duration::from_millis(400));
    let ip = Command::new("ip")
        .args(["link", "set", "vcan0", "down"])
        .status()
        .unwrap();
    assert!(ip.success());
    player.join().unwrap();
    let done = gw.wait(Duration::from_secs(10));
    assert_eq!(
        done.status.code(),
        Some(1),
        "{}\n{}",
        done.stdout,
        done.stderr
    );
    assert!(
        done.stderr.contains("vcan0") && done.stderr.contains("down"),
        "{}",
        done.stderr
    );
    assert!(done.stdout.contains("ended by an error"), "{}", done.stdout);
    let written: u64 = done
        .stdout
        .lines()
        .find_map(|l| l.strip_prefix("fault log: "))
        .and_then(|l| l.split(", ").nth(1))
        .and_then(|w| w.strip_suffix(" written"))
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no fault log line in {}", done.stdout));
    let records = read_log(&log);
    assert!(!records.is_empty());
    assert_eq!(records.len() as u64, written, "the log was flushed");
}

#[test]
fn a_bad_script_is_refused_with_its_position_and_exit_code_2() {
    let script = write_script(
        "bad",
        "version = 1\n[[fault]]\nname = \"x\"\nmessages = [\"YRS_Dta\"]\naction = \"drop\"\n",
    );
    let out = Command::new(bench_bin())
        .args(["gateway", "--b1", "vcan0", "--b2", "vcan1", "--script"])
        .arg(&script)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("{}:4:13:", script.display())) && err.contains("YRS_Data"),
        "{err}"
    );
    // A missing interface: a clear error naming it, exit 2, before anything runs.
    let empty = write_script("empty", "version = 1\n");
    let missing = Command::new(bench_bin())
        .args(["gateway", "--b1", "vcan7", "--b2", "vcan1", "--script"])
        .arg(&empty)
        .output()
        .unwrap();
    assert_eq!(missing.status.code(), Some(2));
    let err = String::from_utf8_lossy(&missing.stderr);
    assert!(err.contains("B1") && err.contains("vcan7"), "{err}");
}
