//! The loopback backend: CAN frames as UDP datagrams on 127.0.0.1, for hosts without
//! CAN (timing benchmarks of the plant loop, tests).
//!
//! Every `try_send` is one `send` syscall and every `try_recv` one `recvmsg`, as on a
//! SocketCAN raw socket, so a loop on this port pays what it would pay on SocketCAN
//! without needing kernel CAN. Two shapes:
//!
//! - [`LoopbackPort::looped`]: one port whose frames come back to itself (a bus with
//!   one node that has own-frame echo on), what `bench rig plant --loopback` runs on;
//! - [`LoopbackPort::pair`]: two ports joined to each other, what one sends the other
//!   receives (a bus with two nodes, own-frame echo off as on every backend).
//!
//! It keeps the [`crate::port`] contract: whole frames (classic 0..=8 bytes, remote
//! with its DLC, FD up to 64 bytes with BRS and ESI, standard and extended ids) and bus
//! events ([`LoopbackPort::send_event`]) cross bit-exact and in order; timestamps are
//! the kernel's receive stamps (`SO_TIMESTAMPNS`) on the [`MonotonicEpoch`]'s axis,
//! converted as the SocketCAN backend does; datagrams the receiving socket had no room
//! for are counted in [`PortCounters::rx_dropped`] (`SO_RXQ_OVFL`, learnt with the
//! next datagram read); a full send buffer is [`SendError::QueueFull`] (on loopback
//! the kernel hands datagrams over at once, so in practice the receiver's buffer
//! overflows first). Nothing on the send or receive path allocates, bad datagrams
//! excepted.
//!
//! # The datagram
//!
//! A Linux `struct canfd_frame` cut to its payload, little-endian:
//!
//! | bytes | what |
//! | --- | --- |
//! | 0..4 | `can_id`: the id in bits 0..=28, [`EFF_FLAG`] (extended id), [`RTR_FLAG`] (remote request), [`ERR_FLAG`] (a bus event: bits 0..=28 are its [`crate::ErrorClasses`]) |
//! | 4 | `len`: payload length; the requested DLC of a remote frame; 8 for a bus event |
//! | 5 | `flags`: [`FD_FLAG`] for an FD frame, with [`BRS_FLAG`] and [`ESI_FLAG`]; 0 otherwise |
//! | 6..8 | reserved, zero |
//! | 8.. | the payload, `len` bytes (none for a remote frame) |
//!
//! Anything else (short, long, a length that does not match, a standard id above
//! 0x7FF, unknown flag bits, an FD remote frame) is refused as
//! [`PortError::Malformed`] naming what was wrong; the port goes on with the next
//! datagram.
//!
//! A peer that has gone away (its socket closed: ECONNREFUSED) is
//! [`PortError::InterfaceDown`] from then on.

use std::io;
use std::net::UdpSocket;
use std::os::fd::{AsFd, AsRawFd, BorrowedFd, RawFd};

use crate::clock::MonotonicEpoch;
use crate::frame::{CanFrame, FD_LENGTHS, FrameKind, MAX_CLASSIC_LEN, MAX_FD_LEN};
use crate::port::{BusEvent, CanPort, PortCounters, PortError, Received, SendError};
use crate::sys::{RunTime, SO_RXQ_OVFL, recv_with_meta, set_int_option};

/// `can_id` flag: a 29-bit extended id (Linux `CAN_EFF_FLAG`).
pub const EFF_FLAG: u32 = 0x8000_0000;
/// `can_id` flag: a remote transmission request (Linux `CAN_RTR_FLAG`).
pub const RTR_FLAG: u32 = 0x4000_0000;
/// `can_id` flag: a bus event, the low 29 bits its error classes (Linux `CAN_ERR_FLAG`).
pub const ERR_FLAG: u32 = 0x2000_0000;
/// `flags` bit: bit-rate switch of an FD frame (Linux `CANFD_BRS`).
pub const BRS_FLAG: u8 = 0x01;
/// `flags` bit: error state indicator of an FD frame (Linux `CANFD_ESI`).
pub const ESI_FLAG: u8 = 0x02;
/// `flags` bit: the datagram is an FD frame (Linux `CANFD_FDF`).
pub const FD_FLAG: u8 = 0x04;
/// Bytes before the payload.
pub const HEADER_LEN: usize = 8;
/// The longest datagram: an FD frame of 64 bytes.
pub const MAX_DATAGRAM_LEN: usize = HEADER_LEN + MAX_FD_LEN;

const ID_MASK: u32 = 0x1FFF_FFFF;

/// What a datagram holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Datagram {
    /// A data, remote or FD frame.
    Frame(CanFrame),
    /// A bus event.
    Event(BusEvent),
}

/// Why a datagram is not a frame or an event. Its text is the detail of
/// [`PortError::Malformed`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Shorter than the header.
    #[error("datagram of {0} bytes is shorter than the {HEADER_LEN}-byte header")]
    Short(usize),
    /// Longer than any frame.
    #[error("datagram of more than {MAX_DATAGRAM_LEN} bytes is longer than any frame")]
    Long,
    /// Reserved header bytes not zero.
    #[error("reserved header bytes are 0x{0:02X} 0x{1:02X}, not zero")]
    Reserved(u8, u8),
    /// Flag bits this format does not define.
    #[error("unknown flag bits 0x{0:02X}")]
    UnknownFlags(u8),
    /// BRS or ESI without the FD flag.
    #[error("flags 0x{0:02X} (BRS/ESI) on a frame that is not FD")]
    FlagsWithoutFd(u8),
    /// Remote and FD at once.
    #[error("an FD frame cannot be a remote request")]
    RemoteFd,
    /// A standard id that does not fit 11 bits.
    #[error("standard id 0x{0:X} does not fit 11 bits")]
    StandardId(u32),
    /// A length the frame kind cannot have.
    #[error("length {len} is not valid for a {kind}")]
    BadLength {
        /// The length in the header.
        len: u8,
        /// The frame kind.
        kind: &'static str,
    },
    /// The datagram does not carry the payload the header announces.
    #[error("the header announces {expected} payload bytes, the datagram carries {got}")]
    LengthMismatch {
        /// Payload bytes announced.
        expected: usize,
        /// Payload bytes present.
        got: usize,
    },
    /// A bus event with something but its error classes.
    #[error("a bus event cannot also be {0}")]
    EventFlags(&'static str),
}

/// Writes `frame` as a datagram into `buf`; returns its length.
pub fn encode_frame(frame: &CanFrame, buf: &mut [u8; MAX_DATAGRAM_LEN]) -> usize {
    let mut word = frame.raw_id();
    if frame.is_extended() {
        word |= EFF_FLAG;
    }
    let flags = match frame.kind() {
        FrameKind::Classic => 0,
        FrameKind::Remote => {
            word |= RTR_FLAG;
            0
        }
        FrameKind::Fd { brs, esi } => {
            FD_FLAG | if brs { BRS_FLAG } else { 0 } | if esi { ESI_FLAG } else { 0 }
        }
    };
    buf[..4].copy_from_slice(&word.to_le_bytes());
    buf[4] = frame.len() as u8;
    buf[5] = flags;
    buf[6] = 0;
    buf[7] = 0;
    let data = frame.data();
    buf[HEADER_LEN..HEADER_LEN + data.len()].copy_from_slice(data);
    HEADER_LEN + data.len()
}

/// Writes `event` as a datagram into `buf`; returns its length.
pub fn encode_event(event: &BusEvent, buf: &mut [u8; MAX_DATAGRAM_LEN]) -> usize {
    let word = ERR_FLAG | (event.classes().bits() & ID_MASK);
    buf[..4].copy_from_slice(&word.to_le_bytes());
    buf[4] = 8;
    buf[5] = 0;
    buf[6] = 0;
    buf[7] = 0;
    buf[HEADER_LEN..HEADER_LEN + 8].copy_from_slice(event.data());
    HEADER_LEN + 8
}

/// Reads one datagram (see the module docs for the format).
pub fn decode(bytes: &[u8]) -> Result<Datagram, DecodeError> {
    if bytes.len() < HEADER_LEN {
        return Err(DecodeError::Short(bytes.len()));
    }
    if bytes.len() > MAX_DATAGRAM_LEN {
        return Err(DecodeError::Long);
    }
    let word = u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]);
    let len = bytes[4];
    let flags = bytes[5];
    if bytes[6] != 0 || bytes[7] != 0 {
        return Err(DecodeError::Reserved(bytes[6], bytes[7]));
    }
    if flags & !(FD_FLAG | BRS_FLAG | ESI_FLAG) != 0 {
        return Err(DecodeError::UnknownFlags(
            flags & !(FD_FLAG | BRS_FLAG | ESI_FLAG),
        ));
    }
    let payload = &bytes[HEADER_LEN..];
    let expect_payload = |expected: usize| {
        if payload.len() == expected {
            Ok(())
        } else {
            Err(DecodeError::LengthMismatch {
                expected,
                got: payload.len(),
            })
        }
    };
    if word & ERR_FLAG != 0 {
        if word & EFF_FLAG != 0 {
            return Err(DecodeError::EventFlags("an extended frame"));
        }
        if word & RTR_FLAG != 0 {
            return Err(DecodeError::EventFlags("a remote request"));
        }
        if flags != 0 {
            return Err(DecodeError::EventFlags("an FD frame"));
        }
        if len != 8 {
            return Err(DecodeError::BadLength {
                len,
                kind: "bus event (always 8)",
            });
        }
        expect_payload(8)?;
        return Ok(Datagram::Event(BusEvent::from_error_frame(
            word & ID_MASK,
            payload,
        )));
    }
    let extended = word & EFF_FLAG != 0;
    let raw_id = word & ID_MASK;
    let id = CanFrame::make_id(raw_id, extended).map_err(|_| DecodeError::StandardId(raw_id))?;
    let remote = word & RTR_FLAG != 0;
    let frame = if flags & FD_FLAG != 0 {
        if remote {
            return Err(DecodeError::RemoteFd);
        }
        if !FD_LENGTHS.contains(&len) {
            return Err(DecodeError::BadLength {
                len,
                kind: "CAN FD frame",
            });
        }
        expect_payload(usize::from(len))?;
        CanFrame::fd(id, payload, flags & BRS_FLAG != 0).map(|f| f.with_esi(flags & ESI_FLAG != 0))
    } else {
        if flags != 0 {
            return Err(DecodeError::FlagsWithoutFd(flags));
        }
        if usize::from(len) > MAX_CLASSIC_LEN {
            return Err(DecodeError::BadLength {
                len,
                kind: if remote {
                    "remote frame"
                } else {
                    "classic frame"
                },
            });
        }
        if remote {
            expect_payload(0)?;
            CanFrame::remote(id, len)
        } else {
            expect_payload(usize::from(len))?;
            CanFrame::classic(id, payload)
        }
    };
    // Every length was checked above, so the constructors cannot refuse; map anyway
    // rather than trusting that with a panic.
    frame
        .map(Datagram::Frame)
        .map_err(|_| DecodeError::BadLength { len, kind: "frame" })
}

/// Socket settings of a [`LoopbackPort`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LoopbackConfig {
    /// `SO_SNDBUF` in bytes; `None` keeps the system default.
    pub send_buffer: Option<usize>,
    /// `SO_RCVBUF` in bytes; `None` keeps the system default. A small buffer makes a
    /// burst overflow it sooner (counted in [`PortCounters::rx_dropped`]).
    pub recv_buffer: Option<usize>,
}

/// A [`CanPort`] on a UDP socket on 127.0.0.1 (see the module docs).
pub struct LoopbackPort {
    name: &'static str,
    sock: UdpSocket,
    clock: RunTime,
    counters: PortCounters,
    /// The peer's socket is gone (ECONNREFUSED): every call says so.
    gone: bool,
}

impl core::fmt::Debug for LoopbackPort {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("LoopbackPort")
            .field("name", &self.name)
            .field("local", &self.sock.local_addr().ok())
            .field("peer", &self.sock.peer_addr().ok())
            .field("gone", &self.gone)
            .field("counters", &self.counters)
            .finish()
    }
}

impl LoopbackPort {
    /// One port whose frames come back to itself (own-frame echo on a bus of one),
    /// timestamps relative to `epoch`; default socket buffers. Named `loopback`.
    pub fn looped(epoch: MonotonicEpoch) -> Result<Self, PortError> {
        Self::looped_with(&LoopbackConfig::default(), epoch)
    }

    /// [`LoopbackPort::looped`] with socket settings.
    pub fn looped_with(config: &LoopbackConfig, epoch: MonotonicEpoch) -> Result<Self, PortError> {
        let name = "loopback";
        let sock = bind(name, config)?;
        let addr = sock.local_addr().map_err(|e| open_error(name, e))?;
        sock.connect(addr).map_err(|e| open_error(name, e))?;
        Ok(Self::new(name, sock, epoch))
    }

    /// Two ports joined to each other, `loopback-a` and `loopback-b`: what one sends
    /// the other receives; neither receives its own frames. Timestamps relative to
    /// `epoch`; default socket buffers.
    pub fn pair(epoch: MonotonicEpoch) -> Result<(Self, Self), PortError> {
        Self::pair_with(&LoopbackConfig::default(), epoch)
    }

    /// [`LoopbackPort::pair`] with socket settings (the same for both).
    pub fn pair_with(
        config: &LoopbackConfig,
        epoch: MonotonicEpoch,
    ) -> Result<(Self, Self), PortError> {
        let (name_a, name_b) = ("loopback-a", "loopback-b");
        let a = bind(name_a, config)?;
        let b = bind(name_b, config)?;
        let addr_a = a.local_addr().map_err(|e| open_error(name_a, e))?;
        let addr_b = b.local_addr().map_err(|e| open_error(name_b, e))?;
        a.connect(addr_b).map_err(|e| open_error(name_a, e))?;
        b.connect(addr_a).map_err(|e| open_error(name_b, e))?;
        Ok((Self::new(name_a, a, epoch), Self::new(name_b, b, epoch)))
    }

    fn new(name: &'static str, sock: UdpSocket, epoch: MonotonicEpoch) -> Self {
        Self {
            name,
            sock,
            clock: RunTime::new(epoch),
            counters: PortCounters::default(),
            gone: false,
        }
    }

    /// Hands `event` to the peer (to this port itself when looped), as a controller
    /// reports a bus condition: it arrives as [`Received::Event`], in order with the
    /// frames. It is not a frame: [`PortCounters`] count only `try_send`, so neither
    /// `sent` nor (for a full send buffer, [`SendError::QueueFull`]) `queue_full`
    /// counts it.
    pub fn send_event(&mut self, event: &BusEvent) -> Result<(), SendError> {
        let mut buf = [0u8; MAX_DATAGRAM_LEN];
        let n = encode_event(event, &mut buf);
        self.send_datagram(&buf[..n])
    }

    fn down_error(&self) -> PortError {
        PortError::InterfaceDown {
            name: self.name.to_owned(),
        }
    }

    fn io_error(&mut self, e: io::Error) -> PortError {
        if e.raw_os_error() == Some(libc::ECONNREFUSED) {
            self.gone = true;
            return self.down_error();
        }
        PortError::Io {
            name: self.name.to_owned(),
            reason: e,
        }
    }

    /// One `send`.
    fn send_datagram(&mut self, bytes: &[u8]) -> Result<(), SendError> {
        if self.gone {
            return Err(SendError::Port(self.down_error()));
        }
        match self.sock.send(bytes) {
            Ok(_) => Ok(()),
            // No room in the send buffer (or a signal before there was): refused,
            // not sent, as SocketCAN's ENOBUFS / EAGAIN.
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
                ) || e.raw_os_error() == Some(libc::ENOBUFS) =>
            {
                Err(SendError::QueueFull)
            }
            Err(e) => Err(SendError::Port(self.io_error(e))),
        }
    }
}

fn open_error(name: &str, reason: io::Error) -> PortError {
    PortError::Open {
        name: name.to_owned(),
        reason,
    }
}

/// A non-blocking UDP socket on 127.0.0.1 with receive stamps and drop counts on.
fn bind(name: &str, config: &LoopbackConfig) -> Result<UdpSocket, PortError> {
    let sock = UdpSocket::bind("127.0.0.1:0").map_err(|e| open_error(name, e))?;
    sock.set_nonblocking(true)
        .map_err(|e| open_error(name, e))?;
    let fd = sock.as_raw_fd();
    let on = |opt| set_int_option(fd, libc::SOL_SOCKET, opt, 1);
    on(libc::SO_TIMESTAMPNS).map_err(|e| open_error(name, e))?;
    on(SO_RXQ_OVFL).map_err(|e| open_error(name, e))?;
    for (opt, size) in [
        (libc::SO_SNDBUF, config.send_buffer),
        (libc::SO_RCVBUF, config.recv_buffer),
    ] {
        if let Some(bytes) = size {
            let bytes = libc::c_int::try_from(bytes).unwrap_or(libc::c_int::MAX);
            set_int_option(fd, libc::SOL_SOCKET, opt, bytes).map_err(|e| open_error(name, e))?;
        }
    }
    Ok(sock)
}

impl CanPort for LoopbackPort {
    fn try_recv(&mut self) -> Result<Option<Received>, PortError> {
        if self.gone {
            return Err(self.down_error());
        }
        // One byte more than the longest datagram, so a longer one shows as such
        // (MSG_TRUNC says so too).
        let mut buf = [0u8; MAX_DATAGRAM_LEN + 1];
        let meta = match recv_with_meta(self.sock.as_raw_fd(), &mut buf) {
            Ok(meta) => meta,
            Err(e)
                if e.kind() == io::ErrorKind::WouldBlock
                    || e.kind() == io::ErrorKind::Interrupted =>
            {
                return Ok(None);
            }
            Err(e) => return Err(self.io_error(e)),
        };
        let timestamp = self.clock.of(meta.stamp);
        if let Some(drops) = meta.drops {
            self.counters.rx_dropped = self.counters.rx_dropped.max(u64::from(drops));
        }
        let decoded = if meta.truncated {
            Err(DecodeError::Long)
        } else {
            decode(&buf[..meta.bytes])
        };
        match decoded {
            Ok(Datagram::Frame(frame)) => {
                self.counters.received += 1;
                Ok(Some(Received::Frame { frame, timestamp }))
            }
            Ok(Datagram::Event(event)) => {
                self.counters.events += 1;
                Ok(Some(Received::Event { event, timestamp }))
            }
            Err(e) => Err(PortError::Malformed {
                name: self.name.to_owned(),
                detail: e.to_string(),
            }),
        }
    }

    fn try_send(&mut self, frame: &CanFrame) -> Result<(), SendError> {
        let mut buf = [0u8; MAX_DATAGRAM_LEN];
        let n = encode_frame(frame, &mut buf);
        match self.send_datagram(&buf[..n]) {
            Ok(()) => {
                self.counters.sent += 1;
                Ok(())
            }
            Err(SendError::QueueFull) => {
                self.counters.queue_full += 1;
                Err(SendError::QueueFull)
            }
            Err(e) => Err(e),
        }
    }

    fn name(&self) -> &str {
        self.name
    }

    fn counters(&self) -> PortCounters {
        self.counters
    }
}

/// The port's socket, for waiting on it (`poll`/`ppoll`/`epoll` readiness). Reading
/// from or writing to it directly bypasses the port's counters and timestamps.
impl AsFd for LoopbackPort {
    fn as_fd(&self) -> BorrowedFd<'_> {
        self.sock.as_fd()
    }
}

/// The raw descriptor of [`LoopbackPort::as_fd`]: valid while the port lives.
impl AsRawFd for LoopbackPort {
    fn as_raw_fd(&self) -> RawFd {
        self.sock.as_raw_fd()
    }
}

#[cfg(test)]
mod tests;
