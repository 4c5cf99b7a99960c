//! Wake-up latency of a 1 ms `sleep_until` loop, with and without SCHED_FIFO, beside
//! cyclictest on the same core and priority. Prints percentiles; asserts only counts and
//! non-negativity (the machine is shared: no wall-clock upper bounds).

use hil_latency::cyclictest::{self, CyclictestConfig};
use hil_latency::LatencyHistogram;
use hil_rt::setup::{allowed_cpus, apply_current_thread, probe, set_timer_slack_ns, RtRequest};
use hil_rt::wakeup::{measure_wakeups, WakeupConfig};

const PERIOD_NS: u64 = 1_000_000;
const CYCLES: u64 = 2000;
const PRIORITY: i32 = 80;

fn measure_on_thread(req: RtRequest, slack_ns: Option<u64>) -> LatencyHistogram {
    std::thread::spawn(move || {
        apply_current_thread(&req).expect("probe said this is possible");
        if let Some(ns) = slack_ns {
            set_timer_slack_ns(ns).unwrap();
        }
        let mut h = LatencyHistogram::new();
        let r = measure_wakeups(
            &WakeupConfig {
                period_ns: PERIOD_NS,
                cycles: CYCLES,
                spin_ns: None,
            },
            &mut h,
        );
        assert_eq!(r.cycles, CYCLES);
        assert_eq!(h.len(), CYCLES);
        let p = h.percentiles();
        assert!(p.min <= p.p50 && p.p50 <= p.p99 && p.p99 <= p.max);
        h
    })
    .join()
    .unwrap()
}

fn cyclictest_beside(label: &str, priority: Option<i32>, cpu: Option<usize>) {
    let cfg = CyclictestConfig {
        priority,
        cpu,
        interval_us: (PERIOD_NS / 1000) as u32,
        loops: Some(CYCLES),
        histogram_us: 10_000,
        mlock: priority.is_some(),
        ..CyclictestConfig::default()
    };
    match cyclictest::run(&cfg) {
        Ok(r) => println!("{label:<28} {}", r.percentiles),
        Err(e) => hil_test_support::skip(format!("{label}: {e}")),
    }
}

#[test]
fn wakeup_latency_1ms_sched_other() {
    let h = measure_on_thread(RtRequest::default(), None);
    println!("{:<28} {}", "sleep_until SCHED_OTHER", h.percentiles());
    // Default 50 us timer slack pads SCHED_OTHER sleeps; show the difference.
    let h = measure_on_thread(RtRequest::default(), Some(1));
    println!("{:<28} {}", "sleep_until OTHER slack=1ns", h.percentiles());
    cyclictest_beside("cyclictest SCHED_OTHER", None, None);
}

#[test]
fn wakeup_latency_1ms_sched_fifo_pinned() {
    let cpu = *allowed_cpus().last().expect("an allowed cpu");
    let req = RtRequest {
        lock_memory: true,
        prefault_stack_bytes: 256 * 1024,
        prefault_heap_bytes: 0,
        priority: Some(PRIORITY),
        cpu: Some(cpu),
    };
    let missing = probe(&req);
    if !missing.is_empty() {
        let why: Vec<String> = missing.iter().map(ToString::to_string).collect();
        return hil_test_support::skip(why.join("; "));
    }
    let h = measure_on_thread(req, None);
    println!(
        "{:<28} {}",
        format!("sleep_until FIFO{PRIORITY} cpu{cpu}"),
        h.percentiles()
    );
    cyclictest_beside(
        &format!("cyclictest FIFO{PRIORITY} cpu{cpu}"),
        Some(PRIORITY),
        Some(cpu),
    );
}
