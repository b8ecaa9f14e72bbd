//! Counters the control loop publishes for the other threads (lock-free: plain atomic stores).

use crate::histogram::LatencyHistogram;
use core::sync::atomic::{AtomicU32, AtomicU64, Ordering};

#[derive(Default)]
pub struct SharedStats {
    pub ticks: AtomicU64,
    pub missed_periods: AtomicU64,
    pub lateness_p50_ns: AtomicU64,
    pub lateness_p99_ns: AtomicU64,
    pub lateness_p999_ns: AtomicU64,
    pub lateness_max_ns: AtomicU64,
    /// Ticks the published lateness figures cover (0: none published yet).
    pub lateness_ticks: AtomicU64,
    /// CLOCK_MONOTONIC (ns) of the first tick (0: not yet): wall time for the status line.
    pub first_tick_ns: AtomicU64,
    pub compute_max_ns: AtomicU64,
    pub compute_last_ns: AtomicU64,
    /// `rt_flags` of the real-time set-up, set once by the main thread.
    pub rt_flags: AtomicU32,
    /// `rt_flags` of the IPC thread's set-up, set once by the IPC thread.
    pub ipc_rt: AtomicU32,
    /// Samples the control thread could not hand to the IPC thread (ring full).
    pub samples_dropped: AtomicU64,
    /// Acknowledgements lost the same way (the client then times out).
    pub acks_dropped: AtomicU64,
    /// The last tick's `Mode` code.
    pub mode: AtomicU32,
    /// The last tick's fault: `FaultCode` code, arm code << 16 (0: none).
    pub fault: AtomicU32,
    /// The first fault's tick and value (`Tick::fault_at`, the value's f64 bits).
    pub fault_tick: AtomicU64,
    pub fault_value_bits: AtomicU64,
    /// Cycles of the IPC thread (it cycles at least every `ipc::EVENT_INTERVAL`): the
    /// watchdog's evidence that it works.
    pub ipc_cycles: AtomicU64,
    /// Connections to clients the IPC thread could not make at once and dropped (iceoryx2's
    /// degradation handler; `State::connections_dropped`).
    pub connections_dropped: AtomicU64,
    /// Dead clients whose ports and files the IPC thread removed, and the looks that failed
    /// to remove some.
    pub clients_reclaimed: AtomicU64,
    pub reclaim_failures: AtomicU64,
    /// Stop notifications received by the stop thread; the control thread stops when it
    /// sees the count move (the stop does not go through the IPC thread).
    pub stop_notifications: AtomicU64,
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
        self.lateness_ticks.store(h.total(), Ordering::Relaxed);
    }

    pub fn get(a: &AtomicU64) -> u64 {
        a.load(Ordering::Relaxed)
    }
}
