//! The one telemetry reader of a page server: it receives every tick (full rate), keeps a
//! fixed-bucket histogram of the tick-to-tick intervals, keeps every `decimation`-th sample,
//! and at the page rate publishes a [`Frame`] that every connection sends as it is. The
//! connections never reach back: a slow page misses frames (latest-value), it never slows this
//! reader, whose subscriber must keep up with 20 kHz.

use crate::gaps::GapTracker;
use crate::{ClientError, Gripper, State, TelemetrySample};
use microgrip_wire::{Lifecycle, mode_name, rt_flags};
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

/// The interval histogram's buckets: 1 us each from 0 to 200 us, then one for longer.
pub const INTERVAL_BUCKET_US: u32 = 1;
pub const INTERVAL_BUCKETS: usize = 201;

/// A decimated sample with the gaps of every tick since the previous one kept.
#[derive(Clone, Copy, Debug)]
pub struct KeptSample {
    pub sample: TelemetrySample,
    /// Missed periods and lost ticks (telemetry loss, not decimation) since the previous kept
    /// sample.
    pub missed: u64,
    pub lost: u64,
}

/// What every connection sends for one page period.
#[derive(Debug)]
pub struct Frame {
    pub seq: u64,
    pub samples: Vec<KeptSample>,
    /// The page's message for this frame (rendered once for every page).
    pub page_json: tungstenite::Utf8Bytes,
}

/// The hub's output, shared with every connection.
pub struct Shared {
    latest: Mutex<Option<Arc<Frame>>>,
    changed: Condvar,
    /// Set when the server is ending (the daemon gone, or asked to stop).
    pub ending: AtomicBool,
    /// Why the hub ended, if it did.
    pub failure: Mutex<Option<String>>,
}

impl Shared {
    pub fn new() -> Arc<Shared> {
        Arc::new(Shared {
            latest: Mutex::new(None),
            changed: Condvar::new(),
            ending: AtomicBool::new(false),
            failure: Mutex::new(None),
        })
    }

    fn publish(&self, f: Frame) {
        *self.latest.lock().unwrap() = Some(Arc::new(f));
        self.changed.notify_all();
    }

    /// The newest frame after `seen` (a frame sequence), waiting at most `timeout`.
    pub fn next_after(&self, seen: u64, timeout: Duration) -> Option<Arc<Frame>> {
        let guard = self.latest.lock().unwrap();
        let (guard, _) = self
            .changed
            .wait_timeout_while(guard, timeout, |f| {
                f.as_ref().is_none_or(|f| f.seq <= seen) && !self.ending.load(Ordering::Relaxed)
            })
            .unwrap();
        guard.as_ref().filter(|f| f.seq > seen).cloned()
    }

    pub fn end(&self, why: Option<String>) {
        if let Some(w) = why {
            *self.failure.lock().unwrap() = Some(w);
        }
        self.ending.store(true, Ordering::Relaxed);
        self.changed.notify_all();
    }
}

/// How the hub samples the telemetry.
#[derive(Clone, Copy, Debug)]
pub struct HubRates {
    /// Keep every n-th tick for the pages and Foxglove (20: 1 kHz of a 20 kHz loop).
    pub decimation: u32,
    /// Frames per second.
    pub frame_hz: f64,
}

/// Runs the hub until the daemon is gone or `shared.ending`; returns why it ended.
pub fn run(mut g: Gripper, rates: HubRates, shared: &Shared) -> Result<(), ClientError> {
    let sub = g.telemetry()?;
    let first = g.state()?;
    let mut gaps = GapTracker::new(first.rate_hz);
    let mut intervals = [0u64; INTERVAL_BUCKETS];
    let mut last_time_ns: Option<(u64, u64)> = None;
    let mut kept: Vec<KeptSample> = Vec::new();
    let (mut missed_since, mut lost_since) = (0u64, 0u64);
    let frame_period = Duration::from_secs_f64(1.0 / rates.frame_hz);
    let mut next_frame = Instant::now() + frame_period;
    let mut seq = 0u64;
    while !shared.ending.load(Ordering::Relaxed) {
        let mut got = false;
        while let Some(b) = sub.receive()? {
            got = true;
            for s in b.samples() {
                let (missed, lost) = gaps.next(s);
                missed_since += missed;
                lost_since += lost;
                if let Some((tick, t)) = last_time_ns
                    && s.tick == tick + 1
                {
                    let us = s.time_ns.saturating_sub(t) / 1000;
                    intervals
                        [(us as usize / INTERVAL_BUCKET_US as usize).min(INTERVAL_BUCKETS - 1)] +=
                        1;
                }
                last_time_ns = Some((s.tick, s.time_ns));
                if s.tick.is_multiple_of(rates.decimation as u64) {
                    kept.push(KeptSample {
                        sample: *s,
                        missed: missed_since,
                        lost: lost_since,
                    });
                    missed_since = 0;
                    lost_since = 0;
                }
            }
        }
        if Instant::now() >= next_frame {
            next_frame += frame_period;
            if Instant::now() > next_frame {
                next_frame = Instant::now() + frame_period;
            }
            // The state: its counters and percentiles (a daemon that stopped publishing ends
            // this with `DaemonGone` within the client's liveness bound).
            let state = g.state()?;
            seq += 1;
            let samples = std::mem::take(&mut kept);
            let page_json = page_frame_json(seq, &samples, &state, &intervals, &sub, &gaps);
            shared.publish(Frame {
                seq,
                samples,
                page_json: page_json.into(),
            });
        }
        if !got {
            // The subscriber's buffer holds 0.82 s of ticks (`TELEMETRY_BUFFER`): a nap of
            // 2 ms between polls loses nothing and costs little.
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    Ok(())
}

#[derive(Serialize)]
struct ArmSeries {
    setpoint_um: Vec<f64>,
    reference_um: Vec<f64>,
    measured_um: Vec<f64>,
    command_v: Vec<f64>,
    feedforward_v: Vec<f64>,
    dac_v: Vec<f64>,
    limited: Vec<u8>,
}

#[derive(Serialize)]
struct StateJson {
    tick: u64,
    mode: String,
    shaping: bool,
    fault: Option<String>,
    lifecycle: &'static str,
    realtime: bool,
    rt_active: Vec<String>,
    rt_missing: Vec<String>,
    missed_periods: u64,
    lateness_p50_us: f64,
    lateness_p99_us: f64,
    lateness_p999_us: f64,
    lateness_max_us: f64,
    commands_accepted: u64,
    commands_rejected: u64,
    rest_gap_um: f64,
    opening_um: f64,
    rate_hz: u32,
}

#[derive(Serialize)]
struct FrameJson<'a> {
    op: &'static str,
    seq: u64,
    /// The ticks' CLOCK_MONOTONIC (s).
    t_s: Vec<f64>,
    tick: Vec<u64>,
    opening_um: Vec<f64>,
    opening_setpoint_um: Vec<f64>,
    left: ArmSeries,
    right: ArmSeries,
    state: StateJson,
    interval_bucket_us: u32,
    interval_counts: &'a [u64],
    lost_batches: u64,
    lost_ticks: u64,
    missed_periods_seen: u64,
}

fn series(
    samples: &[KeptSample],
    arm: impl Fn(&TelemetrySample) -> &crate::ArmSample,
) -> ArmSeries {
    let col = |f: fn(&crate::ArmSample) -> f64| samples.iter().map(|k| f(arm(&k.sample))).collect();
    ArmSeries {
        setpoint_um: col(|a| a.setpoint_um),
        reference_um: col(|a| a.reference_um),
        measured_um: col(|a| a.measured_um),
        command_v: col(|a| a.command_v),
        feedforward_v: col(|a| a.feedforward_v),
        dac_v: col(|a| a.dac_v),
        limited: samples
            .iter()
            .map(|k| {
                (arm(&k.sample).flags
                    & (microgrip_wire::arm_flags::LIMITED_HIGH
                        | microgrip_wire::arm_flags::LIMITED_LOW)
                    != 0) as u8
            })
            .collect(),
    }
}

fn page_frame_json(
    seq: u64,
    samples: &[KeptSample],
    s: &State,
    intervals: &[u64],
    sub: &crate::TelemetrySubscriber,
    gaps: &GapTracker,
) -> String {
    let us = |ns: u64| ns as f64 / 1000.0;
    let f = FrameJson {
        op: "frame",
        seq,
        t_s: samples
            .iter()
            .map(|k| k.sample.time_ns as f64 * 1e-9)
            .collect(),
        tick: samples.iter().map(|k| k.sample.tick).collect(),
        opening_um: samples.iter().map(|k| k.sample.opening_um).collect(),
        opening_setpoint_um: samples
            .iter()
            .map(|k| k.sample.opening_setpoint_um)
            .collect(),
        left: series(samples, |t| &t.left),
        right: series(samples, |t| &t.right),
        state: StateJson {
            tick: s.sample.tick,
            mode: mode_name(s.sample.mode),
            shaping: s.sample.shaping != 0,
            fault: s.sample.fault().map(|f| f.to_string()),
            lifecycle: Lifecycle::from_code(s.lifecycle).map_or("unknown", Lifecycle::name),
            realtime: s.realtime != 0,
            rt_active: rt_flags::names(s.rt_flags),
            rt_missing: rt_flags::names(rt_flags::REQUIRED & !s.rt_flags),
            missed_periods: s.missed_periods,
            lateness_p50_us: us(s.lateness_p50_ns),
            lateness_p99_us: us(s.lateness_p99_ns),
            lateness_p999_us: us(s.lateness_p999_ns),
            lateness_max_us: us(s.lateness_max_ns),
            commands_accepted: s.commands_accepted,
            commands_rejected: s.commands_rejected,
            rest_gap_um: s.rest_gap_um,
            opening_um: s.sample.opening_um,
            rate_hz: s.rate_hz,
        },
        interval_bucket_us: INTERVAL_BUCKET_US,
        interval_counts: intervals,
        lost_batches: sub.lost_batches(),
        lost_ticks: gaps.lost_ticks,
        missed_periods_seen: gaps.missed_periods,
    };
    serde_json::to_string(&f).expect("a frame of plain numbers and strings serializes")
}
