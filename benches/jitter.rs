//! Jitter of the real control loop: SCHED_FIFO, pinned, the full two-arm HAC/LAC tick on the
//! simulated plant, with the link to an IPC-side thread that drains samples (as in the
//! daemon). Prints one JSON line with the wake-up lateness distribution, the compute time and
//! the missed periods. Compare it with cyclictest in the same conditions:
//! `benches/compare_cyclictest.sh` alternates both.
//!
//! cargo bench --bench jitter -- [--ticks N] [--cpu C] [--priority P] [--period-us US] [--spin-us US]

use microgrip_config::Config;
use microgripd::backend;
use microgripd::control_loop::{LoopParams, run};
use microgripd::lifecycle::Lifecycle;
use microgripd::rt;
use microgripd::rt_link::link;
use microgripd::stats::SharedStats;
use microgripd::tick::{Tick, TickCommand};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

fn arg<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> T {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() {
    // `cargo bench` passes --bench; everything else is ours.
    let args: Vec<String> = std::env::args().collect();
    let ticks: u64 = arg(&args, "--ticks", 200_000);
    let cpu: u32 = arg(&args, "--cpu", 1);
    let priority: u8 = arg(&args, "--priority", 80);
    let period_us: f64 = arg(&args, "--period-us", 50.0);
    let spin_us: f64 = arg(&args, "--spin-us", 25.0);
    let cfg = Config::embedded_default();
    let shared = Arc::new(SharedStats::default());
    let (mut rt_end, mut ipc_end) = link(16_384, Arc::clone(&shared));
    let done = Arc::new(AtomicBool::new(false));
    let done2 = Arc::clone(&done);
    // The IPC side, created before the RT set-up so it stays SCHED_OTHER: drains as the
    // daemon's IPC thread does (every 250 us).
    let drain = std::thread::spawn(move || {
        let mut n = 0u64;
        while !done2.load(Ordering::Acquire) {
            while ipc_end.samples.pop().is_some() {
                n += 1;
            }
            while ipc_end.acks.pop().is_some() {}
            std::thread::sleep(std::time::Duration::from_micros(250));
        }
        n
    });
    let mut tick = Tick::new(&cfg, backend::open(&cfg).expect("backend")).expect("tick");
    tick.apply(TickCommand::SetDeflections {
        um: [2.5, 2.5],
        speed_um_s: 0.0,
        shaping: microgrip_wire::Shaping::Default,
    })
    .expect("setpoint");
    let report = rt::setup_current_thread(cpu, priority);
    let params = LoopParams {
        period_ns: (period_us * 1e3).round() as i64,
        spin_ns: (spin_us * 1e3).round() as i64,
        max_consecutive_overruns: 0,
        max_ticks: Some(ticks),
        stats_every: 20_000,
        stall_after_ticks: None,
    };
    let s = run(&mut tick, &params, &Lifecycle::new(), &shared, &mut rt_end);
    done.store(true, Ordering::Release);
    let drained = drain.join().unwrap();
    let l = &s.lateness;
    let c = &s.compute;
    println!(
        "{{\"tool\":\"microgrip-loop\",\"period_us\":{period_us},\"spin_us\":{spin_us},\"cpu\":{cpu},\"priority\":{priority},\"realtime\":{},\"rt_failures\":{:?},\"ticks\":{},\"missed_periods\":{},\"samples_drained\":{drained},\"lateness_us\":{{\"p50\":{:.2},\"p99\":{:.2},\"p999\":{:.2},\"p9999\":{:.2},\"max\":{:.2}}},\"compute_us\":{{\"p50\":{:.2},\"p99\":{:.2},\"max\":{:.2}}}}}",
        report.is_realtime(),
        report.failures(),
        s.ticks,
        s.missed_periods,
        l.quantile_ns(0.5) as f64 / 1e3,
        l.quantile_ns(0.99) as f64 / 1e3,
        l.quantile_ns(0.999) as f64 / 1e3,
        l.quantile_ns(0.9999) as f64 / 1e3,
        l.max_ns() as f64 / 1e3,
        c.quantile_ns(0.5) as f64 / 1e3,
        c.quantile_ns(0.99) as f64 / 1e3,
        s.compute.max_ns() as f64 / 1e3,
    );
}
