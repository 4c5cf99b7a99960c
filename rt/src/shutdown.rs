//! A process-wide termination flag set by SIGINT, SIGTERM and SIGHUP, so every piezo-hil
//! process ends by driving its outputs safe rather than by dying in the middle of a cycle.

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

use nix::sys::signal::{sigaction, SaFlags, SigAction, SigHandler, SigSet, Signal};

static REQUESTED: AtomicBool = AtomicBool::new(false);
static SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    // Only async-signal-safe work here: two atomic stores.
    SIGNAL.store(sig, Ordering::Relaxed);
    REQUESTED.store(true, Ordering::SeqCst);
}

/// Installs the handlers (idempotent) and returns the flag they set.
pub fn install() -> std::io::Result<&'static AtomicBool> {
    let action = SigAction::new(
        SigHandler::Handler(on_signal),
        SaFlags::empty(),
        SigSet::empty(),
    );
    for sig in [Signal::SIGINT, Signal::SIGTERM, Signal::SIGHUP] {
        // SAFETY: the handler only stores to atomics, which is async-signal-safe.
        unsafe { sigaction(sig, &action) }.map_err(std::io::Error::from)?;
    }
    Ok(&REQUESTED)
}

/// The flag, whether or not handlers are installed (tests and embedders set it directly).
pub fn flag() -> &'static AtomicBool {
    &REQUESTED
}

/// Whether termination was requested.
pub fn requested() -> bool {
    REQUESTED.load(Ordering::Relaxed)
}

/// The name of the signal that set the flag, if any.
pub fn signal_name() -> Option<&'static str> {
    match Signal::try_from(SIGNAL.load(Ordering::Relaxed)) {
        Ok(s) => Some(s.as_str()),
        Err(_) => None,
    }
}
