//! [`PollClock`]: wall time whose waits end early when a watched descriptor becomes
//! readable, for event-driven loops on SocketCAN (the gateway).

use core::time::Duration;
use std::os::fd::{AsRawFd, RawFd};

use crate::clock::{Clock, MonotonicEpoch, Ready, WallClock};

/// Most descriptors one clock watches (the gateway watches two).
pub const MAX_WATCHED: usize = 8;

/// Wall time on `CLOCK_MONOTONIC`; [`Clock::wait_for_input`] blocks in `ppoll(2)` on
/// the watched descriptors, so it returns as soon as a frame arrives (or at the
/// deadline), and says which descriptors are readable. `sleep_until` is the
/// [`WallClock`]'s absolute sleep.
///
/// The wait's timeout is measured from the last `now()` reading instead of a fresh
/// one: where the clocksource is slow (HPET in a VM: one read costs tens of us, several
/// times the rest of a gateway step) a read per wait would be the largest cost of a
/// forwarded frame. The price is waking late by the run time of the work between the
/// two, which a loop's lateness statistics show.
#[derive(Debug)]
pub struct PollClock {
    wall: WallClock,
    fds: [RawFd; MAX_WATCHED],
    count: usize,
    last_now: std::cell::Cell<Duration>,
}

impl PollClock {
    /// A clock on `epoch` watching `ports` (at most [`MAX_WATCHED`]; the rest are not
    /// watched and always reported readable). Bit `i` of a [`Ready`] is `ports[i]`.
    ///
    /// Only the descriptor numbers are kept: the clock polls them for readiness and
    /// never reads, so the ports keep sole use of their sockets. The caller keeps the
    /// ports open for as long as it waits on this clock.
    pub fn new(epoch: MonotonicEpoch, ports: &[&dyn AsRawFd]) -> Self {
        let mut fds = [-1; MAX_WATCHED];
        let count = ports.len().min(MAX_WATCHED);
        for (slot, port) in fds.iter_mut().zip(ports) {
            *slot = port.as_raw_fd();
        }
        PollClock {
            wall: WallClock::with_epoch(epoch),
            fds,
            count,
            last_now: std::cell::Cell::new(Duration::ZERO),
        }
    }

    /// The epoch.
    pub fn epoch(&self) -> MonotonicEpoch {
        self.wall.epoch()
    }
}

impl Clock for PollClock {
    fn now(&self) -> Duration {
        let now = self.wall.now();
        self.last_now.set(now);
        now
    }

    fn sleep_until(&mut self, deadline: Duration) {
        self.wall.sleep_until(deadline);
    }

    fn wait_for_input(&mut self, deadline: Duration) -> Ready {
        let now = self.last_now.get();
        let wait = deadline.saturating_sub(now);
        let mut ready = wait_readable(&self.fds[..self.count], wait);
        // Descriptors past MAX_WATCHED are not watched: always worth a read.
        ready |= !0u32 << self.count.min(31);
        Ready::from_bits(ready)
    }
}

/// Blocks in ppoll(2) until one of `fds` is readable or `wait` has passed; bit `i` says
/// whether `fds[i]` may be read. POLLERR and POLLHUP count as readable so the port
/// reports what went wrong; on an error (EINTR) nothing is known, so all are. A zero
/// `wait` only polls.
fn wait_readable(fds: &[RawFd], wait: Duration) -> u32 {
    let timeout = libc::timespec {
        tv_sec: libc::time_t::try_from(wait.as_secs()).unwrap_or(libc::time_t::MAX),
        tv_nsec: wait.subsec_nanos().into(),
    };
    let mut polled = [libc::pollfd {
        fd: -1,
        events: libc::POLLIN,
        revents: 0,
    }; MAX_WATCHED];
    for (p, &fd) in polled.iter_mut().zip(fds) {
        p.fd = fd;
    }
    let n = fds.len().min(MAX_WATCHED);
    // SAFETY: `polled` holds `n` valid pollfd entries, `timeout` is a valid timespec,
    // and a null signal mask keeps the thread's.
    let rc = unsafe {
        libc::ppoll(
            polled.as_mut_ptr(),
            n as libc::nfds_t,
            &timeout,
            core::ptr::null(),
        )
    };
    if rc < 0 {
        return u32::MAX;
    }
    polled[..n]
        .iter()
        .enumerate()
        .filter(|(_, p)| p.revents != 0)
        .fold(0, |m, (i, _)| m | 1 << i)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write as _;

    #[test]
    fn the_wait_ends_on_the_descriptor_that_becomes_readable() {
        // Pipes stand in for the two CAN sockets: the wait only needs descriptors.
        let (r1, w1) = std::io::pipe().unwrap();
        let (r2, mut w2) = std::io::pipe().unwrap();
        let mut clock = PollClock::new(MonotonicEpoch::now(), &[&r1, &r2]);
        let (a, b) = (0, 1);
        // Nothing written: the wait runs to its deadline and reports both empty.
        let t0 = clock.now();
        let ready = clock.wait_for_input(t0 + Duration::from_millis(20));
        assert!(clock.now() >= t0 + Duration::from_millis(20));
        assert!(!ready.contains(a) && !ready.contains(b));
        // A byte written to the second pipe while the clock waits (deadline a minute
        // away) ends the wait, and only that one is reported readable.
        let writer = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(50));
            w2.write_all(b"x").unwrap();
            w2
        });
        let t0 = clock.now();
        let ready = clock.wait_for_input(t0 + Duration::from_secs(60));
        let waited = clock.now() - t0;
        let _w2 = writer.join().unwrap();
        assert!(waited < Duration::from_secs(30), "woke after {waited:?}");
        assert!(!ready.contains(a) && ready.contains(b));
        // A closed writer (POLLHUP) counts as readable: the port gets to report it.
        drop(w1);
        let t0 = clock.now();
        let ready = clock.wait_for_input(t0 + Duration::from_secs(60));
        assert!(ready.contains(a) && ready.contains(b));
        // Ports beyond those watched always may be read.
        assert!(ready.contains(2) && ready.contains(40));
    }
}
