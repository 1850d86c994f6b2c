//! The SocketCAN backend: a raw CAN (or CAN FD) socket on a Linux interface, real or vcan.
//!
//! - Non-blocking socket: `try_recv` returns `Ok(None)` when nothing is queued,
//!   `try_send` reports ENOBUFS / EAGAIN as [`SendError::QueueFull`] (counted).
//! - Error frames are enabled by default and come up as [`Received::Event`]
//!   ([`BusEvent`]: bus-off, error passive / warning, controller problems, protocol
//!   and ack errors).
//! - Own-message loopback is off (`CAN_RAW_RECV_OWN_MSGS` = 0) while local loopback
//!   stays on (`CAN_RAW_LOOPBACK` = 1), so other sockets on the host (candump, another
//!   node on vcan) see our frames but we do not read them back.
//! - Frames the kernel dropped because our receive buffer was full are counted
//!   (`SO_RXQ_OVFL`) in [`PortCounters::rx_dropped`], updated with each frame read.
//! - An interface that goes down or is removed gives [`PortError::InterfaceDown`]
//!   (ENETDOWN / ENODEV / ENXIO). The port stays down (and says so on every call)
//!   until the interface is up again; a removed interface never comes back to this
//!   socket.
//! - An FD frame on a classic socket (`fd: false`), or on an interface with the
//!   classic MTU (the kernel's EINVAL), is [`SendError::Unsupported`]: not sent, not
//!   counted. A datagram that is no CAN or CAN FD frame (a length the kernel never
//!   hands up) is [`PortError::Malformed`], never cut to fit.
//! - The socket is the port's [`AsFd`] / [`AsRawFd`], so a caller can block in
//!   `poll(2)`/`ppoll(2)` until it is readable instead of polling `try_recv`.
//!
//! # Receive timestamps
//!
//! The kernel stamps each frame on arrival (`SO_TIMESTAMPNS`, read with `recvmsg`).
//! That stamp is on `CLOCK_REALTIME`, while the run's time axis is `CLOCK_MONOTONIC`
//! since the [`MonotonicEpoch`]. At each receive the port reads both clocks and
//! converts by age: `age = realtime_now − stamp` (at least zero), then
//! `timestamp = (monotonic_now − age) − epoch`. This keeps the stamp's precision, is
//! immune to the (large, arbitrary) offset between the two clocks, and is only wrong
//! if the real-time clock is stepped between the frame's arrival and its read (NTP
//! slewing shifts it by at most the slew over that interval). The two clocks are read
//! as a tight pair (realtime before and after monotonic). Timestamps of one port never
//! go back. A frame without a stamp is stamped with the read time.
//!
//! The kernel switches arrival stamping on through a work queue when the first socket
//! on the host asks for stamps (`net_enable_timestamp`); frames that arrive before
//! that work has run are stamped when they are read. A rig opens its ports before the
//! run starts, so this only matters in the first moments after the first port opens.

use std::io;
use std::os::fd::{AsFd, AsRawFd, BorrowedFd, RawFd};
use std::time::Duration;

use embedded_can::{Frame as _, Id};
use socketcan::{
    CanDataFrame, CanFdFrame, CanFdSocket, CanFilter, CanRemoteFrame, CanSocket, Socket,
    SocketOptions, id::FdFlags,
};

use crate::clock::MonotonicEpoch;
use crate::frame::{CanFrame, FD_LENGTHS, FrameKind};
use crate::port::{BusEvent, CanPort, PortCounters, PortError, Received, SendError};
use crate::sys::{RunTime, SO_RXQ_OVFL, recv_with_meta};

/// Accept frames whose id matches `id` under `mask` (SocketCAN `can_filter`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct IdFilter {
    id: u32,
    mask: u32,
    extended: bool,
    inverted: bool,
}

impl IdFilter {
    /// Standard (11-bit) frames with `frame_id & mask == id & mask`.
    pub fn standard(id: u32, mask: u32) -> Self {
        Self {
            id: id & libc::CAN_SFF_MASK,
            mask: mask & libc::CAN_SFF_MASK,
            extended: false,
            inverted: false,
        }
    }

    /// Extended (29-bit) frames with `frame_id & mask == id & mask`.
    pub fn extended(id: u32, mask: u32) -> Self {
        Self {
            id: id & libc::CAN_EFF_MASK,
            mask: mask & libc::CAN_EFF_MASK,
            extended: true,
            inverted: false,
        }
    }

    /// Exactly this id, in its format.
    pub fn exact(id: Id) -> Self {
        match id {
            Id::Standard(s) => Self::standard(u32::from(s.as_raw()), libc::CAN_SFF_MASK),
            Id::Extended(e) => Self::extended(e.as_raw(), libc::CAN_EFF_MASK),
        }
    }

    /// Accept every frame this filter would not accept instead, frames of the other
    /// id format included (the kernel compares the format flag like an id bit).
    pub fn inverted(mut self) -> Self {
        self.inverted = true;
        self
    }

    /// The kernel filter: the EFF flag is part of both id and mask so a filter only
    /// matches its own id format.
    fn to_kernel(self) -> CanFilter {
        let eff = if self.extended { libc::CAN_EFF_FLAG } else { 0 };
        let id = self.id | eff;
        let mask = self.mask | libc::CAN_EFF_FLAG;
        if self.inverted {
            CanFilter::new_inverted(id, mask)
        } else {
            CanFilter::new(id, mask)
        }
    }
}

/// How to open a [`SocketCanPort`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SocketCanConfig {
    /// Open a CAN FD socket (sends and receives FD frames; the interface MTU must
    /// be 72 to send them). Default: true.
    pub fd: bool,
    /// Receive only frames matching one of these; empty accepts all. Default: empty.
    pub filters: Vec<IdFilter>,
    /// Receive error frames as [`Received::Event`]. Default: true.
    pub error_events: bool,
    /// Read back the frames this socket sends. Default: false.
    pub recv_own_msgs: bool,
    /// Let other sockets on this host see our frames. Default: true.
    pub local_loopback: bool,
    /// `SO_SNDBUF` in bytes; `None` keeps the system default. A small buffer makes the
    /// socket report a full queue sooner.
    pub send_buffer: Option<usize>,
    /// `SO_RCVBUF` in bytes; `None` keeps the system default.
    pub recv_buffer: Option<usize>,
}

impl Default for SocketCanConfig {
    fn default() -> Self {
        Self {
            fd: true,
            filters: Vec::new(),
            error_events: true,
            recv_own_msgs: false,
            local_loopback: true,
            send_buffer: None,
            recv_buffer: None,
        }
    }
}

enum Sock {
    Classic(CanSocket),
    Fd(CanFdSocket),
}

impl Sock {
    fn raw_fd(&self) -> libc::c_int {
        self.as_fd().as_raw_fd()
    }
}

impl AsFd for Sock {
    fn as_fd(&self) -> BorrowedFd<'_> {
        match self {
            Sock::Classic(s) => s.as_fd(),
            Sock::Fd(s) => s.as_fd(),
        }
    }
}

/// Applies `config` to a freshly opened socket of either kind.
fn configure<S: Socket + SocketOptions>(sock: &S, config: &SocketCanConfig) -> io::Result<()> {
    sock.set_nonblocking(true)?;
    sock.set_loopback(config.local_loopback)?;
    sock.set_recv_own_msgs(config.recv_own_msgs)?;
    if !config.filters.is_empty() {
        let kernel: Vec<CanFilter> = config.filters.iter().map(|f| f.to_kernel()).collect();
        sock.set_filters(&kernel)?;
    }
    sock.set_error_filter(if config.error_events {
        libc::CAN_ERR_MASK
    } else {
        0
    })?;
    sock.set_recv_timestamp(true)?;
    sock.set_socket_option_int(libc::SOL_SOCKET, SO_RXQ_OVFL, 1)?;
    for (opt, size) in [
        (libc::SO_SNDBUF, config.send_buffer),
        (libc::SO_RCVBUF, config.recv_buffer),
    ] {
        if let Some(bytes) = size {
            let bytes = libc::c_int::try_from(bytes).unwrap_or(libc::c_int::MAX);
            sock.set_socket_option_int(libc::SOL_SOCKET, opt, bytes)?;
        }
    }
    Ok(())
}

/// How an errno from send or receive is handled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ErrnoClass {
    /// Nothing to read / no room to send: not an error.
    WouldBlock,
    /// ENOBUFS: the device queue is full.
    QueueFull,
    /// The interface is down (recoverable).
    Down,
    /// The interface is gone: this socket is unbound for good.
    Gone,
    /// The frame does not fit the interface (FD frame, MTU 16).
    Invalid,
    /// Anything else.
    Other,
}

fn classify_errno(errno: Option<i32>) -> ErrnoClass {
    match errno {
        Some(libc::EAGAIN) | Some(libc::EINTR) => ErrnoClass::WouldBlock,
        Some(libc::ENOBUFS) => ErrnoClass::QueueFull,
        Some(libc::ENETDOWN) => ErrnoClass::Down,
        Some(libc::ENODEV) | Some(libc::ENXIO) => ErrnoClass::Gone,
        Some(libc::EINVAL) => ErrnoClass::Invalid,
        _ => ErrnoClass::Other,
    }
}

fn classify(e: &io::Error) -> ErrnoClass {
    if e.kind() == io::ErrorKind::WouldBlock {
        return ErrnoClass::WouldBlock;
    }
    classify_errno(e.raw_os_error())
}

/// One datagram off the socket, with what its control messages said.
struct RawRx {
    /// Frame bytes (a classic frame fills the first 16 of them).
    frame: libc::canfd_frame,
    /// Datagram size: `CAN_MTU` or `CANFD_MTU` for a valid frame.
    bytes: usize,
    /// `SO_TIMESTAMPNS` kernel receive time, CLOCK_REALTIME since 1970.
    stamp: Option<Duration>,
    /// `SO_RXQ_OVFL` count of frames this socket dropped before this one was queued.
    drops: Option<u32>,
}

/// `recvmsg` of one frame with its timestamp and drop count; allocation-free.
/// (socketcan 4 reads the timestamp but not `SO_RXQ_OVFL`, hence libc directly.)
fn recv_raw(fd: libc::c_int) -> io::Result<RawRx> {
    // SAFETY: canfd_frame is plain data; all-zero is a valid value.
    let mut frame: libc::canfd_frame = unsafe { core::mem::zeroed() };
    // SAFETY: the slice covers exactly `frame`, which outlives it; canfd_frame is
    // integers only, so any bytes written through it form a valid value.
    let buf = unsafe {
        core::slice::from_raw_parts_mut(
            (&mut frame as *mut libc::canfd_frame).cast::<u8>(),
            core::mem::size_of::<libc::canfd_frame>(),
        )
    };
    let meta = recv_with_meta(fd, buf)?;
    Ok(RawRx {
        frame,
        bytes: meta.bytes,
        stamp: meta.stamp,
        drops: meta.drops,
    })
}

/// Turns one datagram into a frame or bus event (timestamp filled in by the caller).
fn convert(name: &str, rx: &RawRx) -> Result<Received, PortError> {
    let raw = &rx.frame;
    let word = raw.can_id;
    let len = usize::from(raw.len);
    if word & libc::CAN_ERR_FLAG != 0 {
        return Ok(Received::Event {
            event: BusEvent::from_error_frame(word & libc::CAN_ERR_MASK, &raw.data[..8]),
            timestamp: Duration::ZERO,
        });
    }
    let id = if word & libc::CAN_EFF_FLAG != 0 {
        embedded_can::ExtendedId::new(word & libc::CAN_EFF_MASK).map(Id::Extended)
    } else {
        embedded_can::StandardId::new((word & libc::CAN_SFF_MASK) as u16).map(Id::Standard)
    }
    .expect("masked ids are in range");
    let malformed = |detail: String| PortError::Malformed {
        name: name.to_owned(),
        detail,
    };
    // Lengths the kernel never hands up (it checks them on send) are refused
    // rather than cut to fit: a frame is never silently truncated.
    let frame = match rx.bytes {
        libc::CANFD_MTU => {
            // The kernel may carry an FD length between the valid ones; on the wire
            // it is the next valid length, zero padded.
            let Some(len) = FD_LENGTHS
                .iter()
                .map(|&l| usize::from(l))
                .find(|&l| l >= len)
            else {
                return Err(malformed(format!(
                    "CAN FD frame of {len} bytes (at most 64)"
                )));
            };
            let flags = libc::c_int::from(raw.flags);
            CanFrame::fd(id, &raw.data[..len], flags & libc::CANFD_BRS != 0)
                .map(|f| f.with_esi(flags & libc::CANFD_ESI != 0))
        }
        libc::CAN_MTU if len > 8 => {
            return Err(malformed(format!("CAN frame of {len} bytes (at most 8)")));
        }
        libc::CAN_MTU if word & libc::CAN_RTR_FLAG != 0 => CanFrame::remote(id, raw.len),
        libc::CAN_MTU => CanFrame::classic(id, &raw.data[..len]),
        n => {
            return Err(malformed(format!(
                "datagram of {n} bytes is neither a CAN nor a CAN FD frame"
            )));
        }
    }
    .map_err(|e| PortError::Malformed {
        name: name.to_owned(),
        detail: e.to_string(),
    })?;
    Ok(Received::Frame {
        frame,
        timestamp: Duration::ZERO,
    })
}

/// Link state of the port, remembered once the kernel has reported it down.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Link {
    Up,
    Down,
    Gone,
}

/// A [`CanPort`] on a SocketCAN interface (`can0`, `vcan0`, ...).
pub struct SocketCanPort {
    name: String,
    sock: Sock,
    counters: PortCounters,
    link: Link,
    clock: RunTime,
}

impl core::fmt::Debug for SocketCanPort {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SocketCanPort")
            .field("name", &self.name)
            .field("fd", &matches!(self.sock, Sock::Fd(_)))
            .field("link", &self.link)
            .field("counters", &self.counters)
            .finish()
    }
}

impl SocketCanPort {
    /// Opens `interface` with `config`; timestamps are relative to `epoch` (take it
    /// from the run's [`crate::WallClock::epoch`]).
    pub fn open(
        interface: &str,
        config: &SocketCanConfig,
        epoch: MonotonicEpoch,
    ) -> Result<Self, PortError> {
        let open_err = |reason: io::Error| PortError::Open {
            name: interface.to_owned(),
            reason,
        };
        let sock = if config.fd {
            Sock::Fd(CanFdSocket::open(interface).map_err(open_err)?)
        } else {
            Sock::Classic(CanSocket::open(interface).map_err(open_err)?)
        };
        match &sock {
            Sock::Fd(s) => configure(s, config),
            Sock::Classic(s) => configure(s, config),
        }
        .map_err(open_err)?;
        Ok(Self {
            name: interface.to_owned(),
            sock,
            counters: PortCounters::default(),
            link: Link::Up,
            clock: RunTime::new(epoch),
        })
    }

    /// Opens `interface` with the default configuration (FD, all ids, error events,
    /// no own messages).
    pub fn open_default(interface: &str, epoch: MonotonicEpoch) -> Result<Self, PortError> {
        Self::open(interface, &SocketCanConfig::default(), epoch)
    }

    /// Whether this is an FD socket.
    pub fn is_fd(&self) -> bool {
        matches!(self.sock, Sock::Fd(_))
    }

    fn down_error(&self) -> PortError {
        PortError::InterfaceDown {
            name: self.name.clone(),
        }
    }

    /// Asks the kernel whether the interface is up again (SIOCGIFFLAGS); only used
    /// while the port is known to be down, never on the hot path.
    fn interface_is_up(&self) -> bool {
        let mut req: libc::ifreq = unsafe { core::mem::zeroed() };
        let name = self.name.as_bytes();
        if name.len() >= req.ifr_name.len() {
            return false;
        }
        for (dst, &src) in req.ifr_name.iter_mut().zip(name) {
            *dst = src as libc::c_char;
        }
        // SAFETY: `req` is a valid ifreq with a NUL-terminated name; SIOCGIFFLAGS only
        // writes `ifr_flags` inside it.
        let rc = unsafe { libc::ioctl(self.sock.raw_fd(), libc::SIOCGIFFLAGS as _, &mut req) };
        // SAFETY: after a successful SIOCGIFFLAGS the flags member is the one set.
        rc == 0 && i32::from(unsafe { req.ifr_ifru.ifru_flags }) & libc::IFF_UP != 0
    }

    /// Fails while the link is known down; clears a `Down` once the interface is up.
    fn check_link(&mut self) -> Result<(), PortError> {
        match self.link {
            Link::Up => Ok(()),
            Link::Down if self.interface_is_up() => {
                self.link = Link::Up;
                Ok(())
            }
            Link::Down | Link::Gone => Err(self.down_error()),
        }
    }

    fn io_error(&mut self, e: io::Error) -> PortError {
        match classify(&e) {
            ErrnoClass::Down => {
                self.link = Link::Down;
                self.down_error()
            }
            ErrnoClass::Gone => {
                self.link = Link::Gone;
                self.down_error()
            }
            _ => PortError::Io {
                name: self.name.clone(),
                reason: e,
            },
        }
    }

    fn write(&self, frame: &CanFrame) -> Result<io::Result<()>, SendError> {
        let unsupported = |reason| SendError::Unsupported {
            frame: *frame,
            reason,
        };
        let bad = || unsupported("frame rejected by the SocketCAN frame constructor");
        Ok(match frame.kind() {
            FrameKind::Classic => {
                let f = CanDataFrame::new(frame.id(), frame.data()).ok_or_else(bad)?;
                match &self.sock {
                    Sock::Fd(s) => s.write_frame(&f),
                    Sock::Classic(s) => s.write_frame(&f),
                }
            }
            FrameKind::Remote => {
                let f = CanRemoteFrame::new_remote(frame.id(), frame.len()).ok_or_else(bad)?;
                match &self.sock {
                    Sock::Fd(s) => s.write_frame(&f),
                    Sock::Classic(s) => s.write_frame(&f),
                }
            }
            FrameKind::Fd { brs, esi } => {
                let Sock::Fd(s) = &self.sock else {
                    return Err(unsupported("CAN FD frame on a classic socket"));
                };
                let mut flags = FdFlags::empty();
                if brs {
                    flags |= FdFlags::BRS;
                }
                if esi {
                    flags |= FdFlags::ESI;
                }
                let f = CanFdFrame::with_flags(frame.id(), frame.data(), flags).ok_or_else(bad)?;
                s.write_frame(&f)
            }
        })
    }
}

/// The port's socket, for waiting on it (`poll`/`ppoll`/`epoll` readiness). Reading
/// from or writing to it directly bypasses the port's counters, timestamps and link
/// state; changing its flags (it is non-blocking) breaks `try_recv`/`try_send`.
impl AsFd for SocketCanPort {
    fn as_fd(&self) -> BorrowedFd<'_> {
        self.sock.as_fd()
    }
}

/// The raw descriptor of [`SocketCanPort::as_fd`]: valid while the port lives.
impl AsRawFd for SocketCanPort {
    fn as_raw_fd(&self) -> RawFd {
        self.sock.raw_fd()
    }
}

impl CanPort for SocketCanPort {
    fn try_recv(&mut self) -> Result<Option<Received>, PortError> {
        self.check_link()?;
        match recv_raw(self.sock.raw_fd()) {
            Ok(raw) => {
                let timestamp = self.clock.of(raw.stamp);
                if let Some(drops) = raw.drops {
                    self.counters.rx_dropped = u64::from(drops);
                }
                let mut rx = convert(&self.name, &raw)?;
                match &mut rx {
                    Received::Frame { timestamp: t, .. } => {
                        *t = timestamp;
                        self.counters.received += 1;
                    }
                    Received::Event { timestamp: t, .. } => {
                        *t = timestamp;
                        self.counters.events += 1;
                    }
                }
                Ok(Some(rx))
            }
            Err(e) => match classify(&e) {
                ErrnoClass::WouldBlock => Ok(None),
                _ => Err(self.io_error(e)),
            },
        }
    }

    fn try_send(&mut self, frame: &CanFrame) -> Result<(), SendError> {
        self.check_link()?;
        match self.write(frame)? {
            Ok(()) => {
                self.counters.sent += 1;
                Ok(())
            }
            Err(e) => match classify(&e) {
                ErrnoClass::WouldBlock | ErrnoClass::QueueFull => {
                    self.counters.queue_full += 1;
                    Err(SendError::QueueFull)
                }
                ErrnoClass::Invalid if frame.is_fd() => Err(SendError::Unsupported {
                    frame: *frame,
                    reason: "interface does not take CAN FD frames (MTU 16?)",
                }),
                _ => Err(SendError::Port(self.io_error(e))),
            },
        }
    }

    fn name(&self) -> &str {
        &self.name
    }

    fn counters(&self) -> PortCounters {
        self.counters
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errno_classes() {
        assert_eq!(classify_errno(Some(libc::ENOBUFS)), ErrnoClass::QueueFull);
        assert_eq!(classify_errno(Some(libc::EAGAIN)), ErrnoClass::WouldBlock);
        assert_eq!(classify_errno(Some(libc::ENETDOWN)), ErrnoClass::Down);
        assert_eq!(classify_errno(Some(libc::ENODEV)), ErrnoClass::Gone);
        assert_eq!(classify_errno(Some(libc::ENXIO)), ErrnoClass::Gone);
        assert_eq!(classify_errno(Some(libc::EPERM)), ErrnoClass::Other);
        assert_eq!(classify_errno(None), ErrnoClass::Other);
        let would_block = io::Error::from(io::ErrorKind::WouldBlock);
        assert_eq!(classify(&would_block), ErrnoClass::WouldBlock);
    }

    #[test]
    fn filters_carry_the_id_format() {
        let f = IdFilter::standard(0x123, 0x7FF).to_kernel();
        let raw: &libc::can_filter = f.as_ref();
        assert_eq!(raw.can_id, 0x123);
        assert_eq!(raw.can_mask, 0x7FF | libc::CAN_EFF_FLAG);
        let f = IdFilter::exact(CanFrame::make_id(0x1ABCDEF, true).unwrap()).to_kernel();
        let raw: &libc::can_filter = f.as_ref();
        assert_eq!(raw.can_id, 0x1ABCDEF | libc::CAN_EFF_FLAG);
        assert_eq!(raw.can_mask, libc::CAN_EFF_MASK | libc::CAN_EFF_FLAG);
        let f = IdFilter::standard(0x100, 0x700).inverted().to_kernel();
        let raw: &libc::can_filter = f.as_ref();
        assert_eq!(raw.can_id, 0x100 | libc::CAN_INV_FILTER);
    }

    fn raw(can_id: u32, len: u8, bytes: usize) -> RawRx {
        // SAFETY: canfd_frame is plain data; all-zero is a valid value.
        let mut frame: libc::canfd_frame = unsafe { core::mem::zeroed() };
        frame.can_id = can_id;
        frame.len = len;
        frame.data = [0xA5; 64];
        RawRx {
            frame,
            bytes,
            stamp: None,
            drops: None,
        }
    }

    #[test]
    fn datagrams_become_frames_bit_exact_or_malformed_never_truncated() {
        let frame = |rx: &RawRx| match convert("vcan9", rx) {
            Ok(Received::Frame { frame, .. }) => frame,
            other => panic!("{other:?}"),
        };
        let f = frame(&raw(0x123, 8, libc::CAN_MTU));
        assert_eq!(
            (f.raw_id(), f.kind(), f.data()),
            (0x123, FrameKind::Classic, &[0xA5; 8][..])
        );
        let f = frame(&raw(0x123 | libc::CAN_RTR_FLAG, 5, libc::CAN_MTU));
        assert_eq!((f.kind(), f.len()), (FrameKind::Remote, 5));
        let f = frame(&raw(0x1ABCDEF | libc::CAN_EFF_FLAG, 64, libc::CANFD_MTU));
        assert!(f.is_extended() && f.is_fd() && f.len() == 64);
        // A length between the FD lengths is the next one, as on the wire.
        assert_eq!(frame(&raw(0x10, 10, libc::CANFD_MTU)).len(), 12);
        for (rx, want) in [
            (
                raw(0x123, 9, libc::CAN_MTU),
                "CAN frame of 9 bytes (at most 8)",
            ),
            (
                raw(0x123 | libc::CAN_RTR_FLAG, 15, libc::CAN_MTU),
                "CAN frame of 15 bytes (at most 8)",
            ),
            (
                raw(0x123, 65, libc::CANFD_MTU),
                "CAN FD frame of 65 bytes (at most 64)",
            ),
            (
                raw(0x123, 8, 20),
                "datagram of 20 bytes is neither a CAN nor a CAN FD frame",
            ),
        ] {
            match convert("vcan9", &rx) {
                Err(PortError::Malformed { name, detail }) => {
                    assert_eq!((name.as_str(), detail.as_str()), ("vcan9", want));
                }
                other => panic!("{want}: {other:?}"),
            }
        }
    }

    #[test]
    fn opening_a_missing_interface_is_an_open_error() {
        // On this host (no AF_CAN) socket() fails; in the VM the name is unknown.
        let err = SocketCanPort::open_default("nosuchcan9", MonotonicEpoch::now()).unwrap_err();
        assert!(
            matches!(err, PortError::Open { ref name, .. } if name == "nosuchcan9"),
            "{err}"
        );
        // The OS reason is in the message, and not again as a source.
        assert!(err.to_string().contains("(os error "), "{err}");
        assert!(std::error::Error::source(&err).is_none());
    }
}
