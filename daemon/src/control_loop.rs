//! The periodic loop: absolute deadlines, optional spin margin, per-tick accounting
//! (wake-up lateness histogram, compute time and its maximum, missed periods), skip-ahead on
//! a missed period (the loop never bursts ticks to catch up; on a card, only the shaped
//! reference path is advanced over the missed periods, `Tick::skip_periods`), ramp-down on
//! stop.

use crate::backend::{Backend, BackendClock};
use crate::clock::{now_ns, wait_until};
use crate::histogram::LatencyHistogram;
use crate::lifecycle::Lifecycle;
use crate::stats::SharedStats;
use crate::tick::Tick;
use core::sync::atomic::Ordering;
use microgrip_config::LoopSpec;
use microgrip_wire::{Fault, FaultCode, TelemetrySample};

/// The loop's parameters: the configured timing, plus a bound for benches and tests.
#[derive(Clone, Debug)]
pub struct LoopParams {
    pub period_ns: i64,
    pub spin_ns: i64,
    pub max_consecutive_overruns: u32,
    /// Begin the final ramp after this many ticks (bounded runs).
    pub max_ticks: Option<u64>,
    /// Ticks between quantile refreshes of the shared stats (~1 s).
    pub stats_every: u64,
    /// Fault injection for the watchdog test (`--inject-stall-after-ms`, hidden, off by
    /// default, unreachable from clients): after this many ticks the loop stops advancing
    /// while the other threads run on.
    pub stall_after_ticks: Option<u64>,
}

impl LoopParams {
    pub fn from_spec(l: &LoopSpec, max_ticks: Option<u64>) -> LoopParams {
        LoopParams {
            period_ns: l.period_ns,
            spin_ns: l.spin_ns,
            max_consecutive_overruns: l.max_consecutive_overruns,
            max_ticks,
            stats_every: l.rate_hz as u64,
            stall_after_ticks: None,
        }
    }
}

pub struct LoopSummary {
    pub ticks: u64,
    pub missed_periods: u64,
    pub lateness: LatencyHistogram,
    pub compute: LatencyHistogram,
    pub fault: Option<Fault>,
}

/// What the loop does around each tick besides control (commands in, samples out). Runs on
/// the control thread: must not allocate, lock or block.
pub trait TickHooks<B: Backend> {
    /// Before the tick's step: apply pending commands.
    fn before_step(&mut self, tick: &mut Tick<B>);
    /// After the step, with the tick's record.
    fn after_step(&mut self, sample: &TelemetrySample);
}

/// No commands, no publishing (bounded runs, benches).
pub struct NoHooks;

impl<B: Backend> TickHooks<B> for NoHooks {
    fn before_step(&mut self, _: &mut Tick<B>) {}
    fn after_step(&mut self, _: &TelemetrySample) {}
}

/// The period's clock: absolute deadlines, the spin margin, and skip-ahead (a missed period is
/// skipped and counted, never made up in a burst). `run` and the lateness bench share it.
pub struct Pacer {
    period_ns: i64,
    spin_ns: i64,
    deadline: i64,
}

impl Pacer {
    /// The first deadline is one period from now.
    pub fn new(period_ns: i64, spin_ns: i64) -> Pacer {
        Pacer {
            period_ns,
            spin_ns,
            deadline: now_ns() + period_ns,
        }
    }

    /// Sleeps (and spins) to the current deadline: the wake-up time and its lateness (ns).
    #[inline]
    pub fn wait(&mut self) -> (i64, u64) {
        let woke = wait_until(self.deadline, self.spin_ns);
        (woke, (woke - self.deadline).max(0) as u64)
    }

    /// Moves to the next deadline after a period that finished at `done_ns`; returns how many
    /// whole periods it had to skip (0 when on time).
    #[inline]
    pub fn advance(&mut self, done_ns: i64) -> u64 {
        self.deadline += self.period_ns;
        if done_ns > self.deadline {
            let skip = ((done_ns - self.deadline) / self.period_ns + 1) as u64;
            self.deadline += skip as i64 * self.period_ns;
            skip
        } else {
            0
        }
    }
}

/// Runs until a stop is requested, the IPC side is lost or `max_ticks` pass, then ramps the
/// outputs to 0 V and returns once they are there.
pub fn run<B: Backend>(
    tick: &mut Tick<B>,
    p: &LoopParams,
    life: &Lifecycle,
    shared: &SharedStats,
    hooks: &mut impl TickHooks<B>,
) -> LoopSummary {
    let mut lateness = LatencyHistogram::default();
    let mut compute = LatencyHistogram::default();
    let mut pacer = Pacer::new(p.period_ns, p.spin_ns);
    let (mut missed, mut consecutive) = (0u64, 0u32);
    let catch_up = tick.backend().clock() == BackendClock::Real;
    crate::fault_signals::mark_control_thread();
    let mut stopping = false;
    let mut n = 0u64;
    loop {
        let (woke, late) = pacer.wait();
        lateness.record(late);
        hooks.before_step(tick);
        let sample = tick.step(woke);
        hooks.after_step(&sample);
        if n == 0 {
            shared.first_tick_ns.store(woke as u64, Ordering::Relaxed);
        }
        shared.mode.store(sample.mode as u32, Ordering::Relaxed);
        let fault = sample.fault_code as u32 | (sample.fault_arm as u32) << 16;
        if fault != shared.fault.load(Ordering::Relaxed) {
            // Its tick and value first: the supervisor prints them when it sees the code.
            let (at, value) = tick.fault_at();
            shared.fault_tick.store(at, Ordering::Relaxed);
            shared
                .fault_value_bits
                .store(value.to_bits(), Ordering::Relaxed);
            shared.fault.store(fault, Ordering::Release);
        }
        let done = now_ns();
        let took = (done - woke).max(0) as u64;
        compute.record(took);
        n += 1;
        if p.stall_after_ticks == Some(n) {
            stall_forever();
        }
        let skipped = pacer.advance(done);
        if skipped > 0 {
            // The reference path is open-loop in time: on a card it goes on over the missed
            // periods, as the plant did. A simulated plant did not see them (it advances per
            // exchange), so neither does the reference.
            if catch_up {
                tick.skip_periods(skipped);
            }
            missed += skipped;
            consecutive += 1;
            if p.max_consecutive_overruns > 0 && consecutive >= p.max_consecutive_overruns {
                tick.raise_fault(Fault::new(FaultCode::Overrun, None), consecutive as f64);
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
        if !stopping
            && (life.stop_requested() || life.ipc_lost() || p.max_ticks.is_some_and(|m| n >= m))
        {
            stopping = true;
            life.mark_stopping();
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

/// The injected stall: the control thread stops here for good (it sleeps, so it does not
/// starve the others of the CPU). Only the watchdog (or SIGKILL) ends the process now.
#[cold]
fn stall_forever() -> ! {
    loop {
        std::thread::sleep(std::time::Duration::from_secs(3600));
    }
}

#[cfg(test)]
mod tests {
    use super::Pacer;

    fn pacer_at(deadline: i64) -> Pacer {
        Pacer {
            period_ns: 50_000,
            spin_ns: 0,
            deadline,
        }
    }

    #[test]
    fn an_on_time_period_moves_one_deadline_on() {
        let mut p = pacer_at(1_000_000);
        assert_eq!(p.advance(1_010_000), 0);
        assert_eq!(p.deadline, 1_050_000);
        // Finishing exactly on the next deadline is still on time.
        assert_eq!(p.advance(1_100_000), 0);
        assert_eq!(p.deadline, 1_100_000);
    }

    #[test]
    fn a_late_period_skips_whole_periods_past_the_finish() {
        let mut p = pacer_at(1_000_000);
        // Done 1 ns after the next deadline: that one is missed, the one after is next.
        assert_eq!(p.advance(1_050_001), 1);
        assert_eq!(p.deadline, 1_100_000);
        // Done 3.5 periods late: three more missed, and the next deadline is in the future.
        assert_eq!(p.advance(1_275_000), 3);
        assert_eq!(p.deadline, 1_300_000);
        assert!(p.deadline > 1_275_000);
    }
}
