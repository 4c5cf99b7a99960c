//! Zero heap allocations per cycle in steady state, over iceoryx2 against a simulator
//! process, with telemetry published every cycle. Alone in its binary so the counting
//! allocator sees no other test.
use hil_daemon::cycle::{run, EndReason, Monotonic, RunControl};
use hil_exchange::{DaemonLink, Endpoint, TelemetryPublisher};
use hil_rt::alloc_counter::{count_in_this_thread, is_installed, CountingAllocator};
use hil_tests::*;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator::new();

#[test]
fn the_cycle_does_not_allocate() {
    assert!(is_installed(), "counting allocator not installed");
    let rig = rig("alloc");
    let _sim = SimProcess::start(&rig, None);
    let ep = Endpoint::new(&rig, "test-daemon").unwrap();
    let mut link = DaemonLink::open_daemon(&ep).unwrap();
    let mut telemetry = TelemetryPublisher::open(&ep).unwrap();
    let shutdown = std::sync::atomic::AtomicBool::new(false);
    let mut counts = Vec::new();
    // Same experiment, two lengths: setup and teardown allocate the same either way, so
    // any difference is what the extra cycles allocated.
    for (i, cycles) in [(0, 10_000u64), (1, 10_000), (2, 110_000)] {
        let exp = table_3_1_experiment(50.0, 100_000.0, cycles as f64 / 100_000.0, 1.0);
        assert_eq!(exp.cycles, cycles);
        let mut prep = exp.prepare().unwrap();
        let ctl = RunControl::default();
        let (out, c) = count_in_this_thread(|| {
            run(
                &mut link,
                &mut prep,
                &mut telemetry,
                &ctl,
                &shutdown,
                &Monotonic,
            )
        });
        if i == 0 && matches!(out.end, EndReason::NoPeer(_)) {
            // The simulator may still be starting; the first run is a warm-up anyway.
            continue;
        }
        assert_eq!(out.end, EndReason::Completed, "{:?}", out.end);
        assert_eq!(out.cycles_done, cycles);
        println!("{cycles} cycles: {c:?}");
        counts.push((cycles, c));
    }
    let (n_short, short) = counts[counts.len() - 2];
    let (n_long, long) = counts[counts.len() - 1];
    assert_eq!(
        (long.allocs, long.reallocs),
        (short.allocs, short.reallocs),
        "{} extra cycles allocated {} times",
        n_long - n_short,
        long.allocs as i64 - short.allocs as i64
    );
    assert_eq!(telemetry.dropped(), 0);
}
