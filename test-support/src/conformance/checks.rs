//! The checks of the conformance suite, one function per rule of the contract.

use std::time::Duration;

use can_port::frame::FD_LENGTHS;
use can_port::{BusEvent, CanFrame, ControllerFlags, ErrorClasses, Received, SendError};

use super::tracked::{
    Tracked, assert_quiet, assert_same_frames, assert_stamped_since, describe, frames,
    is_overflow_report, receive, receive_or_overflow, receive_until_quiet, send_all,
};
use super::{Harness, Outcome, TxQueue};

/// Standard ids at the edges and with alternating bits.
const STANDARD_IDS: [u32; 4] = [0x000, 0x7FF, 0x555, 0x2AA];
/// Extended ids at the edges and with alternating bits.
const EXTENDED_IDS: [u32; 4] = [0x0000_0000, 0x1FFF_FFFF, 0x1555_5555, 0x0AAA_AAAA];

const VALID: &str = "the suite's ids and frames are valid";

fn classic(raw: u32, extended: bool, data: &[u8]) -> CanFrame {
    CanFrame::classic(CanFrame::make_id(raw, extended).expect(VALID), data).expect(VALID)
}

fn remote(raw: u32, extended: bool, dlc: u8) -> CanFrame {
    CanFrame::remote(CanFrame::make_id(raw, extended).expect(VALID), dlc).expect(VALID)
}

fn fd(raw: u32, extended: bool, data: &[u8], brs: bool, esi: bool) -> CanFrame {
    CanFrame::fd(CanFrame::make_id(raw, extended).expect(VALID), data, brs)
        .expect(VALID)
        .with_esi(esi)
}

/// A payload of `len` bytes in one of several bit patterns (all zeros, all ones,
/// alternating, a walking bit, a counter), chosen by `k`.
fn pattern(k: usize, len: usize) -> Vec<u8> {
    (0..len)
        .map(|i| match k % 5 {
            0 => 0x00,
            1 => 0xFF,
            2 => {
                if i % 2 == 0 {
                    0xAA
                } else {
                    0x55
                }
            }
            3 => 1u8 << (i % 8),
            _ => (i as u8).wrapping_mul(29).wrapping_add(k as u8),
        })
        .collect()
}

fn open<H: Harness>(h: &mut H) -> (Tracked<H::Port>, Tracked<H::Port>) {
    let (tx, rx) = h.open_pair();
    (Tracked::new(tx, "sender"), Tracked::new(rx, "receiver"))
}

/// Sends `sent` on a fresh pair and checks the receiver gets exactly those frames,
/// bit-exact and in order, stamped between the first send and now, and nothing more;
/// the sender gets nothing back; the counters say so.
///
/// On a backend whose receiving controller reports the frames its FIFO lost, such a
/// report (the loss said, not silent) repeats the round trip, up to five times.
fn round_trip<H: Harness>(h: &mut H, what: &str, sent: &[CanFrame]) {
    let attempts = if h.capabilities().reports_overflow {
        5
    } else {
        1
    };
    for attempt in 1..=attempts {
        let (mut tx, mut rx) = open(h);
        let t0 = h.now();
        send_all(h, &mut tx, sent);
        match receive_or_overflow(h, &mut rx, sent.len(), what) {
            Ok(got) => return check_round_trip(h, what, sent, (tx, rx), t0, got),
            Err(()) if attempt < attempts => continue,
            Err(()) => panic!(
                "{}: {what}: the receiving controller reported lost frames in each of \
                 {attempts} tries",
                rx.who()
            ),
        }
    }
}

/// The checks of [`round_trip`] on what arrived.
fn check_round_trip<H: Harness>(
    h: &mut H,
    what: &str,
    sent: &[CanFrame],
    (mut tx, mut rx): (Tracked<H::Port>, Tracked<H::Port>),
    t0: Duration,
    got: Vec<Received>,
) {
    let who = rx.who();
    assert_same_frames(&who, what, sent, &frames(&who, &got));
    assert_stamped_since(h, &who, &got, t0);
    assert_quiet(h, &mut rx, "every frame sent has arrived");
    assert_quiet(
        h,
        &mut tx,
        "a port does not receive its own frames by default",
    );
    let n = sent.len() as u64;
    assert_eq!(tx.counters().sent, n, "{}: frames accepted", tx.who());
    assert_eq!(rx.counters().received, n, "{who}: frames received");
    assert_eq!(rx.counters().rx_dropped, 0, "{who}: frames dropped");
}

/// Frames from one sender arrive in send order: a burst of 48 frames with ids going
/// down (a priority order would reverse them), standard and extended, classic,
/// remote and (where offered) FD mixed, each numbered in its payload.
pub fn burst_keeps_send_order<H: Harness>(h: &mut H) -> Outcome {
    let with_fd = h.capabilities().fd;
    let with_remote = h.capabilities().remote;
    let sent: Vec<CanFrame> = (0..48u32)
        .map(|seq| {
            let raw = 0x700 - seq * 0x20;
            let extended = seq % 3 == 1;
            let number = [seq as u8, 0xC3, (seq * 7) as u8];
            match seq % 4 {
                2 if with_remote => remote(raw, extended, (seq % 9) as u8),
                3 if with_fd => {
                    let mut data = vec![0x5A; 12];
                    data[..3].copy_from_slice(&number);
                    fd(raw, extended, &data, seq % 8 == 3, false)
                }
                _ => classic(raw, extended, &number),
            }
        })
        .collect();
    round_trip(h, "a burst of 48 frames", &sent);
    Outcome::Passed
}

/// Classic data frames of every length 0..=8 with standard and extended ids at the
/// edges of their ranges and payloads in several bit patterns arrive bit-exact.
pub fn classic_frames_are_bit_exact<H: Harness>(h: &mut H) -> Outcome {
    let ids = STANDARD_IDS
        .iter()
        .map(|&raw| (raw, false))
        .chain(EXTENDED_IDS.iter().map(|&raw| (raw, true)));
    let mut sent = Vec::new();
    for (k, (raw, extended)) in ids.enumerate() {
        for len in 0..=8 {
            sent.push(classic(raw, extended, &pattern(k + len, len)));
        }
    }
    round_trip(h, "classic frames of 0..=8 bytes", &sent);
    Outcome::Passed
}

/// Remote frames keep their requested DLC 0..=8 (and carry no payload), with
/// standard and extended ids; a data frame of the same id stays a data frame.
pub fn remote_frames_keep_their_dlc<H: Harness>(h: &mut H) -> Outcome {
    if !h.capabilities().remote {
        return Outcome::NotOffered("the backend does not carry remote frames whole");
    }
    let mut sent = Vec::new();
    for (raw, extended) in [
        (0x7FF, false),
        (0x123, false),
        (0x1FFF_FFFF, true),
        (0, true),
    ] {
        for dlc in 0..=8u8 {
            sent.push(remote(raw, extended, dlc));
        }
        sent.push(classic(raw, extended, &[0; 8]));
    }
    round_trip(h, "remote frames of DLC 0..=8", &sent);
    Outcome::Passed
}

/// Every FD length with every BRS/ESI combination, standard and extended ids, arrives
/// bit-exact on an FD port. On a classic-only port each is refused with
/// `Unsupported` (carrying the frame), counted nowhere and never sent, and the port
/// still sends a classic frame afterwards.
pub fn fd_frames_are_bit_exact_or_refused<H: Harness>(h: &mut H) -> Outcome {
    let mut sent = Vec::new();
    for (k, &len) in FD_LENGTHS.iter().enumerate() {
        for (j, (brs, esi)) in [(false, false), (true, false), (false, true), (true, true)]
            .into_iter()
            .enumerate()
        {
            let (raw, extended) = if (k + j) % 2 == 0 {
                (STANDARD_IDS[(k + j) % 4], false)
            } else {
                (EXTENDED_IDS[(k + j) % 4], true)
            };
            sent.push(fd(
                raw,
                extended,
                &pattern(k * 4 + j, usize::from(len)),
                brs,
                esi,
            ));
        }
    }
    if h.capabilities().fd {
        round_trip(h, "FD frames of every length and flag", &sent);
        return Outcome::Passed;
    }
    let (mut tx, mut rx) = open(h);
    for frame in &sent {
        match tx.send(frame) {
            Err(SendError::Unsupported { frame: refused, .. }) => assert!(
                refused == *frame,
                "{}: refusing {frame}, Unsupported names {refused}",
                tx.who()
            ),
            other => panic!(
                "{}: a classic-only port answered try_send({frame}) with {other:?}, \
                 not Unsupported",
                tx.who()
            ),
        }
    }
    let after = classic(0x321, false, &[1, 2, 3]);
    send_all(h, &mut tx, &[after]);
    let got = receive(h, &mut rx, 1, "a classic frame after the FD refusals");
    let who = rx.who();
    assert_same_frames(&who, "after the FD refusals", &[after], &frames(&who, &got));
    assert_quiet(h, &mut rx, "refused FD frames are never sent");
    let c = tx.counters();
    assert_eq!(
        (c.sent, c.queue_full),
        (1, 0),
        "{}: refused FD frames are not counted as sent or queue-full",
        tx.who()
    );
    Outcome::Passed
}

/// A port does not receive its own frames by default, in either direction of a pair;
/// each side receives the other's.
pub fn own_frames_are_not_echoed_by_default<H: Harness>(h: &mut H) -> Outcome {
    let (mut a, mut b) = open(h);
    let from_a: Vec<CanFrame> = (0..5u8).map(|k| classic(0x100, false, &[k])).collect();
    let from_b: Vec<CanFrame> = (0..3u8).map(|k| classic(0x200, true, &[k, k])).collect();
    send_all(h, &mut a, &from_a);
    let got = receive(h, &mut b, from_a.len(), "the sender's frames");
    assert_same_frames(
        &b.who(),
        "sender to receiver",
        &from_a,
        &frames(&b.who(), &got),
    );
    send_all(h, &mut b, &from_b);
    let got = receive(h, &mut a, from_b.len(), "the receiver's frames");
    assert_same_frames(
        &a.who(),
        "receiver to sender",
        &from_b,
        &frames(&a.who(), &got),
    );
    assert_quiet(
        h,
        &mut a,
        "a port does not receive its own frames by default",
    );
    assert_quiet(
        h,
        &mut b,
        "a port does not receive its own frames by default",
    );
    Outcome::Passed
}

/// A port opened with own-frame echo receives its own frames, in send order,
/// bit-exact, counted as sent and as received.
pub fn own_echo_returns_own_frames_in_order<H: Harness>(h: &mut H) -> Outcome {
    let Some(port) = h.open_echoing() else {
        return Outcome::NotOffered("the backend has no own-frame echo option");
    };
    let with_fd = h.capabilities().fd;
    let mut echo = Tracked::new(port, "echoing port");
    let sent: Vec<CanFrame> = (0..12u8)
        .map(|k| match k % 3 {
            0 => classic(0x300 - u32::from(k), false, &[k; 8]),
            1 => remote(0x1234_5678, true, k % 9),
            _ if with_fd => fd(0x301, false, &[k; 24], true, false),
            _ => classic(0x301, true, &[k]),
        })
        .collect();
    let t0 = h.now();
    send_all(h, &mut echo, &sent);
    let got = receive(h, &mut echo, sent.len(), "its own frames");
    let who = echo.who();
    assert_same_frames(&who, "own frames", &sent, &frames(&who, &got));
    assert_stamped_since(h, &who, &got, t0);
    assert_quiet(h, &mut echo, "each own frame comes back once");
    let c = echo.counters();
    assert_eq!((c.sent, c.received), (12, 12), "{who}: counters");
    Outcome::Passed
}

/// Timestamps: each frame's lies between its send (less the slack) and the
/// `try_recv` that returned it, on the harness's clock, and they never decrease.
pub fn timestamps_are_monotonic_and_on_the_epoch_axis<H: Harness>(h: &mut H) -> Outcome {
    let (mut tx, mut rx) = open(h);
    let slack = h.capabilities().timestamp_slack;
    let mut last = Duration::ZERO;
    let mut first = None;
    for k in 0..20u8 {
        let frame = classic(0x0F0, false, &[k]);
        let sent_at = send_all(h, &mut tx, &[frame])[0];
        let got = receive(h, &mut rx, 1, "a timed frame");
        let taken_at = h.now();
        let t = got[0].timestamp();
        let who = rx.who();
        assert_same_frames(&who, "timed frames", &[frame], &frames(&who, &got));
        assert!(
            t + slack >= sent_at && t <= taken_at,
            "{who}: frame {k} stamped {t:?}, sent at {sent_at:?} and taken at {taken_at:?}: \
             not on the clock's epoch axis"
        );
        assert!(
            t >= last,
            "{who}: timestamp went back from {last:?} to {t:?}"
        );
        last = t;
        first.get_or_insert(t);
        h.pass(Duration::from_millis(1));
    }
    // Twenty sends a millisecond apart: the stamps spread over at least 19 ms.
    let spread = last - first.unwrap_or_default();
    assert!(
        spread + slack * 2 >= Duration::from_millis(19),
        "{}: 20 frames sent 1 ms apart were stamped within {spread:?}",
        rx.who()
    );
    Outcome::Passed
}

/// A flood sent while no time passes: every `try_send` returns at once, accepted or
/// `QueueFull` (as many as the queue model says), and the counters say how many of
/// each. Once time passes the port sends again. Every accepted frame is received, in
/// order, or counted in the receiver's `rx_dropped`; no refused frame ever arrives.
pub fn full_queue_is_refused_counted_and_loses_nothing<H: Harness>(h: &mut H) -> Outcome {
    let queue = h.capabilities().tx_queue;
    let attempts = match queue {
        TxQueue::Exact(n) => n + n / 2 + 4,
        TxQueue::Fills { flood } | TxQueue::MayFill { flood } => flood,
    };
    let (mut tx, mut rx) = open(h);
    let numbered = |seq: u32| classic(0x100, false, &seq.to_le_bytes());
    let mut accepted = Vec::new();
    let mut refused = 0usize;
    for seq in 0..attempts as u32 {
        match tx.send(&numbered(seq)) {
            Ok(()) => accepted.push(seq),
            Err(SendError::QueueFull) => refused += 1,
            Err(e) => panic!("{}: flood frame {seq} failed: {e}", tx.who()),
        }
    }
    let who_tx = tx.who();
    match queue {
        TxQueue::Exact(n) => {
            assert_eq!(
                accepted,
                (0..n as u32).collect::<Vec<_>>(),
                "{who_tx}: a queue of {n} takes exactly the first {n} frames of a flood"
            );
            assert_eq!(refused, attempts - n, "{who_tx}: refusals");
        }
        TxQueue::Fills { flood } => assert!(
            refused > 0,
            "{who_tx}: a flood of {flood} frames never filled the queue"
        ),
        TxQueue::MayFill { .. } => {}
    }
    let c = tx.counters();
    assert_eq!(
        (c.sent, c.queue_full),
        (accepted.len() as u64, refused as u64),
        "{who_tx}: counters after the flood"
    );

    let mut got = receive_until_quiet(h, &mut rx);
    // The port sends again once time has passed (retrying while still full), and the
    // marker brings the receiver's drop count up to date (SO_RXQ_OVFL comes with a
    // frame).
    let marker = classic(0x101, false, &[0xEE]);
    send_all(h, &mut tx, &[marker]);
    loop {
        let item = receive(h, &mut rx, 1, "the marker after the flood").remove(0);
        if item.frame() == Some(&marker) {
            break;
        }
        got.push(item);
    }
    let who = rx.who();
    let mut position = 0usize;
    let mut overflow_events = 0usize;
    let mut frames_got = 0usize;
    for item in &got {
        let frame = match item {
            Received::Frame { frame, .. } => *frame,
            Received::Event { .. }
                if h.capabilities().reports_overflow && is_overflow_report(item) =>
            {
                overflow_events += 1;
                continue;
            }
            Received::Event { .. } => panic!("{who}: unexpected {}", describe(item)),
        };
        frames_got += 1;
        let seq = <[u8; 4]>::try_from(frame.data())
            .ok()
            .map(u32::from_le_bytes)
            .filter(|&s| frame == numbered(s));
        let Some(seq) = seq else {
            panic!("{who}: {frame} arrived, which is no flood frame");
        };
        match accepted[position..].iter().position(|&a| a == seq) {
            Some(skip) => position += skip + 1,
            None if accepted.contains(&seq) => {
                panic!("{who}: flood frame {seq} arrived out of order or twice")
            }
            None => panic!("{who}: flood frame {seq} arrived, but try_send refused it"),
        }
    }
    let dropped = rx.counters().rx_dropped;
    let accounted = frames_got as u64 + dropped;
    if overflow_events > 0 {
        // The controller lost frames in its own FIFO and said so: every frame is
        // received or stands behind one of its overflow reports, none is extra.
        assert!(
            accounted < accepted.len() as u64,
            "{who}: {overflow_events} overflow reports, yet every frame arrived"
        );
    } else {
        assert_eq!(
            accounted,
            accepted.len() as u64,
            "{who}: {} frames accepted, {frames_got} received and {dropped} counted as \
             dropped, and no overflow reported",
            accepted.len(),
        );
    }
    Outcome::Passed
}

/// Bus events arrive as `Received::Event`, equal to what was raised, in order with
/// the frames, counted as events and not as frames, stamped like frames.
pub fn bus_events_arrive_in_order_and_are_counted<H: Harness>(h: &mut H) -> Outcome {
    let (mut tx, mut rx) = open(h);
    let events = [
        BusEvent::bus_off(),
        BusEvent::from_error_frame(
            ErrorClasses::CONTROLLER
                .union(ErrorClasses::COUNTERS)
                .bits(),
            &[0, ControllerFlags::TX_PASSIVE.bits(), 0, 0, 0, 0, 130, 5],
        ),
    ];
    let t0 = h.now();
    let mut seen = Vec::new();
    for (k, event) in events.iter().enumerate() {
        let frame = classic(0x0E0, false, &[k as u8]);
        send_all(h, &mut tx, &[frame]);
        seen.extend(receive(h, &mut rx, 1, "the frame before an event"));
        if !h.inject_event(&mut tx.port, event) {
            return Outcome::NotOffered("the harness cannot raise a bus event");
        }
        let got = receive(h, &mut rx, 1, "a bus event");
        assert!(
            got[0].event() == Some(event),
            "{}: raised {event}, got {}",
            rx.who(),
            describe(&got[0])
        );
        seen.extend(got);
    }
    let who = rx.who();
    let kinds: Vec<bool> = seen.iter().map(|r| r.event().is_some()).collect();
    assert_eq!(
        kinds,
        [false, true, false, true],
        "{who}: frames and events in order"
    );
    assert_stamped_since(h, &who, &seen, t0);
    let c = rx.counters();
    assert_eq!((c.received, c.events), (2, 2), "{who}: counters");
    assert_quiet(h, &mut rx, "each event arrives once");
    // The sender may see the events too, but never its own frames.
    for item in receive_until_quiet(h, &mut tx) {
        assert!(
            item.event().is_some(),
            "{}: got {}",
            tx.who(),
            describe(&item)
        );
    }
    Outcome::Passed
}
