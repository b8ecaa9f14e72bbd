//! The Comedi ABI of `comedi.h` (comedilib 0.11 / the kernel's comedi 0.7.76 interface):
//! `#[repr(C)]` mirrors of the ioctl structures and the constants both sides use. The daemon's
//! Comedi backend uses the library side (instructions); the emulated card's interposer answers
//! the kernel side (device, subdevice, channel and range information, instruction lists).
//! `comedi-abi/tests/comedi_abi.rs` compiles a C program against the real header and checks every
//! size, offset and ioctl number here. Its own crate, so that the backend does not import the
//! emulated card.

#![no_std]

use core::ffi::{c_char, c_int, c_uint, c_void};

/// Rounds to the nearest integer (ties to even) for |x| < 2^51 with two additions: a volt
/// value's converter code, on the card (`microgrip-plant-sim`'s converters) and in the backend
/// that writes it. Without SSE4.1, `f64::round` is a libm call, which would dominate the sensor
/// model's cost.
#[inline(always)]
pub fn round_half_even(x: f64) -> f64 {
    const MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52
    (x + MAGIC) - MAGIC
}

pub type Lsampl = c_uint;

pub const COMEDI_NAMELEN: usize = 20;

#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ComediDevinfo {
    pub version_code: c_uint,
    pub n_subdevs: c_uint,
    pub driver_name: [c_char; COMEDI_NAMELEN],
    pub board_name: [c_char; COMEDI_NAMELEN],
    pub read_subdevice: c_int,
    pub write_subdevice: c_int,
    pub unused: [c_int; 30],
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct ComediSubdinfo {
    pub type_: c_uint,
    pub n_chan: c_uint,
    pub subd_flags: c_uint,
    pub timer_type: c_uint,
    pub len_chanlist: c_uint,
    pub maxdata: Lsampl,
    pub flags: c_uint,
    pub range_type: c_uint,
    pub settling_time_0: c_uint,
    pub insn_bits_support: c_uint,
    pub unused: [c_uint; 8],
}

#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ComediChaninfo {
    pub subdev: c_uint,
    pub maxdata_list: *mut Lsampl,
    pub flaglist: *mut c_uint,
    pub rangelist: *mut c_uint,
    pub unused: [c_uint; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ComediRangeinfo {
    pub range_type: c_uint,
    pub range_ptr: *mut c_void,
}

/// A range as the kernel reports it: microvolts (or micro-units) and flags (unit, external).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ComediKrange {
    pub min: c_int,
    pub max: c_int,
    pub flags: c_uint,
}

#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ComediInsn {
    pub insn: c_uint,
    pub n: c_uint,
    pub data: *mut Lsampl,
    pub subdev: c_uint,
    pub chanspec: c_uint,
    pub unused: [c_uint; 3],
}

#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ComediInsnlist {
    pub n_insns: c_uint,
    pub insns: *mut ComediInsn,
}

/// comedilib's `comedi_range` (library side: volts as doubles).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ComediRange {
    pub min: f64,
    pub max: f64,
    pub unit: c_uint,
}

pub const COMEDI_MAX_NUM_POLYNOMIAL_COEFFICIENTS: usize = 4;

/// comedilib's `comedi_polynomial_t`: physical = sum c[i] (x - origin)^i, i <= order.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ComediPolynomial {
    pub coefficients: [f64; COMEDI_MAX_NUM_POLYNOMIAL_COEFFICIENTS],
    pub expansion_origin: f64,
    pub order: c_uint,
}

impl ComediPolynomial {
    /// Evaluates the polynomial (Horner, allocation-free), as comedilib's `apply_polynomial`.
    #[inline(always)]
    pub fn eval(&self, x: f64) -> f64 {
        let t = x - self.expansion_origin;
        let n = (self.order as usize).min(COMEDI_MAX_NUM_POLYNOMIAL_COEFFICIENTS - 1);
        let mut acc = 0.0;
        let mut i = n + 1;
        while i > 0 {
            i -= 1;
            acc = acc * t + self.coefficients[i];
        }
        acc
    }
}

pub const COMEDI_TO_PHYSICAL: c_uint = 0;
pub const COMEDI_FROM_PHYSICAL: c_uint = 1;

/// `CR_PACK(chan, rng, aref)`.
pub const fn cr_pack(chan: u32, range: u32, aref: u32) -> u32 {
    ((aref & 0x3) << 24) | ((range & 0xff) << 16) | (chan & 0xffff)
}
pub const fn cr_chan(a: u32) -> u32 {
    a & 0xffff
}
pub const fn cr_range(a: u32) -> u32 {
    (a >> 16) & 0xff
}
pub const fn cr_aref(a: u32) -> u32 {
    (a >> 24) & 0x03
}

pub const AREF_GROUND: u32 = 0;
pub const AREF_COMMON: u32 = 1;
pub const AREF_DIFF: u32 = 2;
pub const AREF_OTHER: u32 = 3;

pub const INSN_MASK_WRITE: u32 = 0x0800_0000;
pub const INSN_MASK_READ: u32 = 0x0400_0000;
pub const INSN_MASK_SPECIAL: u32 = 0x0200_0000;
pub const INSN_READ: u32 = INSN_MASK_READ;
pub const INSN_WRITE: u32 = 1 | INSN_MASK_WRITE;
pub const INSN_BITS: u32 = 2 | INSN_MASK_READ | INSN_MASK_WRITE;
pub const INSN_CONFIG: u32 = 3 | INSN_MASK_READ | INSN_MASK_WRITE;
pub const INSN_GTOD: u32 = 4 | INSN_MASK_READ | INSN_MASK_SPECIAL;

pub const SDF_BUSY: u32 = 0x0001;
pub const SDF_MAXDATA: u32 = 0x0010;
pub const SDF_FLAGS: u32 = 0x0020;
pub const SDF_RANGETYPE: u32 = 0x0040;
pub const SDF_CMD: u32 = 0x1000;
pub const SDF_SOFT_CALIBRATED: u32 = 0x2000;
pub const SDF_READABLE: u32 = 0x0001_0000;
pub const SDF_WRITABLE: u32 = 0x0002_0000;
pub const SDF_INTERNAL: u32 = 0x0004_0000;
pub const SDF_GROUND: u32 = 0x0010_0000;
pub const SDF_COMMON: u32 = 0x0020_0000;
pub const SDF_DIFF: u32 = 0x0040_0000;
pub const SDF_OTHER: u32 = 0x0080_0000;
pub const SDF_LSAMPL: u32 = 0x1000_0000;

pub const COMEDI_SUBD_UNUSED: u32 = 0;
pub const COMEDI_SUBD_AI: u32 = 1;
pub const COMEDI_SUBD_AO: u32 = 2;
pub const COMEDI_SUBD_DI: u32 = 3;
pub const COMEDI_SUBD_DO: u32 = 4;
pub const COMEDI_SUBD_DIO: u32 = 5;
pub const COMEDI_SUBD_COUNTER: u32 = 6;
pub const COMEDI_SUBD_TIMER: u32 = 7;
pub const COMEDI_SUBD_MEMORY: u32 = 8;
pub const COMEDI_SUBD_CALIB: u32 = 9;

/// Subdevice type names, as `comedi_board_info` prints them.
pub fn subdevice_type_name(t: u32) -> &'static str {
    match t {
        COMEDI_SUBD_UNUSED => "unused",
        COMEDI_SUBD_AI => "analog input",
        COMEDI_SUBD_AO => "analog output",
        COMEDI_SUBD_DI => "digital input",
        COMEDI_SUBD_DO => "digital output",
        COMEDI_SUBD_DIO => "digital I/O",
        COMEDI_SUBD_COUNTER => "counter",
        COMEDI_SUBD_TIMER => "timer",
        COMEDI_SUBD_MEMORY => "memory",
        COMEDI_SUBD_CALIB => "calibration",
        _ => "other",
    }
}

pub const COMEDI_SUPPORTED: u32 = 1;
pub const COMEDI_UNSUPPORTED: u32 = 2;

pub const UNIT_VOLT: u32 = 0;
pub const UNIT_MA: u32 = 1;
pub const UNIT_NONE: u32 = 2;
pub const RF_EXTERNAL: u32 = 0x100;

/// `RANGE_LENGTH(range_type)`.
pub const fn range_length(range_type: u32) -> u32 {
    range_type & 0xffff
}

/// `COMEDI_VERSION_CODE(a, b, c)`.
pub const fn version_code(a: u32, b: u32, c: u32) -> u32 {
    (a << 16) | (b << 8) | c
}

const IOC_READ: u32 = 2;
const CIO: u32 = b'd' as u32;

const fn ior(nr: u32, size: usize) -> u32 {
    (IOC_READ << 30) | ((size as u32) << 16) | (CIO << 8) | nr
}
const fn io(nr: u32) -> u32 {
    (CIO << 8) | nr
}

pub const COMEDI_DEVINFO: u32 = ior(1, core::mem::size_of::<ComediDevinfo>());
pub const COMEDI_SUBDINFO: u32 = ior(2, core::mem::size_of::<ComediSubdinfo>());
pub const COMEDI_CHANINFO: u32 = ior(3, core::mem::size_of::<ComediChaninfo>());
pub const COMEDI_LOCK: u32 = io(5);
pub const COMEDI_UNLOCK: u32 = io(6);
pub const COMEDI_CANCEL: u32 = io(7);
pub const COMEDI_RANGEINFO: u32 = ior(8, core::mem::size_of::<ComediRangeinfo>());
pub const COMEDI_INSNLIST: u32 = ior(11, core::mem::size_of::<ComediInsnlist>());
pub const COMEDI_INSN: u32 = ior(12, core::mem::size_of::<ComediInsn>());
pub const COMEDI_POLL: u32 = io(15);

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    #[test]
    fn magic_rounding_matches_round_half_even() {
        for x in [
            -2.5f64,
            -1.5,
            -0.5,
            0.4,
            0.5,
            0.6,
            1.5,
            2.5,
            12345.49,
            -99999.51,
            1e9 + 0.5,
        ] {
            let want = x.round_ties_even();
            assert_eq!(round_half_even(x), want, "{x}");
        }
    }
}
