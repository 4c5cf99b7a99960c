//! The part of comedilib's C interface the backend uses, declared by hand (no Rust binding
//! exists) and loaded at run time from `libcomedi.so.0`.
//!
//! Loading at run time rather than linking keeps the workspace building and testing on a
//! machine without comedilib, and keeps one driver binary for every lab PC: only a host
//! that actually opens a comedi card needs the library, and a missing one is an error that
//! names the package instead of a loader failure before `main`. The layouts and constants
//! here are checked against the C headers by `tests/comedi_abi.rs`.
#![allow(non_camel_case_types)]

use std::ffi::{c_char, c_double, c_int, c_uint};
use std::sync::OnceLock;

use super::error::ComediError;

/// `lsampl_t`: one sample as comedi's instruction interface carries it.
pub type lsampl_t = c_uint;

/// The opaque device handle `comedi_t`.
#[repr(C)]
pub struct comedi_t {
    _opaque: [u8; 0],
}

/// The opaque parsed calibration file `comedi_calibration_t` (only passed back to the library).
#[repr(C)]
pub struct comedi_calibration_t {
    _opaque: [u8; 0],
}

/// `comedi_insn`: one instruction of an instruction list.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct comedi_insn {
    /// `INSN_READ`, `INSN_WRITE`, `INSN_GTOD`, `INSN_WAIT`, …
    pub insn: c_uint,
    /// Number of samples in `data`.
    pub n: c_uint,
    /// The samples (read or written).
    pub data: *mut lsampl_t,
    /// Subdevice index.
    pub subdev: c_uint,
    /// Channel, range and aref packed by [`cr_pack`].
    pub chanspec: c_uint,
    /// Reserved, zero.
    pub unused: [c_uint; 3],
}

/// `comedi_insnlist`: instructions the kernel runs in one ioctl.
#[repr(C)]
#[derive(Debug)]
pub struct comedi_insnlist {
    /// Number of instructions.
    pub n_insns: c_uint,
    /// The instructions.
    pub insns: *mut comedi_insn,
}

/// `comedi_range`: a range in physical units (comedilib converts the kernel's µV to volts).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct comedi_range {
    /// Physical value of sample 0.
    pub min: c_double,
    /// Physical value of sample maxdata.
    pub max: c_double,
    /// `UNIT_volt`, `UNIT_mA` or `UNIT_none` (low byte; high bits may carry `RF_EXTERNAL`).
    pub unit: c_uint,
}

/// `comedi_polynomial_t`: `sum c[i] * (x - expansion_origin)^i` for i in 0..=order.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct comedi_polynomial_t {
    /// Coefficients, lowest order first.
    pub coefficients: [c_double; COMEDI_MAX_NUM_POLYNOMIAL_COEFFICIENTS],
    /// The point the polynomial is expanded around.
    pub expansion_origin: c_double,
    /// Highest power used (< `COMEDI_MAX_NUM_POLYNOMIAL_COEFFICIENTS`).
    pub order: c_uint,
}

/// `comedi_softcal_t`: the two polynomials of one soft-calibration setting.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct comedi_softcal_t {
    /// Raw → physical, or null.
    pub to_phys: *mut comedi_polynomial_t,
    /// Physical → raw, or null.
    pub from_phys: *mut comedi_polynomial_t,
}

/// Size of `comedi_polynomial_t::coefficients`.
pub const COMEDI_MAX_NUM_POLYNOMIAL_COEFFICIENTS: usize = 4;

/// Instruction flag: the instruction writes to the device.
pub const INSN_MASK_WRITE: c_uint = 0x0800_0000;
/// Instruction flag: the instruction reads from the device.
pub const INSN_MASK_READ: c_uint = 0x0400_0000;
/// Instruction flag: handled by the comedi core, not the driver.
pub const INSN_MASK_SPECIAL: c_uint = 0x0200_0000;
/// Read samples.
pub const INSN_READ: c_uint = INSN_MASK_READ;
/// Write samples.
pub const INSN_WRITE: c_uint = 1 | INSN_MASK_WRITE;
/// Kernel time of day: data[0] = seconds, data[1] = microseconds (CLOCK_REALTIME).
pub const INSN_GTOD: c_uint = 4 | INSN_MASK_READ | INSN_MASK_SPECIAL;
/// Busy-wait data[0] nanoseconds (the kernel refuses 100 µs or more).
pub const INSN_WAIT: c_uint = 5 | INSN_MASK_WRITE | INSN_MASK_SPECIAL;
/// The largest INSN_WAIT the kernel accepts, exclusive (nanoseconds).
pub const INSN_WAIT_LIMIT_NS: u32 = 100_000;

/// Subdevice type: analog input.
pub const COMEDI_SUBD_AI: c_int = 1;
/// Subdevice type: analog output.
pub const COMEDI_SUBD_AO: c_int = 2;

/// Subdevice flag: conversions need a software calibration polynomial.
pub const SDF_SOFT_CALIBRATED: c_int = 0x2000;
/// Subdevice flag: readable.
pub const SDF_READABLE: c_int = 0x0001_0000;
/// Subdevice flag: writable.
pub const SDF_WRITABLE: c_int = 0x0002_0000;
/// Subdevice flag: can reference ground.
pub const SDF_GROUND: c_int = 0x0010_0000;
/// Subdevice flag: can reference common.
pub const SDF_COMMON: c_int = 0x0020_0000;
/// Subdevice flag: can measure differentially.
pub const SDF_DIFF: c_int = 0x0040_0000;
/// Subdevice flag: other reference.
pub const SDF_OTHER: c_int = 0x0080_0000;

/// Analog reference: ground.
pub const AREF_GROUND: c_uint = 0;
/// Analog reference: common.
pub const AREF_COMMON: c_uint = 1;
/// Analog reference: differential.
pub const AREF_DIFF: c_uint = 2;
/// Analog reference: other.
pub const AREF_OTHER: c_uint = 3;

/// Range unit: volts.
pub const UNIT_VOLT: c_uint = 0;

/// `enum comedi_conversion_direction`: raw → physical.
pub const COMEDI_TO_PHYSICAL: c_int = 0;
/// `enum comedi_conversion_direction`: physical → raw.
pub const COMEDI_FROM_PHYSICAL: c_int = 1;

/// `enum comedi_oor_behavior`: out-of-range samples convert to a number.
pub const COMEDI_OOR_NUMBER: c_int = 0;
/// `enum comedi_oor_behavior`: out-of-range samples convert to NaN.
pub const COMEDI_OOR_NAN: c_int = 1;

/// `CR_PACK(chan, rng, aref)`.
pub const fn cr_pack(chan: c_uint, range: c_uint, aref: c_uint) -> c_uint {
    ((aref & 0x3) << 24) | ((range & 0xff) << 16) | chan
}

/// The shared object the backend loads.
pub const LIBRARY: &str = "libcomedi.so.0";

macro_rules! comedilib {
    ($( $(#[$doc:meta])* $field:ident : fn($($arg:ty),*) $(-> $ret:ty)? ;)*) => {
        /// comedilib's entry points, resolved from [`LIBRARY`]. The library stays loaded for
        /// the life of the process (it is only ever loaded once).
        pub struct Comedilib {
            _lib: libloading::Library,
            $( $(#[$doc])* pub $field: unsafe extern "C" fn($($arg),*) $(-> $ret)?, )*
        }

        impl Comedilib {
            fn resolve(lib: libloading::Library) -> Result<Self, ComediError> {
                // SAFETY: each symbol is declared with the prototype of comedilib.h.
                unsafe {
                    $(
                        let $field = *lib
                            .get::<unsafe extern "C" fn($($arg),*) $(-> $ret)?>(
                                concat!(stringify!($field), "\0").as_bytes(),
                            )
                            .map_err(|e| ComediError::Library {
                                reason: format!("symbol {}: {e}", stringify!($field)),
                            })?;
                    )*
                    Ok(Comedilib { _lib: lib, $($field,)* })
                }
            }
        }
    };
}

comedilib! {
    /// `comedi_open(path)`.
    comedi_open: fn(*const c_char) -> *mut comedi_t;
    /// `comedi_close(dev)`.
    comedi_close: fn(*mut comedi_t) -> c_int;
    /// `comedi_errno()`.
    comedi_errno: fn() -> c_int;
    /// `comedi_strerror(errnum)`.
    comedi_strerror: fn(c_int) -> *const c_char;
    /// `comedi_get_driver_name(dev)`.
    comedi_get_driver_name: fn(*mut comedi_t) -> *const c_char;
    /// `comedi_get_board_name(dev)`.
    comedi_get_board_name: fn(*mut comedi_t) -> *const c_char;
    /// `comedi_get_n_subdevices(dev)`.
    comedi_get_n_subdevices: fn(*mut comedi_t) -> c_int;
    /// `comedi_get_subdevice_type(dev, subdev)`.
    comedi_get_subdevice_type: fn(*mut comedi_t, c_uint) -> c_int;
    /// `comedi_find_subdevice_by_type(dev, type, start)`.
    comedi_find_subdevice_by_type: fn(*mut comedi_t, c_int, c_uint) -> c_int;
    /// `comedi_get_subdevice_flags(dev, subdev)`.
    comedi_get_subdevice_flags: fn(*mut comedi_t, c_uint) -> c_int;
    /// `comedi_get_n_channels(dev, subdev)`.
    comedi_get_n_channels: fn(*mut comedi_t, c_uint) -> c_int;
    /// `comedi_get_maxdata(dev, subdev, chan)`.
    comedi_get_maxdata: fn(*mut comedi_t, c_uint, c_uint) -> lsampl_t;
    /// `comedi_get_n_ranges(dev, subdev, chan)`.
    comedi_get_n_ranges: fn(*mut comedi_t, c_uint, c_uint) -> c_int;
    /// `comedi_get_range(dev, subdev, chan, range)`.
    comedi_get_range: fn(*mut comedi_t, c_uint, c_uint, c_uint) -> *mut comedi_range;
    /// `comedi_do_insnlist(dev, list)`: number of instructions run, or -1.
    comedi_do_insnlist: fn(*mut comedi_t, *mut comedi_insnlist) -> c_int;
    /// `comedi_lock(dev, subdev)`.
    comedi_lock: fn(*mut comedi_t, c_uint) -> c_int;
    /// `comedi_unlock(dev, subdev)`.
    comedi_unlock: fn(*mut comedi_t, c_uint) -> c_int;
    /// `comedi_set_global_oor_behavior(behavior)`.
    comedi_set_global_oor_behavior: fn(c_int) -> c_int;
    /// `comedi_to_phys(data, range, maxdata)`: linear, NaN for 0 and maxdata by default.
    comedi_to_phys: fn(lsampl_t, *const comedi_range, lsampl_t) -> c_double;
    /// `comedi_from_phys(value, range, maxdata)`: linear, clamped.
    comedi_from_phys: fn(c_double, *const comedi_range, lsampl_t) -> lsampl_t;
    /// `comedi_parse_calibration_file(path)`: null on failure.
    comedi_parse_calibration_file: fn(*const c_char) -> *mut comedi_calibration_t;
    /// `comedi_get_default_calibration_path(dev)`: malloc'd, freed with `free`.
    comedi_get_default_calibration_path: fn(*mut comedi_t) -> *mut c_char;
    /// `comedi_cleanup_calibration(calibration)`.
    comedi_cleanup_calibration: fn(*mut comedi_calibration_t);
    /// `comedi_get_softcal_converter(subdev, chan, range, direction, calibration, out)`.
    comedi_get_softcal_converter: fn(
        c_uint, c_uint, c_uint, c_int, *const comedi_calibration_t, *mut comedi_polynomial_t
    ) -> c_int;
    /// `comedi_get_hardcal_converter(dev, subdev, chan, range, direction, out)`.
    comedi_get_hardcal_converter: fn(
        *mut comedi_t, c_uint, c_uint, c_uint, c_int, *mut comedi_polynomial_t
    ) -> c_int;
    /// `comedi_to_physical(data, polynomial)`.
    comedi_to_physical: fn(lsampl_t, *const comedi_polynomial_t) -> c_double;
    /// `comedi_from_physical(value, polynomial)` (rounds, does not clamp).
    comedi_from_physical: fn(c_double, *const comedi_polynomial_t) -> lsampl_t;
}

impl Comedilib {
    /// comedilib, loaded on first use. A missing library is an error naming the package.
    pub fn get() -> Result<&'static Comedilib, ComediError> {
        static LIB: OnceLock<Result<Comedilib, String>> = OnceLock::new();
        LIB.get_or_init(|| {
            // SAFETY: loading comedilib runs only its (trivial) ELF constructors.
            let lib = unsafe { libloading::Library::new(LIBRARY) }.map_err(|e| e.to_string())?;
            Comedilib::resolve(lib).map_err(|e| e.to_string())
        })
        .as_ref()
        .map_err(|reason| ComediError::Library {
            reason: reason.clone(),
        })
    }

    /// comedilib's message for its last error.
    pub fn last_error(&self) -> String {
        // SAFETY: comedi_strerror returns a static string for any errno.
        unsafe {
            let code = (self.comedi_errno)();
            let msg = (self.comedi_strerror)(code);
            if msg.is_null() {
                format!("comedi error {code}")
            } else {
                std::ffi::CStr::from_ptr(msg).to_string_lossy().into_owned()
            }
        }
    }
}
