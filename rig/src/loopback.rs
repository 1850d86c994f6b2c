//! A stand-in loopback port until can-port has its own (see can_port's backends).

use std::net::UdpSocket;

use can_port::clock::monotonic_now;
use can_port::{CanFrame, CanPort, MonotonicEpoch, PortCounters, PortError, Received, SendError};

use crate::error::{Result, RigError};

/// A port on a UDP socket on 127.0.0.1 that receives its own frames.
pub struct UdpLoopbackPort {
    sock: UdpSocket,
    epoch: MonotonicEpoch,
    counters: PortCounters,
}

impl UdpLoopbackPort {
    /// Opens the socket; timestamps on `epoch`.
    pub fn open(epoch: MonotonicEpoch) -> Result<Self> {
        let fail = |e| RigError::Invalid(format!("the UDP loopback socket: {e}"));
        let sock = UdpSocket::bind("127.0.0.1:0").map_err(fail)?;
        sock.connect(sock.local_addr().map_err(fail)?)
            .map_err(fail)?;
        sock.set_nonblocking(true).map_err(fail)?;
        Ok(Self {
            sock,
            epoch,
            counters: PortCounters::default(),
        })
    }

    fn io_error(&self, e: std::io::Error) -> PortError {
        PortError::Io {
            name: "loopback".to_string(),
            reason: e,
        }
    }
}

impl CanPort for UdpLoopbackPort {
    fn try_recv(&mut self) -> Result<Option<Received>, PortError> {
        let mut buf = [0u8; 16];
        match self.sock.recv(&mut buf) {
            Ok(16) => {
                let word = u32::from_le_bytes([buf[0], buf[1], buf[2], buf[3]]);
                let extended = word & 0x8000_0000 != 0;
                let len = usize::from(buf[4]).min(8);
                let frame = CanFrame::make_id(word & 0x1FFF_FFFF, extended)
                    .and_then(|id| CanFrame::classic(id, &buf[8..8 + len]))
                    .map_err(|e| PortError::Malformed {
                        name: "loopback".to_string(),
                        detail: e.to_string(),
                    })?;
                self.counters.received += 1;
                Ok(Some(Received::Frame {
                    frame,
                    timestamp: self.epoch.since(monotonic_now()),
                }))
            }
            Ok(n) => Err(PortError::Malformed {
                name: "loopback".to_string(),
                detail: format!("{n}-byte datagram"),
            }),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => Ok(None),
            Err(e) => Err(self.io_error(e)),
        }
    }

    fn try_send(&mut self, frame: &CanFrame) -> Result<(), SendError> {
        let mut buf = [0u8; 16];
        let word = frame.raw_id() | if frame.is_extended() { 0x8000_0000 } else { 0 };
        buf[..4].copy_from_slice(&word.to_le_bytes());
        let data = frame.data();
        let len = data.len().min(8);
        buf[4] = len as u8;
        buf[8..8 + len].copy_from_slice(&data[..len]);
        match self.sock.send(&buf) {
            Ok(_) => {
                self.counters.sent += 1;
                Ok(())
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                self.counters.queue_full += 1;
                Err(SendError::QueueFull)
            }
            Err(e) => Err(SendError::Port(self.io_error(e))),
        }
    }

    fn name(&self) -> &str {
        "loopback"
    }

    fn counters(&self) -> PortCounters {
        self.counters
    }
}
