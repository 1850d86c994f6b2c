//! The fault gateway on its own between two SocketCAN branches in wall time (`bench
//! gateway`): the one gateway loop of fault-scripts ([`Gateway::run`]) on two sockets,
//! every fault action to a JSONL log written by a thread of its own, and the report of
//! what it did.
//!
//! # Waking up
//!
//! By default ([`Wake::Event`]) the gateway blocks in `ppoll(2)` on both sockets
//! ([`PollClock`]) and wakes when a frame arrives or when the engine's next delayed or
//! injected frame is due, so the latency is the kernel's wake-up time, not a polling
//! period. [`Wake::Period`] polls every period instead; [`Wake::Spin`] never sleeps
//! (lowest latency, one CPU busy).

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use can_port::clock::realtime_now;
use can_port::stats::Histogram;
use can_port::{
    CanPort, Clock, PollClock, PortCounters, SocketCanConfig, SocketCanPort, WallClock,
};
use fault_scripts::log::{ChannelSink, FaultLog};
use fault_scripts::script::EXTENDED_KEY_FLAG;
use fault_scripts::{
    Counters, Direction, Engine, Gateway, GatewayConfig, GatewayError, GatewayStats, IdMatch,
    Route, RoutingTable, RunEnd, RunOptions, Script,
};
use serde_json::{Value, json};

use crate::error::{Result, RigError};
use crate::rt::{self, RtReport, RtRequest};

/// Fault records the channel to the log writer holds; beyond it records are dropped
/// (and counted) rather than blocking the frame path.
pub const LOG_CHANNEL_CAPACITY: usize = 1 << 16;

/// Longest blocking wait, so a stop request is noticed promptly even on a silent bus.
pub const MAX_BLOCK: Duration = Duration::from_millis(20);

/// How the gateway waits between steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// Block on the sockets until a frame arrives or the engine has one due.
    Event,
    /// Poll the sockets every period.
    Period(Duration),
    /// Never sleep.
    Spin,
}

/// An id (hex with 0x, decimal, or a message name of `dbc`), optionally `/MASK`.
pub fn parse_id(text: &str, dbc: &dbc::Dbc) -> Result<IdMatch> {
    let bad = |m: String| RigError::Invalid(m);
    let text = text.trim();
    let (id_text, mask_text) = match text.split_once('/') {
        Some((a, b)) => (a.trim(), Some(b.trim())),
        None => (text, None),
    };
    let number = |s: &str| -> Option<u32> {
        match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
            Some(hex) => u32::from_str_radix(hex, 16).ok(),
            None => s.parse().ok(),
        }
    };
    let key = match number(id_text) {
        Some(id) if id <= 0x7FF => id,
        Some(id) if id <= 0x1FFF_FFFF => id | EXTENDED_KEY_FLAG,
        Some(_) => return Err(bad(format!("{id_text}: ids go up to 0x1FFFFFFF"))),
        None => match dbc.message_by_name(id_text) {
            Some(m) => m.id.raw(),
            None => {
                return Err(bad(format!(
                    "{id_text}: neither a number nor a message of the DBC"
                )));
            }
        },
    };
    let flag = key & EXTENDED_KEY_FLAG;
    match mask_text {
        None => Ok(IdMatch::exact(key)),
        Some(m) => {
            let mask = number(m).ok_or_else(|| bad(format!("{m}: not a number (mask)")))?;
            let mask = (mask & 0x1FFF_FFFF) | EXTENDED_KEY_FLAG;
            Ok(IdMatch {
                value: (key & mask) | flag,
                mask,
            })
        }
    }
}

/// Routing specs `B1->B2=SPEC` / `B2->B1=SPEC` (SPEC `all`, `none`, `only:IDS`,
/// `except:IDS`, ids as for [`parse_id`]) into a routing table.
pub fn parse_routes(specs: &[String], dbc: &dbc::Dbc) -> Result<RoutingTable> {
    let bad = |m: String| RigError::Invalid(m);
    let mut table = RoutingTable::default();
    for spec in specs {
        let (dir, what) = spec.split_once('=').ok_or_else(|| {
            bad(format!(
                "--route {spec}: expected DIR=SPEC (e.g. B2->B1=none)"
            ))
        })?;
        let direction = match dir.trim().to_ascii_uppercase().as_str() {
            "B1->B2" | "B1-B2" => Direction::B1ToB2,
            "B2->B1" | "B2-B1" => Direction::B2ToB1,
            other => {
                return Err(bad(format!(
                    "--route {spec}: direction {other} is neither B1->B2 nor B2->B1"
                )));
            }
        };
        let ids = |list: &str| -> Result<Vec<IdMatch>> {
            list.split(',')
                .filter(|s| !s.trim().is_empty())
                .map(|s| parse_id(s, dbc).map_err(|e| bad(format!("--route {spec}: {e}"))))
                .collect()
        };
        let what = what.trim();
        let route = match what {
            "all" => Route::All,
            "none" => Route::Nothing,
            _ => match what.split_once(':') {
                Some(("only", list)) => Route::Only(ids(list)?),
                Some(("except", list)) => Route::AllExcept(ids(list)?),
                _ => {
                    return Err(bad(format!(
                        "--route {spec}: SPEC is all, none, only:IDS or except:IDS"
                    )));
                }
            },
        };
        match direction {
            Direction::B1ToB2 => table.b1_to_b2 = route,
            Direction::B2ToB1 => table.b2_to_b1 = route,
        }
    }
    Ok(table)
}

/// What `bench gateway` runs.
pub struct GatewayJob {
    /// Branch B1's interface.
    pub b1: String,
    /// Branch B2's interface.
    pub b2: String,
    /// The fault script.
    pub script: Script,
    /// The seed of its random faults.
    pub seed: u64,
    /// The routing table.
    pub routes: RoutingTable,
    /// Script time starts at the first frame matching this (`None`: at once).
    pub start_on: Option<IdMatch>,
    /// Stop this long after script time zero (`None`: until stopped).
    pub until: Option<Duration>,
    /// How to wait between steps.
    pub wake: Wake,
    /// The JSONL fault log.
    pub log: Option<PathBuf>,
    /// Real-time setup of the gateway thread.
    pub rt: RtRequest,
}

/// What a gateway run did.
pub struct GatewayReport {
    /// How it ended: elapsed, stopped, or the port failure.
    pub end: std::result::Result<RunEnd, GatewayError>,
    /// Port time of script time zero (`None`: the trigger never came).
    pub started_at: Option<Duration>,
    /// The gateway's statistics.
    pub stats: GatewayStats,
    /// The engine's counts per direction (B1->B2, B2->B1).
    pub counters: [Counters; 2],
    /// Frames still in the engine's delay queue.
    pub still_queued: usize,
    /// Frames waiting for transmit room (B1, B2).
    pub backlog: [usize; 2],
    /// The ports' counters (B1, B2).
    pub port_counters: [PortCounters; 2],
    /// Records handed to the log writer, and those it had no room for.
    pub log_sent: u64,
    /// Records dropped (writer behind, or no log).
    pub log_dropped: u64,
    /// Lines written (with a log).
    pub log_written: Option<u64>,
    /// Wall time of the run.
    pub elapsed: Duration,
    /// CLOCK_REALTIME at the clock's epoch.
    pub start_realtime: Duration,
    /// Branch names.
    pub b1: String,
    /// Branch names.
    pub b2: String,
    /// Mean cost of one clock reading, measured at the start.
    pub clock_read: Duration,
    /// The kernel's clocksource.
    pub clocksource: String,
    /// The gateway thread's real-time setup.
    pub rt: RtReport,
}

/// Mean cost of one clock reading and the kernel's clocksource: a slow clocksource
/// (no TSC, e.g. HPET in a VM) makes every timestamp cost a system call and a device
/// read, and the gateway reads the clock several times per frame.
pub fn clock_cost() -> (Duration, String) {
    const READS: u32 = 200;
    let clock = WallClock::new();
    let t0 = clock.now();
    let mut last = t0;
    for _ in 0..READS {
        last = std::hint::black_box(clock.now());
    }
    let source =
        std::fs::read_to_string("/sys/devices/system/clocksource/clocksource0/current_clocksource")
            .map(|s| s.trim().to_string())
            .unwrap_or_else(|_| "unknown".to_string());
    ((last - t0) / READS, source)
}

/// Opens both branches and the log, then runs the gateway until `job.until`, `stop`
/// or a port failure. `started(job, clock read cost, clocksource)` is called once the
/// ports are open and the gateway is about to run (the command says so then).
pub fn run_gateway(
    job: GatewayJob,
    stop: &AtomicBool,
    started: &mut dyn FnMut(&GatewayJob, Duration, &str),
) -> Result<GatewayReport> {
    if job.b1 == job.b2 {
        return Err(RigError::Invalid(format!(
            "--b1 and --b2 are both {}: a gateway needs two interfaces",
            job.b1
        )));
    }
    // Both ports share the clock's epoch, so receive timestamps and `now` are on one axis.
    let wall = WallClock::new();
    let start_realtime = realtime_now().saturating_sub(wall.now());
    let port_config = SocketCanConfig {
        // Room for a few hundred ms of a full bus while the writer or the host stalls.
        recv_buffer: Some(1 << 22),
        ..SocketCanConfig::default()
    };
    let b1 = SocketCanPort::open(&job.b1, &port_config, wall.epoch())
        .map_err(|e| RigError::port("B1", e))?;
    let b2 = SocketCanPort::open(&job.b2, &port_config, wall.epoch())
        .map_err(|e| RigError::port("B2", e))?;
    let names: Vec<String> = job.script.faults.iter().map(|f| f.name.clone()).collect();
    let (log, mut sink) = match &job.log {
        Some(path) => {
            let (log, sink) = FaultLog::create(path, names, LOG_CHANNEL_CAPACITY)
                .map_err(|e| RigError::write(path, e))?;
            (Some(log), sink)
        }
        None => (None, ChannelSink::counting()),
    };
    let rt = rt::setup(job.rt);
    WallClock::set_fine_timer_slack();
    let (clock_read, clocksource) = clock_cost();
    let config = GatewayConfig {
        routes: job.routes.clone(),
        ..GatewayConfig::default()
    };
    let (max_sleep, poll) = match job.wake {
        Wake::Event => (MAX_BLOCK, true),
        Wake::Period(p) => (p, false),
        Wake::Spin => (Duration::ZERO, false),
    };
    let options = RunOptions {
        until: job.until,
        max_sleep,
        ..RunOptions::default()
    };
    let mut event_clock = poll.then(|| PollClock::new(wall.epoch(), &[&b1, &b2]));
    let mut gateway = Gateway::new(b1, b2, Engine::with_seed(&job.script, job.seed), config);
    if let Some(trigger) = job.start_on {
        gateway = gateway.starting_on(trigger);
    }
    started(&job, clock_read, &clocksource);
    let t0 = Instant::now();
    let end = match event_clock.as_mut() {
        Some(clock) => gateway.run(clock, &options, stop, &mut sink),
        None => gateway.run(
            &mut WallClock::with_epoch(wall.epoch()),
            &options,
            stop,
            &mut sink,
        ),
    };
    let elapsed = t0.elapsed();
    sink.close();
    let log_written = match log {
        Some(log) => {
            let path = log.path().to_path_buf();
            Some(log.finish().map_err(|e| RigError::write(&path, e))?)
        }
        None => None,
    };
    let (p1, p2) = gateway.ports();
    Ok(GatewayReport {
        end,
        started_at: gateway.script_zero(),
        stats: gateway.stats().clone(),
        counters: gateway.engine().counters_by_direction(),
        still_queued: gateway.engine().queued(),
        backlog: gateway.backlog(),
        port_counters: [p1.counters(), p2.counters()],
        log_sent: sink.sent(),
        log_dropped: if job.log.is_some() { sink.dropped() } else { 0 },
        log_written,
        elapsed,
        start_realtime,
        b1: job.b1,
        b2: job.b2,
        clock_read,
        clocksource,
        rt,
    })
}

fn us(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}

fn ns_us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

impl GatewayReport {
    /// Frames forwarded in a direction (by the engine, or untouched before the start).
    pub fn forwarded(&self, d: Direction) -> u64 {
        self.counters[d.index()].forwarded + self.stats.before_start[d.index()]
    }

    /// Frames received in a direction (on its source branch).
    pub fn received(&self, d: Direction) -> u64 {
        self.stats.received[d.index()]
    }

    /// How the run ended, in words.
    pub fn end_text(&self) -> String {
        match &self.end {
            Ok(RunEnd::Elapsed) => "duration elapsed".into(),
            Ok(RunEnd::Stopped) => "Ctrl-C".into(),
            Err(e) => format!("an error: {e}"),
        }
    }

    /// What the terminal shows.
    pub fn text(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "gateway B1 {} <-> B2 {}: {:.3} s wall, ended by {}",
            self.b1,
            self.b2,
            self.elapsed.as_secs_f64(),
            self.end_text()
        );
        let _ = writeln!(
            s,
            "clock: one reading costs {:.2} us (clocksource {})",
            us(self.clock_read),
            self.clocksource
        );
        match self.started_at {
            Some(at) => {
                let real = self.start_realtime + at;
                let _ = writeln!(
                    s,
                    "script time zero: {:.6} s after the gateway started (CLOCK_REALTIME {}.{:06})",
                    at.as_secs_f64(),
                    real.as_secs(),
                    real.subsec_micros()
                );
            }
            None => {
                let _ = writeln!(s, "script time zero: never (the start frame did not come)");
            }
        }
        let _ = writeln!(
            s,
            "direction  received  forwarded  dropped  modified  delayed  duplicated  injected"
        );
        for d in Direction::ALL {
            let c = &self.counters[d.index()];
            let _ = writeln!(
                s,
                "{:<9}  {:>8}  {:>9}  {:>7}  {:>8}  {:>7}  {:>10}  {:>8}",
                d.name(),
                self.received(d),
                self.forwarded(d),
                c.dropped,
                c.modified,
                c.delayed,
                c.duplicated,
                c.injected
            );
        }
        let c = self.counters[0].plus(&self.counters[1]);
        let _ = writeln!(
            s,
            "engine: forwarded {}, dropped {}, modified {}, delayed {}, duplicated {}, injected {}, delay-queue overflow {}, still queued at the end {}",
            c.forwarded,
            c.dropped,
            c.modified,
            c.delayed,
            c.duplicated,
            c.injected,
            c.queue_overflow,
            self.still_queued
        );
        let st = &self.stats;
        let _ = writeln!(
            s,
            "gateway: not routed {}, echoes suppressed {}, send queue full {}, backlog dropped {}, send refused {}, backlog at the end B1 {} B2 {}, bus events B1 {} B2 {}, kernel receive drops B1 {} B2 {}",
            st.not_routed,
            st.echoes_suppressed,
            st.send_queue_full,
            st.backlog_dropped,
            st.send_refused,
            self.backlog[0],
            self.backlog[1],
            st.bus_events[0],
            st.bus_events[1],
            self.port_counters[0].rx_dropped,
            self.port_counters[1].rx_dropped
        );
        let _ = writeln!(
            s,
            "fault log: {} records{}, {} dropped (writer behind)",
            self.log_sent + self.log_dropped,
            match self.log_written {
                Some(n) => format!(", {n} written"),
                None => " (no --log)".to_string(),
            },
            self.log_dropped
        );
        for (what, h) in [
            ("forwarding latency (receive -> send)", &st.forwarding),
            ("lateness of delayed and injected frames", &st.lateness),
        ] {
            let _ = writeln!(
                s,
                "{what}: {} frames, p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us, mean {:.1} us",
                h.count(),
                ns_us(h.quantile(0.5)),
                ns_us(h.quantile(0.99)),
                ns_us(h.quantile(0.999)),
                ns_us(h.max()),
                h.mean() / 1e3
            );
        }
        s
    }

    /// The end-of-run summary as JSON (`bench gateway --summary`).
    pub fn json(&self) -> Value {
        let latency = |h: &Histogram| {
            json!({
                "count": h.count(),
                "p50_us": ns_us(h.quantile(0.5)),
                "p99_us": ns_us(h.quantile(0.99)),
                "p999_us": ns_us(h.quantile(0.999)),
                "max_us": ns_us(h.max()),
                "mean_us": h.mean() / 1e3,
                "buckets_ns": h.buckets(),
            })
        };
        let direction = |d: Direction| {
            let c = &self.counters[d.index()];
            json!({
                "received": self.received(d),
                "forwarded": self.forwarded(d),
                "forwarded_before_start": self.stats.before_start[d.index()],
                "dropped": c.dropped,
                "modified": c.modified,
                "delayed": c.delayed,
                "duplicated": c.duplicated,
                "injected": c.injected,
            })
        };
        let c = self.counters[0].plus(&self.counters[1]);
        let st = &self.stats;
        json!({
            "b1": self.b1,
            "b2": self.b2,
            "clock_read_us": us(self.clock_read),
            "clocksource": self.clocksource,
            "ended_by": self.end_text(),
            "wall_time_s": self.elapsed.as_secs_f64(),
            "script_zero_after_start_s": self.started_at.map(|d| d.as_secs_f64()),
            "script_zero_realtime_s": self.started_at.map(|d| (self.start_realtime + d).as_secs_f64()),
            "B1->B2": direction(Direction::B1ToB2),
            "B2->B1": direction(Direction::B2ToB1),
            "engine": {
                "received": c.received,
                "forwarded": c.forwarded,
                "dropped": c.dropped,
                "modified": c.modified,
                "delayed": c.delayed,
                "duplicated": c.duplicated,
                "injected": c.injected,
                "queue_overflow": c.queue_overflow,
                "still_queued": self.still_queued,
            },
            "gateway": {
                "received": st.received,
                "sent": st.sent,
                "not_routed": st.not_routed,
                "echoes_suppressed": st.echoes_suppressed,
                "send_queue_full": st.send_queue_full,
                "backlog_dropped": st.backlog_dropped,
                "send_refused": st.send_refused,
                "backlog_at_end": self.backlog,
                "bus_events": st.bus_events,
                "kernel_rx_dropped": [self.port_counters[0].rx_dropped, self.port_counters[1].rx_dropped],
            },
            "log": {
                "records": self.log_sent + self.log_dropped,
                "written": self.log_written,
                "dropped": self.log_dropped,
            },
            "forwarding_latency": latency(&st.forwarding),
            "lateness": latency(&st.lateness),
            "realtime": self.rt,
        })
    }

    /// Writes [`json`](Self::json) to `path` atomically.
    pub fn write_summary(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(&self.json())
            .map_err(|e| RigError::Invalid(format!("the summary: {e}")))?
            + "\n";
        crate::files::write_atomic(path, text.as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_routes_and_their_errors() {
        let dbc = crate::inputs::rig_dbc();
        assert_eq!(parse_id("0x0C2", &dbc).unwrap(), IdMatch::exact(0xC2));
        assert_eq!(parse_id("SAS_Data", &dbc).unwrap(), IdMatch::exact(0xC2));
        assert_eq!(parse_id("304", &dbc).unwrap(), IdMatch::exact(0x130));
        let ext = parse_id("0x18DAF110", &dbc).unwrap();
        assert!(ext.matches(0x18DA_F110 | EXTENDED_KEY_FLAG));
        assert!(!ext.matches(0x110));
        let masked = parse_id("0x100/0x700", &dbc).unwrap();
        assert!(masked.matches(0x1A0) && masked.matches(0x130) && !masked.matches(0x0C2));
        assert!(parse_id("Nope", &dbc).is_err());
        let t = parse_routes(
            &["B2->B1=only:YRS_Data,0x0C2".into(), "B1->B2=none".into()],
            &dbc,
        )
        .unwrap();
        assert!(t.b2_to_b1.passes(0x130) && !t.b2_to_b1.passes(0x1A0));
        assert!(!t.b1_to_b2.passes(0x220));
        let t = parse_routes(&["b1->b2=except:0x220".into()], &dbc).unwrap();
        assert!(!t.b1_to_b2.passes(0x220) && t.b1_to_b2.passes(0x221));
        assert!(t.b2_to_b1.passes(0x1));
        for bad in ["B3->B1=all", "B1->B2", "B1->B2=some", "B1->B2=only:Nope"] {
            assert!(parse_routes(&[bad.into()], &dbc).is_err(), "{bad}");
        }
    }
}
