//! The gaps between consecutive telemetry samples a recorder receives: `missed` counts the
//! loop's missed periods before a tick (its wake-up came that many periods late, so the time
//! axis jumps although the tick numbers do not), `lost` the ticks the recorder did not
//! receive (lost telemetry batches: the tick numbers jump). Shared by the CSV and the MCAP
//! recorders so that both mark the same gaps.

use microgrip_wire::TelemetrySample;

/// Counts the samples seen and the gaps between them.
#[derive(Clone, Debug)]
pub struct GapTracker {
    period_ns: f64,
    last: Option<(u64, u64)>,
    /// Samples seen, missed periods and lost ticks between them.
    pub samples: u64,
    pub missed_periods: u64,
    pub lost_ticks: u64,
}

impl GapTracker {
    /// For a loop at `rate_hz`.
    pub fn new(rate_hz: u32) -> Self {
        GapTracker {
            period_ns: 1e9 / rate_hz.max(1) as f64,
            last: None,
            samples: 0,
            missed_periods: 0,
            lost_ticks: 0,
        }
    }

    /// The (missed periods, lost ticks) before `s`, counted.
    pub fn next(&mut self, s: &TelemetrySample) -> (u64, u64) {
        let (missed, lost) = match self.last {
            None => (0, 0),
            Some((tick, time_ns)) => {
                let lost = s.tick.saturating_sub(tick + 1);
                // Periods between the two wake-ups beyond the ticks that ran in them.
                let periods = (s.time_ns.saturating_sub(time_ns) as f64 / self.period_ns).round();
                let missed = (periods as u64).saturating_sub(lost + 1);
                (missed, lost)
            }
        };
        self.last = Some((s.tick, s.time_ns));
        self.missed_periods += missed;
        self.lost_ticks += lost;
        self.samples += 1;
        (missed, lost)
    }
}
