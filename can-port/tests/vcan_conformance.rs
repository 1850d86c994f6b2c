//! The port contract (can_port::port) checked by the one conformance suite
//! (test_support::conformance) against SocketCAN on vcan: FD sockets on vcan0, FD
//! sockets on an interface with the classic MTU (the kernel refuses FD frames), and
//! classic sockets (the port refuses them). Built only with the `vcan-tests` feature;
//! `bash deploy/vcan-vm/run-tests` runs it inside the qemu VM, which has vcan0 and
//! vcan1 up with MTU 72 and can-utils (cansend raises the bus events).

use std::process::Command;

use can_port::SocketCanConfig;
use test_support::conformance::harness::SocketCanHarness;
use test_support::conformance::{self, Harness, checks};

fn ip(args: &[&str]) {
    let out = Command::new("ip")
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run `ip {}`: {e}", args.join(" ")));
    assert!(
        out.status.success(),
        "`ip {}` failed: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn set_mtu(dev: &str, mtu: &str) {
    ip(&["link", "set", dev, "down"]);
    ip(&["link", "set", dev, "mtu", mtu]);
    ip(&["link", "set", dev, "up"]);
}

/// Gives an interface the classic MTU (16) for as long as it lives, then 72 again.
struct ClassicMtu(&'static str);

impl ClassicMtu {
    fn set(dev: &'static str) -> Self {
        set_mtu(dev, "16");
        Self(dev)
    }
}

impl Drop for ClassicMtu {
    fn drop(&mut self) {
        set_mtu(self.0, "72");
    }
}

/// Runs the suite; every check must have run (none left out as not offered).
fn passes_every_check<H: Harness>(harness: &mut H) {
    let report = conformance::run(harness);
    report.assert_not_offered(&[]);
    assert_eq!(report.passed.len(), checks::<H>().len());
}

#[test]
fn fd_sockets_on_vcan0() {
    passes_every_check(&mut SocketCanHarness::vcan(
        "vcan0",
        SocketCanConfig::default(),
        true,
    ));
}

#[test]
fn fd_sockets_on_an_interface_with_the_classic_mtu() {
    let _mtu = ClassicMtu::set("vcan1");
    passes_every_check(&mut SocketCanHarness::vcan(
        "vcan1",
        SocketCanConfig::default(),
        false,
    ));
}

#[test]
fn classic_sockets_on_vcan0() {
    let config = SocketCanConfig {
        fd: false,
        ..SocketCanConfig::default()
    };
    passes_every_check(&mut SocketCanHarness::vcan("vcan0", config, false));
}
