//! A counting global allocator for the tests that check a path allocates nothing.
//!
//! The type is shared; the `#[global_allocator]` static is not (a library cannot give
//! a test binary its allocator), so each test binary that counts declares it:
//!
//! ```text
//! use test_support::counting_alloc::{CountingAllocator, allocations_during};
//!
//! #[global_allocator]
//! static ALLOCATOR: CountingAllocator = CountingAllocator;
//!
//! #[test]
//! fn the_hot_path_does_not_allocate() {
//!     assert_eq!(allocations_during(|| hot_path()), 0);
//! }
//! ```
//!
//! Counts are per thread: a test measures only what its own thread allocates, not
//! what the test harness or other tests running in parallel do. The const-initialised
//! thread-local is read without allocating, so counting never counts itself.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};

/// Forwards every call to the system allocator and counts `alloc`, `alloc_zeroed`
/// and `realloc` on the calling thread.
pub struct CountingAllocator;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

/// Set by the first allocation through [`CountingAllocator`]: whether it is this
/// binary's global allocator at all (else every count would be a silent 0).
static IN_USE: AtomicBool = AtomicBool::new(false);

fn note_allocation() {
    if !IN_USE.load(Ordering::Relaxed) {
        IN_USE.store(true, Ordering::Relaxed);
    }
    // `try_with`: the thread-local may be gone while a thread shuts down.
    let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
}

// SAFETY: forwards unchanged to the system allocator; only counts on the side.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_allocation();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// The allocations made on this thread so far.
///
/// Panics when [`CountingAllocator`] is not the binary's `#[global_allocator]`: a
/// test would then see no allocations and pass whatever the code does.
pub fn allocations() -> u64 {
    assert!(
        IN_USE.load(Ordering::Relaxed),
        "CountingAllocator is not the #[global_allocator] of this test binary"
    );
    ALLOCATIONS.with(Cell::get)
}

/// The allocations made on this thread while running `f`.
pub fn allocations_during(f: impl FnOnce()) -> u64 {
    let before = allocations();
    f();
    allocations() - before
}
