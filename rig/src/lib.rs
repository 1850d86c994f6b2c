//! The HIL rig as a library: the parts of the bench wired into a rig and run, for the
//! `bench` command line and for tests and other programs in-process.
//!
//! - [`closed_loop`]: the one closed loop of plant, gateway and ECU nodes over any
//!   [`can_port::CanPort`]s and any [`can_port::Clock`].
//! - [`sim`]: the rig on two simulated buses in virtual time ([`RigSetup`],
//!   [`RigSetup::run_sim`]); every closed-loop run in virtual time goes through it.
//! - [`inputs`]: the rig's input files, each from a path or its embedded default.
//! - [`rt`]: real-time setup of a loop thread.
//!
//! This crate knows files and threads but not terminals or arguments: the `bench`
//! binary parses, calls in here, and prints.

#![deny(missing_docs)]

pub mod campaign;
pub mod can_rig;
pub mod closed_loop;
pub mod ecu;
pub mod error;
pub mod files;
pub mod gateway_run;
pub mod inputs;
pub mod plant_run;
pub mod rt;
pub mod run;
pub mod sim;

pub use closed_loop::{LoopOutcome, RigParts, RigPorts, VdcStep, drive};
pub use error::{Result, RigError};
pub use sim::{RigSetup, SimRun, Withhold, trace_of, withhold_script};
