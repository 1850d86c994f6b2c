//! The SocketCAN backend against real kernel SocketCAN: vcan0 and vcan1 up, can-utils
//! (candump, cansend) and `ip` on the PATH, run as root. Built only with the
//! `vcan-tests` feature; `bash deploy/vcan-vm/run-tests` runs it inside a qemu VM
//! because the development kernel has no CAN.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use can_port::socketcan_port::{IdFilter, SocketCanConfig, SocketCanPort};
use can_port::{
    CanFrame, CanPort, Clock, ErrorState, FrameKind, MonotonicEpoch, PortError, Received,
    SendError, WallClock,
};
use test_support::counting_alloc::{CountingAllocator, allocations_during};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// The tests share vcan0/vcan1 and change interfaces; run them one at a time even if
/// the harness is given several threads.
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn run(cmd: &str, args: &[&str]) {
    let out = Command::new(cmd).args(args).output().unwrap_or_else(|e| {
        panic!(
            "cannot run `{cmd} {}`: {e} (is it installed in the VM?)",
            args.join(" ")
        )
    });
    assert!(
        out.status.success(),
        "`{cmd} {}` failed: {}{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn sid(id: u32) -> embedded_can::Id {
    CanFrame::make_id(id, false).unwrap()
}

fn eid(id: u32) -> embedded_can::Id {
    CanFrame::make_id(id, true).unwrap()
}

fn open(iface: &str, config: &SocketCanConfig) -> SocketCanPort {
    SocketCanPort::open(iface, config, MonotonicEpoch::now())
        .unwrap_or_else(|e| panic!("opening {iface}: {e} (vcan0/vcan1 must be up)"))
}

fn filtered(filters: Vec<IdFilter>) -> SocketCanConfig {
    SocketCanConfig {
        filters,
        ..SocketCanConfig::default()
    }
}

/// Polls until a frame arrives or `timeout` passes.
fn recv_frame(port: &mut SocketCanPort, timeout: Duration) -> Option<(CanFrame, Duration)> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        match port.try_recv().expect("receive") {
            Some(Received::Frame { frame, timestamp }) => return Some((frame, timestamp)),
            Some(Received::Event { .. }) => {}
            None => std::thread::sleep(Duration::from_millis(1)),
        }
    }
    None
}

/// Everything that arrives within `window`.
fn drain(port: &mut SocketCanPort, window: Duration) -> Vec<Received> {
    let deadline = Instant::now() + window;
    let mut got = Vec::new();
    while Instant::now() < deadline {
        match port.try_recv().expect("receive") {
            Some(rx) => got.push(rx),
            None => std::thread::sleep(Duration::from_millis(1)),
        }
    }
    got
}

#[test]
fn send_and_receive_between_two_sockets() {
    let _g = serial();
    let mut rx = open(
        "vcan0",
        &filtered(vec![
            IdFilter::exact(sid(0x101)),
            IdFilter::exact(eid(0x1234567)),
        ]),
    );
    let mut tx = open("vcan0", &SocketCanConfig::default());
    let frames = [
        CanFrame::classic(sid(0x101), &[1, 2, 3]).unwrap(),
        CanFrame::classic(eid(0x1234567), &[0xAA; 8]).unwrap(),
        CanFrame::remote(sid(0x101), 4).unwrap(),
        CanFrame::classic(sid(0x101), &[]).unwrap(),
    ];
    for f in &frames {
        tx.try_send(f).expect("send");
    }
    for want in &frames {
        let (got, _) = recv_frame(&mut rx, Duration::from_secs(2))
            .unwrap_or_else(|| panic!("{want} not received"));
        assert_eq!(&got, want);
    }
    assert_eq!(tx.counters().sent, 4);
    assert_eq!(rx.counters().received, 4);
    assert!(rx.try_recv().unwrap().is_none());
}

#[test]
fn own_messages_are_off_by_default_but_others_see_them() {
    let _g = serial();
    let only = || filtered(vec![IdFilter::exact(sid(0x102))]);
    let mut sender = open("vcan0", &only());
    let mut other = open("vcan0", &only());
    let mut echoing = open(
        "vcan0",
        &SocketCanConfig {
            recv_own_msgs: true,
            ..only()
        },
    );
    let f = CanFrame::classic(sid(0x102), &[0x42]).unwrap();
    sender.try_send(&f).unwrap();
    let (got, _) = recv_frame(&mut other, Duration::from_secs(2)).expect("local loopback is on");
    assert_eq!(got, f);
    assert!(
        drain(&mut sender, Duration::from_millis(200)).is_empty(),
        "the sender read its own frame back"
    );
    // The echoing socket also sees the sender's frame, then its own.
    assert_eq!(
        recv_frame(&mut echoing, Duration::from_secs(2)).unwrap().0,
        f
    );
    let mine = CanFrame::classic(sid(0x102), &[0x43]).unwrap();
    echoing.try_send(&mine).unwrap();
    assert_eq!(
        recv_frame(&mut echoing, Duration::from_secs(2)).unwrap().0,
        mine
    );
}

#[test]
fn filters_select_ids_and_formats() {
    let _g = serial();
    let mut range = open("vcan0", &filtered(vec![IdFilter::standard(0x200, 0x7F0)]));
    let mut ext_only = open(
        "vcan0",
        &filtered(vec![IdFilter::extended(0x205, 0x1FFF_FFFF)]),
    );
    let mut not_range = open(
        "vcan0",
        &filtered(vec![IdFilter::standard(0x200, 0x700).inverted()]),
    );
    let mut tx = open("vcan0", &SocketCanConfig::default());
    let in_range = CanFrame::classic(sid(0x205), &[1]).unwrap();
    let out_of_range = CanFrame::classic(sid(0x215), &[2]).unwrap();
    let extended = CanFrame::classic(eid(0x205), &[3]).unwrap();
    let far = CanFrame::classic(sid(0x505), &[4]).unwrap();
    for f in [&in_range, &out_of_range, &extended, &far] {
        tx.try_send(f).unwrap();
    }
    let frames = |rx: Vec<Received>| -> Vec<CanFrame> {
        rx.iter().filter_map(|r| r.frame().copied()).collect()
    };
    let window = Duration::from_millis(300);
    assert_eq!(frames(drain(&mut range, window)), vec![in_range]);
    assert_eq!(frames(drain(&mut ext_only, window)), vec![extended]);
    // Inverted: all that is not a standard 0x2xx frame, extended frames included.
    assert_eq!(frames(drain(&mut not_range, window)), vec![extended, far]);
}

#[test]
fn fd_frames_round_trip_on_an_fd_interface() {
    let _g = serial();
    let dev = "vcanfd0";
    let _ = Command::new("ip").args(["link", "del", dev]).output();
    run("ip", &["link", "add", "dev", dev, "type", "vcan"]);
    run("ip", &["link", "set", dev, "mtu", "72"]);
    run("ip", &["link", "set", dev, "up"]);
    let mut rx = open(dev, &SocketCanConfig::default());
    let mut tx = open(dev, &SocketCanConfig::default());
    let data: Vec<u8> = (0..64u8).collect();
    let frames = [
        CanFrame::fd(sid(0x321), &data, true).unwrap(),
        CanFrame::fd(eid(0x1ABCDEF), &data[..12], false).unwrap(),
        CanFrame::fd(sid(0x7FF), &[0x11; 8], true).unwrap(),
        CanFrame::classic(sid(0x320), &[9, 9]).unwrap(),
    ];
    for f in &frames {
        tx.try_send(f).expect("send FD");
    }
    for want in &frames {
        let (got, _) =
            recv_frame(&mut rx, Duration::from_secs(2)).unwrap_or_else(|| panic!("{want} lost"));
        assert_eq!(&got, want);
        assert_eq!(got.is_fd(), want.is_fd());
    }
    assert_eq!(
        rx.try_recv().unwrap().and_then(|r| r.frame().copied()),
        None
    );
    // FD on a classic socket is refused before any syscall.
    let mut classic = open(
        dev,
        &SocketCanConfig {
            fd: false,
            ..SocketCanConfig::default()
        },
    );
    assert!(matches!(
        classic.try_send(&frames[0]),
        Err(SendError::Unsupported { .. })
    ));
    // With the classic MTU the kernel refuses FD frames (EINVAL): Unsupported.
    drop((rx, tx, classic));
    run("ip", &["link", "set", dev, "down"]);
    run("ip", &["link", "set", dev, "mtu", "16"]);
    run("ip", &["link", "set", dev, "up"]);
    let mut mtu16 = open(dev, &SocketCanConfig::default());
    let refused = mtu16.try_send(&frames[0]);
    let classic_ok = mtu16.try_send(&frames[3]);
    run("ip", &["link", "del", dev]);
    match refused {
        Err(SendError::Unsupported { .. }) => {}
        other => panic!("FD frame on an MTU-16 interface gave {other:?}"),
    }
    classic_ok.expect("classic frame on an MTU-16 interface");
    assert_eq!(
        frames[0].kind(),
        FrameKind::Fd {
            brs: true,
            esi: false
        }
    );
}

#[test]
fn receive_timestamps_are_monotonic_and_close_to_now() {
    let _g = serial();
    let clock = WallClock::new();
    let cfg = filtered(vec![IdFilter::exact(sid(0x103))]);
    let mut rx = SocketCanPort::open("vcan0", &cfg, clock.epoch()).unwrap();
    let mut tx = SocketCanPort::open("vcan0", &cfg, clock.epoch()).unwrap();
    let mut last = Duration::ZERO;
    for k in 0..50u8 {
        let before_send = clock.now();
        tx.try_send(&CanFrame::classic(sid(0x103), &[k]).unwrap())
            .unwrap();
        let (frame, ts) = recv_frame(&mut rx, Duration::from_secs(2)).expect("frame");
        let after_recv = clock.now();
        assert_eq!(frame.data(), &[k]);
        assert!(ts >= last, "timestamp went back: {ts:?} after {last:?}");
        // The kernel stamp is taken between our send and our read (1 ms of slack for
        // the realtime/monotonic conversion).
        assert!(
            ts + Duration::from_millis(1) >= before_send,
            "stamp {ts:?} before the send at {before_send:?}"
        );
        assert!(
            ts <= after_recv,
            "stamp {ts:?} after the read at {after_recv:?}"
        );
        assert!(
            after_recv - ts < Duration::from_millis(200),
            "stamp {ts:?} too far from now {after_recv:?}"
        );
        last = ts;
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Spawns a reader thread over a child's stdout, giving lines through a channel.
fn lines_of(child: &mut std::process::Child) -> mpsc::Receiver<String> {
    let stdout = child.stdout.take().expect("piped stdout");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

#[test]
fn candump_sees_the_frames_we_send() {
    let _g = serial();
    let epoch = MonotonicEpoch::now();
    let mut tx = open("vcan0", &SocketCanConfig::default());
    let mut rx =
        SocketCanPort::open("vcan0", &filtered(vec![IdFilter::exact(sid(0x333))]), epoch).unwrap();
    // The kernel switches arrival stamping on from a work queue when the first
    // timestamping socket opens; until then frames are stamped when read. Give it time.
    std::thread::sleep(Duration::from_millis(100));
    let mut child = Command::new("candump")
        .args(["-L", "vcan0,333:7FF"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("cannot start candump (can-utils missing in the VM?)");
    let lines = lines_of(&mut child);
    // candump needs a moment to bind; resend (with a counter byte) until it prints.
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut line = None;
    let mut sent = Vec::new();
    while Instant::now() < deadline && line.is_none() {
        let frame = CanFrame::classic(sid(0x333), &[0xC0, 0xFF, 0xEE, sent.len() as u8]).unwrap();
        tx.try_send(&frame).unwrap();
        sent.push(frame);
        line = lines.recv_timeout(Duration::from_millis(200)).ok();
    }
    let _ = child.kill();
    let _ = child.wait();
    let line = line.expect("candump printed nothing in 10 s");
    // `(1700000000.000100) vcan0 333#C0FFEE03`
    let fields: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(fields.len(), 3, "unexpected candump line {line:?}");
    assert_eq!(fields[1], "vcan0");
    let printed = sent
        .iter()
        .find(|f| f.to_string() == fields[2])
        .unwrap_or_else(|| panic!("candump printed {line:?}, not one of our frames"));
    let stamp = fields[0]
        .strip_prefix('(')
        .and_then(|s| s.strip_suffix(')'))
        .and_then(|s| s.split_once('.'))
        .and_then(|(secs, micros)| {
            Some(Duration::new(
                secs.parse().ok()?,
                micros.parse::<u32>().ok()? * 1000,
            ))
        })
        .unwrap_or_else(|| panic!("no timestamp in {line:?}"));

    // Both sockets got the same kernel stamp; ours, converted to run time, must map
    // back to candump's CLOCK_REALTIME reading.
    let ours = std::iter::from_fn(|| rx.try_recv().unwrap())
        .filter_map(|r| match r {
            Received::Frame { frame, timestamp } if frame == *printed => Some(timestamp),
            _ => None,
        })
        .next()
        .expect("our port did not get the frame candump printed");
    // One instant on both clocks, read as a tight pair: two separate reads would add
    // any guest stall between them to the offset (seen once: 2.8 ms).
    let (mono, real) = can_port::clock::clock_pair();
    let offset = real - mono;
    let ours_realtime = epoch.as_monotonic() + ours + offset;
    let diff = ours_realtime.abs_diff(stamp);
    println!("candump stamp {stamp:?}, ours {ours_realtime:?}, diff {diff:?}");
    assert!(
        diff < Duration::from_millis(1),
        "our timestamp maps to {ours_realtime:?}, candump says {stamp:?}"
    );
}

#[test]
fn frames_from_cansend_are_received() {
    let _g = serial();
    let mut rx = open(
        "vcan0",
        &filtered(vec![
            IdFilter::exact(sid(0x123)),
            IdFilter::exact(eid(0x1ABCDE00)),
        ]),
    );
    run("cansend", &["vcan0", "123#DEADBEEF"]);
    let (f, _) = recv_frame(&mut rx, Duration::from_secs(2)).expect("cansend frame not received");
    assert_eq!(f.raw_id(), 0x123);
    assert!(!f.is_extended());
    assert_eq!(f.kind(), FrameKind::Classic);
    assert_eq!(f.data(), &[0xDE, 0xAD, 0xBE, 0xEF]);
    run("cansend", &["vcan0", "1ABCDE00#R3"]);
    let (f, _) = recv_frame(&mut rx, Duration::from_secs(2)).expect("remote frame not received");
    assert!(f.is_extended());
    assert_eq!(f.kind(), FrameKind::Remote);
    assert_eq!(f.len(), 3);
}

#[test]
fn error_frames_become_typed_bus_events() {
    let _g = serial();
    // can-utils sends an error frame for an 8-digit id with CAN_ERR_FLAG (0x20000000);
    // on vcan it reaches every socket whose error mask matches, like a driver's would.
    let mut port = open("vcan0", &filtered(vec![IdFilter::exact(sid(0x7F0))]));
    let mut deaf = open(
        "vcan0",
        &SocketCanConfig {
            error_events: false,
            ..SocketCanConfig::default()
        },
    );
    run("cansend", &["vcan0", "20000040#0000000000000000"]); // bus-off
    run("cansend", &["vcan0", "20000204#0020000000008205"]); // controller TX passive, counters
    let events: Vec<_> = drain(&mut port, Duration::from_millis(300))
        .into_iter()
        .filter_map(|r| r.event().copied())
        .collect();
    assert_eq!(events.len(), 2, "events: {events:?}");
    assert!(events[0].is_bus_off());
    assert_eq!(events[0].error_state(), Some(ErrorState::BusOff));
    assert_eq!(events[1].error_state(), Some(ErrorState::Passive));
    assert_eq!(events[1].error_counters(), Some((0x82, 0x05)));
    assert_eq!(port.counters().events, 2);
    assert!(
        drain(&mut deaf, Duration::from_millis(100))
            .iter()
            .all(|r| r.event().is_none()),
        "error events arrived with error_events off"
    );
}

#[test]
fn interface_down_is_a_typed_error_not_a_panic() {
    let _g = serial();
    let mut port = open("vcan1", &SocketCanConfig::default());
    assert!(port.try_recv().unwrap().is_none());
    run("ip", &["link", "set", "vcan1", "down"]);
    let r = port.try_recv();
    let s = port.try_send(&CanFrame::classic(sid(0x10), &[1]).unwrap());
    run("ip", &["link", "set", "vcan1", "up"]);
    match r {
        Err(PortError::InterfaceDown { name }) => assert_eq!(name, "vcan1"),
        other => panic!("receive on a downed interface gave {other:?}"),
    }
    assert!(
        matches!(s, Err(SendError::Port(PortError::InterfaceDown { .. }))),
        "send on a downed interface gave {s:?}"
    );
    // Back up: the port works again.
    assert!(port.try_recv().unwrap().is_none());
    port.try_send(&CanFrame::classic(sid(0x10), &[2]).unwrap())
        .expect("send after the interface came back");

    // A removed interface stays down for this socket.
    let dev = "vcangone0";
    let _ = Command::new("ip").args(["link", "del", dev]).output();
    run("ip", &["link", "add", "dev", dev, "type", "vcan"]);
    run("ip", &["link", "set", dev, "up"]);
    let mut gone = open(dev, &SocketCanConfig::default());
    run("ip", &["link", "del", dev]);
    for _ in 0..3 {
        assert!(
            matches!(gone.try_recv(), Err(PortError::InterfaceDown { .. })),
            "receive on a removed interface did not say InterfaceDown"
        );
    }
    assert!(matches!(
        gone.try_send(&CanFrame::classic(sid(0x10), &[3]).unwrap()),
        Err(SendError::Port(PortError::InterfaceDown { .. }))
    ));
}

#[test]
fn a_flood_never_blocks_and_full_queue_counts_add_up() {
    let _g = serial();
    let mut tx = open(
        "vcan0",
        &SocketCanConfig {
            send_buffer: Some(1), // the kernel raises it to its minimum
            ..SocketCanConfig::default()
        },
    );
    let mut rx = open(
        "vcan0",
        &SocketCanConfig {
            recv_buffer: Some(8 << 20),
            ..filtered(vec![IdFilter::exact(sid(0x104))])
        },
    );
    let frame = CanFrame::classic(sid(0x104), &[0x55; 8]).unwrap();
    let attempts = 50_000u64;
    let (mut ok, mut full) = (0u64, 0u64);
    let start = Instant::now();
    for _ in 0..attempts {
        match tx.try_send(&frame) {
            Ok(()) => ok += 1,
            Err(SendError::QueueFull) => full += 1,
            Err(e) => panic!("flood send failed: {e}"),
        }
    }
    let elapsed = start.elapsed();
    println!("flood: {ok} sent, {full} queue-full in {elapsed:?}");
    assert_eq!(ok + full, attempts);
    assert_eq!(tx.counters().sent, ok);
    assert_eq!(tx.counters().queue_full, full);
    assert!(ok > 0, "no frame at all got through");
    // Read what reached the receiver until it has been quiet for 200 ms.
    let mut received = 0u64;
    let mut quiet_since = Instant::now();
    while quiet_since.elapsed() < Duration::from_millis(200) {
        match rx.try_recv().unwrap() {
            Some(_) => {
                received += 1;
                quiet_since = Instant::now();
            }
            None => std::thread::sleep(Duration::from_millis(1)),
        }
    }
    assert!(received > 0 && received <= ok);
    // A marker sent once the receiver has room carries the final drop count: every
    // accepted frame was either read or counted as dropped.
    drop(tx);
    let mut marker_tx = open("vcan0", &SocketCanConfig::default());
    let marker = CanFrame::classic(sid(0x104), &[0xEE]).unwrap();
    marker_tx.try_send(&marker).unwrap();
    let (got, _) = recv_frame(&mut rx, Duration::from_secs(2)).expect("marker frame");
    assert_eq!(got, marker, "frames still queued after the drain");
    println!(
        "flood: {received} received, {} dropped by the receiver's kernel buffer",
        rx.counters().rx_dropped
    );
    assert_eq!(
        received + rx.counters().rx_dropped,
        ok,
        "received + dropped must equal the frames accepted for sending"
    );
    let mut tx = marker_tx;
    // After a full queue the port still sends.
    let deadline = Instant::now() + Duration::from_secs(2);
    loop {
        match tx.try_send(&frame) {
            Ok(()) => break,
            Err(SendError::QueueFull) if Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(1))
            }
            Err(e) => panic!("port unusable after the flood: {e}"),
        }
    }
}

#[test]
fn send_and_receive_do_not_allocate() {
    let _g = serial();
    let cfg = filtered(vec![
        IdFilter::exact(sid(0x105)),
        IdFilter::exact(sid(0x106)),
    ]);
    let mut a = open("vcan0", &cfg);
    let mut b = open("vcan0", &cfg);
    let classic_frame = CanFrame::classic(sid(0x105), &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
    let fd_frame = CanFrame::fd(sid(0x106), &[0x5A; 64], true).unwrap();
    let mut received = 0u32;
    let allocations = allocations_during(|| {
        for k in 0..500u32 {
            let f = if k.is_multiple_of(2) {
                &classic_frame
            } else {
                &fd_frame
            };
            a.try_send(f).unwrap();
            // Poll until it is there (vcan delivers at once), plus one empty poll.
            while b.try_recv().unwrap().is_some() {
                received += 1;
            }
        }
    });
    assert_eq!(received, 500);
    assert_eq!(
        allocations, 0,
        "{allocations} allocations on the send/receive path"
    );
}
