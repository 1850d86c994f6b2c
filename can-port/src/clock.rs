//! Clocks: time is a [`Duration`] since the run's start (the clock's epoch).
//!
//! [`WallClock`] reads `CLOCK_MONOTONIC` and sleeps to absolute deadlines, so a
//! periodic loop does not drift by its own run time. [`VirtualClock`] jumps to the
//! deadline at once; [`SimClock`] is a virtual clock that also advances a
//! [`crate::SimBus`] to every deadline, so a loop written against [`Clock`] drives the
//! simulated network without knowing it. Model, ECU and gateway code never read a
//! clock: the loop passes `now` in.

use core::time::Duration;

use crate::sim::SimBus;

/// A source of "now" and a way to wait for a deadline.
pub trait Clock {
    /// Time since the epoch.
    fn now(&self) -> Duration;

    /// Returns once `now() >= deadline` (at once when the deadline is past).
    fn sleep_until(&mut self, deadline: Duration);

    /// Waits until `deadline`, or earlier when a port the clock watches may have input
    /// (a clock that watches descriptors: [`crate::PollClock`]); says which watched
    /// ports may be read. A clock that watches nothing sleeps to the deadline and
    /// answers [`Ready::ALL`]: read every port. Event-driven loops (the gateway) are
    /// written against this, so the same loop blocks on the sockets in wall time and
    /// steps the simulated buses in virtual time.
    fn wait_for_input(&mut self, deadline: Duration) -> Ready {
        self.sleep_until(deadline);
        Ready::ALL
    }
}

/// Which of the ports a clock watches may have input after a
/// [`Clock::wait_for_input`]: bit `i` for the `i`-th watched port.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ready(u32);

impl Ready {
    /// Every port may have input (nothing is known).
    pub const ALL: Ready = Ready(u32::MAX);
    /// No port has input (the wait ran to its deadline).
    pub const NONE: Ready = Ready(0);

    /// From a bit mask (bit `i`: port `i`).
    pub fn from_bits(bits: u32) -> Self {
        Ready(bits)
    }

    /// Whether port `i` may have input (ports beyond 31 always may).
    pub fn contains(self, i: usize) -> bool {
        i >= 32 || self.0 & (1 << i) != 0
    }
}

impl<C: Clock + ?Sized> Clock for Box<C> {
    fn now(&self) -> Duration {
        (**self).now()
    }
    fn sleep_until(&mut self, deadline: Duration) {
        (**self).sleep_until(deadline)
    }
    fn wait_for_input(&mut self, deadline: Duration) -> Ready {
        (**self).wait_for_input(deadline)
    }
}

impl<C: Clock + ?Sized> Clock for &mut C {
    fn now(&self) -> Duration {
        (**self).now()
    }
    fn sleep_until(&mut self, deadline: Duration) {
        (**self).sleep_until(deadline)
    }
    fn wait_for_input(&mut self, deadline: Duration) -> Ready {
        (**self).wait_for_input(deadline)
    }
}

/// A `CLOCK_MONOTONIC` reading, the origin of a run's wall-time axis.
///
/// Ports that timestamp in kernel time (SocketCAN) are given the epoch so their
/// timestamps share the clock's axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct MonotonicEpoch(Duration);

impl MonotonicEpoch {
    /// The current `CLOCK_MONOTONIC` reading.
    pub fn now() -> Self {
        Self(monotonic_now())
    }

    /// `CLOCK_MONOTONIC` time of the epoch (since boot).
    pub fn as_monotonic(&self) -> Duration {
        self.0
    }

    /// Time since the epoch of a `CLOCK_MONOTONIC` reading (zero if before it).
    pub fn since(&self, monotonic: Duration) -> Duration {
        monotonic.saturating_sub(self.0)
    }
}

/// Reads a clock; these clock ids exist on every Linux, so a failure is impossible and
/// reads as zero rather than panicking.
fn read_clock(id: libc::clockid_t) -> Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec.
    let rc = unsafe { libc::clock_gettime(id, &mut ts) };
    if rc != 0 {
        return Duration::ZERO;
    }
    timespec_to_duration(ts)
}

fn timespec_to_duration(ts: libc::timespec) -> Duration {
    Duration::new(
        u64::try_from(ts.tv_sec).unwrap_or(0),
        u32::try_from(ts.tv_nsec).unwrap_or(0).min(999_999_999),
    )
}

fn duration_to_timespec(d: Duration) -> libc::timespec {
    libc::timespec {
        tv_sec: libc::time_t::try_from(d.as_secs()).unwrap_or(libc::time_t::MAX),
        tv_nsec: d.subsec_nanos().into(),
    }
}

/// The current `CLOCK_MONOTONIC` time (since boot).
pub fn monotonic_now() -> Duration {
    read_clock(libc::CLOCK_MONOTONIC)
}

/// The current `CLOCK_REALTIME` time (since 1970).
pub fn realtime_now() -> Duration {
    read_clock(libc::CLOCK_REALTIME)
}

/// A CLOCK_MONOTONIC reading and the CLOCK_REALTIME reading of the same instant:
/// realtime is read before and after, and the pair with the tightest bracket of three
/// tries is kept (its midpoint), so a preemption between the reads does not skew the
/// conversion between the two clocks. Returns `(monotonic, realtime)`.
pub fn clock_pair() -> (Duration, Duration) {
    let mut best: Option<(Duration, Duration, Duration)> = None; // (width, mono, real)
    for _ in 0..3 {
        let before = realtime_now();
        let mono = monotonic_now();
        let after = realtime_now();
        let width = after.saturating_sub(before);
        let real = before + width / 2;
        if best.is_none_or(|(w, _, _)| width < w) {
            best = Some((width, mono, real));
        }
        if width < Duration::from_micros(5) {
            break;
        }
    }
    let (_, mono, real) = best.expect("three tries were made");
    (mono, real)
}

/// Real time on `CLOCK_MONOTONIC`; the epoch is the instant of creation.
#[derive(Debug, Clone)]
pub struct WallClock {
    epoch: MonotonicEpoch,
}

impl WallClock {
    /// A clock whose epoch is now.
    pub fn new() -> Self {
        Self {
            epoch: MonotonicEpoch::now(),
        }
    }

    /// A clock with a given epoch (e.g. shared by several threads of one run).
    pub fn with_epoch(epoch: MonotonicEpoch) -> Self {
        Self { epoch }
    }

    /// The epoch, to hand to ports that timestamp in kernel time.
    pub fn epoch(&self) -> MonotonicEpoch {
        self.epoch
    }

    /// Sets the calling thread's timer slack to 1 ns: the default 50 us would be added
    /// to every wait of a loop that sleeps to absolute deadlines (the plant loop, the
    /// gateway). Linux only; elsewhere it does nothing.
    pub fn set_fine_timer_slack() {
        #[cfg(target_os = "linux")]
        // SAFETY: PR_SET_TIMERSLACK takes a plain integer.
        unsafe {
            libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
        }
    }
}

impl Default for WallClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for WallClock {
    fn now(&self) -> Duration {
        self.epoch.since(monotonic_now())
    }

    /// `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` to epoch + deadline, retried
    /// on EINTR (a signal does not shorten the sleep).
    fn sleep_until(&mut self, deadline: Duration) {
        let target = duration_to_timespec(self.epoch.as_monotonic().saturating_add(deadline));
        loop {
            // SAFETY: `target` is a valid timespec; the remainder pointer may be null
            // with TIMER_ABSTIME.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &target,
                    core::ptr::null_mut(),
                )
            };
            // clock_nanosleep returns the error number itself, not -1/errno.
            if rc != libc::EINTR {
                return;
            }
        }
    }
}

/// Virtual time: `sleep_until` jumps to the deadline at once. Starts at zero.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct VirtualClock {
    now: Duration,
}

impl VirtualClock {
    /// A clock at time zero.
    pub fn new() -> Self {
        Self::default()
    }

    /// Moves the clock to `t`; time never goes back, so an earlier `t` is ignored.
    pub fn advance_to(&mut self, t: Duration) {
        self.now = self.now.max(t);
    }
}

impl Clock for VirtualClock {
    fn now(&self) -> Duration {
        self.now
    }

    fn sleep_until(&mut self, deadline: Duration) {
        self.advance_to(deadline);
    }
}

/// A virtual clock that advances simulated buses with it: every `sleep_until(t)` runs
/// [`SimBus::advance_to`]`(t)` on each bus (in the order they were given), so frames
/// that end by `t` are delivered before the sleeper wakes. One clock can drive several
/// buses (e.g. the two branches on either side of a gateway).
#[derive(Debug, Clone)]
pub struct SimClock {
    clock: VirtualClock,
    buses: Vec<SimBus>,
}

impl SimClock {
    /// A clock at the bus's current time, driving `bus`.
    pub fn new(bus: SimBus) -> Self {
        Self::for_buses([bus])
    }

    /// A clock at the latest current time of `buses`, driving all of them.
    pub fn for_buses(buses: impl IntoIterator<Item = SimBus>) -> Self {
        let buses: Vec<SimBus> = buses.into_iter().collect();
        let mut clock = VirtualClock::new();
        for bus in &buses {
            clock.advance_to(bus.now());
        }
        Self { clock, buses }
    }

    /// The first bus this clock drives (`None` when it drives none).
    pub fn bus(&self) -> Option<&SimBus> {
        self.buses.first()
    }

    /// All buses this clock drives.
    pub fn buses(&self) -> &[SimBus] {
        &self.buses
    }
}

impl Clock for SimClock {
    fn now(&self) -> Duration {
        self.clock.now()
    }

    fn sleep_until(&mut self, deadline: Duration) {
        self.clock.advance_to(deadline);
        for bus in &self.buses {
            bus.advance_to(self.clock.now());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn virtual_clock_jumps_and_never_goes_back() {
        let mut c = VirtualClock::new();
        assert_eq!(c.now(), Duration::ZERO);
        c.sleep_until(Duration::from_millis(10));
        assert_eq!(c.now(), Duration::from_millis(10));
        c.sleep_until(Duration::from_millis(5));
        assert_eq!(c.now(), Duration::from_millis(10));
    }

    #[test]
    fn wall_clock_sleeps_to_absolute_deadlines() {
        let mut c = WallClock::new();
        let start = c.now();
        assert!(
            start < Duration::from_millis(50),
            "fresh clock reads {start:?}"
        );
        let deadline = start + Duration::from_millis(20);
        c.sleep_until(deadline);
        let woke = c.now();
        assert!(woke >= deadline, "woke at {woke:?} before {deadline:?}");
        // A past deadline returns at once (no relative sleep of the difference).
        c.sleep_until(Duration::ZERO);
        assert!(c.now() >= woke);
    }

    #[test]
    fn timespec_round_trip() {
        let d = Duration::new(12, 345_678_901);
        assert_eq!(timespec_to_duration(duration_to_timespec(d)), d);
        let negative = libc::timespec {
            tv_sec: -1,
            tv_nsec: 0,
        };
        assert_eq!(timespec_to_duration(negative), Duration::ZERO);
    }
}
