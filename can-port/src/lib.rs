//! CAN frames, one port abstraction over them, and one clock abstraction.
//!
//! `rt-plant` (the plant loop and ECUs) and `fault-scripts` (the gateway) are written
//! against these traits, so the same code runs on SocketCAN in wall time and on the
//! simulated bus in virtual time.
//!
//! - [`CanFrame`]: a `Copy` frame value (classic, remote, FD; standard or extended id).
//! - [`CanPort`]: non-blocking receive ([`Received`] frames and [`BusEvent`]s with
//!   timestamps) and a send that reports [`SendError::QueueFull`] instead of blocking.
//! - Backends: [`SocketCanPort`] (Linux SocketCAN, real interfaces and vcan),
//!   [`SimBus`] / [`SimPort`] (virtual-time bus with arbitration and bit timing) and
//!   [`LoopbackPort`] (frames as UDP datagrams on 127.0.0.1, for hosts without CAN).
//!   All keep one contract, written in [`port`] and checked against each by the
//!   conformance suite of the `test-support` crate.
//! - [`Clock`]: [`WallClock`] (absolute `CLOCK_MONOTONIC` deadlines),
//!   [`VirtualClock`] and [`SimClock`] (virtual time, the latter driving a [`SimBus`]).
//!
//! - Shared primitives of the rig: [`stats::Histogram`] (the one latency histogram) and
//!   [`rng::SeededRng`] (the one seeded random generator).
//!
//! Time everywhere is a [`core::time::Duration`] since the run's start (the clock's
//! epoch).

#![deny(missing_docs)]

pub mod candump;
pub mod clock;
pub mod e2e;
pub mod frame;
#[cfg(target_os = "linux")]
pub mod link;
#[cfg(target_os = "linux")]
pub mod loopback;
#[cfg(target_os = "linux")]
pub mod poll_clock;
pub mod port;
pub mod rng;
pub mod sim;
#[cfg(target_os = "linux")]
pub mod socketcan_port;
pub mod stats;
#[cfg(target_os = "linux")]
mod sys;
pub mod timing;

pub use clock::{Clock, MonotonicEpoch, Ready, SimClock, VirtualClock, WallClock};
pub use frame::{CanFrame, FrameError, FrameKind};
#[cfg(target_os = "linux")]
pub use loopback::{LoopbackConfig, LoopbackPort};
#[cfg(target_os = "linux")]
pub use poll_clock::PollClock;
pub use port::{
    BusEvent, CanPort, ControllerFlags, ErrorClasses, ErrorState, PortCounters, PortError,
    Received, SendError,
};
pub use sim::{BusStats, IdStats, NodeOptions, NodeStats, SimBus, SimConfig, SimPort, TxOrder};
#[cfg(target_os = "linux")]
pub use socketcan_port::{IdFilter, SocketCanConfig, SocketCanPort};
pub use timing::{BitTiming, FrameBits};
