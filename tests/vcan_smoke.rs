//! Smoke test of the vcan VM (deploy/vcan-vm): the virtual CAN interfaces are up, a frame
//! written with `cansend` reaches `candump`, and the kernel gateway `cangw` forwards
//! between vcan0 and vcan1 only while its rule exists.
//!
//! Runs where real SocketCAN exists: inside the VM that `deploy/vcan-vm/run-tests` boots
//! (or on a host with vcan0/vcan1). Built only with the `vcan-tests` feature.

use std::time::Duration;

use integration_tests::candump::{
    Candump, LoggedFrame, parse_candump_line, run_tool, send_until, wait_for,
};

/// Reads a one-line sysfs attribute of a network interface.
fn net_attribute(interface: &str, attribute: &str) -> String {
    let path = format!("/sys/class/net/{interface}/{attribute}");
    std::fs::read_to_string(&path)
        .unwrap_or_else(|e| {
            panic!(
                "cannot read {path} ({e}): no {interface} here; this test needs real SocketCAN, \
                 run it through `bash deploy/vcan-vm/run-tests`"
            )
        })
        .trim()
        .to_string()
}

#[test]
fn candump_line_parser_reads_id_and_payload() {
    assert_eq!(
        parse_candump_line("(1797147073.002640) vcan1 123#DEADBEEF"),
        Some(LoggedFrame {
            time: 1_797_147_073.002_64,
            interface: "vcan1".into(),
            id: 0x123,
            data: vec![0xDE, 0xAD, 0xBE, 0xEF],
        })
    );
    assert_eq!(
        parse_candump_line("(0.000001) vcan0 18DAF110#"),
        Some(LoggedFrame {
            time: 0.000_001,
            interface: "vcan0".into(),
            id: 0x18DA_F110,
            data: vec![],
        })
    );
    assert_eq!(parse_candump_line("vcan0 123#00"), None);
    assert_eq!(parse_candump_line("(1.0) vcan0 123#0"), None);
    assert_eq!(parse_candump_line("(1.0) vcan0 12G#00"), None);
}

#[test]
fn vcan_interfaces_exist_and_are_up() {
    const ARPHRD_CAN: u32 = 280;
    const IFF_UP: u32 = 0x1;
    for interface in ["vcan0", "vcan1"] {
        let kind: u32 = net_attribute(interface, "type")
            .parse()
            .expect("numeric type");
        assert_eq!(kind, ARPHRD_CAN, "{interface} is not a CAN interface");
        let flags = net_attribute(interface, "flags");
        let flags = u32::from_str_radix(flags.trim_start_matches("0x"), 16).expect("hex flags");
        assert_ne!(flags & IFF_UP, 0, "{interface} is down (flags {flags:#x})");
        let queue: u32 = net_attribute(interface, "tx_queue_len")
            .parse()
            .expect("numeric tx_queue_len");
        assert!(queue >= 100, "{interface} txqueuelen {queue} is too short");
    }
}

#[test]
fn cansend_frame_reaches_candump() {
    // `-n 1`: candump exits after the first frame it sees. The send repeats only to cover
    // the moment before candump has bound its socket.
    let mut dump = Candump::start(&["-n", "1", "vcan0"]);
    send_until("vcan0", "123#DEADBEEF", || dump.exited());
    let frames = dump.finish(Duration::ZERO);
    assert_eq!(
        frames.iter().map(LoggedFrame::content).collect::<Vec<_>>(),
        vec![("vcan0", 0x123, &[0xDE, 0xAD, 0xBE, 0xEF][..])]
    );
}

#[test]
fn cangw_forwards_vcan0_to_vcan1_only_while_its_rule_exists() {
    // Flush leftovers so this test sees only its own rule.
    run_tool("cangw", &["-F"]);

    // Without a rule vcan0 and vcan1 are separate buses. Marker frames sent straight to
    // vcan1 prove candump was listening while the vcan0 frame went out.
    let dump = Candump::start(&["vcan1"]);
    send_until("vcan1", "7F0#AA", || dump.saw(0x7F0));
    run_tool("cansend", &["vcan0", "456#0102030405060708"]);
    run_tool("cansend", &["vcan1", "7F1#BB"]);
    wait_for("marker 7F1 on vcan1", || dump.saw(0x7F1));
    // The softirqs of two sends may run on two CPUs: leave a forwarded frame time to land.
    std::thread::sleep(Duration::from_millis(300));
    let frames = dump.finish(Duration::ZERO);
    assert!(
        frames.iter().all(|f| f.id != 0x456),
        "vcan1 received a vcan0 frame with no cangw rule: {frames:?}"
    );

    // With the rule, a frame sent on vcan0 shows up on vcan1, unchanged.
    run_tool("cangw", &["-A", "-s", "vcan0", "-d", "vcan1", "-e"]);
    let dump = Candump::start(&["vcan1"]);
    send_until("vcan0", "456#0102030405060708", || dump.saw(0x456));
    let frames = dump.finish(Duration::ZERO);
    run_tool("cangw", &["-F"]);
    assert!(!frames.is_empty());
    for frame in frames {
        assert_eq!(
            frame.content(),
            ("vcan1", 0x456, &[1, 2, 3, 4, 5, 6, 7, 8][..]),
            "cangw delivered something else on vcan1"
        );
    }
}
