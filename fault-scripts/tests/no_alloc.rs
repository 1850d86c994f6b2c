//! The engine's frame path does not allocate: counted with test-support's counting
//! global allocator.
//!
//! Only allocations of the test's own thread count: the test harness's main thread
//! may allocate at any moment while it waits for the test.

mod common;

use std::time::Duration;

use common::*;
use fault_scripts::{Direction, Engine, FaultRecord, FaultSink, Outputs};
use test_support::counting_alloc::{CountingAllocator, allocations};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// Counts records into fixed fields, as a real-time sink would.
#[derive(Default)]
struct Tally {
    records: u64,
    last_fault: usize,
}

impl FaultSink for Tally {
    fn record(&mut self, r: &FaultRecord<'_>) {
        self.records += 1;
        self.last_fault = r.event().fault_index;
    }
}

#[test]
fn ten_active_faults_process_and_poll_without_allocating() {
    let s = script(include_str!("../benches/ten_faults.toml"));
    // Plus an injection, so poll has periodic work too.
    let mut s2 = s.clone();
    let babble =
        script("version = 1\n[[fault]]\nname = \"b\"\naction = \"babble\"\nperiod = \"1 ms\"\n");
    s2.faults.extend(babble.faults);
    let mut engine = Engine::new(&s2);
    let frames = [
        (frame(0x130, &[1, 2, 3, 4, 5, 6, 7, 8]), Direction::B2ToB1),
        (frame(0x0C2, &[1, 2, 3, 4, 5, 6, 7, 8]), Direction::B2ToB1),
        (frame(0x1A0, &[1, 2, 3, 4, 5, 6, 7, 8]), Direction::B2ToB1),
        (frame(0x221, &[1, 2, 3, 4]), Direction::B1ToB2),
    ];
    let mut out = Outputs::new();
    let mut sink = Tally::default();
    let mut t = Duration::ZERO;
    let mut pump = |engine: &mut Engine, n: usize, t: &mut Duration, sink: &mut Tally| {
        let mut sent = 0usize;
        for i in 0..n {
            *t += Duration::from_micros(100);
            let (f, d) = &frames[i % frames.len()];
            engine.process(f, *d, *t, sink, &mut out);
            sent += out.len();
            while engine.poll(*t, sink, &mut out) {
                sent += out.len();
            }
            sent += out.len();
        }
        sent
    };
    pump(&mut engine, 1000, &mut t, &mut sink); // warm-up: nothing is allocated lazily, but be fair
    let before = allocations();
    let sent = pump(&mut engine, 100_000, &mut t, &mut sink);
    let after = allocations();
    assert!(sent > 100_000, "frames flowed ({sent})");
    assert!(sink.records > 100_000, "faults acted ({})", sink.records);
    let c = engine.counters();
    assert!(c.modified > 0 && c.delayed > 0 && c.injected > 0 && c.duplicated > 0);
    assert_eq!(after - before, 0, "allocations on the frame path");
}
