//! The report of a 2 kHz run with what a realtime run on a loaded machine records (missed
//! samples, an overrun gap, wake-up latencies, a spike far beyond the rest): every chart is
//! drawn inside its plot area, with the evaluation window shaded and the missed samples and
//! overruns marked. Checked on the pixels of the PNGs. The run itself is lockstep, so the
//! test does not depend on the machine keeping a deadline; the disturbances are written in.
use std::path::{Path, PathBuf};
use std::process::Command;

use hil_cli::report::{render, ReportArgs};
use hil_recorder::{read_npy, NpyWriter, NPY_FILE};
use shm_schema::{TELEMETRY_MISSED_SAMPLE, TELEMETRY_OVERRUN};

fn experiment() -> String {
    hil_daemon::experiment_text::PiFfSine::new("rt-2khz", "lockstep", 2_000.0, 1.5)
        .kp(0.0)
        .set("on_missed_sample = \"hold\"\npeer_lost_after = 1000")
        .evaluate("skip_s = 0.5")
        .text()
}

fn run_dir(scratch: &Path) -> PathBuf {
    let exp = scratch.join("exp.toml");
    std::fs::write(&exp, experiment()).unwrap();
    let runs = scratch.join("runs");
    let o = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(["demo", "--no-rt", "--experiment"])
        .arg(&exp)
        .arg("--output-dir")
        .arg(&runs)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    std::fs::read_dir(&runs)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.is_dir())
        .unwrap()
}

/// What this machine's loop gave, plus what a loaded one gives: five missed samples, a
/// 20 ms overrun gap and a sensor spike a hundred times the swing.
fn disturb(dir: &Path) -> (usize, usize) {
    let path = dir.join(NPY_FILE);
    let mut recs = read_npy(&path).unwrap();
    for (i, r) in recs.iter_mut().enumerate() {
        r.wake_latency = 20_000 + (i as u32 % 97) * 300;
    }
    for r in &mut recs[1_000..1_005] {
        r.y = f64::NAN;
        r.e = f64::NAN;
        r.flags |= TELEMETRY_MISSED_SAMPLE;
    }
    recs[1_600].y = 2_500.0;
    recs[1_600].e = recs[1_600].r - 2_500.0;
    recs.drain(2_200..2_240);
    recs[2_200].flags |= TELEMETRY_OVERRUN;
    let mut w = NpyWriter::create(&path).unwrap();
    for r in &recs {
        w.push(r).unwrap();
    }
    w.finish().unwrap();
    let count = |bit| recs.iter().filter(|r| r.flags & bit != 0).count();
    (count(TELEMETRY_MISSED_SAMPLE), count(TELEMETRY_OVERRUN))
}

/// A pixel of a series' colour, not the white ground, grey grid or black-and-grey text.
fn coloured(p: &[u8]) -> bool {
    let (hi, lo) = (p.iter().max().unwrap(), p.iter().min().unwrap());
    hi - lo > 40
}

#[test]
fn every_chart_of_a_disturbed_realtime_run_stays_inside_its_plot_area() {
    let scratch = std::env::temp_dir().join(format!("hil-report-px-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    std::fs::create_dir_all(&scratch).unwrap();
    let dir = run_dir(&scratch);
    let (missed, overruns) = disturb(&dir);
    assert!(missed >= 5 && overruns >= 1);
    let out = scratch.join("report");
    let args = ReportArgs {
        runs: vec![dir],
        out: None,
        from: None,
        to: None,
        columns: 1000,
    };
    let drawn = render(&args, &out).unwrap();
    let stems: Vec<&str> = drawn.iter().map(|d| d.stem.as_str()).collect();
    for want in [
        "tracking",
        "tracking-zoom",
        "error",
        "error-zoom",
        "control",
    ] {
        assert!(stems.contains(&want), "{want} missing from {stems:?}");
    }
    for d in &drawn {
        let decoder = png::Decoder::new(std::fs::File::open(&d.png).unwrap());
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        let channels = info.color_type.samples();
        let (w, h) = (info.width as i32, info.height as i32);
        let a = d.area;
        assert!(
            a.x0 > 0 && a.y0 > 0 && a.x1 < w && a.y1 < h,
            "{}: {a:?}",
            d.stem
        );
        let (mut outside, mut inside) = (Vec::new(), 0usize);
        for y in 0..h {
            for x in 0..w {
                let i = ((y * w + x) as usize) * channels;
                if !coloured(&buf[i..i + 3]) {
                    continue;
                }
                // Anti-aliasing may tint the pixel just beyond the edge.
                if x >= a.x0 - 1 && x <= a.x1 && y >= a.y0 - 1 && y <= a.y1 {
                    inside += 1;
                } else {
                    outside.push((x, y));
                }
            }
        }
        // The time charts have the shaded window and the marks in colour at least.
        let timed = ["tracking", "error", "control"]
            .iter()
            .any(|t| d.stem.starts_with(t));
        assert!(
            !timed || inside > 500,
            "{}: almost nothing drawn ({inside} px)",
            d.stem
        );
        assert!(
            outside.is_empty(),
            "{}: {} coloured pixels outside the plot area {a:?}, e.g. {:?}",
            d.stem,
            outside.len(),
            &outside[..outside.len().min(5)]
        );
    }
    // The time charts carry the window and the marks in their legend (the SVG has text).
    let svg = std::fs::read_to_string(out.join("error.svg")).unwrap();
    assert!(svg.contains("evaluation window"), "no window in the legend");
    assert!(
        svg.contains(&format!("missed samples ({missed})")),
        "no missed marks"
    );
    assert!(
        svg.contains(&format!("overruns ({overruns})")),
        "no overrun marks"
    );
    let _ = std::fs::remove_dir_all(&scratch);
}
