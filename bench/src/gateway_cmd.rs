//! `bench gateway`: the fault gateway between two CAN branches on SocketCAN, in wall time.
//!
//! B1 and B2 are two interfaces; every frame received on one is forwarded to the other
//! through the fault engine (`fault_scripts::Gateway`), which applies the script at the
//! frame's kernel receive timestamp. Every fault action goes to a JSONL log written by a
//! separate thread (the frame path only does a `try_send` into a bounded channel); at the
//! end the command prints per-direction counters and the forwarding-latency percentiles.
//!
//! # When script time starts
//!
//! Script time zero is the moment the gateway starts (`--start-now`, the default), or,
//! with `--start-on ID`, the receive timestamp of the first frame with that id on either
//! branch. Until then the gateway forwards everything untouched (no fault applies); the
//! trigger frame itself is the first frame the script sees, at time zero. `--duration`
//! counts from script time zero.
//!
//! # Waking up
//!
//! By default the gateway blocks in `ppoll(2)` on both sockets and wakes when a frame
//! arrives or when the engine's next delayed or injected frame is due, so the latency
//! is the kernel's wake-up time, not a polling period. `--poll-us N` polls every N us
//! instead (as `Gateway::run` does); `--poll-us 0` spins (lowest latency, one CPU busy).

use std::cell::RefCell;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::os::fd::{AsRawFd, RawFd};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::rc::Rc;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use can_port::clock::realtime_now;
use can_port::{
    CanFrame, CanPort, Clock, PortCounters, PortError, Received, SendError, SocketCanConfig,
    SocketCanPort, WallClock,
};
use clap::{ArgGroup, Args};
use crossbeam_channel::{Receiver, Sender, TrySendError};
use fault_scripts::gateway::LATENCY_BUCKETS;
use fault_scripts::script::frame_key;
use fault_scripts::{
    Branch, Change, Counters, Direction, Engine, FaultEvent, FaultRecord, FaultSink, Gateway,
    GatewayConfig, GatewayError, GatewayStats, IdMatch, LatencyStats, Route, RoutingTable, Script,
};

use crate::output::{self, out};
use crate::rt;

/// Fault records the channel to the log writer holds; beyond it records are dropped
/// (and counted) rather than blocking the frame path.
const LOG_CHANNEL_CAPACITY: usize = 1 << 16;

/// Longest blocking wait, so Ctrl-C is noticed promptly even on a silent bus.
const MAX_BLOCK: Duration = Duration::from_millis(20);

/// `bench gateway` options.
#[derive(Args, Debug)]
#[command(group(ArgGroup::new("start").args(["start_on", "start_now"])))]
pub struct GatewayArgs {
    /// Branch B1 interface (e.g. vcan0: the VDC's side).
    #[arg(long, value_name = "IFACE")]
    b1: String,
    /// Branch B2 interface (e.g. vcan1: the sensors' side).
    #[arg(long, value_name = "IFACE")]
    b2: String,
    /// Network DBC the script's names refer to (default: the embedded deploy/rig/bench.dbc).
    #[arg(long, value_name = "FILE")]
    dbc: Option<PathBuf>,
    /// Fault script (TOML, see the fault-scripts crate docs).
    #[arg(long, value_name = "FILE")]
    script: PathBuf,
    /// Seed of the random faults (default: the script's `seed`).
    #[arg(long, value_name = "N")]
    seed: Option<u64>,
    /// Write one JSON line per fault action here.
    #[arg(long, value_name = "FILE.jsonl")]
    log: Option<PathBuf>,
    /// Write the end-of-run counters as JSON here.
    #[arg(long, value_name = "FILE.json")]
    summary: Option<PathBuf>,
    /// Stop this many seconds after script time zero (default: run until Ctrl-C).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Start script time at the first frame with this id (hex 0x0C2, decimal, or a DBC
    /// message name) on either branch; forward untouched until then.
    #[arg(long, value_name = "FRAME-ID")]
    start_on: Option<String>,
    /// Start script time when the gateway starts (the default).
    #[arg(long)]
    start_now: bool,
    /// Poll the sockets every N us instead of blocking until a frame arrives; 0 spins.
    #[arg(long, value_name = "N")]
    poll_us: Option<u64>,
    /// Routing: `B1->B2=SPEC` or `B2->B1=SPEC`, SPEC one of `all`, `none`,
    /// `only:ID,ID..`, `except:ID,ID..` (ids as for --start-on, `ID/MASK` for a mask).
    /// Default: every frame both ways.
    #[arg(long, value_name = "DIR=SPEC")]
    route: Vec<String>,
    /// Run the gateway thread SCHED_FIFO at this priority (1..=99).
    #[arg(long, value_name = "N")]
    rt_priority: Option<i32>,
    /// Pin the gateway thread to this CPU.
    #[arg(long, value_name = "K")]
    cpu: Option<usize>,
}

/// Runs `bench gateway`.
pub fn run(args: GatewayArgs) -> Result<ExitCode> {
    output::finish(run_gateway(args))
}

fn run_gateway(args: GatewayArgs) -> Result<ExitCode> {
    let (dbc, _) = crate::inputs::load_dbc(args.dbc.as_deref())?;
    let script_text = std::fs::read_to_string(&args.script)
        .with_context(|| format!("cannot read {}", args.script.display()))?;
    let script = fault_scripts::parse(&script_text, Some(&dbc))
        .map_err(|e| e.in_file(args.script.display().to_string()))?;
    let seed = args.seed.unwrap_or(script.seed);
    let until = match args.duration {
        None => None,
        Some(s) if s.is_finite() && s > 0.0 => Some(Duration::from_secs_f64(s)),
        Some(s) => bail!("--duration must be a positive number of seconds, got {s}"),
    };
    let routes = parse_routes(&args.route, &dbc)?;
    let start = match &args.start_on {
        Some(text) => StartState::Waiting(parse_id(text, &dbc).context("--start-on")?),
        None => StartState::now(),
    };
    if args.b1 == args.b2 {
        bail!(
            "--b1 and --b2 are both {}: a gateway needs two interfaces",
            args.b1
        );
    }
    let wake = match args.poll_us {
        None => WakeMode::Event,
        Some(0) => WakeMode::Busy,
        Some(us) => WakeMode::Period(Duration::from_micros(us)),
    };

    // Both ports share the clock's epoch, so receive timestamps and `now` are on one axis.
    let wall = WallClock::new();
    let start_realtime = realtime_now().saturating_sub(wall.now());
    let port_config = SocketCanConfig {
        // Room for a few hundred ms of a full bus while the writer or the host stalls.
        recv_buffer: Some(1 << 22),
        ..SocketCanConfig::default()
    };
    // The port error names the interface and the OS reason already.
    let b1 = SocketCanPort::open(&args.b1, &port_config, wall.epoch())
        .map_err(|e| anyhow!("B1: {e}"))?;
    let b2 = SocketCanPort::open(&args.b2, &port_config, wall.epoch())
        .map_err(|e| anyhow!("B2: {e}"))?;
    // Only ever passed to ppoll(2) (readiness, no reads), so the ports keep sole use of
    // their sockets; `drive` owns the ports for as long as the clock waits on these.
    let fds = [b1.as_raw_fd(), b2.as_raw_fd()];

    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        if let Err(e) = ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed)) {
            eprintln!("warning: cannot catch Ctrl-C ({e}); it will end the run without a summary");
        }
    }
    let names: Vec<String> = script.faults.iter().map(|f| f.name.clone()).collect();
    let (log_tx, writer) = match &args.log {
        Some(path) => {
            let (tx, rx) = crossbeam_channel::bounded(LOG_CHANNEL_CAPACITY);
            (Some(tx), Some(spawn_log_writer(path, names, rx)?))
        }
        None => (None, None),
    };
    let rt_report = rt::setup(rt::RtRequest {
        priority: args.rt_priority,
        cpu: args.cpu,
    });
    set_fine_timer_slack();

    let (clock_read, clocksource) = clock_cost();
    if clock_read > Duration::from_micros(1) {
        eprintln!(
            "warning: one clock reading costs {:.1} us (clocksource {clocksource}); \
             the gateway reads the clock several times per frame",
            us(clock_read)
        );
    }
    eprintln!(
        "gateway: B1 {} <-> B2 {}, script {} ({} faults, seed {seed}), {}",
        args.b1,
        args.b2,
        args.script.display(),
        script.faults.len(),
        match &args.start_on {
            Some(id) => format!("script time starts at the first frame {id}"),
            None => "script time starts now".to_string(),
        }
    );
    let config = GatewayConfig {
        routes,
        ..GatewayConfig::default()
    };
    let mut sink = LogSink::new(log_tx);
    let started = Instant::now();
    let opts = DriveOptions {
        until,
        max_sleep: match wake {
            WakeMode::Event => MAX_BLOCK,
            WakeMode::Period(p) => p,
            WakeMode::Busy => Duration::ZERO,
        },
        stop: &stop,
        readiness: match wake {
            WakeMode::Event => Some(Rc::new(Readiness::new())),
            _ => None,
        },
    };
    let outcome = match wake {
        WakeMode::Event => {
            let mut clock = EventClock {
                wall,
                fds,
                last_now: std::cell::Cell::new(Duration::ZERO),
                readiness: opts.readiness.clone().expect("set with the descriptors"),
            };
            drive(
                b1, b2, start, &script, seed, config, &mut clock, &opts, &mut sink,
            )
        }
        WakeMode::Busy => {
            let mut clock = BusyClock { wall };
            drive(
                b1, b2, start, &script, seed, config, &mut clock, &opts, &mut sink,
            )
        }
        WakeMode::Period(_) => {
            let mut clock = wall;
            drive(
                b1, b2, start, &script, seed, config, &mut clock, &opts, &mut sink,
            )
        }
    };
    let elapsed = started.elapsed();

    let (log_sent, log_dropped, per_direction) = sink.finish();
    let log_written = match writer {
        Some(w) => Some(
            w.join()
                .map_err(|_| anyhow!("the fault log writer thread panicked"))??,
        ),
        None => None,
    };
    let summary = Summary {
        outcome: &outcome,
        per_direction,
        log_sent,
        log_dropped,
        log_written,
        elapsed,
        start_realtime,
        b1: &args.b1,
        b2: &args.b2,
        clock_read,
        clocksource: &clocksource,
    };
    out!("{}", summary.text());
    if let Some(path) = &args.summary {
        let mut value = summary.json();
        if let Some(obj) = value.as_object_mut() {
            obj.insert("realtime".into(), serde_json::to_value(&rt_report)?);
        }
        std::fs::write(path, serde_json::to_string_pretty(&value)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    match &outcome.end {
        End::Failed(e) => {
            eprintln!("error: {e}; gateway stopped");
            Ok(ExitCode::from(1))
        }
        End::Interrupted => {
            eprintln!("stopped by Ctrl-C");
            Ok(ExitCode::SUCCESS)
        }
        End::Elapsed => Ok(ExitCode::SUCCESS),
    }
}

#[derive(Debug, Clone, Copy)]
enum WakeMode {
    Event,
    Period(Duration),
    Busy,
}

/// An id (hex with 0x, decimal, or a DBC message name), optionally `/MASK`.
fn parse_id(text: &str, dbc: &dbc::Dbc) -> Result<IdMatch> {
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
        Some(id) if id <= 0x1FFF_FFFF => id | fault_scripts::script::EXTENDED_KEY_FLAG,
        Some(_) => bail!("{id_text}: ids go up to 0x1FFFFFFF"),
        None => match dbc.message_by_name(id_text) {
            Some(m) => m.id.raw(),
            None => bail!("{id_text}: neither a number nor a message of the DBC"),
        },
    };
    let flag = key & fault_scripts::script::EXTENDED_KEY_FLAG;
    match mask_text {
        None => Ok(IdMatch::exact(key)),
        Some(m) => {
            let mask = number(m).ok_or_else(|| anyhow!("{m}: not a number (mask)"))?;
            let mask = (mask & 0x1FFF_FFFF) | fault_scripts::script::EXTENDED_KEY_FLAG;
            Ok(IdMatch {
                value: (key & mask) | flag,
                mask,
            })
        }
    }
}

/// `--route` options into a routing table.
fn parse_routes(specs: &[String], dbc: &dbc::Dbc) -> Result<RoutingTable> {
    let mut table = RoutingTable::default();
    for spec in specs {
        let (dir, what) = spec
            .split_once('=')
            .ok_or_else(|| anyhow!("--route {spec}: expected DIR=SPEC (e.g. B2->B1=none)"))?;
        let direction = match dir.trim().to_ascii_uppercase().as_str() {
            "B1->B2" | "B1-B2" => Direction::B1ToB2,
            "B2->B1" | "B2-B1" => Direction::B2ToB1,
            other => bail!("--route {spec}: direction {other} is neither B1->B2 nor B2->B1"),
        };
        let ids = |list: &str| -> Result<Vec<IdMatch>> {
            list.split(',')
                .filter(|s| !s.trim().is_empty())
                .map(|s| parse_id(s, dbc).with_context(|| format!("--route {spec}")))
                .collect()
        };
        let what = what.trim();
        let route = match what {
            "all" => Route::All,
            "none" => Route::Nothing,
            _ => match what.split_once(':') {
                Some(("only", list)) => Route::Only(ids(list)?),
                Some(("except", list)) => Route::AllExcept(ids(list)?),
                _ => bail!("--route {spec}: SPEC is all, none, only:IDS or except:IDS"),
            },
        };
        match direction {
            Direction::B1ToB2 => table.b1_to_b2 = route,
            Direction::B2ToB1 => table.b2_to_b1 = route,
        }
    }
    Ok(table)
}

// ---------------------------------------------------------------------------------
// Start trigger: ports that hold the run until the trigger frame, then shift time.

/// Where script time zero is, shared by the two ports of a gateway.
#[derive(Debug)]
enum StartState {
    /// Forwarding untouched until a frame matching this arrives.
    Waiting(IdMatch),
    /// Script time zero is `at` (port time).
    Started {
        at: Duration,
        /// The trigger frame, handed to the script's gateway first.
        held: Option<(Branch, Received)>,
        /// Whether the script's gateway has taken over (until then the ports read
        /// nothing, so the pass-through gateway forwards nothing past the trigger).
        switched: bool,
    },
}

impl StartState {
    fn now() -> Self {
        StartState::Started {
            at: Duration::ZERO,
            held: None,
            switched: true,
        }
    }
}

fn shift(rx: Received, by: Duration) -> Received {
    match rx {
        Received::Frame { frame, timestamp } => Received::Frame {
            frame,
            timestamp: timestamp.saturating_sub(by),
        },
        Received::Event { event, timestamp } => Received::Event {
            event,
            timestamp: timestamp.saturating_sub(by),
        },
    }
}

/// A port whose receive timestamps are in script time once the run has started.
struct Gate<P> {
    inner: P,
    branch: Branch,
    start: Rc<RefCell<StartState>>,
    /// With a blocking wait: whether the last ppoll(2) said the socket may have frames.
    /// A port known empty is not read, saving the receive call that would only say
    /// "nothing" (each system call is costly where syscalls are slow, e.g. in a VM).
    readiness: Option<Rc<Readiness>>,
}

/// Which sockets the last wait reported readable (B1, B2); both until told otherwise.
#[derive(Debug)]
struct Readiness([std::cell::Cell<bool>; 2]);

impl Readiness {
    fn new() -> Self {
        Readiness([std::cell::Cell::new(true), std::cell::Cell::new(true)])
    }
}

impl<P: CanPort> Gate<P> {
    fn read(&mut self) -> Result<Option<Received>, PortError> {
        let slot = self.readiness.as_ref().map(|r| &r.0[self.branch_index()]);
        if slot.is_some_and(|s| !s.get()) {
            return Ok(None);
        }
        let rx = self.inner.try_recv()?;
        if rx.is_none()
            && let Some(s) = slot
        {
            s.set(false);
        }
        Ok(rx)
    }

    fn branch_index(&self) -> usize {
        match self.branch {
            Branch::B1 => 0,
            Branch::B2 => 1,
        }
    }
}

impl<P: CanPort> CanPort for Gate<P> {
    fn try_recv(&mut self) -> Result<Option<Received>, PortError> {
        let start = Rc::clone(&self.start);
        let mut state = start.borrow_mut();
        match &mut *state {
            StartState::Waiting(trigger) => {
                let rx = self.read()?;
                if let Some(Received::Frame { frame, timestamp }) = &rx
                    && trigger.matches(frame_key(frame))
                {
                    *state = StartState::Started {
                        at: *timestamp,
                        held: rx.map(|r| (self.branch, r)),
                        switched: false,
                    };
                    return Ok(None);
                }
                Ok(rx)
            }
            StartState::Started {
                switched: false, ..
            } => Ok(None),
            StartState::Started { at, held, .. } => {
                let at = *at;
                if held.as_ref().is_some_and(|(b, _)| *b == self.branch) {
                    return Ok(held.take().map(|(_, r)| shift(r, at)));
                }
                drop(state);
                Ok(self.read()?.map(|r| shift(r, at)))
            }
        }
    }

    fn try_send(&mut self, frame: &CanFrame) -> Result<(), SendError> {
        self.inner.try_send(frame)
    }

    fn name(&self) -> &str {
        self.inner.name()
    }

    fn counters(&self) -> PortCounters {
        self.inner.counters()
    }
}

// ---------------------------------------------------------------------------------
// Clocks for the wake-up modes.

/// Wall time; `sleep_until` blocks in ppoll(2) on the two sockets, so it returns as
/// soon as a frame arrives (or at the deadline).
///
/// The wait is measured from the last `now()` reading instead of a fresh one: where the
/// clocksource is slow (HPET in a VM: one read costs tens of us, several times the
/// rest of a step) a read per wait would be the largest cost of a forwarded frame. The
/// price is waking late by the run time of the step between the two, which the
/// lateness statistics show.
struct EventClock {
    wall: WallClock,
    fds: [RawFd; 2],
    last_now: std::cell::Cell<Duration>,
    /// Set from the poll result, read by the ports.
    readiness: Rc<Readiness>,
}

impl Clock for EventClock {
    fn now(&self) -> Duration {
        let now = self.wall.now();
        self.last_now.set(now);
        now
    }

    fn sleep_until(&mut self, deadline: Duration) {
        let now = self.last_now.get();
        if deadline <= now {
            return;
        }
        let ready = wait_readable(self.fds, deadline - now);
        for (slot, ready) in self.readiness.0.iter().zip(ready) {
            slot.set(ready);
        }
    }
}

/// Blocks in ppoll(2) until one of `fds` is readable or `wait` has passed; says which
/// may be read. POLLERR and POLLHUP count as readable so the port reports what went
/// wrong; on an error (EINTR) nothing is known, so both are. An early return only ends
/// the wait early: the caller steps and waits again.
fn wait_readable(fds: [RawFd; 2], wait: Duration) -> [bool; 2] {
    let timeout = libc::timespec {
        tv_sec: libc::time_t::try_from(wait.as_secs()).unwrap_or(libc::time_t::MAX),
        tv_nsec: wait.subsec_nanos().into(),
    };
    let mut polled = fds.map(|fd| libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    });
    // SAFETY: `polled` is a valid array of two pollfd, `timeout` a valid timespec, and
    // a null signal mask keeps the thread's.
    let rc = unsafe { libc::ppoll(polled.as_mut_ptr(), 2, &timeout, core::ptr::null()) };
    polled.map(|p| rc < 0 || p.revents != 0)
}

/// Mean cost of one clock reading and the kernel's clocksource: a slow clocksource
/// (no TSC, e.g. HPET in a VM) makes every timestamp cost a system call and a device
/// read, and the gateway reads the clock several times per frame.
fn clock_cost() -> (Duration, String) {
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

/// Wall time that never sleeps: the loop spins.
struct BusyClock {
    wall: WallClock,
}

impl Clock for BusyClock {
    fn now(&self) -> Duration {
        self.wall.now()
    }

    fn sleep_until(&mut self, _deadline: Duration) {
        std::hint::spin_loop();
    }
}

/// Timer slack of 1 ns for this thread: the default 50 us would be added to every wait.
fn set_fine_timer_slack() {
    // SAFETY: PR_SET_TIMERSLACK takes a plain integer.
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
    }
}

// ---------------------------------------------------------------------------------
// The run loop.

struct DriveOptions<'a> {
    /// Stop at this script time.
    until: Option<Duration>,
    /// Longest sleep between steps.
    max_sleep: Duration,
    stop: &'a AtomicBool,
    /// Set by a clock that waits on the sockets (ports not reported readable are not read).
    readiness: Option<Rc<Readiness>>,
}

/// How the run ended.
#[derive(Debug)]
enum End {
    Elapsed,
    Interrupted,
    Failed(GatewayError),
}

/// What a run did.
struct Outcome {
    end: End,
    /// Port time of script time zero (`None`: the trigger never came).
    started_at: Option<Duration>,
    stats: GatewayStats,
    counters: Counters,
    still_queued: usize,
    backlog: [usize; 2],
    port_counters: [PortCounters; 2],
}

/// Runs the gateway until `opts.until` (script time), Ctrl-C or a port failure.
#[allow(clippy::too_many_arguments)]
fn drive<P1: CanPort, P2: CanPort, C: Clock, S: FaultSink>(
    b1: P1,
    b2: P2,
    start: StartState,
    script: &Script,
    seed: u64,
    config: GatewayConfig,
    clock: &mut C,
    opts: &DriveOptions<'_>,
    sink: &mut S,
) -> Outcome {
    let waiting = matches!(start, StartState::Waiting(_));
    let start = Rc::new(RefCell::new(start));
    let gate1 = Gate {
        inner: b1,
        branch: Branch::B1,
        start: Rc::clone(&start),
        readiness: opts.readiness.clone(),
    };
    let gate2 = Gate {
        inner: b2,
        branch: Branch::B2,
        start: Rc::clone(&start),
        readiness: opts.readiness.clone(),
    };
    let engine = if waiting {
        Engine::new(&Script {
            version: script.version,
            seed: 0,
            faults: Vec::new(),
        })
    } else {
        Engine::with_seed(script, seed)
    };
    let mut gateway = Gateway::new(gate1, gate2, engine, config.clone());
    // Stats and counters of the pass-through phase before the trigger.
    let mut before_start: Option<(GatewayStats, Counters)> = None;
    let mut offset = if waiting { None } else { Some(Duration::ZERO) };
    let end = loop {
        if opts.stop.load(Ordering::Relaxed) {
            break End::Interrupted;
        }
        let port_now = clock.now();
        let now = port_now.saturating_sub(offset.unwrap_or(Duration::ZERO));
        if offset.is_some() && opts.until.is_some_and(|u| now >= u) {
            break End::Elapsed;
        }
        if let Err(e) = gateway.step(now, sink) {
            break End::Failed(e);
        }
        if offset.is_none() {
            let at = match &*start.borrow() {
                StartState::Started { at, .. } => Some(*at),
                StartState::Waiting(_) => None,
            };
            if let Some(at) = at {
                // Frames waiting for transmit room still go out before the switch.
                for _ in 0..100 {
                    if gateway.backlog() == [0, 0] {
                        break;
                    }
                    clock.sleep_until(clock.now() + Duration::from_micros(100));
                    if let Err(e) = gateway.step(clock.now(), sink) {
                        return finish(gateway, End::Failed(e), offset, before_start);
                    }
                }
                before_start = Some((*gateway.stats(), gateway.engine().counters()));
                let (p1, p2, _) = gateway.into_parts();
                if let StartState::Started { switched, .. } = &mut *start.borrow_mut() {
                    *switched = true;
                }
                gateway = Gateway::new(p1, p2, Engine::with_seed(script, seed), config.clone());
                offset = Some(at);
                continue;
            }
        }
        let mut wake = now.saturating_add(opts.max_sleep);
        if offset.is_some() {
            if let Some(deadline) = gateway.next_wakeup() {
                wake = wake.min(deadline);
            }
            if let Some(until) = opts.until {
                wake = wake.min(until);
            }
        }
        let wake = wake.saturating_add(offset.unwrap_or(Duration::ZERO));
        clock.sleep_until(wake);
    };
    finish(gateway, end, offset, before_start)
}

fn finish<P1: CanPort, P2: CanPort>(
    gateway: Gateway<Gate<P1>, Gate<P2>>,
    end: End,
    started_at: Option<Duration>,
    before_start: Option<(GatewayStats, Counters)>,
) -> Outcome {
    let (mut stats, mut counters) = (*gateway.stats(), gateway.engine().counters());
    if let Some((s, c)) = before_start {
        stats = merge_stats(&s, &stats);
        counters = merge_counters(&c, &counters);
    }
    let (p1, p2) = gateway.ports();
    Outcome {
        end,
        started_at,
        stats,
        counters,
        still_queued: gateway.engine().queued(),
        backlog: gateway.backlog(),
        port_counters: [p1.counters(), p2.counters()],
    }
}

fn merge_latency(a: &LatencyStats, b: &LatencyStats) -> LatencyStats {
    let mut histogram = [0; LATENCY_BUCKETS];
    for (k, slot) in histogram.iter_mut().enumerate() {
        *slot = a.histogram[k] + b.histogram[k];
    }
    LatencyStats {
        count: a.count + b.count,
        total: a.total.saturating_add(b.total),
        min: match (a.count, b.count) {
            (0, _) => b.min,
            (_, 0) => a.min,
            _ => a.min.min(b.min),
        },
        max: a.max.max(b.max),
        histogram,
    }
}

fn merge_stats(a: &GatewayStats, b: &GatewayStats) -> GatewayStats {
    let add2 = |x: [u64; 2], y: [u64; 2]| [x[0] + y[0], x[1] + y[1]];
    GatewayStats {
        received: add2(a.received, b.received),
        sent: add2(a.sent, b.sent),
        not_routed: a.not_routed + b.not_routed,
        echoes_suppressed: a.echoes_suppressed + b.echoes_suppressed,
        send_queue_full: a.send_queue_full + b.send_queue_full,
        backlog_dropped: a.backlog_dropped + b.backlog_dropped,
        send_refused: a.send_refused + b.send_refused,
        bus_events: add2(a.bus_events, b.bus_events),
        forwarding: merge_latency(&a.forwarding, &b.forwarding),
        lateness: merge_latency(&a.lateness, &b.lateness),
    }
}

fn merge_counters(a: &Counters, b: &Counters) -> Counters {
    Counters {
        received: a.received + b.received,
        forwarded: a.forwarded + b.forwarded,
        dropped: a.dropped + b.dropped,
        modified: a.modified + b.modified,
        delayed: a.delayed + b.delayed,
        duplicated: a.duplicated + b.duplicated,
        injected: a.injected + b.injected,
        queue_overflow: a.queue_overflow + b.queue_overflow,
    }
}

// ---------------------------------------------------------------------------------
// Fault records: per-direction counts on the frame path, JSONL in a writer thread.

/// Fault actions per direction, counted from the records.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
struct DirectionCounts {
    /// Frames removed (cut, drop, loss, full delay queue).
    dropped: u64,
    /// Frames changed by at least one fault and sent.
    modified: u64,
    /// Frames held back by a delay.
    delayed: u64,
    /// Extra copies made.
    duplicated: u64,
    /// Frames the engine sent of its own.
    injected: u64,
    /// Fault records.
    records: u64,
}

/// The frame a run of modifying records is working on.
#[derive(Debug, Clone, Copy)]
struct Modifying {
    time: Duration,
    direction: Direction,
    after: CanFrame,
}

/// The gateway's sink: counts per direction, hands each record to the log writer
/// without blocking (a full channel drops the record and counts it).
struct LogSink {
    tx: Option<Sender<FaultEvent>>,
    sent: u64,
    dropped: u64,
    counts: [DirectionCounts; 2],
    modifying: Option<Modifying>,
}

fn dir_index(d: Direction) -> usize {
    match d {
        Direction::B1ToB2 => 0,
        Direction::B2ToB1 => 1,
    }
}

impl LogSink {
    fn new(tx: Option<Sender<FaultEvent>>) -> Self {
        LogSink {
            tx,
            sent: 0,
            dropped: 0,
            counts: [DirectionCounts::default(); 2],
            modifying: None,
        }
    }

    /// Closes the channel (the writer then drains and flushes); returns records sent,
    /// records dropped and the per-direction counts.
    fn finish(self) -> (u64, u64, [DirectionCounts; 2]) {
        (self.sent, self.dropped, self.counts)
    }

    /// Whether `r` continues the frame the previous modifying records changed.
    fn same_frame(&self, r: &FaultRecord<'_>) -> bool {
        self.modifying
            .is_some_and(|m| m.time == r.time && m.direction == r.direction && m.after == r.before)
    }
}

impl FaultSink for LogSink {
    fn record(&mut self, r: &FaultRecord<'_>) {
        let counts = &mut self.counts[dir_index(r.direction)];
        counts.records += 1;
        match r.change {
            Change::Dropped | Change::QueueFull => {
                counts.dropped += 1;
                // The engine does not count a frame as modified when a later fault drops it.
                if self.same_frame(r) {
                    self.counts[dir_index(r.direction)].modified -= 1;
                }
                self.modifying = None;
            }
            Change::Delayed { .. } => counts.delayed += 1,
            Change::Duplicated { copies } => counts.duplicated += u64::from(copies),
            Change::Injected => counts.injected += 1,
            _ => {
                let continues = self.same_frame(r);
                if !continues {
                    self.counts[dir_index(r.direction)].modified += 1;
                }
                self.modifying = r.after.map(|after| Modifying {
                    time: r.time,
                    direction: r.direction,
                    after,
                });
            }
        }
        if let Some(tx) = &self.tx {
            match tx.try_send(r.event()) {
                Ok(()) => self.sent += 1,
                Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                    self.dropped += 1
                }
            }
        }
    }
}

/// One JSON object per fault action.
fn event_json(e: &FaultEvent, names: &[String]) -> serde_json::Value {
    use serde_json::{Value, json};
    let fault = names.get(e.fault_index).map_or("(engine)", String::as_str);
    let mut v = json!({
        "time_s": e.time.as_secs_f64(),
        "time_ns": u64::try_from(e.time.as_nanos()).unwrap_or(u64::MAX),
        "fault": fault,
        "action": e.action,
        "direction": e.direction.name(),
        "before": e.before.to_string(),
        "after": e.after.map(|f| f.to_string()),
        "text": e.change.to_string(),
    });
    let obj = v.as_object_mut().expect("an object");
    if e.fault_index != usize::MAX {
        obj.insert("fault_index".into(), e.fault_index.into());
    }
    let num = |x: f64| {
        serde_json::Number::from_f64(x)
            .map(Value::Number)
            .unwrap_or(Value::Null)
    };
    let (kind, extra): (&str, Vec<(&str, Value)>) = match e.change {
        Change::Dropped => ("dropped", vec![]),
        Change::Delayed { until } => (
            "delayed",
            vec![
                ("until_s", until.as_secs_f64().into()),
                (
                    "until_ns",
                    u64::try_from(until.as_nanos()).unwrap_or(u64::MAX).into(),
                ),
            ],
        ),
        Change::Duplicated { copies } => ("duplicated", vec![("copies", copies.into())]),
        Change::BitsFlipped { count } => ("bits_flipped", vec![("count", count.into())]),
        Change::BytesChanged => ("bytes_changed", vec![]),
        Change::DlcChanged { from, to } => (
            "dlc_changed",
            vec![("from", from.into()), ("to", to.into())],
        ),
        Change::IdChanged { from, to } => (
            "id_changed",
            vec![
                ("from", format!("0x{from:X}").into()),
                ("to", format!("0x{to:X}").into()),
            ],
        ),
        Change::SignalChanged { from, to } => {
            ("signal_changed", vec![("from", num(from)), ("to", num(to))])
        }
        Change::CounterChanged { from, to } => (
            "counter_changed",
            vec![("from", from.into()), ("to", to.into())],
        ),
        Change::ChecksumBroken { from, to } => (
            "checksum_broken",
            vec![("from", from.into()), ("to", to.into())],
        ),
        Change::ChecksumRecomputed { from, to } => (
            "checksum_recomputed",
            vec![("from", from.into()), ("to", to.into())],
        ),
        Change::Injected => ("injected", vec![]),
        Change::QueueFull => ("queue_full", vec![]),
    };
    obj.insert("change".into(), kind.into());
    for (k, val) in extra {
        obj.insert(k.into(), val);
    }
    if let Some(after) = &e.after {
        let (b, a) = (e.before.data(), after.data());
        let changed: Vec<Value> = (0..b.len().max(a.len()))
            .filter(|&i| b.get(i) != a.get(i))
            .map(Value::from)
            .collect();
        if !changed.is_empty() {
            obj.insert("changed_bytes".into(), Value::Array(changed));
        }
    }
    v
}

/// The writer thread: one JSON line per record until the channel closes, then flush.
fn spawn_log_writer(
    path: &Path,
    names: Vec<String>,
    rx: Receiver<FaultEvent>,
) -> Result<JoinHandle<Result<u64>>> {
    let file = File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let path = path.to_path_buf();
    std::thread::Builder::new()
        .name("fault-log".into())
        .spawn(move || -> Result<u64> {
            let mut out = BufWriter::with_capacity(1 << 16, file);
            let mut lines = 0u64;
            for event in rx.iter() {
                serde_json::to_writer(&mut out, &event_json(&event, &names))?;
                out.write_all(b"\n")
                    .with_context(|| format!("writing {}", path.display()))?;
                lines += 1;
            }
            out.flush()
                .with_context(|| format!("writing {}", path.display()))?;
            Ok(lines)
        })
        .context("cannot start the fault log writer thread")
}

// ---------------------------------------------------------------------------------
// The end-of-run summary.

struct Summary<'a> {
    outcome: &'a Outcome,
    per_direction: [DirectionCounts; 2],
    log_sent: u64,
    log_dropped: u64,
    log_written: Option<u64>,
    elapsed: Duration,
    start_realtime: Duration,
    b1: &'a str,
    b2: &'a str,
    /// Mean cost of one clock reading, measured at the start.
    clock_read: Duration,
    clocksource: &'a str,
}

fn us(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}

impl Summary<'_> {
    /// Frames sent in a direction that the engine forwarded (not injected).
    fn forwarded(&self, d: Direction) -> u64 {
        let sent = self.outcome.stats.sent[match d.destination() {
            Branch::B1 => 0,
            Branch::B2 => 1,
        }];
        sent.saturating_sub(self.per_direction[dir_index(d)].injected)
    }

    fn received(&self, d: Direction) -> u64 {
        self.outcome.stats.received[dir_index(d)]
    }

    fn end_text(&self) -> String {
        match &self.outcome.end {
            End::Elapsed => "duration elapsed".into(),
            End::Interrupted => "Ctrl-C".into(),
            End::Failed(e) => format!("an error: {e}"),
        }
    }

    fn text(&self) -> String {
        use std::fmt::Write as _;
        let o = self.outcome;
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
        match o.started_at {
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
        for d in [Direction::B1ToB2, Direction::B2ToB1] {
            let c = &self.per_direction[dir_index(d)];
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
        let c = &o.counters;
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
            o.still_queued
        );
        let st = &o.stats;
        let _ = writeln!(
            s,
            "gateway: not routed {}, echoes suppressed {}, send queue full {}, backlog dropped {}, send refused {}, backlog at the end B1 {} B2 {}, bus events B1 {} B2 {}, kernel receive drops B1 {} B2 {}",
            st.not_routed,
            st.echoes_suppressed,
            st.send_queue_full,
            st.backlog_dropped,
            st.send_refused,
            o.backlog[0],
            o.backlog[1],
            st.bus_events[0],
            st.bus_events[1],
            o.port_counters[0].rx_dropped,
            o.port_counters[1].rx_dropped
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
        for (what, l) in [
            ("forwarding latency (receive -> send)", &st.forwarding),
            ("lateness of delayed and injected frames", &st.lateness),
        ] {
            let _ = writeln!(
                s,
                "{what}: {} frames, p50 <= {:.0} us, p99 <= {:.0} us, p99.9 <= {:.0} us, max {:.1} us, mean {:.1} us",
                l.count,
                us(l.quantile_upper_bound(0.5)),
                us(l.quantile_upper_bound(0.99)),
                us(l.quantile_upper_bound(0.999)),
                us(l.max),
                us(l.mean())
            );
        }
        s
    }

    fn json(&self) -> serde_json::Value {
        use serde_json::json;
        let o = self.outcome;
        let latency = |l: &LatencyStats| {
            json!({
                "count": l.count,
                "p50_us_upper_bound": us(l.quantile_upper_bound(0.5)),
                "p99_us_upper_bound": us(l.quantile_upper_bound(0.99)),
                "p999_us_upper_bound": us(l.quantile_upper_bound(0.999)),
                "max_us": us(l.max),
                "mean_us": us(l.mean()),
                "histogram_log2_us": l.histogram.to_vec(),
            })
        };
        let direction = |d: Direction| {
            let c = &self.per_direction[dir_index(d)];
            json!({
                "received": self.received(d),
                "forwarded": self.forwarded(d),
                "dropped": c.dropped,
                "modified": c.modified,
                "delayed": c.delayed,
                "duplicated": c.duplicated,
                "injected": c.injected,
                "records": c.records,
            })
        };
        let c = &o.counters;
        let st = &o.stats;
        json!({
            "b1": self.b1,
            "b2": self.b2,
            "clock_read_us": us(self.clock_read),
            "clocksource": self.clocksource,
            "ended_by": self.end_text(),
            "wall_time_s": self.elapsed.as_secs_f64(),
            "script_zero_after_start_s": o.started_at.map(|d| d.as_secs_f64()),
            "script_zero_realtime_s": o.started_at.map(|d| (self.start_realtime + d).as_secs_f64()),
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
                "still_queued": o.still_queued,
            },
            "gateway": {
                "received": st.received,
                "sent": st.sent,
                "not_routed": st.not_routed,
                "echoes_suppressed": st.echoes_suppressed,
                "send_queue_full": st.send_queue_full,
                "backlog_dropped": st.backlog_dropped,
                "send_refused": st.send_refused,
                "backlog_at_end": o.backlog,
                "bus_events": st.bus_events,
                "kernel_rx_dropped": [o.port_counters[0].rx_dropped, o.port_counters[1].rx_dropped],
            },
            "log": {
                "records": self.log_sent + self.log_dropped,
                "written": self.log_written,
                "dropped": self.log_dropped,
            },
            "forwarding_latency": latency(&st.forwarding),
            "lateness": latency(&st.lateness),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use can_port::{SimBus, SimClock, SimConfig, SimPort};

    fn frame(id: u32, data: &[u8]) -> CanFrame {
        CanFrame::classic(CanFrame::make_id(id, false).unwrap(), data).unwrap()
    }

    fn bench_dbc() -> dbc::Dbc {
        dbc::parse(crate::inputs::RIG_DBC, "bench.dbc").unwrap().dbc
    }

    /// Two simulated branches: a sensor node on B2, a VDC node on B1; the clock sends
    /// the sensor's frames (0x130 then 0x1A0, every 10 ms from 5 ms) and collects
    /// what the VDC receives.
    struct Rig {
        clock: SimClock,
        sensor: SimPort,
        vdc: SimPort,
        next: Duration,
        seq: u16,
        got: Vec<(Duration, CanFrame)>,
        /// Ctrl-C at this time.
        interrupt_at: Duration,
        stop: Arc<AtomicBool>,
    }

    impl Clock for Rig {
        fn now(&self) -> Duration {
            self.clock.now()
        }

        fn sleep_until(&mut self, deadline: Duration) {
            while self.next <= deadline {
                self.clock.sleep_until(self.next);
                let [hi, lo] = self.seq.to_be_bytes();
                self.sensor
                    .try_send(&frame(0x130, &[hi, lo, 0, 0]))
                    .unwrap();
                self.sensor
                    .try_send(&frame(0x1A0, &[hi, lo, 1, 2]))
                    .unwrap();
                self.seq += 1;
                self.next += Duration::from_millis(10);
                self.drain();
            }
            self.clock.sleep_until(deadline);
            self.drain();
            if self.clock.now() >= self.interrupt_at {
                self.stop.store(true, Ordering::Relaxed);
            }
        }
    }

    impl Rig {
        fn drain(&mut self) {
            while let Some(rx) = self.vdc.try_recv().unwrap() {
                if let Received::Frame { frame, timestamp } = rx {
                    self.got.push((timestamp, frame));
                }
            }
        }
    }

    fn rig() -> (Rig, SimPort, SimPort) {
        let bus1 = SimBus::new(SimConfig::classic(500_000).unwrap());
        let bus2 = SimBus::new(SimConfig::classic(500_000).unwrap());
        let gw1 = bus1.add_node("gw-b1");
        let vdc = bus1.add_node("vdc");
        let gw2 = bus2.add_node("gw-b2");
        let sensor = bus2.add_node("sensor");
        let clock = SimClock::for_buses([bus1, bus2]);
        let rig = Rig {
            clock,
            sensor,
            vdc,
            next: Duration::from_millis(5),
            seq: 0,
            got: Vec::new(),
            interrupt_at: Duration::from_secs(10),
            stop: Arc::new(AtomicBool::new(false)),
        };
        (rig, gw1, gw2)
    }

    struct Collect(Vec<FaultEvent>, LogSink);
    impl FaultSink for Collect {
        fn record(&mut self, r: &FaultRecord<'_>) {
            self.0.push(r.event());
            self.1.record(r);
        }
    }

    fn run_sim(script: &str, start: StartState, until: Duration) -> (Outcome, Rig, Collect) {
        let dbc = bench_dbc();
        let script = fault_scripts::parse(script, Some(&dbc)).unwrap();
        let (mut rig, gw1, gw2) = rig();
        if matches!(start, StartState::Waiting(_)) {
            rig.interrupt_at = Duration::from_millis(100) + until;
        }
        let stop = Arc::clone(&rig.stop);
        let opts = DriveOptions {
            until: Some(until),
            max_sleep: Duration::from_micros(100),
            stop: &stop,
            readiness: None,
        };
        let mut sink = Collect(Vec::new(), LogSink::new(None));
        let seed = script.seed;
        let o = drive(
            gw1,
            gw2,
            start,
            &script,
            seed,
            GatewayConfig::default(),
            &mut rig,
            &opts,
            &mut sink,
        );
        (o, rig, sink)
    }

    const CUT: &str = "version = 1\n[[fault]]\nname = \"c1\"\ndirection = \"B2->B1\"\n\
        messages = [\"YRS_Data\"]\naction = \"drop\"\nstart = 0.05\nduration = 0.03\n";

    #[test]
    fn start_now_cuts_the_window_from_the_gateway_start() {
        let (o, rig, sink) = run_sim(CUT, StartState::now(), Duration::from_millis(120));
        assert!(matches!(o.end, End::Elapsed));
        assert_eq!(o.started_at, Some(Duration::ZERO));
        // Frames go at 5, 15, .. ms: those at 55, 65, 75 ms are in [50, 80) ms.
        assert_eq!(sink.0.len(), 3, "{:?}", sink.0);
        for e in &sink.0 {
            assert_eq!(e.before.raw_id(), 0x130);
            assert!(e.time >= Duration::from_millis(50) && e.time < Duration::from_millis(80));
        }
        let yrs = rig.got.iter().filter(|(_, f)| f.raw_id() == 0x130).count();
        let wss = rig.got.iter().filter(|(_, f)| f.raw_id() == 0x1A0).count();
        assert_eq!(wss, 12);
        assert_eq!(yrs, 12 - 3);
        assert_eq!(sink.1.counts[1].dropped, 3);
        assert_eq!(o.counters.dropped, 3);
    }

    #[test]
    fn start_on_a_frame_shifts_script_time_to_its_arrival() {
        let key = parse_id("0x1A0", &bench_dbc()).unwrap();
        let (o, rig, sink) = run_sim(CUT, StartState::Waiting(key), Duration::from_millis(115));
        // The first 0x1A0 arrives just after 5 ms (after the 0x130 queued before it).
        let at = o.started_at.expect("the trigger came");
        assert!(
            at > Duration::from_millis(5) && at < Duration::from_millis(6),
            "{at:?}"
        );
        // Script [50, 80) ms is port time [at + 50, at + 80): the YRS frames queued at
        // 55, 65 and 75 ms arrive ~0.3 ms after each 10 ms mark, before at + 50..80 ends.
        let dropped: Vec<Duration> = sink.0.iter().map(|e| e.time).collect();
        assert_eq!(dropped.len(), 3, "{dropped:?}");
        for t in &dropped {
            assert!(*t >= Duration::from_millis(50) && *t < Duration::from_millis(80));
        }
        // Before the trigger nothing is touched; every frame went through but the three.
        let yrs = rig.got.iter().filter(|(_, f)| f.raw_id() == 0x130).count();
        let wss = rig.got.iter().filter(|(_, f)| f.raw_id() == 0x1A0).count();
        // The run lasts 115 ms from the trigger: frames sent at 5..=115 ms.
        assert_eq!(wss, 12);
        assert_eq!(yrs, 12 - 3);
        assert_eq!(o.counters.forwarded, o.stats.sent.iter().sum::<u64>());
    }

    #[test]
    fn a_trigger_that_never_comes_forwards_everything_untouched() {
        let key = parse_id("0x7FF", &bench_dbc()).unwrap();
        // Without a start, --duration never begins: the run ends by Ctrl-C (at 100 ms).
        let (o, rig, sink) = run_sim(CUT, StartState::Waiting(key), Duration::ZERO);
        assert_eq!(o.started_at, None);
        assert!(matches!(o.end, End::Interrupted), "{:?}", o.end);
        assert!(sink.0.is_empty());
        // Frames at 5..=95 ms: 10 of each id, none dropped although 55..75 ms is "in" the cut.
        assert_eq!(rig.got.len(), 20, "{:?}", rig.got);
    }

    #[test]
    fn per_direction_modified_counts_frames_like_the_engine() {
        let script = "version = 1\n\
            [[fault]]\nname = \"x\"\nmessages = [0x1A0]\naction = \"bytes\"\nop = \"xor\"\nvalue = 0xFF\n\
            [[fault]]\nname = \"y\"\nmessages = [0x1A0]\naction = \"bytes\"\nop = \"or\"\nbyte = 1\nvalue = 0x01\n\
            [[fault]]\nname = \"z\"\nmessages = [0x130]\naction = \"bytes\"\nop = \"xor\"\nvalue = 0x0F\n\
            [[fault]]\nname = \"d\"\nmessages = [0x130]\naction = \"drop\"\nstart = 0.02\nduration = 0.02\n";
        let (o, rig, sink) = run_sim(script, StartState::now(), Duration::from_millis(100));
        let c = sink.1.counts[1];
        assert_eq!(c.modified, o.counters.modified);
        assert_eq!(c.dropped, o.counters.dropped);
        assert_eq!(c.dropped, 2);
        // 10 frames of 0x1A0 and 8 of 0x130 went through modified.
        assert_eq!(c.modified, 10 + 8);
        let wss: Vec<&CanFrame> = rig
            .got
            .iter()
            .map(|(_, f)| f)
            .filter(|f| f.raw_id() == 0x1A0)
            .collect();
        for (n, f) in wss.iter().enumerate() {
            let [hi, lo] = (n as u16).to_be_bytes();
            assert_eq!(f.data(), &[hi ^ 0xFF, lo | 0x01, 1, 2]);
        }
    }

    #[test]
    fn log_lines_carry_names_frames_and_what_changed() {
        let names = vec!["flip".to_string()];
        let before = frame(0x1A0, &[0x12, 0x34]);
        let after = frame(0x1A0, &[0xED, 0x34]);
        let e = FaultEvent {
            time: Duration::from_micros(500_250),
            fault_index: 0,
            action: "bytes",
            direction: Direction::B2ToB1,
            before,
            after: Some(after),
            change: Change::BytesChanged,
        };
        let v = event_json(&e, &names);
        assert_eq!(v["fault"], "flip");
        assert_eq!(v["time_ns"], 500_250_000u64);
        assert_eq!(v["direction"], "B2->B1");
        assert_eq!(v["before"], "1A0#1234");
        assert_eq!(v["after"], "1A0#ED34");
        assert_eq!(v["change"], "bytes_changed");
        assert_eq!(v["changed_bytes"], serde_json::json!([0]));
        let q = FaultEvent {
            fault_index: usize::MAX,
            after: None,
            change: Change::QueueFull,
            ..e
        };
        let v = event_json(&q, &names);
        assert_eq!(v["fault"], "(engine)");
        assert!(v["after"].is_null());
        assert!(v.get("fault_index").is_none());
    }

    #[test]
    fn ids_routes_and_their_errors() {
        let dbc = bench_dbc();
        assert_eq!(parse_id("0x0C2", &dbc).unwrap(), IdMatch::exact(0xC2));
        assert_eq!(parse_id("SAS_Data", &dbc).unwrap(), IdMatch::exact(0xC2));
        assert_eq!(parse_id("304", &dbc).unwrap(), IdMatch::exact(0x130));
        let ext = parse_id("0x18DAF110", &dbc).unwrap();
        assert!(ext.matches(0x18DA_F110 | 0x8000_0000));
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

    #[test]
    fn a_port_the_wait_reported_empty_is_not_read() {
        let bus = SimBus::new(SimConfig::classic(500_000).unwrap());
        let mut sender = bus.add_node("sender");
        let port = bus.add_node("gateway");
        let mut clock = SimClock::new(bus);
        let readiness = Rc::new(Readiness::new());
        let mut gate = Gate {
            inner: port,
            branch: Branch::B2,
            start: Rc::new(RefCell::new(StartState::now())),
            readiness: Some(Rc::clone(&readiness)),
        };
        // Nothing there: the read says so and marks B2 empty.
        assert!(gate.try_recv().unwrap().is_none());
        assert!(!readiness.0[1].get());
        sender.try_send(&frame(0x130, &[1])).unwrap();
        clock.sleep_until(Duration::from_millis(1));
        // A frame waits, but until the wait reports the socket readable it is not read.
        assert!(gate.try_recv().unwrap().is_none());
        readiness.0[1].set(true);
        let rx = gate.try_recv().unwrap().expect("the frame");
        assert_eq!(rx.frame().unwrap().raw_id(), 0x130);
        assert!(readiness.0[1].get(), "maybe more: read again");
        assert!(gate.try_recv().unwrap().is_none());
        assert!(!readiness.0[1].get());
    }

    #[test]
    fn the_event_clock_wakes_on_the_descriptor_that_becomes_readable() {
        // Pipes stand in for the two CAN sockets: the wait only needs descriptors.
        let (r1, w1) = std::io::pipe().unwrap();
        let (r2, mut w2) = std::io::pipe().unwrap();
        let readiness = Rc::new(Readiness::new());
        let mut clock = EventClock {
            wall: WallClock::new(),
            fds: [r1.as_raw_fd(), r2.as_raw_fd()],
            last_now: std::cell::Cell::new(Duration::ZERO),
            readiness: Rc::clone(&readiness),
        };
        let ready = |r: &Readiness| [r.0[0].get(), r.0[1].get()];
        // Nothing written: the wait runs to its deadline and reports both empty.
        let t0 = clock.now();
        clock.sleep_until(t0 + Duration::from_millis(20));
        assert!(clock.wall.now() >= t0 + Duration::from_millis(20));
        assert_eq!(ready(&readiness), [false, false]);
        // A byte written to B2's pipe while the clock waits (deadline a minute away)
        // ends the wait, and only B2 is reported readable.
        let writer = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(50));
            w2.write_all(b"x").unwrap();
            w2
        });
        let t0 = clock.now();
        clock.sleep_until(t0 + Duration::from_secs(60));
        let waited = clock.wall.now() - t0;
        let _w2 = writer.join().unwrap();
        assert!(waited < Duration::from_secs(30), "woke after {waited:?}");
        assert_eq!(ready(&readiness), [false, true]);
        // A closed writer (POLLHUP) counts as readable: the port gets to report it.
        drop(w1);
        assert_eq!(
            wait_readable(clock.fds, Duration::from_secs(60)),
            [true, true]
        );
    }

    #[test]
    fn latency_merge_adds_counts_and_keeps_extremes() {
        let mut a = LatencyStats::default();
        a.add(Duration::from_micros(10));
        let mut b = LatencyStats::default();
        b.add(Duration::from_micros(3));
        b.add(Duration::from_micros(100));
        let m = merge_latency(&a, &b);
        assert_eq!(m.count, 3);
        assert_eq!(m.min, Duration::from_micros(3));
        assert_eq!(m.max, Duration::from_micros(100));
        assert_eq!(m.histogram.iter().sum::<u64>(), 3);
        let empty = merge_latency(&LatencyStats::default(), &b);
        assert_eq!(empty.min, Duration::from_micros(3));
    }
}
