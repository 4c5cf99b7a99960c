//! Serde specifications of controllers, plants and references, as written in the
//! daemon's experiment file and the plant simulator's configuration. Every struct rejects
//! unknown keys; enums are internally tagged by `kind` with kebab-case names.
//!
//! Building validates everything and names the offending field in the error, e.g.
//! `controller.kp: must be finite and >= 0, got NaN`.

mod controller;
mod limits;
mod plant;
mod reference;

pub use controller::*;
pub use limits::OutputLimits;
pub use plant::*;
pub use reference::*;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hysteresis::ThresholdConvention;
    use crate::pi_ff::Integrator;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Experiment {
        controller: ControllerSpec,
        plant: PlantSpec,
        reference: ReferenceSpec,
    }

    const EXPERIMENT: &str = r#"
        [controller]
        kind = "pi-ff"
        kp = 3.0
        ki = 50.0
        inverse = "nano-op65"
        output_min = -10.0
        output_max = 10.0

        [plant]
        kind = "nano-op65"
        weight_perturbation = 0.15
        noise_std = 0.001
        adc_bits = 16
        adc_range = [-50.0, 50.0]
        seed = 3

        [reference]
        kind = "sine"
        amplitude = 25.0
        frequency = 10.0
    "#;

    #[test]
    fn parses_and_builds_an_experiment() {
        let e: Experiment = toml::from_str(EXPERIMENT).unwrap();
        let ControllerSpec::PiFf(c) = &e.controller else {
            panic!("{:?}", e.controller)
        };
        assert_eq!(c.g, 1.0);
        assert_eq!(c.integrator, Integrator::Trapezoidal);
        assert_eq!(
            c.inverse,
            Some(InverseSpec::Preset(HysteresisPreset::NanoOp65))
        );
        let PlantSpec::NanoOp65(p) = &e.plant else {
            panic!("{:?}", e.plant)
        };
        assert_eq!(p.convention, ThresholdConvention::FullWidth);
        let ctrl = e.controller.build(2e-5).unwrap();
        assert_eq!(ctrl.name(), "pi-ff");
        assert_eq!(e.plant.build(2e-5).unwrap().name(), "nano-op65");
        assert_eq!(e.reference.build().unwrap().frequency(), 10.0);
    }

    #[test]
    fn parses_the_other_variants() {
        let c: ControllerSpec = toml::from_str(
            r#"
            kind = "pi-ff"
            kp = 1.0
            ki = 2.0
            integrator = "forward-euler"
            inverse = { thresholds = [0.0, 1.0], weights = [2.0, 0.5], convention = "half-width" }
            "#,
        )
        .unwrap();
        c.build(1e-4).unwrap();
        let p: PlantSpec =
            toml::from_str("kind = \"linear-tf\"\nnum = [1.717e8]\nden = [1.0, 5.743e3, 1.717e8]")
                .unwrap();
        assert_eq!(p.build(1e-5).unwrap().name(), "linear-tf");
        let mut p: PlantSpec = toml::from_str(
            "kind = \"bimorph\"\nnoise_std = 1e-9\nadc_bits = 16\nadc_range = [-1e-4, 1e-4]",
        )
        .unwrap();
        assert_eq!(p.build(1e-4).unwrap().name(), "bimorph");
        assert_eq!(p.kind_name(), "bimorph");
        p.set_seed(7);
        let PlantSpec::Bimorph(b) = &p else { panic!() };
        assert_eq!((b.seed, b.k, b.substeps), (7, 4385.0, 16));
        let p: PlantSpec = toml::from_str("kind = \"bimorph\"\ngamma = 0.5").unwrap();
        assert_eq!(p.build(1e-4).err().unwrap().field, "plant.gamma");
        for r in [
            "kind = \"sum-of-sines\"\ncomponents = [{ amplitude = 1.0, frequency = 25.0 }, { amplitude = 2.0, frequency = 50.0, phase = 0.5 }]",
            "kind = \"triangle\"\namplitude = 1.0\nfrequency = 5.0",
            "kind = \"sawtooth\"\namplitude = 1.0\nfrequency = 5.0\noffset = 2.0\nphase = 1.0",
            "kind = \"constant\"\nvalue = 3.0",
        ] {
            let spec: ReferenceSpec = toml::from_str(r).unwrap();
            spec.build().unwrap();
        }
    }

    #[test]
    fn parses_linear_controllers() {
        for (text, name) in [
            ("kind = \"linear\"\nnum = [3.0, 50.0]\nden = [1.0, 0.0]", "linear"),
            ("kind = \"linear\"\nnum = [3.0, 50.0]\nden = [1.0, 0.0]\ndiscretisation = \"zoh\"\nfeedforward_gain = 1.0\ninverse = \"nano-op65\"\noutput_max = 5.0", "linear"),
            ("kind = \"linear\"\nnum = [1.0, 2.0]\nden = [1.0, 3.0, 4.0]\nprewarp_frequency = 100.0", "linear"),
            ("kind = \"linear\"\na = [[0.0, 1.0], [-4.0, -3.0]]\nb = [0.0, 1.0]\nc = [2.0, 1.0]", "linear"),
            ("kind = \"linear\"\ndomain = \"discrete\"\nsample_period = 1e-4\nnum = [0.5, -0.2]\nden = [1.0, -0.9]", "linear"),
            ("kind = \"h-infinity\"", "h-infinity"),
            ("kind = \"pid\"", "pid"),
            ("kind = \"pid\"\nkp = 2.0\nti = 0.01\ntd = 0.0\nb = 1.0\ninverse = \"nano-op65\"\noutput_min = -5.0", "pid"),
            ("kind = \"h-infinity\"\ninverse = \"none\"\nfeedforward_gain = 0.5\nprewarp_frequency = 250.0", "h-infinity"),
            ("kind = \"smc\"", "smc"),
            ("kind = \"smc\"\nk0 = 0.05\nk1 = 7.0\nvelocity = \"plant\"\ninverse = \"none\"\noutput_max = 10.0", "smc"),
            ("kind = \"chen-add\"", "chen-add"),
            ("kind = \"chen-add\"\neps1 = 0.001\ndiscretisation = \"zoh\"\noutput_min = -112.5\noutput_max = 112.5", "chen-add"),
        ] {
            let spec: ControllerSpec = toml::from_str(text).expect(text);
            assert_eq!(spec.build(1e-4).expect(text).name(), name);
        }
        let ControllerSpec::HInfinity(h) = toml::from_str("kind = \"h-infinity\"").unwrap() else {
            panic!()
        };
        assert_eq!(h, HInfinitySpec::default());
        assert_eq!(h.num, [2700.0, 1.62e6]);
        assert_eq!(
            h.inverse,
            InverseChoice::On(InverseSpec::Preset(HysteresisPreset::NanoOp65))
        );
        let h: ControllerSpec =
            toml::from_str("kind = \"h-infinity\"\ninverse = \"none\"").unwrap();
        let ControllerSpec::HInfinity(h) = h else {
            panic!()
        };
        assert_eq!(h.inverse, InverseChoice::Off(NoInverse::None));
    }

    #[test]
    fn linear_errors_name_the_field() {
        for (text, field) in [
            ("kind = \"linear\"\nnum = [1.0]", "controller.den"),
            ("kind = \"linear\"\nb = [1.0]\nc = [1.0]", "controller.a"),
            ("kind = \"linear\"\nnum = [1.0]\nden = [1.0, 1.0]\na = [[1.0]]", "controller.num"),
            ("kind = \"linear\"\ndomain = \"discrete\"\nnum = [1.0]\nden = [1.0, 0.5]", "controller.sample_period"),
            ("kind = \"linear\"\ndomain = \"discrete\"\nsample_period = 2e-4\nnum = [1.0]\nden = [1.0, 0.5]", "controller.sample_period"),
            ("kind = \"linear\"\ndomain = \"discrete\"\nsample_period = 1e-4\ndiscretisation = \"zoh\"\nnum = [1.0]\nden = [1.0, 0.5]", "controller.discretisation"),
            ("kind = \"linear\"\nsample_period = 1e-4\nnum = [1.0]\nden = [1.0, 0.5]", "controller.sample_period"),
            ("kind = \"linear\"\nnum = [1.0]\nden = [1.0, 0.5]\nprewarp_frequency = 6000.0", "controller.prewarp_frequency"),
            ("kind = \"linear\"\nnum = [1.0]\nden = [1.0, 0.5]\ndiscretisation = \"zoh\"\nprewarp_frequency = 60.0", "controller.prewarp_frequency"),
            ("kind = \"h-infinity\"\nden = [1.0, 2.0, 3.0, 4.0, 5.0]\nnum = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]", "controller.num"),
            ("kind = \"smc\"\nk0 = 1.5", "controller.k0"),
            ("kind = \"smc\"\nmu = 0.0", "controller.mu"),
            ("kind = \"chen-add\"\neps2 = -1.0", "controller.eps2"),
        ] {
            let spec: ControllerSpec = toml::from_str(text).expect(text);
            assert_eq!(spec.build(1e-4).err().expect(text).field, field, "{text}");
        }
        assert!(
            toml::from_str::<ControllerSpec>("kind = \"h-infinity\"\ninverse = \"off\"").is_err()
        );
        assert!(toml::from_str::<ControllerSpec>(
            "kind = \"linear\"\nnum = [1.0]\nden = [1.0, 1.0]\nki = 1.0"
        )
        .is_err());
    }

    #[test]
    fn rejects_unknown_keys() {
        for bad in [
            "kind = \"pi-ff\"\nkp = 1.0\nki = 1.0\nkd = 1.0",
            "kind = \"pi-ff\"\nkp = 1.0\nki = 1.0\ninverse = { thresholds = [0.0], weights = [1.0], extra = 1 }",
            "kind = \"pid\"\nkp = 1.0\nki = 1.0",
        ] {
            assert!(toml::from_str::<ControllerSpec>(bad).is_err(), "{bad}");
        }
        assert!(
            toml::from_str::<PlantSpec>("kind = \"nano-op65\"\nweight_perturbaton = 0.1").is_err()
        );
        assert!(toml::from_str::<ReferenceSpec>(
            "kind = \"sine\"\namplitude = 1.0\nfrequency = 1.0\nfreq = 2.0"
        )
        .is_err());
    }

    #[test]
    fn limits_sit_beside_the_controller_keys_and_unknown_keys_are_still_refused() {
        let c: ControllerSpec =
            toml::from_str("kind = \"pid\"\noutput_min = -5.0\nslew_limit = 1e3").unwrap();
        match &c {
            ControllerSpec::Pid(p) => {
                assert_eq!(p.limits.output_min, Some(-5.0));
                assert_eq!(p.limits.slew_limit, Some(1e3));
                assert_eq!(p.limits.output_max, None);
            }
            other => panic!("{other:?}"),
        }
        for kind in [
            "kind = \"pid\"",
            "kind = \"pi-ff\"\nkp = 1.0\nki = 1.0\ng = 1.0",
            "kind = \"linear\"\nnum = [1.0]\nden = [1.0]",
            "kind = \"h-infinity\"",
            "kind = \"smc\"",
            "kind = \"chen-add\"",
            "kind = \"hwang-forward\"",
        ] {
            let text = format!("{kind}\noutput_mni = -5.0");
            let ok = format!("{kind}\noutput_max = 5.0");
            assert!(toml::from_str::<ControllerSpec>(&ok).is_ok(), "{ok}");
            let e = toml::from_str::<ControllerSpec>(&text).unwrap_err();
            assert!(e.to_string().contains("output_mni"), "{kind}: {e}");
        }
    }

    #[test]
    fn a_linear_tf_plant_with_the_nano_op65_operator_is_the_nano_op65() {
        let spec: PlantSpec = toml::from_str(&format!(
            "kind = \"linear-tf\"\nnum = [{a0:?}]\nden = [1.0, {a1:?}, {a0:?}]\nhysteresis = \"nano-op65\"",
            a0 = crate::plant::NANO_OP65_A0,
            a1 = crate::plant::NANO_OP65_A1
        ))
        .unwrap();
        let ts = 2e-5;
        let mut ours = spec.build(ts).unwrap();
        let mut theirs: Box<dyn crate::Plant> =
            Box::new(crate::plant::nano_op65(&Default::default(), ts).unwrap());
        let r = crate::reference::Reference::sine(30.0, 50.0, 30.0, 0.0).unwrap();
        for k in 0..5_000 {
            let u = r.eval(k as f64 * ts).r;
            ours.step(u);
            theirs.step(u);
            assert_eq!(
                ours.true_output().to_bits(),
                theirs.true_output().to_bits(),
                "k {k}"
            );
        }
        assert!(ours.true_output().abs() > 1.0);
        let bad: PlantSpec = toml::from_str(
            "kind = \"linear-tf\"\nnum = [1.0]\nden = [1.0, 1.0]\nhysteresis = { thresholds = [0.0, 1.0], weights = [1.0] }",
        )
        .unwrap();
        let e = bad.build(1e-4).err().unwrap().to_string();
        assert!(e.starts_with("plant.hysteresis"), "{e}");
    }

    #[test]
    fn errors_name_the_field() {
        let spec = ControllerSpec::PiFf(PiFfSpec {
            kp: f64::NAN,
            ki: 1.0,
            g: 1.0,
            integrator: Integrator::default(),
            inverse: None,
            limits: OutputLimits::NONE,
        });
        let err = spec.build(1e-4).err().unwrap();
        assert_eq!(
            err.to_string(),
            "controller.kp: must be finite and >= 0, got NaN"
        );
        let spec: ControllerSpec = toml::from_str(
            "kind = \"pi-ff\"\nkp = 1.0\nki = 1.0\ninverse = { thresholds = [0.0, 0.5, 0.4], weights = [1.0, 1.0, 1.0] }",
        )
        .unwrap();
        let err = spec.build(1e-4).err().unwrap();
        assert_eq!(err.field, "controller.inverse.thresholds[2]");
        let p: PlantSpec = toml::from_str("kind = \"nano-op65\"\nadc_bits = 12").unwrap();
        assert_eq!(p.build(1e-4).err().unwrap().field, "plant.adc_range");
        let p: PlantSpec =
            toml::from_str("kind = \"nano-op65\"\nweight_perturbation = -6.0").unwrap();
        assert_eq!(
            p.build(1e-4).err().unwrap().field,
            "plant.weight_perturbation.weights[0]"
        );
        let r: ReferenceSpec =
            toml::from_str("kind = \"sine\"\namplitude = -1.0\nfrequency = 1.0").unwrap();
        assert_eq!(r.build().unwrap_err().field, "reference.amplitude");
        let err = PlantSpec::LinearTf(LinearTfSpec {
            num: vec![1.0],
            den: vec![1.0, 1.0],
            hysteresis: None,
            noise_std: 0.0,
            adc_bits: None,
            adc_range: None,
            seed: 0,
        })
        .build(0.0)
        .err()
        .unwrap();
        assert_eq!(err.field, "plant.ts");
    }
}
