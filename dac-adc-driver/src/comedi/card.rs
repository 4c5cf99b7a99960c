//! [`ComediBackend`]: one `comedi_do_insnlist` per cycle — every AO write, an optional
//! settling wait, a GTOD stamp and every AI read — over buffers built once at open.

use std::ffi::c_uint;

use crate::backend::{Backend, BackendError, ChannelCounts, CycleStamp};

use super::convert::{InputConversion, OutputConversion};
use super::device::{CalibrationPlan, Device};
use super::error::ComediError;
use super::ffi::{self, comedi_insn, comedi_insnlist, comedi_range};
use super::settings::{Aref, ComediSettings};

/// A heap buffer addressed only through its raw pointer, so the kernel (which writes
/// through the pointers in the instruction list) and this code never hold a Rust
/// reference to it at the same time.
struct RawBuf<T> {
    ptr: *mut T,
    len: usize,
}

impl<T: Copy> RawBuf<T> {
    fn new(items: Vec<T>) -> Self {
        let len = items.len();
        let ptr = Box::into_raw(items.into_boxed_slice()).cast::<T>();
        RawBuf { ptr, len }
    }

    fn get(&self, i: usize) -> T {
        assert!(i < self.len);
        // SAFETY: in bounds of the live allocation.
        unsafe { self.ptr.add(i).read() }
    }

    fn set(&mut self, i: usize, v: T) {
        assert!(i < self.len);
        // SAFETY: in bounds of the live allocation.
        unsafe { self.ptr.add(i).write(v) }
    }

    fn at(&self, i: usize) -> *mut T {
        assert!(i < self.len);
        // SAFETY: in bounds.
        unsafe { self.ptr.add(i) }
    }
}

impl<T> Drop for RawBuf<T> {
    fn drop(&mut self) {
        // SAFETY: ptr/len came from Box::into_raw of a boxed slice of this length.
        unsafe {
            drop(Box::from_raw(std::ptr::slice_from_raw_parts_mut(
                self.ptr, self.len,
            )));
        }
    }
}

/// A prepared instruction list over its own data buffer.
struct InsnList {
    insns: RawBuf<comedi_insn>,
    data: RawBuf<ffi::lsampl_t>,
    list: comedi_insnlist,
}

impl InsnList {
    /// `spec` is (insn, subdev, chanspec, n samples, initial data).
    fn new(spec: &[(c_uint, u32, c_uint, Vec<u32>)]) -> Self {
        let data: Vec<u32> = spec.iter().flat_map(|s| s.3.iter().copied()).collect();
        let data = RawBuf::new(if data.is_empty() { vec![0] } else { data });
        let mut off = 0;
        let insns: Vec<comedi_insn> = spec
            .iter()
            .map(|(insn, subdev, chanspec, d)| {
                let i = comedi_insn {
                    insn: *insn,
                    n: d.len() as c_uint,
                    data: data.at(off),
                    subdev: *subdev,
                    chanspec: *chanspec,
                    unused: [0; 3],
                };
                off += d.len();
                i
            })
            .collect();
        let insns = RawBuf::new(insns);
        let list = comedi_insnlist {
            n_insns: insns.len as c_uint,
            insns: insns.ptr,
        };
        InsnList { insns, data, list }
    }

    /// Runs the list; the number of instructions done or comedilib's error.
    fn run(&mut self, dev: &Device) -> Result<(), BackendError> {
        // SAFETY: the list points at insns and data owned by self, alive for the call.
        let done = unsafe { (dev.lib().comedi_do_insnlist)(dev.raw(), &mut self.list) };
        if done != self.insns.len as i32 {
            return Err(BackendError::Device(format!(
                "comedi_do_insnlist on {} ran {done} of {} instructions: {}",
                dev.path(),
                self.insns.len,
                dev.lib().last_error()
            )));
        }
        Ok(())
    }
}

/// One output or input channel as opened.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelInfo {
    /// Hardware channel number.
    pub channel: u32,
    /// The range in use.
    pub range: comedi_range,
    /// Range index.
    pub range_index: u32,
    /// maxdata of the channel.
    pub maxdata: u32,
}

/// What was opened, for status lines and the self-test report.
#[derive(Clone, Debug)]
pub struct DeviceInfo {
    /// Device path.
    pub device: String,
    /// Kernel driver name.
    pub driver: String,
    /// Board name.
    pub board: String,
    /// AO subdevice index.
    pub ao_subdevice: u32,
    /// AI subdevice index.
    pub ai_subdevice: u32,
    /// Per output: channel and its conversion.
    pub outputs: Vec<(ChannelInfo, OutputConversion)>,
    /// Per input: channel and its conversion.
    pub inputs: Vec<(ChannelInfo, InputConversion)>,
}

/// A comedi card as a [`Backend`].
pub struct ComediBackend {
    name: String,
    info: DeviceInfo,
    cycle: InsnList,
    safe: InsnList,
    /// Offsets into `cycle.data`.
    ao_at: usize,
    gtod_at: usize,
    ai_at: usize,
    /// Cycles whose GTOD fell outside the call by the clocks (stamp clamped into it).
    stamps_clamped: u64,
    // Declared last so it is dropped after the buffers' users are done (Drop writes safe).
    dev: Device,
}

// SAFETY: the raw pointers point only into buffers this value owns; Device is Send.
unsafe impl Send for ComediBackend {}

fn aref_supported(
    dev: &Device,
    subdev: u32,
    aref: Aref,
    field: &'static str,
) -> Result<(), ComediError> {
    if dev.flags(subdev)? & aref.subdevice_flag() == 0 {
        return Err(ComediError::Settings {
            field,
            reason: format!(
                "subdevice {subdev} of {} does not support {aref:?}",
                dev.path()
            ),
        });
    }
    Ok(())
}

fn channel_info(
    dev: &Device,
    subdev: u32,
    channel: u32,
    range_index: u32,
    field: &'static str,
) -> Result<ChannelInfo, ComediError> {
    let n = dev.n_channels(subdev)?;
    if channel >= n {
        return Err(ComediError::Settings {
            field,
            reason: format!(
                "channel {channel}: subdevice {subdev} of {} has {n} channels",
                dev.path()
            ),
        });
    }
    let nr = dev.n_ranges(subdev, channel)?;
    if range_index >= nr {
        return Err(ComediError::Settings {
            field: if field == "ao_channels" {
                "ao_range"
            } else {
                "ai_range"
            },
            reason: format!(
                "range {range_index}: subdevice {subdev} channel {channel} of {} has {nr} ranges",
                dev.path()
            ),
        });
    }
    let range = dev.range(subdev, channel, range_index)?;
    if range.unit & 0xff != ffi::UNIT_VOLT
        || range.max.partial_cmp(&range.min) != Some(std::cmp::Ordering::Greater)
    {
        return Err(ComediError::Settings {
            field: if field == "ao_channels" { "ao_range" } else { "ai_range" },
            reason: format!(
                "range {range_index} of subdevice {subdev} channel {channel} is [{}, {}] in unit {}, not volts",
                range.min, range.max, range.unit
            ),
        });
    }
    let maxdata = dev.maxdata(subdev, channel)?;
    Ok(ChannelInfo {
        channel,
        range,
        range_index,
        maxdata,
    })
}

impl ComediBackend {
    /// Opens and configures the card, locks both subdevices against other processes and
    /// writes the safe values.
    pub fn open(settings: &ComediSettings) -> Result<Self, ComediError> {
        settings.validate()?;
        let path = settings.device.to_string_lossy().into_owned();
        let dev = Device::open(&path)?;
        let ao = dev.subdevice(settings.ao_subdevice, ffi::COMEDI_SUBD_AO, "ao_subdevice")?;
        let ai = dev.subdevice(settings.ai_subdevice, ffi::COMEDI_SUBD_AI, "ai_subdevice")?;
        aref_supported(&dev, ao, settings.ao_aref, "ao_aref")?;
        aref_supported(&dev, ai, settings.ai_aref, "ai_aref")?;
        let cal_file = settings
            .calibration_file
            .as_ref()
            .map(|p| p.to_string_lossy().into_owned());
        let ao_plan = CalibrationPlan::for_subdevice(&dev, ao, cal_file.as_deref())?;
        let ai_plan = CalibrationPlan::for_subdevice(&dev, ai, cal_file.as_deref())?;

        let mut outputs = Vec::new();
        for (i, &c) in settings.ao_channels.iter().enumerate() {
            let ch = channel_info(&dev, ao, c, settings.ao_range, "ao_channels")?;
            let conv = ao_plan.output(&dev, ao, c, ch.range_index, &ch.range, ch.maxdata);
            let safe = settings.safe_volts_of(i);
            if !(ch.range.min..=ch.range.max).contains(&safe) {
                return Err(ComediError::Settings {
                    field: "safe_volts",
                    reason: format!(
                        "{safe} V for output channel {c} is outside its range [{}, {}] V",
                        ch.range.min, ch.range.max
                    ),
                });
            }
            outputs.push((ch, conv));
        }
        let mut inputs = Vec::new();
        for &c in &settings.ai_channels {
            let ch = channel_info(&dev, ai, c, settings.ai_range, "ai_channels")?;
            let conv = ai_plan.input(&dev, ai, c, ch.range_index, &ch.range, ch.maxdata);
            inputs.push((ch, conv));
        }

        let ao_spec = |raws: &dyn Fn(usize) -> u32| -> Vec<(c_uint, u32, c_uint, Vec<u32>)> {
            outputs
                .iter()
                .enumerate()
                .map(|(i, (ch, _))| {
                    let spec = ffi::cr_pack(ch.channel, ch.range_index, settings.ao_aref.code());
                    (ffi::INSN_WRITE, ao, spec, vec![raws(i)])
                })
                .collect()
        };
        let mut safe_raws = Vec::new();
        for (i, (ch, conv)) in outputs.iter().enumerate() {
            let v = settings.safe_volts_of(i);
            safe_raws.push(conv.to_raw(v).ok_or_else(|| ComediError::Device {
                device: path.clone(),
                reason: format!(
                    "the {} conversion of output channel {} gives no code for the safe {v} V",
                    conv.source, ch.channel
                ),
            })?);
        }
        let safe_raw = |i: usize| safe_raws[i];
        let mut spec = ao_spec(&safe_raw);
        let ao_at = 0;
        if settings.settling_ns > 0 {
            spec.push((ffi::INSN_WAIT, 0, 0, vec![settings.settling_ns]));
        }
        let gtod_at = spec.iter().map(|s| s.3.len()).sum();
        // GTOD right before the reads: the sample instant is when the ADC starts converting.
        spec.push((ffi::INSN_GTOD, 0, 0, vec![0, 0]));
        let ai_at = gtod_at + 2;
        for (ch, _) in &inputs {
            let cs = ffi::cr_pack(ch.channel, ch.range_index, settings.ai_aref.code());
            spec.push((ffi::INSN_READ, ai, cs, vec![0]));
        }
        let cycle = InsnList::new(&spec);
        let safe = InsnList::new(&ao_spec(&safe_raw));

        dev.lock(ao)?;
        if ai != ao {
            if let Err(e) = dev.lock(ai) {
                dev.unlock(ao);
                return Err(e);
            }
        }
        let info = DeviceInfo {
            device: path.clone(),
            driver: dev.driver_name(),
            board: dev.board_name(),
            ao_subdevice: ao,
            ai_subdevice: ai,
            outputs,
            inputs,
        };
        let mut b = ComediBackend {
            name: format!("comedi:{path}"),
            info,
            cycle,
            safe,
            ao_at,
            gtod_at,
            ai_at,
            stamps_clamped: 0,
            dev,
        };
        b.write_safe().map_err(|e| ComediError::Device {
            device: path,
            reason: format!("writing the safe values at open: {e}"),
        })?;
        Ok(b)
    }

    /// What was opened.
    pub fn info(&self) -> &DeviceInfo {
        &self.info
    }

    /// The DAC code written for output `i` by the last cycle.
    pub fn last_raw_output(&self, i: usize) -> u32 {
        self.cycle.data.get(self.ao_at + i)
    }

    /// The ADC code read for input `i` by the last cycle.
    pub fn last_raw_input(&self, i: usize) -> u32 {
        self.cycle.data.get(self.ai_at + i)
    }

    /// Cycles whose GTOD did not lie within the call's CLOCK_MONOTONIC interval when
    /// converted (a realtime clock step or a broken stamp); their stamp was clamped into it.
    pub fn stamps_clamped(&self) -> u64 {
        self.stamps_clamped
    }

    /// The open device (for the self-test's library cross-checks).
    pub fn device(&self) -> &Device {
        &self.dev
    }
}

fn clock_ns(clock: libc::clockid_t) -> i128 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid output pointer; the clocks exist on every Linux.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    i128::from(ts.tv_sec) * 1_000_000_000 + i128::from(ts.tv_nsec)
}

impl Backend for ComediBackend {
    fn name(&self) -> &str {
        &self.name
    }

    fn channels(&self) -> ChannelCounts {
        ChannelCounts {
            outputs: self.info.outputs.len(),
            inputs: self.info.inputs.len(),
        }
    }

    fn cycle(&mut self, outputs: &[f64], inputs: &mut [f64]) -> Result<CycleStamp, BackendError> {
        let counts = self.channels();
        if outputs.len() != counts.outputs || inputs.len() != counts.inputs {
            return Err(BackendError::Device(format!(
                "{}: cycle with {} outputs and {} inputs, configured for {} and {}",
                self.name,
                outputs.len(),
                inputs.len(),
                counts.outputs,
                counts.inputs
            )));
        }
        for (i, &v) in outputs.iter().enumerate() {
            match self.info.outputs[i].1.to_raw(v) {
                Some(raw) => self.cycle.data.set(self.ao_at + i, raw),
                None => {
                    let _ = self.write_safe();
                    return Err(BackendError::Device(format!(
                        "{}: output {i} asked for {v} V; outputs driven safe",
                        self.name
                    )));
                }
            }
        }
        // INSN_GTOD is CLOCK_REALTIME in µs; the contract wants CLOCK_MONOTONIC. Only the
        // GTOD's distance from a realtime reading taken just before the call is used, added
        // to the monotonic reading taken with it, so a realtime step between cycles cannot
        // move the stamp; the result is kept inside the call (vDSO reads, no syscall).
        let mono_before = clock_ns(libc::CLOCK_MONOTONIC);
        let real_before = clock_ns(libc::CLOCK_REALTIME);
        self.cycle.run(&self.dev)?;
        let mono_after = clock_ns(libc::CLOCK_MONOTONIC);
        let sec = i128::from(self.cycle.data.get(self.gtod_at));
        let usec = i128::from(self.cycle.data.get(self.gtod_at + 1));
        let estimate = mono_before + (sec * 1_000_000_000 + usec * 1_000 - real_before);
        // GTOD truncates to whole µs: up to 1 µs early is normal, not a disagreement.
        if estimate < mono_before - 1_000 || estimate > mono_after {
            self.stamps_clamped += 1;
        }
        let sampled = estimate.clamp(mono_before, mono_after.max(mono_before));
        let stamp = CycleStamp {
            sampled_ns: sampled.clamp(0, i128::from(u64::MAX)) as u64,
            card_cycle: 0,
        };
        let mut oor = None;
        for (i, slot) in inputs.iter_mut().enumerate() {
            let raw = self.cycle.data.get(self.ai_at + i);
            match self.info.inputs[i].1.to_volts(raw) {
                Some(v) => *slot = v,
                None => {
                    *slot = f64::NAN;
                    oor.get_or_insert(i);
                }
            }
        }
        match oor {
            Some(channel) => Err(BackendError::OutOfRange { channel }),
            None => Ok(stamp),
        }
    }

    fn write_safe(&mut self) -> Result<(), BackendError> {
        self.safe.run(&self.dev)
    }
}

impl Drop for ComediBackend {
    fn drop(&mut self) {
        let _ = self.write_safe();
        self.dev.unlock(self.info.ai_subdevice);
        if self.info.ao_subdevice != self.info.ai_subdevice {
            self.dev.unlock(self.info.ao_subdevice);
        }
    }
}

impl std::fmt::Display for DeviceInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "comedi {} ({} / {}): AO subdevice {}",
            self.device, self.driver, self.board, self.ao_subdevice
        )?;
        for (ch, conv) in &self.outputs {
            write!(
                f,
                " ch{} [{}, {}] V {}",
                ch.channel, ch.range.min, ch.range.max, conv.source
            )?;
        }
        write!(f, "; AI subdevice {}", self.ai_subdevice)?;
        for (ch, conv) in &self.inputs {
            write!(
                f,
                " ch{} [{}, {}] V {}",
                ch.channel, ch.range.min, ch.range.max, conv.source
            )?;
        }
        Ok(())
    }
}
