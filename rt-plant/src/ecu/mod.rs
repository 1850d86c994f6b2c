//! Emulated ECUs: the VDC and the ABS as pure step functions, their CAN interface on
//! the rig DBC, and sensor models. The closed loop with the vehicle is the rig
//! library's (the plant, the gateway and these nodes on simulated buses or CAN).
//!
//! - [`vdc`]: the VDC strategy (yaw-rate reference, yaw-moment control by single-wheel
//!   braking, input diagnostics with fallbacks); `Vdc::step(now, inputs) -> output`.
//! - [`abs`]: the ABS strategy (per-wheel slip control on braking).
//! - [`params`]: their calibrations as TOML (`data/ecu/vdc.toml`, `data/ecu/abs.toml`).
//! - [`sensors`]: offset, noise and delay per sensor signal, seeded.
//! - [`wire`]: rig-DBC messages compiled for encoding and decoding with alive
//!   counters and CRC8 J1850 checksums.
//! - [`vdc_node`]: the VDC on CAN (the `bench ecu vdc` process and the rig's runs in
//!   virtual time use the same node).
//! - [`fmvss`]: FMVSS 126 reference angle, amplitude series and criteria.
//!
//! Nothing here reads a clock or opens a socket: time and ports are handed in.

pub mod abs;
pub mod fmvss;
pub mod params;
pub mod sensors;
pub mod vdc;
pub mod vdc_node;
pub mod wire;

pub use abs::{Abs, AbsOutput};
pub use params::{AbsParams, VdcParams};
pub use vdc::{Vdc, VdcInputs, VdcMode, VdcOutput};
pub use vdc_node::VdcNode;
