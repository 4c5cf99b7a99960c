//! Will the recording fit? Checked before a run starts, because running out of disk in
//! the middle loses the end of the experiment.
use std::path::Path;

use crate::record::RECORD_BYTES;
use crate::RecorderError;

/// Upper estimate of one CSV row: seq, five floats in shortest form (≤ 24 characters
/// each), five integers.
pub const CSV_ROW_BYTES: u64 = 190;

/// Bytes a recording of `cycles` records takes, with or without CSV.
pub fn estimate_bytes(cycles: u64, csv: bool) -> u64 {
    let per = RECORD_BYTES as u64 + if csv { CSV_ROW_BYTES } else { 0 };
    4096 + cycles * per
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
/// fit under `dir`.
pub fn check_space(dir: &Path, cycles: u64, csv: bool) -> Result<(), RecorderError> {
    let need = estimate_bytes(cycles, csv) as f64 * 1.1;
    let free = free_bytes(dir).map_err(|e| RecorderError::io(dir, e))? as f64;
    if need > free {
        return Err(RecorderError::DiskSpace {
            dir: dir.display().to_string(),
            need_mb: need / 1e6,
            free_mb: free / 1e6,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ten_minutes_at_20khz_is_under_a_gigabyte_without_csv() {
        let b = estimate_bytes(20_000 * 600, false);
        assert!(b < 1_000_000_000, "{b}");
    }

    #[test]
    fn an_impossible_run_is_refused_with_the_numbers() {
        let e = check_space(&std::env::temp_dir(), u64::MAX / 1024, true).unwrap_err();
        assert!(e.to_string().contains("MB are free"), "{e}");
    }
}
