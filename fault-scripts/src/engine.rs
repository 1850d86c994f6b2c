//! The fault engine: a pure function of (frame, direction, time, engine state).
//!
//! [`Engine::process`] takes one received frame and fills a caller-owned, fixed-capacity
//! [`Outputs`] with what to send now; delayed and spaced copies go to a preallocated
//! queue that [`Engine::poll`] drains together with injected and babbling frames.
//! Nothing on these paths allocates: fault state is built once in [`Engine::new`].
//!
//! Faults apply to a frame in script order on the frame as changed by the faults before
//! them, so a `checksum_recompute` after a `signal_set` repairs the checksum. Targets
//! and conditions look at the frame as received.

use std::cmp::{Ordering, Reverse};
use std::collections::BinaryHeap;
use std::time::Duration;

use can_port::CanFrame;
use can_port::frame::FD_LENGTHS;

use crate::script::*;
use crate::signal::{raw_from_bits, raw_to_bits};
use crate::time::format_duration;
use can_port::rng::SeededRng;

/// Most extra copies one `duplicate` fault makes.
pub const MAX_COPIES: u8 = 4;
/// Frames one [`Engine::process`] or [`Engine::poll`] call can hand back.
pub const OUTPUT_CAPACITY: usize = 8;
/// Default capacity of the delay queue.
pub const DEFAULT_QUEUE_CAPACITY: usize = 4096;

/// One frame to send: where, and when it is due.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Emit {
    /// The frame.
    pub frame: CanFrame,
    /// The direction it travels: it is sent on the destination branch.
    pub direction: Direction,
    /// When it is due (the `now` of the call for immediate frames; the scheduled time for
    /// delayed and injected ones, which may be slightly in the past when polled late).
    pub at: Duration,
}

/// A fixed-capacity list of frames to send, owned by the caller and reused.
#[derive(Debug, Clone)]
pub struct Outputs {
    items: [Emit; OUTPUT_CAPACITY],
    len: usize,
}

impl Default for Outputs {
    fn default() -> Self {
        Self::new()
    }
}

impl Outputs {
    /// An empty list.
    pub fn new() -> Self {
        let id = CanFrame::make_id(0, false).expect("id 0 is valid");
        let filler = Emit {
            frame: CanFrame::classic(id, &[]).expect("empty classic frame"),
            direction: Direction::B1ToB2,
            at: Duration::ZERO,
        };
        Outputs {
            items: [filler; OUTPUT_CAPACITY],
            len: 0,
        }
    }

    /// The frames, in sending order.
    pub fn as_slice(&self) -> &[Emit] {
        &self.items[..self.len]
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there is nothing to send.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Forgets the frames.
    pub fn clear(&mut self) {
        self.len = 0;
    }

    fn is_full(&self) -> bool {
        self.len == OUTPUT_CAPACITY
    }

    fn room(&self) -> usize {
        OUTPUT_CAPACITY - self.len
    }

    fn push(&mut self, e: Emit) {
        // Callers check room first; a full list keeps its frames rather than panicking.
        if self.len < OUTPUT_CAPACITY {
            self.items[self.len] = e;
            self.len += 1;
        }
    }
}

impl<'a> IntoIterator for &'a Outputs {
    type Item = &'a Emit;
    type IntoIter = core::slice::Iter<'a, Emit>;
    fn into_iter(self) -> Self::IntoIter {
        self.as_slice().iter()
    }
}

/// What one fault did to one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Change {
    /// The frame was removed (cut, drop, loss).
    Dropped,
    /// The frame will be sent at `until`.
    Delayed {
        /// Scheduled send time.
        until: Duration,
    },
    /// Extra copies were made.
    Duplicated {
        /// How many.
        copies: u8,
    },
    /// Payload bits flipped.
    BitsFlipped {
        /// How many.
        count: u16,
    },
    /// Payload bytes changed (AND/OR/XOR/SET).
    BytesChanged,
    /// The DLC changed.
    DlcChanged {
        /// Old code.
        from: u8,
        /// New code.
        to: u8,
    },
    /// The id changed.
    IdChanged {
        /// Old raw id.
        from: u32,
        /// New raw id.
        to: u32,
    },
    /// A signal's physical value changed.
    SignalChanged {
        /// Value before.
        from: f64,
        /// Value written (as decoded back from the frame).
        to: f64,
    },
    /// An alive counter changed.
    CounterChanged {
        /// Old value.
        from: u32,
        /// New value.
        to: u32,
    },
    /// A checksum byte was made wrong.
    ChecksumBroken {
        /// Value before.
        from: u8,
        /// Value written.
        to: u8,
    },
    /// A checksum byte was recomputed.
    ChecksumRecomputed {
        /// Value before.
        from: u8,
        /// Value written.
        to: u8,
    },
    /// The engine sent a frame of its own.
    Injected,
    /// A delayed frame was lost because the delay queue was full.
    QueueFull,
}

impl core::fmt::Display for Change {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            Change::Dropped => f.write_str("dropped"),
            Change::Delayed { until } => write!(f, "delayed until {}", format_duration(until)),
            Change::Duplicated { copies } => write!(f, "{copies} extra copies"),
            Change::BitsFlipped { count } => write!(f, "{count} bits flipped"),
            Change::BytesChanged => f.write_str("bytes changed"),
            Change::DlcChanged { from, to } => write!(f, "dlc {from} -> {to}"),
            Change::IdChanged { from, to } => write!(f, "id {from:X} -> {to:X}"),
            Change::SignalChanged { from, to } => write!(f, "signal {from} -> {to}"),
            Change::CounterChanged { from, to } => write!(f, "counter {from} -> {to}"),
            Change::ChecksumBroken { from, to } => {
                write!(f, "checksum broken {from:02X} -> {to:02X}")
            }
            Change::ChecksumRecomputed { from, to } => {
                write!(f, "checksum recomputed {from:02X} -> {to:02X}")
            }
            Change::Injected => f.write_str("injected"),
            Change::QueueFull => f.write_str("lost: delay queue full"),
        }
    }
}

/// One logged fault action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultRecord<'a> {
    /// When (the frame's receive time, or the injection's scheduled time).
    pub time: Duration,
    /// Index of the fault in the script.
    pub fault_index: usize,
    /// The fault's name.
    pub fault_name: &'a str,
    /// The action's script name.
    pub action: &'static str,
    /// The direction of the frame.
    pub direction: Direction,
    /// The frame before this fault acted (for injections: the injected frame).
    pub before: CanFrame,
    /// The frame after (`None` when dropped).
    pub after: Option<CanFrame>,
    /// What changed.
    pub change: Change,
}

impl core::fmt::Display for FaultRecord<'_> {
    /// `1.005s c1_cut#0 drop B2->B1 130#0011223344556677 -> - (dropped)`.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{} {}", format_duration(self.time), self.fault_name)?;
        if self.fault_index != usize::MAX {
            write!(f, "#{}", self.fault_index)?;
        }
        write!(f, " {} {} {} -> ", self.action, self.direction, self.before)?;
        match &self.after {
            Some(a) => write!(f, "{a}")?,
            None => f.write_str("-")?,
        }
        write!(f, " ({})", self.change)
    }
}

impl FaultRecord<'_> {
    /// The record without the borrowed name: `Copy` and `'static`, so the real-time
    /// thread can hand it to a writer thread through a channel without allocating.
    /// The name is `script.faults[event.fault_index].name` (index `usize::MAX`: the
    /// engine itself, for a full delay queue).
    pub fn event(&self) -> FaultEvent {
        FaultEvent {
            time: self.time,
            fault_index: self.fault_index,
            action: self.action,
            direction: self.direction,
            before: self.before,
            after: self.after,
            change: self.change,
        }
    }
}

/// An owned [`FaultRecord`] (see [`FaultRecord::event`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultEvent {
    /// When.
    pub time: Duration,
    /// Index of the fault in the script.
    pub fault_index: usize,
    /// The action's script name.
    pub action: &'static str,
    /// The direction of the frame.
    pub direction: Direction,
    /// The frame before.
    pub before: CanFrame,
    /// The frame after (`None` when dropped).
    pub after: Option<CanFrame>,
    /// What changed.
    pub change: Change,
}

/// Where fault records go. The gateway hands them to a writer thread; tests collect them.
pub trait FaultSink {
    /// Takes one record (must not block for long: it runs on the frame path).
    fn record(&mut self, record: &FaultRecord<'_>);
}

impl<F: FnMut(&FaultRecord<'_>)> FaultSink for F {
    fn record(&mut self, record: &FaultRecord<'_>) {
        self(record)
    }
}

/// Discards records.
#[derive(Debug, Clone, Copy, Default)]
pub struct NullSink;

impl FaultSink for NullSink {
    #[inline]
    fn record(&mut self, _record: &FaultRecord<'_>) {}
}

/// Frame counts since the engine started, of one direction or of both.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Frames handed to [`Engine::process`].
    pub received: u64,
    /// Frames handed out to send (immediate, delayed when due, copies; not injections).
    pub forwarded: u64,
    /// Frames removed (cut, drop, loss, queue full).
    pub dropped: u64,
    /// Frames changed by at least one fault.
    pub modified: u64,
    /// Frames (and copies) put in the delay queue.
    pub delayed: u64,
    /// Extra copies made.
    pub duplicated: u64,
    /// Frames injected by the engine.
    pub injected: u64,
    /// Delayed frames lost because the queue was full (also counted in `dropped`).
    pub queue_overflow: u64,
}

impl Counters {
    /// The sum of two sets of counts (both directions together).
    pub fn plus(&self, o: &Counters) -> Counters {
        Counters {
            received: self.received + o.received,
            forwarded: self.forwarded + o.forwarded,
            dropped: self.dropped + o.dropped,
            modified: self.modified + o.modified,
            delayed: self.delayed + o.delayed,
            duplicated: self.duplicated + o.duplicated,
            injected: self.injected + o.injected,
            queue_overflow: self.queue_overflow + o.queue_overflow,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Pending {
    at: Duration,
    seq: u64,
    frame: CanFrame,
    direction: Direction,
}

impl PartialEq for Pending {
    fn eq(&self, other: &Self) -> bool {
        self.at == other.at && self.seq == other.seq
    }
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Pending {
    fn cmp(&self, other: &Self) -> Ordering {
        (self.at, self.seq).cmp(&(other.at, other.seq))
    }
}

struct FaultState {
    fault: Fault,
    rng: SeededRng,
    /// Selected frames inside the window so far (for `every_nth`).
    seen: u64,
    /// Gilbert-Elliott: in the bad (burst) state.
    in_burst: bool,
    /// Freeze: the raw bits (signal) or counter value last seen unmodified.
    held: Option<u64>,
    /// Counter skip: total extra advance so far.
    skipped: u64,
    /// Last observed value of the condition's signal.
    condition_value: Option<f64>,
    /// Injection: next scheduled send and the current window occurrence.
    next_fire: Option<Duration>,
    occurrence: u64,
    /// Injection: frames sent so far (drives the injected alive counter).
    fired: u64,
}

impl FaultState {
    #[inline]
    fn condition_holds(&self) -> bool {
        match &self.fault.trigger.condition {
            None => true,
            Some(c) => self.condition_value.is_some_and(|v| c.holds(v)),
        }
    }
}

/// The fault engine for one script and seed.
pub struct Engine {
    faults: Vec<FaultState>,
    /// Indices of faults with a condition (observed on every frame).
    with_condition: Vec<usize>,
    /// Indices of injection faults (driven by time in `poll`).
    injectors: Vec<usize>,
    queue: BinaryHeap<Reverse<Pending>>,
    queue_capacity: usize,
    seq: u64,
    /// Per direction ([`Direction::index`]).
    counters: [Counters; 2],
}

impl Engine {
    /// An engine running `script` with its own seed.
    pub fn new(script: &Script) -> Self {
        Self::with_seed(script, script.seed)
    }

    /// An engine running `script` with another seed (one campaign run).
    pub fn with_seed(script: &Script, seed: u64) -> Self {
        Self::with_capacity(script, seed, DEFAULT_QUEUE_CAPACITY)
    }

    /// Like [`with_seed`](Self::with_seed) with a delay queue of `queue_capacity` frames.
    pub fn with_capacity(script: &Script, seed: u64, queue_capacity: usize) -> Self {
        let faults: Vec<FaultState> = script
            .faults
            .iter()
            .map(|f| {
                let next_fire = match &f.action {
                    Action::Inject(_) => f.trigger.window.occurrence_start(0),
                    _ => None,
                };
                FaultState {
                    fault: f.clone(),
                    rng: SeededRng::for_stream(seed, &f.name),
                    seen: 0,
                    in_burst: false,
                    held: None,
                    skipped: 0,
                    condition_value: None,
                    next_fire,
                    occurrence: 0,
                    fired: 0,
                }
            })
            .collect();
        let with_condition = (0..faults.len())
            .filter(|&i| faults[i].fault.trigger.condition.is_some())
            .collect();
        let injectors = (0..faults.len())
            .filter(|&i| matches!(faults[i].fault.action, Action::Inject(_)))
            .collect();
        Engine {
            faults,
            with_condition,
            injectors,
            queue: BinaryHeap::with_capacity(queue_capacity),
            queue_capacity,
            seq: 0,
            counters: [Counters::default(); 2],
        }
    }

    /// Counts so far, both directions together.
    pub fn counters(&self) -> Counters {
        self.counters[0].plus(&self.counters[1])
    }

    /// Counts so far per direction (index [`Direction::index`]: B1->B2, then B2->B1).
    /// These are the one set of per-direction counters every report uses.
    pub fn counters_by_direction(&self) -> [Counters; 2] {
        self.counters
    }

    /// Frames waiting in the delay queue.
    pub fn queued(&self) -> usize {
        self.queue.len()
    }

    /// When [`poll`](Self::poll) next has something to hand out (delayed or injected).
    pub fn next_deadline(&self) -> Option<Duration> {
        let queued = self.queue.peek().map(|Reverse(p)| p.at);
        let injected = self
            .injectors
            .iter()
            .filter_map(|&i| self.faults[i].next_fire)
            .min();
        match (queued, injected) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// Applies the faults to one frame received at `now` travelling `direction`; fills
    /// `out` (cleared first) with what to send now.
    pub fn process<S: FaultSink>(
        &mut self,
        frame: &CanFrame,
        direction: Direction,
        now: Duration,
        sink: &mut S,
        out: &mut Outputs,
    ) {
        out.clear();
        let d = direction.index();
        self.counters[d].received += 1;
        let key = frame_key(frame);

        for &i in &self.with_condition {
            let f = &mut self.faults[i];
            if let Some(c) = &f.fault.trigger.condition
                && c.signal.message_id.raw() == key
                && let Some(v) = c.signal.read_physical(frame.data())
            {
                f.condition_value = Some(v);
            }
        }

        let mut work = *frame;
        let mut delay = Duration::ZERO;
        let mut copies: u8 = 0;
        let mut spacing = Duration::ZERO;
        let mut modified = false;

        for (index, f) in self.faults.iter_mut().enumerate() {
            if matches!(f.fault.action, Action::Inject(_))
                || !f.fault.directions.contains(direction)
                || !f.fault.targets.matches(key)
            {
                continue;
            }
            let active = f.fault.trigger.window.contains(now) && f.condition_holds();
            let hit = active && {
                f.seen += 1;
                f.seen % u64::from(f.fault.trigger.every_nth) == 0
            };
            if !hit {
                observe(f, &work);
                continue;
            }
            let before = work;
            let mut record = |change: Change, after: Option<CanFrame>| {
                sink.record(&FaultRecord {
                    time: now,
                    fault_index: index,
                    fault_name: &f.fault.name,
                    action: f.fault.action.name(),
                    direction,
                    before,
                    after,
                    change,
                })
            };
            let lost = match &f.fault.action {
                Action::Cut | Action::Drop => true,
                Action::Loss { probability } => f.rng.chance(*probability),
                Action::BurstLoss {
                    enter_burst,
                    leave_burst,
                    loss_in_burst,
                    loss_outside_burst,
                } => {
                    let flip = if f.in_burst {
                        *leave_burst
                    } else {
                        *enter_burst
                    };
                    if f.rng.chance(flip) {
                        f.in_burst = !f.in_burst;
                    }
                    let p = if f.in_burst {
                        *loss_in_burst
                    } else {
                        *loss_outside_burst
                    };
                    f.rng.chance(p)
                }
                _ => false,
            };
            if lost {
                record(Change::Dropped, None);
                self.counters[d].dropped += 1;
                return;
            }
            let change = apply(
                &f.fault.action,
                &mut f.rng,
                &mut f.held,
                &mut f.skipped,
                &mut work,
            );
            match &f.fault.action {
                Action::Delay {
                    delay: fixed,
                    jitter,
                    distribution,
                } => {
                    let extra = sample_jitter(&mut f.rng, *jitter, *distribution);
                    delay = delay.saturating_add(*fixed).saturating_add(extra);
                    record(
                        Change::Delayed {
                            until: now.saturating_add(delay),
                        },
                        Some(work),
                    );
                }
                Action::Duplicate {
                    copies: c,
                    spacing: s,
                } => {
                    copies = copies.saturating_add(*c).min(MAX_COPIES);
                    spacing = spacing.max(*s);
                    record(Change::Duplicated { copies: *c }, Some(work));
                }
                _ => {
                    if let Some(change) = change {
                        modified = true;
                        record(change, Some(work));
                    }
                }
            }
        }

        if modified {
            self.counters[d].modified += 1;
        }
        self.counters[d].duplicated += u64::from(copies);
        for k in 0..=u32::from(copies) {
            let at = now.saturating_add(delay).saturating_add(spacing * k);
            let emit = Emit {
                frame: work,
                direction,
                at,
            };
            if at == now && !out.is_full() {
                out.push(emit);
                self.counters[d].forwarded += 1;
            } else {
                self.schedule(emit, now, sink);
            }
        }
    }

    fn schedule<S: FaultSink>(&mut self, e: Emit, now: Duration, sink: &mut S) {
        let d = e.direction.index();
        if self.queue.len() >= self.queue_capacity {
            self.counters[d].queue_overflow += 1;
            self.counters[d].dropped += 1;
            sink.record(&FaultRecord {
                time: now,
                fault_index: usize::MAX,
                fault_name: "(engine)",
                action: "delay",
                direction: e.direction,
                before: e.frame,
                after: None,
                change: Change::QueueFull,
            });
            return;
        }
        self.seq += 1;
        self.counters[d].delayed += 1;
        self.queue.push(Reverse(Pending {
            at: e.at,
            seq: self.seq,
            frame: e.frame,
            direction: e.direction,
        }));
    }

    /// Hands out (in `out`, cleared first) delayed frames and injections due at or before
    /// `now`. Returns true when more are due than `out` could hold: call again.
    pub fn poll<S: FaultSink>(&mut self, now: Duration, sink: &mut S, out: &mut Outputs) -> bool {
        out.clear();
        while let Some(Reverse(p)) = self.queue.peek() {
            if p.at > now {
                break;
            }
            if out.is_full() {
                return true;
            }
            let p = *p;
            self.queue.pop();
            out.push(Emit {
                frame: p.frame,
                direction: p.direction,
                at: p.at,
            });
            self.counters[p.direction.index()].forwarded += 1;
        }
        for n in 0..self.injectors.len() {
            let i = self.injectors[n];
            let f = &mut self.faults[i];
            let Action::Inject(inj) = &f.fault.action else {
                continue;
            };
            while let Some(t) = f.next_fire {
                if t > now {
                    break;
                }
                let both = f.fault.directions == Directions::Both;
                if out.room() < if both { 2 } else { 1 } {
                    return true;
                }
                let window = f.fault.trigger.window;
                if window.contains(t) && f.condition_holds() {
                    let mut frame = inj.frame;
                    if let Some(c) = &inj.counter {
                        let start = c.read(frame.data()).unwrap_or(0);
                        let value = (u64::from(start) + f.fired) % u64::from(c.modulus.max(1));
                        c.write(frame.data_mut(), value as u32);
                    }
                    if let Some(layout) = &inj.checksum {
                        let at = usize::from(layout.byte);
                        let sum = layout.compute(frame.data());
                        if let Some(b) = frame.data_mut().get_mut(at) {
                            *b = sum;
                        }
                    }
                    f.fired += 1;
                    let dirs: &[Direction] = match f.fault.directions {
                        Directions::B1ToB2 => &[Direction::B1ToB2],
                        Directions::B2ToB1 => &[Direction::B2ToB1],
                        Directions::Both => &[Direction::B1ToB2, Direction::B2ToB1],
                    };
                    for &d in dirs {
                        out.push(Emit {
                            frame,
                            direction: d,
                            at: t,
                        });
                        self.counters[d.index()].injected += 1;
                        sink.record(&FaultRecord {
                            time: t,
                            fault_index: i,
                            fault_name: &f.fault.name,
                            action: f.fault.action.name(),
                            direction: d,
                            before: frame,
                            after: Some(frame),
                            change: Change::Injected,
                        });
                    }
                }
                f.next_fire = match inj.period {
                    Some(period) => window.next_active_at(t.saturating_add(period)),
                    None => {
                        f.occurrence += 1;
                        window.occurrence_start(f.occurrence)
                    }
                };
            }
        }
        false
    }
}

/// Remembers the value a freeze fault will hold, from a frame it did not change.
#[inline]
fn observe(f: &mut FaultState, frame: &CanFrame) {
    match &f.fault.action {
        Action::Signal {
            signal,
            change: SignalChange::Freeze,
        } => {
            if let Some((raw, _)) = signal.read(frame.data()) {
                f.held = Some(raw_to_bits(raw));
            }
        }
        Action::Counter {
            counter,
            change: CounterChange::Freeze,
        } => {
            if let Some(v) = counter.read(frame.data()) {
                f.held = Some(u64::from(v));
            }
        }
        _ => {}
    }
}

fn sample_jitter(
    rng: &mut SeededRng,
    jitter: Duration,
    distribution: JitterDistribution,
) -> Duration {
    if jitter.is_zero() {
        return Duration::ZERO;
    }
    let scale = jitter.as_nanos().min(u128::from(u64::MAX)) as u64;
    let ns = match distribution {
        JitterDistribution::Uniform => rng.below(scale.saturating_add(1)),
        JitterDistribution::Normal => (rng.standard_normal().abs() * scale as f64) as u64,
        JitterDistribution::Exponential => (rng.standard_exponential() * scale as f64) as u64,
    };
    Duration::from_nanos(ns)
}

/// Applies a frame-changing action in place; `None` when nothing changed.
fn apply(
    action: &Action,
    rng: &mut SeededRng,
    held: &mut Option<u64>,
    skipped: &mut u64,
    work: &mut CanFrame,
) -> Option<Change> {
    match action {
        Action::FlipRandomBits { count } => {
            let total = work.data().len() * 8;
            let n = usize::from(*count).min(total);
            if n == 0 {
                return None;
            }
            let mut chosen = [0u64; 8];
            let data = work.data_mut();
            let mut flipped = 0;
            while flipped < n {
                let bit = rng.below(total as u64) as usize;
                if chosen[bit / 64] & (1 << (bit % 64)) == 0 {
                    chosen[bit / 64] |= 1 << (bit % 64);
                    data[bit / 8] ^= 1 << (bit % 8);
                    flipped += 1;
                }
            }
            Some(Change::BitsFlipped { count: n as u16 })
        }
        Action::FlipBits { bits } => {
            let data = work.data_mut();
            let mut count = 0u16;
            for &bit in bits {
                let byte = usize::from(bit / 8);
                if byte < data.len() {
                    data[byte] ^= 1 << (bit % 8);
                    count += 1;
                }
            }
            (count > 0).then_some(Change::BitsFlipped { count })
        }
        Action::Bytes { op, byte, values } => {
            let data = work.data_mut();
            let start = usize::from(*byte);
            if start >= data.len() {
                return None;
            }
            for (slot, &v) in data[start..].iter_mut().zip(values.iter()) {
                *slot = op.apply(u32::from(*slot), u32::from(v)) as u8;
            }
            Some(Change::BytesChanged)
        }
        Action::Dlc { op, value } => {
            let from = work.dlc();
            let to = (op.apply(u32::from(from), u32::from(*value)) & 0xF) as u8;
            let len = if work.is_fd() {
                usize::from(FD_LENGTHS[usize::from(to)])
            } else {
                usize::from(to.min(8))
            };
            work.set_len(len).ok()?;
            Some(Change::DlcChanged {
                from,
                to: work.dlc(),
            })
        }
        Action::Id { op, value } => {
            let from = work.raw_id();
            let limit = if work.is_extended() {
                0x1FFF_FFFF
            } else {
                0x7FF
            };
            let to = op.apply(from, *value) & limit;
            let id = CanFrame::make_id(to, work.is_extended()).ok()?;
            *work = work.with_id(id);
            Some(Change::IdChanged { from, to })
        }
        Action::Signal { signal, change } => {
            let data = work.data_mut();
            let (_, from) = signal.read(data)?;
            let ok = match *change {
                SignalChange::Set(v) => signal.write_physical(data, v),
                SignalChange::Offset(o) => signal.write_physical(data, from + o),
                SignalChange::Scale(k) => signal.write_physical(data, from * k),
                SignalChange::Noise(sigma) => {
                    signal.write_physical(data, from + sigma * rng.standard_normal())
                }
                SignalChange::Freeze => match *held {
                    Some(bits) => {
                        signal.write_raw(data, raw_from_bits(signal.signal.value_type, bits))
                    }
                    None => false,
                },
                SignalChange::Invalid(bits) => {
                    signal.write_raw(data, raw_from_bits(signal.signal.value_type, bits))
                }
            };
            if !ok {
                return None;
            }
            let to = signal.read_physical(data).unwrap_or(f64::NAN);
            Some(Change::SignalChanged { from, to })
        }
        Action::Counter { counter, change } => {
            let data = work.data_mut();
            let from = counter.read(data)?;
            let m = u64::from(counter.modulus);
            let to = match *change {
                CounterChange::Freeze => (*held)? as u32,
                CounterChange::Skip(n) => {
                    *skipped = (*skipped + u64::from(n)) % m;
                    ((u64::from(from) + *skipped) % m) as u32
                }
                CounterChange::Offset(n) => ((u64::from(from) + u64::from(n)) % m) as u32,
            };
            counter.write(data, to);
            Some(Change::CounterChanged { from, to })
        }
        Action::ChecksumBreak { layout, xor } => {
            let data = work.data_mut();
            let at = usize::from(layout.byte);
            let from = *data.get(at)?;
            let to = layout.compute(data) ^ xor;
            data[at] = to;
            Some(Change::ChecksumBroken { from, to })
        }
        Action::ChecksumRecompute { layout } => {
            let data = work.data_mut();
            let at = usize::from(layout.byte);
            let from = *data.get(at)?;
            let to = layout.compute(data);
            data[at] = to;
            Some(Change::ChecksumRecomputed { from, to })
        }
        Action::Cut
        | Action::Drop
        | Action::Loss { .. }
        | Action::BurstLoss { .. }
        | Action::Delay { .. }
        | Action::Duplicate { .. }
        | Action::Inject(_) => None,
    }
}
