//! The simulated bus's hot path (advance, send, receive, a full queue) does not
//! allocate once every id has been seen: counted with test-support's counting
//! allocator (this thread's allocations only).

use std::time::Duration;

use can_port::{CanFrame, CanPort, SendError, SimBus, SimConfig};
use test_support::counting_alloc::{CountingAllocator, allocations_during};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn steady_state_loop_does_not_allocate() {
    let bus = SimBus::new(SimConfig::fd(500_000, 2_000_000).unwrap());
    let mut ports: Vec<_> = (0..3).map(|i| bus.add_node(&format!("n{i}"))).collect();
    let ids: Vec<_> = (0..6u32)
        .map(|i| CanFrame::make_id(0x100 + i, false).unwrap())
        .collect();
    let mut full = 0u64;
    let mut received = 0u64;
    let mut step = |k: u64, ports: &mut Vec<can_port::SimPort>| {
        bus.advance_to(Duration::from_micros(500 * k));
        for p in ports.iter_mut() {
            while let Some(rx) = p.try_recv().unwrap() {
                received += u64::from(rx.frame().is_some());
            }
        }
        for (i, id) in ids.iter().enumerate() {
            let frame = if i % 2 == 0 {
                CanFrame::classic(*id, &k.to_le_bytes()).unwrap()
            } else {
                CanFrame::fd(*id, &[k as u8; 32], true).unwrap()
            };
            // Bursts now and then overfill the 64-frame queues.
            let burst = if k.is_multiple_of(50) { 40 } else { 1 };
            for _ in 0..burst {
                match ports[i % 3].try_send(&frame) {
                    Ok(()) => {}
                    Err(SendError::QueueFull) => full += 1,
                    Err(e) => panic!("{e}"),
                }
            }
        }
    };
    // Warm-up: every id gets its statistics entry.
    for k in 0..100 {
        step(k, &mut ports);
    }
    let allocations = allocations_during(|| {
        for k in 100..2100 {
            step(k, &mut ports);
        }
    });
    assert!(full > 0, "the bursts never filled a queue");
    assert!(received > 5_000, "only {received} frames moved");
    assert_eq!(allocations, 0);
}
