//! The periodic loop: absolute deadlines, optional spin margin, per-tick accounting
//! (wake-up lateness histogram, compute time and its maximum, missed periods), skip-ahead on
//! a missed period (never burst to catch up), ramp-down on stop.

use crate::backend::Backend;
use crate::clock::{now_ns, wait_until};
use crate::histogram::LatencyHistogram;
use crate::tick::{Tick, TickSample, fault};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Counters the loop publishes for other threads (lock-free: plain atomic stores).
#[derive(Default)]
pub struct SharedStats {
    pub ticks: AtomicU64,
    pub missed_periods: AtomicU64,
    pub lateness_p50_ns: AtomicU64,
    pub lateness_p99_ns: AtomicU64,
    pub lateness_p999_ns: AtomicU64,
    pub lateness_max_ns: AtomicU64,
    pub compute_max_ns: AtomicU64,
    pub compute_last_ns: AtomicU64,
    /// Set once by the main thread after the real-time set-up.
    pub rt_flags: AtomicU64,
    pub realtime: AtomicBool,
    /// Samples the control thread could not hand to the IPC thread (ring full).
    pub samples_dropped: AtomicU64,
    /// Acknowledgements lost the same way (the client then times out).
    pub acks_dropped: AtomicU64,
    /// Set when the loop has ended and the outputs are parked.
    pub finished: AtomicBool,
    /// Set by the IPC thread if it ends or panics while the loop runs.
    pub ipc_failed: AtomicBool,
}

impl SharedStats {
    /// Publishes the lateness quantiles (a pass over the histogram's buckets).
    pub fn publish_lateness(&self, h: &LatencyHistogram) {
        self.lateness_p50_ns
            .store(h.quantile_ns(0.5), Ordering::Relaxed);
        self.lateness_p99_ns
            .store(h.quantile_ns(0.99), Ordering::Relaxed);
        self.lateness_p999_ns
            .store(h.quantile_ns(0.999), Ordering::Relaxed);
        self.lateness_max_ns.store(h.max_ns(), Ordering::Relaxed);
    }
}

pub struct LoopParams {
    pub period_ns: i64,
    pub spin_ns: i64,
    pub max_consecutive_overruns: u32,
    /// Stop after this many ticks (bounded runs for benches and tests).
    pub max_ticks: Option<u64>,
    /// Ticks between quantile refreshes of the shared stats (~1 s).
    pub stats_every: u64,
}

pub struct LoopSummary {
    pub ticks: u64,
    pub missed_periods: u64,
    pub lateness: LatencyHistogram,
    pub compute: LatencyHistogram,
    pub fault: u32,
}

/// What the loop does around each tick besides control (commands in, samples out). Runs on
/// the control thread: must not allocate, lock or block.
pub trait TickHooks<B: Backend> {
    /// Before the tick's step: apply pending commands.
    fn before_step(&mut self, tick: &mut Tick<B>);
    /// After the step, with the wake-up time of the tick.
    fn after_step(&mut self, sample: &TickSample, woke_ns: i64);
}

/// No commands, no publishing (bounded runs, benches).
pub struct NoHooks;

impl<B: Backend> TickHooks<B> for NoHooks {
    fn before_step(&mut self, _: &mut Tick<B>) {}
    fn after_step(&mut self, _: &TickSample, _: i64) {}
}

/// Runs until `stop` is set (then ramps the outputs to 0 V and parks) or `max_ticks`.
pub fn run<B: Backend>(
    tick: &mut Tick<B>,
    p: &LoopParams,
    stop: &AtomicBool,
    shared: &SharedStats,
    hooks: &mut impl TickHooks<B>,
) -> LoopSummary {
    let mut lateness = LatencyHistogram::default();
    let mut compute = LatencyHistogram::default();
    let (mut missed, mut consecutive) = (0u64, 0u32);
    let mut stopping = false;
    let mut deadline = now_ns() + p.period_ns;
    let mut n = 0u64;
    loop {
        let woke = wait_until(deadline, p.spin_ns);
        let late = (woke - deadline).max(0) as u64;
        lateness.record(late);
        hooks.before_step(tick);
        let sample = tick.step();
        hooks.after_step(&sample, woke);
        let done = now_ns();
        let took = (done - woke).max(0) as u64;
        compute.record(took);
        n += 1;
        // Next deadline; on a miss, skip whole periods (never burst) and count them.
        deadline += p.period_ns;
        if done > deadline {
            let skip = ((done - deadline) / p.period_ns + 1) as u64;
            missed += skip;
            deadline += skip as i64 * p.period_ns;
            consecutive += 1;
            if p.max_consecutive_overruns > 0 && consecutive >= p.max_consecutive_overruns {
                tick.raise_fault(fault::OVERRUN);
            }
        } else {
            consecutive = 0;
        }
        shared.ticks.store(n, Ordering::Relaxed);
        shared.missed_periods.store(missed, Ordering::Relaxed);
        shared.compute_last_ns.store(took, Ordering::Relaxed);
        shared
            .compute_max_ns
            .store(compute.max_ns(), Ordering::Relaxed);
        if n.is_multiple_of(p.stats_every) {
            // Amortized: one pass over the buckets per stats period.
            shared.publish_lateness(&lateness);
        }
        // A lost IPC thread means nobody can command the gripper: ramp down like a stop, so
        // that the process exits and its supervisor (systemd) restarts it.
        let lost_ipc = shared.ipc_failed.load(Ordering::Relaxed);
        if !stopping
            && (stop.load(Ordering::Relaxed) || lost_ipc || p.max_ticks.is_some_and(|m| n >= m))
        {
            stopping = true;
            tick.begin_shutdown();
        }
        if stopping && tick.is_parked() {
            break;
        }
    }
    shared.publish_lateness(&lateness);
    LoopSummary {
        ticks: n,
        missed_periods: missed,
        lateness,
        compute,
        fault: tick.fault(),
    }
}
