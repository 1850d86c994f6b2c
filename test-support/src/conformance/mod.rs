//! The conformance suite of the [`CanPort`] contract (written in [`can_port::port`]),
//! once, generic over the backend.
//!
//! A backend comes to the suite as a [`Harness`]: how to open two ports on one fresh
//! bus (a sender and a receiver), a port with own-frame echo, how to make the bus
//! report an event, and how to let time pass (virtual time jumps, wall time sleeps),
//! with the [`Capabilities`] that decide what the suite expects (FD or classic only,
//! how the transmit queue fills, how long delivery may take). [`run`] runs every
//! check of [`checks`] against it and panics with every failure; each check can also
//! be run alone.
//!
//! The checks test behaviour, not that calls return: frames of a burst arrive in
//! send order and bit-exact (classic 0..=8 bytes, remote frames with their DLC,
//! every FD length with BRS/ESI, standard and extended ids); FD frames are refused
//! with `Unsupported` where FD is not offered; a port does not see its own frames
//! unless it asked to; timestamps never decrease and lie between the send and the
//! receive on the clock's epoch axis; every `try_send` of a flood is accepted or
//! refused (never blocking), the refusals are counted, and every accepted frame is
//! received or counted as dropped by the receiver; bus events arrive in order,
//! counted as events; after every call each port's counters equal what its calls
//! returned.
//!
//! A check the harness cannot offer (no own-echo option, no way to raise a bus
//! event) is reported as not offered in the [`Report`], never as passed: the test
//! asserts the list it expects with [`Report::assert_not_offered`].
//!
//! Harnesses for the backends of `can-port` are in [`harness`]. A new backend (a
//! real controller, SocketCAN on emulated SJA1000s with a 10-frame qdisc and bit
//! timing) is one more harness: [`harness::SocketCanHarness::new`] with its two
//! interfaces and its [`Capabilities`] (`fd: false`, [`TxQueue::Fills`]), or a
//! [`Harness`] of its own.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::time::Duration;

use can_port::{BusEvent, CanPort};

mod checks;
pub mod harness;
mod tracked;

pub use checks::{
    burst_keeps_send_order, bus_events_arrive_in_order_and_are_counted,
    classic_frames_are_bit_exact, fd_frames_are_bit_exact_or_refused,
    full_queue_is_refused_counted_and_loses_nothing, own_echo_returns_own_frames_in_order,
    own_frames_are_not_echoed_by_default, remote_frames_keep_their_dlc,
    timestamps_are_monotonic_and_on_the_epoch_axis,
};

/// A backend under test.
///
/// Ports come in pairs on a fresh, quiet bus: what the first (the sender) sends the
/// second (the receiver) receives, and the other way round. Both are opened with the
/// backend's defaults, own-frame echo off. Time is the harness's: [`Harness::now`] is
/// on the axis of the ports' timestamps (the epoch they were opened with), and
/// [`Harness::pass`] lets it move on (a simulated bus jumps; a wall clock sleeps).
pub trait Harness {
    /// The port type of the backend.
    type Port: CanPort;

    /// What is under test, for messages (e.g. `SocketCAN vcan0 (FD socket)`).
    fn name(&self) -> String;

    /// What the backend offers and how its time behaves.
    fn capabilities(&self) -> Capabilities;

    /// Two ports on a fresh bus: `(sender, receiver)`. Panics (failing the check)
    /// when the backend cannot be opened, naming what is missing.
    fn open_pair(&mut self) -> (Self::Port, Self::Port);

    /// A port with own-frame echo on (`recv_own_msgs` or the backend's equivalent),
    /// on the bus of the last pair or a bus of its own; `None` when the backend has
    /// no such option.
    fn open_echoing(&mut self) -> Option<Self::Port>;

    /// Makes the bus of the last pair report `event` to its receiver (the sender may
    /// see it too). `sender` is that pair's sender, for backends where the event comes
    /// from the peer. Returns `false` when the harness has no way to raise an event.
    fn inject_event(&mut self, sender: &mut Self::Port, event: &BusEvent) -> bool;

    /// The current time on the ports' timestamp axis.
    fn now(&self) -> Duration;

    /// Lets `d` pass: frames due by then are delivered.
    fn pass(&mut self, d: Duration);
}

/// What a backend offers, and the time scales the suite waits on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Capabilities {
    /// The ports carry CAN FD frames. When false, the suite checks that every FD
    /// frame is refused with `SendError::Unsupported` and that nothing is sent.
    pub fd: bool,
    /// How the transmit queue fills under a flood.
    pub tx_queue: TxQueue,
    /// How much earlier than the send a timestamp may be (the error of converting a
    /// kernel stamp; zero for virtual time).
    pub timestamp_slack: Duration,
    /// Longest wait, on the harness's time, for a frame that should arrive.
    pub delivery_timeout: Duration,
    /// How long without traffic means nothing more is coming.
    pub quiet: Duration,
    /// The step of the suite's polling loops (how much time one `pass` lets go by).
    pub poll_step: Duration,
    /// Time let pass between the frames of a burst (zero: back to back). A bus
    /// emulated without bit timing (qemu's) hands a burst over faster than a real bus
    /// would, and the receiving controller's small FIFO overflows; the gap gives the
    /// bus a real bus's pace. The flood of the queue check is never paced.
    pub send_gap: Duration,
    /// The backend carries remote frames whole. qemu's emulated SJA1000 does not: after
    /// a remote frame with a DLC above 0 its receive FIFO reads garbled frames and then
    /// only overruns (seen in the hwcan VM); the remote check is then not offered and
    /// bursts leave remote frames out.
    pub remote: bool,
    /// The receiving controller reports frames its own FIFO lost as a bus event
    /// (`ControllerFlags::RX_OVERFLOW`) rather than in `rx_dropped`: under a flood such
    /// an event stands for the frames that are missing.
    pub reports_overflow: bool,
}

impl Capabilities {
    /// Virtual time: no slack, delivery within 1 s of bus time, 20 ms of quiet,
    /// 50 µs steps.
    pub fn virtual_time(fd: bool, tx_queue: TxQueue) -> Self {
        Self {
            fd,
            tx_queue,
            timestamp_slack: Duration::ZERO,
            delivery_timeout: Duration::from_secs(1),
            quiet: Duration::from_millis(20),
            poll_step: Duration::from_micros(50),
            send_gap: Duration::ZERO,
            remote: true,
            reports_overflow: false,
        }
    }

    /// Wall time (kernel sockets): 1 ms of timestamp slack, delivery within 2 s,
    /// 100 ms of quiet, 500 µs steps.
    pub fn wall_time(fd: bool, tx_queue: TxQueue) -> Self {
        Self {
            fd,
            tx_queue,
            timestamp_slack: Duration::from_millis(1),
            delivery_timeout: Duration::from_secs(2),
            quiet: Duration::from_millis(100),
            poll_step: Duration::from_micros(500),
            send_gap: Duration::ZERO,
            remote: true,
            reports_overflow: false,
        }
    }
}

/// How a backend's transmit queue behaves when frames are sent back to back while no
/// time passes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TxQueue {
    /// Exactly this many frames are accepted, then every send is `QueueFull` (the
    /// simulated bus, whose queue does not drain while time stands still).
    Exact(usize),
    /// A flood of `flood` frames sees at least one `QueueFull` (a real controller:
    /// its qdisc fills faster than the bus drains it).
    Fills {
        /// Frames in the flood.
        flood: usize,
    },
    /// The queue drains about as fast as it fills (vcan, loopback, which hand frames
    /// over at once): a flood of `flood` frames may or may not be refused; each frame
    /// is still either accepted or refused, and the receiver's drops are counted.
    MayFill {
        /// Frames in the flood.
        flood: usize,
    },
}

/// What a check found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// The backend did what the contract says (a failure panics instead).
    Passed,
    /// The harness cannot offer what the check needs; the reason.
    NotOffered(&'static str),
}

/// One check of the suite.
pub struct Check<H: Harness> {
    /// Its name (the function's).
    pub name: &'static str,
    /// The check: panics on a violation of the contract.
    pub run: fn(&mut H) -> Outcome,
}

/// Every check of the suite, in the order [`run`] runs them.
pub fn checks<H: Harness>() -> Vec<Check<H>> {
    macro_rules! list {
        ($($check:ident),* $(,)?) => {
            vec![$(Check { name: stringify!($check), run: $check::<H> }),*]
        };
    }
    list![
        burst_keeps_send_order,
        classic_frames_are_bit_exact,
        remote_frames_keep_their_dlc,
        fd_frames_are_bit_exact_or_refused,
        own_frames_are_not_echoed_by_default,
        own_echo_returns_own_frames_in_order,
        timestamps_are_monotonic_and_on_the_epoch_axis,
        full_queue_is_refused_counted_and_loses_nothing,
        bus_events_arrive_in_order_and_are_counted,
    ]
}

/// What [`run`] did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Report {
    /// The harness's name.
    pub harness: String,
    /// The checks that passed.
    pub passed: Vec<&'static str>,
    /// The checks the harness could not offer, with why.
    pub not_offered: Vec<(&'static str, &'static str)>,
}

impl Report {
    /// Panics unless exactly the checks named in `expected` were not offered: a
    /// backend that silently stops offering something fails its test.
    pub fn assert_not_offered(&self, expected: &[&str]) {
        let got: Vec<&str> = self.not_offered.iter().map(|(name, _)| *name).collect();
        assert_eq!(
            got, expected,
            "{}: checks not offered {:?}, expected {expected:?}",
            self.harness, self.not_offered
        );
    }
}

/// Runs every check against `harness`, all of them even when one fails; then panics
/// listing every failed check with its message, or returns what passed and what was
/// not offered.
pub fn run<H: Harness>(harness: &mut H) -> Report {
    run_without(harness, &[])
}

/// [`run`] but for the checks named in `left_out`, each with the reason (an emulated
/// device's known defect, stated where it is seen); they are reported as not offered.
pub fn run_without<H: Harness>(
    harness: &mut H,
    left_out: &[(&'static str, &'static str)],
) -> Report {
    let name = harness.name();
    let mut report = Report {
        harness: name.clone(),
        passed: Vec::new(),
        not_offered: Vec::new(),
    };
    let mut failures = Vec::new();
    let all = checks::<H>();
    let total = all.len();
    for check in all {
        if let Some((_, why)) = left_out.iter().find(|(n, _)| *n == check.name) {
            report.not_offered.push((check.name, why));
            continue;
        }
        // A failed check leaves its ports to be dropped; the next one opens its own.
        match catch_unwind(AssertUnwindSafe(|| (check.run)(harness))) {
            Ok(Outcome::Passed) => report.passed.push(check.name),
            Ok(Outcome::NotOffered(why)) => report.not_offered.push((check.name, why)),
            Err(payload) => {
                let message = payload
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_else(|| "a panic without a message".into());
                failures.push(format!("{}: {message}", check.name));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{name}: {} of {total} conformance checks failed:\n  {}",
        failures.len(),
        failures.join("\n  ")
    );
    report
}
