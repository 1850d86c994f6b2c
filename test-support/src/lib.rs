//! Test helpers shared by the workspace's crates, as a dev-dependency:
//!
//! - [`conformance`]: the one conformance suite of the [`can_port::CanPort`] contract,
//!   generic over the backend, with a harness per backend (simulated bus, loopback,
//!   SocketCAN);
//! - [`counting_alloc`]: a counting global allocator for the tests that check a path
//!   allocates nothing;
//! - [`mutate`]: the mutations of text files that the fuzz properties apply (byte
//!   flips, truncation, TOML-significant text, lines, numbers), with the rig DBC.
//!
//! It depends on `can-port` and `dbc` only (never on rt-plant, fault-scripts or
//! bench), so every crate of the workspace can use it.

#![deny(missing_docs)]

pub mod campaign_files;
pub mod conformance;
pub mod counting_alloc;
pub mod mutate;
