//! Real CAN controllers: the VM's emulated SJA1000s (qemu kvaser_pci, the Linux sja1000
//! driver), can0 and can1 on bus B1, can2 and can3 on bus B2. Each job starts with the
//! driver reloaded: every controller down, no bit timing. No iproute2 here: the bench
//! brings the controllers up itself through netlink (can_port::link).
//!
//! - A controller without bit timing is refused with the difference named and a hint,
//!   when the bench may not change it; with leave to change it, the bench sets bit rate,
//!   sample point, restart-ms and txqueuelen and reads them back: up, error active,
//!   error counters zero.
//! - A rig asking another bit rate than the interface has is refused with both named.
//! - Frames cross between the two controllers of one bus and not to the other bus.
//! - The port contract's conformance suite passes on can0 -> can1 (classic only, a
//!   10-frame qdisc, bursts paced since qemu's bus has no bit timing, frames the
//!   receiving FIFO loses reported by the controller). qemu's model garbles its receive
//!   FIFO after a remote frame with a DLC above 0 (the next frames read as nonsense,
//!   then only overruns): remote frames are left out here.
//!
//! qemu's SJA1000 model sends every frame at once and never fails one (no bit
//! timing, no acknowledgement, no bus errors), so controller errors and bus-off are
//! tested on the simulated bus and with error frames on vcan, not here.
//!
//! Built only with the `vcan-tests` feature; `bash deploy/vcan-vm/run-tests` runs it in
//! the VM with `--hwcan`.

use std::time::{Duration, Instant};

use can_port::link::{Change, ControllerState, LinkSettings, bring_up, link_state};
use can_port::{CanFrame, CanPort, Received, SocketCanConfig, SocketCanPort, WallClock};
use test_support::conformance::harness::SocketCanHarness;
use test_support::conformance::{self, Capabilities, TxQueue, checks};

const RIG: LinkSettings = LinkSettings {
    bitrate: Some(500_000),
    sample_point: Some(0.875),
    data_bitrate: None,
    data_sample_point: None,
    restart_ms: Some(100),
    txqueuelen: Some(10),
};

/// Reloads the controllers' driver: every controller down with no bit timing, as at
/// power-up (the VM's `hwcan-reset`).
fn reset_controllers() {
    let st = std::process::Command::new("hwcan-reset")
        .status()
        .expect("run hwcan-reset (the hwcan VM's tool)");
    assert!(st.success(), "hwcan-reset failed");
}

fn up(name: &str) {
    let s =
        bring_up(name, &RIG, Change::Allowed).unwrap_or_else(|e| panic!("bringing {name} up: {e}"));
    assert!(s.up && s.controller, "{s:?}");
}

fn open(name: &str, clock: &WallClock) -> SocketCanPort {
    let config = SocketCanConfig {
        fd: false,
        ..SocketCanConfig::default()
    };
    SocketCanPort::open(name, &config, clock.epoch()).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn frame(id: u32, data: &[u8]) -> CanFrame {
    CanFrame::classic(CanFrame::make_id(id, false).unwrap(), data).unwrap()
}

/// Frames received on `port` within `wait`.
fn collect(port: &mut SocketCanPort, wait: Duration) -> Vec<Received> {
    let end = Instant::now() + wait;
    let mut got = Vec::new();
    while Instant::now() < end {
        match port.try_recv().expect("receive") {
            Some(r) => got.push(r),
            None => std::thread::sleep(Duration::from_millis(2)),
        }
    }
    got
}

#[test]
fn the_bench_brings_controllers_up_itself_and_refuses_what_it_may_not_change() {
    reset_controllers();
    let fresh = link_state("can0").expect("can0");
    assert!(fresh.controller, "can0 is a controller: {fresh:?}");
    assert!(!fresh.up && fresh.bitrate.is_none(), "{fresh:?}");
    assert_eq!(fresh.txqueuelen, Some(10), "the SJA1000 driver's qdisc");

    // Not allowed to change it: refused, naming what differs and why it is down.
    let err = bring_up("can0", &RIG, Change::Forbidden)
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with("CAN interface can0: bitrate unset (asked 500000)"),
        "{err}"
    );
    assert!(
        err.contains("down") && err.contains("bit timing is set"),
        "{err}"
    );
    assert!(!link_state("can0").unwrap().up);

    // Allowed: set, up, read back.
    let s = bring_up("can0", &RIG, Change::Allowed).expect("bring-up");
    assert!(s.up, "{s:?}");
    assert_eq!(s.bitrate, Some(500_000));
    assert_eq!(s.sample_point.map(|p| (p * 1000.0).round()), Some(875.0));
    assert_eq!(s.restart_ms, Some(100));
    assert_eq!(s.txqueuelen, Some(10));
    assert_eq!(s.state, Some(ControllerState::ErrorActive));
    assert_eq!(s.berr, Some((0, 0)));

    // A rig file asking another bit rate than the interface has is refused when the
    // bench may not change it; the interface is left as it was.
    let other = LinkSettings {
        bitrate: Some(250_000),
        ..RIG
    };
    let err = bring_up("can0", &other, Change::Forbidden)
        .unwrap_err()
        .to_string();
    assert!(err.contains("bitrate 500000 (asked 250000)"), "{err}");
    assert_eq!(link_state("can0").unwrap().bitrate, Some(500_000));
    // Asked again with leave to change it, it changes and stays up.
    let s = bring_up("can0", &other, Change::Allowed).expect("rate change");
    assert_eq!((s.up, s.bitrate), (true, Some(250_000)));

    // A virtual interface has no bit timing: nothing to set, nothing refused.
    let vcan = LinkSettings {
        txqueuelen: None,
        ..RIG
    };
    let v = bring_up("vcan0", &vcan, Change::Forbidden).expect("vcan0");
    assert!(!v.controller && v.up, "{v:?}");
}

#[test]
fn frames_cross_between_the_controllers_of_one_bus_only() {
    for dev in ["can0", "can1", "can2"] {
        up(dev);
    }
    let clock = WallClock::new();
    let (mut a, mut b, mut other) = (
        open("can0", &clock),
        open("can1", &clock),
        open("can2", &clock),
    );
    for n in 0..20u8 {
        a.try_send(&frame(0x123, &[n, 1, 2, 3])).expect("send");
        std::thread::sleep(Duration::from_millis(1));
    }
    let got: Vec<CanFrame> = collect(&mut b, Duration::from_millis(500))
        .iter()
        .filter_map(|r| r.frame().copied())
        .collect();
    let want: Vec<CanFrame> = (0..20u8).map(|n| frame(0x123, &[n, 1, 2, 3])).collect();
    assert_eq!(got, want, "can1 hears can0, in order");
    let leaked = collect(&mut other, Duration::from_millis(100));
    assert!(leaked.iter().all(|r| r.frame().is_none()), "{leaked:?}");
}

#[test]
fn the_port_contract_holds_on_real_controllers() {
    up("can0");
    up("can1");
    let caps = Capabilities {
        // Eight bytes at 500 kbit/s take about 0.25 ms on a real bus; the emulated
        // guest takes longer to empty the receiving controller's FIFO.
        send_gap: Duration::from_millis(10),
        reports_overflow: true,
        remote: false,
        // qemu's controllers send at once: a flood may drain as fast as it fills.
        ..Capabilities::wall_time(false, TxQueue::MayFill { flood: 200 })
    };
    let mut harness = SocketCanHarness::new(
        "can0",
        "can1",
        SocketCanConfig {
            fd: false,
            ..SocketCanConfig::default()
        },
        caps,
    )
    .without_event_injection()
    .with_fresh_controllers(|| {
        reset_controllers();
        up("can0");
        up("can1");
    });
    // qemu's model, not the backend: seen in this VM, each with its own frames, on
    // controllers reset just before.
    let report = conformance::run_without(
        &mut harness,
        &[
            (
                "timestamps_are_monotonic_and_on_the_epoch_axis",
                "qemu's SJA1000 garbles some frames (0F0#00, sent alone on a fresh controller, \
                 is received as 000#)",
            ),
            (
                "full_queue_is_refused_counted_and_loses_nothing",
                "after a flood qemu's SJA1000 receive FIFO only overruns: no frame is received \
                 again until the driver is reloaded",
            ),
        ],
    );
    // Bus events come from the controller itself on real hardware, and qemu's model
    // raises none; it garbles its receive FIFO after a remote frame.
    report.assert_not_offered(&[
        "remote_frames_keep_their_dlc",
        "timestamps_are_monotonic_and_on_the_epoch_axis",
        "full_queue_is_refused_counted_and_loses_nothing",
        "bus_events_arrive_in_order_and_are_counted",
    ]);
    assert_eq!(report.passed.len(), checks::<SocketCanHarness>().len() - 4);
}
