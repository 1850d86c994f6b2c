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
//! # Latency accounting
//!
//! For a frame forwarded at once, the forwarding latency is send time minus receive
//! timestamp; for delayed and injected frames the lateness is send time minus the time
//! the engine scheduled. The send time is the `now` of the step (one clock reading
//! per step), so in wall time the accounting resolves to the step's own run time.

use std::collections::VecDeque;
use std::time::Duration;

use can_port::{CanFrame, CanPort, Clock, PortError, Received, SendError};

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
    fn index(self) -> usize {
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

/// Number of log2 buckets of a [`LatencyStats`] histogram.
pub const LATENCY_BUCKETS: usize = 32;

/// Latency distribution: count, sum, extremes and a log2 histogram in microseconds
/// (bucket 0: below 1 us; bucket k: [2^(k-1), 2^k) us).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LatencyStats {
    /// Samples.
    pub count: u64,
    /// Sum of samples.
    pub total: Duration,
    /// Smallest sample (zero when there is none).
    pub min: Duration,
    /// Largest sample.
    pub max: Duration,
    /// Log2 histogram in microseconds.
    pub histogram: [u64; LATENCY_BUCKETS],
}

impl Default for LatencyStats {
    fn default() -> Self {
        LatencyStats {
            count: 0,
            total: Duration::ZERO,
            min: Duration::ZERO,
            max: Duration::ZERO,
            histogram: [0; LATENCY_BUCKETS],
        }
    }
}

impl LatencyStats {
    /// Adds one sample.
    pub fn add(&mut self, d: Duration) {
        self.min = if self.count == 0 { d } else { self.min.min(d) };
        self.max = self.max.max(d);
        self.count += 1;
        self.total = self.total.saturating_add(d);
        let us = d.as_micros();
        let bucket = if us == 0 {
            0
        } else {
            (128 - us.leading_zeros()) as usize
        };
        self.histogram[bucket.min(LATENCY_BUCKETS - 1)] += 1;
    }

    /// Mean sample (zero when there is none).
    pub fn mean(&self) -> Duration {
        if self.count == 0 {
            Duration::ZERO
        } else {
            let ns = self.total.as_nanos() / u128::from(self.count);
            Duration::from_nanos(u64::try_from(ns).unwrap_or(u64::MAX))
        }
    }

    /// An upper bound of the `q` quantile (0..=1) from the histogram.
    pub fn quantile_upper_bound(&self, q: f64) -> Duration {
        if self.count == 0 {
            return Duration::ZERO;
        }
        let target = (q.clamp(0.0, 1.0) * self.count as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (k, &n) in self.histogram.iter().enumerate() {
            seen += n;
            if seen >= target {
                let bound = Duration::from_micros(1u64 << k.min(62));
                return bound.min(self.max);
            }
        }
        self.max
    }
}

/// What the gateway did, beyond the engine's [`crate::Counters`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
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
    /// Receive timestamp to send time of frames forwarded at once.
    pub forwarding: LatencyStats,
    /// Scheduled time to send time of delayed and injected frames.
    pub lateness: LatencyStats,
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
}

impl<P1: CanPort, P2: CanPort> Gateway<P1, P2> {
    /// A gateway forwarding between `b1` and `b2` through `engine`.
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

    /// When the engine next has a delayed or injected frame due (frames that arrive
    /// and a backlog to retry are handled at the next poll).
    pub fn next_wakeup(&self) -> Option<Duration> {
        self.engine.next_deadline()
    }

    /// Frames waiting for room in a port's transmit queue (B1, B2).
    pub fn backlog(&self) -> [usize; 2] {
        [self.backlog[0].len(), self.backlog[1].len()]
    }

    /// One pass: retries the backlog, forwards every waiting frame, sends what is due.
    /// Returns how many frames were received.
    pub fn step<S: FaultSink>(
        &mut self,
        now: Duration,
        sink: &mut S,
    ) -> Result<usize, GatewayError> {
        self.flush_backlog(Branch::B1, now)?;
        self.flush_backlog(Branch::B2, now)?;
        let mut received = 0;
        for branch in [Branch::B1, Branch::B2] {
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
        loop {
            let more = self.engine.poll(now, sink, &mut self.out);
            for i in 0..self.out.len() {
                let e = self.out.as_slice()[i];
                self.send(e.direction.destination(), e.frame, e.at, true, now)?;
            }
            if !more {
                break;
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
        if !self.config.routes.route(direction).passes(frame_key(frame)) {
            self.stats.not_routed += 1;
            return Ok(());
        }
        self.engine
            .process(frame, direction, timestamp, sink, &mut self.out);
        let count = self.out.len();
        for i in 0..count {
            let Emit {
                frame,
                direction,
                at,
            } = self.out.as_slice()[i];
            // Frames due later went to the engine's queue; these are due at `timestamp`.
            self.send(direction.destination(), frame, at, false, now)?;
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
        let backlog = &mut self.backlog[to.index()];
        if !backlog.is_empty() {
            // Keep the order: nothing overtakes frames already waiting.
            if backlog.len() < self.config.backlog {
                backlog.push_back(item);
            } else {
                self.stats.backlog_dropped += 1;
            }
            return Ok(());
        }
        if !self.try_send(to, item, now)? {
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
                    self.stats.lateness.add(waited);
                } else {
                    self.stats.forwarding.add(waited);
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

    /// Steps until `clock` reaches `until`: after each step it sleeps to the earlier of
    /// `now + poll_period` and the engine's next deadline. On a wall clock the ports are
    /// polled every `poll_period`; on a simulated bus's clock the same loop advances the
    /// bus in virtual time.
    pub fn run<C: Clock, S: FaultSink>(
        &mut self,
        clock: &mut C,
        until: Duration,
        poll_period: Duration,
        sink: &mut S,
    ) -> Result<(), GatewayError> {
        let poll_period = poll_period.max(Duration::from_nanos(1));
        loop {
            let now = clock.now();
            if now >= until {
                return Ok(());
            }
            self.step(now, sink)?;
            let mut wake = now.saturating_add(poll_period);
            if let Some(deadline) = self.next_wakeup() {
                wake = wake.min(deadline);
            }
            let wake = wake.max(now + Duration::from_nanos(1)).min(until);
            clock.sleep_until(wake);
        }
    }
}
