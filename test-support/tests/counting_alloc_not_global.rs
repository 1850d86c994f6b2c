//! Without `#[global_allocator]` the counts would all be zero and every no-allocation
//! test would pass whatever the code does: asking for them panics instead.

use test_support::counting_alloc::allocations;

#[test]
#[should_panic(expected = "CountingAllocator is not the #[global_allocator] of this test binary")]
fn counts_are_refused_when_the_allocator_is_not_installed() {
    allocations();
}
