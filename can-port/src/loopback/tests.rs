use std::time::{Duration, Instant};

use proptest::prelude::*;

use super::*;
use crate::port::ControllerFlags;

/// How long a test waits for a datagram that is on its way.
const WAIT: Duration = Duration::from_secs(2);

fn sid(id: u32) -> embedded_can::Id {
    CanFrame::make_id(id, false).unwrap()
}

fn eid(id: u32) -> embedded_can::Id {
    CanFrame::make_id(id, true).unwrap()
}

fn round_trip(frame: &CanFrame) -> CanFrame {
    let mut buf = [0u8; MAX_DATAGRAM_LEN];
    let n = encode_frame(frame, &mut buf);
    match decode(&buf[..n]) {
        Ok(Datagram::Frame(f)) => f,
        other => panic!("{frame} decoded as {other:?}"),
    }
}

/// Polls `port` until it hands up something or [`WAIT`] passes.
fn recv(port: &mut LoopbackPort) -> Result<Received, PortError> {
    let deadline = Instant::now() + WAIT;
    loop {
        if let Some(rx) = port.try_recv()? {
            return Ok(rx);
        }
        assert!(
            Instant::now() < deadline,
            "nothing arrived at {}",
            port.name()
        );
        std::thread::sleep(Duration::from_micros(200));
    }
}

fn header(word: u32, len: u8, flags: u8) -> Vec<u8> {
    let mut v = word.to_le_bytes().to_vec();
    v.extend([len, flags, 0, 0]);
    v
}

#[test]
fn the_datagram_is_a_canfd_frame_cut_to_its_payload() {
    let mut buf = [0u8; MAX_DATAGRAM_LEN];
    let f = CanFrame::classic(sid(0x123), &[0xDE, 0xAD]).unwrap();
    assert_eq!(encode_frame(&f, &mut buf), 10);
    assert_eq!(&buf[..10], &[0x23, 0x01, 0, 0, 2, 0, 0, 0, 0xDE, 0xAD]);
    let f = CanFrame::remote(eid(0x1ABCDEF0), 5).unwrap();
    assert_eq!(encode_frame(&f, &mut buf), 8);
    assert_eq!(&buf[..8], &[0xF0, 0xDE, 0xBC, 0xDA, 5, 0, 0, 0]);
    let f = CanFrame::fd(sid(0x7FF), &[7; 12], true)
        .unwrap()
        .with_esi(true);
    assert_eq!(encode_frame(&f, &mut buf), 20);
    assert_eq!(&buf[..8], &[0xFF, 0x07, 0, 0, 12, 0x07, 0, 0]);
    let ev = BusEvent::controller(ControllerFlags::TX_PASSIVE);
    assert_eq!(encode_event(&ev, &mut buf), 16);
    assert_eq!(
        &buf[..16],
        &[0x04, 0, 0, 0x20, 8, 0, 0, 0, 0, 0x20, 0, 0, 0, 0, 0, 0]
    );
    assert_eq!(decode(&buf[..16]), Ok(Datagram::Event(ev)));
}

#[test]
fn every_frame_kind_round_trips_bit_exact() {
    let data: Vec<u8> = (0..64u8).map(|b| b.wrapping_mul(37)).collect();
    for id in [sid(0), sid(0x7FF), eid(0), eid(0x1FFF_FFFF)] {
        for len in 0..=8 {
            let f = CanFrame::classic(id, &data[..len]).unwrap();
            assert_eq!(round_trip(&f), f);
            let r = CanFrame::remote(id, len as u8).unwrap();
            assert_eq!(round_trip(&r), r);
        }
        for &len in &FD_LENGTHS {
            for (brs, esi) in [(false, false), (true, false), (false, true), (true, true)] {
                let f = CanFrame::fd(id, &data[..usize::from(len)], brs)
                    .unwrap()
                    .with_esi(esi);
                let got = round_trip(&f);
                assert_eq!(got, f);
                assert_eq!(got.kind(), FrameKind::Fd { brs, esi });
            }
        }
    }
}

#[test]
fn bad_datagrams_are_refused_with_what_was_wrong() {
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (
            vec![],
            "datagram of 0 bytes is shorter than the 8-byte header",
        ),
        (
            vec![1, 2, 3],
            "datagram of 3 bytes is shorter than the 8-byte header",
        ),
        (vec![0; 73], "longer than any frame"),
        (
            vec![0x23, 0x01, 0, 0, 0, 0, 1, 0],
            "reserved header bytes are 0x01 0x00, not zero",
        ),
        (header(0x123, 0, 0x10), "unknown flag bits 0x10"),
        (
            header(0x123, 0, BRS_FLAG),
            "flags 0x01 (BRS/ESI) on a frame that is not FD",
        ),
        (
            header(0x123 | RTR_FLAG, 0, FD_FLAG),
            "an FD frame cannot be a remote request",
        ),
        (
            header(0x800, 0, 0),
            "standard id 0x800 does not fit 11 bits",
        ),
        (
            header(0x123, 9, 0),
            "length 9 is not valid for a classic frame",
        ),
        (
            header(0x123 | RTR_FLAG, 9, 0),
            "length 9 is not valid for a remote frame",
        ),
        (
            header(0x123, 13, FD_FLAG),
            "length 13 is not valid for a CAN FD frame",
        ),
        (
            header(0x123, 4, 0),
            "the header announces 4 payload bytes, the datagram carries 0",
        ),
        (
            [header(0x123 | RTR_FLAG, 4, 0), vec![0; 4]].concat(),
            "the header announces 0 payload bytes, the datagram carries 4",
        ),
        (
            [header(0x123, 12, FD_FLAG), vec![0; 8]].concat(),
            "the header announces 12 payload bytes, the datagram carries 8",
        ),
        (
            header(ERR_FLAG | EFF_FLAG | 0x40, 8, 0),
            "a bus event cannot also be an extended frame",
        ),
        (
            header(ERR_FLAG | RTR_FLAG | 0x40, 8, 0),
            "a bus event cannot also be a remote request",
        ),
        (
            header(ERR_FLAG | 0x40, 8, FD_FLAG),
            "a bus event cannot also be an FD frame",
        ),
        (
            header(ERR_FLAG | 0x40, 4, 0),
            "length 4 is not valid for a bus event (always 8)",
        ),
    ];
    for (bytes, want) in cases {
        match decode(&bytes) {
            Err(e) => assert!(
                e.to_string().contains(want),
                "{bytes:02X?}: said {e}, expected {want:?}"
            ),
            Ok(d) => panic!("{bytes:02X?} decoded as {d:?}"),
        }
    }
}

proptest! {
    /// Any bytes at all decode to a frame or an event, or are refused: never a panic,
    /// and what decodes encodes back to the same bytes.
    #[test]
    fn any_datagram_decodes_or_is_refused(bytes in prop::collection::vec(any::<u8>(), 0..80)) {
        let mut buf = [0u8; MAX_DATAGRAM_LEN];
        match decode(&bytes) {
            Ok(Datagram::Frame(f)) => {
                let n = encode_frame(&f, &mut buf);
                prop_assert_eq!(&buf[..n], &bytes[..]);
            }
            Ok(Datagram::Event(ev)) => {
                let n = encode_event(&ev, &mut buf);
                prop_assert_eq!(&buf[..n], &bytes[..]);
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    /// Valid headers with random fields: the same property where most inputs pass the
    /// header checks.
    #[test]
    fn near_valid_datagrams_decode_or_are_refused(
        word in any::<u32>(),
        len in 0u8..70,
        flags in 0u8..8,
        payload in prop::collection::vec(any::<u8>(), 0..66),
    ) {
        let bytes = [header(word, len, flags), payload].concat();
        let mut buf = [0u8; MAX_DATAGRAM_LEN];
        if let Ok(Datagram::Frame(f)) = decode(&bytes) {
            let n = encode_frame(&f, &mut buf);
            prop_assert_eq!(&buf[..n], &bytes[..]);
        }
    }
}

#[test]
fn a_looped_port_receives_what_it_sends() {
    let mut port = LoopbackPort::looped(MonotonicEpoch::now()).unwrap();
    assert_eq!(port.name(), "loopback");
    let frames = [
        CanFrame::classic(sid(0x10), &[1, 2, 3]).unwrap(),
        CanFrame::fd(eid(0x1234), &[9; 64], true).unwrap(),
        CanFrame::remote(sid(0x11), 8).unwrap(),
    ];
    for f in &frames {
        port.try_send(f).unwrap();
    }
    for f in &frames {
        assert_eq!(recv(&mut port).unwrap().frame(), Some(f));
    }
    port.send_event(&BusEvent::bus_off()).unwrap();
    assert_eq!(recv(&mut port).unwrap().event(), Some(&BusEvent::bus_off()));
    let c = port.counters();
    assert_eq!((c.sent, c.received, c.events), (3, 3, 1));
}

#[test]
fn a_bad_datagram_is_malformed_and_the_port_goes_on() {
    let (mut a, mut b) = LoopbackPort::pair(MonotonicEpoch::now()).unwrap();
    // Bytes written on a's socket directly: only a's address gets through to b.
    a.sock.send(&header(0x800, 0, 0)).unwrap();
    let good = CanFrame::classic(sid(0x42), &[0x42]).unwrap();
    a.try_send(&good).unwrap();
    match recv(&mut b) {
        Err(PortError::Malformed { name, detail }) => {
            assert_eq!(name, "loopback-b");
            assert_eq!(detail, "standard id 0x800 does not fit 11 bits");
        }
        other => panic!("a bad datagram gave {other:?}"),
    }
    assert_eq!(recv(&mut b).unwrap().frame(), Some(&good));
    assert_eq!(b.counters().received, 1);
    // A datagram longer than any frame: refused as such, not cut to fit.
    a.sock.send(&[0u8; 200]).unwrap();
    match recv(&mut b) {
        Err(PortError::Malformed { detail, .. }) => {
            assert!(detail.contains("longer than any frame"), "{detail}")
        }
        other => panic!("a long datagram gave {other:?}"),
    }
    assert_eq!(b.counters().received, 1);
}

#[test]
fn a_pair_does_not_echo_and_a_gone_peer_is_interface_down() {
    let (mut a, mut b) = LoopbackPort::pair(MonotonicEpoch::now()).unwrap();
    let f = CanFrame::classic(sid(0x1), &[1]).unwrap();
    a.try_send(&f).unwrap();
    assert_eq!(recv(&mut b).unwrap().frame(), Some(&f));
    std::thread::sleep(Duration::from_millis(20));
    assert!(a.try_recv().unwrap().is_none(), "a read its own frame");
    drop(b);
    // The first send after the peer closed goes out; the kernel's "port unreachable"
    // makes a later call fail, and from then on every call says the peer is gone.
    let deadline = Instant::now() + WAIT;
    let down = loop {
        match a.try_send(&f) {
            Ok(()) => {}
            Err(e) => break e,
        }
        assert!(
            Instant::now() < deadline,
            "sends to a closed peer kept working"
        );
        std::thread::sleep(Duration::from_millis(1));
    };
    assert!(
        matches!(&down, SendError::Port(PortError::InterfaceDown { name }) if name == "loopback-a"),
        "{down:?}"
    );
    assert!(matches!(a.try_recv(), Err(PortError::InterfaceDown { .. })));
    assert!(matches!(
        a.send_event(&BusEvent::no_ack()),
        Err(SendError::Port(PortError::InterfaceDown { .. }))
    ));
}

#[test]
fn datagrams_the_receiver_had_no_room_for_are_counted() {
    let config = LoopbackConfig {
        recv_buffer: Some(1), // the kernel raises it to its minimum
        ..LoopbackConfig::default()
    };
    let (mut a, mut b) = LoopbackPort::pair_with(&config, MonotonicEpoch::now()).unwrap();
    let f = CanFrame::fd(sid(0x7), &[0x55; 64], true).unwrap();
    let mut sent = 0u64;
    for _ in 0..2000 {
        match a.try_send(&f) {
            Ok(()) => sent += 1,
            Err(SendError::QueueFull) => {}
            Err(e) => panic!("{e}"),
        }
    }
    let mut received = 0u64;
    while let Some(rx) = b.try_recv().unwrap() {
        assert_eq!(rx.frame(), Some(&f));
        received += 1;
    }
    // The drop count comes with the next datagram: a marker.
    let marker = CanFrame::classic(sid(0x8), &[]).unwrap();
    a.try_send(&marker).unwrap();
    assert_eq!(recv(&mut b).unwrap().frame(), Some(&marker));
    let dropped = b.counters().rx_dropped;
    assert!(
        dropped > 0,
        "a 2000-frame burst fit a minimal receive buffer"
    );
    assert_eq!(
        received + dropped,
        sent,
        "{received} received, {dropped} dropped"
    );
    assert_eq!(a.counters().sent, sent + 1);
}
