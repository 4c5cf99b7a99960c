//! The lockstep loop across two processes: Table 3.1 of the dissertation, and bit-for-bit
//! agreement with the same loop run in-process.
use hil_daemon::cycle::EndReason;
use hil_tests::*;

/// Paper values (Edardar, Table 3.1, "Simulation" column), max |e| in µm.
const TABLE_3_1: [(f64, f64); 5] = [
    (1.0, 0.177),
    (10.0, 0.375),
    (50.0, 0.39),
    (100.0, 0.42),
    (200.0, 0.53),
];

#[test]
fn table_3_1_reproduced_over_iceoryx2_within_10_percent() {
    let rig = rig("t31");
    let _sim = SimProcess::start(&rig, None); // built-in default: Nano-OP65, weights +0.15
    for (f, paper) in TABLE_3_1 {
        // At least 1 s for the integrator transient, evaluated over the last 2 periods.
        let duration = (1.0f64).max(3.0 / f) + 2.0 / f;
        let exp = table_3_1_experiment(f, 200_000.0, duration, 2.0);
        let (out, _) = run_over_iceoryx2(&rig, &exp);
        assert_eq!(out.end, EndReason::Completed, "{f} Hz: {:?}", out.end);
        assert_eq!(out.missed_samples, 0);
        let ours = out.metrics.max_abs_error;
        let ratio = ours / paper;
        println!("{f:>5} Hz: paper {paper:.3} µm, ours {ours:.4} µm, ratio {ratio:.3}");
        assert!(
            (0.9..=1.1).contains(&ratio),
            "{f} Hz: max|e| {ours} vs paper {paper} (ratio {ratio})"
        );
    }
}

#[test]
fn lockstep_over_iceoryx2_is_bit_identical_to_in_process() {
    // Noise and ADC quantisation on, so the comparison covers the seeded paths too.
    let sim_config = r#"
rig = "default"
[plant]
kind = "nano-op65"
weight_perturbation = 0.15
noise_std = 0.002
adc_bits = 16
adc_range = [-40.0, 40.0]
seed = 7
"#;
    let rig = rig("bitid");
    let _sim = SimProcess::start(&rig, Some(sim_config));
    let exp = table_3_1_experiment(50.0, 100_000.0, 0.3, 2.0);
    let (a, rec_a) = run_over_iceoryx2(&rig, &exp);
    let (b, rec_b) = run_in_process(sim_config, &exp);
    assert_eq!(a.end, EndReason::Completed);
    assert_eq!(b.end, EndReason::Completed);
    assert_eq!(rec_a.records.len(), exp.cycles as usize);
    assert_eq!(rec_a.records.len(), rec_b.records.len());
    for (x, y) in rec_a.records.iter().zip(&rec_b.records) {
        assert_eq!(x.header.seq, y.header.seq);
        for (name, p, q) in [
            ("r", x.r, y.r),
            ("y", x.y, y.y),
            ("u", x.u, y.u),
            ("e", x.e, y.e),
        ] {
            assert_eq!(
                p.to_bits(),
                q.to_bits(),
                "cycle {}: {name} differs: {p:e} over iceoryx2, {q:e} in-process",
                x.header.seq
            );
        }
    }
    assert_eq!(a.metrics, b.metrics);
    // The loop tracks (a wrong ADC range or a diverging loop would pass the comparison).
    assert!(a.metrics.max_abs_error < 0.6, "{:?}", a.metrics);
    println!(
        "{} cycles bit-identical; max|e| {:.6} µm",
        rec_a.records.len(),
        a.metrics.max_abs_error
    );
}

/// Busy threads, two per core, at normal priority, until dropped.
struct Hogs {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Hogs {
    fn on_every_core() -> Self {
        use std::sync::atomic::Ordering;
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        let threads = (0..2 * cores)
            .map(|i| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    // SAFETY: a zeroed cpu_set_t with one core set, for this thread only.
                    unsafe {
                        let mut set: libc::cpu_set_t = std::mem::zeroed();
                        libc::CPU_SET(i % cores, &mut set);
                        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
                    }
                    let mut x = 0u64;
                    while !stop.load(Ordering::Relaxed) {
                        x = std::hint::black_box(
                            x.wrapping_mul(6364136223846793005).wrapping_add(1),
                        );
                    }
                })
            })
            .collect();
        Self { stop, threads }
    }
}

impl Drop for Hogs {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

#[test]
fn lockstep_is_bit_identical_with_every_core_busy() {
    // Virtual time must not depend on load: with CPU hogs on both cores the simulator
    // and the loop are descheduled for whole time slices, and the trace stays the same.
    let sim_config = "rig = \"default\"\n[plant]\nkind = \"nano-op65\"\nweight_perturbation = 0.15\nnoise_std = 0.002\nseed = 11\n";
    let rig = rig("bitload");
    let _sim = SimProcess::start(&rig, Some(sim_config));
    let exp = table_3_1_experiment(50.0, 100_000.0, 0.2, 2.0);
    let (b, rec_b) = run_in_process(sim_config, &exp);
    let hogs = Hogs::on_every_core();
    let (a, rec_a) = run_over_iceoryx2(&rig, &exp);
    drop(hogs);
    assert_eq!(a.end, EndReason::Completed, "{:?}", a.end);
    assert_eq!(a.missed_samples, 0);
    assert_eq!(rec_a.records.len(), rec_b.records.len());
    for (x, y) in rec_a.records.iter().zip(&rec_b.records) {
        assert_eq!(x.header.seq, y.header.seq);
        assert_eq!(
            x.y.to_bits(),
            y.y.to_bits(),
            "cycle {}: y differs",
            x.header.seq
        );
        assert_eq!(
            x.u.to_bits(),
            y.u.to_bits(),
            "cycle {}: u differs",
            x.header.seq
        );
    }
    assert_eq!(a.metrics, b.metrics);
    println!(
        "{} cycles bit-identical under load; exchange p99.9 {} µs",
        rec_a.records.len(),
        a.timing.summary().exchange.p999 / 1000
    );
}
