//! The simulated bus: frame bit counts (hand-computed and cross-checked against an
//! independent bit-string builder), arbitration, queues, load statistics, determinism.

use std::time::Duration;

use can_port::{
    BitTiming, BusEvent, CanFrame, CanPort, Clock, FrameBits, NodeOptions, PortCounters, Received,
    SendError, SimBus, SimClock, SimConfig, TxOrder,
};
use embedded_can::Id;
use proptest::prelude::*;

fn sid(id: u32) -> Id {
    CanFrame::make_id(id, false).unwrap()
}

fn eid(id: u32) -> Id {
    CanFrame::make_id(id, true).unwrap()
}

fn classic(id: Id, data: &[u8]) -> CanFrame {
    CanFrame::classic(id, data).unwrap()
}

fn us(n: u64) -> Duration {
    Duration::from_micros(n)
}

fn ns(n: u64) -> Duration {
    Duration::from_nanos(n)
}

// ---------------------------------------------------------------------------------
// An independent, deliberately naive encoder: the frame as a string of '0'/'1', the
// CRC by polynomial long division on that string, stuffing by looking back at the
// last five characters written.

fn push(bits: &mut String, value: u64, width: u32) {
    for i in (0..width).rev() {
        bits.push(if value >> i & 1 == 1 { '1' } else { '0' });
    }
}

/// Remainder of bits · x^15 divided by the CAN generator 1100 0101 1001 1001.
fn crc15_by_division(bits: &str) -> String {
    let generator: Vec<u8> = "1100010110011001".bytes().map(|b| b - b'0').collect();
    let mut work: Vec<u8> = bits.bytes().map(|b| b - b'0').collect();
    work.extend(std::iter::repeat_n(0, 15));
    for i in 0..bits.len() {
        if work[i] == 1 {
            for (j, g) in generator.iter().enumerate() {
                work[i + j] ^= g;
            }
        }
    }
    work[bits.len()..]
        .iter()
        .map(|&b| if b == 1 { '1' } else { '0' })
        .collect()
}

/// Stuffs `bits`; returns the stuffed string and how many stuff bits went in.
/// `stuff_after_last`: whether a stuff bit due after the last bit is sent (classic)
/// or left to the FD fixed stuff bit.
fn stuff(bits: &str, stuff_after_last: bool) -> (String, u32) {
    let mut out = String::new();
    let mut added = 0;
    let chars: Vec<char> = bits.chars().collect();
    for (i, &c) in chars.iter().enumerate() {
        out.push(c);
        let tail: Vec<char> = out.chars().rev().take(5).collect();
        let due = tail.len() == 5 && tail.iter().all(|&t| t == tail[0]);
        let last = i + 1 == chars.len();
        if due && (!last || stuff_after_last) {
            out.push(if tail[0] == '0' { '1' } else { '0' });
            added += 1;
        }
    }
    (out, added)
}

/// (nominal-rate bits, data-rate bits) of a frame, from the strings above.
fn reference_bits(frame: &CanFrame) -> (u32, u32) {
    let tail = 13; // CRC delimiter, ACK slot, ACK delimiter, 7 EOF, 3 intermission
    let mut s = String::from("0"); // SOF
    let raw = u64::from(frame.raw_id());
    let remote = matches!(frame.kind(), can_port::FrameKind::Remote);
    let last_arbitration_bit = u64::from(remote && !frame.is_fd());
    if frame.is_extended() {
        push(&mut s, raw >> 18, 11);
        push(&mut s, 0b11, 2); // SRR, IDE
        push(&mut s, raw & 0x3FFFF, 18);
        push(&mut s, last_arbitration_bit, 1); // RTR / RRS
    } else {
        push(&mut s, raw, 11);
        push(&mut s, last_arbitration_bit, 1); // RTR / RRS
        push(&mut s, 0, 1); // IDE
    }
    match frame.kind() {
        can_port::FrameKind::Fd { brs, esi } => {
            push(&mut s, 0b10, 2); // FDF, res
            push(&mut s, u64::from(brs), 1);
            let arbitration = s.len();
            push(&mut s, u64::from(esi), 1);
            push(&mut s, u64::from(frame.dlc()), 4);
            for &b in frame.data() {
                push(&mut s, u64::from(b), 8);
            }
            let (stuffed, _) = stuff(&s, false);
            let (stuffed_arbitration, _) = stuff(&s[..arbitration], false);
            let crc = if frame.len() > 16 { 21 } else { 17 };
            let fixed = match crc {
                17 => 6, // before the stuff count, then after bits 4, 8, 12, 16, 20 of 21
                _ => 7,  // ... and after bit 24 of 25
            };
            let after_arbitration =
                (stuffed.len() - stuffed_arbitration.len()) as u32 + 4 + crc + fixed;
            if brs {
                (stuffed_arbitration.len() as u32 + tail, after_arbitration)
            } else {
                (
                    stuffed_arbitration.len() as u32 + after_arbitration + tail,
                    0,
                )
            }
        }
        _ => {
            if frame.is_extended() {
                push(&mut s, 0, 2); // r1, r0
            } else {
                push(&mut s, 0, 1); // r0
            }
            push(&mut s, u64::from(frame.dlc()), 4);
            for &b in frame.data() {
                push(&mut s, u64::from(b), 8);
            }
            let crc = crc15_by_division(&s);
            s.push_str(&crc);
            let (stuffed, _) = stuff(&s, true);
            (stuffed.len() as u32 + tail, 0)
        }
    }
}

#[test]
fn reference_crc_matches_a_hand_checked_value() {
    // Frame A below: its CRC-15, worked out by long division, is 0x6858.
    let mut s = String::from("0");
    push(&mut s, 0x123, 11);
    push(&mut s, 0, 3);
    push(&mut s, 0, 4);
    assert_eq!(crc15_by_division(&s), "110100001011000");
}

// ---------------------------------------------------------------------------------
// Hand-computed frames.

#[test]
fn standard_frame_without_data() {
    // A: id 0x123, DLC 0.
    //   SOF 0 | id 001 0010 0011 | RTR 0 IDE 0 r0 0 | DLC 0000         = 19 bits
    //   CRC-15 over those 19 bits = 0x6858 = 110 1000 0101 1000       = 15 bits
    //   stuffed: 0 00100100011 000 00[1]00 110100001011000
    //   (RTR IDE r0 and the first two DLC bits make five 0s after the id's last 1:
    //    one stuff bit; no other run reaches five)
    //   19 + 15 + 1 stuff + 13 (CRC del, ACK, ACK del, EOF 7, IFS 3) = 48 bits.
    let f = classic(sid(0x123), &[]);
    let bits = FrameBits::of(&f);
    assert_eq!(bits.stuff, 1);
    assert_eq!(bits.total(), 48);
    assert_eq!(reference_bits(&f), (48, 0));
    let t = BitTiming::classic(500_000).unwrap();
    assert_eq!(t.frame_duration(&f), us(96)); // 48 × 2 µs
}

#[test]
fn all_zero_frame_is_stuffed_every_five_bits() {
    // B: id 0x000, DLC 8, data 00 × 8.
    //   SOF + 11 id bits + RTR IDE r0 = 15 zeros        -> 3 stuff bits (after 5, 10, 15)
    //   DLC 1000: the 1 ends that run; then 3 DLC zeros + 64 data zeros = 67 zeros
    //                                                    -> 13 stuff bits (67 = 13·5 + 2)
    //   CRC-15 = 0x145B = 001 0100 0101 1011: its two leading 0s make the trailing run
    //   4 long, then a 1: no more stuffing.
    //   19 + 64 + 15 = 98 bits + 16 stuff + 13 = 127 bits (worst-case formula: 135).
    let f = classic(sid(0x000), &[0; 8]);
    let bits = FrameBits::of(&f);
    assert_eq!(bits.stuff, 16);
    assert_eq!(bits.total(), 127);
    assert_eq!(reference_bits(&f), (127, 0));
    let t = BitTiming::classic(500_000).unwrap();
    assert_eq!(t.frame_duration(&f), us(254));
}

#[test]
fn extended_frame() {
    // C: id 0x12345678 (base 0x048 = 000 0100 1000, ext 0x05678), DLC 2, data 11 22.
    //   SOF 0 | base 00001001000 | SRR 1 IDE 1 | ext 00 0101 0110 0111 1000 | RTR 0 |
    //   r1 0 r0 0 | DLC 0010 | 0001 0001 | 0010 0010                  = 55 bits
    //   CRC-15 = 0x5489 = 101 0100 1000 1001                           = 15 bits
    //   Only one run reaches five: ext's last 000 + RTR 0 + r1 0 -> one stuff bit.
    //   55 + 15 + 1 + 13 = 84 bits.
    let f = classic(eid(0x1234_5678), &[0x11, 0x22]);
    let bits = FrameBits::of(&f);
    assert_eq!(bits.stuff, 1);
    assert_eq!(bits.total(), 84);
    assert_eq!(reference_bits(&f), (84, 0));
    let t = BitTiming::classic(250_000).unwrap();
    assert_eq!(t.frame_duration(&f), us(336)); // 84 × 4 µs
}

#[test]
fn fd_frame_with_bit_rate_switch() {
    // D: FD, id 0x0A5, BRS, 12 bytes of 00 (DLC 9).
    //   Arbitration phase at the nominal rate: SOF 0 | id 000 1010 0101 | RRS 0 IDE 0 |
    //   FDF 1 res 0 BRS 1 = 17 bits, no run of five -> no stuff bits.
    //   Data phase: ESI 0 | DLC 1001 | 96 zero bits: after DLC's last 1, 96 zeros
    //   -> 19 stuff bits (after zeros 5, 10, .. 95), 1 + 4 + 96 + 19 = 120 bits;
    //   stuff count 4 + CRC-17 17 = 21 bits with 6 fixed stuff bits = 27 bits.
    //   Data phase 147 bits; nominal 17 + 13 (tail) = 30 bits.
    //   At 500 kbit/s / 2 Mbit/s: 30 × 2 µs + 147 × 0.5 µs = 133.5 µs.
    let f = CanFrame::fd(sid(0x0A5), &[0; 12], true).unwrap();
    let bits = FrameBits::of(&f);
    assert_eq!((bits.nominal, bits.data_phase), (30, 147));
    assert_eq!(bits.stuff, 19 + 6);
    assert_eq!(reference_bits(&f), (30, 147));
    let t = BitTiming::fd(500_000, 2_000_000).unwrap();
    assert_eq!(t.frame_duration(&f), ns(133_500));
    // Without BRS every bit runs at the nominal rate: 177 × 2 µs.
    let slow = CanFrame::fd(sid(0x0A5), &[0; 12], false).unwrap();
    assert_eq!(t.frame_duration(&slow), us(354));
}

#[test]
fn fd_crc21_and_a_stuff_bit_due_after_the_data() {
    // 20 data bytes take CRC-21: 4 + 21 = 25 bits, 7 fixed stuff bits.
    // Data ending in 11100000 after DLC 1011: the last five 0s would need a stuff bit,
    // which the first fixed stuff bit replaces.
    let mut data = [0x5A; 20];
    data[19] = 0xE0;
    let f = CanFrame::fd(sid(0x0A5), &data, true).unwrap();
    let bits = FrameBits::of(&f);
    assert_eq!(reference_bits(&f), (bits.nominal, bits.data_phase));
    let one = CanFrame::fd(sid(0x0A5), &[0xE0], true).unwrap();
    // ESI 0 | DLC 0001 | 1110 0000: no dynamic stuff bit, 1 + 4 + 8 = 13 bits;
    // + 21 + 6 fixed = 40 data-phase bits.
    assert_eq!(FrameBits::of(&one).data_phase, 40);
}

#[test]
fn remote_frame_has_a_dlc_but_no_data() {
    let f = CanFrame::remote(sid(0x7FF), 8).unwrap();
    let bits = FrameBits::of(&f);
    assert_eq!(reference_bits(&f), (bits.total(), 0));
    // SOF 0 | 11111111111 | RTR 1 | IDE 0 r0 0 | DLC 1000: the id + RTR are 12 ones,
    // two stuff bits; no data.
    assert_eq!(bits.total(), 19 + 15 + bits.stuff + 13);
    assert!(bits.stuff >= 2);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn bit_counts_match_the_reference_encoder(
        raw_id in 0u32..0x2000_0000,
        extended in any::<bool>(),
        kind in 0u8..4,
        data in proptest::collection::vec(any::<u8>(), 0..=64),
        dlc in 0u8..=8,
    ) {
        let id = if extended { eid(raw_id) } else { sid(raw_id & 0x7FF) };
        let frame = match kind {
            0 => classic(id, &data[..data.len().min(8)]),
            1 => CanFrame::remote(id, dlc).unwrap(),
            _ => {
                let len = can_port::frame::FD_LENGTHS
                    .iter()
                    .copied()
                    .map(usize::from)
                    .rfind(|&l| l <= data.len())
                    .unwrap_or(0);
                CanFrame::fd(id, &data[..len], kind == 3).unwrap()
            }
        };
        let bits = FrameBits::of(&frame);
        prop_assert_eq!((bits.nominal, bits.data_phase), reference_bits(&frame), "{}", frame);
    }
}

// ---------------------------------------------------------------------------------
// The bus.

fn bus_500k() -> SimBus {
    SimBus::new(SimConfig::classic(500_000).unwrap())
}

fn drain(port: &mut impl CanPort) -> Vec<Received> {
    let mut out = Vec::new();
    while let Some(rx) = port.try_recv().unwrap() {
        out.push(rx);
    }
    out
}

fn frames_with_times(port: &mut impl CanPort) -> Vec<(u32, Duration)> {
    drain(port)
        .into_iter()
        .filter_map(|r| match r {
            Received::Frame { frame, timestamp } => Some((frame.raw_id(), timestamp)),
            Received::Event { .. } => None,
        })
        .collect()
}

#[test]
fn simultaneous_frames_go_out_in_id_order() {
    let bus = bus_500k();
    let mut observer = bus.add_node("observer");
    let mut nodes: Vec<_> = (0..4).map(|i| bus.add_node(&format!("n{i}"))).collect();
    let ids = [0x300, 0x100, 0x7FF, 0x200];
    for (node, &id) in nodes.iter_mut().zip(&ids) {
        node.try_send(&classic(sid(id), &[])).unwrap();
    }
    bus.advance_to(Duration::from_millis(5));
    let got = frames_with_times(&mut observer);
    assert_eq!(
        got.iter().map(|g| g.0).collect::<Vec<_>>(),
        vec![0x100, 0x200, 0x300, 0x7FF]
    );
    // Back to back: each end of frame is the previous one + that frame's duration.
    let t = bus.timing();
    let mut end = Duration::ZERO;
    for (id, eof) in got {
        let d = t.frame_duration(&classic(sid(id), &[]));
        assert_eq!(eof, end + d - t.nominal_bits(3), "id {id:#x}");
        end += d;
    }
    // The senders do not get their own frames back.
    for n in nodes.iter_mut() {
        assert_eq!(
            frames_with_times(n).len(),
            3,
            "{} sees the other three",
            n.name()
        );
    }
    // Losers were counted: 0x300 lost twice, 0x7FF three times, 0x200 once.
    let stats = bus.stats();
    let losses: Vec<u64> = stats.nodes[1..]
        .iter()
        .map(|n| n.arbitration_losses)
        .collect();
    assert_eq!(losses, vec![2, 0, 3, 1]);
}

#[test]
fn a_frame_on_the_wire_is_not_preempted() {
    let bus = bus_500k();
    let mut observer = bus.add_node("observer");
    let mut slow = bus.add_node("slow");
    let mut fast = bus.add_node("fast");
    let first = classic(sid(0x400), &[0xFF; 8]);
    slow.try_send(&first).unwrap();
    bus.advance_to(us(10)); // 0x400 started at 0 and is on the wire
    fast.try_send(&classic(sid(0x002), &[])).unwrap();
    fast.try_send(&classic(sid(0x001), &[])).unwrap(); // FIFO: behind 0x002
    bus.advance_to(Duration::from_millis(2));
    let got = frames_with_times(&mut observer);
    assert_eq!(
        got.iter().map(|g| g.0).collect::<Vec<_>>(),
        vec![0x400, 0x002, 0x001]
    );
    let t = bus.timing();
    let d400 = t.frame_duration(&first);
    assert_eq!(got[0].1, d400 - t.nominal_bits(3));
    assert_eq!(
        got[1].1,
        d400 + t.frame_duration(&classic(sid(0x002), &[])) - t.nominal_bits(3)
    );
    // 0x002 waited from 10 µs to the end of 0x400.
    let waited = bus.stats().per_id[&sid(0x002)].max_queueing;
    assert_eq!(waited, d400 - us(10));
}

#[test]
fn standard_beats_extended_and_data_beats_remote() {
    let bus = bus_500k();
    let mut observer = bus.add_node("observer");
    let mut a = bus.add_node("a");
    let mut b = bus.add_node("b");
    let mut c = bus.add_node("c");
    // Same base id 0x123: extended, standard remote, standard data.
    a.try_send(&classic(eid(0x123 << 18), &[])).unwrap();
    b.try_send(&CanFrame::remote(sid(0x123), 0).unwrap())
        .unwrap();
    c.try_send(&classic(sid(0x123), &[])).unwrap();
    bus.advance_to(Duration::from_millis(2));
    let got: Vec<CanFrame> = drain(&mut observer)
        .iter()
        .filter_map(|r| r.frame().copied())
        .collect();
    assert_eq!(got.len(), 3);
    assert!(!got[0].is_extended() && got[0].kind() == can_port::FrameKind::Classic);
    assert_eq!(got[1].kind(), can_port::FrameKind::Remote);
    assert!(got[2].is_extended());
}

#[test]
fn frames_queued_when_the_bus_goes_idle_join_that_arbitration() {
    let bus = bus_500k();
    let mut observer = bus.add_node("observer");
    let mut a = bus.add_node("a");
    let mut b = bus.add_node("b");
    let first = classic(sid(0x300), &[1]);
    a.try_send(&first).unwrap();
    a.try_send(&classic(sid(0x260), &[2])).unwrap();
    let idle_at = bus.timing().frame_duration(&first);
    bus.advance_to(idle_at);
    // Queued at the very instant 0x260 would start: 0x250 takes part and wins.
    b.try_send(&classic(sid(0x250), &[3])).unwrap();
    bus.advance_to(Duration::from_millis(2));
    let order: Vec<u32> = frames_with_times(&mut observer)
        .iter()
        .map(|g| g.0)
        .collect();
    assert_eq!(order, vec![0x300, 0x250, 0x260]);
}

#[test]
fn frames_arrive_only_once_their_end_of_frame_is_reached() {
    let bus = bus_500k();
    let mut rx = bus.add_node("rx");
    let mut tx = bus.add_node("tx");
    let f = classic(sid(0x123), &[]); // 96 µs, end of frame at 90 µs
    tx.try_send(&f).unwrap();
    bus.advance_to(us(89));
    assert!(rx.try_recv().unwrap().is_none());
    assert_eq!(bus.next_delivery(), Some(us(90)));
    bus.advance_to(us(90));
    let got = rx
        .try_recv()
        .unwrap()
        .expect("delivered at its end of frame");
    assert_eq!(got.timestamp(), us(90));
    assert_eq!(got.frame(), Some(&f));
    assert_eq!(bus.next_delivery(), None);
}

#[test]
fn bus_load_of_periodic_traffic() {
    // Every 10 ms for 1 s at 500 kbit/s: frames A (48 bits), B (127 bits), C (84 bits).
    // load = (48 + 127 + 84) · 100 / (1 s · 500 000 bit/s) = 25 900 / 500 000 = 0.0518.
    let bus = bus_500k();
    let mut _observer = bus.add_node("observer");
    let mut a = bus.add_node("a");
    let mut b = bus.add_node("b");
    let mut c = bus.add_node("c");
    let fa = classic(sid(0x123), &[]);
    let fb = classic(sid(0x000), &[0; 8]);
    let fc = classic(eid(0x1234_5678), &[0x11, 0x22]);
    for k in 0..100u64 {
        bus.advance_to(Duration::from_millis(10 * k));
        a.try_send(&fa).unwrap();
        b.try_send(&fb).unwrap();
        c.try_send(&fc).unwrap();
    }
    bus.advance_to(Duration::from_secs(1));
    let stats = bus.stats();
    assert_eq!(stats.elapsed, Duration::from_secs(1));
    assert_eq!(stats.frames, 300);
    assert_eq!(stats.bits, 25_900);
    assert_eq!(stats.busy, us(51_800));
    assert!(
        (stats.load() - 0.0518).abs() < 1e-12,
        "load {}",
        stats.load()
    );
    for f in [&fa, &fb, &fc] {
        assert_eq!(stats.per_id[&f.id()].frames, 100);
    }
    // 0x000 always wins, 0x123 waits for it, the extended frame for both.
    assert_eq!(stats.per_id[&fb.id()].max_queueing, Duration::ZERO);
    assert_eq!(stats.per_id[&fa.id()].max_queueing, us(254));
    assert_eq!(stats.per_id[&fc.id()].max_queueing, us(254 + 96));
    // A new window starts empty.
    bus.reset_stats();
    bus.advance_to(Duration::from_secs(2));
    let later = bus.stats();
    assert_eq!((later.frames, later.busy), (0, Duration::ZERO));
    assert_eq!(later.load(), 0.0);
}

#[test]
fn full_transmit_queue_is_reported_not_blocked() {
    let bus = bus_500k();
    let mut _rx = bus.add_node("rx");
    let mut tx = bus.add_node_with(
        "tx",
        NodeOptions {
            tx_queue_len: Some(3),
            ..NodeOptions::default()
        },
    );
    let f = classic(sid(0x10), &[0; 8]);
    for _ in 0..3 {
        tx.try_send(&f).unwrap();
    }
    assert!(matches!(tx.try_send(&f), Err(SendError::QueueFull)));
    assert!(matches!(tx.try_send(&f), Err(SendError::QueueFull)));
    let c = tx.counters();
    assert_eq!((c.sent, c.queue_full), (3, 2));
    // Once one frame is on the wire there is room for one more.
    bus.advance_to(us(1));
    assert_eq!(tx.tx_pending(), 2);
    tx.try_send(&f).unwrap();
    assert!(matches!(tx.try_send(&f), Err(SendError::QueueFull)));
    assert_eq!(bus.stats().nodes[1].max_tx_queue, 3);
}

#[test]
fn full_receive_queue_drops_and_counts() {
    let bus = bus_500k();
    let mut rx = bus.add_node_with(
        "rx",
        NodeOptions {
            rx_queue_len: Some(2),
            ..NodeOptions::default()
        },
    );
    let mut tx = bus.add_node("tx");
    for i in 0..5u8 {
        tx.try_send(&classic(sid(0x10), &[i])).unwrap();
    }
    bus.advance_to(Duration::from_millis(5));
    let got: Vec<u8> = drain(&mut rx)
        .iter()
        .filter_map(|r| r.frame().map(|f| f.data()[0]))
        .collect();
    assert_eq!(got, vec![0, 1]);
    assert_eq!(rx.counters().rx_dropped, 3);
    assert_eq!(rx.counters().received, 2);
}

#[test]
fn own_messages_only_when_asked_for() {
    let bus = bus_500k();
    let mut plain = bus.add_node("plain");
    let mut echo = bus.add_node_with(
        "echo",
        NodeOptions {
            recv_own_msgs: true,
            ..NodeOptions::default()
        },
    );
    plain.try_send(&classic(sid(0x1), &[])).unwrap();
    echo.try_send(&classic(sid(0x2), &[])).unwrap();
    bus.advance_to(Duration::from_millis(1));
    let ids = |p: &mut dyn CanPort| -> Vec<u32> {
        std::iter::from_fn(|| p.try_recv().unwrap())
            .filter_map(|r| r.frame().map(|f| f.raw_id()))
            .collect()
    };
    assert_eq!(ids(&mut plain), vec![0x2]);
    assert_eq!(ids(&mut echo), vec![0x1, 0x2]);
}

#[test]
fn a_classic_only_node_refuses_fd_and_does_not_receive_it() {
    let bus = bus_500k();
    let mut fd_node = bus.add_node("fd");
    let mut classic_node = bus.add_node_with(
        "sja1000",
        NodeOptions {
            classic_only: true,
            ..NodeOptions::default()
        },
    );
    let fd = CanFrame::fd(sid(0x10), &[7; 16], true).unwrap();
    match classic_node.try_send(&fd) {
        Err(SendError::Unsupported { frame, .. }) => assert_eq!(frame, fd),
        other => panic!("FD on a classic-only node gave {other:?}"),
    }
    assert_eq!(classic_node.counters(), PortCounters::default());
    assert_eq!(classic_node.tx_pending(), 0);
    fd_node.try_send(&fd).unwrap();
    fd_node.try_send(&classic(sid(0x11), &[1])).unwrap();
    classic_node.try_send(&classic(sid(0x12), &[2])).unwrap();
    bus.advance_to(Duration::from_millis(5));
    let ids = |p: &mut dyn CanPort| -> Vec<u32> {
        std::iter::from_fn(|| p.try_recv().unwrap())
            .filter_map(|r| r.frame().map(|f| f.raw_id()))
            .collect()
    };
    assert_eq!(ids(&mut classic_node), vec![0x11]);
    assert_eq!(ids(&mut fd_node), vec![0x12]);
    assert_eq!(
        bus.stats().frames,
        3,
        "the FD frame was on the bus all the same"
    );
}

#[test]
fn injected_bus_events_reach_the_chosen_nodes() {
    let bus = bus_500k();
    let mut a = bus.add_node("a");
    let mut b = bus.add_node("b");
    bus.advance_to(us(500));
    bus.inject_event(BusEvent::bus_off(), Some(b.node_index()));
    assert!(a.try_recv().unwrap().is_none());
    match b.try_recv().unwrap() {
        Some(Received::Event { event, timestamp }) => {
            assert!(event.is_bus_off());
            assert_eq!(timestamp, us(500));
        }
        other => panic!("expected the bus-off event, got {other:?}"),
    }
    assert_eq!(b.counters().events, 1);
}

/// A small contended scenario; returns everything observable.
fn scenario() -> (Vec<Vec<Received>>, can_port::BusStats) {
    let bus = SimBus::new(SimConfig::fd(500_000, 2_000_000).unwrap());
    let mut clock = SimClock::new(bus.clone());
    let mut ports: Vec<_> = (0..5).map(|i| bus.add_node(&format!("n{i}"))).collect();
    let mut seen = vec![Vec::new(); ports.len()];
    let mut x = 0x1234_5678u32;
    for step in 0..400u64 {
        clock.sleep_until(us(250 * step));
        for (p, log) in ports.iter_mut().zip(seen.iter_mut()) {
            log.extend(drain(p));
        }
        for (i, p) in ports.iter_mut().enumerate() {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            if x.is_multiple_of(3) {
                let id = sid(0x100 + (x >> 8) % 0x80);
                let frame = if i % 2 == 0 {
                    classic(id, &x.to_le_bytes())
                } else {
                    CanFrame::fd(id, &[x as u8; 16], x.is_multiple_of(2)).unwrap()
                };
                let _ = p.try_send(&frame);
            }
        }
    }
    (seen, bus.stats())
}

#[test]
fn same_calls_same_result() {
    let (first, first_stats) = scenario();
    let (second, second_stats) = scenario();
    let total: usize = first.iter().map(Vec::len).sum();
    assert!(total > 500, "scenario too quiet: {total}");
    assert_eq!(first, second);
    assert_eq!(first_stats, second_stats);
    // It had real contention, and each node's receive times never go back.
    let losses: u64 = first_stats.nodes.iter().map(|n| n.arbitration_losses).sum();
    assert!(losses > 10, "only {losses} arbitration losses");
    for log in &first {
        assert!(log.windows(2).all(|w| w[0].timestamp() <= w[1].timestamp()));
    }
}

#[test]
fn sim_clock_drives_the_bus_through_the_clock_trait() {
    let bus = bus_500k();
    let mut rx = bus.add_node("rx");
    let mut tx = bus.add_node("tx");
    let mut clock: Box<dyn Clock> = Box::new(SimClock::new(bus.clone()));
    tx.try_send(&classic(sid(0x55), &[1, 2])).unwrap();
    clock.sleep_until(Duration::from_millis(1));
    assert_eq!(clock.now(), Duration::from_millis(1));
    assert_eq!(bus.now(), Duration::from_millis(1));
    let got = rx
        .try_recv()
        .unwrap()
        .expect("delivered by the clock's sleep");
    assert!(got.timestamp() < Duration::from_millis(1));
}

#[test]
fn fifo_and_priority_nodes_order_their_own_queue_differently() {
    let order_with = |tx_order: TxOrder| -> Vec<u32> {
        let bus = bus_500k();
        let mut observer = bus.add_node("observer");
        let mut ecu = bus.add_node_with(
            "ecu",
            NodeOptions {
                tx_order,
                ..NodeOptions::default()
            },
        );
        for id in [0x300, 0x100, 0x200, 0x100] {
            ecu.try_send(&classic(sid(id), &[id as u8])).unwrap();
        }
        bus.advance_to(Duration::from_millis(2));
        frames_with_times(&mut observer)
            .iter()
            .map(|g| g.0)
            .collect()
    };
    assert_eq!(order_with(TxOrder::Fifo), vec![0x300, 0x100, 0x200, 0x100]);
    assert_eq!(
        order_with(TxOrder::Priority),
        vec![0x100, 0x100, 0x200, 0x300]
    );
}

#[test]
fn priority_node_still_loses_to_a_lower_id_elsewhere() {
    let bus = bus_500k();
    let mut observer = bus.add_node("observer");
    let mut ecu = bus.add_node_with(
        "ecu",
        NodeOptions {
            tx_order: TxOrder::Priority,
            ..NodeOptions::default()
        },
    );
    let mut other = bus.add_node("other");
    ecu.try_send(&classic(sid(0x300), &[])).unwrap();
    ecu.try_send(&classic(sid(0x120), &[])).unwrap();
    other.try_send(&classic(sid(0x110), &[])).unwrap();
    bus.advance_to(Duration::from_millis(2));
    let order: Vec<u32> = frames_with_times(&mut observer)
        .iter()
        .map(|g| g.0)
        .collect();
    assert_eq!(order, vec![0x110, 0x120, 0x300]);
}

#[test]
fn a_disconnected_node_neither_sends_nor_receives() {
    let bus = bus_500k();
    let mut vdc = bus.add_node("vdc");
    let mut yaw = bus.add_node_with(
        "yaw",
        NodeOptions {
            tx_queue_len: Some(2),
            ..NodeOptions::default()
        },
    );
    let mut steer = bus.add_node("steer");
    bus.set_connected(yaw.node_index(), false);
    for k in 0..3u8 {
        let _ = yaw.try_send(&classic(sid(0x0C0), &[k]));
    }
    steer.try_send(&classic(sid(0x0A0), &[9])).unwrap();
    bus.advance_to(Duration::from_millis(5));
    // vdc sees only the steering frame; yaw sees nothing and its queue filled up.
    assert_eq!(
        frames_with_times(&mut vdc)
            .iter()
            .map(|g| g.0)
            .collect::<Vec<_>>(),
        vec![0x0A0]
    );
    assert!(yaw.try_recv().unwrap().is_none());
    assert_eq!(yaw.counters().queue_full, 1);
    assert_eq!(yaw.tx_pending(), 2);
    // Reconnected: the two queued frames go out, delivered after the reconnection.
    bus.set_connected(yaw.node_index(), true);
    bus.advance_to(Duration::from_millis(10));
    let got = frames_with_times(&mut vdc);
    assert_eq!(got.len(), 2);
    assert!(
        got.iter()
            .all(|g| g.0 == 0x0C0 && g.1 > Duration::from_millis(5))
    );
}

#[test]
fn one_sim_clock_drives_two_buses() {
    let b1 = bus_500k();
    let b2 = SimBus::new(SimConfig::classic(125_000).unwrap());
    let (mut tx1, mut rx1) = (b1.add_node("tx1"), b1.add_node("rx1"));
    let (mut tx2, mut rx2) = (b2.add_node("tx2"), b2.add_node("rx2"));
    let mut clock = SimClock::for_buses([b1.clone(), b2.clone()]);
    let f = classic(sid(0x123), &[]); // 48 bits: 96 µs at 500k, 384 µs at 125k
    tx1.try_send(&f).unwrap();
    tx2.try_send(&f).unwrap();
    clock.sleep_until(us(200));
    assert_eq!(frames_with_times(&mut rx1), vec![(0x123, us(90))]);
    assert!(
        rx2.try_recv().unwrap().is_none(),
        "125k frame ends at 360 µs"
    );
    clock.sleep_until(us(400));
    assert_eq!(frames_with_times(&mut rx2), vec![(0x123, us(360))]);
    assert_eq!((b1.now(), b2.now()), (us(400), us(400)));
    assert_eq!(clock.buses().len(), 2);
}
