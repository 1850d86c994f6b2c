//! The loopback backend's hot path (send, receive, an empty poll, a bus event) does
//! not allocate: counted with test-support's counting allocator (this thread only).

use std::time::{Duration, Instant};

use can_port::{BusEvent, CanFrame, CanPort, LoopbackPort, MonotonicEpoch};
use test_support::counting_alloc::{CountingAllocator, allocations_during};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// Polls until something arrives (loopback delivers at once; the bound is a guard).
fn recv_one(port: &mut LoopbackPort) {
    let deadline = Instant::now() + Duration::from_secs(2);
    while port.try_recv().unwrap().is_none() {
        assert!(Instant::now() < deadline, "nothing arrived");
    }
}

#[test]
fn send_receive_and_empty_polls_do_not_allocate() {
    let epoch = MonotonicEpoch::now();
    let (mut a, mut b) = LoopbackPort::pair(epoch).unwrap();
    let mut looped = LoopbackPort::looped(epoch).unwrap();
    let id = CanFrame::make_id(0x105, false).unwrap();
    let frames = [
        CanFrame::classic(id, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
        CanFrame::fd(id, &[0x5A; 64], true).unwrap(),
        CanFrame::remote(id, 4).unwrap(),
    ];
    let event = BusEvent::bus_off();
    // Warm-up outside the count (first use of the clocks, lazy statics).
    a.try_send(&frames[0]).unwrap();
    recv_one(&mut b);
    let allocations = allocations_during(|| {
        for k in 0..300usize {
            let f = &frames[k % frames.len()];
            a.try_send(f).unwrap();
            recv_one(&mut b);
            assert!(b.try_recv().unwrap().is_none());
            looped.try_send(f).unwrap();
            recv_one(&mut looped);
            if k % 50 == 0 {
                a.send_event(&event).unwrap();
                recv_one(&mut b);
            }
        }
    });
    assert_eq!(b.counters().received, 301);
    assert_eq!(b.counters().events, 6);
    assert_eq!(looped.counters().received, 300);
    assert_eq!(allocations, 0, "{allocations} allocations on the hot path");
}
