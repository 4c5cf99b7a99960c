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
