//! An open comedi device: the handle, the queries the backend needs, and calibration lookup.

use std::ffi::{c_char, CStr, CString};
use std::ptr::NonNull;

use super::convert::{CalibrationSource, InputConversion, OutputConversion, Polynomial};
use super::error::ComediError;
use super::ffi::{
    self, comedi_calibration_t, comedi_polynomial_t, comedi_range, comedi_t, Comedilib,
};

/// Which way a conversion goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Raw → volts (inputs).
    ToPhysical,
    /// Volts → raw (outputs).
    FromPhysical,
}

impl Direction {
    fn code(self) -> i32 {
        match self {
            Direction::ToPhysical => ffi::COMEDI_TO_PHYSICAL,
            Direction::FromPhysical => ffi::COMEDI_FROM_PHYSICAL,
        }
    }
}

/// An open device, closed on drop.
pub struct Device {
    lib: &'static Comedilib,
    handle: NonNull<comedi_t>,
    path: String,
}

// SAFETY: a comedi_t is a file descriptor plus cached board data; comedilib keeps no
// thread-bound state in it, and Device is not Sync, so only one thread uses it at a time.
unsafe impl Send for Device {}

impl Device {
    /// Opens `path`.
    pub fn open(path: &str) -> Result<Self, ComediError> {
        let lib = Comedilib::get()?;
        let c_path = CString::new(path).map_err(|_| ComediError::Settings {
            field: "device",
            reason: format!("{path:?} contains a NUL byte"),
        })?;
        // SAFETY: c_path is a valid C string for the call.
        let handle = unsafe { (lib.comedi_open)(c_path.as_ptr()) };
        let handle = NonNull::new(handle).ok_or_else(|| ComediError::Open {
            device: path.to_string(),
            reason: lib.last_error(),
        })?;
        Ok(Device {
            lib,
            handle,
            path: path.to_string(),
        })
    }

    /// The library the device was opened with.
    pub fn lib(&self) -> &'static Comedilib {
        self.lib
    }

    /// The raw handle, for instruction lists.
    pub fn raw(&self) -> *mut comedi_t {
        self.handle.as_ptr()
    }

    /// The device path.
    pub fn path(&self) -> &str {
        &self.path
    }

    fn fail(&self, what: String) -> ComediError {
        ComediError::Device {
            device: self.path.clone(),
            reason: format!("{what}: {}", self.lib.last_error()),
        }
    }

    fn string(&self, f: unsafe extern "C" fn(*mut comedi_t) -> *const c_char) -> String {
        // SAFETY: comedilib returns a string owned by the handle, or null.
        unsafe {
            let p = f(self.raw());
            if p.is_null() {
                "?".into()
            } else {
                CStr::from_ptr(p).to_string_lossy().into_owned()
            }
        }
    }

    /// The kernel driver's name, e.g. `comedi_test`.
    pub fn driver_name(&self) -> String {
        self.string(self.lib.comedi_get_driver_name)
    }

    /// The board's name.
    pub fn board_name(&self) -> String {
        self.string(self.lib.comedi_get_board_name)
    }

    /// The configured subdevice, or the first of `kind` (`COMEDI_SUBD_AO`/`_AI`); checked to
    /// be of that kind.
    pub fn subdevice(
        &self,
        configured: Option<u32>,
        kind: i32,
        field: &'static str,
    ) -> Result<u32, ComediError> {
        let name = if kind == ffi::COMEDI_SUBD_AO {
            "analog output"
        } else {
            "analog input"
        };
        let s = match configured {
            Some(s) => s,
            None => {
                // SAFETY: valid handle.
                let s = unsafe { (self.lib.comedi_find_subdevice_by_type)(self.raw(), kind, 0) };
                if s < 0 {
                    return Err(ComediError::Device {
                        device: self.path.clone(),
                        reason: format!("has no {name} subdevice"),
                    });
                }
                s as u32
            }
        };
        // SAFETY: valid handle; comedilib range-checks the index.
        let t = unsafe { (self.lib.comedi_get_subdevice_type)(self.raw(), s) };
        if t != kind {
            return Err(ComediError::Settings {
                field,
                reason: if t < 0 {
                    format!("{}: subdevice {s} does not exist", self.path)
                } else {
                    format!("{}: subdevice {s} is of type {t}, not {name}", self.path)
                },
            });
        }
        Ok(s)
    }

    /// `comedi_get_subdevice_flags`.
    pub fn flags(&self, subdev: u32) -> Result<i32, ComediError> {
        // SAFETY: valid handle.
        let f = unsafe { (self.lib.comedi_get_subdevice_flags)(self.raw(), subdev) };
        if f < 0 {
            return Err(self.fail(format!("flags of subdevice {subdev}")));
        }
        Ok(f)
    }

    /// `comedi_get_n_channels`.
    pub fn n_channels(&self, subdev: u32) -> Result<u32, ComediError> {
        // SAFETY: valid handle.
        let n = unsafe { (self.lib.comedi_get_n_channels)(self.raw(), subdev) };
        if n < 0 {
            return Err(self.fail(format!("channel count of subdevice {subdev}")));
        }
        Ok(n as u32)
    }

    /// `comedi_get_maxdata` (0 is a failure).
    pub fn maxdata(&self, subdev: u32, chan: u32) -> Result<u32, ComediError> {
        // SAFETY: valid handle.
        let m = unsafe { (self.lib.comedi_get_maxdata)(self.raw(), subdev, chan) };
        if m == 0 {
            return Err(self.fail(format!("maxdata of subdevice {subdev} channel {chan}")));
        }
        Ok(m)
    }

    /// `comedi_get_n_ranges`.
    pub fn n_ranges(&self, subdev: u32, chan: u32) -> Result<u32, ComediError> {
        // SAFETY: valid handle.
        let n = unsafe { (self.lib.comedi_get_n_ranges)(self.raw(), subdev, chan) };
        if n < 0 {
            return Err(self.fail(format!("ranges of subdevice {subdev} channel {chan}")));
        }
        Ok(n as u32)
    }

    /// `comedi_get_range`, copied out of the handle.
    pub fn range(&self, subdev: u32, chan: u32, range: u32) -> Result<comedi_range, ComediError> {
        // SAFETY: valid handle; the pointer is into the handle's tables, read at once.
        let r = unsafe { (self.lib.comedi_get_range)(self.raw(), subdev, chan, range) };
        if r.is_null() {
            return Err(self.fail(format!(
                "range {range} of subdevice {subdev} channel {chan}"
            )));
        }
        // SAFETY: non-null pointer to a comedi_range owned by the handle.
        Ok(unsafe { *r })
    }

    /// `comedi_get_hardcal_converter`.
    pub fn hardcal(
        &self,
        subdev: u32,
        chan: u32,
        range: u32,
        dir: Direction,
    ) -> Option<Polynomial> {
        let mut p = comedi_polynomial_t::default();
        // SAFETY: valid handle and output pointer.
        let r = unsafe {
            (self.lib.comedi_get_hardcal_converter)(
                self.raw(),
                subdev,
                chan,
                range,
                dir.code(),
                &mut p,
            )
        };
        if r < 0 {
            None
        } else {
            Polynomial::from_ffi(&p)
        }
    }

    /// The default calibration file path comedilib derives from driver, board and minor.
    pub fn default_calibration_path(&self) -> Option<String> {
        // SAFETY: valid handle; the result is malloc'd (or null) and freed here.
        unsafe {
            let p = (self.lib.comedi_get_default_calibration_path)(self.raw());
            if p.is_null() {
                return None;
            }
            let s = CStr::from_ptr(p).to_string_lossy().into_owned();
            libc::free(p.cast());
            Some(s)
        }
    }

    /// `comedi_lock`: other processes can then not use the subdevice while we drive it.
    pub fn lock(&self, subdev: u32) -> Result<(), ComediError> {
        // SAFETY: valid handle.
        if unsafe { (self.lib.comedi_lock)(self.raw(), subdev) } < 0 {
            return Err(self.fail(format!(
                "cannot lock subdevice {subdev} (is another process using it?)"
            )));
        }
        Ok(())
    }

    /// `comedi_unlock`.
    pub fn unlock(&self, subdev: u32) {
        // SAFETY: valid handle.
        unsafe { (self.lib.comedi_unlock)(self.raw(), subdev) };
    }
}

impl Drop for Device {
    fn drop(&mut self) {
        // SAFETY: the handle is open and not used after this.
        unsafe { (self.lib.comedi_close)(self.raw()) };
    }
}

/// A parsed comedi calibration file, freed on drop.
pub struct CalibrationFile {
    lib: &'static Comedilib,
    ptr: NonNull<comedi_calibration_t>,
    path: String,
}

impl CalibrationFile {
    /// Parses `path` with `comedi_parse_calibration_file`.
    pub fn parse(path: &str) -> Result<Self, ComediError> {
        let lib = Comedilib::get()?;
        let err = |reason: String| ComediError::Calibration {
            path: path.to_string(),
            reason,
        };
        if !std::path::Path::new(path).exists() {
            return Err(err("no such file (run comedi_soft_calibrate)".into()));
        }
        let c = CString::new(path).map_err(|_| err("contains a NUL byte".into()))?;
        // SAFETY: valid C string.
        let p = unsafe { (lib.comedi_parse_calibration_file)(c.as_ptr()) };
        let ptr = NonNull::new(p).ok_or_else(|| err("comedilib could not parse it".into()))?;
        Ok(CalibrationFile {
            lib,
            ptr,
            path: path.to_string(),
        })
    }

    /// The file's path.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// `comedi_get_softcal_converter` for one channel and range.
    pub fn converter(
        &self,
        subdev: u32,
        chan: u32,
        range: u32,
        dir: Direction,
    ) -> Option<Polynomial> {
        let mut p = comedi_polynomial_t::default();
        // SAFETY: ptr is a live parsed calibration; p is a valid output.
        let r = unsafe {
            (self.lib.comedi_get_softcal_converter)(
                subdev,
                chan,
                range,
                dir.code(),
                self.ptr.as_ptr(),
                &mut p,
            )
        };
        if r < 0 {
            None
        } else {
            Polynomial::from_ffi(&p)
        }
    }
}

impl Drop for CalibrationFile {
    fn drop(&mut self) {
        // SAFETY: the pointer came from comedi_parse_calibration_file and is not used again.
        unsafe { (self.lib.comedi_cleanup_calibration)(self.ptr.as_ptr()) };
    }
}

/// Where calibration comes from for a subdevice, resolved once at open.
pub enum CalibrationPlan {
    /// Not soft-calibrated: hardcal converter.
    Hardware,
    /// Soft-calibrated with this parsed file.
    Soft(CalibrationFile),
    /// Soft-calibrated, but no file could be used (why).
    Missing(String),
}

impl CalibrationPlan {
    /// Looks at the subdevice's flags and, if soft-calibrated, parses `file` or the default.
    pub fn for_subdevice(
        dev: &Device,
        subdev: u32,
        file: Option<&str>,
    ) -> Result<Self, ComediError> {
        if dev.flags(subdev)? & ffi::SDF_SOFT_CALIBRATED == 0 {
            return Ok(CalibrationPlan::Hardware);
        }
        let path = match file
            .map(str::to_string)
            .or_else(|| dev.default_calibration_path())
        {
            Some(p) => p,
            None => {
                return Ok(CalibrationPlan::Missing(
                    "no default calibration path".into(),
                ))
            }
        };
        Ok(match CalibrationFile::parse(&path) {
            Ok(f) => CalibrationPlan::Soft(f),
            Err(e) => CalibrationPlan::Missing(e.to_string()),
        })
    }

    fn polynomial(
        &self,
        dev: &Device,
        subdev: u32,
        chan: u32,
        range: u32,
        dir: Direction,
        nominal: Polynomial,
    ) -> (Polynomial, CalibrationSource) {
        match self {
            CalibrationPlan::Hardware => match dev.hardcal(subdev, chan, range, dir) {
                Some(p) => (p, CalibrationSource::Hardcal),
                None => (
                    nominal,
                    CalibrationSource::Uncalibrated("comedilib gave no hardcal converter".into()),
                ),
            },
            CalibrationPlan::Soft(f) => match f.converter(subdev, chan, range, dir) {
                Some(p) => (p, CalibrationSource::Softcal(f.path().to_string())),
                None => (
                    nominal,
                    CalibrationSource::Uncalibrated(format!(
                        "{} has no entry for subdevice {subdev} channel {chan} range {range}",
                        f.path()
                    )),
                ),
            },
            CalibrationPlan::Missing(why) => {
                (nominal, CalibrationSource::Uncalibrated(why.clone()))
            }
        }
    }

    /// The raw → volts conversion of an input channel.
    pub fn input(
        &self,
        dev: &Device,
        subdev: u32,
        chan: u32,
        range: u32,
        r: &comedi_range,
        maxdata: u32,
    ) -> InputConversion {
        let nominal = Polynomial::linear_to_phys(r.min, r.max, maxdata);
        let (poly, source) =
            self.polynomial(dev, subdev, chan, range, Direction::ToPhysical, nominal);
        InputConversion {
            poly,
            maxdata,
            source,
        }
    }

    /// The volts → raw conversion of an output channel.
    pub fn output(
        &self,
        dev: &Device,
        subdev: u32,
        chan: u32,
        range: u32,
        r: &comedi_range,
        maxdata: u32,
    ) -> OutputConversion {
        let nominal = Polynomial::linear_from_phys(r.min, r.max, maxdata);
        let (poly, source) =
            self.polynomial(dev, subdev, chan, range, Direction::FromPhysical, nominal);
        OutputConversion {
            poly,
            maxdata,
            source,
        }
    }
}
