//! The console's side of the rig: two ordinary threads, because the iceoryx2 ports are
//! neither async nor `Send`. One drains the telemetry subscription and fans it out; the
//! other owns the control client, polls the daemon's status and carries the page's
//! commands. Both leave the real-time core first and only ever poll, so the daemon,
//! which publishes without waiting for subscribers, is never held up by the console.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use hil_exchange::{ControlClient, Endpoint, TelemetrySubscriber};
use hil_latency::LatencyHistogram;
use serde_json::{json, Value};
use shm_schema::*;

pub use shm_schema::{CONTROL_SET, TELEMETRY_RETUNED};

/// Scope chunks go out this often; the page redraws at about the same rate.
const CHUNK_EVERY: Duration = Duration::from_millis(50);
/// Min/max buckets per chunk and trace: 20 chunks a second give the page at most 2560
/// points a second per trace whatever the loop's rate, which it decimates again per pixel.
const BUCKETS_PER_CHUNK: usize = 64;
/// The daemon's status is asked for this often.
const STATUS_EVERY: Duration = Duration::from_millis(250);
/// Histogram bins of the timing panel: log-spaced from 100 ns to 10 ms, plus overflow.
pub const TIMING_BINS: usize = 50;
const BIN_LO_NS: f64 = 100.0;
const BIN_DECADES: f64 = 5.0;

/// One latency quantity of the timing panel: its histogram since the run started.
pub struct Hist {
    hist: LatencyHistogram,
    /// Counts per log-spaced bin.
    pub bins: [u64; TIMING_BINS + 1],
}

impl Hist {
    fn new() -> Self {
        Self {
            hist: LatencyHistogram::with_bounds(1_000_000_000, 3).expect("valid bounds"),
            bins: [0; TIMING_BINS + 1],
        }
    }

    fn record(&mut self, ns: u64) {
        self.hist.record(ns);
        let x = ((ns.max(1) as f64 / BIN_LO_NS).log10() / BIN_DECADES * TIMING_BINS as f64)
            .floor()
            .max(0.0) as usize;
        self.bins[x.min(TIMING_BINS)] += 1;
    }

    fn reset(&mut self) {
        self.hist.reset();
        self.bins = [0; TIMING_BINS + 1];
    }

    /// p50, p99, p99.9 and max, ns (zeros while empty).
    pub fn quantiles(&self) -> [u64; 4] {
        if self.hist.is_empty() {
            return [0; 4];
        }
        let p = self.hist.percentiles();
        [p.p50, p.p99, p.p999, p.max]
    }

    /// Records seen.
    pub fn count(&self) -> u64 {
        self.hist.len()
    }

    fn to_json(&self) -> Value {
        let [p50, p99, p999, max] = self.quantiles();
        json!({"p50": p50, "p99": p99, "p999": p999, "max": max,
               "count": self.count(), "bins": self.bins.to_vec()})
    }
}

/// The lower edge of timing bin `i`, ns.
pub fn bin_edge_ns(i: usize) -> f64 {
    BIN_LO_NS * 10f64.powf(i as f64 * BIN_DECADES / TIMING_BINS as f64)
}

/// What the telemetry of the current run showed so far.
pub struct Timing {
    /// Wake-up latency.
    pub wake: Hist,
    /// Exchange round trip.
    pub exchange: Hist,
    /// Sample to actuation.
    pub s2a: Hist,
    /// Cycles with the output limited.
    pub limited: u64,
    /// Missed samples (the records' running total).
    pub missed: u64,
    /// Overruns (the records' running total).
    pub overruns: u64,
    /// Cycles where a parameter change took effect.
    pub retuned: u64,
    /// The last record's cycle number and experiment time.
    pub last: Option<(u64, f64)>,
}

impl Timing {
    fn new() -> Self {
        Self {
            wake: Hist::new(),
            exchange: Hist::new(),
            s2a: Hist::new(),
            limited: 0,
            missed: 0,
            overruns: 0,
            retuned: 0,
            last: None,
        }
    }

    fn add(&mut self, t: &Telemetry) {
        if matches!(self.last, Some((k, _)) if t.header.seq < k) {
            // A new experiment numbers its cycles from 0 again.
            self.wake.reset();
            self.exchange.reset();
            self.s2a.reset();
            self.limited = 0;
            self.retuned = 0;
        }
        self.last = Some((t.header.seq, t.t));
        self.wake.record(t.wake_latency_ns);
        self.exchange.record(t.exchange_ns);
        self.s2a.record(t.sample_to_actuation_ns);
        self.limited += u64::from(t.flags & TELEMETRY_LIMITED != 0);
        self.retuned += u64::from(t.flags & TELEMETRY_RETUNED != 0);
        self.missed = t.missed_samples;
        self.overruns = t.overruns;
    }

    /// The timing panel's data.
    pub fn to_json(&self) -> Value {
        json!({
            "type": "timing",
            "bin_edges_ns": (0..=TIMING_BINS).map(bin_edge_ns).collect::<Vec<_>>(),
            "wake": self.wake.to_json(),
            "exchange": self.exchange.to_json(),
            "s2a": self.s2a.to_json(),
            "missed": self.missed,
            "overruns": self.overruns,
            "limited": self.limited,
            "retuned": self.retuned,
        })
    }
}

/// The daemon as the last status poll saw it.
#[derive(Default)]
pub struct Status {
    /// Whether the last poll got an answer.
    pub daemon_up: bool,
    /// When an answer last came.
    pub last_answer: Option<Instant>,
    /// Why the last poll failed.
    pub error: Option<String>,
    /// `STATE_*`.
    pub state: u32,
    /// Run the answer is about.
    pub run_id: u64,
    /// Progress.
    pub cycles_done: u64,
    /// Progress.
    pub cycles_total: u64,
    /// Counted by the daemon.
    pub missed: u64,
    /// Counted by the daemon.
    pub overruns: u64,
    /// The answer's text, parsed (a summary once a run ended).
    pub detail: Value,
    /// What this console submitted last: the daemon's running status names only the run.
    pub submitted: Option<Value>,
}

/// Everything the HTTP side reads; written by the two rig threads.
pub struct Shared {
    /// The last status.
    pub status: Mutex<Status>,
    /// The current run's timing.
    pub timing: Mutex<Timing>,
    /// Scope chunks, as JSON text, for every WebSocket.
    pub scope: tokio::sync::broadcast::Sender<Arc<str>>,
    /// Records received.
    pub records: AtomicU64,
    /// Records lost by this console's subscription (sequence gaps).
    pub lost: AtomicU64,
    /// Whether the telemetry subscription is open (the service admits only a few).
    pub subscribed: AtomicBool,
    /// Why it is not.
    pub subscribe_error: Mutex<Option<String>>,
    /// Tells both threads to end.
    pub quit: AtomicBool,
    control: Mutex<mpsc::Sender<Job>>,
}

/// A control-service answer, as the page sees it.
#[derive(Clone, Debug)]
pub struct Answer {
    /// `ANSWER_*`.
    pub code: u32,
    /// `STATE_*`.
    pub state: u32,
    /// The run it is about.
    pub run_id: u64,
    /// Progress and counts, as the daemon's answer carries them.
    pub counts: [u64; 4],
    /// The daemon's text.
    pub text: String,
}

struct Job {
    command: u32,
    run_id: u64,
    text: String,
    reply: tokio::sync::oneshot::Sender<Result<Answer, String>>,
}

impl Shared {
    /// Sends one request to the daemon through the control thread.
    pub async fn call(&self, command: u32, run_id: u64, text: String) -> Result<Answer, String> {
        let (reply, rx) = tokio::sync::oneshot::channel();
        let job = Job {
            command,
            run_id,
            text,
            reply,
        };
        self.control
            .lock()
            .map_err(|_| "the control thread is gone".to_owned())?
            .send(job)
            .map_err(|_| "the control thread is gone".to_owned())?;
        rx.await
            .map_err(|_| "the control thread ended without answering".to_owned())?
    }
}

/// Starts the two rig threads for `rig`; they stay off core `rt_cpu`.
pub fn start(rig: &str, rt_cpu: Option<usize>) -> anyhow::Result<Arc<Shared>> {
    // Checked here, where the error can still stop the console with a message.
    shm_schema::ServiceNames::new(rig)?;
    let (tx, rx) = mpsc::channel();
    let shared = Arc::new(Shared {
        status: Mutex::new(Status::default()),
        timing: Mutex::new(Timing::new()),
        scope: tokio::sync::broadcast::channel(64).0,
        records: AtomicU64::new(0),
        lost: AtomicU64::new(0),
        subscribed: AtomicBool::new(false),
        subscribe_error: Mutex::new(None),
        quit: AtomicBool::new(false),
        control: Mutex::new(tx),
    });
    let node = format!("hil-console-{}", std::process::id());
    {
        let (s, rig, node) = (shared.clone(), rig.to_owned(), format!("{node}-t"));
        std::thread::Builder::new()
            .name("console-telemetry".into())
            .spawn(move || {
                hil_rt::leave_rt_core(rt_cpu);
                telemetry_thread(&s, &rig, &node)
            })?;
    }
    {
        let (s, rig, node) = (shared.clone(), rig.to_owned(), format!("{node}-c"));
        std::thread::Builder::new()
            .name("console-control".into())
            .spawn(move || {
                hil_rt::leave_rt_core(rt_cpu);
                control_thread(&s, &rig, &node, rx)
            })?;
    }
    Ok(shared)
}

fn telemetry_thread(shared: &Shared, rig: &str, node: &str) {
    let ep = match Endpoint::new(rig, node) {
        Ok(ep) => ep,
        Err(e) => {
            *shared.subscribe_error.lock().unwrap() = Some(format!("{e}"));
            return;
        }
    };
    let mut sub: Option<TelemetrySubscriber> = None;
    let mut last_try = Instant::now() - Duration::from_secs(10);
    let mut chunk: Vec<Telemetry> = Vec::with_capacity(16 * 1024);
    let mut last_flush = Instant::now();
    while !shared.quit.load(Ordering::Relaxed) {
        let Some(s) = sub.as_mut() else {
            if last_try.elapsed() >= Duration::from_secs(1) {
                last_try = Instant::now();
                match TelemetrySubscriber::open(&ep) {
                    Ok(s) => {
                        sub = Some(s);
                        shared.subscribed.store(true, Ordering::Relaxed);
                        *shared.subscribe_error.lock().unwrap() = None;
                    }
                    Err(e) => {
                        *shared.subscribe_error.lock().unwrap() = Some(format!(
                            "telemetry subscription refused (the service admits 4 \
                             subscribers; the recorder takes one per run): {e}"
                        ))
                    }
                }
            }
            std::thread::sleep(Duration::from_millis(100));
            continue;
        };
        let before = chunk.len();
        // Bounded, so a fast loop cannot keep this thread from flushing.
        for _ in 0..20_000 {
            match s.try_recv() {
                Ok(Some(rec)) => {
                    if let Some(prev) = chunk.last() {
                        if rec.header.seq < prev.header.seq {
                            // A new run: send what belongs to the old one first.
                            flush(shared, &mut chunk);
                        }
                    }
                    chunk.push(rec);
                }
                Ok(None) => break,
                Err(e) => {
                    *shared.subscribe_error.lock().unwrap() = Some(format!("{e}"));
                    shared.subscribed.store(false, Ordering::Relaxed);
                    sub = None;
                    break;
                }
            }
        }
        let got = chunk.len().saturating_sub(before);
        if let Some(s) = &sub {
            shared.lost.store(s.lost(), Ordering::Relaxed);
        }
        if got > 0 {
            shared.records.fetch_add(got as u64, Ordering::Relaxed);
            let mut t = shared.timing.lock().unwrap();
            for rec in &chunk[before..] {
                t.add(rec);
            }
        }
        if last_flush.elapsed() >= CHUNK_EVERY {
            last_flush = Instant::now();
            flush(shared, &mut chunk);
        }
        if got == 0 {
            // Records only leave at the next flush, so waking before it buys nothing; the
            // queue holds 160 ms of a 100 kHz loop, three times this wait. Each wake-up
            // is a timer interrupt on the core the I/O peer answers from.
            let next = CHUNK_EVERY.saturating_sub(last_flush.elapsed());
            std::thread::sleep(next.max(Duration::from_millis(1)));
        }
    }
}

/// Sends the gathered records as one scope chunk and empties `chunk`.
fn flush(shared: &Shared, chunk: &mut Vec<Telemetry>) {
    if chunk.is_empty() {
        return;
    }
    let text = scope_chunk(chunk).to_string();
    chunk.clear();
    // No receiver (no page open) is not an error.
    let _ = shared.scope.send(text.into());
}

/// One scope chunk: per bucket of consecutive records, the minimum of each trace at the
/// bucket's first time and the maximum at its last, so a peak narrower than a pixel
/// still shows; the hysteresis loop gets one (u, y) pair per bucket; every flagged cycle
/// is a mark.
pub fn scope_chunk(recs: &[Telemetry]) -> Value {
    let b = recs.len().div_ceil(BUCKETS_PER_CHUNK).max(1);
    let n = recs.len().div_ceil(b);
    let mut t = Vec::with_capacity(2 * n);
    let mut tr: [Vec<f64>; 4] = Default::default();
    let (mut hu, mut hy) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for bucket in recs.chunks(b) {
        let first = &bucket[0];
        let last = &bucket[bucket.len() - 1];
        t.push(first.t);
        if bucket.len() > 1 {
            t.push(last.t);
        }
        for (i, get) in [
            (|x: &Telemetry| x.r) as fn(&Telemetry) -> f64,
            |x| x.y,
            |x| x.u,
            |x| x.e,
        ]
        .iter()
        .enumerate()
        {
            // The extremes in the order they happened: a falling stretch drawn max then
            // min stays a falling line, not a saw-tooth (and the trigger sees no false
            // rising edges in it).
            let (mut lo, mut hi) = ((f64::INFINITY, 0), (f64::NEG_INFINITY, 0));
            for (j, v) in bucket.iter().map(get).enumerate() {
                if v < lo.0 {
                    lo = (v, j);
                }
                if v > hi.0 {
                    hi = (v, j);
                }
            }
            let (lo, hi) = if lo.1 <= hi.1 {
                (lo.0, hi.0)
            } else {
                (hi.0, lo.0)
            };
            if bucket.len() > 1 {
                tr[i].push(lo);
                tr[i].push(hi);
            } else {
                tr[i].push(lo);
            }
        }
        hu.push(first.u);
        hy.push(first.y);
    }
    let mut marks = Vec::new();
    for r in recs {
        for (bit, kind) in [
            (TELEMETRY_MISSED_SAMPLE, "missed"),
            (TELEMETRY_OVERRUN, "overrun"),
            (TELEMETRY_LIMITED, "limited"),
            (TELEMETRY_RETUNED, "retuned"),
        ] {
            // Capped: a saturated run would otherwise mark every cycle.
            if r.flags & bit != 0 && marks.len() < 200 {
                marks.push(json!([r.t, kind]));
            }
        }
    }
    let [r, y, u, e] = tr;
    json!({
        "type": "scope",
        "k": recs.last().map_or(0, |x| x.header.seq),
        "t": t, "r": r, "y": y, "u": u, "e": e, "hu": hu, "hy": hy,
        "marks": marks,
    })
}

fn control_thread(shared: &Shared, rig: &str, node: &str, jobs: mpsc::Receiver<Job>) {
    let ep = match Endpoint::new(rig, node) {
        Ok(ep) => ep,
        Err(e) => {
            shared.status.lock().unwrap().error = Some(format!("{e}"));
            return;
        }
    };
    let mut client: Option<ControlClient> = None;
    let mut last_poll = Instant::now() - STATUS_EVERY;
    while !shared.quit.load(Ordering::Relaxed) {
        let wait = STATUS_EVERY.saturating_sub(last_poll.elapsed());
        match jobs.recv_timeout(wait) {
            Ok(job) => {
                let r = call(&ep, &mut client, job.command, job.run_id, &job.text);
                let _ = job.reply.send(r);
                continue;
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => return,
        }
        last_poll = Instant::now();
        let r = call(&ep, &mut client, CONTROL_STATUS, 0, "");
        let mut st = shared.status.lock().unwrap();
        match r {
            Ok(a) => {
                st.daemon_up = true;
                st.last_answer = Some(Instant::now());
                st.error = None;
                st.state = a.state;
                st.run_id = a.run_id;
                [st.cycles_done, st.cycles_total, st.missed, st.overruns] = a.counts;
                st.detail = serde_json::from_str(&a.text).unwrap_or(json!({"text": a.text}));
            }
            Err(e) => {
                st.daemon_up = false;
                st.error = Some(e);
            }
        }
    }
}

fn call(
    ep: &Endpoint,
    client: &mut Option<ControlClient>,
    command: u32,
    run_id: u64,
    text: &str,
) -> Result<Answer, String> {
    if client.is_none() {
        *client = Some(ControlClient::open(ep).map_err(|e| format!("{e}"))?);
    }
    let c = client.as_mut().expect("opened above");
    match c.call_run(ep, command, run_id, text, Duration::from_secs(2)) {
        Ok(a) => Ok(Answer {
            code: a.code,
            state: a.state,
            run_id: a.run_id,
            counts: [a.cycles_done, a.cycles_total, a.missed_samples, a.overruns],
            text: a.validated_text().unwrap_or("").to_owned(),
        }),
        Err(e) => {
            // A fresh port next time: a timed-out request's answer must not be taken for
            // the next request's.
            *client = None;
            Err(format!("{e}"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(k: u64, y: f64, flags: u32) -> Telemetry {
        let mut t = Telemetry::new(Header::new(k, 0, 0));
        t.t = k as f64 * 1e-4;
        t.y = y;
        t.u = 2.0 * y;
        t.flags = flags;
        t.wake_latency_ns = 1_000 + k;
        t
    }

    #[test]
    fn a_chunk_keeps_every_peak_and_mark() {
        // 10 000 cycles into 64 buckets: a one-cycle spike must survive as a bucket max.
        let recs: Vec<_> = (0..10_000)
            .map(|k| match k {
                4321 => rec(k, 99.0, TELEMETRY_OVERRUN),
                777 => rec(k, -50.0, TELEMETRY_MISSED_SAMPLE | TELEMETRY_RETUNED),
                _ => rec(k, (k as f64 * 0.01).sin(), 0),
            })
            .collect();
        let c = scope_chunk(&recs);
        let y: Vec<f64> = serde_json::from_value(c["y"].clone()).unwrap();
        let t: Vec<f64> = serde_json::from_value(c["t"].clone()).unwrap();
        assert_eq!(y.len(), t.len());
        assert!(y.len() <= 2 * BUCKETS_PER_CHUNK);
        assert!(t.windows(2).all(|w| w[0] <= w[1]), "time runs forward");
        assert!(y.contains(&99.0) && y.contains(&-50.0));
        let marks = c["marks"].as_array().unwrap();
        let kinds: Vec<&str> = marks.iter().map(|m| m[1].as_str().unwrap()).collect();
        assert_eq!(kinds, ["missed", "retuned", "overrun"]);
        assert_eq!(c["k"], 9_999);
    }

    #[test]
    fn timing_restarts_with_a_new_run() {
        let mut t = Timing::new();
        for k in 0..100 {
            t.add(&rec(k, 0.0, if k == 5 { TELEMETRY_LIMITED } else { 0 }));
        }
        assert_eq!(t.wake.count(), 100);
        assert_eq!(t.limited, 1);
        assert!(t.wake.quantiles()[3] >= 1_099);
        t.add(&rec(0, 0.0, 0));
        assert_eq!(t.wake.count(), 1);
        assert_eq!(t.limited, 0);
        let j = t.to_json();
        assert_eq!(j["wake"]["bins"].as_array().unwrap().len(), TIMING_BINS + 1);
    }
}
