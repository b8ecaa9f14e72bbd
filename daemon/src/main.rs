//! `microgripd`: runs the 20 kHz control loop of both arms on the configured backend.
//!
//! ```text
//! microgripd [--config FILE] [--name GRIPPER] [--allow-non-rt] [--run-ticks N] [--status-interval-s S]
//! ```
//! With no arguments it runs the simulated plant with the embedded `config/sim.ron`, serving
//! `microgrip/<ipc.name>/{state,telemetry,command}` over iceoryx2.
//! SIGTERM / SIGINT ramp both outputs to 0 V over `safety.stop_ramp_ms`, then exit 0.

use microgrip_config::{Config, ValidConfig};
use microgripd::backend::sim::SimBackend;
use microgripd::control_loop::{LoopParams, SharedStats, run};
use microgripd::ipc::{self, IpcParams};
use microgripd::rt;
use microgripd::rt_link::link;
use microgripd::tick::Tick;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    // Async-signal-safe: one atomic store.
    STOP.store(true, Ordering::Relaxed);
}

fn install_signal_handlers() {
    for sig in [libc::SIGTERM, libc::SIGINT] {
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_signal as *const () as usize;
            libc::sigemptyset(&mut sa.sa_mask);
            libc::sigaction(sig, &sa, std::ptr::null_mut());
        }
    }
}

struct Args {
    config: Option<String>,
    allow_non_rt: bool,
    run_ticks: Option<u64>,
    status_interval_s: f64,
    name: Option<String>,
}

const USAGE: &str =
    "usage: microgripd [--config FILE] [--allow-non-rt] [--run-ticks N] [--status-interval-s S]";

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        config: None,
        allow_non_rt: false,
        run_ticks: None,
        status_interval_s: 1.0,
        name: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(f) = it.next() {
        match f.as_str() {
            "--config" => a.config = Some(it.next().ok_or("--config needs a file")?),
            "--allow-non-rt" => a.allow_non_rt = true,
            "--name" => a.name = Some(it.next().ok_or("--name needs a gripper name")?),
            "--run-ticks" => {
                let v = it.next().ok_or("--run-ticks needs a number")?;
                a.run_ticks = Some(
                    v.parse()
                        .map_err(|_| format!("--run-ticks: {v:?} is not a tick count"))?,
                );
            }
            "--status-interval-s" => {
                let v = it.next().ok_or("--status-interval-s needs a number")?;
                a.status_interval_s = v
                    .parse()
                    .ok()
                    .filter(|x: &f64| x.is_finite() && *x > 0.0)
                    .ok_or(format!(
                        "--status-interval-s: {v:?} is not a positive number"
                    ))?;
            }
            "-h" | "--help" => return Err(String::new()),
            other => return Err(format!("unknown argument {other:?}")),
        }
    }
    Ok(a)
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            if !e.is_empty() {
                eprintln!("microgripd: {e}");
            }
            eprintln!("{USAGE}");
            return ExitCode::from(2);
        }
    };
    let cfg: ValidConfig = match &args.config {
        None => Config::embedded_default(),
        Some(path) => match Config::from_file(path) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("microgripd: configuration error: {e}");
                return ExitCode::from(78); // EX_CONFIG
            }
        },
    };
    // --name overrides ipc.name, checked by the same validation as the file.
    let cfg = match args.name {
        None => cfg,
        Some(n) => {
            let mut c = cfg.config.clone();
            c.ipc.name = n;
            match c.validate(&format!("{} with --name", cfg.origin)) {
                Ok(v) => v,
                Err(e) => {
                    eprintln!("microgripd: configuration error: {e}");
                    return ExitCode::from(78);
                }
            }
        }
    };
    let l = &cfg.config.loop_;
    eprintln!(
        "microgripd: config {} ({} Hz, backend sim, start mode {})",
        cfg.origin, l.rate_hz, cfg.start_mode
    );
    install_signal_handlers();

    // The reporter thread is created before the real-time set-up, so it stays SCHED_OTHER
    // and unpinned; the control loop never prints.
    let shared = Arc::new(SharedStats::default());
    let reporter_stats = Arc::clone(&shared);
    let interval = Duration::from_secs_f64(args.status_interval_s);
    let rate = l.rate_hz as f64;
    std::thread::spawn(move || {
        loop {
            std::thread::sleep(interval);
            let s = &reporter_stats;
            let g = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
            eprintln!(
                "microgripd: ticks {} ({:.1} s), missed periods {}, lateness p50 {:.1} us p99 {:.1} us p99.9 {:.1} us max {:.1} us, compute max {:.1} us",
                g(&s.ticks),
                g(&s.ticks) as f64 / rate,
                g(&s.missed_periods),
                g(&s.lateness_p50_ns) as f64 / 1e3,
                g(&s.lateness_p99_ns) as f64 / 1e3,
                g(&s.lateness_p999_ns) as f64 / 1e3,
                g(&s.lateness_max_ns) as f64 / 1e3,
                g(&s.compute_max_ns) as f64 / 1e3,
            );
        }
    });

    // The link's sample ring holds 0.8 s of ticks: slack for an IPC thread that stalls.
    let (mut rt_end, ipc_end) = link(16_384, Arc::clone(&shared));
    // The IPC thread is SCHED_OTHER and unpinned too; it owns every iceoryx2 port.
    let ipc_thread = match ipc::spawn(IpcParams::from_config(&cfg), ipc_end, Arc::clone(&shared)) {
        Ok(h) => h,
        Err(e) => {
            eprintln!("microgripd: cannot start: {e}");
            return ExitCode::FAILURE;
        }
    };
    eprintln!(
        "microgripd: serving microgrip/{}/{{state,telemetry,command}}",
        cfg.config.ipc.name
    );
    let mut tick = match Tick::new(&cfg, SimBackend::new(cfg.plant)) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("microgripd: cannot build the controllers: {e}");
            return ExitCode::FAILURE;
        }
    };
    let report = rt::setup_current_thread(l.cpu, l.sched_fifo_priority);
    shared
        .rt_flags
        .store(report.flags() as u64, Ordering::Relaxed);
    shared
        .realtime
        .store(report.is_realtime(), Ordering::Relaxed);
    for p in &report.parts {
        match &p.result {
            Ok(()) => eprintln!("microgripd: real-time {}: active", p.name),
            Err(e) => eprintln!("microgripd: real-time {}: FAILED: {e}", p.name),
        }
    }
    if !report.is_realtime() {
        let allowed = args.allow_non_rt || !l.require_realtime;
        eprintln!(
            "microgripd: WARNING: NOT REAL-TIME ({}). {}",
            report.failures().join("; "),
            if allowed {
                "Continuing because the config or --allow-non-rt allows it; the state reports it."
            } else {
                "Refusing to run: loop.require_realtime is true (pass --allow-non-rt to override)."
            }
        );
        if !allowed {
            shared.finished.store(true, Ordering::Release);
            let _ = ipc_thread.join();
            return ExitCode::FAILURE;
        }
    }
    let params = LoopParams {
        period_ns: (1e9 / rate).round() as i64,
        spin_ns: (l.spin_margin_us * 1e3).round() as i64,
        max_consecutive_overruns: l.max_consecutive_overruns,
        max_ticks: args.run_ticks,
        stats_every: l.rate_hz as u64,
    };
    let summary = run(&mut tick, &params, &STOP, &shared, &mut rt_end);
    let parked = tick.park();
    // The IPC thread publishes the last samples (the ramp), answers what is in flight, exits.
    shared.finished.store(true, Ordering::Release);
    if ipc_thread.join().is_err() {
        eprintln!("microgripd: the IPC thread panicked");
    }
    eprintln!(
        "microgripd: stopped after {} ticks, {} missed periods, lateness p50 {:.2} us p99 {:.2} us p99.9 {:.2} us max {:.1} us, compute p50 {:.2} us max {:.1} us, fault {}",
        summary.ticks,
        summary.missed_periods,
        summary.lateness.quantile_ns(0.5) as f64 / 1e3,
        summary.lateness.quantile_ns(0.99) as f64 / 1e3,
        summary.lateness.quantile_ns(0.999) as f64 / 1e3,
        summary.lateness.max_ns() as f64 / 1e3,
        summary.compute.quantile_ns(0.5) as f64 / 1e3,
        summary.compute.max_ns() as f64 / 1e3,
        summary.fault
    );
    if let Err(e) = parked {
        eprintln!("microgripd: could not park the outputs at 0 V: {e}");
        return ExitCode::FAILURE;
    }
    if shared.ipc_failed.load(Ordering::Acquire) {
        eprintln!(
            "microgripd: exiting with failure: the IPC thread was lost (outputs parked at 0 V)"
        );
        return ExitCode::FAILURE;
    }
    ExitCode::SUCCESS
}
