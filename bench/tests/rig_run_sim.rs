//! `bench run --sim`: the default rig (plant on B2, VDC on B1, the gateway between) on
//! two simulated buses in virtual time, run as the binary.
//!
//! - Pass-through: the paper's four indicators agree within 1 % with the plant and the
//!   VDC on one simulated bus (no gateway; the setup of tests/vdc_sim_bus.rs, rebuilt
//!   here from the same library parts). The gateway is stepped once per plant period,
//!   so each hop adds one period (1 ms) to the sensor and brake paths: a little more
//!   latency than on one bus, hence the tolerance.
//! - A cut of YRS_Data and SAS_Data B2->B1 for 0.2 s from t = 1.1 s (inside the step
//!   steer): the fault log shows drops of exactly those frames, in the window only;
//!   the VDC runs degraded; the car yaws and slips more than with the connector intact.
//! - The example script c1_cut.toml (50 ms from 1.0 s) drops in its window only.
//! - Two runs give identical files.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use can_port::{Clock, SimBus, SimClock, SimConfig};
use rt_plant::ecu::wire::rig_dbc;
use rt_plant::ecu::{VdcNode, VdcParams};
use rt_plant::metrics::{self, PaperIndicators};
use rt_plant::plant_loop::{DEFAULT_MAP_TOML, LoopConfig, OverrunPolicy, PlantLoop, Record, map};
use rt_plant::trace::{Sample, Trace};
use rt_plant::vehicle::Vehicle;
use rt_plant::{Maneuver, VehicleParams};
use serde_json::Value;

const PERIOD: Duration = Duration::from_millis(1);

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

/// Plant and VDC on one simulated bus, no gateway; indicators from the replayed records.
fn single_bus_indicators() -> PaperIndicators {
    let dbc = rig_dbc();
    let io = map::compile(DEFAULT_MAP_TOML, "plant-map.toml", &dbc, PERIOD).expect("map");
    let maneuver = Maneuver::default_step_steer();
    let config = LoopConfig {
        period: PERIOD,
        overrun: OverrunPolicy::Warn,
        brakes_from_can: true,
    };
    let mut plant = PlantLoop::new(config, io, VehicleParams::default(), &maneuver);
    let bus = SimBus::new(SimConfig::classic(500_000).unwrap());
    let mut plant_port = bus.add_node("plant");
    let mut vdc_port = bus.add_node("vdc");
    let mut clock = SimClock::new(bus);
    let mut node = VdcNode::new(&dbc, "bench.dbc", VdcParams::default()).expect("rig DBC");
    let (tx, rx) = crossbeam_channel::unbounded();
    let stop = AtomicBool::new(false);
    let periods = (maneuver.duration_s / PERIOD.as_secs_f64()).round() as u64;
    for _ in 0..periods {
        plant
            .run(&mut clock, &mut plant_port, 1, Some(&tx), &stop)
            .expect("plant period");
        node.run_port(&mut vdc_port, clock.now()).expect("sim port");
    }
    drop(tx);
    let records: Vec<Record> = rx.iter().collect();
    let mut vehicle = Vehicle::new(VehicleParams::default(), maneuver.initial_speed_kmh / 3.6);
    let mut trace = Trace::with_capacity(records.len());
    for r in &records {
        let out = vehicle.step(&r.input, PERIOD.as_secs_f64());
        assert_eq!(out.sensors.yaw_rate, r.sensors.yaw_rate, "replay departs");
        trace.samples.push(Sample {
            t: r.t,
            input: r.input,
            out,
        });
    }
    metrics::paper_indicators(&trace)
}

fn print_pair(label_a: &str, a: &PaperIndicators, label_b: &str, b: &PaperIndicators) {
    println!("paper indicators          {label_a:>12} {label_b:>12}");
    println!(
        "  max yaw rate [deg/s] {:12.3} {:12.3}",
        a.max_yaw_rate.to_degrees(),
        b.max_yaw_rate.to_degrees()
    );
    println!(
        "  max sideslip [deg]   {:12.3} {:12.3}",
        a.max_sideslip.to_degrees(),
        b.max_sideslip.to_degrees()
    );
    println!(
        "  min sideslip [deg]   {:12.3} {:12.3}",
        a.min_sideslip.to_degrees(),
        b.min_sideslip.to_degrees()
    );
    println!(
        "  max lat acc [m/s^2]  {:12.3} {:12.3}",
        a.max_lateral_acceleration, b.max_lateral_acceleration
    );
}

fn within(name: &str, a: f64, b: f64, scale: f64, tolerance: f64) {
    let rel = (a - b).abs() / scale;
    assert!(
        rel <= tolerance,
        "{name}: {a:.5} vs {b:.5} differ by {:.2} % of {scale:.5} (limit {:.1} %)",
        100.0 * rel,
        100.0 * tolerance
    );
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
fn pass_through_matches_one_bus_and_a_cut_makes_the_car_yaw_more() {
    // (a) pass-through against the plant and VDC on one bus.
    let pass_dir = out_dir("pass");
    let (stdout, pass) = bench_run(&[], &pass_dir);
    println!("{stdout}");
    assert!(stdout.contains("max yaw rate"), "{stdout}");
    let on_rig = indicators(&pass);
    let one_bus = single_bus_indicators();
    print_pair("rig (2 buses)", &on_rig, "one bus", &one_bus);
    within(
        "max yaw rate",
        on_rig.max_yaw_rate,
        one_bus.max_yaw_rate,
        one_bus.max_yaw_rate.abs(),
        0.01,
    );
    within(
        "max lateral acceleration",
        on_rig.max_lateral_acceleration,
        one_bus.max_lateral_acceleration,
        one_bus.max_lateral_acceleration.abs(),
        0.01,
    );
    let peak = one_bus.min_sideslip.abs().max(one_bus.max_sideslip.abs());
    within(
        "max sideslip",
        on_rig.max_sideslip,
        one_bus.max_sideslip,
        peak,
        0.01,
    );
    within(
        "min sideslip",
        on_rig.min_sideslip,
        one_bus.min_sideslip,
        peak,
        0.01,
    );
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
    let script_arg = script.to_str().unwrap().to_string();
    let cut_out = cut_dir.join("out");
    let (stdout, cut) = bench_run(&["--script", &script_arg], &cut_out);
    println!("{stdout}");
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
    print_pair("pass-through", &on_rig, "cut 0.2 s", &with_cut);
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
    bench_run(&["--script", example.to_str().unwrap()], &example_out);
    let (sas, yrs) = assert_drops_in_window(&fault_log(&example_out), 1.0, 1.05);
    assert_eq!((sas, yrs), (5, 5), "50 ms of two 10 ms messages");

    // (c) determinism: the same runs again give the same bytes.
    let again = out_dir("pass_again");
    bench_run(&[], &again);
    assert_same_files(&pass_dir, &again);
    let cut_again = out_dir("cut_again");
    bench_run(&["--script", &script_arg], &cut_again);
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
