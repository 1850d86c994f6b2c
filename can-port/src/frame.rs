//! A CAN frame value type: classic, remote or FD, standard or extended id.
//!
//! Frames are `Copy` and fixed-size so the real-time loop and the gateway can move
//! them without allocating.

use embedded_can::{ExtendedId, Id, StandardId};

/// Largest payload of a CAN FD frame.
pub const MAX_FD_LEN: usize = 64;
/// Largest payload of a classic CAN frame.
pub const MAX_CLASSIC_LEN: usize = 8;

/// The payload lengths a CAN FD frame can carry (DLC 0..=15).
pub const FD_LENGTHS: [u8; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// Classic data, classic remote request, or FD data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FrameKind {
    /// Classic CAN data frame (0..=8 bytes).
    Classic,
    /// Classic CAN remote transmission request; `len` is the requested DLC.
    Remote,
    /// CAN FD data frame.
    Fd {
        /// Bit-rate switch: the data phase runs at the data bit rate.
        brs: bool,
        /// Error state indicator of the transmitter.
        esi: bool,
    },
}

/// Why a frame could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The id does not fit its format (standard above 0x7FF, extended above 0x1FFFFFFF).
    #[error("identifier 0x{id:X} does not fit a {} id", if *.extended { "29-bit extended" } else { "11-bit standard" })]
    BadId {
        /// The id given.
        id: u32,
        /// Whether an extended id was asked for.
        extended: bool,
    },
    /// The payload is too long for the frame kind, or not a valid FD length.
    #[error("payload of {len} bytes is not valid for a {kind} frame")]
    BadLength {
        /// The length given.
        len: usize,
        /// "classic" or "FD".
        kind: &'static str,
    },
}

/// One CAN frame.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: Id,
    kind: FrameKind,
    len: u8,
    data: [u8; MAX_FD_LEN],
}

impl CanFrame {
    /// A classic data frame with a standard or extended id.
    pub fn classic(id: Id, data: &[u8]) -> Result<Self, FrameError> {
        if data.len() > MAX_CLASSIC_LEN {
            return Err(FrameError::BadLength {
                len: data.len(),
                kind: "classic",
            });
        }
        Ok(Self::from_parts(id, FrameKind::Classic, data))
    }

    /// A CAN FD data frame; `data.len()` must be one of [`FD_LENGTHS`].
    pub fn fd(id: Id, data: &[u8], brs: bool) -> Result<Self, FrameError> {
        if !FD_LENGTHS.contains(&(data.len().min(255) as u8)) || data.len() > MAX_FD_LEN {
            return Err(FrameError::BadLength {
                len: data.len(),
                kind: "FD",
            });
        }
        Ok(Self::from_parts(
            id,
            FrameKind::Fd { brs, esi: false },
            data,
        ))
    }

    /// A remote request for `dlc` bytes.
    pub fn remote(id: Id, dlc: u8) -> Result<Self, FrameError> {
        if usize::from(dlc) > MAX_CLASSIC_LEN {
            return Err(FrameError::BadLength {
                len: usize::from(dlc),
                kind: "classic",
            });
        }
        let mut f = Self::from_parts(id, FrameKind::Remote, &[]);
        f.len = dlc;
        Ok(f)
    }

    /// Builds an id from a raw number and a format flag, checking its range.
    pub fn make_id(id: u32, extended: bool) -> Result<Id, FrameError> {
        let bad = FrameError::BadId { id, extended };
        if extended {
            ExtendedId::new(id).map(Id::Extended).ok_or(bad)
        } else {
            u16::try_from(id)
                .ok()
                .and_then(StandardId::new)
                .map(Id::Standard)
                .ok_or(bad)
        }
    }

    fn from_parts(id: Id, kind: FrameKind, data: &[u8]) -> Self {
        let mut buf = [0u8; MAX_FD_LEN];
        buf[..data.len()].copy_from_slice(data);
        CanFrame {
            id,
            kind,
            len: data.len() as u8,
            data: buf,
        }
    }

    /// The identifier.
    pub fn id(&self) -> Id {
        self.id
    }

    /// The identifier as a number, without the format.
    pub fn raw_id(&self) -> u32 {
        match self.id {
            Id::Standard(s) => u32::from(s.as_raw()),
            Id::Extended(e) => e.as_raw(),
        }
    }

    /// Whether the id is 29-bit extended.
    pub fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }

    /// Classic, remote or FD.
    pub fn kind(&self) -> FrameKind {
        self.kind
    }

    /// Whether this is a CAN FD frame.
    pub fn is_fd(&self) -> bool {
        matches!(self.kind, FrameKind::Fd { .. })
    }

    /// The payload (empty for a remote frame).
    pub fn data(&self) -> &[u8] {
        match self.kind {
            FrameKind::Remote => &[],
            _ => &self.data[..usize::from(self.len)],
        }
    }

    /// The payload, writable in place (its length cannot change here).
    pub fn data_mut(&mut self) -> &mut [u8] {
        match self.kind {
            FrameKind::Remote => &mut [],
            _ => &mut self.data[..usize::from(self.len)],
        }
    }

    /// Payload length in bytes (the requested length for a remote frame).
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// Whether the payload is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The data length code on the wire (for FD, the code of the padded length).
    pub fn dlc(&self) -> u8 {
        if self.len <= 8 {
            self.len
        } else {
            FD_LENGTHS
                .iter()
                .position(|&l| l >= self.len)
                .map_or(15, |p| p as u8)
        }
    }

    /// Sets the error state indicator of an FD frame (as received from an
    /// error-passive transmitter); other kinds are returned unchanged.
    pub fn with_esi(mut self, esi: bool) -> Self {
        if let FrameKind::Fd { brs, .. } = self.kind {
            self.kind = FrameKind::Fd { brs, esi };
        }
        self
    }

    /// Replaces the id, keeping kind and payload.
    pub fn with_id(mut self, id: Id) -> Self {
        self.id = id;
        self
    }

    /// Replaces the payload length, padding with zeros when it grows. Fails when the
    /// new length is not valid for the frame kind.
    pub fn set_len(&mut self, len: usize) -> Result<(), FrameError> {
        let ok = match self.kind {
            FrameKind::Classic | FrameKind::Remote => len <= MAX_CLASSIC_LEN,
            FrameKind::Fd { .. } => len <= MAX_FD_LEN && FD_LENGTHS.contains(&(len as u8)),
        };
        if !ok {
            return Err(FrameError::BadLength {
                len,
                kind: if self.is_fd() { "FD" } else { "classic" },
            });
        }
        // Bytes past the length stay zero, so two frames with the same id, kind and
        // payload are equal (and hash alike) however they were made.
        let old = usize::from(self.len);
        if len > old {
            self.data[old..len].fill(0);
        } else {
            self.data[len..old].fill(0);
        }
        self.len = len as u8;
        Ok(())
    }
}

impl core::fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{self}")
    }
}

impl core::fmt::Display for CanFrame {
    /// candump notation: `123#DEADBEEF`, `12345678#00`, `123#R4`, `123##1AABB`.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        if self.is_extended() {
            write!(f, "{:08X}", self.raw_id())?;
        } else {
            write!(f, "{:03X}", self.raw_id())?;
        }
        match self.kind {
            FrameKind::Remote => write!(f, "#R{}", self.len)?,
            FrameKind::Classic => {
                f.write_str("#")?;
                for b in self.data() {
                    write!(f, "{b:02X}")?;
                }
            }
            FrameKind::Fd { brs, esi } => {
                write!(f, "##{:X}", u8::from(brs) | (u8::from(esi) << 1))?;
                for b in self.data() {
                    write!(f, "{b:02X}")?;
                }
            }
        }
        Ok(())
    }
}

impl embedded_can::Frame for CanFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        let id = id.into();
        if data.len() <= MAX_CLASSIC_LEN {
            CanFrame::classic(id, data).ok()
        } else {
            CanFrame::fd(id, data, true).ok()
        }
    }

    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        CanFrame::remote(id.into(), u8::try_from(dlc).ok()?).ok()
    }

    fn is_extended(&self) -> bool {
        CanFrame::is_extended(self)
    }

    fn is_remote_frame(&self) -> bool {
        matches!(self.kind, FrameKind::Remote)
    }

    fn id(&self) -> Id {
        self.id
    }

    fn dlc(&self) -> usize {
        usize::from(CanFrame::dlc(self))
    }

    fn data(&self) -> &[u8] {
        CanFrame::data(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn candump_notation() {
        let id = CanFrame::make_id(0x123, false).unwrap();
        let f = CanFrame::classic(id, &[0xde, 0xad]).unwrap();
        assert_eq!(f.to_string(), "123#DEAD");
        let id = CanFrame::make_id(0x1F334455, true).unwrap();
        let f = CanFrame::fd(id, &[0u8; 12], true).unwrap();
        assert_eq!(f.dlc(), 9);
        assert!(f.to_string().starts_with("1F334455##1"));
        assert!(CanFrame::fd(id, &[0u8; 13], true).is_err());
        assert!(CanFrame::make_id(0x800, false).is_err());
    }

    #[test]
    fn set_len_pads_with_zeros() {
        let id = CanFrame::make_id(0x10, false).unwrap();
        let mut f = CanFrame::classic(id, &[1, 2, 3, 4]).unwrap();
        f.set_len(2).unwrap();
        assert_eq!(f, CanFrame::classic(id, &[1, 2]).unwrap());
        f.set_len(4).unwrap();
        assert_eq!(f.data(), &[1, 2, 0, 0]);
        assert!(f.set_len(9).is_err());
    }
}
