//! Will the recording fit? Checked before a run starts, because running out of disk in
//! the middle loses the end of the experiment.
use std::path::Path;

use crate::record::RECORD_BYTES;
use crate::RecorderError;

/// Upper estimate of one CSV row: seq, five floats in shortest form (≤ 24 characters
/// each), five integers.
pub const CSV_ROW_BYTES: u64 = 190;

/// Bytes a recording of `cycles` records takes, with or without CSV and with `signals`
/// extra signals (`signals.npy`: the cycle number and one double each), plus the 10 %
/// margin the check asks for; `None` if that does not fit a u64 (no disk holds it).
pub fn estimate_bytes(cycles: u64, csv: bool, signals: usize) -> Option<u64> {
    let extra = if signals > 0 {
        8 * (1 + signals as u64)
    } else {
        0
    };
    let per = RECORD_BYTES as u64 + if csv { CSV_ROW_BYTES } else { 0 } + extra;
    let raw = cycles.checked_mul(per)?.checked_add(4096)?;
    raw.checked_add(raw / 10)
}

/// Free bytes for an unprivileged writer on the filesystem holding `dir`.
pub fn free_bytes(dir: &Path) -> std::io::Result<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).map_err(std::io::Error::other)?;
    // SAFETY: `c` is a valid C string; statvfs fills the struct it is given.
    unsafe {
        let mut s: libc::statvfs = core::mem::zeroed();
        if libc::statvfs(c.as_ptr(), &mut s) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok(s.f_bavail as u64 * s.f_frsize as u64)
    }
}

/// Fails with [`RecorderError::DiskSpace`] unless `cycles` records (plus a 10 % margin)
/// fit under `dir`. Integer arithmetic throughout: an estimate that would overflow is a
/// recording no disk holds, never a small number.
pub fn check_space(
    dir: &Path,
    cycles: u64,
    csv: bool,
    signals: usize,
) -> Result<(), RecorderError> {
    let free = free_bytes(dir).map_err(|e| RecorderError::io(dir, e))?;
    let need = estimate_bytes(cycles, csv, signals);
    if need.is_none_or(|n| n > free) {
        return Err(RecorderError::DiskSpace {
            dir: dir.display().to_string(),
            need_mb: need.map_or(f64::INFINITY, |n| n as f64 / 1e6),
            free_mb: free as f64 / 1e6,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ten_minutes_at_20khz_is_under_a_gigabyte_without_csv() {
        let b = estimate_bytes(20_000 * 600, false, 0).unwrap();
        assert!(b < 1_000_000_000, "{b}");
    }

    #[test]
    fn a_count_whose_size_overflows_is_refused_not_wrapped() {
        // u64::MAX cycles once wrapped to a few kB and passed.
        for cycles in [u64::MAX, u64::MAX / 68, u64::MAX / 258 + 1] {
            assert_eq!(estimate_bytes(cycles, true, 0), None, "{cycles}");
            let e = check_space(&std::env::temp_dir(), cycles, true, 0).unwrap_err();
            assert!(e.to_string().contains("MB are free"), "{e}");
        }
    }

    #[test]
    fn an_impossible_run_is_refused_with_the_numbers() {
        let e = check_space(&std::env::temp_dir(), u64::MAX / 1024, true, 0).unwrap_err();
        assert!(e.to_string().contains("MB are free"), "{e}");
    }
}
