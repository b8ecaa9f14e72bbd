//! A DAQ card through Comedi: both inputs and both outputs of a tick in one instruction list
//! (one `ioctl`), with the conversions between codes and volts done here from the polynomials
//! libcomedi gives at start (its soft calibration or the range table's linear conversion), so the
//! tick allocates nothing and calls the library once.

pub mod device;
pub mod lib;
pub mod owner;

pub use owner::{OpenOptions, Ownership};

use super::{Backend, BackendClock, IoError, IoOp, IoRanges, Mismatch, OpenError, fit_checks};
use device::{DeviceInfo, ResolvedChannels, resolve};
use lib::{Comedilib, Device, Handle};
use microgrip_comedi_abi::*;
use microgrip_config::{CalibrationSpec, ComediSpec, GripperSpec, SafetySpec};
use microgrip_wire::Arm;
use std::ffi::CString;

/// The instruction list's order: outputs first (they take effect at the tick's edge), then
/// inputs.
const AO_LEFT: usize = 0;
const AO_RIGHT: usize = 1;
const AI_LEFT: usize = 2;
const AI_RIGHT: usize = 3;

pub struct ComediBackend {
    lib: &'static Comedilib,
    dev: Device,
    device: String,
    /// Boxed so the raw pointers of the instruction list stay valid when the backend moves.
    insns: Box<[ComediInsn; 4]>,
    data: Box<[Lsampl; 4]>,
    list: ComediInsnlist,
    ai_to_v: [ComediPolynomial; 2],
    ao_from_v: [ComediPolynomial; 2],
    ao_maxdata: [f64; 2],
    ranges: IoRanges,
    locked: Vec<u32>,
    closed: bool,
}

/// A probe of the configured device: what it offers and every check of the config against it.
pub struct Probe {
    pub info: DeviceInfo,
    pub checks: Vec<Result<String, Mismatch>>,
    /// The process that owns the card now, if one does (pid, name).
    pub owner: Option<(u32, String)>,
}

impl Probe {
    pub fn fits(&self) -> bool {
        self.checks.iter().all(|c| c.is_ok())
    }
}

fn open_device(lib: &Comedilib, path: &str) -> Result<Device, OpenError> {
    let c = CString::new(path).map_err(|_| OpenError::Device {
        device: path.into(),
        source: std::io::Error::from(std::io::ErrorKind::InvalidInput),
    })?;
    // SAFETY: comedi_open with a valid C string; NULL on failure (checked).
    let dev = unsafe { (lib.open)(c.as_ptr()) };
    if dev.is_null() {
        return Err(OpenError::Device {
            device: path.into(),
            source: std::io::Error::from_raw_os_error(lib.last_errno()),
        });
    }
    Ok(dev)
}

/// Every check, and both sides resolved when all passed.
type Checked = (
    Vec<Result<String, Mismatch>>,
    Option<(ResolvedChannels, ResolvedChannels)>,
);

fn all_checks(
    h: &Handle,
    info: &DeviceInfo,
    spec: &ComediSpec,
    gripper: &GripperSpec,
    safety: &SafetySpec,
) -> Checked {
    let (mut checks, ai) = resolve(h, info, &spec.analog_input, COMEDI_SUBD_AI);
    let (ao_checks, ao) = resolve(h, info, &spec.analog_output, COMEDI_SUBD_AO);
    checks.extend(ao_checks);
    let (Some(ai), Some(ao)) = (ai, ao) else {
        return (checks, None);
    };
    let ranges = IoRanges {
        input_v: ai.window_v,
        output_v: ao.window_v,
    };
    checks.extend(fit_checks(
        gripper,
        safety,
        &ranges,
        |i| {
            format!(
                "analog output range {} (subdevice {}, channel {})",
                ao.range[i], ao.subdevice, ao.channels[i]
            )
        },
        |i| {
            format!(
                "analog input range {} (subdevice {}, channel {})",
                ai.range[i], ai.subdevice, ai.channels[i]
            )
        },
    ));
    let ok = checks.iter().all(|c| c.is_ok());
    (checks, ok.then_some((ai, ao)))
}

/// Opens the configured device and reports what it offers and whether the config fits
/// (`microgripd probe`).
pub fn probe(
    spec: &ComediSpec,
    gripper: &GripperSpec,
    safety: &SafetySpec,
) -> Result<Probe, OpenError> {
    let lib = Comedilib::get()?;
    let dev = open_device(lib, &spec.device)?;
    // SAFETY: `dev` was just opened and is closed only at the end of this function.
    let h = unsafe { Handle::new(lib, dev) };
    let info = DeviceInfo::read(&h, &spec.device);
    let (mut checks, resolved) = all_checks(&h, &info, spec, gripper, safety);
    checks.push(owner::check_clock(
        &h,
        spec.conversion_clock,
        spec.loop_rate_hz,
    ));
    if let Some((ai, ao)) = resolved {
        match converters(&h, &info, spec, &ai, &ao) {
            Ok((_, _, how)) => checks.push(Ok(format!("calibration: {how}"))),
            Err(OpenError::Calibration { reason, .. }) => checks.push(Err(Mismatch {
                field: "backend.Comedi.calibration".into(),
                device_has: reason,
                asked: format!("{:?}", spec.calibration),
            })),
            Err(e) => checks.push(Err(Mismatch {
                field: "backend.Comedi.calibration".into(),
                device_has: e.to_string(),
                asked: format!("{:?}", spec.calibration),
            })),
        }
    }
    let owner = owner::lock_holder(h.fd());
    // SAFETY: dev is open and not used after this.
    unsafe { (lib.close)(dev) };
    Ok(Probe {
        info,
        checks,
        owner,
    })
}

/// A loaded soft-calibration file, freed on drop.
struct CalibrationFile<'a> {
    lib: &'a Comedilib,
    p: lib::Calibration,
}

impl Drop for CalibrationFile<'_> {
    fn drop(&mut self) {
        // SAFETY: p came from comedi_parse_calibration_file and is freed once.
        unsafe { (self.lib.cleanup_calibration)(self.p) };
    }
}

/// The code<->volt polynomials of both sides, and how they were obtained.
fn converters(
    h: &Handle,
    info: &DeviceInfo,
    spec: &ComediSpec,
    ai: &ResolvedChannels,
    ao: &ResolvedChannels,
) -> Result<([ComediPolynomial; 2], [ComediPolynomial; 2], String), OpenError> {
    let (lib, dev) = (h.lib, h.raw());
    let cal_err = |reason: String| OpenError::Calibration {
        device: spec.device.clone(),
        reason,
    };
    let file = match &spec.calibration {
        CalibrationSpec::Linear => None,
        CalibrationSpec::File(p) => Some(p.clone()),
        CalibrationSpec::Auto => {
            if ai.soft_calibrated || ao.soft_calibrated {
                match &info.default_calibration {
                    Some((p, true)) => Some(p.clone()),
                    Some((p, false)) => {
                        return Err(cal_err(format!(
                            "the board is soft-calibrated but there is no calibration file at {p}: run `comedi_soft_calibrate -f {}` once, or configure `calibration: File(..)` or `calibration: Linear` (uncalibrated)",
                            spec.device
                        )));
                    }
                    None => {
                        return Err(cal_err(
                            "the board is soft-calibrated but libcomedi names no calibration file"
                                .into(),
                        ));
                    }
                }
            } else {
                None
            }
        }
    };
    let parsed = match &file {
        None => None,
        Some(p) => {
            let c = CString::new(p.as_str()).map_err(|_| cal_err(format!("bad path {p:?}")))?;
            // SAFETY: a valid C path; NULL on failure (checked).
            let cal = unsafe { (lib.parse_calibration_file)(c.as_ptr()) };
            if cal.is_null() {
                return Err(cal_err(format!("cannot read the calibration file {p}")));
            }
            Some(CalibrationFile { lib, p: cal })
        }
    };
    let get =
        |side: &ResolvedChannels, i: usize, dir: u32| -> Result<ComediPolynomial, OpenError> {
            let mut poly = ComediPolynomial::default();
            let r = match &parsed {
                // SAFETY: open device, resolved subdevice/channel/range; `poly` is a valid out
                // pointer; returns < 0 when the conversion is unavailable (checked).
                None => unsafe {
                    (lib.get_hardcal_converter)(
                        dev,
                        side.subdevice,
                        side.channels[i],
                        side.range[i],
                        dir,
                        &mut poly,
                    )
                },
                // SAFETY: as above, with a live parsed calibration.
                Some(c) => unsafe {
                    (lib.get_softcal_converter)(
                        side.subdevice,
                        side.channels[i],
                        side.range[i],
                        dir,
                        c.p,
                        &mut poly,
                    )
                },
            };
            if r < 0 {
                return Err(cal_err(format!(
                    "no {} conversion for subdevice {} channel {} range {}{}",
                    if dir == COMEDI_TO_PHYSICAL {
                        "code-to-volts"
                    } else {
                        "volts-to-code"
                    },
                    side.subdevice,
                    side.channels[i],
                    side.range[i],
                    file.as_ref()
                        .map(|p| format!(" in {p}"))
                        .unwrap_or_default()
                )));
            }
            Ok(poly)
        };
    let ai_to_v = [
        get(ai, 0, COMEDI_TO_PHYSICAL)?,
        get(ai, 1, COMEDI_TO_PHYSICAL)?,
    ];
    let ao_from_v = [
        get(ao, 0, COMEDI_FROM_PHYSICAL)?,
        get(ao, 1, COMEDI_FROM_PHYSICAL)?,
    ];
    let how = match file {
        None => "the range table's linear conversion".to_string(),
        Some(p) => format!("soft calibration from {p}"),
    };
    Ok((ai_to_v, ao_from_v, how))
}

impl ComediBackend {
    pub fn open(
        spec: &ComediSpec,
        gripper: &GripperSpec,
        safety: &SafetySpec,
        options: OpenOptions,
    ) -> Result<ComediBackend, OpenError> {
        let ownership = options.ownership;
        let lib = Comedilib::get()?;
        let dev = open_device(lib, &spec.device)?;
        let close = |e: OpenError| {
            // SAFETY: dev is open and dropped with the error.
            unsafe { (lib.close)(dev) };
            e
        };
        // SAFETY: `dev` was just opened; it is closed by `close` or, on an error here, by the
        // `close` closure above.
        let h = unsafe { Handle::new(lib, dev) };
        // The card's owner first: nothing of another owner's card is touched.
        if ownership == Ownership::Exclusive {
            owner::take(&h, &spec.device).map_err(close)?;
        }
        let info = DeviceInfo::read(&h, &spec.device);
        let (checks, resolved) = all_checks(&h, &info, spec, gripper, safety);
        let Some((ai, ao)) = resolved else {
            let mismatch = checks
                .into_iter()
                .find_map(|c| c.err())
                .expect("a failed check");
            return Err(close(OpenError::Mismatch {
                device: spec.device.clone(),
                mismatch,
            }));
        };
        let (ai_to_v, ao_from_v, _) = converters(&h, &info, spec, &ai, &ao).map_err(close)?;
        let mut locked = Vec::new();
        let subdevices: &[u32] = match ownership {
            Ownership::Exclusive => &[ai.subdevice, ao.subdevice],
            Ownership::Force => &[],
        };
        for &s in subdevices {
            if locked.contains(&s) {
                continue;
            }
            // SAFETY: open device, valid subdevice.
            if unsafe { (lib.lock)(dev, s) } < 0 {
                let errno = lib.last_errno();
                for l in &locked {
                    // SAFETY: as above, releasing what we took.
                    unsafe { (lib.unlock)(dev, *l) };
                }
                return Err(close(OpenError::Device {
                    device: spec.device.clone(),
                    source: std::io::Error::other(format!(
                        "cannot lock subdevice {s} ({}): another process uses it",
                        lib.error_text(errno)
                    )),
                }));
            }
            locked.push(s);
        }
        let mut data = Box::new([0 as Lsampl; 4]);
        let d = data.as_mut_ptr();
        let insn = |insn: u32, side: &ResolvedChannels, i: usize, slot: usize| ComediInsn {
            insn,
            n: 1,
            // SAFETY: slot < 4: a pointer into the boxed data array, which lives as long as
            // the backend and never moves.
            data: unsafe { d.add(slot) },
            subdev: side.subdevice,
            chanspec: cr_pack(side.channels[i], side.range[i], side.aref),
            unused: [0; 3],
        };
        let mut insns = Box::new([
            insn(INSN_WRITE, &ao, 0, AO_LEFT),
            insn(INSN_WRITE, &ao, 1, AO_RIGHT),
            insn(INSN_READ, &ai, 0, AI_LEFT),
            insn(INSN_READ, &ai, 1, AI_RIGHT),
        ]);
        let list = ComediInsnlist {
            n_insns: 4,
            insns: insns.as_mut_ptr(),
        };
        let mut b = ComediBackend {
            lib,
            dev,
            device: spec.device.clone(),
            insns,
            data,
            list,
            ai_to_v,
            ao_from_v,
            ao_maxdata: [ao.maxdata[0] as f64, ao.maxdata[1] as f64],
            ranges: IoRanges {
                input_v: ai.window_v,
                output_v: ao.window_v,
            },
            locked,
            closed: false,
        };
        // Outputs to 0 V from the start; a device that cannot do one exchange is not usable.
        b.exchange([0.0, 0.0]).map_err(|source| OpenError::Io {
            device: spec.device.clone(),
            source,
        })?;
        // A device that works: does its conversion clock fit the loop? (`b` closes on error.)
        if options.check_clock {
            // SAFETY: b.dev is open until b is dropped.
            let h = unsafe { Handle::new(lib, b.dev) };
            owner::check_clock(&h, spec.conversion_clock, spec.loop_rate_hz).map_err(
                |mismatch| OpenError::Mismatch {
                    device: spec.device.clone(),
                    mismatch,
                },
            )?;
        }
        Ok(b)
    }

    pub fn device(&self) -> &str {
        &self.device
    }

    /// The output code for `v` volts: the calibration polynomial, rounded like libcomedi's
    /// `comedi_from_physical` (to nearest, ties to even) and clamped to the converter.
    #[inline(always)]
    fn code(&self, i: usize, v: f64) -> Lsampl {
        round_half_even(self.ao_from_v[i].eval(v)).clamp(0.0, self.ao_maxdata[i]) as Lsampl
    }

    /// After a failed list: which instruction fails on its own, and with which error (cold
    /// path: re-issues the instructions one by one; rewriting an output is harmless).
    #[cold]
    fn diagnose(&mut self, errno: i32) -> IoError {
        for k in 0..4 {
            let insn = &mut self.insns[k] as *mut ComediInsn;
            // SAFETY: a valid instruction of ours with its data pointer into `self.data`.
            let r = unsafe { (self.lib.do_insn)(self.dev, insn) };
            if r < 0 {
                return IoError {
                    op: if k < AI_LEFT { IoOp::Write } else { IoOp::Read },
                    arm: Some(if k % 2 == 0 { Arm::Left } else { Arm::Right }),
                    errno: self.lib.last_errno(),
                };
            }
        }
        IoError {
            op: IoOp::Read,
            arm: None,
            errno,
        }
    }
}

impl Backend for ComediBackend {
    fn name(&self) -> &'static str {
        "comedi"
    }

    fn clock(&self) -> BackendClock {
        BackendClock::Real
    }

    fn ranges(&self) -> IoRanges {
        self.ranges
    }

    #[inline]
    fn exchange(&mut self, dac_v: [f64; 2]) -> Result<[f64; 2], IoError> {
        self.data[AO_LEFT] = self.code(0, dac_v[0]);
        self.data[AO_RIGHT] = self.code(1, dac_v[1]);
        // SAFETY: `dev` is open (until close); `list` points at our four instructions, whose
        // data pointers point into `self.data`; all live in boxes owned by `self`.
        let r = unsafe { (self.lib.do_insnlist)(self.dev, &mut self.list) };
        if r != 4 {
            let errno = if r < 0 {
                self.lib.last_errno()
            } else {
                libc::EIO
            };
            return Err(self.diagnose(errno));
        }
        Ok([
            self.ai_to_v[0].eval(self.data[AI_LEFT] as f64),
            self.ai_to_v[1].eval(self.data[AI_RIGHT] as f64),
        ])
    }

    /// The outputs alone (the first two instructions of the list): a card whose inputs fail
    /// (a stale or torn conversion) is still parked.
    fn park(&mut self) -> Result<(), IoError> {
        if self.closed {
            return Ok(());
        }
        self.data[AO_LEFT] = self.code(0, 0.0);
        self.data[AO_RIGHT] = self.code(1, 0.0);
        let mut outputs = ComediInsnlist {
            n_insns: 2,
            insns: self.insns.as_mut_ptr(),
        };
        // SAFETY: as in `exchange`: the list's first two instructions, the outputs, with their
        // data in `self.data`.
        let r = unsafe { (self.lib.do_insnlist)(self.dev, &mut outputs) };
        if r != 2 {
            let errno = if r < 0 {
                self.lib.last_errno()
            } else {
                libc::EIO
            };
            return Err(IoError {
                op: IoOp::Write,
                arm: None,
                errno,
            });
        }
        Ok(())
    }

    fn close(&mut self) -> Result<(), IoError> {
        if self.closed {
            return Ok(());
        }
        let parked = self.park();
        for s in &self.locked {
            // SAFETY: open device; releasing our own locks.
            unsafe { (self.lib.unlock)(self.dev, *s) };
        }
        // SAFETY: the device is open and never used after this (closed = true).
        unsafe { (self.lib.close)(self.dev) };
        self.closed = true;
        parked
    }
}

impl Drop for ComediBackend {
    fn drop(&mut self) {
        let _ = self.close();
    }
}

// The backend owns its device handle exclusively; libcomedi has no thread affinity.
// SAFETY: the raw pointers are into boxes this value owns, and the comedi_t is used only
// through `&mut self`.
unsafe impl Send for ComediBackend {}
