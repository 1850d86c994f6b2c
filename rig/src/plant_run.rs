//! The rig's plant side on its own (`bench rig plant`): the locked-timing plant loop
//! on SocketCAN in wall time, on the simulated bus in virtual time (with a recorder
//! node writing every frame as candump -L), or on a UDP loopback port; its records go
//! to a writer thread that streams `trace.csv`.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use can_port::{
    CanPort, Clock, NodeOptions, PortCounters, SimBus, SimClock, SimConfig, SocketCanPort,
    WallClock,
};
use crossbeam_channel::Receiver;
use rt_plant::plant_loop::{LoopError, PlantLoop, Record, RunSummary, record};
use serde_json::Value;

use crate::error::{Result, RigError};
use crate::files::{self, write_atomic};
use crate::rt::{self, RtReport, RtRequest};

/// Where the plant runs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PlantPort {
    /// A SocketCAN interface, in wall time.
    Can(String),
    /// The simulated bus, in virtual time, at this bit rate [bit/s].
    Sim(u32),
    /// A UDP socket on 127.0.0.1 in wall time that hears its own frames
    /// ([`can_port::LoopbackPort::looped`]; timing benchmarks on hosts without CAN).
    Loopback,
}

impl PlantPort {
    /// `can IFACE`, `sim` or `loopback`.
    pub fn describe(&self) -> String {
        match self {
            PlantPort::Can(iface) => format!("can {iface}"),
            PlantPort::Sim(_) => "sim".into(),
            PlantPort::Loopback => "loopback".into(),
        }
    }
}

/// What a plant run did.
pub struct PlantRunReport {
    /// Where it ran.
    pub port: PlantPort,
    /// The loop's summary (timing, messages, counters, the port's counters).
    pub summary: RunSummary,
    /// Periods asked for.
    pub periods_requested: u64,
    /// Periods run, or why the loop stopped.
    pub result: std::result::Result<u64, LoopError>,
    /// Whether the stop flag ended it early.
    pub stopped: bool,
    /// Wall time [s].
    pub wall_time_s: f64,
    /// Rows written to trace.csv (with an output folder).
    pub trace_rows: Option<u64>,
    /// Frames written to frames.log (simulated bus with an output folder).
    pub frames_logged: Option<u64>,
    /// The loop thread's real-time setup.
    pub rt: RtReport,
}

impl PlantRunReport {
    /// Why the run ended before its periods, in words (`None`: it ran them all).
    pub fn stopped_text(&self) -> Option<String> {
        match &self.result {
            Ok(n) if self.stopped => Some(format!("stopped by Ctrl-C after {n} periods")),
            Ok(_) => None,
            Err(e) => Some(e.to_string()),
        }
    }

    /// summary.json.
    pub fn summary_json(&self) -> Result<Value> {
        let invalid = |e: serde_json::Error| RigError::Invalid(format!("summary.json: {e}"));
        let mut value = serde_json::to_value(&self.summary).map_err(invalid)?;
        if let Some(obj) = value.as_object_mut() {
            obj.insert("mode".into(), self.port.describe().into());
            obj.insert("periods_requested".into(), self.periods_requested.into());
            obj.insert("wall_time_s".into(), self.wall_time_s.into());
            obj.insert("trace_rows".into(), self.trace_rows.unwrap_or(0).into());
            if let Some(n) = self.frames_logged {
                obj.insert("frames_logged".into(), n.into());
            }
            obj.insert(
                "stopped".into(),
                self.stopped_text().map_or(Value::Null, Into::into),
            );
            obj.insert(
                "realtime".into(),
                serde_json::to_value(&self.rt).map_err(invalid)?,
            );
        }
        Ok(value)
    }
}

/// Hears warnings while a run goes on (overruns, refused real-time steps).
pub type Warn = std::sync::Arc<dyn Fn(&str) + Send + Sync>;

/// The writer thread: one CSV line per record until the channel closes; `warn` hears of
/// overrun periods (at most once a second).
fn spawn_writer(
    path: PathBuf,
    header: String,
    (tx_count, recorded_count): (usize, usize),
    records: Receiver<Record>,
    warn: Warn,
) -> Result<JoinHandle<Result<u64>>> {
    let file = File::create(&path).map_err(|e| RigError::write(&path, e))?;
    std::thread::Builder::new()
        .name("trace-writer".into())
        .spawn(move || -> Result<u64> {
            let mut out = BufWriter::with_capacity(1 << 20, file);
            let failed = |e| RigError::write(&path, e);
            writeln!(out, "{header}").map_err(failed)?;
            let mut line = String::with_capacity(1024);
            let mut rows = 0u64;
            let mut overruns = 0u64;
            let mut last_warning: Option<Instant> = None;
            for rec in records.iter() {
                line.clear();
                rec.write_csv(tx_count, recorded_count, &mut line);
                out.write_all(line.as_bytes()).map_err(failed)?;
                rows += 1;
                if rec.overrun || rec.skipped_before > 0 {
                    overruns += 1;
                    if last_warning.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
                        warn(&format!(
                            "period {} overran or skipped ({} so far; compute {:.1} us)",
                            rec.period,
                            overruns,
                            rec.compute.as_secs_f64() * 1e6
                        ));
                        last_warning = Some(Instant::now());
                    }
                }
            }
            out.flush().map_err(failed)?;
            Ok(rows)
        })
        .map_err(|e| RigError::Invalid(format!("cannot start the trace writer thread: {e}")))
}

/// Runs `plant` for `periods` on `port` until done or `stop`, with the real-time setup
/// `rt` of this thread (made after the writer thread exists, which stays ordinary).
/// With `out`, writes trace.csv (streamed), frames.log (simulated bus) and, last,
/// summary.json there; `warn` hears of overruns while it runs and of each real-time
/// step the system refused.
pub fn run_plant(
    mut plant: PlantLoop,
    port: PlantPort,
    periods: u64,
    out: Option<&Path>,
    rt_request: RtRequest,
    stop: &AtomicBool,
    warn: Warn,
) -> Result<PlantRunReport> {
    let (record_tx, record_rx) = crossbeam_channel::bounded::<Record>(1 << 16);
    let writer = match out {
        Some(dir) => {
            files::create_dir(dir)?;
            let io = plant.io();
            Some(spawn_writer(
                dir.join("trace.csv"),
                record::csv_header(io),
                (io.tx_names().count(), io.recorded_names().len()),
                record_rx,
                warn.clone(),
            )?)
        }
        None => {
            drop(record_rx);
            None
        }
    };
    let records = writer.as_ref().map(|_| &record_tx);
    let rt = rt::setup(rt_request);
    for what in &rt.refused {
        warn(&format!("{what}; running without it"));
    }
    let started = Instant::now();
    let (result, port_counters, frames_logged) = match &port {
        PlantPort::Can(iface) => {
            let mut clock = WallClock::new();
            let mut p = SocketCanPort::open_default(iface, clock.epoch())
                .map_err(|e| RigError::port(iface.clone(), e))?;
            let r = plant.run(&mut clock, &mut p, periods, records, stop);
            (r, p.counters(), None)
        }
        PlantPort::Loopback => {
            let mut clock = WallClock::new();
            let mut p = can_port::LoopbackPort::looped(clock.epoch())
                .map_err(|e| RigError::port("loopback", e))?;
            let r = plant.run(&mut clock, &mut p, periods, records, stop);
            (r, p.counters(), None)
        }
        PlantPort::Sim(bitrate) => {
            let (r, c, logged) = run_sim(&mut plant, *bitrate, periods, records, stop, out)?;
            (r, c, Some(logged))
        }
    };
    let wall_time_s = started.elapsed().as_secs_f64();
    drop(record_tx);
    let trace_rows = match writer {
        Some(w) => Some(
            w.join()
                .map_err(|_| RigError::Invalid("the trace writer thread panicked".into()))??,
        ),
        None => None,
    };
    let report = PlantRunReport {
        summary: plant.summary(Some(port_counters)),
        port,
        periods_requested: periods,
        stopped: stop.load(Ordering::Relaxed),
        result,
        wall_time_s,
        trace_rows,
        frames_logged: frames_logged.filter(|_| out.is_some()),
        rt,
    };
    if let Some(dir) = out {
        let text = serde_json::to_string_pretty(&report.summary_json()?)
            .map_err(|e| RigError::Invalid(format!("summary.json: {e}")))?
            + "\n";
        write_atomic(&dir.join("summary.json"), text.as_bytes())?;
    }
    Ok(report)
}

/// The plant on a simulated bus with a recorder node; with `out`, every frame goes to
/// frames.log (candump -L).
fn run_sim(
    plant: &mut PlantLoop,
    bitrate: u32,
    periods: u64,
    records: Option<&crossbeam_channel::Sender<Record>>,
    stop: &AtomicBool,
    out: Option<&Path>,
) -> Result<(std::result::Result<u64, LoopError>, PortCounters, u64)> {
    let config = SimConfig::classic(bitrate)
        .map_err(|e| RigError::Invalid(format!("the DBC's Baudrate: {e}")))?;
    let bus = SimBus::new(config);
    let mut port = bus.add_node("plant");
    let mut recorder = bus.add_node_with(
        "recorder",
        NodeOptions {
            rx_queue_len: Some(1 << 16),
            ..NodeOptions::default()
        },
    );
    let mut clock = SimClock::new(bus);
    let log_path = out.map(|dir| dir.join("frames.log"));
    let mut log = match &log_path {
        Some(path) => Some(BufWriter::new(
            File::create(path).map_err(|e| RigError::write(path, e))?,
        )),
        None => None,
    };
    let mut logged = 0u64;
    let mut done = 0u64;
    let mut drain = |recorder: &mut can_port::SimPort| -> Result<()> {
        while let Some(rx) = recorder
            .try_recv()
            .map_err(|e| RigError::port("recorder", e))?
        {
            if let (Some(frame), Some(log), Some(path)) = (rx.frame(), log.as_mut(), &log_path) {
                writeln!(
                    log,
                    "{}",
                    can_port::candump::format_line(rx.timestamp(), "sim0", frame)
                )
                .map_err(|e| RigError::write(path, e))?;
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
        match plant.run(&mut clock, &mut port, chunk, records, stop) {
            Ok(n) => done += n,
            Err(e) => break Err(e),
        }
        drain(&mut recorder)?;
    };
    // Let the last frames finish on the wire.
    let end = clock.now() + Duration::from_millis(10);
    clock.sleep_until(end);
    drain(&mut recorder)?;
    if let (Some(mut log), Some(path)) = (log, &log_path) {
        log.flush().map_err(|e| RigError::write(path, e))?;
    }
    Ok((result, port.counters(), logged))
}
