//! The recording threads: one drains the telemetry subscriber and counts every record
//! lost, one writes the files, and both finish once the run's last record is in. The
//! split keeps disk stalls away from the queue: the drain thread does no file I/O and
//! can hold 2 M records (100 s at 20 kHz) for a disk that falls behind.
//!
//! They run beside the cycle thread in the daemon, at normal priority and off the
//! real-time core. The iceoryx2 subscriber queue between them is the preallocated,
//! lock-free buffer: the cycle publishes into it without waiting, and a stall here
//! shows up as lost sequence numbers, never as a late cycle.
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use hil_exchange::{Endpoint, TELEMETRY_QUEUE};
use serde::{Deserialize, Serialize};
use shm_schema::MAX_SIGNALS;

use crate::csv::CsvWriter;
use crate::npy::NpyWriter;
use crate::record::{Record, RECORD_BYTES};
use crate::RecorderError;

/// File names inside the run directory.
pub const NPY_FILE: &str = "telemetry.npy";
/// See [`NPY_FILE`].
pub const CSV_FILE: &str = "telemetry.csv";
/// The experiment's `[recording] signals`, when it names any: `seq` and one double
/// column per signal, row for row with telemetry.npy.
pub const SIGNALS_FILE: &str = "signals.npy";

/// How often the files are flushed (and the .npy header updated): what a crash can cost.
const FLUSH_EVERY: Duration = Duration::from_millis(250);
/// Idle sleep when the queue is empty: at 20 kHz about 20 records arrive meanwhile,
/// against a queue of [`TELEMETRY_QUEUE`].
const POLL_SLEEP: Duration = Duration::from_millis(1);
/// After the run ended, how long to wait for records still in flight.
const DRAIN_TIMEOUT: Duration = Duration::from_secs(2);
/// Lockstep pacing lets the cycle run at most this many records ahead of the recorder:
/// a quarter of the queue, so a smaller queue in a later release still leaves room.
const PACE_AHEAD: u64 = (TELEMETRY_QUEUE / 4) as u64;
/// A pacer that sees no progress for this long stops waiting (the recorder is gone).
const PACE_GIVE_UP: Duration = Duration::from_secs(2);
/// Lost ranges listed individually in the statistics.
const MAX_RANGES: usize = 64;

/// What to record.
#[derive(Clone, Debug)]
pub struct RecordingOptions {
    /// Rig whose telemetry to read.
    pub rig: String,
    /// Run directory (must exist).
    pub dir: PathBuf,
    /// Also write CSV.
    pub csv: bool,
    /// Print progress to stderr this often (long runs).
    pub progress_every: Option<Duration>,
    /// Keep the thread off this core (the real-time one), if another exists. The thread
    /// always runs SCHED_OTHER, whatever its creator runs at.
    pub avoid_cpu: Option<usize>,
    /// Name in progress lines.
    pub label: String,
    /// Called once, from the writer thread, when the files cannot be written any more;
    /// the daemon stops the run on it.
    pub on_failure: Option<FailureHook>,
    /// Names of the extra signals the cycle puts into each record's `signals`, in order
    /// (at most `MAX_SIGNALS`); none: no signals.npy.
    pub signals: Vec<String>,
}

/// See [`RecordingOptions::on_failure`].
#[derive(Clone)]
pub struct FailureHook(pub Arc<dyn Fn() + Send + Sync>);

impl std::fmt::Debug for FailureHook {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("FailureHook")
    }
}

/// The outcome of one recording, for the summary and the manifest.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct RecordingStats {
    /// Records the daemon published (one per cycle done).
    pub records_expected: u64,
    /// Records that reached the recorder.
    pub records_received: u64,
    /// Records in the files.
    pub records_written: u64,
    /// Records published but not in the files (`expected − written`): lost in transit
    /// (see `lost_ranges`) or, see `write_error`, not writable.
    pub records_lost: u64,
    /// Sequence numbers lost in transit (queue overflow), as inclusive ranges (the first
    /// few).
    pub lost_ranges: Vec<(u64, u64)>,
    /// Sequence numbers skipped by overruns: never published, so not lost.
    pub overrun_skips: u64,
    /// Most records drained from the queue in one pass: how far the recorder fell
    /// behind. The queue holds `queue`; a pass can exceed that because the cycle goes on
    /// publishing while it runs.
    pub max_backlog: u64,
    /// Most records held in memory waiting for the disk.
    pub max_buffered: u64,
    /// Subscriber queue capacity, records.
    pub queue: u64,
    /// Whether the cycle waited for the recorder (lockstep).
    pub paced: bool,
    /// Files written, relative to the run directory.
    pub files: Vec<String>,
    /// Bytes written.
    pub bytes: u64,
    /// CPU time of the recording threads (drain and writer), s.
    #[serde(with = "crate::finite_or_null")]
    pub cpu_s: f64,
    /// Wall time of the recording thread, s.
    #[serde(with = "crate::finite_or_null")]
    pub wall_s: f64,
    /// `cpu_s / wall_s`: the share of one core the recorder used.
    #[serde(with = "crate::finite_or_null")]
    pub cpu_share: f64,
    /// Why records are missing from the files although they arrived, if any are.
    pub write_error: Option<String>,
}

struct Shared {
    /// One past the highest sequence number received.
    next_seq: AtomicU64,
    /// Records the run published; `u64::MAX` while it runs.
    published: AtomicU64,
    /// Set once the thread is done (the pacer must not wait for it any more).
    gone: AtomicBool,
    /// Set when a pacer had to wait.
    paced: AtomicBool,
    /// Set when a pacer exists: the cycle can wait, so the recorder may too.
    lossless: AtomicBool,
}

/// A recording in progress.
pub struct Recording {
    shared: Arc<Shared>,
    handle: JoinHandle<Result<RecordingStats, RecorderError>>,
}

/// Lets a lockstep cycle wait until the recorder has room, so a run that goes as fast as
/// the CPU allows is still recorded whole. Never used in realtime mode.
#[derive(Clone)]
pub struct Pacer {
    shared: Arc<Shared>,
}

impl Pacer {
    /// Waits (yielding the CPU) until record `seq` fits into the subscriber's queue.
    /// Gives up if the recorder makes no progress for 2 s, so a dead recorder cannot
    /// hang the loop.
    #[inline]
    pub fn wait_for_room(&self, seq: u64) {
        let s = &self.shared;
        if seq < s.next_seq.load(Ordering::Acquire) + PACE_AHEAD {
            return;
        }
        s.paced.store(true, Ordering::Relaxed);
        let mut since = Instant::now();
        let mut seen = s.next_seq.load(Ordering::Acquire);
        while seq >= s.next_seq.load(Ordering::Acquire) + PACE_AHEAD {
            if s.gone.load(Ordering::Acquire) {
                return;
            }
            let now = s.next_seq.load(Ordering::Acquire);
            if now != seen {
                seen = now;
                since = Instant::now();
            } else if since.elapsed() > PACE_GIVE_UP {
                return;
            }
            std::thread::yield_now();
        }
    }
}

impl Recording {
    /// Opens the files and the subscriber in a new thread; returns once the subscriber
    /// exists, so no record of a run started afterwards is missed.
    pub fn start(opts: RecordingOptions) -> Result<Self, RecorderError> {
        let shared = Arc::new(Shared {
            next_seq: AtomicU64::new(0),
            published: AtomicU64::new(u64::MAX),
            gone: AtomicBool::new(false),
            paced: AtomicBool::new(false),
            lossless: AtomicBool::new(false),
        });
        let (ready_tx, ready_rx) = mpsc::channel();
        let sh = shared.clone();
        let handle = std::thread::Builder::new()
            .name("hil-recorder".into())
            .spawn(move || {
                let r = record(opts, &sh, ready_tx);
                sh.gone.store(true, Ordering::Release);
                r
            })
            .map_err(|e| RecorderError::Thread(e.to_string()))?;
        match ready_rx.recv() {
            Ok(()) => Ok(Self { shared, handle }),
            Err(_) => Err(match handle.join() {
                Ok(Err(e)) => e,
                _ => RecorderError::Thread("the recorder thread died while starting".into()),
            }),
        }
    }

    /// A pacer for a lockstep cycle.
    pub fn pacer(&self) -> Pacer {
        self.shared.lossless.store(true, Ordering::Release);
        Pacer {
            shared: self.shared.clone(),
        }
    }

    /// The run is over and published `published` records: drains the rest, closes the
    /// files and returns the statistics.
    pub fn finish(self, published: u64) -> Result<RecordingStats, RecorderError> {
        self.shared.published.store(published, Ordering::Release);
        match self.handle.join() {
            Ok(r) => r,
            Err(_) => Err(RecorderError::Thread("the recorder thread panicked".into())),
        }
    }
}

fn thread_cpu_s() -> f64 {
    // SAFETY: getrusage fills the struct it is given.
    unsafe {
        let mut ru: libc::rusage = core::mem::zeroed();
        if libc::getrusage(libc::RUSAGE_THREAD, &mut ru) != 0 {
            return f64::NAN;
        }
        let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
        tv(ru.ru_utime) + tv(ru.ru_stime)
    }
}

/// A record with the experiment's extra signals of the same cycle.
type Row = (Record, [f64; MAX_SIGNALS]);

struct Files {
    npy: NpyWriter,
    csv: Option<CsvWriter>,
    /// `signals.npy` and how many signals it has.
    signals: Option<(NpyWriter, usize)>,
}

impl Files {
    fn push(&mut self, (r, extra): &Row) -> std::io::Result<()> {
        self.npy.push(r)?;
        if let Some(c) = &mut self.csv {
            c.push(r)?;
        }
        if let Some((w, n)) = &mut self.signals {
            let mut row = [0u8; 8 * (1 + MAX_SIGNALS)];
            row[..8].copy_from_slice(&r.seq.to_le_bytes());
            for (i, v) in extra[..*n].iter().enumerate() {
                row[8 + 8 * i..16 + 8 * i].copy_from_slice(&v.to_le_bytes());
            }
            w.push_row(&row[..8 * (1 + *n)])?;
        }
        Ok(())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.npy.flush()?;
        if let Some(c) = &mut self.csv {
            c.flush()?;
        }
        if let Some((w, _)) = &mut self.signals {
            w.flush()?;
        }
        Ok(())
    }
    fn finish(self) -> std::io::Result<()> {
        self.npy.finish()?;
        if let Some(c) = self.csv {
            c.finish()?;
        }
        if let Some((w, _)) = self.signals {
            w.finish()?;
        }
        Ok(())
    }

    /// After a failed write: what is buffered is dropped, a torn last row is cut from
    /// each file, and both are cut to the rows they both hold whole, with the .npy header
    /// saying so. Returns that count: the records that are on disk, readable.
    fn salvage(self) -> std::io::Result<u64> {
        let npy = self.npy.abandon()?;
        let signals = self.signals.map(|(w, _)| w.abandon()).transpose()?;
        let whole = npy.rows.min(signals.as_ref().map_or(u64::MAX, |s| s.rows));
        let rows = match self.csv {
            Some(c) => crate::csv::cut(&c.abandon(), whole)?,
            None => whole,
        };
        npy.cut(rows)?;
        if let Some(s) = signals {
            s.cut(rows)?;
        }
        Ok(rows)
    }
}

fn file_bytes(dir: &Path, files: &[String]) -> u64 {
    files
        .iter()
        .filter_map(|f| std::fs::metadata(dir.join(f)).ok())
        .map(|m| m.len())
        .sum()
}

/// What the writer thread reports at the end.
struct WriterOut {
    written: u64,
    error: Option<String>,
    cpu_s: f64,
}

/// The file side: takes chunks from the drain thread, writes and flushes them. Disk
/// stalls (page-cache writeback, dirty throttling) block only this thread, so the drain
/// thread keeps emptying the iceoryx2 queue meanwhile.
fn writer(
    files: Files,
    rx: mpsc::Receiver<Vec<Row>>,
    pool: mpsc::Sender<Vec<Row>>,
    consumed: &AtomicU64,
    dir: &Path,
    on_failure: Option<&FailureHook>,
) -> WriterOut {
    // SAFETY: plain syscalls on the calling thread.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, 0);
    }
    let cpu0 = thread_cpu_s();
    let mut files = Some(files);
    let mut out = WriterOut {
        written: 0,
        error: None,
        cpu_s: 0.0,
    };
    let mut last_flush = Instant::now();
    // Stops the run, then leaves on disk only whole rows, and counts those.
    let fail = |files: &mut Option<Files>, out: &mut WriterOut, what: &str, e: std::io::Error| {
        if let Some(hook) = on_failure {
            (hook.0)();
        }
        let mut msg = format!("{what} under {}: {e}", dir.display());
        out.written = match files.take().map(Files::salvage) {
            Some(Ok(rows)) => rows,
            Some(Err(e2)) => {
                msg.push_str(&format!(
                    "; cutting the files to whole rows also failed: {e2}"
                ));
                0
            }
            None => out.written,
        };
        out.error = Some(msg);
    };
    loop {
        match rx.recv_timeout(FLUSH_EVERY) {
            Ok(mut chunk) => {
                if let Some(f) = &mut files {
                    for r in &chunk {
                        if let Err(e) = f.push(r) {
                            fail(&mut files, &mut out, "writing", e);
                            break;
                        }
                        out.written += 1;
                    }
                }
                consumed.fetch_add(chunk.len() as u64, Ordering::Release);
                chunk.clear();
                let _ = pool.send(chunk);
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
        if last_flush.elapsed() >= FLUSH_EVERY {
            last_flush = Instant::now();
            if let Some(f) = &mut files {
                if let Err(e) = f.flush() {
                    fail(&mut files, &mut out, "writing", e);
                }
            }
        }
    }
    if let Some(mut f) = files.take() {
        // Flush first, so a failure here still leaves the files usable to salvage.
        match f.flush() {
            Ok(()) => {
                if let Err(e) = f.finish() {
                    fail(&mut None, &mut out, "closing files", e);
                }
            }
            Err(e) => fail(&mut Some(f), &mut out, "writing", e),
        }
    }
    out.cpu_s = thread_cpu_s() - cpu0;
    out
}

/// Nice value of the drain thread (the writer thread starts at 0).
const DRAIN_NICE: libc::c_int = -10;
/// Records per chunk handed from the drain thread to the writer.
const CHUNK: usize = 4096;
/// Records the drain thread may hold for a stalled disk: 100 s at 20 kHz, 144 MB.
const MAX_BUFFERED: u64 = 2_000_000;
/// A partial chunk goes to the writer after this long, so files keep up with the run.
const HAND_OVER_EVERY: Duration = Duration::from_millis(100);

fn record(
    opts: RecordingOptions,
    sh: &Shared,
    ready: mpsc::Sender<()>,
) -> Result<RecordingStats, RecorderError> {
    // A thread inherits its creator's policy and affinity, and the recorder is started
    // from the SCHED_FIFO cycle thread pinned to the real-time core: undo both.
    hil_rt::leave_rt_core(opts.avoid_cpu);
    // The drain thread's work is tiny (a copy per record) but must not wait behind
    // compilers and the like for a time slice: a higher weight among normal threads.
    // Linux's nice is per thread; without CAP_SYS_NICE this fails and nice stays 0.
    // SAFETY: plain syscalls on the calling thread.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, DRAIN_NICE);
    }
    let began = Instant::now();
    let cpu0 = thread_cpu_s();
    let ep = Endpoint::new(&opts.rig, &format!("hil-recorder-{}", std::process::id()))?;
    let mut sub = hil_exchange::TelemetrySubscriber::open(&ep)?;
    let mut st = RecordingStats {
        queue: TELEMETRY_QUEUE as u64,
        ..Default::default()
    };
    st.files.push(NPY_FILE.into());
    let npy = NpyWriter::create(&opts.dir.join(NPY_FILE))?;
    let csv = if opts.csv {
        st.files.push(CSV_FILE.into());
        Some(CsvWriter::create(&opts.dir.join(CSV_FILE))?)
    } else {
        None
    };
    let signals = if opts.signals.is_empty() {
        None
    } else {
        st.files.push(SIGNALS_FILE.into());
        let n = opts.signals.len().min(MAX_SIGNALS);
        let w = NpyWriter::create_with(
            &opts.dir.join(SIGNALS_FILE),
            crate::npy::signals_descr(&opts.signals[..n]),
            8 * (1 + n),
        )?;
        Some((w, n))
    };
    let files = Files { npy, csv, signals };
    let (tx, rx) = mpsc::channel::<Vec<Row>>();
    let (pool_tx, pool_rx) = mpsc::channel::<Vec<Row>>();
    // Records the writer has taken off the channel (written, or dropped after an error).
    let consumed = Arc::new(AtomicU64::new(0));
    let w2 = consumed.clone();
    let dir = opts.dir.clone();
    let hook = opts.on_failure.clone();
    let writer = std::thread::Builder::new()
        .name("hil-rec-writer".into())
        .spawn(move || writer(files, rx, pool_tx, &w2, &dir, hook.as_ref()))
        .map_err(|e| RecorderError::Thread(e.to_string()))?;
    let _ = ready.send(());

    let mut buf: Vec<Row> = Vec::with_capacity(CHUNK);
    let mut handed = 0u64;
    let mut dropped_full = 0u64;
    let mut next_seq = 0u64;
    let mut last_overruns = 0u64;
    let mut gap_lost = 0u64;
    let mut last_hand_over = Instant::now();
    let mut last_progress = Instant::now();
    let mut last_data = Instant::now();
    let mut ended_at: Option<Instant> = None;
    let hand_over = |buf: &mut Vec<Row>, handed: &mut u64| {
        if buf.is_empty() {
            return;
        }
        let next = pool_rx
            .try_recv()
            .unwrap_or_else(|_| Vec::with_capacity(CHUNK));
        *handed += buf.len() as u64;
        let _ = tx.send(std::mem::replace(buf, next));
    };
    loop {
        let mut batch = 0u64;
        while let Some(t) = sub.try_recv()? {
            batch += 1;
            st.records_received += 1;
            let seq = t.header.seq;
            if seq >= next_seq {
                let gap = seq - next_seq;
                let skipped = t.overruns.saturating_sub(last_overruns).min(gap);
                st.overrun_skips += skipped;
                let lost = gap - skipped;
                if lost > 0 {
                    gap_lost += lost;
                    if st.lost_ranges.len() < MAX_RANGES {
                        st.lost_ranges.push((seq - lost, seq - 1));
                    }
                }
                next_seq = seq + 1;
            }
            last_overruns = t.overruns;
            let mut buffered = handed + buf.len() as u64 - consumed.load(Ordering::Acquire);
            st.max_buffered = st.max_buffered.max(buffered);
            // Lockstep: the cycle waits for us, so we may wait for the disk.
            while buffered >= MAX_BUFFERED
                && sh.lossless.load(Ordering::Acquire)
                && !writer.is_finished()
            {
                hand_over(&mut buf, &mut handed);
                std::thread::sleep(POLL_SLEEP);
                buffered = handed + buf.len() as u64 - consumed.load(Ordering::Acquire);
            }
            if buffered >= MAX_BUFFERED {
                dropped_full += 1;
            } else {
                buf.push((Record::from(&t), t.signals));
                if buf.len() == CHUNK {
                    hand_over(&mut buf, &mut handed);
                    last_hand_over = Instant::now();
                }
            }
            if batch.is_multiple_of(1024) {
                sh.next_seq.store(next_seq, Ordering::Release);
            }
        }
        sh.next_seq.store(next_seq, Ordering::Release);
        st.max_backlog = st.max_backlog.max(batch);
        let now = Instant::now();
        if batch > 0 {
            last_data = now;
        }
        if now - last_hand_over >= HAND_OVER_EVERY {
            last_hand_over = now;
            hand_over(&mut buf, &mut handed);
        }
        if let Some(every) = opts.progress_every {
            if now - last_progress >= every {
                last_progress = now;
                eprintln!(
                    "hil-recorder: {}: {} records ({:.0} MB), {} lost",
                    opts.label,
                    st.records_received,
                    st.records_received as f64 * RECORD_BYTES as f64 / 1e6,
                    gap_lost + dropped_full
                );
            }
        }
        let published = sh.published.load(Ordering::Acquire);
        if published != u64::MAX {
            let end = *ended_at.get_or_insert(now);
            if st.records_received + gap_lost >= published
                || (batch == 0 && now - last_data.max(end) >= DRAIN_TIMEOUT)
            {
                st.records_expected = published;
                break;
            }
        }
        if batch == 0 {
            std::thread::sleep(POLL_SLEEP);
        }
    }
    hand_over(&mut buf, &mut handed);
    drop(tx);
    let w = writer
        .join()
        .map_err(|_| RecorderError::Thread("the writer thread panicked".into()))?;
    st.records_written = w.written;
    st.write_error = w.error;
    if dropped_full > 0 {
        let msg =
            format!("{dropped_full} records dropped: the disk fell {MAX_BUFFERED} records behind");
        st.write_error = Some(match st.write_error.take() {
            Some(e) => format!("{e}; {msg}"),
            None => msg,
        });
    }
    let transport_lost = st.records_expected.saturating_sub(st.records_received);
    let trailing = transport_lost.saturating_sub(gap_lost);
    if trailing > 0 && st.lost_ranges.len() < MAX_RANGES {
        st.lost_ranges.push((next_seq, next_seq + trailing - 1));
    }
    st.records_lost = st.records_expected.saturating_sub(st.records_written);
    st.paced = sh.paced.load(Ordering::Relaxed);
    st.bytes = file_bytes(&opts.dir, &st.files);
    st.wall_s = began.elapsed().as_secs_f64();
    st.cpu_s = thread_cpu_s() - cpu0 + w.cpu_s;
    st.cpu_share = if st.wall_s > 0.0 {
        st.cpu_s / st.wall_s
    } else {
        0.0
    };
    Ok(st)
}

#[cfg(test)]
mod tests {
    use super::*;
    use hil_exchange::TelemetryPublisher;
    use shm_schema::{Header, Telemetry};

    #[test]
    fn lost_records_and_overrun_skips_are_told_apart() {
        let rig = format!("rec-unit-{}", std::process::id());
        let dir = std::env::temp_dir().join(&rig);
        std::fs::create_dir_all(&dir).unwrap();
        let rec = Recording::start(RecordingOptions {
            rig: rig.clone(),
            dir: dir.clone(),
            csv: true,
            progress_every: None,
            avoid_cpu: None,
            label: "unit".into(),
            on_failure: None,
            signals: Vec::new(),
        })
        .unwrap();
        let ep = Endpoint::new(&rig, "unit-publisher").unwrap();
        let mut publisher = TelemetryPublisher::open(&ep).unwrap();
        let mut overruns = 0;
        let mut executed = 0;
        for seq in 0..1000u64 {
            if (500..505).contains(&seq) {
                overruns += 1; // skipped by an overrun: never ran, never published
                continue;
            }
            executed += 1;
            if (100..110).contains(&seq) {
                continue; // ran, but its record is lost on the way
            }
            let mut t = Telemetry::new(Header::new(seq, 0, 0));
            t.overruns = overruns;
            t.y = seq as f64;
            publisher.publish(&t);
        }
        publisher.flush();
        let st = rec.finish(executed).unwrap();
        assert_eq!(st.records_expected, 995);
        assert_eq!(st.records_received, 985);
        assert_eq!(st.records_written, 985);
        assert_eq!(st.records_lost, 10);
        assert_eq!(st.lost_ranges, vec![(100, 109)]);
        assert_eq!(st.overrun_skips, 5);
        assert!(st.write_error.is_none());
        let back = crate::read_npy(&dir.join(NPY_FILE)).unwrap();
        assert_eq!(back.len(), 985);
        assert_eq!(back[100].seq, 110);
        let csv = std::fs::read_to_string(dir.join(CSV_FILE)).unwrap();
        assert_eq!(csv.lines().count(), 986);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
