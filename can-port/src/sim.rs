//! An in-process CAN bus in virtual time: the network model of a simulated run.
//!
//! Several nodes share one [`SimBus`]; each gets a [`SimPort`] implementing
//! [`CanPort`]. The bus models:
//! - frame duration from the frame's real bits, stuff bits included, at the configured
//!   nominal and data rates ([`crate::timing`]);
//! - arbitration: when the bus goes idle, every node whose oldest queued frame was
//!   queued by then contends, and the lowest arbitration key wins (lower id; standard
//!   before extended with the same base id; data before remote). Losers keep their
//!   frame and contend again at the next idle instant. A frame on the wire is never
//!   preempted. Two nodes sending the same arbitration field would be a bus error on
//!   real CAN; here the lower node index wins, so runs stay deterministic;
//! - per-node bounded transmit queues ([`SendError::QueueFull`] when full), FIFO like a
//!   Linux qdisc (only the oldest frame contends) or in id order like a controller
//!   with several mailboxes ([`TxOrder`]);
//! - nodes that can be disconnected and reconnected ([`SimBus::set_connected`]);
//! - FD-capable nodes by default, classic-only controllers on request
//!   ([`NodeOptions::classic_only`]: FD frames refused with [`SendError::Unsupported`]);
//! - per-node bounded receive queues (overflow drops the new frame and counts it);
//! - load statistics: busy time / elapsed time, frames and latency per id.
//!
//! # How time advances
//!
//! The bus has a current time, [`SimBus::now`], moved only by [`SimBus::advance_to`].
//! `try_send` queues a frame at the current time. `advance_to(t)` resolves everything
//! up to `t`: a frame whose end of frame is at or before `t` is delivered to every other
//! node's receive queue (and to the sender's, if it asked for its own messages),
//! timestamped with its end-of-frame time (end of EOF, before intermission); the bus
//! is busy until the intermission ends. A transmission that would start exactly at `t`
//! is left for the next call, so frames queued at `t` after `advance_to(t)` still take
//! part in that arbitration. A typical loop, with [`crate::SimClock`] doing the first
//! two steps:
//!
//! ```
//! use can_port::{CanFrame, CanPort, SimBus, SimConfig};
//! use std::time::Duration;
//!
//! let bus = SimBus::new(SimConfig::classic(500_000).unwrap());
//! let mut ecu = bus.add_node("ecu");
//! let mut plant = bus.add_node("plant");
//! let id = CanFrame::make_id(0x100, false).unwrap();
//! for k in 0..3u32 {
//!     let now = Duration::from_millis(10 * u64::from(k));
//!     bus.advance_to(now);
//!     while let Some(rx) = plant.try_recv().unwrap() {
//!         assert!(rx.timestamp() <= now);
//!     }
//!     ecu.try_send(&CanFrame::classic(id, &[k as u8]).unwrap()).unwrap();
//! }
//! ```
//!
//! Same sequence of calls, same result: there is no randomness and no dependence on
//! the host's time. Handles are `Send` (the state sits behind a mutex), but frames
//! queued at the same virtual instant from several threads would arbitrate in
//! whichever order the threads got there: drive one bus from one thread, or in a
//! fixed order, to keep runs reproducible.

use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use embedded_can::Id;

use crate::frame::CanFrame;
use crate::port::{BusEvent, CanPort, PortCounters, PortError, Received, SendError};
use crate::timing::{BitRateError, BitTiming, FrameBits, INTERMISSION_BITS, arbitration_key};

/// Bus-wide settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimConfig {
    /// Nominal and data bit rates.
    pub timing: BitTiming,
    /// Default transmit queue length of a node, in frames.
    pub tx_queue_len: usize,
    /// Default receive queue length of a node, in frames.
    pub rx_queue_len: usize,
}

impl SimConfig {
    /// A classic bus at `bps`, with 64-frame transmit and 1024-frame receive queues.
    pub fn classic(bps: u32) -> Result<Self, BitRateError> {
        Ok(Self::with_timing(BitTiming::classic(bps)?))
    }

    /// An FD bus (nominal and data rates), default queue lengths.
    pub fn fd(nominal_bps: u32, data_bps: u32) -> Result<Self, BitRateError> {
        Ok(Self::with_timing(BitTiming::fd(nominal_bps, data_bps)?))
    }

    /// Default queue lengths at the given timing.
    pub fn with_timing(timing: BitTiming) -> Self {
        Self {
            timing,
            tx_queue_len: 64,
            rx_queue_len: 1024,
        }
    }
}

/// Per-node settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NodeOptions {
    /// Receive the frames this node sends (like `CAN_RAW_RECV_OWN_MSGS`). Off by default.
    pub recv_own_msgs: bool,
    /// Transmit queue length; `None` takes the bus default.
    pub tx_queue_len: Option<usize>,
    /// Receive queue length; `None` takes the bus default.
    pub rx_queue_len: Option<usize>,
    /// Which queued frame the node puts up for arbitration.
    pub tx_order: TxOrder,
    /// The node's controller is classic CAN only (an SJA1000, say): `try_send` refuses
    /// FD frames with [`SendError::Unsupported`], and FD frames of other nodes are not
    /// delivered to it (a real classic controller would answer them with error frames;
    /// the bus has no error model). Off by default: every node speaks FD.
    pub classic_only: bool,
}

/// How a node picks the frame it puts up for arbitration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TxOrder {
    /// The oldest queued frame (a Linux qdisc, a single transmit buffer).
    #[default]
    Fifo,
    /// The highest-priority (lowest id) queued frame (a controller with several
    /// transmit mailboxes sent in id order); equal ids go oldest first.
    Priority,
}

/// Frames and timing seen for one id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct IdStats {
    /// Frames with this id that completed.
    pub frames: u64,
    /// Sum of (end of frame − queue time), for the mean latency.
    pub total_latency: Duration,
    /// Longest (end of frame − queue time).
    pub max_latency: Duration,
    /// Longest wait from queueing to start of transmission (arbitration and bus busy).
    pub max_queueing: Duration,
}

impl IdStats {
    /// Mean end-of-frame latency, zero before the first frame.
    pub fn mean_latency(&self) -> Duration {
        match u32::try_from(self.frames) {
            Ok(0) => Duration::ZERO,
            Ok(n) => self.total_latency / n,
            Err(_) => {
                Duration::from_secs_f64(self.total_latency.as_secs_f64() / self.frames as f64)
            }
        }
    }
}

/// What one node did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeStats {
    /// The node name.
    pub name: String,
    /// Its port counters.
    pub counters: PortCounters,
    /// Arbitration rounds this node took part in and lost.
    pub arbitration_losses: u64,
    /// Longest its transmit queue has been.
    pub max_tx_queue: usize,
}

/// Load and traffic of the bus since the statistics were last reset.
#[derive(Debug, Clone, PartialEq)]
pub struct BusStats {
    /// Time covered.
    pub elapsed: Duration,
    /// Time the bus carried frame bits (intermission included), in-progress frame
    /// counted up to now.
    pub busy: Duration,
    /// Frames completed.
    pub frames: u64,
    /// Bits of the completed frames (stuff bits and intermission included).
    pub bits: u64,
    /// Per id, in bus priority order.
    pub per_id: BTreeMap<Id, IdStats>,
    /// Per node, in the order they were added.
    pub nodes: Vec<NodeStats>,
}

impl BusStats {
    /// Bus load: busy time / elapsed time (0 when no time has elapsed).
    pub fn load(&self) -> f64 {
        if self.elapsed.is_zero() {
            0.0
        } else {
            self.busy.as_secs_f64() / self.elapsed.as_secs_f64()
        }
    }
}

struct Queued {
    frame: CanFrame,
    queued_at: Duration,
}

struct Node {
    name: String,
    opts: NodeOptions,
    tx: VecDeque<Queued>,
    tx_len: usize,
    rx: VecDeque<Received>,
    rx_len: usize,
    counters: PortCounters,
    arbitration_losses: u64,
    max_tx_queue: usize,
    connected: bool,
}

impl Node {
    /// The frame this node puts up for arbitration at `start` (arbitration key and
    /// queue position), if any.
    fn candidate(&self, start: Duration) -> Option<(u32, usize)> {
        if !self.connected {
            return None;
        }
        match self.opts.tx_order {
            TxOrder::Fifo => self
                .tx
                .front()
                .filter(|q| q.queued_at <= start)
                .map(|q| (arbitration_key(&q.frame), 0)),
            TxOrder::Priority => self
                .tx
                .iter()
                .enumerate()
                .take_while(|(_, q)| q.queued_at <= start)
                .map(|(pos, q)| (arbitration_key(&q.frame), pos))
                .min(),
        }
    }

    fn deliver(&mut self, item: Received) {
        if !self.connected {
            return;
        }
        if self.rx.len() >= self.rx_len {
            self.counters.rx_dropped += 1;
        } else {
            self.rx.push_back(item);
        }
    }
}

struct OnWire {
    node: usize,
    frame: CanFrame,
    queued_at: Duration,
    start: Duration,
    end_of_frame: Duration,
    end: Duration,
    bits: u32,
    delivered: bool,
}

struct BusState {
    config: SimConfig,
    now: Duration,
    idle_since: Duration,
    on_wire: Option<OnWire>,
    nodes: Vec<Node>,
    stats_since: Duration,
    busy_done: Duration,
    frames: u64,
    bits: u64,
    per_id: BTreeMap<Id, IdStats>,
}

impl BusState {
    fn advance_to(&mut self, t: Duration) {
        if t < self.now {
            return;
        }
        loop {
            if let Some(wire) = &mut self.on_wire {
                if !wire.delivered && wire.end_of_frame <= t {
                    wire.delivered = true;
                    let (node, frame, eof) = (wire.node, wire.frame, wire.end_of_frame);
                    self.deliver_frame(node, frame, eof);
                }
                let wire = self.on_wire.as_ref().expect("checked above");
                if wire.end > t {
                    break;
                }
                let wire = self.on_wire.take().expect("checked above");
                self.complete(&wire);
                self.idle_since = wire.end;
            }
            if !self.start_next(t) {
                break;
            }
        }
        if self.on_wire.is_none() {
            // Nothing started before t, so the bus was idle through t: a frame that
            // becomes eligible from now on (queued, or its node reconnected) starts no
            // earlier than t.
            self.idle_since = self.idle_since.max(t);
        }
        self.now = t;
    }

    fn deliver_frame(&mut self, sender: usize, frame: CanFrame, eof: Duration) {
        let item = Received::Frame {
            frame,
            timestamp: eof,
        };
        for (i, node) in self.nodes.iter_mut().enumerate() {
            if (i != sender || node.opts.recv_own_msgs)
                && !(node.opts.classic_only && frame.is_fd())
            {
                node.deliver(item);
            }
        }
    }

    fn complete(&mut self, wire: &OnWire) {
        // Only the part after the last statistics reset counts towards busy time.
        self.busy_done += wire.end - wire.start.max(self.stats_since).min(wire.end);
        self.frames += 1;
        self.bits += u64::from(wire.bits);
        let latency = wire.end_of_frame - wire.queued_at;
        let queueing = wire.start - wire.queued_at;
        let stats = self.per_id.entry(wire.frame.id()).or_default();
        stats.frames += 1;
        stats.total_latency += latency;
        stats.max_latency = stats.max_latency.max(latency);
        stats.max_queueing = stats.max_queueing.max(queueing);
    }

    /// Starts the next transmission if one starts before `t`. Returns whether it did.
    fn start_next(&mut self, t: Duration) -> bool {
        // Queues are in queueing order, so each front is its node's oldest frame.
        let earliest = self
            .nodes
            .iter()
            .filter(|n| n.connected)
            .filter_map(|n| n.tx.front().map(|q| q.queued_at))
            .min();
        let Some(earliest) = earliest else {
            return false;
        };
        let start = earliest.max(self.idle_since);
        if start >= t {
            return false;
        }
        // (key, node, position in its queue)
        let mut winner: Option<(u32, usize, usize)> = None;
        let mut contenders = 0usize;
        for (i, node) in self.nodes.iter().enumerate() {
            let Some((key, pos)) = node.candidate(start) else {
                continue;
            };
            contenders += 1;
            if winner.is_none_or(|(best, _, _)| key < best) {
                winner = Some((key, i, pos));
            }
        }
        let Some((_, w, pos)) = winner else {
            return false;
        };
        if contenders > 1 {
            for (i, node) in self.nodes.iter_mut().enumerate() {
                if i != w && node.candidate(start).is_some() {
                    node.arbitration_losses += 1;
                }
            }
        }
        let q = self.nodes[w].tx.remove(pos).expect("winner has a frame");
        let timing = self.config.timing;
        let bits = FrameBits::of(&q.frame);
        let end = start + timing.duration(&bits);
        let end_of_frame = end - timing.nominal_bits(INTERMISSION_BITS);
        self.on_wire = Some(OnWire {
            node: w,
            frame: q.frame,
            queued_at: q.queued_at,
            start,
            end_of_frame,
            end,
            bits: bits.total(),
            delivered: false,
        });
        true
    }

    fn stats(&self) -> BusStats {
        let in_progress = self.on_wire.as_ref().map_or(Duration::ZERO, |w| {
            let from = w.start.max(self.stats_since);
            self.now.min(w.end).saturating_sub(from)
        });
        BusStats {
            elapsed: self.now - self.stats_since,
            busy: self.busy_done + in_progress,
            frames: self.frames,
            bits: self.bits,
            per_id: self.per_id.clone(),
            nodes: self
                .nodes
                .iter()
                .map(|n| NodeStats {
                    name: n.name.clone(),
                    counters: n.counters,
                    arbitration_losses: n.arbitration_losses,
                    max_tx_queue: n.max_tx_queue,
                })
                .collect(),
        }
    }
}

/// A shared handle to one simulated bus. Clones refer to the same bus.
#[derive(Clone)]
pub struct SimBus {
    state: Arc<Mutex<BusState>>,
}

impl core::fmt::Debug for SimBus {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let s = self.lock();
        f.debug_struct("SimBus")
            .field("now", &s.now)
            .field("nodes", &s.nodes.len())
            .field("busy", &s.on_wire.is_some())
            .finish()
    }
}

impl SimBus {
    /// An idle bus at time zero with no nodes.
    pub fn new(config: SimConfig) -> Self {
        Self {
            state: Arc::new(Mutex::new(BusState {
                config,
                now: Duration::ZERO,
                idle_since: Duration::ZERO,
                on_wire: None,
                nodes: Vec::new(),
                stats_since: Duration::ZERO,
                busy_done: Duration::ZERO,
                frames: 0,
                bits: 0,
                per_id: BTreeMap::new(),
            })),
        }
    }

    fn lock(&self) -> MutexGuard<'_, BusState> {
        // A panic while holding the lock cannot leave the state half-updated in a way
        // that matters more than the panic itself; keep going with it.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Attaches a node with default options.
    pub fn add_node(&self, name: &str) -> SimPort {
        self.add_node_with(name, NodeOptions::default())
    }

    /// Attaches a node.
    pub fn add_node_with(&self, name: &str, opts: NodeOptions) -> SimPort {
        let mut s = self.lock();
        let tx_len = opts.tx_queue_len.unwrap_or(s.config.tx_queue_len);
        let rx_len = opts.rx_queue_len.unwrap_or(s.config.rx_queue_len);
        s.nodes.push(Node {
            name: name.to_owned(),
            opts,
            tx: VecDeque::with_capacity(tx_len),
            tx_len,
            rx: VecDeque::with_capacity(rx_len),
            rx_len,
            counters: PortCounters::default(),
            arbitration_losses: 0,
            max_tx_queue: 0,
            connected: true,
        });
        SimPort {
            state: Arc::clone(&self.state),
            node: s.nodes.len() - 1,
            name: name.to_owned(),
        }
    }

    /// The bus timing.
    pub fn timing(&self) -> BitTiming {
        self.lock().config.timing
    }

    /// The current virtual time.
    pub fn now(&self) -> Duration {
        self.lock().now
    }

    /// Resolves all transmissions up to `t` and makes `t` the current time (see the
    /// module docs). An earlier `t` than now does nothing.
    pub fn advance_to(&self, t: Duration) {
        self.lock().advance_to(t);
    }

    /// When the frame now on the wire reaches its end of frame, if it is not yet
    /// delivered; lets an event-driven loop jump straight there.
    pub fn next_delivery(&self) -> Option<Duration> {
        let s = self.lock();
        s.on_wire
            .as_ref()
            .filter(|w| !w.delivered)
            .map(|w| w.end_of_frame)
    }

    /// Hands a bus event to every node (or only to `node`, an index in the order nodes
    /// were added), timestamped now. The bus has no error model of its own; this is how
    /// a fault script makes nodes see bus-off, error passive and the like.
    pub fn inject_event(&self, event: BusEvent, node: Option<usize>) {
        let mut s = self.lock();
        let item = Received::Event {
            event,
            timestamp: s.now,
        };
        for (i, n) in s.nodes.iter_mut().enumerate() {
            if node.is_none_or(|only| only == i) {
                n.deliver(item);
            }
        }
    }

    /// Connects or disconnects a node (an index in the order nodes were added), as
    /// when its connector is pulled: a disconnected node takes part in no arbitration
    /// and receives nothing, while its own queue keeps what it sends (until full).
    /// A frame already on the wire completes. Unknown indexes are ignored.
    pub fn set_connected(&self, node: usize, connected: bool) {
        if let Some(n) = self.lock().nodes.get_mut(node) {
            n.connected = connected;
        }
    }

    /// Statistics since the start or the last [`SimBus::reset_stats`].
    pub fn stats(&self) -> BusStats {
        self.lock().stats()
    }

    /// Starts a new statistics window at the current time (port counters are kept).
    pub fn reset_stats(&self) {
        let mut s = self.lock();
        s.stats_since = s.now;
        s.busy_done = Duration::ZERO;
        s.frames = 0;
        s.bits = 0;
        s.per_id.clear();
    }
}

/// One node's port on a [`SimBus`].
pub struct SimPort {
    state: Arc<Mutex<BusState>>,
    node: usize,
    name: String,
}

impl core::fmt::Debug for SimPort {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SimPort")
            .field("name", &self.name)
            .field("node", &self.node)
            .finish()
    }
}

impl SimPort {
    fn lock(&self) -> MutexGuard<'_, BusState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// This node's index on the bus (for [`SimBus::inject_event`]).
    pub fn node_index(&self) -> usize {
        self.node
    }

    /// A handle to the bus this port is on.
    pub fn bus(&self) -> SimBus {
        SimBus {
            state: Arc::clone(&self.state),
        }
    }

    /// Frames waiting in this node's transmit queue (not counting one on the wire).
    pub fn tx_pending(&self) -> usize {
        self.lock().nodes[self.node].tx.len()
    }
}

impl CanPort for SimPort {
    fn try_recv(&mut self) -> Result<Option<Received>, PortError> {
        let mut s = self.lock();
        let node = &mut s.nodes[self.node];
        let item = node.rx.pop_front();
        match &item {
            Some(Received::Frame { .. }) => node.counters.received += 1,
            Some(Received::Event { .. }) => node.counters.events += 1,
            None => {}
        }
        Ok(item)
    }

    fn try_send(&mut self, frame: &CanFrame) -> Result<(), SendError> {
        let mut s = self.lock();
        let now = s.now;
        let node = &mut s.nodes[self.node];
        if node.opts.classic_only && frame.is_fd() {
            return Err(SendError::Unsupported {
                frame: *frame,
                reason: "CAN FD frame on a classic-only node",
            });
        }
        if node.tx.len() >= node.tx_len {
            node.counters.queue_full += 1;
            return Err(SendError::QueueFull);
        }
        node.tx.push_back(Queued {
            frame: *frame,
            queued_at: now,
        });
        node.max_tx_queue = node.max_tx_queue.max(node.tx.len());
        node.counters.sent += 1;
        Ok(())
    }

    fn name(&self) -> &str {
        &self.name
    }

    fn counters(&self) -> PortCounters {
        self.lock().nodes[self.node].counters
    }
}
