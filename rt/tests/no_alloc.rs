//! The cycle-side primitives do not allocate, counted by the real global allocator.

use hil_latency::LatencyHistogram;
use hil_rt::{clock, PeriodicClock};
use hil_test_support::alloc_counter::{count_in_this_thread, is_installed, CountingAllocator};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator::new();

#[test]
fn record_and_clock_do_not_allocate() {
    assert!(is_installed());
    let mut h = LatencyHistogram::new();
    let mut pc = PeriodicClock::starting_now(100_000);
    let (_, c) = count_in_this_thread(|| {
        for i in 0..10_000u64 {
            let now = clock::monotonic_ns();
            h.record(now % 1_000_000 + i);
            h.record(u64::MAX); // saturating path too
            pc.skip_missed(now);
            pc.advance();
        }
        clock::sleep_until(clock::monotonic_ns() + 10_000);
        clock::sleep_until_spin(clock::monotonic_ns() + 10_000, 5_000);
        h.percentiles()
    });
    assert!(c.is_zero(), "cycle-side code allocated: {c:?}");
    assert_eq!(h.len(), 20_000);
    assert_eq!(h.saturated(), 10_000);
}
