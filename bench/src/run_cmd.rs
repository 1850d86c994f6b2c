//! `bench run`: the default rig in closed loop. The plant (rt_plant::plant_loop) on
//! branch B2 sends the sensor messages (SAS_Data, YRS_Data, WSS_Data) and takes the
//! brake requests; the emulated VDC (rt_plant::ecu::VdcNode) on branch B1 takes the
//! sensors and sends VDC_BrakeRequest and VDC_Status; the fault gateway
//! (fault_scripts::Gateway) joins the branches at connector C1 and forwards both ways,
//! untouched (an empty script) or through a fault script.
//!
//! # One loop, two kinds of time
//!
//! Both modes run the three parts from one thread, in the same order each plant period
//! `k` (deadline `k * period`): the plant runs its period (it sleeps to the deadline,
//! drains its port, steps the model, sends the sensor frames due), then the gateway
//! steps (forwards what has arrived on either branch, sends delayed and injected
//! frames due), then the VDC node drains its port and runs its control step when its
//! own 10 ms cycle is due. The gateway and the VDC are given the same `now`, read once
//! after the plant's period.
//!
//! - `--sim` (default): two simulated 500 kbit/s buses driven by one `SimClock`, in
//!   virtual time. A frame takes its transmission time on the bus, so it reaches the
//!   next part at the next period: each gateway hop adds one plant period of latency.
//!   Same inputs and seed give the same bytes in every output file.
//! - `--b1 IFACE --b2 IFACE`: four SocketCAN sockets (plant and gateway on B2, VDC and
//!   gateway on B1) and one `WallClock`, in wall time. One thread keeps the timing
//!   honest without locks: the order of the parts within a period is fixed, and the
//!   VDC's cycle and the gateway's receive timestamps come from the same clock the
//!   plant sleeps on. The gateway is polled once per plant period, so on SocketCAN it
//!   adds up to one period per hop (as on the simulated bus). Late periods are run
//!   back to back (overrun policy "warn"), never skipped, so every period has its
//!   record and the trace can be replayed. Ctrl-C stops the run; the files are still
//!   written.
//!
//! Script time zero is the maneuver's t = 0: the clock's epoch (on the simulated bus
//! exactly the plant's period 0; on SocketCAN period 0 starts microseconds after it).
//!
//! # Indicators
//!
//! The plant's records hold the inputs the vehicle got each period and its sensor
//! values, not its sideslip. The records are replayed through the vehicle model (it is
//! deterministic: the replay must give the recorded yaw rate exactly, checked), and
//! the paper's four indicators come from that trace (rt_plant::metrics).

use std::fs;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use can_port::{
    CanPort, Clock, PortCounters, SimBus, SimClock, SimConfig, SocketCanConfig, SocketCanPort,
    WallClock,
};
use clap::Args;
use fault_scripts::{
    Change, Direction, Engine, FaultEvent, FaultRecord, FaultSink, Gateway, GatewayConfig,
    GatewayStats, Script,
};
use rt_plant::Maneuver;
use rt_plant::ecu::vdc_node::NodeStats;
use rt_plant::ecu::{VdcNode, VdcOutput, VdcParams};
use rt_plant::metrics::{self, PaperIndicators};
use rt_plant::params::VehicleParams;
use rt_plant::plant_loop::{LoopConfig, LoopError, OverrunPolicy, PlantLoop, Record, record};
use rt_plant::trace::{Sample, Trace};
use rt_plant::vehicle::Vehicle;
use serde_json::{Value, json};

use crate::inputs::{load_dbc, load_maneuver, load_plant_map, load_vehicle};
use crate::output::{self, out, outln};
use crate::rt;

/// Fault records kept in memory for the log; beyond it they are counted, not kept.
const MAX_FAULT_RECORDS: usize = 1 << 20;

/// `bench run` options.
#[derive(Args, Debug)]
pub struct RunArgs {
    /// The simulated buses in virtual time (the default).
    #[arg(long, conflicts_with_all = ["b1", "b2"])]
    sim: bool,
    /// Branch B1 interface (the VDC's side), e.g. vcan0; needs --b2.
    #[arg(long, value_name = "IFACE", requires = "b2")]
    b1: Option<String>,
    /// Branch B2 interface (the plant's side), e.g. vcan1; needs --b1.
    #[arg(long, value_name = "IFACE", requires = "b1")]
    b2: Option<String>,
    /// Maneuver TOML file or built-in name (default: ISO 7401 step steer).
    #[arg(long, value_name = "FILE|NAME")]
    maneuver: Option<String>,
    /// Fault script for the gateway (default: pass everything through).
    #[arg(long, value_name = "FAULTS.toml")]
    script: Option<PathBuf>,
    /// Network DBC (default: the embedded deploy/rig/bench.dbc). The emulated VDC needs
    /// the rig's messages; with real ECUs on another network, give their DBC, the
    /// plant's --map for it, and --no-vdc.
    #[arg(long, value_name = "FILE.dbc")]
    dbc: Option<PathBuf>,
    /// The plant's signal mapping (default: the embedded deploy/rig/plant-map.toml).
    #[arg(long, value_name = "FILE.toml")]
    map: Option<PathBuf>,
    /// Vehicle parameter TOML (default: the embedded BMW 320i).
    #[arg(long, value_name = "FILE.toml")]
    vehicle: Option<PathBuf>,
    /// Seed of the script's random faults (default: the script's `seed`).
    #[arg(long, value_name = "N")]
    seed: Option<u64>,
    /// Run without the VDC (the car alone; nothing answers on B1).
    #[arg(long)]
    no_vdc: bool,
    /// Write trace.csv, vdc.csv, faults.jsonl (with --script) and summary.json here.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Plant period [us].
    #[arg(long, value_name = "N", default_value_t = 1000)]
    period_us: u64,
    /// On CAN: run the rig's loop (plant, gateway, VDC) SCHED_FIFO at this priority
    /// (1..=99), with memory locked. Virtual time needs none of it.
    #[arg(long, value_name = "N", requires = "b1", conflicts_with = "sim")]
    rt_priority: Option<i32>,
    /// On CAN: pin the rig's loop to this CPU.
    #[arg(long, value_name = "K", requires = "b1", conflicts_with = "sim")]
    cpu: Option<usize>,
}

/// One VDC control step, for vdc.csv.
#[derive(Debug, Clone, Copy)]
struct VdcStep {
    t: Duration,
    out: VdcOutput,
}

/// Collects the gateway's fault records (no I/O on the frame path) and counts them per
/// direction (index 0: B1->B2, 1: B2->B1).
struct CollectSink {
    events: Vec<FaultEvent>,
    not_kept: u64,
    dropped: [u64; 2],
    modified: [u64; 2],
    delayed: [u64; 2],
    duplicated: [u64; 2],
    injected: [u64; 2],
}

impl CollectSink {
    fn new() -> Self {
        CollectSink {
            events: Vec::with_capacity(4096),
            not_kept: 0,
            dropped: [0; 2],
            modified: [0; 2],
            delayed: [0; 2],
            duplicated: [0; 2],
            injected: [0; 2],
        }
    }
}

fn dir_index(d: Direction) -> usize {
    match d {
        Direction::B1ToB2 => 0,
        Direction::B2ToB1 => 1,
    }
}

impl FaultSink for CollectSink {
    fn record(&mut self, r: &FaultRecord<'_>) {
        let i = dir_index(r.direction);
        match r.change {
            Change::Dropped | Change::QueueFull => self.dropped[i] += 1,
            Change::Delayed { .. } => self.delayed[i] += 1,
            Change::Duplicated { copies } => self.duplicated[i] += u64::from(copies),
            Change::Injected => self.injected[i] += 1,
            _ => self.modified[i] += 1,
        }
        if self.events.len() < MAX_FAULT_RECORDS {
            self.events.push(r.event());
        } else {
            self.not_kept += 1;
        }
    }
}

/// What the shared loop produced.
struct LoopOutcome {
    records: Vec<Record>,
    vdc_steps: Vec<VdcStep>,
    vdc_stats: Option<NodeStats>,
    gateway: GatewayStats,
    gateway_ports: [PortCounters; 2],
    plant_port: PortCounters,
    vdc_port: PortCounters,
    error: Option<String>,
    interrupted: bool,
}

impl LoopOutcome {
    /// What [`drive`] returned, with the counters of the rig's parts after the run
    /// (`ports`: the plant's and the VDC's).
    fn collect<G1: CanPort, G2: CanPort>(
        stop: &AtomicBool,
        (records, vdc_steps, error): (Vec<Record>, Vec<VdcStep>, Option<String>),
        node: Option<&VdcNode>,
        gateway: &Gateway<G1, G2>,
        [plant_port, vdc_port]: [PortCounters; 2],
    ) -> Self {
        let (g1, g2) = gateway.ports();
        LoopOutcome {
            interrupted: stop.load(Ordering::Relaxed),
            records,
            vdc_steps,
            vdc_stats: node.map(VdcNode::stats),
            gateway: *gateway.stats(),
            gateway_ports: [g1.counters(), g2.counters()],
            plant_port,
            vdc_port,
            error,
        }
    }
}

/// The parts of the rig, before they are put on ports.
struct Rig {
    plant: PlantLoop,
    node: Option<VdcNode>,
    engine: Engine,
    periods: u64,
    /// The simulated buses' bit rate [bit/s] (the DBC's Baudrate, or 500 kbit/s).
    bitrate: u32,
}

/// Runs `bench run`.
pub fn run(args: RunArgs) -> Result<ExitCode> {
    output::finish(run_rig(args))
}

fn run_rig(args: RunArgs) -> Result<ExitCode> {
    if args.period_us == 0 {
        bail!("--period-us must be at least 1");
    }
    let period = Duration::from_micros(args.period_us);
    let (dbc, dbc_name) = load_dbc(args.dbc.as_deref())?;
    let io = load_plant_map(args.map.as_deref(), &dbc, period)?;
    let params = load_vehicle(args.vehicle.as_deref())?;
    let maneuver = load_maneuver(args.maneuver.as_deref())?;
    let (maneuver, _) = rt_plant::sim::resolve(&params, &maneuver)?;
    let (script, seed) = match &args.script {
        Some(path) => {
            let text = fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            let script = fault_scripts::parse(&text, Some(&dbc))
                .map_err(|e| e.in_file(path.display().to_string()))?;
            let seed = args.seed.unwrap_or(script.seed);
            (script, seed)
        }
        None => (
            Script {
                version: 1,
                seed: 0,
                faults: Vec::new(),
            },
            args.seed.unwrap_or(0),
        ),
    };
    let node = if args.no_vdc {
        None
    } else {
        Some(
            VdcNode::new(&dbc, &dbc_name, VdcParams::default())
                .context("the emulated VDC needs the rig's messages (or run with --no-vdc)")?,
        )
    };
    let periods = (maneuver.duration_s / period.as_secs_f64()).round() as u64;
    let config = LoopConfig {
        period,
        // Never skip: every period gets its record, so the trace replays exactly.
        overrun: OverrunPolicy::Warn,
        brakes_from_can: true,
    };
    let plant = PlantLoop::new(config, io, params.clone(), &maneuver);
    let bitrate = dbc.baudrate().unwrap_or(500_000);
    SimConfig::classic(bitrate).with_context(|| format!("{dbc_name}: the Baudrate"))?;
    let rig = Rig {
        plant,
        node,
        engine: Engine::with_seed(&script, seed),
        periods,
        bitrate,
    };

    let stop = Arc::new(AtomicBool::new(false));
    let mut rt_report = None;
    let started = Instant::now();
    let (mode, mut plant, outcome, sink) = match (&args.b1, &args.b2) {
        (Some(b1), Some(b2)) => {
            if b1 == b2 {
                bail!("--b1 and --b2 are both {b1}: the gateway needs two interfaces");
            }
            {
                let stop = Arc::clone(&stop);
                if let Err(e) = ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed)) {
                    eprintln!(
                        "warning: cannot catch Ctrl-C ({e}); it will end the run without files"
                    );
                }
            }
            // After the Ctrl-C thread exists: it stays an ordinary time-shared thread.
            rt_report = Some(rt::setup(rt::RtRequest {
                priority: args.rt_priority,
                cpu: args.cpu,
            }));
            let (plant, outcome, sink) = run_can(rig, b1, b2, &stop)?;
            (format!("can B1 {b1} B2 {b2}"), plant, outcome, sink)
        }
        _ => {
            let (plant, outcome, sink) = run_sim(rig, &stop);
            ("sim".to_string(), plant, outcome, sink)
        }
    };
    let elapsed = started.elapsed();

    let trace = replay(&outcome.records, &params, &maneuver, period)?;
    let indicators = metrics::paper_indicators(&trace);
    let plant_summary = plant_summary_json(&mut plant, &outcome)?;
    let is_sim = mode == "sim";
    let summary = summary_json(&SummaryParts {
        mode: &mode,
        maneuver: &maneuver.name,
        script: args.script.as_deref(),
        seed,
        period,
        periods,
        indicators: &indicators,
        outcome: &outcome,
        sink: &sink,
        plant: plant_summary,
        wall_time_s: (!is_sim).then_some(elapsed.as_secs_f64()),
        rt: rt_report.as_ref(),
    });

    out!("{}", text_report(&mode, &indicators, &outcome, &sink));
    if let Some(dir) = &args.out {
        fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        write_trace(&dir.join("trace.csv"), plant.io(), &outcome.records, &trace)?;
        write_vdc_log(&dir.join("vdc.csv"), &outcome.vdc_steps)?;
        if args.script.is_some() {
            let names: Vec<String> = script.faults.iter().map(|f| f.name.clone()).collect();
            write_fault_log(&dir.join("faults.jsonl"), &sink.events, &names)?;
        }
        let path = dir.join("summary.json");
        fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
        outln!("files in {}", dir.display());
    }
    if let Some(e) = &outcome.error {
        eprintln!("error: {e}");
        return Ok(ExitCode::from(1));
    }
    if outcome.interrupted {
        eprintln!("stopped by Ctrl-C");
    }
    Ok(ExitCode::SUCCESS)
}

/// The loop shared by both modes: per plant period, the plant, then the gateway, then
/// the VDC, the latter two at one `now`.
#[allow(clippy::too_many_arguments)]
fn drive<C, PP, PV, G1, G2>(
    clock: &mut C,
    plant: &mut PlantLoop,
    plant_port: &mut PP,
    mut node: Option<&mut VdcNode>,
    vdc_port: &mut PV,
    gateway: &mut Gateway<G1, G2>,
    periods: u64,
    sink: &mut CollectSink,
    stop: &AtomicBool,
) -> (Vec<Record>, Vec<VdcStep>, Option<String>)
where
    C: Clock,
    PP: CanPort,
    PV: CanPort,
    G1: CanPort,
    G2: CanPort,
{
    // Room for every record: the plant never blocks on a full channel.
    let (tx, rx) = crossbeam_channel::bounded::<Record>(periods as usize + 1);
    let mut steps = Vec::with_capacity(periods as usize + 1);
    let mut error = None;
    for _ in 0..periods {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        match plant.run(clock, plant_port, 1, Some(&tx), stop) {
            Ok(_) => {}
            Err(e @ LoopError::InterfaceDown { .. })
            | Err(e @ LoopError::Overrun { .. })
            | Err(e @ LoopError::MissedDeadline { .. }) => {
                error = Some(format!("plant: {e}"));
                break;
            }
        }
        let now = clock.now();
        if let Err(e) = gateway.step(now, sink) {
            error = Some(format!("gateway: {e}"));
            break;
        }
        if let Some(node) = node.as_deref_mut() {
            match node.run_port(vdc_port, now) {
                Ok(Some(out)) => steps.push(VdcStep { t: now, out }),
                Ok(None) => {}
                Err(e) => {
                    error = Some(format!("VDC port: {e}"));
                    break;
                }
            }
        } else {
            // Nothing listens on B1 but its queue must not fill up.
            while let Ok(Some(_)) = vdc_port.try_recv() {}
        }
    }
    drop(tx);
    (rx.try_iter().collect(), steps, error)
}

fn run_sim(mut rig: Rig, stop: &AtomicBool) -> (PlantLoop, LoopOutcome, CollectSink) {
    let config = SimConfig::classic(rig.bitrate).expect("checked when the rig was built");
    let b1 = SimBus::new(config);
    let b2 = SimBus::new(config);
    let mut plant_port = b2.add_node("plant");
    let gw_b2 = b2.add_node("gateway-b2");
    let mut vdc_port = b1.add_node("vdc");
    let gw_b1 = b1.add_node("gateway-b1");
    let mut clock = SimClock::for_buses([b1, b2]);
    let mut gateway = Gateway::new(gw_b1, gw_b2, rig.engine, GatewayConfig::default());
    let mut sink = CollectSink::new();
    let (records, vdc_steps, error) = drive(
        &mut clock,
        &mut rig.plant,
        &mut plant_port,
        rig.node.as_mut(),
        &mut vdc_port,
        &mut gateway,
        rig.periods,
        &mut sink,
        stop,
    );
    let outcome = LoopOutcome::collect(
        stop,
        (records, vdc_steps, error),
        rig.node.as_ref(),
        &gateway,
        [plant_port.counters(), vdc_port.counters()],
    );
    (rig.plant, outcome, sink)
}

fn run_can(
    mut rig: Rig,
    b1: &str,
    b2: &str,
    stop: &AtomicBool,
) -> Result<(PlantLoop, LoopOutcome, CollectSink)> {
    let mut clock = WallClock::new();
    let config = SocketCanConfig {
        // Room for a few hundred ms of traffic while the host stalls.
        recv_buffer: Some(1 << 22),
        ..SocketCanConfig::default()
    };
    let open = |iface: &str, what: &str| {
        SocketCanPort::open(iface, &config, clock.epoch()).map_err(|e| anyhow!("{what}: {e}"))
    };
    let mut plant_port = open(b2, "plant port (B2)")?;
    let gw_b2 = open(b2, "gateway port (B2)")?;
    let mut vdc_port = open(b1, "VDC port (B1)")?;
    let gw_b1 = open(b1, "gateway port (B1)")?;
    let mut gateway = Gateway::new(gw_b1, gw_b2, rig.engine, GatewayConfig::default());
    let mut sink = CollectSink::new();
    set_fine_timer_slack();
    let (records, vdc_steps, error) = drive(
        &mut clock,
        &mut rig.plant,
        &mut plant_port,
        rig.node.as_mut(),
        &mut vdc_port,
        &mut gateway,
        rig.periods,
        &mut sink,
        stop,
    );
    // Release: a zero-pressure brake request, forwarded to the plant's branch, so the
    // hydraulic unit lets go now rather than at its own timeout.
    if let Some(node) = rig.node.as_mut() {
        let release = node.release_frame();
        if vdc_port.try_send(&release).is_ok() {
            let until = clock.now() + Duration::from_millis(5);
            while clock.now() < until {
                let now = clock.now();
                clock.sleep_until(now + Duration::from_micros(500));
                let now = clock.now();
                if gateway.step(now, &mut sink).is_err() {
                    break;
                }
            }
        }
    }
    let outcome = LoopOutcome::collect(
        stop,
        (records, vdc_steps, error),
        rig.node.as_ref(),
        &gateway,
        [plant_port.counters(), vdc_port.counters()],
    );
    Ok((rig.plant, outcome, sink))
}

/// Timer slack of 1 ns for this thread: the default 50 us would be added to every wait.
fn set_fine_timer_slack() {
    // SAFETY: PR_SET_TIMERSLACK takes a plain integer.
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
    }
}

/// The records replayed through the vehicle model: the vehicle's full outputs
/// (sideslip included) period by period.
fn replay(
    records: &[Record],
    params: &VehicleParams,
    maneuver: &Maneuver,
    period: Duration,
) -> Result<Trace> {
    let mut vehicle = Vehicle::new(params.clone(), maneuver.initial_speed_kmh / 3.6);
    let dt = period.as_secs_f64();
    let mut trace = Trace::with_capacity(records.len());
    for (i, r) in records.iter().enumerate() {
        if r.period != i as u64 || r.skipped_before != 0 {
            bail!(
                "record {i} is of period {} (skipped {}): the trace has gaps and cannot be replayed",
                r.period,
                r.skipped_before
            );
        }
        let out = vehicle.step(&r.input, dt);
        if out.sensors.yaw_rate != r.sensors.yaw_rate {
            bail!(
                "period {}: the replay gives yaw rate {} rad/s, the plant recorded {}",
                r.period,
                out.sensors.yaw_rate,
                r.sensors.yaw_rate
            );
        }
        trace.samples.push(Sample {
            t: r.t,
            input: r.input,
            out,
        });
    }
    Ok(trace)
}

fn write_trace(
    path: &Path,
    io: &rt_plant::plant_loop::PlantIo,
    records: &[Record],
    trace: &Trace,
) -> Result<()> {
    let mut text = record::csv_header(io);
    text.push_str(",sideslip_rad\n");
    let tx_count = io.tx_names().count();
    let recorded_count = io.recorded_names().len();
    let mut line = String::with_capacity(1024);
    for (r, s) in records.iter().zip(&trace.samples) {
        line.clear();
        r.write_csv(tx_count, recorded_count, &mut line);
        text.push_str(line.trim_end_matches('\n'));
        text.push_str(&format!(",{}\n", s.out.sensors.sideslip));
    }
    fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

fn write_vdc_log(path: &Path, steps: &[VdcStep]) -> Result<()> {
    let mut text = String::from(
        "t_s,mode,active,intervention,degraded,yaw_rate_target_rad_s,\
         brake_fl_pa,brake_fr_pa,brake_rl_pa,brake_rr_pa\n",
    );
    for s in steps {
        let o = &s.out;
        text.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{}\n",
            s.t.as_secs_f64(),
            o.mode.raw(),
            u8::from(o.active),
            u8::from(o.intervention),
            u8::from(o.degraded),
            o.yaw_rate_target,
            o.brake_pa[0],
            o.brake_pa[1],
            o.brake_pa[2],
            o.brake_pa[3],
        ));
    }
    fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

fn write_fault_log(path: &Path, events: &[FaultEvent], names: &[String]) -> Result<()> {
    let mut text = String::new();
    for e in events {
        let fault = names.get(e.fault_index).map_or("(engine)", String::as_str);
        let line = json!({
            "time_s": e.time.as_secs_f64(),
            "time_ns": u64::try_from(e.time.as_nanos()).unwrap_or(u64::MAX),
            "fault": fault,
            "action": e.action,
            "direction": e.direction.name(),
            "id": format!(
                "0x{:X}",
                fault_scripts::script::frame_key(&e.before)
                    & !fault_scripts::script::EXTENDED_KEY_FLAG
            ),
            "dropped": matches!(e.change, Change::Dropped | Change::QueueFull),
            "before": e.before.to_string(),
            "after": e.after.map(|f| f.to_string()),
            "text": e.change.to_string(),
        });
        text.push_str(&serde_json::to_string(&line)?);
        text.push('\n');
    }
    fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// The longest time between two VDC steps [s] (a stalled host shows here).
fn max_step_gap(steps: &[VdcStep]) -> f64 {
    steps
        .windows(2)
        .map(|w| (w[1].t - w[0].t).as_secs_f64())
        .fold(0.0, f64::max)
}

fn plant_summary_json(plant: &mut PlantLoop, outcome: &LoopOutcome) -> Result<Value> {
    Ok(serde_json::to_value(
        plant.summary(Some(outcome.plant_port)),
    )?)
}

struct SummaryParts<'a> {
    mode: &'a str,
    maneuver: &'a str,
    script: Option<&'a Path>,
    seed: u64,
    period: Duration,
    periods: u64,
    indicators: &'a PaperIndicators,
    outcome: &'a LoopOutcome,
    sink: &'a CollectSink,
    plant: Value,
    wall_time_s: Option<f64>,
    /// Real-time setup of the loop thread (CAN runs only).
    rt: Option<&'a rt::RtReport>,
}

/// Frames forwarded in direction `i` (0: B1->B2, 1: B2->B1): sent on the destination
/// branch, less the engine's own injections and extra copies.
fn forwarded(g: &GatewayStats, sink: &CollectSink, i: usize) -> u64 {
    let dest = 1 - i;
    g.sent[dest].saturating_sub(sink.injected[i] + sink.duplicated[i])
}

fn summary_json(p: &SummaryParts<'_>) -> Value {
    let o = p.outcome;
    let g = &o.gateway;
    let s = p.sink;
    let ind = p.indicators;
    let interventions = o.vdc_steps.iter().filter(|s| s.out.intervention).count();
    let degraded = o.vdc_steps.iter().filter(|s| s.out.degraded).count();
    let direction = |i: usize| {
        json!({
            "received": g.received[i],
            "forwarded": forwarded(g, s, i),
            "dropped": s.dropped[i],
            "modified": s.modified[i],
            "delayed": s.delayed[i],
            "duplicated": s.duplicated[i],
            "injected": s.injected[i],
        })
    };
    let port = |c: &PortCounters| json!({"sent": c.sent, "received": c.received, "queue_full": c.queue_full, "rx_dropped": c.rx_dropped});
    let mut v = json!({
        "mode": p.mode,
        "maneuver": p.maneuver,
        "script": p.script.map(|s| s.display().to_string()),
        "seed": p.seed,
        "period_us": u64::try_from(p.period.as_micros()).unwrap_or(u64::MAX),
        "periods_requested": p.periods,
        "periods_run": o.records.len(),
        "interrupted": o.interrupted,
        "error": o.error,
        "indicators": {
            "max_yaw_rate_deg_s": ind.max_yaw_rate.to_degrees(),
            "max_sideslip_deg": ind.max_sideslip.to_degrees(),
            "min_sideslip_deg": ind.min_sideslip.to_degrees(),
            "max_lateral_acceleration_m_s2": ind.max_lateral_acceleration,
        },
        "vdc": match &o.vdc_stats {
            None => Value::Null,
            Some(n) => json!({
                "steps": n.steps,
                "interventions": interventions,
                "degraded": degraded,
                "max_step_gap_s": max_step_gap(&o.vdc_steps),
                "accepted": n.accepted,
                "bad_length": n.bad_length,
                "bad_checksum": n.bad_checksum,
                "bad_counter": n.bad_counter,
                "invalid": n.invalid,
                "sent": n.sent,
                "send_dropped": n.send_dropped,
                "port": port(&o.vdc_port),
            }),
        },
        "gateway": {
            "B1->B2": direction(0),
            "B2->B1": direction(1),
            "echoes_suppressed": g.echoes_suppressed,
            "send_queue_full": g.send_queue_full,
            "backlog_dropped": g.backlog_dropped,
            "fault_records": s.events.len() as u64 + s.not_kept,
            "fault_records_not_kept": s.not_kept,
            "forwarding_latency_max_us": g.forwarding.max.as_secs_f64() * 1e6,
            "forwarding_latency_mean_us": g.forwarding.mean().as_secs_f64() * 1e6,
            "ports": {"B1": port(&o.gateway_ports[0]), "B2": port(&o.gateway_ports[1])},
        },
        "plant": p.plant,
    });
    if let Some(obj) = v.as_object_mut() {
        if let Some(w) = p.wall_time_s {
            obj.insert("wall_time_s".into(), w.into());
        }
        if let Some(rt) = p.rt {
            obj.insert("rt".into(), json!(rt));
        }
    }
    v
}

fn text_report(mode: &str, ind: &PaperIndicators, o: &LoopOutcome, s: &CollectSink) -> String {
    use std::fmt::Write as _;
    let mut t = String::new();
    let _ = writeln!(t, "bench run ({mode}): {} periods", o.records.len());
    let _ = writeln!(t, "paper indicators:");
    let _ = writeln!(
        t,
        "  max yaw rate            {:9.3} deg/s",
        ind.max_yaw_rate.to_degrees()
    );
    let _ = writeln!(
        t,
        "  max sideslip            {:9.3} deg",
        ind.max_sideslip.to_degrees()
    );
    let _ = writeln!(
        t,
        "  min sideslip            {:9.3} deg",
        ind.min_sideslip.to_degrees()
    );
    let _ = writeln!(
        t,
        "  max lateral accel.      {:9.3} m/s^2",
        ind.max_lateral_acceleration
    );
    match &o.vdc_stats {
        None => {
            let _ = writeln!(t, "VDC: none (--no-vdc)");
        }
        Some(n) => {
            let interventions = o.vdc_steps.iter().filter(|s| s.out.intervention).count();
            let degraded = o.vdc_steps.iter().filter(|s| s.out.degraded).count();
            let _ = writeln!(
                t,
                "VDC: {} steps, {interventions} intervening, {degraded} degraded; longest gap \
                 between steps {:.1} ms; frames accepted {}, bad checksum {}, bad counter {}, \
                 invalid {}",
                n.steps,
                max_step_gap(&o.vdc_steps) * 1e3,
                n.accepted,
                n.bad_checksum,
                n.bad_counter,
                n.invalid
            );
        }
    }
    let g = &o.gateway;
    for (i, name) in [(0, "B1->B2"), (1, "B2->B1")] {
        let _ = writeln!(
            t,
            "gateway {name}: received {}, forwarded {}, dropped {}, modified {}, delayed {}, injected {}",
            g.received[i],
            forwarded(g, s, i),
            s.dropped[i],
            s.modified[i],
            s.delayed[i],
            s.injected[i]
        );
    }
    t
}

/// The default rig on the simulated buses, prepared once and run many times with
/// different fault scripts (`bench campaign`). Each run is the `bench run --sim` loop
/// with the VDC: same parts, same order, same indicators.
pub(crate) struct SimRig {
    dbc: dbc::Dbc,
    params: VehicleParams,
    maneuver: Maneuver,
    period: Duration,
    periods: u64,
}

/// What one simulated run gives a campaign.
#[derive(Debug, Clone, Copy)]
pub(crate) struct SimRunResult {
    /// The paper's four indicators from the replayed records.
    pub(crate) indicators: PaperIndicators,
    /// Frames the gateway dropped B2->B1 (the sensor direction).
    pub(crate) dropped_b2_to_b1: u64,
    /// VDC steps run degraded (sensor timeouts).
    pub(crate) vdc_degraded_steps: u64,
}

impl SimRig {
    /// The rig with a maneuver (file or built-in name; `None`: ISO 7401 step steer).
    pub(crate) fn new(maneuver: Option<&str>, period: Duration) -> Result<Self> {
        if period.is_zero() {
            bail!("the plant period must be positive");
        }
        let (dbc, _) = load_dbc(None)?;
        let params = VehicleParams::default();
        let maneuver = load_maneuver(maneuver)?;
        let (maneuver, _) = rt_plant::sim::resolve(&params, &maneuver)?;
        let periods = (maneuver.duration_s / period.as_secs_f64()).round() as u64;
        Ok(SimRig {
            dbc,
            params,
            maneuver,
            period,
            periods,
        })
    }

    /// The rig network (fault scripts resolve message names against it).
    pub(crate) fn dbc(&self) -> &dbc::Dbc {
        &self.dbc
    }

    /// The maneuver's name.
    pub(crate) fn maneuver_name(&self) -> &str {
        &self.maneuver.name
    }

    /// One closed-loop run through `script` (random streams from `seed`). `Ok(None)`
    /// when `stop` was set before the run finished.
    pub(crate) fn run(
        &self,
        script: &Script,
        seed: u64,
        stop: &AtomicBool,
    ) -> Result<Option<SimRunResult>> {
        let io = load_plant_map(None, &self.dbc, self.period)?;
        let node = VdcNode::new(
            &self.dbc,
            "<embedded deploy/rig/bench.dbc>",
            VdcParams::default(),
        )?;
        let config = LoopConfig {
            period: self.period,
            overrun: OverrunPolicy::Warn,
            brakes_from_can: true,
        };
        let rig = Rig {
            plant: PlantLoop::new(config, io, self.params.clone(), &self.maneuver),
            node: Some(node),
            engine: Engine::with_seed(script, seed),
            periods: self.periods,
            bitrate: self.dbc.baudrate().unwrap_or(500_000),
        };
        let (_plant, outcome, sink) = run_sim(rig, stop);
        if let Some(e) = &outcome.error {
            bail!("{e}");
        }
        if outcome.interrupted || (outcome.records.len() as u64) < self.periods {
            return Ok(None);
        }
        let trace = replay(&outcome.records, &self.params, &self.maneuver, self.period)?;
        Ok(Some(SimRunResult {
            indicators: metrics::paper_indicators(&trace),
            dropped_b2_to_b1: sink.dropped[1],
            vdc_degraded_steps: outcome.vdc_steps.iter().filter(|s| s.out.degraded).count() as u64,
        }))
    }
}
