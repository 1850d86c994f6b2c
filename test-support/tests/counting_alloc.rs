//! The counting allocator counts this thread's allocations (alloc, alloc_zeroed,
//! realloc), not other threads', and nothing for code that does not allocate.

use std::hint::black_box;

use test_support::counting_alloc::{CountingAllocator, allocations, allocations_during};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn counts_allocations_of_this_thread() {
    assert_eq!(allocations_during(|| drop(black_box(vec![1u8; 10]))), 1);
    assert_eq!(allocations_during(|| drop(black_box(vec![0u8; 4096]))), 1);
    let grown = allocations_during(|| {
        let mut v: Vec<u64> = Vec::with_capacity(1);
        for i in 0..100 {
            v.push(black_box(i));
        }
        black_box(&v);
    });
    assert!(
        grown >= 2,
        "with_capacity and at least one realloc: {grown}"
    );
    let mut x = 0u64;
    assert_eq!(
        allocations_during(|| {
            for i in 0..1000 {
                x = black_box(x.wrapping_add(i));
            }
        }),
        0
    );
}

#[test]
fn other_threads_do_not_count() {
    let before = allocations();
    std::thread::scope(|s| {
        s.spawn(|| {
            for _ in 0..1000 {
                drop(black_box(vec![1u8; 100]));
            }
        });
    });
    // Spawning the thread allocates on this one (a handful); its 1000 vectors do not.
    let here = allocations() - before;
    assert!(
        here < 100,
        "{here} allocations counted on the spawning thread"
    );
}
