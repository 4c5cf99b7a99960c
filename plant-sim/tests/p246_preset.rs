//! The `p246` preset parses, builds at the model's 0.8 ms and at no other period.

use hil_plant_sim::SimConfig;

const PRESET: &str = include_str!("../presets/p246.toml");

#[test]
fn p246_preset_parses_and_builds_at_its_cycle_time() {
    let cfg = SimConfig::parse(PRESET, "presets/p246.toml").unwrap();
    assert_eq!(cfg.plant.kind_name(), "p246");
    assert_eq!(cfg.plant.native_sample_period(), Some(8e-4));
    assert_eq!((cfg.io.output_min, cfg.io.output_max), (-60.0, 60.0));
    let mut p = cfg.plant.build(8e-4).unwrap();
    for _ in 0..100 {
        p.step(5.0);
    }
    let y = p.measure();
    // 0.007 µm codes, near N̄p(5)·B(1)/A(1) = 4.63 µm.
    assert!((y - 4.63).abs() < 0.05, "{y}");
    let err = cfg.plant.build(1e-4).err().unwrap();
    assert_eq!(err.field, "plant.ts");
}
