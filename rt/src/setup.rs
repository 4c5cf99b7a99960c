//! One-time real-time setup of the calling thread: memory locking, stack/heap prefaulting,
//! SCHED_FIFO and CPU pinning, plus a side-effect-free privilege probe.
//!
//! Nothing here runs inside the cycle, so reading `/proc` and allocating are fine.

use std::fmt;

use nix::errno::Errno;
use nix::sched::{sched_getaffinity, sched_setaffinity, CpuSet};
use nix::sys::mman::{mlockall, MlockAllFlags};
use nix::sys::resource::{getrlimit, Resource};
use nix::unistd::Pid;
use serde::{Deserialize, Serialize};

/// Linux capability numbers (include/uapi/linux/capability.h).
const CAP_IPC_LOCK: u32 = 14;
const CAP_SYS_NICE: u32 = 23;

/// Stack kept free below the prefaulted region so prefaulting itself cannot overflow.
const STACK_MARGIN: usize = 64 * 1024;

/// What the calling thread should become before its first cycle.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RtRequest {
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`: no page faults from swapping or lazy mapping.
    pub lock_memory: bool,
    /// Bytes of stack to touch now so the cycle never faults in a fresh stack page.
    pub prefault_stack_bytes: usize,
    /// Bytes of heap to fault in and keep (glibc: also disables mmap'd chunks and trimming,
    /// process-wide, so freed memory stays mapped and locked).
    pub prefault_heap_bytes: usize,
    /// SCHED_FIFO priority 1..=99; `None` leaves the scheduling policy alone.
    pub priority: Option<i32>,
    /// Core to pin the thread to; `None` leaves the affinity alone.
    pub cpu: Option<usize>,
}

impl Default for RtRequest {
    /// Nothing privileged: no locking, no priority, no pinning; 256 KiB stack prefault.
    fn default() -> Self {
        Self {
            lock_memory: false,
            prefault_stack_bytes: 256 * 1024,
            prefault_heap_bytes: 0,
            priority: None,
            cpu: None,
        }
    }
}

/// What [`apply_current_thread`] did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RtApplied {
    /// Memory is locked (current and future mappings).
    pub memory_locked: bool,
    /// Stack bytes touched.
    pub stack_prefaulted_bytes: usize,
    /// Heap bytes faulted in.
    pub heap_prefaulted_bytes: usize,
    /// SCHED_FIFO priority now in force.
    pub priority: Option<i32>,
    /// Core the thread is pinned to.
    pub cpu: Option<usize>,
    /// Kernel RT throttling budget, if readable.
    pub throttle: Option<RtThrottle>,
}

/// `kernel.sched_rt_runtime_us` / `sched_rt_period_us`: RT threads together may use only
/// `runtime` of every `period` on a CPU; a SCHED_FIFO thread spinning 100% is stalled for the
/// rest (default 50 ms per second).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RtThrottle {
    /// Runtime budget per period in µs; -1 means unlimited.
    pub runtime_us: i64,
    /// Period in µs.
    pub period_us: i64,
}

impl RtThrottle {
    /// No throttling at all (`sched_rt_runtime_us = -1`).
    pub fn is_unlimited(&self) -> bool {
        self.runtime_us < 0
    }

    /// Fraction of each period RT threads may run (1.0 if unlimited).
    pub fn budget_fraction(&self) -> f64 {
        if self.is_unlimited() || self.period_us <= 0 {
            1.0
        } else {
            self.runtime_us as f64 / self.period_us as f64
        }
    }

    /// Time per period a 100%-spinning RT thread is stalled, in µs.
    pub fn stall_us_per_period(&self) -> i64 {
        if self.is_unlimited() {
            0
        } else {
            (self.period_us - self.runtime_us).max(0)
        }
    }
}

/// Reads the kernel's RT throttling settings; `None` if `/proc` is not readable.
pub fn rt_throttle() -> Option<RtThrottle> {
    let read = |name: &str| -> Option<i64> {
        std::fs::read_to_string(format!("/proc/sys/kernel/{name}"))
            .ok()?
            .trim()
            .parse()
            .ok()
    };
    Some(RtThrottle {
        runtime_us: read("sched_rt_runtime_us")?,
        period_us: read("sched_rt_period_us")?,
    })
}

const THROTTLE_RUNTIME: &str = "/proc/sys/kernel/sched_rt_runtime_us";

/// RT throttling off while alive (`kernel.sched_rt_runtime_us = -1`); the previous value
/// is written back on drop. For measurements that spin through whole periods, and for
/// lab PCs whose real-time core is isolated; never leave it off on a shared machine.
pub struct ThrottleOff {
    previous: Option<String>,
}

impl ThrottleOff {
    /// Writes -1 unless throttling is off already. Needs root.
    pub fn engage() -> std::io::Result<Self> {
        let now = std::fs::read_to_string(THROTTLE_RUNTIME).map_err(|e| {
            std::io::Error::new(e.kind(), format!("reading {THROTTLE_RUNTIME}: {e}"))
        })?;
        if now.trim() == "-1" {
            return Ok(Self { previous: None });
        }
        std::fs::write(THROTTLE_RUNTIME, "-1").map_err(|e| {
            std::io::Error::new(
                e.kind(),
                format!("writing -1 to {THROTTLE_RUNTIME} (needs root): {e}"),
            )
        })?;
        Ok(Self {
            previous: Some(now.trim().to_owned()),
        })
    }
}

impl Drop for ThrottleOff {
    fn drop(&mut self) {
        if let Some(p) = &self.previous {
            if let Err(e) = std::fs::write(THROTTLE_RUNTIME, p) {
                eprintln!("could not restore {THROTTLE_RUNTIME} = {p}: {e}");
            }
        }
    }
}

/// An `RLIMIT_*` soft limit: `None` is unlimited.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Limit(pub Option<u64>);

impl fmt::Display for Limit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            None => f.write_str("unlimited"),
            Some(v) => write!(f, "{v}"),
        }
    }
}

fn soft_limit(resource: Resource) -> Limit {
    match getrlimit(resource) {
        Ok((soft, _)) if soft == libc::RLIM_INFINITY => Limit(None),
        Ok((soft, _)) => Limit(Some(soft)),
        // getrlimit cannot fail for a valid resource; treat the impossible as "nothing".
        Err(_) => Limit(Some(0)),
    }
}

/// Effective capability mask of the calling thread (`None` if unreadable).
fn cap_effective() -> Option<u64> {
    // Capabilities are per thread; /proc/self is the thread-group leader.
    let status = std::fs::read_to_string("/proc/thread-self/status")
        .or_else(|_| std::fs::read_to_string("/proc/self/status"))
        .ok()?;
    let hex = status.lines().find_map(|l| l.strip_prefix("CapEff:"))?;
    u64::from_str_radix(hex.trim(), 16).ok()
}

fn has_cap(cap: u32) -> bool {
    cap_effective().is_some_and(|mask| mask & (1u64 << cap) != 0)
}

/// CPUs configured in the machine (online or not).
pub fn present_cpus() -> usize {
    // SAFETY: sysconf has no memory-safety preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_CONF) };
    if n < 1 {
        1
    } else {
        n as usize
    }
}

/// CPUs this process may run on (its affinity mask, e.g. narrowed by a cgroup/cpuset).
pub fn allowed_cpus() -> Vec<usize> {
    match sched_getaffinity(Pid::from_raw(0)) {
        Ok(set) => (0..CpuSet::count())
            .filter(|&i| set.is_set(i).unwrap_or(false))
            .collect(),
        Err(_) => Vec::new(),
    }
}

/// Displays a CPU list as `{0,1}`.
pub struct CpuList<'a>(pub &'a [usize]);

impl fmt::Display for CpuList<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("{")?;
        for (i, c) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(",")?;
            }
            write!(f, "{c}")?;
        }
        f.write_str("}")
    }
}

/// Something [`RtRequest`] asks for that this process cannot currently get.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error, Serialize, Deserialize)]
pub enum MissingPrivilege {
    /// Priority outside SCHED_FIFO's range.
    #[error("SCHED_FIFO priority {requested} is outside {min}..={max}")]
    PriorityOutOfRange {
        /// Requested priority.
        requested: i32,
        /// Lowest SCHED_FIFO priority.
        min: i32,
        /// Highest SCHED_FIFO priority.
        max: i32,
    },
    /// Neither CAP_SYS_NICE nor a high enough RLIMIT_RTPRIO.
    #[error(
        "SCHED_FIFO priority {requested} needs CAP_SYS_NICE or RLIMIT_RTPRIO >= {requested} \
         (now {rlimit_rtprio}); run as root, give the unit LimitRTPRIO={requested}, or pass --no-rt"
    )]
    RtPriority {
        /// Requested priority.
        requested: i32,
        /// Current soft RLIMIT_RTPRIO.
        rlimit_rtprio: Limit,
    },
    /// The kernel grants RT threads no runtime at all.
    #[error(
        "kernel.sched_rt_runtime_us is 0: SCHED_FIFO threads would never run; \
         set it to e.g. 950000 (sysctl) or pass --no-rt"
    )]
    NoRtRuntime,
    /// Neither CAP_IPC_LOCK nor an unlimited RLIMIT_MEMLOCK.
    #[error(
        "mlockall(MCL_CURRENT|MCL_FUTURE) needs CAP_IPC_LOCK or RLIMIT_MEMLOCK unlimited \
         (now {rlimit_memlock} bytes); run as root, give the unit LimitMEMLOCK=infinity, or pass --no-rt"
    )]
    MemoryLock {
        /// Current soft RLIMIT_MEMLOCK in bytes.
        rlimit_memlock: Limit,
    },
    /// The core does not exist.
    #[error("core {cpu} does not exist (this machine has {present} cores)")]
    CpuNotPresent {
        /// Requested core.
        cpu: usize,
        /// Cores configured.
        present: usize,
    },
    /// The core exists but this process may not run there.
    #[error("core {cpu} is not in this process's allowed set {}", CpuList(.allowed))]
    CpuNotAllowed {
        /// Requested core.
        cpu: usize,
        /// Cores allowed by the affinity mask.
        allowed: Vec<usize>,
    },
}

/// Why [`apply_current_thread`] failed. Steps before the failing one stay applied.
#[derive(Debug, thiserror::Error)]
pub enum RtSetupError {
    /// A precondition checked before trying (range, CPU set).
    #[error(transparent)]
    Missing(#[from] MissingPrivilege),
    /// `pthread_setschedparam` refused.
    #[error("SCHED_FIFO priority {requested} refused ({errno}): {hint}")]
    Priority {
        /// Requested priority.
        requested: i32,
        /// Error from the kernel.
        errno: Errno,
        /// Which privilege is missing and how to get it.
        hint: String,
    },
    /// `mlockall` refused.
    #[error(
        "mlockall(MCL_CURRENT|MCL_FUTURE) refused ({errno}): needs CAP_IPC_LOCK or RLIMIT_MEMLOCK \
         unlimited (now {rlimit_memlock} bytes); run as root, give the unit LimitMEMLOCK=infinity, or pass --no-rt"
    )]
    MemoryLock {
        /// Error from the kernel.
        errno: Errno,
        /// Current soft RLIMIT_MEMLOCK in bytes.
        rlimit_memlock: Limit,
    },
    /// `sched_setaffinity` refused.
    #[error("pinning to core {cpu} refused ({errno}); allowed set {}", CpuList(.allowed))]
    Affinity {
        /// Requested core.
        cpu: usize,
        /// Error from the kernel.
        errno: Errno,
        /// Cores allowed by the affinity mask.
        allowed: Vec<usize>,
    },
    /// Prefaulting would overflow the thread's stack.
    #[error(
        "cannot prefault {requested} stack bytes: only {available} left on this thread's stack \
         (spawn it with a larger stack)"
    )]
    StackTooSmall {
        /// Requested bytes.
        requested: usize,
        /// Bytes between the current stack pointer and the stack's end, minus a safety margin.
        available: usize,
    },
}

fn fifo_range() -> (i32, i32) {
    // SAFETY: no memory-safety preconditions.
    unsafe {
        (
            libc::sched_get_priority_min(libc::SCHED_FIFO),
            libc::sched_get_priority_max(libc::SCHED_FIFO),
        )
    }
}

fn check_cpu(cpu: usize) -> Result<(), MissingPrivilege> {
    let present = present_cpus();
    if cpu >= present {
        return Err(MissingPrivilege::CpuNotPresent { cpu, present });
    }
    let allowed = allowed_cpus();
    if !allowed.contains(&cpu) {
        return Err(MissingPrivilege::CpuNotAllowed { cpu, allowed });
    }
    Ok(())
}

/// Checks, without changing anything, what `req` needs that this process lacks.
/// An empty result means [`apply_current_thread`] should succeed (RT group scheduling in a
/// cgroup can still refuse SCHED_FIFO; that is only detectable by trying).
pub fn probe(req: &RtRequest) -> Vec<MissingPrivilege> {
    let mut missing = Vec::new();
    if let Some(p) = req.priority {
        let (min, max) = fifo_range();
        if !(min..=max).contains(&p) {
            missing.push(MissingPrivilege::PriorityOutOfRange {
                requested: p,
                min,
                max,
            });
        } else {
            let rlimit_rtprio = soft_limit(Resource::RLIMIT_RTPRIO);
            let by_rlimit = rlimit_rtprio.0.is_none_or(|l| l >= p as u64);
            if !has_cap(CAP_SYS_NICE) && !by_rlimit {
                missing.push(MissingPrivilege::RtPriority {
                    requested: p,
                    rlimit_rtprio,
                });
            }
            if rt_throttle().is_some_and(|t| t.runtime_us == 0) {
                missing.push(MissingPrivilege::NoRtRuntime);
            }
        }
    }
    if req.lock_memory {
        let rlimit_memlock = soft_limit(Resource::RLIMIT_MEMLOCK);
        // A finite limit is not enough: MCL_FUTURE would make later allocations fail once
        // the process grows past it.
        if !has_cap(CAP_IPC_LOCK) && rlimit_memlock.0.is_some() {
            missing.push(MissingPrivilege::MemoryLock { rlimit_memlock });
        }
    }
    if let Some(cpu) = req.cpu {
        if let Err(m) = check_cpu(cpu) {
            missing.push(m);
        }
    }
    missing
}

/// Bytes of stack left below the current frame on the calling thread, if known.
fn stack_remaining() -> Option<usize> {
    let marker = 0u8;
    let sp = std::hint::black_box(&marker) as *const u8 as usize;
    // SAFETY: attr is initialised by pthread_getattr_np before use and destroyed after.
    unsafe {
        let mut attr: libc::pthread_attr_t = std::mem::zeroed();
        if libc::pthread_getattr_np(libc::pthread_self(), &mut attr) != 0 {
            return None;
        }
        let mut addr: *mut libc::c_void = std::ptr::null_mut();
        let mut size: libc::size_t = 0;
        let rc = libc::pthread_attr_getstack(&attr, &mut addr, &mut size);
        libc::pthread_attr_destroy(&mut attr);
        if rc != 0 {
            return None;
        }
        // The stack grows down towards `addr`.
        Some(sp.saturating_sub(addr as usize))
    }
}

/// Touches `bytes` of stack below the caller so those pages are mapped (and locked).
#[inline(never)]
pub fn prefault_stack(bytes: usize) {
    const CHUNK: usize = 16 * 1024;
    let buf = [0u8; CHUNK];
    std::hint::black_box(&buf);
    if bytes > CHUNK {
        prefault_stack(bytes - CHUNK);
    }
    // Keeps `buf` live across the recursion so frames are not reused or tail-called.
    std::hint::black_box(&buf);
}

/// Faults in `bytes` of heap and keeps it in the allocator for later reuse.
pub fn prefault_heap(bytes: usize) {
    if bytes == 0 {
        return;
    }
    #[cfg(target_env = "gnu")]
    // SAFETY: mallopt only tunes glibc malloc; no pointers involved.
    unsafe {
        // Large blocks would otherwise be separate mmaps returned to the kernel on free,
        // and the top of the heap would be trimmed: both undo the prefault.
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, -1);
    }
    let page = 4096;
    let mut v: Vec<u8> = Vec::with_capacity(bytes);
    let p = v.as_mut_ptr();
    for off in (0..bytes).step_by(page) {
        // SAFETY: `off < bytes <= capacity`; volatile so the write is not elided.
        unsafe { p.add(off).write_volatile(0) };
    }
    std::hint::black_box(&v);
}

/// Applies `req` to the calling thread: pin, lock memory, prefault, then SCHED_FIFO
/// (last, so the setup itself does not run at RT priority).
pub fn apply_current_thread(req: &RtRequest) -> Result<RtApplied, RtSetupError> {
    let mut applied = RtApplied {
        memory_locked: false,
        stack_prefaulted_bytes: 0,
        heap_prefaulted_bytes: 0,
        priority: None,
        cpu: None,
        throttle: rt_throttle(),
    };

    if let Some(p) = req.priority {
        let (min, max) = fifo_range();
        if !(min..=max).contains(&p) {
            return Err(MissingPrivilege::PriorityOutOfRange {
                requested: p,
                min,
                max,
            }
            .into());
        }
    }

    if let Some(cpu) = req.cpu {
        check_cpu(cpu)?;
        let mut set = CpuSet::new();
        // check_cpu guarantees cpu < present <= CpuSet::count().
        set.set(cpu).map_err(|errno| RtSetupError::Affinity {
            cpu,
            errno,
            allowed: allowed_cpus(),
        })?;
        // pid 0 is the calling thread for sched_setaffinity.
        sched_setaffinity(Pid::from_raw(0), &set).map_err(|errno| RtSetupError::Affinity {
            cpu,
            errno,
            allowed: allowed_cpus(),
        })?;
        applied.cpu = Some(cpu);
    }

    if req.lock_memory {
        mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE).map_err(|errno| {
            RtSetupError::MemoryLock {
                errno,
                rlimit_memlock: soft_limit(Resource::RLIMIT_MEMLOCK),
            }
        })?;
        applied.memory_locked = true;
    }

    if req.prefault_stack_bytes > 0 {
        if let Some(left) = stack_remaining() {
            let available = left.saturating_sub(STACK_MARGIN);
            if req.prefault_stack_bytes > available {
                return Err(RtSetupError::StackTooSmall {
                    requested: req.prefault_stack_bytes,
                    available,
                });
            }
        }
        prefault_stack(req.prefault_stack_bytes);
        applied.stack_prefaulted_bytes = req.prefault_stack_bytes;
    }

    prefault_heap(req.prefault_heap_bytes);
    applied.heap_prefaulted_bytes = req.prefault_heap_bytes;

    if let Some(p) = req.priority {
        set_current_thread_fifo(Some(p)).map_err(|errno| RtSetupError::Priority {
            requested: p,
            errno,
            hint: priority_hint(p),
        })?;
        applied.priority = Some(p);
    }

    Ok(applied)
}

fn priority_hint(p: i32) -> String {
    let rlimit = soft_limit(Resource::RLIMIT_RTPRIO);
    if !has_cap(CAP_SYS_NICE) {
        return format!(
            "needs CAP_SYS_NICE or RLIMIT_RTPRIO >= {p} (now {rlimit}); run as root, \
             give the unit LimitRTPRIO={p}, or pass --no-rt"
        );
    }
    match rt_throttle() {
        Some(t) if t.runtime_us == 0 => "kernel.sched_rt_runtime_us is 0; set it to e.g. 950000 \
             or pass --no-rt"
            .to_string(),
        _ => "CAP_SYS_NICE is held, so RT group scheduling refused: this cgroup's \
              cpu.rt_runtime_us is probably 0 (give it an RT budget, e.g. docker --cpu-rt-runtime), \
              or pass --no-rt"
            .to_string(),
    }
}

/// Sets the calling thread's policy: SCHED_FIFO at `priority`, or SCHED_OTHER for `None`.
/// The one place the project changes a thread's scheduling policy.
pub fn set_current_thread_fifo(priority: Option<i32>) -> Result<(), Errno> {
    let (policy, prio) = match priority {
        Some(p) => (libc::SCHED_FIFO, p),
        None => (libc::SCHED_OTHER, 0),
    };
    let param = libc::sched_param {
        sched_priority: prio,
    };
    // SAFETY: valid pointer to a live sched_param; failure leaves the policy unchanged.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), policy, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(Errno::from_raw(rc))
    }
}

/// Makes the calling thread an ordinary one that stays off the real-time core `rt_cpu`:
/// SCHED_OTHER, and every allowed core but that one (all of them if it is the only one).
/// A thread inherits its creator's policy and affinity, so helper threads call this
/// first.
pub fn leave_rt_core(rt_cpu: Option<usize>) {
    let _ = set_current_thread_fifo(None);
    let Some(avoid) = rt_cpu else { return };
    let cpus: Vec<usize> = (0..present_cpus()).filter(|&c| c != avoid).collect();
    if cpus.is_empty() {
        return;
    }
    let mut set = CpuSet::new();
    for c in cpus {
        let _ = set.set(c);
    }
    let _ = sched_setaffinity(Pid::from_raw(0), &set);
}

/// Timer slack of the calling thread in ns (`PR_GET_TIMERSLACK`).
pub fn timer_slack_ns() -> u64 {
    // SAFETY: PR_GET_TIMERSLACK takes no pointers.
    let r = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
    r.max(0) as u64
}

/// Sets the calling thread's timer slack (`PR_SET_TIMERSLACK`; 0 restores the default).
///
/// SCHED_OTHER sleeps may be extended by the slack (50 µs by default) so the kernel can
/// batch wake-ups; SCHED_FIFO threads ignore it. Lower it for `--no-rt` runs.
pub fn set_timer_slack_ns(ns: u64) -> Result<(), Errno> {
    // SAFETY: PR_SET_TIMERSLACK takes a plain integer.
    let r = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, ns as libc::c_ulong, 0, 0, 0) };
    if r == 0 {
        Ok(())
    } else {
        Err(Errno::last())
    }
}

/// Keeps a PM QoS CPU latency request (`/dev/cpu_dma_latency`) in force while alive.
///
/// Deep idle states add tens of microseconds to a wake-up; cyclictest holds 0 µs for its
/// whole run, so a fair comparison (and the daemon) should hold it too. The request is
/// dropped by the kernel when the file is closed.
#[derive(Debug)]
pub struct CpuLatencyGuard {
    _file: std::fs::File,
    /// The latency bound requested, µs.
    pub max_latency_us: i32,
}

/// Asks the kernel to keep CPU wake-up latency at or below `max_latency_us` (0: stay out of
/// idle states). Needs write access to `/dev/cpu_dma_latency` (root by default).
pub fn hold_cpu_latency(max_latency_us: i32) -> std::io::Result<CpuLatencyGuard> {
    use std::io::Write;
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")?;
    // The device takes a raw native-endian s32.
    file.write_all(&max_latency_us.to_ne_bytes())?;
    Ok(CpuLatencyGuard {
        _file: file,
        max_latency_us,
    })
}

/// Current scheduling policy and priority of the calling thread (for tests and reports).
pub fn current_sched() -> (i32, i32) {
    let mut policy = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: both out-pointers are valid for writes.
    unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
    (policy, param.sched_priority)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_request_needs_nothing() {
        assert!(probe(&RtRequest::default()).is_empty());
    }

    #[test]
    fn nonexistent_core_is_reported() {
        let req = RtRequest {
            cpu: Some(4096),
            ..RtRequest::default()
        };
        let m = probe(&req);
        assert!(matches!(
            m[0],
            MissingPrivilege::CpuNotPresent { cpu: 4096, .. }
        ));
        let err = apply_current_thread(&req).unwrap_err();
        assert!(
            err.to_string().contains("core 4096 does not exist"),
            "{err}"
        );
    }

    #[test]
    fn out_of_range_priority_is_reported() {
        let req = RtRequest {
            priority: Some(150),
            ..RtRequest::default()
        };
        assert!(matches!(
            probe(&req)[0],
            MissingPrivilege::PriorityOutOfRange { requested: 150, .. }
        ));
        assert!(apply_current_thread(&req).is_err());
    }

    #[test]
    fn messages_name_the_privilege_and_the_fix() {
        let m = MissingPrivilege::RtPriority {
            requested: 80,
            rlimit_rtprio: Limit(Some(0)),
        };
        assert_eq!(
            m.to_string(),
            "SCHED_FIFO priority 80 needs CAP_SYS_NICE or RLIMIT_RTPRIO >= 80 (now 0); \
             run as root, give the unit LimitRTPRIO=80, or pass --no-rt"
        );
        let m = MissingPrivilege::CpuNotAllowed {
            cpu: 5,
            allowed: vec![0, 1],
        };
        assert_eq!(
            m.to_string(),
            "core 5 is not in this process's allowed set {0,1}"
        );
    }

    #[test]
    fn prefault_without_privilege() {
        let a = apply_current_thread(&RtRequest {
            prefault_stack_bytes: 128 * 1024,
            ..RtRequest::default()
        })
        .unwrap();
        assert_eq!(a.stack_prefaulted_bytes, 128 * 1024);
        assert!(!a.memory_locked);
    }

    #[test]
    fn huge_stack_prefault_is_refused_not_crashed() {
        let err = apply_current_thread(&RtRequest {
            prefault_stack_bytes: 1 << 40,
            ..RtRequest::default()
        })
        .unwrap_err();
        assert!(matches!(err, RtSetupError::StackTooSmall { .. }), "{err}");
    }

    #[test]
    fn pin_to_an_allowed_core() {
        let cpu = *allowed_cpus().last().expect("some allowed cpu");
        // A fresh thread, so the test harness's thread keeps its affinity.
        std::thread::spawn(move || {
            let a = apply_current_thread(&RtRequest {
                cpu: Some(cpu),
                ..RtRequest::default()
            })
            .unwrap();
            assert_eq!(a.cpu, Some(cpu));
            assert_eq!(allowed_cpus(), vec![cpu]);
        })
        .join()
        .unwrap();
    }

    #[test]
    fn sched_fifo_and_mlockall_when_privileged() {
        let req = RtRequest {
            lock_memory: true,
            prefault_stack_bytes: 256 * 1024,
            prefault_heap_bytes: 1 << 20,
            priority: Some(10),
            cpu: None,
        };
        let missing = probe(&req);
        if !missing.is_empty() {
            let why: Vec<String> = missing.iter().map(ToString::to_string).collect();
            return hil_test_support::skip(why.join("; "));
        }
        std::thread::spawn(move || {
            let a = apply_current_thread(&req).unwrap();
            assert!(a.memory_locked);
            assert_eq!(a.priority, Some(10));
            assert_eq!(current_sched(), (libc::SCHED_FIFO, 10));
        })
        .join()
        .unwrap();
    }

    #[test]
    fn unprivileged_thread_gets_a_clear_refusal() {
        let req = RtRequest {
            priority: Some(80),
            ..RtRequest::default()
        };
        std::thread::spawn(move || {
            // SAFETY: geteuid has no preconditions.
            if unsafe { libc::geteuid() } == 0 {
                // Raw syscall: only this thread drops to nobody (glibc's setresuid would
                // change every thread of the test binary). Effective caps go with euid 0.
                // SAFETY: plain integer arguments.
                let rc = unsafe { libc::syscall(libc::SYS_setresuid, 65534, 65534, 65534) };
                if rc != 0 {
                    return hil_test_support::skip(format!(
                        "cannot drop privileges in a thread ({})",
                        Errno::last()
                    ));
                }
            }
            let missing = probe(&req);
            let Some(m) = missing
                .iter()
                .find(|m| matches!(m, MissingPrivilege::RtPriority { .. }))
            else {
                return hil_test_support::skip(
                    "RLIMIT_RTPRIO allows priority 80 even unprivileged: no refusal to check",
                );
            };
            assert!(
                m.to_string()
                    .contains("needs CAP_SYS_NICE or RLIMIT_RTPRIO >= 80"),
                "{m}"
            );
            let err = apply_current_thread(&req).unwrap_err();
            let text = err.to_string();
            assert!(
                text.starts_with("SCHED_FIFO priority 80 refused (EPERM"),
                "{text}"
            );
            assert!(text.contains("LimitRTPRIO=80"), "{text}");
            println!("refusal reads: {text}");
        })
        .join()
        .unwrap();
    }

    #[test]
    fn cpu_latency_request_when_permitted() {
        match hold_cpu_latency(0) {
            Ok(g) => assert_eq!(g.max_latency_us, 0),
            Err(e) => hil_test_support::skip(format!("/dev/cpu_dma_latency not writable: {e}")),
        }
    }

    #[test]
    fn timer_slack_is_settable() {
        std::thread::spawn(|| {
            set_timer_slack_ns(1_000).unwrap();
            assert_eq!(timer_slack_ns(), 1_000);
        })
        .join()
        .unwrap();
    }

    #[test]
    fn throttle_math() {
        let t = RtThrottle {
            runtime_us: 950_000,
            period_us: 1_000_000,
        };
        assert_eq!(t.stall_us_per_period(), 50_000);
        assert!((t.budget_fraction() - 0.95).abs() < 1e-12);
        let u = RtThrottle {
            runtime_us: -1,
            period_us: 1_000_000,
        };
        assert!(u.is_unlimited());
        assert_eq!(u.stall_us_per_period(), 0);
    }
}
