//! Telemetry as MCAP (issue #20), the log format Foxglove, PlotJuggler and Rerun open: one
//! message per tick on each of three channels, `/left` and `/right` (`microgrip_msgs/msg/
//! ArmSample`) and `/gripper` (`microgrip_msgs/msg/GripperSample`), chunked, zstd-compressed,
//! with message indexes and a summary so that a viewer can seek.
//!
//! The encoding is ros2msg schemas with CDR messages, what the MCAP project recommends and what
//! ROS 2 tools (`ros2 bag`, `rmw_zenoh`'s users) read as they are: the schemas are plain text a
//! reader needs no layout for, and a viewer plots every field against the log time. One message
//! per tick rather than per batch: a viewer plots a field of consecutive messages as a time
//! series, not the elements of an array. The log time is the tick's own clock (the daemon's
//! CLOCK_MONOTONIC at the tick's wake-up, `time_ns`), so a missed period shows as a jump.
//!
//! Gaps are never silent: each message carries the missed periods and the lost ticks before it
//! (`GapTracker`), and a `recording` metadata record at the end (indexed in the summary) counts
//! them, with the lost ticks' ranges and whether the recording ended early.

use crate::gaps::GapTracker;
use microgrip_wire::{ArmSample, TelemetrySample, arm_flags, mode_name};
use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// The schema of `/left` and `/right`.
pub const ARM_SAMPLE_SCHEMA: &str = "\
# One arm of microgripd's control loop at one tick (docs/recording.md).
uint64 tick
float64 setpoint_um
float64 reference_um
float64 measured_um
float64 command_v
float64 feedforward_v
float64 adc_v
float64 dac_v
uint32 flags
bool limited_high
bool limited_low
bool sample_held
bool shaped
bool at_envelope
";

/// The schema of `/gripper`.
pub const GRIPPER_SAMPLE_SCHEMA: &str = "\
# The whole gripper at one tick of microgripd's control loop (docs/recording.md).
uint64 tick
# CLOCK_MONOTONIC of the tick's wake-up (ns), also the message's log time.
uint64 time_ns
# Periods the loop missed before this tick, and ticks this recording lost before it.
uint32 missed_before
uint32 lost_before
string mode
bool shaping
# The latched fault as microgripd says it, empty when there is none; then its codes.
string fault
uint8 fault_arm
uint16 fault_code
int32 fault_detail
float64 opening_um
float64 opening_setpoint_um
";

pub const ARM_SAMPLE_TYPE: &str = "microgrip_msgs/msg/ArmSample";
pub const GRIPPER_SAMPLE_TYPE: &str = "microgrip_msgs/msg/GripperSample";

/// At most this many lost ranges are listed in the `recording` metadata (their count is
/// always there).
const MAX_LISTED_GAPS: usize = 1000;

/// Little-endian CDR (the encapsulation ROS 2 writes), each primitive aligned to its size
/// from the end of the 4-byte encapsulation header.
struct Cdr<'a>(&'a mut Vec<u8>);

impl Cdr<'_> {
    fn start(buf: &mut Vec<u8>) -> Cdr<'_> {
        buf.clear();
        buf.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
        Cdr(buf)
    }

    fn align(&mut self, n: usize) {
        while !(self.0.len() - 4).is_multiple_of(n) {
            self.0.push(0);
        }
    }

    fn u64(&mut self, x: u64) {
        self.align(8);
        self.0.extend_from_slice(&x.to_le_bytes());
    }

    fn f64(&mut self, x: f64) {
        self.align(8);
        self.0.extend_from_slice(&x.to_le_bytes());
    }

    fn u32(&mut self, x: u32) {
        self.align(4);
        self.0.extend_from_slice(&x.to_le_bytes());
    }

    fn i32(&mut self, x: i32) {
        self.align(4);
        self.0.extend_from_slice(&x.to_le_bytes());
    }

    fn u16(&mut self, x: u16) {
        self.align(2);
        self.0.extend_from_slice(&x.to_le_bytes());
    }

    fn u8(&mut self, x: u8) {
        self.0.push(x);
    }

    fn bool(&mut self, x: bool) {
        self.0.push(x as u8);
    }

    /// Length with its terminating NUL, the bytes, the NUL.
    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.0.extend_from_slice(s.as_bytes());
        self.0.push(0);
    }
}

fn encode_arm(buf: &mut Vec<u8>, tick: u64, a: &ArmSample) {
    let mut c = Cdr::start(buf);
    c.u64(tick);
    for x in [
        a.setpoint_um,
        a.reference_um,
        a.measured_um,
        a.command_v,
        a.feedforward_v,
        a.adc_v,
        a.dac_v,
    ] {
        c.f64(x);
    }
    c.u32(a.flags);
    // The schema's bools are `arm_flags::NAMES` in order (checked by a test below).
    for (bit, _) in arm_flags::NAMES {
        c.bool(a.flags & bit != 0);
    }
}

fn encode_gripper(buf: &mut Vec<u8>, s: &TelemetrySample, missed: u64, lost: u64) {
    let mut c = Cdr::start(buf);
    c.u64(s.tick);
    c.u64(s.time_ns);
    c.u32(missed.min(u32::MAX as u64) as u32);
    c.u32(lost.min(u32::MAX as u64) as u32);
    c.string(&mode_name(s.mode));
    c.bool(s.shaping != 0);
    c.string(&s.fault().map_or(String::new(), |f| f.to_string()));
    c.u8(s.fault_arm);
    c.u16(s.fault_code);
    c.i32(s.fault_detail);
    c.f64(s.opening_um);
    c.f64(s.opening_setpoint_um);
}

/// What the recording is of, for its `microgrip` metadata record.
#[derive(Clone, Debug)]
pub struct RecordingInfo {
    pub gripper: String,
    pub rate_hz: u32,
    /// Who wrote it (`gripctl 0.1.0`).
    pub recorder: String,
}

/// Why an MCAP recording failed: the file's I/O or the format's.
#[derive(Debug, thiserror::Error)]
#[error("MCAP: {0}")]
pub struct McapError(#[from] mcap::McapError);

/// Writes telemetry samples into an MCAP file.
pub struct McapRecorder<W: Write + Seek> {
    w: mcap::Writer<W>,
    channels: [u16; 3],
    sequence: u32,
    buf: Vec<u8>,
    gaps: GapTracker,
    /// (first lost tick, how many) of each gap in the ticks.
    lost_ranges: Vec<(u64, u64)>,
    lost_ranges_total: u64,
    incomplete: Option<String>,
}

impl<W: Write + Seek> McapRecorder<W> {
    pub fn new(out: W, info: &RecordingInfo) -> Result<Self, McapError> {
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // The recorder's cost at 20 kHz, measured (client/examples/mcap_cost.rs,
            // BENCHMARKS.md): zstd's fastest level cost 4.6 % of a core against 5.5 % at the
            // default, for a file of the same size; with the optional CRC of the whole data
            // section as well, 9.3 %. Each chunk keeps its own CRC, which readers check.
            .compression_level(1)
            .calculate_data_section_crc(false)
            .profile("ros2")
            // Compression on this thread: a recorder beside a real-time loop spawns nothing.
            .compression_threads(0)
            .library(format!("microgrip-client {}", env!("CARGO_PKG_VERSION")));
        let mut w = options.create(out)?;
        let arm = w.add_schema(ARM_SAMPLE_TYPE, "ros2msg", ARM_SAMPLE_SCHEMA.as_bytes())?;
        let gripper = w.add_schema(
            GRIPPER_SAMPLE_TYPE,
            "ros2msg",
            GRIPPER_SAMPLE_SCHEMA.as_bytes(),
        )?;
        let none = BTreeMap::new();
        let channels = [
            w.add_channel(arm, "/left", "cdr", &none)?,
            w.add_channel(arm, "/right", "cdr", &none)?,
            w.add_channel(gripper, "/gripper", "cdr", &none)?,
        ];
        w.write_metadata(&mcap::records::Metadata {
            name: "microgrip".into(),
            metadata: BTreeMap::from([
                ("gripper".to_string(), info.gripper.clone()),
                ("rate_hz".to_string(), info.rate_hz.to_string()),
                ("recorder".to_string(), info.recorder.clone()),
                (
                    "wire_version".to_string(),
                    microgrip_wire::WIRE_VERSION.to_string(),
                ),
                (
                    "log_time".to_string(),
                    "CLOCK_MONOTONIC of each tick's wake-up (ns)".to_string(),
                ),
            ]),
        })?;
        Ok(McapRecorder {
            w,
            channels,
            sequence: 0,
            buf: Vec::with_capacity(256),
            gaps: GapTracker::new(info.rate_hz),
            lost_ranges: Vec::new(),
            lost_ranges_total: 0,
            incomplete: None,
        })
    }

    /// The samples written, and the missed periods and lost ticks between them.
    pub fn gaps(&self) -> &GapTracker {
        &self.gaps
    }

    pub fn write(&mut self, s: &TelemetrySample) -> Result<(), McapError> {
        let (missed, lost) = self.gaps.next(s);
        if lost > 0 {
            self.lost_ranges_total += 1;
            if self.lost_ranges.len() < MAX_LISTED_GAPS {
                self.lost_ranges.push((s.tick - lost, lost));
            }
        }
        self.sequence = self.sequence.wrapping_add(1);
        let header = |channel_id| mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: s.time_ns,
            publish_time: s.time_ns,
        };
        encode_arm(&mut self.buf, s.tick, &s.left);
        self.w
            .write_to_known_channel(&header(self.channels[0]), &self.buf)?;
        encode_arm(&mut self.buf, s.tick, &s.right);
        self.w
            .write_to_known_channel(&header(self.channels[1]), &self.buf)?;
        encode_gripper(&mut self.buf, s, missed, lost);
        self.w
            .write_to_known_channel(&header(self.channels[2]), &self.buf)?;
        Ok(())
    }

    /// Says in the `recording` metadata why the recording ended early.
    pub fn mark_incomplete(&mut self, why: &str) {
        self.incomplete = Some(why.to_string());
    }

    /// Writes the `recording` metadata and the summary, and flushes.
    pub fn finish(mut self) -> Result<W, McapError> {
        let g = &self.gaps;
        let ranges = self
            .lost_ranges
            .iter()
            .map(|(from, n)| format!("{from}+{n}"))
            .collect::<Vec<_>>()
            .join(" ");
        let mut m = BTreeMap::from([
            ("samples".to_string(), g.samples.to_string()),
            ("lost_ticks".to_string(), g.lost_ticks.to_string()),
            (
                "lost_ranges".to_string(),
                self.lost_ranges_total.to_string(),
            ),
            (
                "lost_ranges_listed".to_string(),
                format!("{ranges} (first tick+count; at most {MAX_LISTED_GAPS} listed)"),
            ),
            ("missed_periods".to_string(), g.missed_periods.to_string()),
            (
                "complete".to_string(),
                self.incomplete.is_none().to_string(),
            ),
        ]);
        if let Some(why) = &self.incomplete {
            m.insert("incomplete_because".to_string(), why.clone());
        }
        self.w.write_metadata(&mcap::records::Metadata {
            name: "recording".into(),
            metadata: m,
        })?;
        self.w.finish()?;
        Ok(self.w.into_inner())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_arm_schemas_bools_are_the_wire_flags_in_order() {
        let bools: Vec<&str> = ARM_SAMPLE_SCHEMA
            .lines()
            .filter_map(|l| l.strip_prefix("bool "))
            .collect();
        let names: Vec<String> = arm_flags::NAMES
            .iter()
            .map(|(_, n)| n.replace('-', "_"))
            .collect();
        assert_eq!(bools, names);
    }

    /// The CDR layout by hand for one gripper message: every field at its aligned offset.
    #[test]
    fn the_gripper_message_is_little_endian_cdr_with_aligned_fields() {
        let s = TelemetrySample {
            tick: 7,
            time_ns: 350_000,
            mode: 2,
            opening_um: 1.5,
            ..TelemetrySample::default()
        };
        let mut buf = Vec::new();
        encode_gripper(&mut buf, &s, 2, 3);
        assert_eq!(&buf[..4], &[0, 1, 0, 0]);
        let body = &buf[4..];
        assert_eq!(u64::from_le_bytes(body[0..8].try_into().unwrap()), 7);
        assert_eq!(u64::from_le_bytes(body[8..16].try_into().unwrap()), 350_000);
        assert_eq!(u32::from_le_bytes(body[16..20].try_into().unwrap()), 2);
        assert_eq!(u32::from_le_bytes(body[20..24].try_into().unwrap()), 3);
        let name = mode_name(2);
        let len = u32::from_le_bytes(body[24..28].try_into().unwrap()) as usize;
        assert_eq!(len, name.len() + 1);
        assert_eq!(&body[28..28 + name.len()], name.as_bytes());
        assert_eq!(body[28 + name.len()], 0);
        // shaping, then the empty fault string aligned to 4.
        let at = 28 + len;
        assert_eq!(body[at], 0);
        let fault_len_at = (at + 1).next_multiple_of(4);
        assert_eq!(
            u32::from_le_bytes(body[fault_len_at..fault_len_at + 4].try_into().unwrap()),
            1
        );
        // The last field, opening_setpoint_um, ends the message at an 8-byte boundary.
        assert_eq!(body.len() % 8, 0);
        let opening_at = body.len() - 16;
        assert_eq!(
            f64::from_le_bytes(body[opening_at..opening_at + 8].try_into().unwrap()),
            1.5
        );
    }
}
