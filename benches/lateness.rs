//! Jitter as a criterion bench: a custom `Measurement` whose value is a wake-up's lateness
//! (the time from the deadline to the wake-up), driving the real loop: SCHED_FIFO, pinned, the
//! full two-arm HAC/LAC tick on the simulated plant, with a thread draining the samples as the
//! IPC thread does. Each criterion iteration is one period of the loop; criterion reports the
//! mean lateness per wake-up with its statistics and plots (target/criterion/lateness/), beside
//! the tick-cost benches; the bench prints each case's percentiles from the daemon's histogram. Two cases: sleep only, and sleep then spin the daemon's 25 us margin.
//! `benches/compare_cyclictest.sh` stays the like-for-like comparison with cyclictest.
//!
//! cargo bench --bench lateness

use criterion::measurement::{Measurement, ValueFormatter};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use microgrip_config::Config;
use microgripd::backend::{self, AnyBackend};
use microgripd::clock::now_ns;
use microgripd::control_loop::Pacer;
use microgripd::histogram::LatencyHistogram;
use microgripd::rt;
use microgripd::tick::{Tick, TickCommand};
use std::cell::Cell;
use std::time::Duration;

thread_local! {
    /// Lateness accumulated by the periods run on this thread (ns).
    static LATE_NS: Cell<u64> = const { Cell::new(0) };
}

/// The lateness of the wake-ups of the iterations between `start` and `end`.
struct Lateness;

struct NsFormatter;

impl ValueFormatter for NsFormatter {
    fn scale_values(&self, typical_ns: f64, values: &mut [f64]) -> &'static str {
        if typical_ns < 1e3 {
            "ns"
        } else {
            for v in values {
                *v /= 1e3;
            }
            "us"
        }
    }

    fn scale_throughputs(&self, _: f64, _: &Throughput, _: &mut [f64]) -> &'static str {
        "wake-ups"
    }

    fn scale_for_machines(&self, _: &mut [f64]) -> &'static str {
        "ns"
    }
}

impl Measurement for Lateness {
    type Intermediate = u64;
    type Value = u64;

    fn start(&self) -> u64 {
        LATE_NS.with(Cell::get)
    }
    fn end(&self, start: u64) -> u64 {
        LATE_NS.with(Cell::get) - start
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, v: &u64) -> f64 {
        // A wake-up exactly on its deadline still counts 1 ns, so that criterion's iteration
        // estimate stays finite.
        (*v).max(1) as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &NsFormatter
    }
}

/// One period of the real loop: wait for the deadline, run the tick, hand the sample over.
struct Period {
    tick: Tick<AnyBackend>,
    pacer: Pacer,
    rt_end: microgripd::rt_link::RtEnd,
    /// Every wake-up of the current case, for the percentiles criterion does not give.
    histogram: LatencyHistogram,
}

impl Period {
    #[inline]
    fn run(&mut self) {
        let (woke, late) = self.pacer.wait();
        LATE_NS.with(|c| c.set(c.get() + late.max(1)));
        self.histogram.record(late);
        let s = self.tick.step(woke);
        use microgripd::control_loop::TickHooks;
        TickHooks::<AnyBackend>::after_step(&mut self.rt_end, &s);
        self.pacer.advance(now_ns());
    }
}

fn lateness(c: &mut Criterion<Lateness>) {
    let spec = Config::embedded_default();
    let shared = std::sync::Arc::new(microgripd::stats::SharedStats::default());
    let (rt_end, mut ipc_end) = microgripd::rt_link::link(16_384, std::sync::Arc::clone(&shared));
    // The IPC side, created before the real-time set-up so it stays SCHED_OTHER.
    std::thread::spawn(move || {
        loop {
            while ipc_end.samples.pop().is_some() {}
            std::thread::sleep(Duration::from_micros(500));
        }
    });
    let mut tick = Tick::new(&spec, backend::open(&spec).expect("backend")).expect("tick");
    tick.apply(TickCommand::SetDeflections {
        um: [2.5, 2.5],
        speed_um_s: 0.0,
        shaping: microgrip_wire::Shaping::Default,
    })
    .expect("setpoint");
    let report = rt::setup_current_thread(spec.loop_.cpu, spec.loop_.sched_fifo_priority);
    if !report.is_realtime() {
        eprintln!(
            "lateness: NOT REAL-TIME ({}): the figures are not the loop's",
            report.failures().join("; ")
        );
    }
    let mut period = Period {
        tick,
        pacer: Pacer::new(spec.loop_.period_ns, 0),
        rt_end,
        histogram: LatencyHistogram::default(),
    };
    let mut g = c.benchmark_group("lateness");
    // The budget is lateness, not wall time: criterion's estimate from the warm-up makes it
    // some 100 000 wake-ups sleeping (~18 us late each) and 20 000-40 000 spinning (~1 us
    // each, the rare late one weighing most), a few seconds of wall time per case.
    for (name, spin_us, budget) in [
        ("sleep-only", 0i64, Duration::from_secs(5)),
        ("spin-25us", 25, Duration::from_secs(1)),
    ] {
        g.measurement_time(budget);
        period.pacer = Pacer::new(spec.loop_.period_ns, spin_us * 1000);
        period.histogram = LatencyHistogram::default();
        g.bench_function(name, |b| b.iter(|| period.run()));
        let h = &period.histogram;
        let us = |ns: u64| ns as f64 / 1e3;
        println!(
            "lateness/{name}: {} wake-ups, p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us",
            h.total(),
            us(h.quantile_ns(0.5)),
            us(h.quantile_ns(0.99)),
            us(h.quantile_ns(0.999)),
            us(h.max_ns())
        );
    }
    g.finish();
}

fn config() -> Criterion<Lateness> {
    // The budgets are in lateness, not in wall time (the group sets each case's).
    Criterion::default()
        .with_measurement(Lateness)
        .warm_up_time(Duration::from_millis(20))
        .sample_size(50)
}

criterion_group! {
    name = benches;
    config = config();
    targets = lateness
}
criterion_main!(benches);
