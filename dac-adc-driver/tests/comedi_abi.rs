//! The hand-written comedilib declarations against the C headers: a tiny C program compiled
//! with the system compiler prints sizeof/offsetof and the constants, and every one must
//! match ours. Skips (printing why) where comedilib.h or a C compiler is missing.
//! Then, where libcomedi.so.0 loads, the library's own conversion and calibration-file
//! functions are called through the bindings and must agree with the Rust side.

use std::collections::HashMap;
use std::mem::{offset_of, size_of};
use std::path::{Path, PathBuf};
use std::process::Command;

use hil_daq::comedi::convert::Polynomial;
use hil_daq::comedi::device::{CalibrationFile, Direction};
use hil_daq::comedi::ffi::*;

const HEADER: &str = "/usr/include/comedilib.h";

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hil-comedi-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn c_values() -> Option<HashMap<String, u64>> {
    if !Path::new(HEADER).exists() {
        hil_test_support::skip(format!("{HEADER} is missing (install libcomedi-dev)"));
        return None;
    }
    let Some(cc) = ["cc", "gcc"]
        .into_iter()
        .find(|c| Command::new(c).arg("--version").output().is_ok())
    else {
        hil_test_support::skip("no C compiler (cc or gcc) to read the headers with");
        return None;
    };
    let names = [
        "INSN_MASK_WRITE",
        "INSN_MASK_READ",
        "INSN_MASK_SPECIAL",
        "INSN_READ",
        "INSN_WRITE",
        "INSN_GTOD",
        "INSN_WAIT",
        "COMEDI_SUBD_AI",
        "COMEDI_SUBD_AO",
        "SDF_SOFT_CALIBRATED",
        "SDF_READABLE",
        "SDF_WRITABLE",
        "SDF_GROUND",
        "SDF_COMMON",
        "SDF_DIFF",
        "SDF_OTHER",
        "AREF_GROUND",
        "AREF_COMMON",
        "AREF_DIFF",
        "AREF_OTHER",
        "UNIT_volt",
        "COMEDI_TO_PHYSICAL",
        "COMEDI_FROM_PHYSICAL",
        "COMEDI_OOR_NUMBER",
        "COMEDI_OOR_NAN",
        "COMEDI_MAX_NUM_POLYNOMIAL_COEFFICIENTS",
        "CR_PACK(0x1234, 0x56, 3)",
        "sizeof(lsampl_t)",
        "sizeof(enum comedi_conversion_direction)",
    ];
    let layouts = [
        (
            "comedi_insn",
            &["insn", "n", "data", "subdev", "chanspec", "unused"][..],
        ),
        ("comedi_insnlist", &["n_insns", "insns"]),
        ("comedi_range", &["min", "max", "unit"]),
        (
            "comedi_polynomial_t",
            &["coefficients", "expansion_origin", "order"],
        ),
        ("comedi_softcal_t", &["to_phys", "from_phys"]),
    ];
    let mut src = String::from(
        "#include <stdio.h>\n#include <stddef.h>\n#include <comedilib.h>\nint main(void){\n",
    );
    for n in names {
        src += &format!("printf(\"%s %llu\\n\", \"{n}\", (unsigned long long)({n}));\n");
    }
    for (t, fields) in layouts {
        src += &format!("printf(\"sizeof({t}) %zu\\n\", sizeof({t}));\n");
        src += &format!("printf(\"alignof({t}) %zu\\n\", _Alignof({t}));\n");
        for f in fields {
            src += &format!("printf(\"{t}.{f} %zu\\n\", offsetof({t}, {f}));\n");
        }
    }
    src += "return 0;}\n";
    let dir = scratch("abi");
    std::fs::write(dir.join("abi.c"), src).unwrap();
    let out = Command::new(cc)
        .args(["-o", "abi", "abi.c"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "compiling the header probe failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let run = Command::new(dir.join("abi")).output().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(run.status.success());
    Some(
        String::from_utf8(run.stdout)
            .unwrap()
            .lines()
            .map(|l| {
                let (k, v) = l.rsplit_once(' ').unwrap();
                (k.to_string(), v.parse().unwrap())
            })
            .collect(),
    )
}

#[test]
fn layouts_and_constants_match_the_c_headers() {
    let Some(c) = c_values() else { return };
    let ours: Vec<(&str, u64)> = vec![
        ("INSN_MASK_WRITE", INSN_MASK_WRITE.into()),
        ("INSN_MASK_READ", INSN_MASK_READ.into()),
        ("INSN_MASK_SPECIAL", INSN_MASK_SPECIAL.into()),
        ("INSN_READ", INSN_READ.into()),
        ("INSN_WRITE", INSN_WRITE.into()),
        ("INSN_GTOD", INSN_GTOD.into()),
        ("INSN_WAIT", INSN_WAIT.into()),
        ("COMEDI_SUBD_AI", COMEDI_SUBD_AI as u64),
        ("COMEDI_SUBD_AO", COMEDI_SUBD_AO as u64),
        ("SDF_SOFT_CALIBRATED", SDF_SOFT_CALIBRATED as u64),
        ("SDF_READABLE", SDF_READABLE as u64),
        ("SDF_WRITABLE", SDF_WRITABLE as u64),
        ("SDF_GROUND", SDF_GROUND as u64),
        ("SDF_COMMON", SDF_COMMON as u64),
        ("SDF_DIFF", SDF_DIFF as u64),
        ("SDF_OTHER", SDF_OTHER as u64),
        ("AREF_GROUND", AREF_GROUND.into()),
        ("AREF_COMMON", AREF_COMMON.into()),
        ("AREF_DIFF", AREF_DIFF.into()),
        ("AREF_OTHER", AREF_OTHER.into()),
        ("UNIT_volt", UNIT_VOLT.into()),
        ("COMEDI_TO_PHYSICAL", COMEDI_TO_PHYSICAL as u64),
        ("COMEDI_FROM_PHYSICAL", COMEDI_FROM_PHYSICAL as u64),
        ("COMEDI_OOR_NUMBER", COMEDI_OOR_NUMBER as u64),
        ("COMEDI_OOR_NAN", COMEDI_OOR_NAN as u64),
        (
            "COMEDI_MAX_NUM_POLYNOMIAL_COEFFICIENTS",
            COMEDI_MAX_NUM_POLYNOMIAL_COEFFICIENTS as u64,
        ),
        ("CR_PACK(0x1234, 0x56, 3)", cr_pack(0x1234, 0x56, 3).into()),
        ("sizeof(lsampl_t)", size_of::<lsampl_t>() as u64),
        (
            "sizeof(enum comedi_conversion_direction)",
            size_of::<std::ffi::c_int>() as u64,
        ),
        ("sizeof(comedi_insn)", size_of::<comedi_insn>() as u64),
        ("alignof(comedi_insn)", align_of::<comedi_insn>() as u64),
        ("comedi_insn.insn", offset_of!(comedi_insn, insn) as u64),
        ("comedi_insn.n", offset_of!(comedi_insn, n) as u64),
        ("comedi_insn.data", offset_of!(comedi_insn, data) as u64),
        ("comedi_insn.subdev", offset_of!(comedi_insn, subdev) as u64),
        (
            "comedi_insn.chanspec",
            offset_of!(comedi_insn, chanspec) as u64,
        ),
        ("comedi_insn.unused", offset_of!(comedi_insn, unused) as u64),
        (
            "sizeof(comedi_insnlist)",
            size_of::<comedi_insnlist>() as u64,
        ),
        (
            "alignof(comedi_insnlist)",
            align_of::<comedi_insnlist>() as u64,
        ),
        (
            "comedi_insnlist.n_insns",
            offset_of!(comedi_insnlist, n_insns) as u64,
        ),
        (
            "comedi_insnlist.insns",
            offset_of!(comedi_insnlist, insns) as u64,
        ),
        ("sizeof(comedi_range)", size_of::<comedi_range>() as u64),
        ("alignof(comedi_range)", align_of::<comedi_range>() as u64),
        ("comedi_range.min", offset_of!(comedi_range, min) as u64),
        ("comedi_range.max", offset_of!(comedi_range, max) as u64),
        ("comedi_range.unit", offset_of!(comedi_range, unit) as u64),
        (
            "sizeof(comedi_polynomial_t)",
            size_of::<comedi_polynomial_t>() as u64,
        ),
        (
            "alignof(comedi_polynomial_t)",
            align_of::<comedi_polynomial_t>() as u64,
        ),
        (
            "comedi_polynomial_t.coefficients",
            offset_of!(comedi_polynomial_t, coefficients) as u64,
        ),
        (
            "comedi_polynomial_t.expansion_origin",
            offset_of!(comedi_polynomial_t, expansion_origin) as u64,
        ),
        (
            "comedi_polynomial_t.order",
            offset_of!(comedi_polynomial_t, order) as u64,
        ),
        (
            "sizeof(comedi_softcal_t)",
            size_of::<comedi_softcal_t>() as u64,
        ),
        (
            "alignof(comedi_softcal_t)",
            align_of::<comedi_softcal_t>() as u64,
        ),
        (
            "comedi_softcal_t.to_phys",
            offset_of!(comedi_softcal_t, to_phys) as u64,
        ),
        (
            "comedi_softcal_t.from_phys",
            offset_of!(comedi_softcal_t, from_phys) as u64,
        ),
    ];
    let mut wrong = Vec::new();
    for (name, v) in &ours {
        match c.get(*name) {
            Some(cv) if cv == v => {}
            other => wrong.push(format!("{name}: ours {v:#x}, C {other:x?}")),
        }
    }
    assert_eq!(ours.len(), c.len(), "every C value is compared");
    assert!(
        wrong.is_empty(),
        "bindings disagree with comedilib.h:\n{}",
        wrong.join("\n")
    );
    println!("{} layouts and constants match {HEADER}", ours.len());
}

fn lib() -> Option<&'static Comedilib> {
    match Comedilib::get() {
        Ok(l) => Some(l),
        Err(e) => {
            hil_test_support::skip(e);
            None
        }
    }
}

#[test]
fn rust_polynomials_agree_with_comedilib() {
    let Some(lib) = lib() else { return };
    let polys = [
        Polynomial::linear_to_phys(-10.0, 10.0, 0xffff),
        Polynomial::linear_from_phys(-5.0, 5.0, 0xfff),
        Polynomial {
            coefficients: [-10.002, 3.0518e-4, 1.5e-12, -2e-17],
            origin: 32768.0,
            order: 3,
        },
    ];
    for p in polys {
        let c = p.to_ffi();
        for x in [1.0, 17.0, 2047.0, 32768.0, 65534.0] {
            // SAFETY: valid polynomial.
            let theirs = unsafe { (lib.comedi_to_physical)(x as u32, &c) };
            assert!(
                (p.eval(x) - theirs).abs() < 1e-9,
                "{p:?} at {x}: {} vs {theirs}",
                p.eval(x)
            );
        }
    }
    // The linear fallback is comedi_to_phys / comedi_from_phys.
    let r = comedi_range {
        min: -10.0,
        max: 10.0,
        unit: UNIT_VOLT,
    };
    let to = Polynomial::linear_to_phys(r.min, r.max, 0xffff);
    for raw in [1u32, 100, 0x8000, 0xfffe] {
        // SAFETY: valid range.
        let theirs = unsafe { (lib.comedi_to_phys)(raw, &r, 0xffff) };
        assert!((to.eval(f64::from(raw)) - theirs).abs() < 1e-12);
    }
    // SAFETY: valid range; comedilib's NaN-for-saturation default.
    assert!(unsafe { (lib.comedi_to_phys)(0xffff, &r, 0xffff) }.is_nan());
}

#[test]
fn softcal_polynomials_come_through_the_calibration_file_parser() {
    let Some(_) = lib() else { return };
    let dir = scratch("cal");
    let path = dir.join("board.cal");
    // The format comedi_soft_calibrate writes.
    std::fs::write(
        &path,
        r#"{
	driver_name => "comedi_test",
	board_name => "comedi_test",
	calibrations => [
		{
			subdevice => 0,
			channels => [0, 1, ],
			ranges => [1, ],
			arefs => [],
			caldacs => [],
			softcal_to_phys => {
				expansion_origin => 32767.5,
				coefficients => [0.00125, 0.000152590219, 2.5e-13, ],
			},
		},
		{
			subdevice => 1,
			channels => [],
			ranges => [0, ],
			arefs => [],
			caldacs => [],
			softcal_from_phys => {
				expansion_origin => -0.003,
				coefficients => [32768.2, 3276.4, ],
			},
		},
	],
}
"#,
    )
    .unwrap();
    let cal = CalibrationFile::parse(path.to_str().unwrap()).unwrap();
    let p = cal.converter(0, 1, 1, Direction::ToPhysical).unwrap();
    assert_eq!(p.order, 2);
    assert_eq!(p.origin, 32767.5);
    assert_eq!(p.coefficients[..3], [0.00125, 0.000152590219, 2.5e-13]);
    let q = cal.converter(1, 5, 0, Direction::FromPhysical).unwrap();
    assert_eq!(
        (q.order, q.origin, q.coefficients[..2].to_vec()),
        (1, -0.003, vec![32768.2, 3276.4])
    );
    // comedilib derives the missing direction of an order-1 polynomial only; none here.
    assert!(
        cal.converter(0, 2, 1, Direction::ToPhysical).is_none(),
        "channel 2 not listed"
    );
    assert!(
        cal.converter(0, 0, 0, Direction::ToPhysical).is_none(),
        "range 0 not listed"
    );
    let missing = CalibrationFile::parse(dir.join("absent.cal").to_str().unwrap());
    assert!(matches!(
        missing,
        Err(hil_daq::comedi::ComediError::Calibration { .. })
    ));
    std::fs::write(&path, "{ nonsense").unwrap();
    assert!(CalibrationFile::parse(path.to_str().unwrap()).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_missing_device_is_a_clear_error() {
    let Some(_) = lib() else { return };
    let s = hil_daq::comedi::ComediSettings {
        device: "/dev/comedi-none-such".into(),
        ..Default::default()
    };
    let e = hil_daq::comedi::ComediBackend::open(&s)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("/dev/comedi-none-such"), "{e}");
}
