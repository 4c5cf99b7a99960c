//! The I/O process's side of a cycle: [`IoHandler`] answers frames; [`serve`] polls for them,
//! paced to the deadlines the frames announce, and sleeps when the daemon is idle.
use core::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use shm_schema::{
    Downlink, Header, Uplink, DOWNLINK_ACTUATE, DOWNLINK_BEGIN, DOWNLINK_SAFE, DOWNLINK_SAMPLE,
    STATUS_FRAME_REFUSED, UPLINK_STATUS,
};

use crate::{ExchangeError, IoLink};

/// What an I/O process does with the daemon's frames. The plant simulator and the DAQ
/// driver implement it; [`serve`] runs it over iceoryx2 and [`crate::Loopback`] runs it
/// in the daemon's own thread, so both paths execute the same code.
pub trait IoHandler {
    /// Handles one validated frame; returns the answer, if the frame's kind has one.
    fn handle(&mut self, frame: &Downlink, now_ns: u64) -> Option<Uplink>;

    /// Called when a frame was refused (bad header, NaN output, ...). The default counts
    /// nothing and answers a status with [`STATUS_FRAME_REFUSED`].
    fn refused(&mut self, frame: &Downlink, now_ns: u64) -> Option<Uplink> {
        let mut up = Uplink::new(UPLINK_STATUS, Header::new(frame.header.seq, now_ns, now_ns));
        up.status = STATUS_FRAME_REFUSED;
        Some(up)
    }

    /// Called whenever no frame was waiting (watchdogs live here).
    fn idle(&mut self, _now_ns: u64) -> Option<Uplink> {
        None
    }
}

/// How [`serve`] waits for frames.
#[derive(Clone, Copy, Debug)]
pub struct PollPolicy {
    /// Keep spinning this long after the last frame of a run (BEGIN, SAMPLE, ACTUATE):
    /// a lockstep daemon sends its next frame within microseconds, and a wake-up from
    /// sleep costs tens of them. Idle heartbeats (SAFE) do not count, so an idle peer
    /// sleeps between them.
    pub spin_for: Duration,
    /// Sleep between polls once the link has been quiet for `spin_for`.
    pub idle_sleep: Duration,
    /// After an actuation that carries a deadline (realtime mode), sleep until this long
    /// before the next deadline, then spin for the request. A peer that spins through
    /// every period holds its core at 100 %: under SCHED_FIFO the kernel throttles it
    /// (~50 ms per second) and everything else on that core starves. `None` always
    /// spins; see [`paced_guard`] for how the guard fits the period.
    pub wake_guard: Option<Duration>,
    /// The SCHED_FIFO priority this process runs at, if any. A lockstep run (frames
    /// without deadlines) spins flat out, which under SCHED_FIFO the kernel throttles and
    /// which starves the rest of the core, so [`serve`] drops to normal priority for it,
    /// as the daemon does, and returns to this priority when the run ends.
    pub fifo_priority: Option<i32>,
}

impl Default for PollPolicy {
    fn default() -> Self {
        Self {
            spin_for: Duration::from_millis(2),
            idle_sleep: Duration::from_millis(1),
            // Covers the timer's tail on a loaded VM (p99.9 ~70 µs measured here); peers
            // calibrate their own at start-up (see `PeerRealtime`).
            wake_guard: Some(Duration::from_micros(80)),
            fifo_priority: None,
        }
    }
}

/// Shortest wake guard worth sleeping for: a timer that wakes 15 µs late at best leaves
/// nothing of a shorter one.
const MIN_PACED_GUARD_NS: u64 = 20_000;

/// The guard [`serve`] sleeps with at `period_ns`, or `None` to spin through the period.
/// At most three quarters of the period, so the process never spins through whole periods (which the
/// kernel throttles under SCHED_FIFO); a reply that comes late because the timer did is
/// a counted missed sample, not a stalled core. Periods too short for any useful sleep
/// are spun through.
pub fn paced_guard(guard_ns: Option<u64>, period_ns: u64) -> Option<u64> {
    let guard = guard_ns?;
    let most = period_ns * 3 / 4;
    (period_ns / 2 >= MIN_PACED_GUARD_NS).then(|| guard.clamp(MIN_PACED_GUARD_NS, most))
}

/// Counters of one [`serve`] run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ServeStats {
    /// Frames handled.
    pub frames: u64,
    /// Frames refused.
    pub refused: u64,
    /// Answers that could not be sent.
    pub send_failures: u64,
    /// Sleeps until just before the next deadline (see [`PollPolicy::wake_guard`]).
    pub paced_sleeps: u64,
    /// Sleeps of a quiet link (see [`PollPolicy::idle_sleep`]).
    pub idle_sleeps: u64,
}

/// Runs `handler` on every frame arriving on `link` until `stop` is set. Polls: spins
/// while frames come, sleeps briefly when the link is quiet.
pub fn serve(
    link: &IoLink,
    handler: &mut impl IoHandler,
    stop: &AtomicBool,
    policy: PollPolicy,
    clock: impl Fn() -> u64,
) -> Result<ServeStats, ExchangeError> {
    serve_announcing(link, handler, stop, policy, clock, None)
}

/// As [`serve`], announcing the I/O process's configuration on every BEGIN before it is
/// answered, so the daemon has it for the run's manifest.
pub fn serve_announcing(
    link: &IoLink,
    handler: &mut impl IoHandler,
    stop: &AtomicBool,
    policy: PollPolicy,
    clock: impl Fn() -> u64,
    mut announce: Option<&mut crate::IoConfigPublisher>,
) -> Result<ServeStats, ExchangeError> {
    let mut stats = ServeStats::default();
    let spin_ns = policy.spin_for.as_nanos() as u64;
    let guard_ns = policy.wake_guard.map(|g| g.as_nanos() as u64);
    let mut period_ns = 0u64;
    // Start idle: nothing is running until the daemon says BEGIN.
    let mut last_frame = clock().saturating_sub(spin_ns + 1);
    let mut normal_for_lockstep = false;
    while !stop.load(Ordering::Relaxed) {
        let now = clock();
        match link.try_recv()? {
            Some(frame) => {
                if frame.kind != DOWNLINK_SAFE {
                    last_frame = now;
                }
                stats.frames += 1;
                if frame.kind == DOWNLINK_BEGIN {
                    if let Some(a) = announce.as_deref_mut() {
                        a.announce();
                    }
                }
                let answer = match frame.validate() {
                    Ok(()) => handler.handle(&frame, now),
                    Err(_) => {
                        stats.refused += 1;
                        handler.refused(&frame, now)
                    }
                };
                if let Some(mut up) = answer {
                    up.header.t_sent_ns = clock();
                    if link.send(&up).is_err() {
                        stats.send_failures += 1;
                    }
                }
                if let Some(prio) = policy.fifo_priority {
                    let lockstep_frame =
                        frame.kind == DOWNLINK_SAMPLE && frame.header.t_ref_ns == 0;
                    let leave = lockstep_frame && !normal_for_lockstep;
                    let back = normal_for_lockstep
                        && (frame.kind == DOWNLINK_SAFE
                            || (frame.kind == DOWNLINK_SAMPLE && frame.header.t_ref_ns != 0));
                    if leave || back {
                        let to = if leave { None } else { Some(prio) };
                        if hil_rt::set_current_thread_fifo(to).is_ok() {
                            normal_for_lockstep = leave;
                        }
                    }
                }
                match frame.kind {
                    DOWNLINK_BEGIN => period_ns = frame.period_ns,
                    DOWNLINK_ACTUATE if frame.header.t_ref_ns != 0 && period_ns != 0 => {
                        if let Some(guard) = paced_guard(guard_ns, period_ns) {
                            let wake = (frame.header.t_ref_ns + period_ns).saturating_sub(guard);
                            if wake > clock() {
                                hil_rt::sleep_until(wake);
                                stats.paced_sleeps += 1;
                            }
                        }
                    }
                    _ => {}
                }
            }
            None => {
                if let Some(up) = handler.idle(now) {
                    if link.send(&up).is_err() {
                        stats.send_failures += 1;
                    }
                }
                if now.saturating_sub(last_frame) > spin_ns {
                    std::thread::sleep(policy.idle_sleep);
                    stats.idle_sleeps += 1;
                } else {
                    core::hint::spin_loop();
                }
            }
        }
    }
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::paced_guard;

    #[test]
    fn the_guard_fits_the_period() {
        // 1 kHz: the measured guard as it is.
        assert_eq!(paced_guard(Some(80_000), 1_000_000), Some(80_000));
        // 10 kHz: never more than three quarters of the period.
        assert_eq!(paced_guard(Some(138_000), 100_000), Some(75_000));
        // A guard below the floor is raised to it.
        assert_eq!(paced_guard(Some(5_000), 100_000), Some(20_000));
        // 50 kHz: too short to sleep in; spin.
        assert_eq!(paced_guard(Some(30_000), 20_000), None);
        assert_eq!(paced_guard(None, 1_000_000), None);
    }
}
