//! Wake-up latency of an absolute-deadline loop beside cyclictest on the same core and
//! priority. Writes `wakeup.hgrm` (µs) and `wakeup.cyclictest` (our data in cyclictest's
//! layout) plus `cyclictest.txt` into `--out` when given.
//!
//! `cargo run -p hil-rt --release --example wakeup -- --cycles=2000 --period-us=1000
//!  --prio=80 --cpu=1 --spin-us=0 --cpu-latency-us=0 --out=DIR`

use std::fs::File;

use hil_latency::cyclictest::{self, CyclictestConfig};
use hil_latency::LatencyHistogram;
use hil_rt::setup::{apply_current_thread, hold_cpu_latency, probe, rt_throttle, RtRequest};
use hil_rt::wakeup::{measure_wakeups, WakeupConfig};

fn main() {
    let mut cycles = 2000u64;
    let mut period_us = 1000u64;
    let mut prio: Option<i32> = None;
    let mut cpu: Option<usize> = None;
    let mut spin_us = 0u64;
    let mut out: Option<String> = None;
    let mut dma: Option<i32> = None;
    for a in std::env::args().skip(1) {
        let (k, v) = a.split_once('=').unwrap_or((a.as_str(), ""));
        let bad = || -> ! {
            eprintln!("bad argument {a:?}");
            std::process::exit(2)
        };
        match k {
            "--cycles" => cycles = v.parse().unwrap_or_else(|_| bad()),
            "--period-us" => period_us = v.parse().unwrap_or_else(|_| bad()),
            "--prio" => prio = Some(v.parse().unwrap_or_else(|_| bad())),
            "--cpu" => cpu = Some(v.parse().unwrap_or_else(|_| bad())),
            "--spin-us" => spin_us = v.parse().unwrap_or_else(|_| bad()),
            "--out" => out = Some(v.to_string()),
            "--cpu-latency-us" => dma = Some(v.parse().unwrap_or_else(|_| bad())),
            _ => bad(),
        }
    }
    let req = RtRequest {
        lock_memory: prio.is_some(),
        priority: prio,
        cpu,
        ..RtRequest::default()
    };
    let missing = probe(&req);
    if !missing.is_empty() {
        for m in missing {
            eprintln!("refusing to start: {m}");
        }
        std::process::exit(1);
    }
    if let (Some(t), true) = (rt_throttle(), spin_us > 0 && prio.is_some()) {
        if !t.is_unlimited() {
            eprintln!(
                "warning: RT throttling stalls a spinning FIFO thread {} us every {} us",
                t.stall_us_per_period(),
                t.period_us
            );
        }
    }
    let applied = apply_current_thread(&req).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(1)
    });
    // cyclictest holds /dev/cpu_dma_latency itself; without this we compare unequal machines.
    let _qos = dma.map(|us| {
        hold_cpu_latency(us).unwrap_or_else(|e| {
            eprintln!("/dev/cpu_dma_latency: {e}");
            std::process::exit(1)
        })
    });
    let mut h = LatencyHistogram::new();
    let report = measure_wakeups(
        &WakeupConfig {
            period_ns: period_us * 1000,
            cycles,
            spin_ns: (spin_us > 0).then_some(spin_us * 1000),
        },
        &mut h,
    );
    let label = match prio {
        Some(p) => format!("FIFO{p}"),
        None => "OTHER".into(),
    };
    println!("setup: {applied:?}");
    println!(
        "sleep_until {label:<6} {} (missed deadlines: {})",
        h.percentiles(),
        report.missed_deadlines
    );
    let ct = cyclictest::run(&CyclictestConfig {
        priority: prio,
        cpu,
        interval_us: period_us as u32,
        loops: Some(cycles),
        histogram_us: 10_000,
        mlock: prio.is_some(),
        ..CyclictestConfig::default()
    });
    match &ct {
        Ok(r) => println!("cyclictest  {label:<6} {}", r.percentiles),
        Err(e) => hil_test_support::skip(format!("cyclictest: {e}")),
    }
    if let Some(dir) = out {
        let write = || -> std::io::Result<()> {
            std::fs::create_dir_all(&dir)?;
            h.write_hgrm(&mut File::create(format!("{dir}/wakeup.hgrm"))?, 1000.0)?;
            h.write_cyclictest(
                &mut File::create(format!("{dir}/wakeup.cyclictest"))?,
                10_000,
            )?;
            if let Ok(r) = &ct {
                std::fs::write(format!("{dir}/cyclictest.txt"), &r.stdout)?;
            }
            Ok(())
        };
        if let Err(e) = write() {
            eprintln!("writing {dir}: {e}");
            std::process::exit(1);
        }
    }
}
