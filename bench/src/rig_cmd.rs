//! `bench rig ...`: run sides of the rig. `bench rig plant` runs the plant: the vehicle
//! model in the locked-timing loop (rt_plant::plant_loop), emulating the rig's sensors
//! (SAS, YRS, WSS) and taking the VDC's brake requests, on SocketCAN in wall time
//! (`--can`), on the simulated bus in virtual time (`--sim`), or on a UDP loopback
//! socket in wall time (`--loopback`, for timing benchmarks on hosts without CAN).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use can_port::clock::monotonic_now;
use can_port::{
    CanFrame, CanPort, Clock, MonotonicEpoch, NodeOptions, PortCounters, PortError, Received,
    SendError, SimBus, SimClock, SimConfig, SocketCanPort, WallClock,
};
use clap::{ArgGroup, Args, Subcommand, ValueEnum};
use crossbeam_channel::Receiver;
use rt_plant::plant_loop::{
    LoopConfig, LoopError, OverrunPolicy, PlantLoop, Record, RunSummary, record,
};

use crate::inputs::{load_dbc, load_maneuver, load_plant_map, load_vehicle};
use crate::output::{self, out, outln};
use crate::rt;

/// Rig commands.
#[derive(Subcommand)]
pub enum RigCommand {
    /// Run the plant side of the rig: the vehicle model as the rig's sensors and brake
    /// actuator, at a fixed period, on a CAN interface or the simulated bus.
    Plant(PlantArgs),
}

/// How a period's overrun is handled.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Overrun {
    /// Count and go on; late periods run back to back.
    Warn,
    /// Count and skip the grid points already passed (the model integrates them).
    Skip,
    /// Stop the run.
    Stop,
}

/// `bench rig plant` options.
#[derive(Args)]
#[command(group(ArgGroup::new("port").required(true).args(["can", "sim", "loopback"])))]
pub struct PlantArgs {
    /// SocketCAN interface (can0, vcan0): wall time, the plant of a real rig.
    #[arg(long, value_name = "IFACE")]
    can: Option<String>,
    /// The simulated bus in virtual time (as fast as the model runs); also writes the
    /// bus's frames as frames.log (candump -L format) into --out.
    #[arg(long)]
    sim: bool,
    /// A UDP socket on 127.0.0.1 that receives its own frames: wall time, one
    /// send/receive syscall per frame as on SocketCAN, no kernel CAN needed (for the
    /// loop-latency benchmark).
    #[arg(long)]
    loopback: bool,
    /// Maneuver TOML file or built-in name (default: ISO 7401 step steer). Built-ins:
    /// iso7401_step, iso7401_sine, iso7401_pulse, fmvss126_sis,
    /// fmvss126_sine_with_dwell, iso4138_circle, iso3888_2_lane_change.
    #[arg(long)]
    maneuver: Option<String>,
    /// Vehicle parameter TOML (default: the embedded BMW 320i).
    #[arg(long)]
    vehicle: Option<PathBuf>,
    /// Signal mapping TOML (default: the embedded deploy/rig/plant-map.toml).
    #[arg(long)]
    map: Option<PathBuf>,
    /// Network DBC (default: the embedded deploy/rig/bench.dbc).
    #[arg(long)]
    dbc: Option<PathBuf>,
    /// Loop period [us].
    #[arg(long, default_value_t = 1000)]
    period_us: u64,
    /// Run length [s] (default: the maneuver's duration).
    #[arg(long)]
    duration: Option<f64>,
    /// Run the loop SCHED_FIFO at this priority (1..=99).
    #[arg(long, value_name = "N")]
    rt_priority: Option<i32>,
    /// Pin the loop to this CPU.
    #[arg(long, value_name = "K")]
    cpu: Option<usize>,
    /// What to do when a period overruns.
    #[arg(long, value_enum, default_value = "skip")]
    overrun: Overrun,
    /// Take brakes from the maneuver, not from the CAN brake requests.
    #[arg(long)]
    open_loop: bool,
    /// Sensor model TOML (seed; offset, noise_std, delay_s per signal, SI units)
    /// applied between the model and the sensor frames.
    #[arg(long, value_name = "FILE")]
    sensors: Option<PathBuf>,
    /// Write trace.csv, summary.json (and frames.log with --sim) here.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
}

/// Runs a `bench rig` subcommand.
pub fn run(cmd: RigCommand) -> Result<ExitCode> {
    output::finish(match cmd {
        RigCommand::Plant(args) => run_plant(args),
    })
}

/// Where the run's files go.
struct Outputs {
    dir: PathBuf,
    writer: JoinHandle<Result<u64>>,
}

/// The writer thread: records to trace.csv; prints overrun warnings (at most one a
/// second) while the run goes on.
fn spawn_writer(
    path: PathBuf,
    header: String,
    tx_count: usize,
    recorded_count: usize,
    records: Receiver<Record>,
) -> Result<JoinHandle<Result<u64>>> {
    let file = File::create(&path).with_context(|| format!("cannot create {}", path.display()))?;
    let handle = std::thread::Builder::new()
        .name("trace-writer".into())
        .spawn(move || -> Result<u64> {
            let mut out = BufWriter::with_capacity(1 << 20, file);
            writeln!(out, "{header}")?;
            let mut line = String::with_capacity(1024);
            let mut rows = 0u64;
            let mut overruns = 0u64;
            let mut last_warning: Option<Instant> = None;
            for rec in records.iter() {
                line.clear();
                rec.write_csv(tx_count, recorded_count, &mut line);
                out.write_all(line.as_bytes())
                    .with_context(|| format!("writing {}", path.display()))?;
                rows += 1;
                if rec.overrun || rec.skipped_before > 0 {
                    overruns += 1;
                    if last_warning.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
                        eprintln!(
                            "warning: period {} overran or skipped ({} so far; compute {:.1} us)",
                            rec.period,
                            overruns,
                            rec.compute.as_secs_f64() * 1e6
                        );
                        last_warning = Some(Instant::now());
                    }
                }
            }
            out.flush()
                .with_context(|| format!("writing {}", path.display()))?;
            Ok(rows)
        })
        .context("cannot start the trace writer thread")?;
    Ok(handle)
}

fn run_plant(args: PlantArgs) -> Result<ExitCode> {
    if args.period_us == 0 {
        bail!("--period-us must be at least 1");
    }
    let period = Duration::from_micros(args.period_us);
    let (dbc, _) = load_dbc(args.dbc.as_deref())?;
    let io = load_plant_map(args.map.as_deref(), &dbc, period)?;
    let params = load_vehicle(args.vehicle.as_deref())?;
    let maneuver = load_maneuver(args.maneuver.as_deref())?;
    let (maneuver, _) = rt_plant::sim::resolve(&params, &maneuver)?;
    let duration = args.duration.unwrap_or(maneuver.duration_s);
    if !(duration.is_finite() && duration > 0.0) {
        bail!("--duration must be a positive number of seconds, got {duration}");
    }
    let periods = (duration / period.as_secs_f64()).round() as u64;
    let overrun = match args.overrun {
        Overrun::Warn => OverrunPolicy::Warn,
        Overrun::Skip => OverrunPolicy::Skip,
        Overrun::Stop => OverrunPolicy::Stop,
    };
    let config = LoopConfig {
        period,
        overrun,
        brakes_from_can: !args.open_loop,
    };
    let mut plant_loop = PlantLoop::new(config, io, params, &maneuver);
    if let Some(path) = &args.sensors {
        let sensors = rt_plant::ecu::sensors::SensorParams::from_file(path)?;
        plant_loop = plant_loop.with_sensor_model(&sensors);
    }

    // Threads first (writer, Ctrl-C), then the real-time setup of this thread.
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        if let Err(e) = ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed)) {
            eprintln!("warning: cannot catch Ctrl-C ({e}); it will kill the run without files");
        }
    }
    let (record_tx, record_rx) = crossbeam_channel::bounded::<Record>(1 << 16);
    let outputs = match &args.out {
        Some(dir) => {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
            let io = plant_loop.io();
            let writer = spawn_writer(
                dir.join("trace.csv"),
                record::csv_header(io),
                io.tx_names().count(),
                io.recorded_names().len(),
                record_rx,
            )?;
            Some(Outputs {
                dir: dir.clone(),
                writer,
            })
        }
        None => {
            drop(record_rx);
            None
        }
    };
    let records = outputs.as_ref().map(|_| &record_tx);

    let rt_report = rt::setup(rt::RtRequest {
        priority: args.rt_priority,
        cpu: args.cpu,
    });

    let started = Instant::now();
    let (mode, result, port_counters, frames_logged) = if let Some(iface) = &args.can {
        let mut clock = WallClock::new();
        // The port error's text already names the OS error; keep it as one message.
        let mut port = SocketCanPort::open_default(iface, clock.epoch())
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let r = plant_loop.run(&mut clock, &mut port, periods, records, &stop);
        (format!("can {iface}"), r, port.counters(), None)
    } else if args.loopback {
        let mut clock = WallClock::new();
        let mut port = UdpLoopbackPort::open(clock.epoch())?;
        let r = plant_loop.run(&mut clock, &mut port, periods, records, &stop);
        ("loopback".to_string(), r, port.counters(), None)
    } else {
        let (r, counters, logged) = run_sim(
            &mut plant_loop,
            &dbc,
            periods,
            records,
            &stop,
            args.out.as_deref(),
        )?;
        ("sim".to_string(), r, counters, Some(logged))
    };
    let elapsed = started.elapsed();
    drop(record_tx);

    let summary = plant_loop.summary(Some(port_counters));
    let stopped = match &result {
        Ok(n) if *n < periods && stop.load(Ordering::Relaxed) => {
            Some(format!("stopped by Ctrl-C after {n} periods"))
        }
        Ok(_) => None,
        Err(e) => Some(e.to_string()),
    };
    let mut rows = None;
    if let Some(out) = outputs {
        let written = out
            .writer
            .join()
            .map_err(|_| anyhow::anyhow!("the trace writer thread panicked"))??;
        rows = Some(written);
        write_summary(
            &out.dir.join("summary.json"),
            &summary,
            &SummaryExtras {
                mode: &mode,
                periods_requested: periods,
                wall_time_s: elapsed.as_secs_f64(),
                trace_rows: written,
                frames_logged,
                stopped: stopped.as_deref(),
                rt: &rt_report,
            },
        )?;
    }

    out!("{}", summary.to_text());
    outln!(
        "mode {mode}: {} periods in {:.3} s wall{}",
        summary.timing.periods,
        elapsed.as_secs_f64(),
        rows.map_or(String::new(), |r| format!(", {r} trace rows"))
    );
    if let Some(dir) = &args.out {
        outln!("files in {}", dir.display());
    }
    match (result, stopped) {
        (Err(e), _) => {
            eprintln!("error: {e}");
            Ok(ExitCode::from(1))
        }
        (Ok(_), Some(why)) => {
            eprintln!("{why}");
            Ok(ExitCode::SUCCESS)
        }
        (Ok(_), None) => Ok(ExitCode::SUCCESS),
    }
}

/// The plant on a simulated bus at the DBC's baud rate, with a recorder node whose
/// frames go to frames.log. Runs in chunks so the recorder's queue never overflows.
fn run_sim(
    plant_loop: &mut PlantLoop,
    dbc: &dbc::Dbc,
    periods: u64,
    records: Option<&crossbeam_channel::Sender<Record>>,
    stop: &AtomicBool,
    out: Option<&Path>,
) -> Result<(Result<u64, LoopError>, PortCounters, u64)> {
    let baud = dbc.baudrate().unwrap_or(500_000);
    let bus = SimBus::new(SimConfig::classic(baud).context("the DBC's Baudrate")?);
    let mut plant = bus.add_node("plant");
    let mut recorder = bus.add_node_with(
        "recorder",
        NodeOptions {
            rx_queue_len: Some(1 << 16),
            ..NodeOptions::default()
        },
    );
    let mut clock = SimClock::new(bus);
    let mut log = match out {
        Some(dir) => {
            let path = dir.join("frames.log");
            Some(BufWriter::new(File::create(&path).with_context(|| {
                format!("cannot create {}", path.display())
            })?))
        }
        None => None,
    };
    let mut logged = 0u64;
    let mut done = 0u64;
    let mut drain = |recorder: &mut can_port::SimPort| -> Result<()> {
        while let Some(rx) = recorder.try_recv()? {
            if let (Some(frame), Some(log)) = (rx.frame(), log.as_mut()) {
                writeln!(
                    log,
                    "{}",
                    can_port::candump::format_line(rx.timestamp(), "sim0", frame)
                )?;
                logged += 1;
            }
        }
        Ok(())
    };
    let result = loop {
        if done >= periods || stop.load(Ordering::Relaxed) {
            break Ok(done);
        }
        let chunk = (periods - done).min(1000);
        match plant_loop.run(&mut clock, &mut plant, chunk, records, stop) {
            Ok(n) => done += n,
            Err(e) => break Err(e),
        }
        drain(&mut recorder)?;
    };
    // Let the last frames finish on the wire.
    let end = clock.now() + Duration::from_millis(10);
    clock.sleep_until(end);
    drain(&mut recorder)?;
    if let Some(mut log) = log {
        log.flush().context("writing frames.log")?;
    }
    Ok((result, plant.counters(), logged))
}

struct SummaryExtras<'a> {
    mode: &'a str,
    periods_requested: u64,
    wall_time_s: f64,
    trace_rows: u64,
    frames_logged: Option<u64>,
    stopped: Option<&'a str>,
    rt: &'a rt::RtReport,
}

fn write_summary(path: &Path, summary: &RunSummary, extras: &SummaryExtras<'_>) -> Result<()> {
    let mut value = serde_json::to_value(summary)?;
    if let Some(obj) = value.as_object_mut() {
        obj.insert("mode".into(), extras.mode.into());
        obj.insert("periods_requested".into(), extras.periods_requested.into());
        obj.insert("wall_time_s".into(), extras.wall_time_s.into());
        obj.insert("trace_rows".into(), extras.trace_rows.into());
        if let Some(n) = extras.frames_logged {
            obj.insert("frames_logged".into(), n.into());
        }
        obj.insert(
            "stopped".into(),
            extras.stopped.map_or(serde_json::Value::Null, Into::into),
        );
        obj.insert("realtime".into(), serde_json::to_value(extras.rt)?);
    }
    let text = serde_json::to_string_pretty(&value)?;
    std::fs::write(path, text + "\n").with_context(|| format!("cannot write {}", path.display()))
}

/// A UDP socket on 127.0.0.1 connected to itself, carrying each frame as a 16-byte
/// datagram (like a `struct can_frame`: id with the extended flag in bit 31, length,
/// 3 pad bytes, 8 data bytes). Every `try_send` is one `send` syscall and every
/// `try_recv` one `recv`, as on a SocketCAN raw socket; it receives its own frames,
/// which the plant then counts as unknown ids.
struct UdpLoopbackPort {
    sock: UdpSocket,
    epoch: MonotonicEpoch,
    counters: PortCounters,
}

impl UdpLoopbackPort {
    fn open(epoch: MonotonicEpoch) -> Result<Self> {
        let sock = UdpSocket::bind("127.0.0.1:0").context("binding a UDP loopback socket")?;
        sock.connect(sock.local_addr()?)
            .context("connecting the UDP loopback socket")?;
        sock.set_nonblocking(true)?;
        Ok(Self {
            sock,
            epoch,
            counters: PortCounters::default(),
        })
    }

    fn io_error(&self, e: std::io::Error) -> PortError {
        PortError::Io {
            name: "loopback".to_string(),
            reason: e,
        }
    }
}

impl CanPort for UdpLoopbackPort {
    fn try_recv(&mut self) -> Result<Option<Received>, PortError> {
        let mut buf = [0u8; 16];
        match self.sock.recv(&mut buf) {
            Ok(16) => {
                let word = u32::from_le_bytes([buf[0], buf[1], buf[2], buf[3]]);
                let extended = word & 0x8000_0000 != 0;
                let len = usize::from(buf[4]).min(8);
                let frame = CanFrame::make_id(word & 0x1FFF_FFFF, extended)
                    .and_then(|id| CanFrame::classic(id, &buf[8..8 + len]))
                    .map_err(|e| PortError::Malformed {
                        name: "loopback".to_string(),
                        detail: e.to_string(),
                    })?;
                self.counters.received += 1;
                Ok(Some(Received::Frame {
                    frame,
                    timestamp: self.epoch.since(monotonic_now()),
                }))
            }
            Ok(n) => Err(PortError::Malformed {
                name: "loopback".to_string(),
                detail: format!("{n}-byte datagram"),
            }),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => Ok(None),
            Err(e) => Err(self.io_error(e)),
        }
    }

    fn try_send(&mut self, frame: &CanFrame) -> Result<(), SendError> {
        let mut buf = [0u8; 16];
        let word = frame.raw_id() | if frame.is_extended() { 0x8000_0000 } else { 0 };
        buf[..4].copy_from_slice(&word.to_le_bytes());
        let data = frame.data();
        let len = data.len().min(8);
        buf[4] = len as u8;
        buf[8..8 + len].copy_from_slice(&data[..len]);
        match self.sock.send(&buf) {
            Ok(_) => {
                self.counters.sent += 1;
                Ok(())
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                self.counters.queue_full += 1;
                Err(SendError::QueueFull)
            }
            Err(e) => Err(SendError::Port(self.io_error(e))),
        }
    }

    fn name(&self) -> &str {
        "loopback"
    }

    fn counters(&self) -> PortCounters {
        self.counters
    }
}
