//! Telemetry as CSV, one row per tick with every field of [`TelemetrySample`] (both arms'
//! `ArmSample` in full, the flags as named columns), and the gaps marked in the rows:
//! `missed_before` counts the loop's missed periods before the tick (its wake-up came that many
//! periods late, so the time axis jumps although the tick numbers do not), `lost_before` the
//! ticks this recorder did not receive (lost telemetry batches; the tick numbers jump).
//! A recording that ended early says so in a last `# INCOMPLETE:` line.

use crate::gaps::GapTracker;
use microgrip_wire::{ArmSample, TelemetrySample, arm_flags, mode_name};
use std::io::Write;

/// The per-arm columns, after the arm's name (`left_`, `right_`).
const ARM_COLUMNS: [&str; 12] = [
    "setpoint_um",
    "reference_um",
    "measured_um",
    "command_v",
    "feedforward_v",
    "adc_v",
    "dac_v",
    "limited_high",
    "limited_low",
    "sample_held",
    "shaped",
    "at_envelope",
];

/// The header line (no newline).
pub fn header() -> String {
    let mut cols: Vec<String> = [
        "tick",
        "time_s",
        "missed_before",
        "lost_before",
        "mode",
        "shaping",
        "fault",
        "opening_um",
        "opening_setpoint_um",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for arm in ["left", "right"] {
        cols.extend(ARM_COLUMNS.iter().map(|c| format!("{arm}_{c}")));
    }
    cols.join(",")
}

/// Writes rows, tracking the previous tick for the gap columns.
pub struct CsvWriter<W: Write> {
    out: W,
    gaps: GapTracker,
    /// Rows written, missed periods and lost ticks seen between them.
    pub rows: u64,
    pub missed_periods: u64,
    pub lost_ticks: u64,
}

fn flag(f: u32, bit: u32) -> u8 {
    (f & bit != 0) as u8
}

fn arm(w: &mut impl Write, a: &ArmSample) -> std::io::Result<()> {
    write!(
        w,
        ",{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
        a.setpoint_um,
        a.reference_um,
        a.measured_um,
        a.command_v,
        a.feedforward_v,
        a.adc_v,
        a.dac_v,
    )?;
    // The flag columns are `arm_flags::NAMES` in order (ARM_COLUMNS' last five).
    for (bit, _) in arm_flags::NAMES {
        write!(w, ",{}", flag(a.flags, bit))?;
    }
    Ok(())
}

impl<W: Write> CsvWriter<W> {
    /// A writer for a loop at `rate_hz`; writes the header.
    pub fn new(mut out: W, rate_hz: u32) -> std::io::Result<Self> {
        writeln!(out, "{}", header())?;
        Ok(CsvWriter {
            out,
            gaps: GapTracker::new(rate_hz),
            rows: 0,
            missed_periods: 0,
            lost_ticks: 0,
        })
    }

    pub fn write(&mut self, s: &TelemetrySample) -> std::io::Result<()> {
        let (missed, lost) = self.gaps.next(s);
        (self.rows, self.missed_periods, self.lost_ticks) = (
            self.gaps.samples,
            self.gaps.missed_periods,
            self.gaps.lost_ticks,
        );
        let w = &mut self.out;
        write!(
            w,
            "{},{:.9},{missed},{lost},{},{},{},{:.6},{:.6}",
            s.tick,
            s.time_ns as f64 / 1e9,
            mode_name(s.mode),
            if s.shaping != 0 { "on" } else { "off" },
            s.fault()
                .map_or("none".to_string(), |f| f.to_string().replace(',', ";")),
            s.opening_um,
            s.opening_setpoint_um,
        )?;
        arm(w, &s.left)?;
        arm(w, &s.right)?;
        writeln!(w)
    }

    /// A last line saying why the recording ended early.
    pub fn mark_incomplete(&mut self, why: &str) -> std::io::Result<()> {
        writeln!(self.out, "# INCOMPLETE: {}", why.replace('\n', " "))
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(tick: u64, time_ns: u64) -> TelemetrySample {
        let mut s = TelemetrySample {
            tick,
            time_ns,
            ..TelemetrySample::default()
        };
        s.left.flags = arm_flags::SHAPED | arm_flags::LIMITED_LOW;
        s.left.feedforward_v = 1.25;
        s
    }

    #[test]
    fn every_field_is_a_column_and_gaps_are_marked() {
        let mut buf = Vec::new();
        let mut w = CsvWriter::new(&mut buf, 20_000).unwrap();
        // 50 us periods: tick 2 comes 3 periods late (2 missed), tick 5 after 2 lost ticks.
        for (t, ns) in [(1, 0), (2, 150_000), (3, 200_000), (6, 350_000)] {
            w.write(&sample(t, ns)).unwrap();
        }
        assert_eq!((w.missed_periods, w.lost_ticks, w.rows), (2, 2, 4));
        let text = String::from_utf8(buf).unwrap();
        let mut lines = text.lines();
        let head: Vec<&str> = lines.next().unwrap().split(',').collect();
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        assert!(rows.iter().all(|r| r.len() == head.len()));
        let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
        let missed: Vec<&str> = rows.iter().map(|r| r[col("missed_before")]).collect();
        let lost: Vec<&str> = rows.iter().map(|r| r[col("lost_before")]).collect();
        assert_eq!(missed, ["0", "2", "0", "0"]);
        assert_eq!(lost, ["0", "0", "0", "2"]);
        assert_eq!(rows[0][col("left_shaped")], "1");
        assert_eq!(rows[0][col("left_limited_low")], "1");
        assert_eq!(rows[0][col("left_limited_high")], "0");
        assert_eq!(rows[0][col("left_feedforward_v")], "1.250000");
        for c in ["left_adc_v", "right_dac_v", "shaping", "right_at_envelope"] {
            col(c);
        }
        let flag_columns: Vec<String> = arm_flags::NAMES
            .iter()
            .map(|(_, n)| n.replace('-', "_"))
            .collect();
        assert_eq!(ARM_COLUMNS[7..], flag_columns);
    }
}
