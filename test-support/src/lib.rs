//! Test-only helpers shared by every piezo-hil crate (as a dev-dependency).
//!
//! - [`alloc_counter`]: a counting global allocator, to prove a code path does not allocate.
//! - [`skip`]: the one way a test gives up for want of something outside the code (a
//!   program, a package, a privilege). Under `HIL_REQUIRE_ALL=1` (set by CI) it fails the
//!   test instead, so a green CI run has exercised every path.
#![deny(missing_docs)]

pub mod alloc_counter;

use std::fmt::Display;
use std::io::Write as _;

/// The environment variable that turns every [`skip`] into a failure.
pub const REQUIRE_ALL: &str = "HIL_REQUIRE_ALL";

/// Whether `HIL_REQUIRE_ALL=1` is set.
pub fn require_all() -> bool {
    std::env::var_os(REQUIRE_ALL).is_some_and(|v| v == "1")
}

/// Gives up on the calling test for `reason` (what is missing, and how to get it).
///
/// With `HIL_REQUIRE_ALL=1` this panics with the reason. Otherwise it prints
/// `SKIPPED: <reason>` straight to the process's stderr, past the test harness's output
/// capture, so the line shows in a normal `cargo test` run; the caller then returns.
#[track_caller]
pub fn skip(reason: impl Display) {
    skip_if(require_all(), reason)
}

#[track_caller]
fn skip_if(strict: bool, reason: impl Display) {
    if strict {
        panic!("{REQUIRE_ALL}=1 and this test cannot run: {reason}");
    }
    let at = std::panic::Location::caller();
    // Not eprintln!: libtest captures the print macros of passing tests.
    let _ = writeln!(
        std::io::stderr(),
        "SKIPPED: {reason} ({}:{})",
        at.file(),
        at.line()
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[should_panic(expected = "HIL_REQUIRE_ALL=1 and this test cannot run: no frobnicator")]
    fn strict_skip_fails_with_the_reason() {
        skip_if(true, "no frobnicator");
    }

    #[test]
    fn lenient_skip_returns() {
        skip_if(
            false,
            "no frobnicator (this line is expected in the output)",
        );
    }
}
