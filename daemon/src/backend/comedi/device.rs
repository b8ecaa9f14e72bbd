//! What a Comedi device offers (read through libcomedi at start), and the configuration
//! resolved against it: subdevice types, channels, ranges, references. Every mismatch names the
//! config field, what the device has and what was asked.

use super::lib::Handle;
use crate::backend::Mismatch;
use microgrip_comedi_abi::*;
use microgrip_config::{ChannelsSpec, RangeSelect};
use std::fmt::Write as _;

#[derive(Clone, Debug, PartialEq)]
pub struct SubdeviceInfo {
    pub index: u32,
    pub type_: u32,
    pub flags: u32,
    pub n_chan: u32,
    /// Of channel 0 (see `SDF_MAXDATA` for per-channel values).
    pub maxdata: u32,
    /// Of channel 0 (see `SDF_RANGETYPE`).
    pub ranges: Vec<ComediRange>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct DeviceInfo {
    pub path: String,
    pub driver: String,
    pub board: String,
    pub version_code: u32,
    pub subdevices: Vec<SubdeviceInfo>,
    /// Where `comedi_soft_calibrate` writes this board's calibration, and whether it exists.
    pub default_calibration: Option<(String, bool)>,
}

impl DeviceInfo {
    pub fn read(h: &Handle, path: &str) -> DeviceInfo {
        let n = h.n_subdevices().max(0) as u32;
        let subdevices = (0..n)
            .map(|s| {
                let (type_, flags, n_chan, maxdata) = h.subdevice(s);
                SubdeviceInfo {
                    index: s,
                    type_: type_.max(0) as u32,
                    flags: flags as u32,
                    n_chan: n_chan.max(0) as u32,
                    maxdata,
                    ranges: if n_chan > 0 {
                        h.ranges(s, 0)
                    } else {
                        Vec::new()
                    },
                }
            })
            .collect::<Vec<_>>();
        let soft = subdevices
            .iter()
            .any(|s| s.flags & SDF_SOFT_CALIBRATED != 0);
        let default_calibration = soft.then(|| {
            let path = h.default_calibration_path();
            let exists = std::path::Path::new(&path).is_file();
            (path, exists)
        });
        DeviceInfo {
            path: path.to_string(),
            driver: h.driver_name(),
            board: h.board_name(),
            version_code: h.version_code(),
            subdevices,
            default_calibration,
        }
    }

    /// A listing in the manner of `comedi_board_info`.
    pub fn describe(&self) -> String {
        let v = self.version_code;
        let mut s = format!(
            "device {}: driver {}, board {}, comedi {}.{}.{}, {} subdevices\n",
            self.path,
            self.driver,
            self.board,
            v >> 16,
            (v >> 8) & 0xff,
            v & 0xff,
            self.subdevices.len()
        );
        for sd in &self.subdevices {
            let _ = write!(
                s,
                "  subdevice {}: {}",
                sd.index,
                subdevice_type_name(sd.type_)
            );
            if sd.type_ == COMEDI_SUBD_UNUSED {
                s.push('\n');
                continue;
            }
            let _ = writeln!(
                s,
                ", {} channels, maxdata {}, flags {}",
                sd.n_chan,
                sd.maxdata,
                flag_names(sd.flags)
            );
            if matches!(sd.type_, COMEDI_SUBD_AI | COMEDI_SUBD_AO) {
                let _ = writeln!(s, "    ranges: {}", ranges_text(&sd.ranges));
            }
        }
        match &self.default_calibration {
            None => {
                s.push_str("calibration: hardware (or none): the range table's linear conversion\n")
            }
            Some((p, true)) => {
                let _ = writeln!(s, "calibration: software; calibration file {p} (present)");
            }
            Some((p, false)) => {
                let _ = writeln!(
                    s,
                    "calibration: software; no calibration file at {p} (run comedi_soft_calibrate, or configure calibration: Linear)"
                );
            }
        }
        s
    }
}

pub fn flag_names(f: u32) -> String {
    let names = [
        (SDF_READABLE, "readable"),
        (SDF_WRITABLE, "writable"),
        (SDF_INTERNAL, "internal"),
        (SDF_GROUND, "ground"),
        (SDF_COMMON, "common"),
        (SDF_DIFF, "diff"),
        (SDF_OTHER, "other"),
        (SDF_CMD, "cmd"),
        (SDF_SOFT_CALIBRATED, "soft-calibrated"),
        (SDF_LSAMPL, "lsampl"),
    ];
    let v: Vec<&str> = names
        .iter()
        .filter(|(b, _)| f & b != 0)
        .map(|(_, n)| *n)
        .collect();
    if v.is_empty() {
        "none".into()
    } else {
        v.join("|")
    }
}

fn unit(u: u32) -> &'static str {
    match u {
        UNIT_VOLT => "V",
        UNIT_MA => "mA",
        _ => "(no unit)",
    }
}

/// Volts as a person writes them (the kernel's micro-volts make 0.19999999999999998 of 0.2).
fn v(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}

pub fn ranges_text(r: &[ComediRange]) -> String {
    r.iter()
        .enumerate()
        .map(|(i, r)| {
            let ext = if r.unit & RF_EXTERNAL != 0 {
                " (external reference)"
            } else {
                ""
            };
            format!(
                "{i} [{}, {}] {}{ext}",
                v(r.min),
                v(r.max),
                unit(r.unit & 0xff)
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}

fn aref_name(a: u32) -> &'static str {
    match a {
        AREF_GROUND => "ground",
        AREF_COMMON => "common",
        AREF_DIFF => "diff",
        _ => "other",
    }
}

fn aref_flag(a: u32) -> u32 {
    match a {
        AREF_GROUND => SDF_GROUND,
        AREF_COMMON => SDF_COMMON,
        AREF_DIFF => SDF_DIFF,
        _ => SDF_OTHER,
    }
}

/// One side (inputs or outputs) resolved against the device.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResolvedChannels {
    pub subdevice: u32,
    pub channels: [u32; 2],
    pub range: [u32; 2],
    pub aref: u32,
    pub maxdata: [u32; 2],
    /// The range's window per arm (V).
    pub window_v: [(f64, f64); 2],
    pub soft_calibrated: bool,
}

/// Resolves one side of the configuration; every check is reported (probe prints them all), and
/// the resolution exists only when all pass.
pub fn resolve(
    h: &Handle,
    info: &DeviceInfo,
    spec: &ChannelsSpec,
    want_type: u32,
) -> (Vec<Result<String, Mismatch>>, Option<ResolvedChannels>) {
    let mut checks = Vec::new();
    let f = |name: &str| format!("{}.{name}", spec.field);
    let Some(sd) = info.subdevices.get(spec.subdevice as usize) else {
        checks.push(Err(Mismatch {
            field: f("subdevice"),
            device_has: format!(
                "{} subdevices (0 to {})",
                info.subdevices.len(),
                info.subdevices.len().saturating_sub(1)
            ),
            asked: format!("subdevice {}", spec.subdevice),
        }));
        return (checks, None);
    };
    if sd.type_ != want_type {
        checks.push(Err(Mismatch {
            field: f("subdevice"),
            device_has: format!(
                "subdevice {} of type {}",
                sd.index,
                subdevice_type_name(sd.type_)
            ),
            asked: format!("an {} subdevice", subdevice_type_name(want_type)),
        }));
        return (checks, None);
    }
    checks.push(Ok(format!(
        "{}: subdevice {} is an {}",
        f("subdevice"),
        sd.index,
        subdevice_type_name(sd.type_)
    )));
    let mut ok = true;
    let mut range = [0u32; 2];
    let mut window_v = [(0.0, 0.0); 2];
    let mut maxdata = [0u32; 2];
    for (i, (arm, ch)) in [
        ("left_channel", spec.channels[0]),
        ("right_channel", spec.channels[1]),
    ]
    .into_iter()
    .enumerate()
    {
        if ch >= sd.n_chan {
            checks.push(Err(Mismatch {
                field: f(arm),
                device_has: format!(
                    "{} channels (0 to {}) on subdevice {}",
                    sd.n_chan,
                    sd.n_chan.saturating_sub(1),
                    sd.index
                ),
                asked: format!("channel {ch}"),
            }));
            ok = false;
            continue;
        }
        let table = h.ranges(sd.index, ch);
        let chosen = match spec.range {
            RangeSelect::Index(r) => (r < table.len() as u32).then_some(r),
            RangeSelect::Volts(lo, hi) => table
                .iter()
                .enumerate()
                // External-reference ranges depend on a signal we do not know.
                .filter(|(_, r)| r.unit & 0xff == UNIT_VOLT && r.unit & RF_EXTERNAL == 0)
                .filter(|(_, r)| r.min <= lo + 1e-9 && r.max >= hi - 1e-9)
                .min_by(|a, b| (a.1.max - a.1.min).total_cmp(&(b.1.max - b.1.min)))
                .map(|(k, _)| k as u32),
        };
        match chosen {
            Some(r) => {
                let rr = table[r as usize];
                range[i] = r;
                window_v[i] = (v(rr.min), v(rr.max));
                maxdata[i] = h.maxdata(sd.index, ch);
                checks.push(Ok(format!(
                    "{}: channel {ch}, range {r} [{}, {}] V, maxdata {}",
                    f(arm),
                    v(rr.min),
                    v(rr.max),
                    maxdata[i]
                )));
            }
            None => {
                checks.push(Err(Mismatch {
                    field: f("range"),
                    device_has: format!(
                        "ranges {} on subdevice {} channel {ch}",
                        ranges_text(&table),
                        sd.index
                    ),
                    asked: match spec.range {
                        RangeSelect::Index(r) => format!("range index {r}"),
                        RangeSelect::Volts(lo, hi) => {
                            format!("a voltage range containing [{lo}, {hi}] V")
                        }
                    },
                }));
                ok = false;
            }
        }
    }
    if sd.flags & aref_flag(spec.aref) == 0 {
        checks.push(Err(Mismatch {
            field: f("aref"),
            device_has: format!(
                "subdevice {} with references {}",
                sd.index,
                flag_names(sd.flags & (SDF_GROUND | SDF_COMMON | SDF_DIFF | SDF_OTHER))
            ),
            asked: format!("aref {}", aref_name(spec.aref)),
        }));
        ok = false;
    } else {
        checks.push(Ok(format!(
            "{}: {} is supported",
            f("aref"),
            aref_name(spec.aref)
        )));
    }
    let resolved = ok.then_some(ResolvedChannels {
        subdevice: sd.index,
        channels: spec.channels,
        range,
        aref: spec.aref,
        maxdata,
        window_v,
        soft_calibrated: sd.flags & SDF_SOFT_CALIBRATED != 0,
    });
    (checks, resolved)
}
