//! The gateway at the connector between branches B1 and B2.
//!
//! [`Gateway`] owns two [`CanPort`]s and one [`Engine`]. Each [`Gateway::step`] takes
//! every frame waiting on either port, routes it, runs it through the engine at its
//! receive timestamp, and sends what the engine hands back; then it sends the delayed
//! and injected frames that are due. [`Gateway::run`] repeats steps against a
//! [`Clock`], so the same code forwards on SocketCAN in wall time and on the simulated
//! bus in virtual time.
//!
//! # Hop protection
//!
//! A gateway must never forward a frame it sent itself, or the two branches ping-pong
//! it forever. On SocketCAN a socket does not receive its own frames unless
//! `CAN_RAW_RECV_OWN_MSGS` is set (and the simulated bus mirrors that with
//! `NodeOptions::recv_own_msgs`), so normally nothing comes back. The guard covers the
//! other cases (own-message reception switched on, or the two ports reaching the same
//! wire): every sent frame is remembered for [`GatewayConfig::hop_guard`]; a frame
//! received on the same port that equals one of them (id, format, kind and payload) is
//! taken as our echo, counted in [`GatewayStats::echoes_suppressed`] and not forwarded.
//! Each remembered frame cancels at most one echo. The price: a genuinely identical
//! frame sent by another node on the same branch within the window is not forwarded
//! either; set `hop_guard` to `None` where that matters and loopback is known off.
//!
//! # When script time starts
//!
//! Script time zero is port time zero ([`Gateway::new`]), or, with
//! [`Gateway::starting_on`], the receive timestamp of the first frame matching a
//! trigger on either branch. Until then the gateway forwards everything untouched (the
//! routing table and hop guard apply, no fault does: counted in
//! [`GatewayStats::before_start`]); the trigger frame itself is the first frame the
//! script sees, at script time zero. Steps take port time; the engine sees script time.
//!
//! # Running
//!
//! [`Gateway::step`] is one pass; the closed loop of the rig calls it once per plant
//! period. [`Gateway::run`] is the gateway's own loop, event-driven: after each step it
//! waits with [`Clock::wait_for_input`] until a port may have input, the engine's next
//! delayed or injected frame is due, or [`RunOptions::max_sleep`] has passed, and on the
//! next step reads only the ports the wait reported readable. On a
//! [`can_port::PollClock`] that is a `ppoll(2)` on the sockets; on a simulated bus's
//! clock the same loop steps the buses in virtual time.
//!
//! # Latency accounting
//!
//! For a frame forwarded at once, the forwarding latency is send time minus receive
//! timestamp; for delayed and injected frames the lateness is send time minus the time
//! the engine scheduled. The send time is the `now` of the step (one clock reading
//! per step), so in wall time the accounting resolves to the step's own run time.
//! Both are [`Histogram`]s (3 % resolution).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use can_port::stats::Histogram;
use can_port::{CanFrame, CanPort, Clock, PortError, Ready, Received, SendError};

use crate::engine::{Emit, Engine, FaultSink, Outputs};
use crate::script::{Direction, IdMatch, frame_key};

/// One of the two branches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Branch {
    /// Branch B1.
    B1,
    /// Branch B2.
    B2,
}

impl Branch {
    /// The index of per-branch arrays: 0 for B1, 1 for B2.
    pub fn index(self) -> usize {
        match self {
            Branch::B1 => 0,
            Branch::B2 => 1,
        }
    }

    /// The direction of frames received on this branch.
    pub fn outbound(self) -> Direction {
        match self {
            Branch::B1 => Direction::B1ToB2,
            Branch::B2 => Direction::B2ToB1,
        }
    }
}

impl Direction {
    /// The branch a frame travelling this way is sent on.
    pub fn destination(self) -> Branch {
        match self {
            Direction::B1ToB2 => Branch::B2,
            Direction::B2ToB1 => Branch::B1,
        }
    }
}

/// Which frames cross in one direction.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum Route {
    /// Every frame (the default).
    #[default]
    All,
    /// Only frames matching one of these.
    Only(Vec<IdMatch>),
    /// Every frame except those matching one of these.
    AllExcept(Vec<IdMatch>),
    /// Nothing crosses.
    Nothing,
}

impl Route {
    /// Whether a frame with this key crosses.
    #[inline]
    pub fn passes(&self, key: u32) -> bool {
        match self {
            Route::All => true,
            Route::Only(ids) => ids.iter().any(|m| m.matches(key)),
            Route::AllExcept(ids) => !ids.iter().any(|m| m.matches(key)),
            Route::Nothing => false,
        }
    }
}

/// The routing table: which ids cross each way.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RoutingTable {
    /// Frames received on B1, sent on B2.
    pub b1_to_b2: Route,
    /// Frames received on B2, sent on B1.
    pub b2_to_b1: Route,
}

impl RoutingTable {
    /// The route of a direction.
    pub fn route(&self, d: Direction) -> &Route {
        match d {
            Direction::B1ToB2 => &self.b1_to_b2,
            Direction::B2ToB1 => &self.b2_to_b1,
        }
    }
}

/// Gateway settings.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GatewayConfig {
    /// Which ids cross (default: all, both ways).
    pub routes: RoutingTable,
    /// How long a sent frame is remembered to recognise its echo; `None` disables the
    /// guard (default 20 ms).
    pub hop_guard: Option<Duration>,
    /// Frames per port kept for retry when the port's transmit queue is full
    /// (default 256); beyond it frames are dropped and counted.
    pub backlog: usize,
    /// Most frames taken from one port per step, so a flooded branch cannot starve
    /// the other or the scheduled frames (default 1024).
    pub max_receive_per_step: usize,
}

impl Default for GatewayConfig {
    fn default() -> Self {
        GatewayConfig {
            routes: RoutingTable::default(),
            hop_guard: Some(Duration::from_millis(20)),
            backlog: 256,
            max_receive_per_step: 1024,
        }
    }
}

/// What the gateway did, beyond the engine's per-direction [`crate::Counters`].
#[derive(Debug, Clone, Default)]
pub struct GatewayStats {
    /// Frames received, per branch (B1, B2).
    pub received: [u64; 2],
    /// Frames sent, per branch (B1, B2).
    pub sent: [u64; 2],
    /// Frames the routing table kept on their branch.
    pub not_routed: u64,
    /// Own frames recognised coming back (hop guard).
    pub echoes_suppressed: u64,
    /// `try_send` refusals for a full queue (the frame waits in the backlog).
    pub send_queue_full: u64,
    /// Frames lost because the backlog was full too.
    pub backlog_dropped: u64,
    /// Frames a port cannot send (e.g. FD on a classic interface).
    pub send_refused: u64,
    /// Bus events (error frames) seen, per branch.
    pub bus_events: [u64; 2],
    /// Frames forwarded untouched before script time started, per direction
    /// ([`Direction::index`]).
    pub before_start: [u64; 2],
    /// Receive timestamp to send time of frames forwarded at once [ns].
    pub forwarding: Histogram,
    /// Scheduled time to send time of delayed and injected frames [ns].
    pub lateness: Histogram,
}

/// A port failed; the gateway cannot go on.
#[derive(Debug, thiserror::Error)]
#[error("gateway branch {branch:?}: {port_error}")]
pub struct GatewayError {
    /// The branch whose port failed.
    pub branch: Branch,
    /// What the port said (in the message, so not also a `source()`).
    pub port_error: PortError,
}

#[derive(Debug, Clone, Copy)]
struct Outgoing {
    frame: CanFrame,
    /// Receive timestamp (forwarded at once) or scheduled time (delayed, injected).
    since: Duration,
    scheduled: bool,
}

/// Recently sent frames of one port, to recognise their echo.
struct EchoGuard {
    entries: Vec<Option<(CanFrame, Duration)>>,
    next: usize,
}

const ECHO_SLOTS: usize = 64;

impl EchoGuard {
    fn new() -> Self {
        EchoGuard {
            entries: vec![None; ECHO_SLOTS],
            next: 0,
        }
    }

    fn remember(&mut self, frame: CanFrame, at: Duration) {
        self.entries[self.next] = Some((frame, at));
        self.next = (self.next + 1) % ECHO_SLOTS;
    }

    /// Whether `frame` received at `at` is the echo of a frame sent within `window`
    /// (consumes the match).
    fn is_echo(&mut self, frame: &CanFrame, at: Duration, window: Duration) -> bool {
        let key = frame_key(frame);
        for slot in &mut self.entries {
            if let Some((sent, t)) = slot
                && frame_key(sent) == key
                && sent.kind() == frame.kind()
                && sent.data() == frame.data()
                && sent.len() == frame.len()
                && at.saturating_sub(*t) <= window
            {
                *slot = None;
                return true;
            }
        }
        false
    }
}

/// Where script time zero is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Start {
    /// Forwarding untouched until a frame matching this arrives.
    Waiting(IdMatch),
    /// Script time zero is this port time.
    At(Duration),
}

/// How [`Gateway::run`] waits and when it ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunOptions {
    /// End at this script time (`None`: until stopped or a port fails). Before the
    /// start trigger has come, script time has not begun and the run does not end.
    pub until: Option<Duration>,
    /// Longest wait between steps: with an event-driven clock the bound on noticing a
    /// stop request on a silent bus; with a clock that watches nothing, the polling
    /// period. Zero spins: the loop steps again at once without waiting at all (a
    /// wall clock only: a virtual clock would never move).
    pub max_sleep: Duration,
    /// Longest wait while frames wait in a backlog for room in a transmit queue (the
    /// socket does not say when room comes back).
    pub backlog_retry: Duration,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            until: None,
            max_sleep: Duration::from_millis(20),
            backlog_retry: Duration::from_micros(200),
        }
    }
}

/// How [`Gateway::run`] ended, when no port failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunEnd {
    /// [`RunOptions::until`] was reached.
    Elapsed,
    /// The stop flag was set.
    Stopped,
}

/// The gateway between B1 and B2.
pub struct Gateway<P1: CanPort, P2: CanPort> {
    b1: P1,
    b2: P2,
    engine: Engine,
    config: GatewayConfig,
    stats: GatewayStats,
    guards: [EchoGuard; 2],
    backlog: [VecDeque<Outgoing>; 2],
    out: Outputs,
    start: Start,
}

impl<P1: CanPort, P2: CanPort> Gateway<P1, P2> {
    /// A gateway forwarding between `b1` and `b2` through `engine`; script time is port
    /// time.
    pub fn new(b1: P1, b2: P2, engine: Engine, config: GatewayConfig) -> Self {
        let backlog = config.backlog;
        Gateway {
            b1,
            b2,
            engine,
            config,
            stats: GatewayStats::default(),
            guards: [EchoGuard::new(), EchoGuard::new()],
            backlog: [
                VecDeque::with_capacity(backlog),
                VecDeque::with_capacity(backlog),
            ],
            out: Outputs::new(),
            start: Start::At(Duration::ZERO),
        }
    }

    /// Script time starts at the receive timestamp of the first frame matching
    /// `trigger` (on either branch); until then frames are forwarded untouched.
    pub fn starting_on(mut self, trigger: IdMatch) -> Self {
        self.start = Start::Waiting(trigger);
        self
    }

    /// The port time of script time zero; `None` while the trigger has not come.
    pub fn script_zero(&self) -> Option<Duration> {
        match self.start {
            Start::At(at) => Some(at),
            Start::Waiting(_) => None,
        }
    }

    /// The fault engine (its counters).
    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// Gateway statistics.
    pub fn stats(&self) -> &GatewayStats {
        &self.stats
    }

    /// The ports, B1 then B2.
    pub fn ports(&self) -> (&P1, &P2) {
        (&self.b1, &self.b2)
    }

    /// Takes the gateway apart: ports and engine.
    pub fn into_parts(self) -> (P1, P2, Engine) {
        (self.b1, self.b2, self.engine)
    }

    /// When the engine next has a delayed or injected frame due, in port time (frames
    /// that arrive and a backlog to retry are handled at the next step).
    pub fn next_wakeup(&self) -> Option<Duration> {
        let zero = self.script_zero()?;
        self.engine.next_deadline().map(|d| d.saturating_add(zero))
    }

    /// Frames waiting for room in a port's transmit queue (B1, B2).
    pub fn backlog(&self) -> [usize; 2] {
        [self.backlog[0].len(), self.backlog[1].len()]
    }

    /// One pass at port time `now`: retries the backlog, forwards every waiting frame,
    /// sends what is due. Returns how many frames and events were received.
    pub fn step<S: FaultSink>(
        &mut self,
        now: Duration,
        sink: &mut S,
    ) -> Result<usize, GatewayError> {
        self.step_ready(now, Ready::ALL, sink)
    }

    /// [`step`](Self::step) reading only the ports `ready` names (bit 0: B1, bit 1: B2).
    fn step_ready<S: FaultSink>(
        &mut self,
        now: Duration,
        ready: Ready,
        sink: &mut S,
    ) -> Result<usize, GatewayError> {
        self.flush_backlog(Branch::B1, now)?;
        self.flush_backlog(Branch::B2, now)?;
        let mut received = 0;
        for branch in [Branch::B1, Branch::B2] {
            if !ready.contains(branch.index()) {
                continue;
            }
            for _ in 0..self.config.max_receive_per_step {
                let item = match branch {
                    Branch::B1 => self.b1.try_recv(),
                    Branch::B2 => self.b2.try_recv(),
                }
                .map_err(|port_error| GatewayError { branch, port_error })?;
                let Some(item) = item else { break };
                received += 1;
                match item {
                    Received::Frame { frame, timestamp } => {
                        self.forward(branch, &frame, timestamp, now, sink)?;
                    }
                    Received::Event { .. } => self.stats.bus_events[branch.index()] += 1,
                }
            }
        }
        if let Start::At(zero) = self.start {
            let script_now = now.saturating_sub(zero);
            loop {
                let more = self.engine.poll(script_now, sink, &mut self.out);
                for i in 0..self.out.len() {
                    let e = self.out.as_slice()[i];
                    let at = e.at.saturating_add(zero);
                    self.send(e.direction.destination(), e.frame, at, true, now)?;
                }
                if !more {
                    break;
                }
            }
        }
        Ok(received)
    }

    fn forward<S: FaultSink>(
        &mut self,
        branch: Branch,
        frame: &CanFrame,
        timestamp: Duration,
        now: Duration,
        sink: &mut S,
    ) -> Result<(), GatewayError> {
        self.stats.received[branch.index()] += 1;
        if let Some(window) = self.config.hop_guard
            && self.guards[branch.index()].is_echo(frame, timestamp, window)
        {
            self.stats.echoes_suppressed += 1;
            return Ok(());
        }
        let direction = branch.outbound();
        let key = frame_key(frame);
        if !self.config.routes.route(direction).passes(key) {
            self.stats.not_routed += 1;
            return Ok(());
        }
        let zero = match self.start {
            Start::At(zero) => zero,
            Start::Waiting(trigger) if trigger.matches(key) => {
                self.start = Start::At(timestamp);
                timestamp
            }
            Start::Waiting(_) => {
                self.stats.before_start[direction.index()] += 1;
                return self.send(direction.destination(), *frame, timestamp, false, now);
            }
        };
        self.engine.process(
            frame,
            direction,
            timestamp.saturating_sub(zero),
            sink,
            &mut self.out,
        );
        for i in 0..self.out.len() {
            let Emit {
                frame, direction, ..
            } = self.out.as_slice()[i];
            // Frames due later went to the engine's queue; these are due at `timestamp`.
            self.send(direction.destination(), frame, timestamp, false, now)?;
        }
        Ok(())
    }

    fn send(
        &mut self,
        to: Branch,
        frame: CanFrame,
        since: Duration,
        scheduled: bool,
        now: Duration,
    ) -> Result<(), GatewayError> {
        let item = Outgoing {
            frame,
            since,
            scheduled,
        };
        // Keep the order: nothing overtakes frames already waiting.
        if !self.backlog[to.index()].is_empty() || !self.try_send(to, item, now)? {
            let backlog = &mut self.backlog[to.index()];
            if backlog.len() < self.config.backlog {
                backlog.push_back(item);
            } else {
                self.stats.backlog_dropped += 1;
            }
        }
        Ok(())
    }

    /// Sends one frame; `Ok(false)` when the port's queue is full.
    fn try_send(
        &mut self,
        to: Branch,
        item: Outgoing,
        now: Duration,
    ) -> Result<bool, GatewayError> {
        let result = match to {
            Branch::B1 => self.b1.try_send(&item.frame),
            Branch::B2 => self.b2.try_send(&item.frame),
        };
        match result {
            Ok(()) => {
                self.stats.sent[to.index()] += 1;
                if self.config.hop_guard.is_some() {
                    self.guards[to.index()].remember(item.frame, now);
                }
                let waited = now.saturating_sub(item.since);
                if item.scheduled {
                    self.stats.lateness.record_duration(waited);
                } else {
                    self.stats.forwarding.record_duration(waited);
                }
                Ok(true)
            }
            Err(SendError::QueueFull) => {
                self.stats.send_queue_full += 1;
                Ok(false)
            }
            Err(SendError::Unsupported { .. }) => {
                self.stats.send_refused += 1;
                Ok(true)
            }
            Err(SendError::Port(port_error)) => Err(GatewayError {
                branch: to,
                port_error,
            }),
        }
    }

    fn flush_backlog(&mut self, to: Branch, now: Duration) -> Result<(), GatewayError> {
        while let Some(&item) = self.backlog[to.index()].front() {
            if !self.try_send(to, item, now)? {
                break;
            }
            self.backlog[to.index()].pop_front();
        }
        Ok(())
    }

    /// The gateway's own loop: steps until `options.until` (script time), `stop` or a
    /// port failure. After each step it waits with [`Clock::wait_for_input`] until a
    /// port may have input, the engine's next frame is due, the end, or
    /// [`RunOptions::max_sleep`] (with a backlog: [`RunOptions::backlog_retry`]); the
    /// next step reads only the ports the wait reported readable. The clock must watch
    /// B1 then B2 (bits 0 and 1 of its [`Ready`]) if it watches anything.
    pub fn run<C: Clock, S: FaultSink>(
        &mut self,
        clock: &mut C,
        options: &RunOptions,
        stop: &AtomicBool,
        sink: &mut S,
    ) -> Result<RunEnd, GatewayError> {
        let mut ready = Ready::ALL;
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(RunEnd::Stopped);
            }
            let now = clock.now();
            let end = self
                .script_zero()
                .zip(options.until)
                .map(|(zero, until)| zero.saturating_add(until));
            if end.is_some_and(|end| now >= end) {
                return Ok(RunEnd::Elapsed);
            }
            self.step_ready(now, ready, sink)?;
            if options.max_sleep.is_zero() {
                // Spinning: no system call between steps; every port is read each time.
                ready = Ready::ALL;
                continue;
            }
            let mut sleep = options.max_sleep;
            if self.backlog.iter().any(|b| !b.is_empty()) {
                sleep = sleep.min(options.backlog_retry);
            }
            let mut wake = now.saturating_add(sleep);
            for t in [self.next_wakeup(), end].into_iter().flatten() {
                wake = wake.min(t);
            }
            ready = clock.wait_for_input(wake);
        }
    }
}
