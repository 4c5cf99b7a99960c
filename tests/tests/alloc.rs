//! Zero heap allocations per cycle in steady state, over iceoryx2 against a simulator
//! process, with telemetry published every cycle. Alone in its binary so the counting
//! allocator sees no other test.
use hil_daemon::cycle::{run, EndReason, Monotonic, RunControl};
use hil_exchange::{telemetry_ring, DaemonLink, Endpoint};
use hil_test_support::alloc_counter::{count_in_this_thread, is_installed, CountingAllocator};
use hil_tests::*;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator::new();

#[test]
fn the_cycle_does_not_allocate() {
    // A change taken at a cycle boundary (the mailbox's only work in the cycle) allocates
    // nothing either; checked alone so nothing else in the run hides it.
    let exp = table_3_1_experiment(50.0, 100_000.0, 0.05, 1.0);
    let mut prep = exp.prepare().unwrap();
    let mut mailbox = prep.mailbox.take().unwrap();
    for k in 0..50 {
        let change = prep
            .knobs
            .change("kp", 1.0 + k as f64, "test", k * 10)
            .unwrap();
        mailbox.send(change).unwrap();
    }
    let (taken, c) = count_in_this_thread(|| {
        let p = &mut prep;
        (0..1_000u64)
            .filter(|&k| {
                p.inbox
                    .apply(k, k as f64 * 1e-5, &mut *p.controller, &mut p.reference)
            })
            .count()
    });
    assert_eq!(taken, 50);
    assert_eq!((c.allocs, c.reallocs), (0, 0), "{c:?}");

    assert!(is_installed(), "counting allocator not installed");
    let rig = rig("alloc");
    let _sim = SimProcess::start(&rig, None);
    let ep = Endpoint::new(&rig, "test-daemon").unwrap();
    let mut link = DaemonLink::open_daemon(&ep).unwrap();
    // The daemon's telemetry path as the cycle sees it: the ring (its publishing thread
    // is covered by the realtime allocation test).
    // Room for the longest run here, so no record is dropped.
    let (mut telemetry, mut tap) = telemetry_ring(128 * 1024);
    let mut forwarded = 0;
    let shutdown = std::sync::atomic::AtomicBool::new(false);
    let mut measure = |cycles: u64| {
        let exp = table_3_1_experiment(50.0, 100_000.0, cycles as f64 / 100_000.0, 1.0);
        assert_eq!(exp.cycles, cycles);
        let mut prep = exp.prepare().unwrap();
        // Changes while it runs, the same in both lengths: taking them must cost nothing.
        let mut mailbox = prep.mailbox.take().unwrap();
        for (at, name, value) in [
            (1_000, "kp", 2.0),
            (2_000, "ki", 40.0),
            (3_000, "reference.frequency", 60.0),
            (4_000, "reference.amplitude", 20.0),
        ] {
            let change = prep.knobs.change(name, value, "test", at).unwrap();
            mailbox.send(change).unwrap();
        }
        let ctl = RunControl::default();
        forwarded += tap.discard();
        count_in_this_thread(|| {
            run(
                &mut link,
                &mut prep,
                &mut telemetry,
                &ctl,
                &shutdown,
                &Monotonic,
            )
        })
    };
    warm_up(|| measure(10_000).0);
    // Same experiment, two lengths: setup and teardown allocate the same either way, so
    // any difference is what the extra cycles allocated.
    let mut counts = Vec::new();
    for cycles in [10_000u64, 110_000] {
        let (out, c) = measure(cycles);
        assert_eq!(out.end, EndReason::Completed, "{:?}", out.end);
        assert_eq!(out.cycles_done, cycles);
        assert_eq!(out.changes.len(), 4, "{:?}", out.changes);
        println!("{cycles} cycles: {c:?}");
        counts.push((cycles, c));
    }
    let (n_short, short) = counts[0];
    let (n_long, long) = counts[1];
    assert_eq!(
        (long.allocs, long.reallocs),
        (short.allocs, short.reallocs),
        "{} extra cycles allocated {} times",
        n_long - n_short,
        long.allocs as i64 - short.allocs as i64
    );
    assert_eq!(telemetry.counters().dropped(), 0);
    assert!(forwarded > 0);
}
