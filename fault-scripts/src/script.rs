//! The checked form of a fault script: what [`crate::parse()`] returns and the engine runs.
//!
//! Everything here is resolved: message names are ids, signal names are layouts,
//! durations are exact, so the engine never looks anything up by name.

use std::time::Duration;

use can_port::CanFrame;

use crate::e2e::{ChecksumLayout, CounterLayout};
use crate::signal::SignalRef;

/// The direction a frame travels through the gateway.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// Received on branch B1, sent on B2.
    B1ToB2,
    /// Received on branch B2, sent on B1.
    B2ToB1,
}

impl Direction {
    /// The script spelling: `B1->B2` or `B2->B1`.
    pub fn name(self) -> &'static str {
        match self {
            Direction::B1ToB2 => "B1->B2",
            Direction::B2ToB1 => "B2->B1",
        }
    }

    /// Both directions, in the order of per-direction arrays (index 0: B1->B2).
    pub const ALL: [Direction; 2] = [Direction::B1ToB2, Direction::B2ToB1];

    /// The index of per-direction arrays: 0 for B1->B2, 1 for B2->B1.
    pub fn index(self) -> usize {
        match self {
            Direction::B1ToB2 => 0,
            Direction::B2ToB1 => 1,
        }
    }

    /// The other direction.
    pub fn reverse(self) -> Self {
        match self {
            Direction::B1ToB2 => Direction::B2ToB1,
            Direction::B2ToB1 => Direction::B1ToB2,
        }
    }
}

impl core::fmt::Display for Direction {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// The directions a fault applies to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Directions {
    /// Only frames from B1 to B2.
    B1ToB2,
    /// Only frames from B2 to B1.
    B2ToB1,
    /// Both ways.
    Both,
}

impl Directions {
    /// Whether frames travelling `d` are affected.
    pub fn contains(self, d: Direction) -> bool {
        match self {
            Directions::Both => true,
            Directions::B1ToB2 => d == Direction::B1ToB2,
            Directions::B2ToB1 => d == Direction::B2ToB1,
        }
    }

    /// Whether some direction is in both sets.
    pub fn overlaps(self, other: Directions) -> bool {
        [Direction::B1ToB2, Direction::B2ToB1]
            .into_iter()
            .any(|d| self.contains(d) && other.contains(d))
    }
}

/// Flag bit marking an extended id in a frame key: the DBC file format's bit 31, so
/// a key compares directly with a DBC message id.
pub const EXTENDED_KEY_FLAG: u32 = dbc::MessageId::EXTENDED_FLAG;

/// A frame's id as one number: the raw id, with bit 31 set for extended ids.
#[inline]
pub fn frame_key(frame: &CanFrame) -> u32 {
    frame.raw_id()
        | if frame.is_extended() {
            EXTENDED_KEY_FLAG
        } else {
            0
        }
}

/// One id selector: a frame key matches when `key & mask == value`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IdMatch {
    /// The id bits to compare (already masked), bit 31 for extended.
    pub value: u32,
    /// Which bits are compared; bit 31 is always compared so formats never mix.
    pub mask: u32,
}

impl IdMatch {
    /// Exactly one id.
    pub fn exact(key: u32) -> Self {
        IdMatch {
            value: key,
            mask: u32::MAX,
        }
    }

    /// Whether the frame key matches.
    #[inline]
    pub fn matches(&self, key: u32) -> bool {
        key & self.mask == self.value
    }
}

/// Which frames a fault looks at; an empty list selects every frame.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Targets {
    /// Any of these selects the frame.
    pub ids: Vec<IdMatch>,
}

impl Targets {
    /// Whether a frame with this key is selected.
    #[inline]
    pub fn matches(&self, key: u32) -> bool {
        self.ids.is_empty() || self.ids.iter().any(|m| m.matches(key))
    }

    /// Whether some frame could be selected by both (conservative: true when unsure).
    pub fn overlaps(&self, other: &Targets) -> bool {
        if self.ids.is_empty() || other.ids.is_empty() {
            return true;
        }
        self.ids.iter().any(|a| {
            other.ids.iter().any(|b| {
                let common = a.mask & b.mask;
                a.value & common == b.value & common
            })
        })
    }
}

/// AND / OR / XOR / SET, as the kernel's can-gw modifies frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BitOp {
    /// `x & v`.
    And,
    /// `x | v`.
    Or,
    /// `x ^ v`.
    Xor,
    /// `v`.
    Set,
}

impl BitOp {
    /// Applies the operation.
    #[inline]
    pub fn apply(self, x: u32, v: u32) -> u32 {
        match self {
            BitOp::And => x & v,
            BitOp::Or => x | v,
            BitOp::Xor => x ^ v,
            BitOp::Set => v,
        }
    }

    /// The script spelling.
    pub fn name(self) -> &'static str {
        match self {
            BitOp::And => "and",
            BitOp::Or => "or",
            BitOp::Xor => "xor",
            BitOp::Set => "set",
        }
    }
}

/// The shape of a delay's random part.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JitterDistribution {
    /// Uniform in `[0, jitter]`.
    Uniform,
    /// `|N(0, jitter)|`: mostly small, sometimes large.
    Normal,
    /// Exponential with mean `jitter` (queueing behind a busy bus).
    Exponential,
}

/// What a signal-level fault does to the decoded value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SignalChange {
    /// Replace by this physical value.
    Set(f64),
    /// Add this physical offset.
    Offset(f64),
    /// Multiply the physical value.
    Scale(f64),
    /// Keep the raw value seen just before the fault became active.
    Freeze,
    /// Add normal noise with this standard deviation (physical units).
    Noise(f64),
    /// Write this raw value (the signal's invalid / "not available" code).
    Invalid(u64),
}

/// What a counter fault does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CounterChange {
    /// Repeat the last value seen before the fault became active.
    Freeze,
    /// Each affected frame advances the counter `n` more (cumulative gap).
    Skip(u32),
    /// A constant shift of the counter by `n`.
    Offset(u32),
}

/// A frame the engine sends on its own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Injection {
    /// The frame sent (spoofed message or babble).
    pub frame: CanFrame,
    /// `None`: once at the start of each active window; else at this period while active.
    pub period: Option<Duration>,
    /// An alive counter advanced by one on each injected frame (from its value in
    /// `frame`), so the spoof passes a receiver's E2E counter check.
    pub counter: Option<CounterLayout>,
    /// A checksum recomputed on each injected frame (after the counter).
    pub checksum: Option<ChecksumLayout>,
}

/// What a fault does to a selected frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Connector disconnection: every frame in the direction is lost.
    Cut,
    /// Selected messages are lost.
    Drop,
    /// Each selected frame is lost with this probability.
    Loss {
        /// Probability of losing a frame.
        probability: f64,
    },
    /// Gilbert-Elliott burst loss: a two-state chain stepped once per selected frame.
    BurstLoss {
        /// Probability of moving from the good to the bad state.
        enter_burst: f64,
        /// Probability of moving from the bad to the good state.
        leave_burst: f64,
        /// Loss probability in the bad state.
        loss_in_burst: f64,
        /// Loss probability in the good state.
        loss_outside_burst: f64,
    },
    /// Hold frames back: `delay` plus a random part; unequal delays reorder frames.
    Delay {
        /// Fixed part.
        delay: Duration,
        /// Scale of the random part.
        jitter: Duration,
        /// Shape of the random part.
        distribution: JitterDistribution,
    },
    /// Send extra copies.
    Duplicate {
        /// Extra copies (1..=4).
        copies: u8,
        /// Gap between copies (zero: back to back).
        spacing: Duration,
    },
    /// Flip `count` distinct random payload bits.
    FlipRandomBits {
        /// How many bits.
        count: u8,
    },
    /// Flip given payload bits (bit i is bit i % 8 of byte i / 8).
    FlipBits {
        /// Bit positions.
        bits: Vec<u16>,
    },
    /// AND/OR/XOR/SET payload bytes starting at `byte`.
    Bytes {
        /// The operation.
        op: BitOp,
        /// First byte.
        byte: u8,
        /// Operands for consecutive bytes.
        values: Vec<u8>,
    },
    /// AND/OR/XOR/SET the data length code (FD: the 4-bit code).
    Dlc {
        /// The operation.
        op: BitOp,
        /// Operand.
        value: u8,
    },
    /// AND/OR/XOR/SET the identifier (format kept, result masked to 11 or 29 bits).
    Id {
        /// The operation.
        op: BitOp,
        /// Operand.
        value: u32,
    },
    /// Change a signal through the DBC.
    Signal {
        /// Which signal.
        signal: SignalRef,
        /// How.
        change: SignalChange,
    },
    /// Disturb an alive counter.
    Counter {
        /// Where the counter is.
        counter: CounterLayout,
        /// How.
        change: CounterChange,
    },
    /// Make the checksum wrong: correct value XOR `xor` (non-zero).
    ChecksumBreak {
        /// The checksum location and algorithm.
        layout: ChecksumLayout,
        /// XOR applied to the correct checksum.
        xor: u8,
    },
    /// Make the checksum right again (after earlier faults changed the payload).
    ChecksumRecompute {
        /// The checksum location and algorithm.
        layout: ChecksumLayout,
    },
    /// Send frames on the destination branch of the fault's direction.
    Inject(Injection),
}

impl Action {
    /// The script spelling of the action.
    pub fn name(&self) -> &'static str {
        match self {
            Action::Cut => "cut",
            Action::Drop => "drop",
            Action::Loss { .. } => "loss",
            Action::BurstLoss { .. } => "burst_loss",
            Action::Delay { .. } => "delay",
            Action::Duplicate { .. } => "duplicate",
            Action::FlipRandomBits { .. } | Action::FlipBits { .. } => "flip_bits",
            Action::Bytes { .. } => "bytes",
            Action::Dlc { .. } => "dlc",
            Action::Id { .. } => "id",
            Action::Signal { change, .. } => match change {
                SignalChange::Set(_) => "signal_set",
                SignalChange::Offset(_) => "signal_offset",
                SignalChange::Scale(_) => "signal_scale",
                SignalChange::Freeze => "signal_freeze",
                SignalChange::Noise(_) => "signal_noise",
                SignalChange::Invalid(_) => "signal_invalid",
            },
            Action::Counter { change, .. } => match change {
                CounterChange::Freeze => "counter_freeze",
                CounterChange::Skip(_) => "counter_skip",
                CounterChange::Offset(_) => "counter_offset",
            },
            Action::ChecksumBreak { .. } => "checksum_break",
            Action::ChecksumRecompute { .. } => "checksum_recompute",
            Action::Inject(_) => "inject",
        }
    }
}

/// A time window: `[start, start + duration)`, optionally repeated every `period`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// Start, relative to the run start.
    pub start: Duration,
    /// Length; `None` is "until the end of the run".
    pub duration: Option<Duration>,
    /// Repetition: period and number of occurrences (`None`: unbounded).
    pub repeat: Option<(Duration, Option<u32>)>,
}

impl Window {
    /// Always active.
    pub const ALWAYS: Window = Window {
        start: Duration::ZERO,
        duration: None,
        repeat: None,
    };

    /// Whether `t` is inside an occurrence.
    #[inline]
    pub fn contains(&self, t: Duration) -> bool {
        if t < self.start {
            return false;
        }
        let Some(duration) = self.duration else {
            return true;
        };
        let since = t - self.start;
        match self.repeat {
            None => since < duration,
            Some((period, count)) => {
                let period_ns = period.as_nanos();
                let since_ns = since.as_nanos();
                let k = since_ns / period_ns;
                if count.is_some_and(|c| k >= u128::from(c)) {
                    return false;
                }
                since_ns - k * period_ns < duration.as_nanos()
            }
        }
    }

    /// The start of the first occurrence that is still running or begins at or after `t`:
    /// returns `t` itself when `t` is inside an occurrence.
    pub fn next_active_at(&self, t: Duration) -> Option<Duration> {
        if self.contains(t) {
            return Some(t);
        }
        if t < self.start {
            return Some(self.start);
        }
        let (period, count) = self.repeat?;
        let since = (t - self.start).as_nanos();
        let k = since / period.as_nanos() + 1;
        if count.is_some_and(|c| k >= u128::from(c)) {
            return None;
        }
        let ns = self.start.as_nanos() + k * period.as_nanos();
        u64::try_from(ns).ok().map(Duration::from_nanos)
    }

    /// The start of occurrence `k` (for injections that fire once per occurrence).
    pub fn occurrence_start(&self, k: u64) -> Option<Duration> {
        match self.repeat {
            None => (k == 0).then_some(self.start),
            Some((period, count)) => {
                if count.is_some_and(|c| k >= u64::from(c)) {
                    return None;
                }
                let ns = self.start.as_nanos() + u128::from(k) * period.as_nanos();
                u64::try_from(ns).ok().map(Duration::from_nanos)
            }
        }
    }

    /// Whether the two windows are both active at some instant (checked exactly for
    /// up to 10 000 occurrences of `self`).
    pub fn overlaps(&self, other: &Window) -> bool {
        let (a_period, a_count) = match self.repeat {
            Some((p, c)) if self.duration.is_some() => {
                (p.as_nanos(), c.map_or(10_000, |c| c.min(10_000)))
            }
            _ => (1, 1),
        };
        for k in 0..u128::from(a_count) {
            let a0 = self.start.as_nanos() + k * a_period;
            let a1 = self.duration.map(|d| a0 + d.as_nanos());
            if other.intersects(a0, a1) {
                return true;
            }
        }
        false
    }

    /// Whether some occurrence intersects `[a0, a1)` (a1 `None`: unbounded).
    fn intersects(&self, a0: u128, a1: Option<u128>) -> bool {
        let s = self.start.as_nanos();
        let Some(d) = self.duration.map(|d| d.as_nanos()) else {
            return a1.is_none_or(|a1| a1 > s);
        };
        if d == 0 {
            return false;
        }
        match self.repeat {
            None => s < a1.unwrap_or(u128::MAX) && s + d > a0,
            Some((p, count)) => {
                let p = p.as_nanos();
                // First occurrence k whose end s + k p + d is after a0.
                let k = if s + d > a0 { 0 } else { (a0 - s - d) / p + 1 };
                if count.is_some_and(|c| k >= u128::from(c)) {
                    return false;
                }
                s + k * p < a1.unwrap_or(u128::MAX)
            }
        }
    }
}

/// A condition on a decoded signal, observed on frames as they arrive at the gateway.
#[derive(Debug, Clone, PartialEq)]
pub struct Condition {
    /// The observed signal.
    pub signal: SignalRef,
    /// True while the last value is above this.
    pub above: Option<f64>,
    /// True while the last value is below this.
    pub below: Option<f64>,
}

impl Condition {
    /// Whether a value satisfies the condition.
    #[inline]
    pub fn holds(&self, value: f64) -> bool {
        self.above.is_none_or(|a| value > a) && self.below.is_none_or(|b| value < b)
    }
}

/// When a fault acts: all given parts must hold.
#[derive(Debug, Clone, PartialEq)]
pub struct Trigger {
    /// Time window (default: the whole run).
    pub window: Window,
    /// Signal condition.
    pub condition: Option<Condition>,
    /// Act on every n-th selected frame inside the window (1: every frame).
    pub every_nth: u32,
}

/// One checked fault.
#[derive(Debug, Clone, PartialEq)]
pub struct Fault {
    /// Unique name; keys the fault's random stream and names it in logs.
    pub name: String,
    /// Line of its `[[fault]]` header.
    pub line: u32,
    /// Directions affected.
    pub directions: Directions,
    /// Frames selected.
    pub targets: Targets,
    /// What happens.
    pub action: Action,
    /// When.
    pub trigger: Trigger,
}

/// A checked script.
#[derive(Debug, Clone, PartialEq)]
pub struct Script {
    /// Language version (1).
    pub version: u32,
    /// Seed of the random streams (a campaign may override it per run).
    pub seed: u64,
    /// Faults in script order; they apply to a frame in this order.
    pub faults: Vec<Fault>,
}

impl Script {
    /// A script with no faults: the gateway passes everything through.
    pub fn empty() -> Self {
        Script {
            version: 1,
            seed: 0,
            faults: Vec::new(),
        }
    }

    /// The fault with this name.
    pub fn fault(&self, name: &str) -> Option<&Fault> {
        self.faults.iter().find(|f| f.name == name)
    }

    /// The fault with this name, to change (a campaign moves its window per run).
    pub fn fault_mut(&mut self, name: &str) -> Option<&mut Fault> {
        self.faults.iter_mut().find(|f| f.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn repeated_window_is_half_open() {
        let w = Window {
            start: ms(100),
            duration: Some(ms(10)),
            repeat: Some((ms(50), Some(2))),
        };
        assert!(!w.contains(ms(99)));
        assert!(w.contains(ms(100)));
        assert!(w.contains(Duration::from_nanos(109_999_999)));
        assert!(!w.contains(ms(110)));
        assert!(w.contains(ms(150)));
        assert!(!w.contains(ms(200)));
        assert_eq!(w.next_active_at(ms(120)), Some(ms(150)));
        assert_eq!(w.next_active_at(ms(160)), None);
        assert_eq!(w.occurrence_start(1), Some(ms(150)));
        assert_eq!(w.occurrence_start(2), None);
    }

    #[test]
    fn window_overlap() {
        let a = Window {
            start: ms(100),
            duration: Some(ms(10)),
            repeat: None,
        };
        let b = Window {
            start: ms(110),
            duration: Some(ms(10)),
            repeat: None,
        };
        assert!(!a.overlaps(&b));
        assert!(!b.overlaps(&a));
        let c = Window {
            start: ms(0),
            duration: Some(ms(1)),
            repeat: Some((ms(27), None)),
        };
        // Occurrence k=4 is [108, 109): inside a.
        assert!(c.overlaps(&a));
        assert!(a.overlaps(&c));
        assert!(Window::ALWAYS.overlaps(&b));
    }
}
