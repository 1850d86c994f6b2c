//! The port contract (can_port::port) checked by the one conformance suite
//! (test_support::conformance) against the backends that run in-process: the
//! simulated bus (FD nodes, classic-only nodes, a 10-frame transmit queue) and the
//! UDP loopback. SocketCAN runs the same suite in the VM (tests/vcan_conformance.rs).

use can_port::{NodeOptions, SimConfig};
use test_support::conformance::harness::{LoopbackHarness, SimHarness};
use test_support::conformance::{self, checks};

/// Every check of the suite passed: none was left out as not offered.
fn passes_every_check(report: &conformance::Report) {
    report.assert_not_offered(&[]);
    assert_eq!(report.passed.len(), checks::<SimHarness>().len());
}

#[test]
fn simulated_bus_with_fd_nodes() {
    passes_every_check(&conformance::run(&mut SimHarness::fd()));
}

#[test]
fn simulated_bus_with_classic_only_nodes() {
    passes_every_check(&conformance::run(&mut SimHarness::classic_only()));
}

#[test]
fn simulated_bus_with_a_ten_frame_queue() {
    // The queue of a real controller's qdisc.
    let options = NodeOptions {
        tx_queue_len: Some(10),
        ..NodeOptions::default()
    };
    let mut harness = SimHarness::new(SimConfig::classic(500_000).unwrap(), options);
    passes_every_check(&conformance::run(&mut harness));
}

#[test]
fn udp_loopback() {
    passes_every_check(&conformance::run(&mut LoopbackHarness::new()));
}
