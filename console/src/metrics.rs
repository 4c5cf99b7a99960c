//! `/metrics` in the Prometheus text format (version 0.0.4), for a lab's monitoring.

use std::fmt::Write;
use std::sync::atomic::Ordering;

use crate::rig::Shared;

/// The metrics page.
pub fn render(shared: &Shared, rig: &str) -> String {
    let mut out = String::new();
    let lbl = format!("rig=\"{}\"", escape(rig));
    let put = |out: &mut String, name: &str, kind: &str, help: &str, rows: &[(String, f64)]| {
        let _ = writeln!(out, "# HELP {name} {help}");
        let _ = writeln!(out, "# TYPE {name} {kind}");
        for (labels, v) in rows {
            let labels = if labels.is_empty() {
                lbl.clone()
            } else {
                format!("{lbl},{labels}")
            };
            let _ = writeln!(out, "{name}{{{labels}}} {}", num(*v));
        }
    };
    let (state, up, age, done, total, missed, overruns, peer_up, peer_age) = {
        let st = shared.status.lock().unwrap();
        let age = st
            .last_answer
            .map_or(f64::NAN, |t| t.elapsed().as_secs_f64());
        let peer = &st.detail["io_peer"];
        let peer_age = peer["last_answer_ms_ago"]
            .as_f64()
            .map_or(f64::NAN, |ms| ms / 1000.0);
        let peer_up = if st.state == shm_schema::STATE_RUNNING {
            // During a run the run's own exchange is the peer check.
            st.daemon_up
        } else {
            st.daemon_up && peer_age < 1.0
        };
        (
            st.state,
            st.daemon_up,
            age,
            st.cycles_done,
            st.cycles_total,
            st.missed,
            st.overruns,
            peer_up,
            peer_age,
        )
    };
    put(
        &mut out,
        "hil_daemon_up",
        "gauge",
        "1 if the daemon answered the last status request",
        &[(String::new(), f64::from(u8::from(up)))],
    );
    put(
        &mut out,
        "hil_daemon_answer_age_seconds",
        "gauge",
        "Seconds since the daemon last answered",
        &[(String::new(), age)],
    );
    let states = [
        (shm_schema::STATE_IDLE, "idle"),
        (shm_schema::STATE_RUNNING, "running"),
        (shm_schema::STATE_FINISHED, "finished"),
        (shm_schema::STATE_FAULTED, "faulted"),
    ];
    let rows: Vec<(String, f64)> = states
        .iter()
        .map(|(s, n)| {
            (
                format!("state=\"{n}\""),
                f64::from(u8::from(up && *s == state)),
            )
        })
        .collect();
    put(
        &mut out,
        "hil_rig_state",
        "gauge",
        "The daemon's state (1 for the current one)",
        &rows,
    );
    put(
        &mut out,
        "hil_io_peer_up",
        "gauge",
        "1 if the I/O process answers (idle heartbeat, or in the run)",
        &[(String::new(), f64::from(u8::from(peer_up)))],
    );
    put(
        &mut out,
        "hil_io_peer_answer_age_seconds",
        "gauge",
        "Seconds since the I/O process answered the idle heartbeat",
        &[(String::new(), peer_age)],
    );
    put(
        &mut out,
        "hil_cycles_done",
        "gauge",
        "Cycles done in the current or last run",
        &[(String::new(), done as f64)],
    );
    put(
        &mut out,
        "hil_cycles_total",
        "gauge",
        "Cycles planned for the current or last run",
        &[(String::new(), total as f64)],
    );
    put(
        &mut out,
        "hil_missed_samples",
        "gauge",
        "Missed samples in the current or last run",
        &[(String::new(), missed as f64)],
    );
    put(
        &mut out,
        "hil_overruns",
        "gauge",
        "Overruns in the current or last run",
        &[(String::new(), overruns as f64)],
    );
    let t = shared.timing.lock().unwrap();
    put(
        &mut out,
        "hil_limited_cycles",
        "gauge",
        "Cycles with the output limited, seen by the console in this run",
        &[(String::new(), t.limited as f64)],
    );
    put(
        &mut out,
        "hil_console_telemetry_records_total",
        "counter",
        "Telemetry records the console received",
        &[(String::new(), shared.records.load(Ordering::Relaxed) as f64)],
    );
    put(
        &mut out,
        "hil_console_telemetry_lost_total",
        "counter",
        "Telemetry records the console lost (sequence gaps)",
        &[(String::new(), shared.lost.load(Ordering::Relaxed) as f64)],
    );
    for (name, help, h) in [
        (
            "hil_wake_latency_seconds",
            "Wake-up latency of this run's cycles",
            &t.wake,
        ),
        (
            "hil_exchange_seconds",
            "Exchange round trip of this run's cycles",
            &t.exchange,
        ),
        (
            "hil_sample_to_actuation_seconds",
            "Sample to actuation of this run's cycles",
            &t.s2a,
        ),
    ] {
        let [p50, p99, p999, max] = h.quantiles();
        let rows: Vec<(String, f64)> = [("0.5", p50), ("0.99", p99), ("0.999", p999), ("1", max)]
            .iter()
            .map(|(q, v)| (format!("quantile=\"{q}\""), *v as f64 * 1e-9))
            .collect();
        // A summary without _sum: the console keeps quantiles, not the total time.
        put(&mut out, name, "summary", help, &rows);
        let _ = writeln!(out, "{name}_count{{{lbl}}} {}", h.count());
    }
    out
}

fn num(v: f64) -> String {
    if v.is_nan() {
        "NaN".into()
    } else if v.is_infinite() {
        if v > 0.0 {
            "+Inf".into()
        } else {
            "-Inf".into()
        }
    } else {
        format!("{v}")
    }
}

fn escape(s: &str) -> String {
    s.replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

/// Checks one page of the text format: every line a comment or `name{labels} value`.
/// Returns the samples as (name, labels, value).
pub fn parse(text: &str) -> Result<Vec<(String, String, f64)>, String> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.is_empty() || line.starts_with("# HELP ") || line.starts_with("# TYPE ") {
            continue;
        }
        let bad = |why: &str| format!("line {}: {why}: {line}", i + 1);
        let (name_labels, value) = line.rsplit_once(' ').ok_or_else(|| bad("no value"))?;
        let (name, labels) = match name_labels.split_once('{') {
            Some((n, rest)) => (
                n,
                rest.strip_suffix('}')
                    .ok_or_else(|| bad("unclosed labels"))?,
            ),
            None => (name_labels, ""),
        };
        let name_ok = !name.is_empty()
            && !name.starts_with(|c: char| c.is_ascii_digit())
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == ':');
        if !name_ok {
            return Err(bad("bad metric name"));
        }
        for pair in labels.split(',').filter(|p| !p.is_empty()) {
            let (k, v) = pair.split_once('=').ok_or_else(|| bad("label without ="))?;
            if k.is_empty() || !k.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                return Err(bad("bad label name"));
            }
            if !(v.len() >= 2 && v.starts_with('"') && v.ends_with('"')) {
                return Err(bad("label value not quoted"));
            }
        }
        let v = match value {
            "NaN" => f64::NAN,
            "+Inf" => f64::INFINITY,
            "-Inf" => f64::NEG_INFINITY,
            s => s.parse::<f64>().map_err(|_| bad("value not a number"))?,
        };
        out.push((name.to_owned(), labels.to_owned(), v));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_checker_refuses_what_prometheus_would() {
        assert!(super::parse("a_b{rig=\"x\",q=\"0.5\"} 1.5\nc 2\nd{} NaN\n").is_ok());
        for bad in [
            "1abc 1",
            "a{rig=x} 1",
            "a{rig=\"x\" 1",
            "a 1 2 x",
            "a-b 1",
            "a",
        ] {
            assert!(super::parse(bad).is_err(), "{bad}");
        }
    }
}
