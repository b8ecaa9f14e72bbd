//! Telemetry as MCAP (issue #20), the log format Foxglove, PlotJuggler and Rerun open: one
//! message per tick on one channel, `/gripper` (`microgrip_msgs/msg/GripperSample`, each arm
//! a nested `ArmSample`), chunked, zstd-compressed, with message indexes and a summary so
//! that a viewer can seek.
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

use crate::cdr::encode_gripper;
pub use crate::cdr::{GRIPPER_SAMPLE_SCHEMA, GRIPPER_SAMPLE_TYPE, GRIPPER_TOPIC};
use crate::gaps::GapTracker;
use microgrip_wire::TelemetrySample;
use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// At most this many lost ranges are listed in the `recording` metadata (their count is
/// always there).
const MAX_LISTED_GAPS: usize = 1000;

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
    channel: u16,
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
        let schema = w.add_schema(
            GRIPPER_SAMPLE_TYPE,
            "ros2msg",
            GRIPPER_SAMPLE_SCHEMA.as_bytes(),
        )?;
        let channel = w.add_channel(schema, GRIPPER_TOPIC, "cdr", &BTreeMap::new())?;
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
            channel,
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
        let header = mcap::records::MessageHeader {
            channel_id: self.channel,
            sequence: self.sequence,
            log_time: s.time_ns,
            publish_time: s.time_ns,
        };
        encode_gripper(&mut self.buf, s, missed, lost);
        self.w.write_to_known_channel(&header, &self.buf)?;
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
