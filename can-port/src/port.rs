//! The port abstraction: one CAN interface as seen by a node, non-blocking both ways.
//!
//! Every backend ([`crate::SimPort`], [`crate::SocketCanPort`],
//! [`crate::LoopbackPort`]) implements [`CanPort`], so ECUs, the plant loop and the
//! gateway are written once. The trait is object safe (`Box<dyn CanPort + Send>`
//! works).
//!
//! # The contract
//!
//! What every backend does, and what code written against [`CanPort`] may rely on.
//! The `test-support` crate's conformance suite checks each rule against every
//! backend (the simulated bus and the loopback in `cargo test`, SocketCAN on vcan in
//! the VM); a backend that cannot pass it is a bug.
//!
//! 1. **Never blocks.** [`CanPort::try_recv`] returns `Ok(None)` when nothing is
//!    waiting; [`CanPort::try_send`] returns at once, whether or not there is room.
//! 2. **Accepted or refused, never lost silently.** `try_send` returning `Ok(())`
//!    means the frame is queued and counted in [`PortCounters::sent`]; it goes on the
//!    bus unless the port or the bus fails and says so (a [`PortError`], a
//!    [`BusEvent`] such as bus-off). Any `Err` means the frame was not sent and never
//!    will be: [`SendError::QueueFull`] (no room now, counted in
//!    [`PortCounters::queue_full`], retry later), [`SendError::Unsupported`] (this port
//!    cannot carry that kind of frame), [`SendError::Port`] (the port failed).
//! 3. **Order.** Frames one port accepted reach every other port on the bus in the
//!    order they were accepted. The one exception is asked for by name: a simulated
//!    node with [`crate::TxOrder::Priority`] (a controller with several transmit
//!    mailboxes) sends its queued frames in id order, frames of one id still in
//!    order. Frames of different senders arrive in bus order.
//! 4. **Own frames.** A port does not receive the frames it sends. Where a backend
//!    has the option (`recv_own_msgs` of [`crate::NodeOptions`] and
//!    [`crate::SocketCanConfig`]; [`crate::LoopbackPort::looped`]), a port opened
//!    with it receives its own frames too, in send order, counted as received.
//! 5. **Frames are bit-exact.** Id and its format (11-bit standard, 29-bit
//!    extended), kind, length and payload arrive as sent; remote frames keep their
//!    requested DLC (0..=8) and carry no payload; FD frames keep their BRS and ESI
//!    flags and every FD length up to 64 bytes. Nothing is truncated, padded or
//!    converted to fit: what cannot be carried is refused.
//! 6. **FD.** A port that carries FD frames accepts all of them. A classic-only port
//!    (a classic SocketCAN socket or an interface with the classic MTU, a simulated
//!    node with [`crate::NodeOptions::classic_only`]) refuses each FD frame with
//!    [`SendError::Unsupported`] (the frame in it): not counted, not sent.
//! 7. **Bus events.** Error conditions come up as [`Received::Event`] among the
//!    frames, in the order they were reported, counted in [`PortCounters::events`]
//!    (not in `received`).
//! 8. **Timestamps.** Every [`Received`] carries a time on the run's axis: the
//!    [`crate::Clock`]'s epoch (virtual bus time for the simulated bus; for the
//!    kernel backends `CLOCK_MONOTONIC` since the [`crate::MonotonicEpoch`] the port
//!    was opened with). Over one port they never decrease (frames and events
//!    together); none is later than the `try_recv` that returned it, nor earlier
//!    than the send of its frame (kernel stamps: up to the error of converting
//!    CLOCK_REALTIME stamps, microseconds).
//! 9. **Counters** only grow, and `sent`, `queue_full`, `received` and `events` equal
//!    the number of calls that returned `Ok(())`, `Err(QueueFull)`,
//!    `Ok(Some(Frame))` and `Ok(Some(Event))`. [`PortCounters::rx_dropped`] counts
//!    frames that reached the port but were lost before `try_recv` took them (its
//!    receive queue was full). A backend that learns of drops with the next frame it
//!    reads (SocketCAN and loopback: `SO_RXQ_OVFL`) counts them then; after that
//!    read, `received + rx_dropped` accounts for every frame sent to the port.
//! 10. **Bad input from the bus** (a datagram that is no frame) is
//!     [`PortError::Malformed`] naming what was wrong, never a panic; nothing is
//!     counted and the next `try_recv` goes on with the next frame.
//! 11. **No allocation** on the hot path: `try_recv` and `try_send` with a frame, with
//!     nothing to read or with a full queue. Errors that carry a `String` only occur
//!     when something is wrong.
//!
//! # What each backend does
//!
//! | | [`crate::SimPort`] | [`crate::SocketCanPort`] | [`crate::LoopbackPort`] |
//! | --- | --- | --- | --- |
//! | bus | in-process, virtual time, arbitration and bit timing | a Linux CAN interface (vcan, a real controller) | UDP datagrams on 127.0.0.1: a pair, or one port looped to itself |
//! | own frames | off; `NodeOptions::recv_own_msgs` | off; `SocketCanConfig::recv_own_msgs` (other sockets on the host see ours: `local_loopback`) | off for a pair; a looped port receives its own (and only its own) |
//! | FD | every node, unless `classic_only` | an FD socket (default) on an interface with MTU 72; otherwise `Unsupported` | always |
//! | full queue | the node's transmit queue (64 frames by default) | ENOBUFS / EAGAIN (the qdisc or the socket's send buffer) | EAGAIN / ENOBUFS (the socket's send buffer; rarely, as loopback hands datagrams over at once) |
//! | events | [`crate::SimBus::inject_event`] | kernel error frames (`error_events`, on by default) | [`crate::LoopbackPort::send_event`] from the peer |
//! | timestamps | end of frame in bus time (events: when injected) | kernel receive stamp, converted | kernel receive stamp, converted |
//! | `rx_dropped` | receive queue overflow (1024 frames by default) | `SO_RXQ_OVFL`, with the next frame read | `SO_RXQ_OVFL`, with the next datagram read |
//! | malformed | cannot happen | a datagram that is no CAN or CAN FD frame | a datagram that is no frame or event in its format |

use core::fmt;
use core::time::Duration;

use crate::frame::CanFrame;

/// One CAN interface, non-blocking. Implementations keep the contract of the
/// [module docs](self).
pub trait CanPort {
    /// Takes the next received frame or bus event, or `Ok(None)` when nothing is
    /// waiting. Never blocks. Frames come in the order the bus carried them, each
    /// sender's in its send order; timestamps never decrease. A frame is counted in
    /// [`PortCounters::received`], an event in [`PortCounters::events`]. A datagram
    /// that is no frame is [`PortError::Malformed`] (the next call goes on).
    fn try_recv(&mut self) -> Result<Option<Received>, PortError>;

    /// Queues `frame` for transmission, never blocking. `Ok(())`: queued and counted
    /// in [`PortCounters::sent`]. [`SendError::QueueFull`]: no room now, counted in
    /// [`PortCounters::queue_full`], not sent (the caller may retry within its period
    /// budget). [`SendError::Unsupported`]: a kind this port cannot carry (FD on a
    /// classic-only port), not sent. Never truncates or converts the frame.
    fn try_send(&mut self, frame: &CanFrame) -> Result<(), SendError>;

    /// The interface or node name, for logs and errors.
    fn name(&self) -> &str;

    /// Running totals of what the port did; they only grow and match what the calls
    /// returned (see the module docs).
    fn counters(&self) -> PortCounters;
}

impl<P: CanPort + ?Sized> CanPort for Box<P> {
    fn try_recv(&mut self) -> Result<Option<Received>, PortError> {
        (**self).try_recv()
    }
    fn try_send(&mut self, frame: &CanFrame) -> Result<(), SendError> {
        (**self).try_send(frame)
    }
    fn name(&self) -> &str {
        (**self).name()
    }
    fn counters(&self) -> PortCounters {
        (**self).counters()
    }
}

impl<P: CanPort + ?Sized> CanPort for &mut P {
    fn try_recv(&mut self) -> Result<Option<Received>, PortError> {
        (**self).try_recv()
    }
    fn try_send(&mut self, frame: &CanFrame) -> Result<(), SendError> {
        (**self).try_send(frame)
    }
    fn name(&self) -> &str {
        (**self).name()
    }
    fn counters(&self) -> PortCounters {
        (**self).counters()
    }
}

/// What a port hands up: a frame or a bus event, each with its receive time.
///
/// Timestamps are [`Duration`]s since the run's epoch (the clock's start): kernel
/// receive time for SocketCAN, virtual end-of-frame time for the simulated bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Received {
    /// A data, remote or FD frame from the bus.
    Frame {
        /// The frame.
        frame: CanFrame,
        /// When it was received.
        timestamp: Duration,
    },
    /// An error condition reported by the controller (an error frame on SocketCAN).
    Event {
        /// What happened.
        event: BusEvent,
        /// When it was reported.
        timestamp: Duration,
    },
}

impl Received {
    /// The receive time.
    pub fn timestamp(&self) -> Duration {
        match self {
            Received::Frame { timestamp, .. } | Received::Event { timestamp, .. } => *timestamp,
        }
    }

    /// The frame, if this is one.
    pub fn frame(&self) -> Option<&CanFrame> {
        match self {
            Received::Frame { frame, .. } => Some(frame),
            Received::Event { .. } => None,
        }
    }

    /// The bus event, if this is one.
    pub fn event(&self) -> Option<&BusEvent> {
        match self {
            Received::Event { event, .. } => Some(event),
            Received::Frame { .. } => None,
        }
    }
}

/// Running totals of a port. Counters only grow.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PortCounters {
    /// Frames accepted for transmission: `try_send` calls that returned `Ok(())`.
    pub sent: u64,
    /// Frames handed up by `try_recv`.
    pub received: u64,
    /// Bus events handed up by `try_recv`.
    pub events: u64,
    /// `try_send` calls refused with [`SendError::QueueFull`].
    pub queue_full: u64,
    /// Frames lost before `try_recv` could take them (receive queue overflow), as far
    /// as the backend knows: SocketCAN and loopback learn of drops with the next frame
    /// read.
    pub rx_dropped: u64,
}

/// A port that cannot go on receiving or sending.
#[derive(Debug, thiserror::Error)]
pub enum PortError {
    /// The interface went down or was removed (ENETDOWN, ENODEV, ENXIO). The caller
    /// should stop safely; the port may work again once the interface is back up.
    #[error("CAN interface {name} is down or gone")]
    InterfaceDown {
        /// The interface name.
        name: String,
    },
    /// The interface could not be opened or configured.
    #[error("cannot open CAN interface {name}: {reason}")]
    Open {
        /// The interface name.
        name: String,
        /// What the OS said (in the message, so not also a `source()`).
        reason: std::io::Error,
    },
    /// Another OS error while receiving or sending.
    #[error("CAN interface {name}: {reason}")]
    Io {
        /// The interface name.
        name: String,
        /// What the OS said (in the message, so not also a `source()`).
        reason: std::io::Error,
    },
    /// A frame from the bus that cannot be represented (bad length, bad id).
    #[error("CAN interface {name}: malformed frame from the bus: {detail}")]
    Malformed {
        /// The interface name.
        name: String,
        /// What was wrong with it.
        detail: String,
    },
}

/// Why `try_send` did not queue a frame.
#[derive(Debug, thiserror::Error)]
pub enum SendError {
    /// The transmit queue is full (ENOBUFS / EAGAIN, or the simulated node queue).
    /// Counted in [`PortCounters::queue_full`]; retry later.
    #[error("transmit queue full")]
    QueueFull,
    /// The port cannot send this kind of frame (e.g. FD on a classic socket).
    #[error("frame {frame} not supported here: {reason}")]
    Unsupported {
        /// The frame refused.
        frame: CanFrame,
        /// Why.
        reason: &'static str,
    },
    /// The port itself failed.
    #[error(transparent)]
    Port(#[from] PortError),
}

/// Error classes of a bus event; the bit values are those of Linux `CAN_ERR_*` in the
/// id of an error frame, so SocketCAN events carry them unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct ErrorClasses(u32);

impl ErrorClasses {
    /// The driver timed out sending a frame.
    pub const TX_TIMEOUT: Self = Self(0x001);
    /// Arbitration lost (byte 0: bit position).
    pub const LOST_ARBITRATION: Self = Self(0x002);
    /// Controller problem (byte 1: [`ControllerFlags`]).
    pub const CONTROLLER: Self = Self(0x004);
    /// Protocol violation (byte 2: type, byte 3: location).
    pub const PROTOCOL: Self = Self(0x008);
    /// Transceiver status (byte 4).
    pub const TRANSCEIVER: Self = Self(0x010);
    /// No acknowledge on transmission.
    pub const NO_ACK: Self = Self(0x020);
    /// The controller went bus-off.
    pub const BUS_OFF: Self = Self(0x040);
    /// Bus error (may flood).
    pub const BUS_ERROR: Self = Self(0x080);
    /// The controller restarted after bus-off.
    pub const RESTARTED: Self = Self(0x100);
    /// Error counters valid (bytes 6, 7: tx, rx).
    pub const COUNTERS: Self = Self(0x200);

    /// From raw `CAN_ERR_*` bits (others kept, unnamed).
    pub fn from_bits(bits: u32) -> Self {
        Self(bits & 0x1FFF_FFFF)
    }

    /// The raw bits.
    pub fn bits(&self) -> u32 {
        self.0
    }

    /// Whether every class of `other` is set here.
    pub fn contains(&self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }

    /// Both sets together.
    pub fn union(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }
}

/// Controller status flags (byte 1 of an error frame, Linux `CAN_ERR_CRTL_*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct ControllerFlags(u8);

impl ControllerFlags {
    /// Receive buffer overflow.
    pub const RX_OVERFLOW: Self = Self(0x01);
    /// Transmit buffer overflow.
    pub const TX_OVERFLOW: Self = Self(0x02);
    /// Receive error counter reached the warning level (96).
    pub const RX_WARNING: Self = Self(0x04);
    /// Transmit error counter reached the warning level (96).
    pub const TX_WARNING: Self = Self(0x08);
    /// Receive error counter reached error passive (128).
    pub const RX_PASSIVE: Self = Self(0x10);
    /// Transmit error counter reached error passive (128).
    pub const TX_PASSIVE: Self = Self(0x20);
    /// Back to error active.
    pub const ACTIVE: Self = Self(0x40);

    /// From the raw byte.
    pub fn from_bits(bits: u8) -> Self {
        Self(bits)
    }

    /// The raw byte.
    pub fn bits(&self) -> u8 {
        self.0
    }

    /// Whether any flag of `other` is set here.
    pub fn intersects(&self, other: Self) -> bool {
        self.0 & other.0 != 0
    }

    /// Both sets together.
    pub fn union(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }
}

/// The fault-confinement state a controller reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ErrorState {
    /// Error active: normal operation.
    Active,
    /// An error counter reached 96.
    Warning,
    /// An error counter reached 128: the node sends passive error flags.
    Passive,
    /// Transmit error counter above 255: the node is off the bus.
    BusOff,
}

/// A bus error condition, decoded from one error frame (or made by the simulated bus).
///
/// The layout is that of a Linux CAN error frame (class bits + 8 data bytes), so a
/// SocketCAN error frame converts without loss and the same accessors work for both
/// backends. It is a small `Copy` value.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct BusEvent {
    classes: ErrorClasses,
    data: [u8; 8],
}

impl BusEvent {
    /// From the class bits and data bytes of an error frame.
    pub fn from_error_frame(class_bits: u32, data: &[u8]) -> Self {
        let mut bytes = [0u8; 8];
        let n = data.len().min(8);
        bytes[..n].copy_from_slice(&data[..n]);
        Self {
            classes: ErrorClasses::from_bits(class_bits),
            data: bytes,
        }
    }

    /// The controller went bus-off.
    pub fn bus_off() -> Self {
        Self::from_error_frame(ErrorClasses::BUS_OFF.bits(), &[])
    }

    /// The controller restarted after bus-off.
    pub fn restarted() -> Self {
        Self::from_error_frame(ErrorClasses::RESTARTED.bits(), &[])
    }

    /// A controller status change.
    pub fn controller(flags: ControllerFlags) -> Self {
        Self::from_error_frame(ErrorClasses::CONTROLLER.bits(), &[0, flags.bits()])
    }

    /// A transmission got no acknowledge.
    pub fn no_ack() -> Self {
        Self::from_error_frame(ErrorClasses::NO_ACK.bits(), &[])
    }

    /// The error classes set.
    pub fn classes(&self) -> ErrorClasses {
        self.classes
    }

    /// The 8 data bytes of the error frame.
    pub fn data(&self) -> &[u8; 8] {
        &self.data
    }

    /// Whether this reports bus-off.
    pub fn is_bus_off(&self) -> bool {
        self.classes.contains(ErrorClasses::BUS_OFF)
    }

    /// Controller flags, if this reports a controller problem.
    pub fn controller_flags(&self) -> Option<ControllerFlags> {
        self.classes
            .contains(ErrorClasses::CONTROLLER)
            .then(|| ControllerFlags::from_bits(self.data[1]))
    }

    /// The fault-confinement state this event reports, if it reports one.
    pub fn error_state(&self) -> Option<ErrorState> {
        if self.is_bus_off() {
            return Some(ErrorState::BusOff);
        }
        let flags = self.controller_flags()?;
        if flags.intersects(ControllerFlags::RX_PASSIVE.union(ControllerFlags::TX_PASSIVE)) {
            Some(ErrorState::Passive)
        } else if flags.intersects(ControllerFlags::RX_WARNING.union(ControllerFlags::TX_WARNING)) {
            Some(ErrorState::Warning)
        } else if flags.intersects(ControllerFlags::ACTIVE) {
            Some(ErrorState::Active)
        } else {
            None
        }
    }

    /// Transmit and receive error counters, if the event carries them.
    pub fn error_counters(&self) -> Option<(u8, u8)> {
        self.classes
            .contains(ErrorClasses::COUNTERS)
            .then_some((self.data[6], self.data[7]))
    }

    /// Protocol violation type and location bytes, if this reports one.
    pub fn protocol_violation(&self) -> Option<(u8, u8)> {
        self.classes
            .contains(ErrorClasses::PROTOCOL)
            .then_some((self.data[2], self.data[3]))
    }
}

impl embedded_can::Error for BusEvent {
    fn kind(&self) -> embedded_can::ErrorKind {
        use embedded_can::ErrorKind;
        if self.classes.contains(ErrorClasses::NO_ACK) {
            return ErrorKind::Acknowledge;
        }
        if let Some((types, location)) = self.protocol_violation() {
            // Linux CAN_ERR_PROT_*: BIT 0x01, FORM 0x02, STUFF 0x04, BIT0 0x08, BIT1 0x10;
            // locations CAN_ERR_PROT_LOC_CRC_SEQ 0x08 and CRC_DEL 0x18.
            if types & (0x01 | 0x08 | 0x10) != 0 {
                return ErrorKind::Bit;
            }
            if types & 0x04 != 0 {
                return ErrorKind::Stuff;
            }
            if location == 0x08 || location == 0x18 {
                return ErrorKind::Crc;
            }
            if types & 0x02 != 0 {
                return ErrorKind::Form;
            }
        }
        if let Some(flags) = self.controller_flags()
            && flags.intersects(ControllerFlags::RX_OVERFLOW.union(ControllerFlags::TX_OVERFLOW))
        {
            return ErrorKind::Overrun;
        }
        ErrorKind::Other
    }
}

impl fmt::Debug for BusEvent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "BusEvent({self})")
    }
}

impl fmt::Display for BusEvent {
    /// Names the classes set, e.g. `bus-off`, `controller(passive)`, `no-ack`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        const NAMES: [(ErrorClasses, &str); 10] = [
            (ErrorClasses::TX_TIMEOUT, "tx-timeout"),
            (ErrorClasses::LOST_ARBITRATION, "lost-arbitration"),
            (ErrorClasses::CONTROLLER, "controller"),
            (ErrorClasses::PROTOCOL, "protocol"),
            (ErrorClasses::TRANSCEIVER, "transceiver"),
            (ErrorClasses::NO_ACK, "no-ack"),
            (ErrorClasses::BUS_OFF, "bus-off"),
            (ErrorClasses::BUS_ERROR, "bus-error"),
            (ErrorClasses::RESTARTED, "restarted"),
            (ErrorClasses::COUNTERS, "counters"),
        ];
        let mut first = true;
        for (class, name) in NAMES {
            if self.classes.contains(class) {
                if !first {
                    f.write_str(",")?;
                }
                first = false;
                f.write_str(name)?;
                if class == ErrorClasses::CONTROLLER {
                    match self.error_state() {
                        Some(state) => write!(f, "({state:?})")?,
                        None => write!(f, "(0x{:02X})", self.data[1])?,
                    }
                }
                if class == ErrorClasses::COUNTERS {
                    write!(f, "(tx={},rx={})", self.data[6], self.data[7])?;
                }
            }
        }
        if first {
            write!(f, "unknown(0x{:X})", self.classes.bits())?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_can::{Error as _, ErrorKind};

    #[test]
    fn decodes_linux_error_frames() {
        // Controller went error passive on TX (CAN_ERR_CRTL, data[1] = TX_PASSIVE),
        // with counters (CAN_ERR_CNT) tx=130 rx=5.
        let ev = BusEvent::from_error_frame(0x004 | 0x200, &[0, 0x20, 0, 0, 0, 0, 130, 5]);
        assert_eq!(ev.error_state(), Some(ErrorState::Passive));
        assert_eq!(ev.error_counters(), Some((130, 5)));
        assert!(!ev.is_bus_off());
        assert_eq!(ev.to_string(), "controller(Passive),counters(tx=130,rx=5)");

        let off = BusEvent::from_error_frame(0x040, &[0; 8]);
        assert_eq!(off.error_state(), Some(ErrorState::BusOff));
        assert_eq!(off, BusEvent::bus_off());

        let warn = BusEvent::controller(ControllerFlags::RX_WARNING);
        assert_eq!(warn.error_state(), Some(ErrorState::Warning));
        assert_eq!(warn.kind(), ErrorKind::Other);
        let overflow = BusEvent::controller(ControllerFlags::RX_OVERFLOW);
        assert_eq!(overflow.kind(), ErrorKind::Overrun);
        assert_eq!(overflow.error_state(), None);
    }

    #[test]
    fn maps_to_embedded_can_kinds() {
        assert_eq!(BusEvent::no_ack().kind(), ErrorKind::Acknowledge);
        let stuff = BusEvent::from_error_frame(0x008, &[0, 0, 0x04, 0x0A]);
        assert_eq!(stuff.kind(), ErrorKind::Stuff);
        let crc = BusEvent::from_error_frame(0x008, &[0, 0, 0x00, 0x08]);
        assert_eq!(crc.kind(), ErrorKind::Crc);
        let form = BusEvent::from_error_frame(0x008, &[0, 0, 0x02, 0x19]);
        assert_eq!(form.kind(), ErrorKind::Form);
        let bit = BusEvent::from_error_frame(0x008, &[0, 0, 0x10, 0x0A]);
        assert_eq!(bit.kind(), ErrorKind::Bit);
        assert_eq!(BusEvent::bus_off().kind(), ErrorKind::Other);
    }
}
