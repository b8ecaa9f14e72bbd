//! The emulated board as Comedi describes it: an NI PXI-6259 (M series, driver `ni_pcimio`),
//! 16-bit analog inputs and outputs with the usual ranges, software calibrated, plus the
//! digital, calibration and memory subdevices such a board shows. Only synchronous
//! instructions are emulated (no asynchronous commands, so no `SDF_CMD`).

use microgrip_comedi_abi::*;

pub const DRIVER_NAME: &str = "ni_pcimio";
pub const BOARD_NAME: &str = "pxi-6259";
/// The comedi kernel interface version the emulation speaks (0.7.76).
pub const VERSION_CODE: u32 = version_code(0, 7, 76);

/// One range of a subdevice (physical units: volts unless `unit` says otherwise).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    pub min: f64,
    pub max: f64,
    pub unit: u32,
    pub external: bool,
}

impl Range {
    const fn bipolar(v: f64) -> Range {
        Range {
            min: -v,
            max: v,
            unit: UNIT_VOLT,
            external: false,
        }
    }

    /// As the kernel reports it (micro-units).
    pub fn krange(&self) -> ComediKrange {
        ComediKrange {
            min: (self.min * 1e6).round() as i32,
            max: (self.max * 1e6).round() as i32,
            flags: self.unit | if self.external { RF_EXTERNAL } else { 0 },
        }
    }
}

/// Analog input ranges of the 625x (+-10 V to +-0.1 V).
pub const AI_RANGES: [Range; 7] = [
    Range::bipolar(10.0),
    Range::bipolar(5.0),
    Range::bipolar(2.0),
    Range::bipolar(1.0),
    Range::bipolar(0.5),
    Range::bipolar(0.2),
    Range::bipolar(0.1),
];

/// Analog output ranges of the 625x: +-10 V, +-5 V, and the external reference.
pub const AO_RANGES: [Range; 3] = [
    Range::bipolar(10.0),
    Range::bipolar(5.0),
    Range {
        min: -10.0,
        max: 10.0,
        unit: UNIT_VOLT,
        external: true,
    },
];

const DIGITAL: [Range; 1] = [Range {
    min: 0.0,
    max: 1.0,
    unit: UNIT_VOLT,
    external: false,
}];

const UNKNOWN: [Range; 1] = [Range {
    min: 0.0,
    max: 1.0,
    unit: UNIT_NONE,
    external: false,
}];

/// One subdevice of the board.
#[derive(Clone, Copy, Debug)]
pub struct Subdevice {
    pub type_: u32,
    pub n_chan: u32,
    pub maxdata: u32,
    pub flags: u32,
    pub ranges: &'static [Range],
    pub insn_bits: u32,
}

pub const AI_SUBDEVICE: u32 = 0;
pub const AO_SUBDEVICE: u32 = 1;
/// A counter whose channel 0 counts the analog-input conversions, as an M-series counter
/// routed to the AI convert clock would: a host can tell the card's conversion rate from it.
pub const CONVERSION_COUNTER_SUBDEVICE: u32 = 6;

/// The subdevices, in order.
pub const SUBDEVICES: [Subdevice; 7] = [
    Subdevice {
        type_: COMEDI_SUBD_AI,
        n_chan: super::AI_CHANNELS,
        maxdata: 0xffff,
        flags: SDF_READABLE | SDF_DIFF | SDF_GROUND | SDF_COMMON | SDF_OTHER | SDF_SOFT_CALIBRATED,
        ranges: &AI_RANGES,
        insn_bits: COMEDI_UNSUPPORTED,
    },
    Subdevice {
        type_: COMEDI_SUBD_AO,
        n_chan: super::AO_CHANNELS,
        maxdata: 0xffff,
        flags: SDF_WRITABLE | SDF_GROUND | SDF_SOFT_CALIBRATED,
        ranges: &AO_RANGES,
        insn_bits: COMEDI_UNSUPPORTED,
    },
    Subdevice {
        type_: COMEDI_SUBD_DIO,
        n_chan: 32,
        maxdata: 1,
        flags: SDF_READABLE | SDF_WRITABLE,
        ranges: &DIGITAL,
        insn_bits: COMEDI_SUPPORTED,
    },
    Subdevice {
        type_: COMEDI_SUBD_UNUSED,
        n_chan: 0,
        maxdata: 0,
        flags: 0,
        ranges: &UNKNOWN,
        insn_bits: COMEDI_UNSUPPORTED,
    },
    Subdevice {
        type_: COMEDI_SUBD_CALIB,
        n_chan: 4,
        maxdata: 0xfff,
        flags: SDF_WRITABLE | SDF_INTERNAL,
        ranges: &UNKNOWN,
        insn_bits: COMEDI_UNSUPPORTED,
    },
    Subdevice {
        type_: COMEDI_SUBD_MEMORY,
        n_chan: 1024,
        maxdata: 0xff,
        flags: SDF_READABLE | SDF_INTERNAL,
        ranges: &UNKNOWN,
        insn_bits: COMEDI_UNSUPPORTED,
    },
    Subdevice {
        type_: COMEDI_SUBD_COUNTER,
        n_chan: 1,
        maxdata: 0xffff_ffff,
        flags: SDF_READABLE | SDF_LSAMPL,
        ranges: &UNKNOWN,
        insn_bits: COMEDI_UNSUPPORTED,
    },
];

/// The kernel's opaque range type of a subdevice: the subdevice index and the table length.
pub fn range_type(subdevice: u32) -> u32 {
    (subdevice << 16) | SUBDEVICES[subdevice as usize].ranges.len() as u32
}

/// The range table behind a range type, if it is one of ours.
pub fn ranges_of(range_type: u32) -> Option<&'static [Range]> {
    let s = SUBDEVICES.get((range_type >> 16) as usize)?;
    (range_length(range_type) as usize == s.ranges.len()).then_some(s.ranges)
}

/// The code a 16-bit converter produces for `v` in `r` (clipped), and back.
pub fn volts_to_code(r: &Range, maxdata: u32, v: f64) -> u32 {
    let x = ((v - r.min) / (r.max - r.min) * maxdata as f64).round();
    x.clamp(0.0, maxdata as f64) as u32
}

pub fn code_to_volts(r: &Range, maxdata: u32, code: u32) -> f64 {
    r.min + (r.max - r.min) * code.min(maxdata) as f64 / maxdata as f64
}
