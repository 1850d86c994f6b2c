//! Socket plumbing shared by the two kernel-socket backends (SocketCAN and the UDP
//! loopback): one `recvmsg` with its control messages, the conversion of the kernel's
//! receive stamps to the run's time axis, and integer socket options. Allocation-free.

use std::io;
use std::time::Duration;

use crate::clock::{MonotonicEpoch, clock_pair};

/// `SO_RXQ_OVFL`: every received datagram carries the socket's drop count so far.
pub(crate) const SO_RXQ_OVFL: libc::c_int = 40;

/// What came with one datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct RecvMeta {
    /// Bytes written into the buffer.
    pub bytes: usize,
    /// The datagram was longer than the buffer (`MSG_TRUNC`): its tail is lost.
    pub truncated: bool,
    /// `SO_TIMESTAMPNS` kernel receive time, CLOCK_REALTIME since 1970.
    pub stamp: Option<Duration>,
    /// `SO_RXQ_OVFL` count of datagrams this socket dropped before this one was queued.
    pub drops: Option<u32>,
}

/// Control-message buffer, aligned for `cmsghdr`: room for a timespec and a u32 cmsg.
#[repr(C, align(8))]
struct ControlBuffer([u8; 128]);

/// `recvmsg` of one datagram into `buf` (non-blocking), with its receive stamp and the
/// socket's drop count when the socket has those options on.
pub(crate) fn recv_with_meta(fd: libc::c_int, buf: &mut [u8]) -> io::Result<RecvMeta> {
    let mut iov = libc::iovec {
        iov_base: buf.as_mut_ptr().cast(),
        iov_len: buf.len(),
    };
    let mut control = ControlBuffer([0; 128]);
    // SAFETY: msghdr is plain data; all-zero is a valid (empty) value.
    let mut msg: libc::msghdr = unsafe { core::mem::zeroed() };
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control.0.as_mut_ptr().cast();
    msg.msg_controllen = control.0.len() as _;
    // SAFETY: msg points at live buffers of the sizes given.
    let n = unsafe { libc::recvmsg(fd, &mut msg, libc::MSG_DONTWAIT) };
    if n < 0 {
        return Err(io::Error::last_os_error());
    }
    let mut meta = RecvMeta {
        bytes: n as usize,
        truncated: msg.msg_flags & libc::MSG_TRUNC != 0,
        stamp: None,
        drops: None,
    };
    // SAFETY: the CMSG_* macros walk the control buffer the kernel filled, bounded by
    // msg_controllen; payloads are read unaligned and only when their length fits.
    unsafe {
        let mut cmsg = libc::CMSG_FIRSTHDR(&msg);
        while !cmsg.is_null() {
            let len = (*cmsg).cmsg_len as usize;
            let data = libc::CMSG_DATA(cmsg);
            let header = libc::CMSG_LEN(0) as usize;
            if (*cmsg).cmsg_level == libc::SOL_SOCKET {
                match (*cmsg).cmsg_type {
                    libc::SCM_TIMESTAMPNS
                        if len >= header + core::mem::size_of::<libc::timespec>() =>
                    {
                        let ts = core::ptr::read_unaligned(data.cast::<libc::timespec>());
                        meta.stamp = Some(Duration::new(
                            u64::try_from(ts.tv_sec).unwrap_or(0),
                            u32::try_from(ts.tv_nsec).unwrap_or(0).min(999_999_999),
                        ));
                    }
                    SO_RXQ_OVFL if len >= header + 4 => {
                        meta.drops = Some(core::ptr::read_unaligned(data.cast::<u32>()));
                    }
                    _ => {}
                }
            }
            cmsg = libc::CMSG_NXTHDR(&msg, cmsg);
        }
    }
    Ok(meta)
}

/// Sets an integer socket option.
pub(crate) fn set_int_option(
    fd: libc::c_int,
    level: libc::c_int,
    name: libc::c_int,
    value: libc::c_int,
) -> io::Result<()> {
    // SAFETY: `value` is a live c_int and its size is passed with it.
    let rc = unsafe {
        libc::setsockopt(
            fd,
            level,
            name,
            (&value as *const libc::c_int).cast(),
            core::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Turns kernel receive stamps (CLOCK_REALTIME) into run time (since a
/// [`MonotonicEpoch`]), never going back.
///
/// It reads both clocks as a tight pair now and then (every [`RECALIBRATE_EVERY`]
/// datagrams) and keeps their offset `realtime − monotonic`; a stamp then converts
/// with no clock read at all: `timestamp = (stamp − offset) − epoch`. Reading the pair
/// for every datagram cost three to nine clock reads on the receive path, several
/// microseconds each where the clocksource is slow (HPET in a VM). The offset moves
/// only when the real-time clock is stepped (a slew moves both clocks alike); a step
/// shows for at most the datagrams until the next reading. A datagram without a stamp
/// is stamped with the read time.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RunTime {
    epoch: MonotonicEpoch,
    last: Duration,
    /// `realtime − monotonic` at the last reading of the pair.
    offset: Option<Duration>,
    /// Datagrams left before the pair is read again.
    left: u32,
}

/// How many stamps convert with one reading of the clock pair.
pub(crate) const RECALIBRATE_EVERY: u32 = 256;

impl RunTime {
    /// A converter onto `epoch`'s axis.
    pub fn new(epoch: MonotonicEpoch) -> Self {
        Self {
            epoch,
            last: Duration::ZERO,
            offset: None,
            left: 0,
        }
    }

    /// The run time of a datagram stamped `stamp` (`None`: now).
    pub fn of(&mut self, stamp: Option<Duration>) -> Duration {
        let t = match (stamp, self.offset) {
            (Some(stamp), Some(offset)) if self.left > 0 => {
                self.left -= 1;
                self.epoch.since(stamp.saturating_sub(offset))
            }
            _ => {
                let (mono, real) = clock_pair();
                self.offset = Some(real.saturating_sub(mono));
                self.left = RECALIBRATE_EVERY;
                let now = self.epoch.since(mono);
                // A stamp from the future (the real-time clock stepped back since it
                // was taken) reads as now; so does a `last` left ahead of now by one.
                self.last = self.last.min(now);
                match stamp {
                    None => now,
                    Some(stamp) => {
                        let age = real.saturating_sub(stamp);
                        self.epoch.since(mono.saturating_sub(age))
                    }
                }
            }
        };
        // Kernel stamps come in arrival order; a conversion error of a few µs must not
        // make a later datagram look earlier than the one before.
        let t = t.max(self.last);
        self.last = t;
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_time_never_goes_back_and_follows_the_clock() {
        let epoch = MonotonicEpoch::now();
        let mut rt = RunTime::new(epoch);
        let a = rt.of(None);
        // A stamp from the far future would be "before now" by a negative age: the
        // age saturates at zero, so it reads as now.
        let (_, real) = clock_pair();
        let b = rt.of(Some(real + Duration::from_secs(3600)));
        assert!(b >= a);
        // A stamp an hour old maps an hour back, but never before the last one.
        let c = rt.of(Some(real.saturating_sub(Duration::from_secs(3600))));
        assert_eq!(c, b);
    }

    #[test]
    fn stamps_convert_by_the_kept_offset_between_readings() {
        let epoch = MonotonicEpoch::now();
        let mut rt = RunTime::new(epoch);
        let (mono, real) = clock_pair();
        let first = rt.of(Some(real));
        let since = |m: Duration| epoch.since(m);
        // The first stamp reads the pair; it is about now.
        assert!(first.abs_diff(since(mono)) < Duration::from_millis(50));
        // The next ones convert by the offset alone, exactly 1 ms apart as stamped.
        let second = rt.of(Some(real + Duration::from_millis(1)));
        let third = rt.of(Some(real + Duration::from_millis(2)));
        assert_eq!(third - second, Duration::from_millis(1));
        // A stamp from the future does not drag later ones there past the next reading
        // of the pair (at the latest after RECALIBRATE_EVERY datagrams, or a datagram
        // without a stamp).
        for _ in 0..10 {
            rt.of(Some(real + Duration::from_secs(3600)));
        }
        rt.of(None);
        let (mono, real) = clock_pair();
        let after = rt.of(Some(real));
        assert!(
            after.abs_diff(since(mono)) < Duration::from_millis(50),
            "{after:?}"
        );
    }
}
