//! `microgripd`: runs the 20 kHz control loop of both arms on the configured backend.
//!
//! With no arguments it runs the simulated plant with the embedded `config/sim.ron`, serving
//! `microgrip/<ipc.name>/{state,telemetry,command}` over iceoryx2. SIGTERM / SIGINT ramp both
//! outputs to 0 V over `safety.stop_ramp_ms`, then exit 0.
//!
//! Exit codes: 0 done, 1 a failure a restart may cure, 2 usage, 78 (EX_CONFIG) a configuration
//! that cannot work (a restart will not help).

use clap::{Args, Parser, Subcommand};
use microgrip_config::{BackendSpec, Config, ConfigError, Spec};
use microgrip_wire::rt_flags;
use microgripd::backend::{self, Backend};
use microgripd::control_loop::{LoopParams, run};
use microgripd::ipc::{self, IpcParams};
use microgripd::lifecycle::Lifecycle;
use microgripd::notify::{Heartbeat, Notifier};
use microgripd::rt;
use microgripd::rt_link::link;
use microgripd::stats::SharedStats;
use microgripd::tick::Tick;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

const EX_CONFIG: u8 = 78;
/// EX_USAGE (sysexits.h): the command line is incomplete.
const EX_USAGE: u8 = 64;
/// How long the exit waits for the IPC threads to publish the last samples and end.
const IPC_EXIT_BOUND: Duration = Duration::from_secs(2);

#[derive(Parser)]
#[command(
    name = "microgripd",
    version,
    about = "The real-time control daemon of the piezo microgripper (20 kHz, both arms)",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Cmd>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the control loop (the default).
    Run(RunArgs),
    /// Print what the configured device offers and whether the config fits it.
    Probe(ConfigArg),
    /// Validate a configuration file and print what it configures.
    CheckConfig(ConfigArg),
    /// Open the configured backend, drive both outputs to 0 V and close it (the unit's
    /// ExecStopPost: after any end of the daemon, a card does not hold its last voltage).
    /// Refused while another process owns the card.
    Park(ParkArgs),
    /// Print the systemd unit for this configuration (deploy/install.sh writes it).
    Unit(UnitArgs),
}

#[derive(Args, Clone)]
struct UnitArgs {
    #[command(flatten)]
    config: ConfigArg,
    /// Where the installed configuration will be (ExecStart, ExecStopPost).
    #[arg(
        long,
        value_name = "FILE",
        default_value = "/etc/microgrip/microgripd.ron"
    )]
    installed_config: String,
    /// The installed microgripd binary.
    #[arg(long, value_name = "FILE", default_value = "/usr/local/bin/microgripd")]
    bin: String,
    /// The service's user.
    #[arg(long, default_value = "microgrip")]
    user: String,
    /// The service's group: its members may use the gripper.
    #[arg(long, default_value = "microgrip")]
    group: String,
    /// The CPUs the service may use (CPUAffinity=; default: this machine's online CPUs).
    #[arg(long, value_name = "LIST")]
    cpus: Option<String>,
    /// Print the mount unit of the domain's own tmpfs instead (needs --uid and --gid).
    #[arg(long)]
    mount: bool,
    /// The service user's numeric id (the domain tmpfs's owner).
    #[arg(long, requires = "mount")]
    uid: Option<u32>,
    /// The service group's numeric id (the domain tmpfs's group).
    #[arg(long, requires = "mount")]
    gid: Option<u32>,
    /// The domain tmpfs's size bound, MiB.
    #[arg(long, requires = "mount", default_value_t = microgripd::unit::DEFAULT_DOMAIN_SIZE_MIB,
          value_parser = clap::value_parser!(u32).range(4..=4096))]
    size_mib: u32,
    /// The domain tmpfs's bound on files.
    #[arg(long, requires = "mount", default_value_t = microgripd::unit::DEFAULT_DOMAIN_INODES,
          value_parser = clap::value_parser!(u32).range(256..=1_048_576))]
    inodes: u32,
}

#[derive(Args, Clone)]
struct ParkArgs {
    #[command(flatten)]
    config: ConfigArg,
    /// Write 0 V even though another process holds the card's lock file (a daemon that owns
    /// the card is refused anyway by the driver's subdevice locks).
    #[arg(long)]
    force: bool,
}

#[derive(Args, Clone)]
struct ConfigArg {
    /// Configuration file (default: the embedded config/sim.ron).
    #[arg(long, value_name = "FILE")]
    config: Option<String>,
}

#[derive(Args, Clone)]
struct RunArgs {
    #[command(flatten)]
    config: ConfigArg,
    /// Serve this gripper name instead of the config's `ipc.name` (`--gripper` is the same,
    /// as in gripctl).
    #[arg(long, visible_alias = "gripper", value_name = "GRIPPER")]
    name: Option<String>,
    /// Run even when a required real-time part fails (the state reports it).
    #[arg(long)]
    allow_non_rt: bool,
    /// Begin the final ramp after N ticks (bounded runs).
    #[arg(long, value_name = "N")]
    run_ticks: Option<u64>,
    /// Seconds between status lines on stderr.
    #[arg(long, value_name = "S", default_value_t = 1.0, value_parser = positive_seconds)]
    status_interval_s: f64,
    /// Fault injection for the watchdog test: the control loop stops advancing after this
    /// many milliseconds while the other threads run on. Not for use with hardware.
    #[arg(long, value_name = "MS", hide = true)]
    inject_stall_after_ms: Option<u64>,
    /// Fault injection for the set-up bound's test: this iceoryx2 prefix instead of a random
    /// one in a `Dir` domain. Not for deployments.
    #[arg(long, value_name = "PREFIX", hide = true)]
    inject_ipc_prefix: Option<String>,
}

fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 86_400.0 => Ok(v),
        _ => Err(format!("{s:?} is not a number of seconds in (0, 86400]")),
    }
}

/// The lifecycle shared with the signal handler.
static LIFE: Lifecycle = Lifecycle::new();

extern "C" fn on_signal(_: libc::c_int) {
    // Async-signal-safe: one atomic store.
    LIFE.request_stop();
}

fn install_signal_handlers() -> std::io::Result<()> {
    for sig in [libc::SIGTERM, libc::SIGINT] {
        // SAFETY: a zeroed sigaction is valid (no flags, empty mask after sigemptyset); the
        // handler is an extern "C" fn that only stores an atomic (async-signal-safe).
        let r = unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_signal as *const () as usize;
            libc::sigemptyset(&mut sa.sa_mask);
            libc::sigaction(sig, &sa, std::ptr::null_mut())
        };
        if r != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

fn load(c: &ConfigArg) -> Result<Spec, ConfigError> {
    match &c.config {
        None => Ok(Config::embedded_default()),
        Some(path) => Config::from_file(path),
    }
}

fn config_failure(e: &ConfigError) -> ExitCode {
    eprintln!("microgripd: configuration error: {e}");
    ExitCode::from(EX_CONFIG)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        None => run_daemon(cli.run),
        Some(Cmd::Run(a)) => run_daemon(a),
        Some(Cmd::Probe(a)) => probe(&a),
        Some(Cmd::Park(a)) => park(&a),
        Some(Cmd::Unit(a)) => unit(&a),
        Some(Cmd::CheckConfig(a)) => match load(&a) {
            Ok(s) => {
                println!(
                    "{}: valid; backend {}, {} Hz, start mode {}, gripper {:?}",
                    s.origin,
                    s.backend.name(),
                    s.loop_.rate_hz,
                    s.controller.start_mode,
                    s.ipc.name
                );
                ExitCode::SUCCESS
            }
            Err(e) => config_failure(&e),
        },
    }
}

fn probe(a: &ConfigArg) -> ExitCode {
    let spec = match load(a) {
        Ok(s) => s,
        Err(e) => return config_failure(&e),
    };
    match &spec.backend {
        BackendSpec::Sim(_) => {
            println!(
                "{}: backend sim (the in-process simulated plant): there is no device to probe",
                spec.origin
            );
            ExitCode::SUCCESS
        }
        BackendSpec::Comedi(c) => match backend::comedi::probe(c, &spec.gripper, &spec.safety) {
            Err(e) => {
                eprintln!("microgripd: probe: {e}");
                ExitCode::FAILURE
            }
            Ok(p) => {
                print!("{}", p.info.describe());
                match &p.owner {
                    Some((pid, comm)) => println!("owner: {comm} (pid {pid}) holds the card"),
                    None => println!("owner: none (the card is free)"),
                }
                println!("config {} against {}:", spec.origin, c.device);
                for check in &p.checks {
                    match check {
                        Ok(what) => println!("  ok    {what}"),
                        Err(m) => println!("  FAIL  {m}"),
                    }
                }
                if p.fits() {
                    println!("the configuration fits the device");
                    ExitCode::SUCCESS
                } else {
                    println!("the configuration does NOT fit the device");
                    ExitCode::from(EX_CONFIG)
                }
            }
        },
    }
}

fn park(a: &ParkArgs) -> ExitCode {
    let spec = match load(&a.config) {
        Ok(s) => s,
        Err(e) => return config_failure(&e),
    };
    if let BackendSpec::Sim(_) = spec.backend {
        println!(
            "{}: backend sim: nothing to park (the simulated plant lived in the daemon's process)",
            spec.origin
        );
        return ExitCode::SUCCESS;
    }
    let mut b = match backend::open_with(&spec, backend::comedi::OpenOptions::park(a.force)) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("microgripd: park: cannot open the backend: {e}");
            return if e.is_config_error() {
                ExitCode::from(EX_CONFIG)
            } else {
                ExitCode::FAILURE
            };
        }
    };
    let parked = b.park();
    let closed = b.close();
    match parked.and(closed) {
        Ok(()) => {
            println!("{}: both outputs at 0 V", b.name());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("microgripd: park: {e}");
            ExitCode::FAILURE
        }
    }
}

fn unit(a: &UnitArgs) -> ExitCode {
    let spec = match load(&a.config) {
        Ok(s) => s,
        Err(e) => return config_failure(&e),
    };
    if a.mount {
        let (Some(uid), Some(gid)) = (a.uid, a.gid) else {
            eprintln!("microgripd: unit --mount: give the service's --uid and --gid (numbers)");
            return ExitCode::from(EX_USAGE);
        };
        let m = microgripd::unit::MountParams {
            uid,
            gid,
            size_mib: a.size_mib,
            inodes: a.inodes,
        };
        return print_rendered(microgripd::unit::render_mount(&spec, &m));
    }
    let cpus = a.cpus.clone().unwrap_or_else(|| {
        std::fs::read_to_string("/sys/devices/system/cpu/online")
            .map(|s| s.trim().to_string())
            .unwrap_or_else(|_| spec.loop_.cpu.to_string())
    });
    let u = microgripd::unit::UnitParams {
        bin: a.bin.clone(),
        config: a.installed_config.clone(),
        user: a.user.clone(),
        group: a.group.clone(),
        cpus,
    };
    print_rendered(microgripd::unit::render(&spec, &u))
}

/// A rendered unit on stdout, or why it could not be rendered (exit 78).
fn print_rendered<E: std::fmt::Display>(rendered: Result<String, E>) -> ExitCode {
    match rendered {
        Ok(text) => {
            print!("{text}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("microgripd: unit: {e}");
            ExitCode::from(EX_CONFIG)
        }
    }
}

fn run_daemon(args: RunArgs) -> ExitCode {
    let spec = match load(&args.config) {
        Ok(s) => s,
        Err(e) => return config_failure(&e),
    };
    let spec = match &args.name {
        None => spec,
        Some(n) => {
            let origin = format!("{} with --name", spec.origin);
            match spec.with_name(n, &origin) {
                Ok(s) => s,
                Err(e) => return config_failure(&e),
            }
        }
    };
    let l = &spec.loop_;
    eprintln!(
        "microgripd: config {} ({} Hz, backend {}, start mode {})",
        spec.origin,
        l.rate_hz,
        spec.backend.name(),
        spec.controller.start_mode
    );
    if let Err(e) = install_signal_handlers() {
        eprintln!("microgripd: cannot install the SIGTERM/SIGINT handlers: {e}");
        return ExitCode::FAILURE;
    }
    if let Err(e) = microgripd::fault_signals::install(&LIFE) {
        eprintln!("microgripd: cannot install the SIGBUS/SIGSEGV handler: {e}");
        return ExitCode::FAILURE;
    }

    let notifier = match Notifier::from_env() {
        Ok(n) => n,
        Err(e) => {
            eprintln!("microgripd: systemd notification is OFF: {e}");
            Notifier::none()
        }
    };
    if let Some(w) = notifier.watchdog() {
        eprintln!(
            "microgripd: systemd watchdog {} ms: heartbeats only while the loop advances",
            w.as_millis()
        );
    }
    let notifier = Arc::new(notifier);

    // The supervisor thread is created before the real-time set-up, so it stays SCHED_OTHER
    // and unpinned; the control loop never prints.
    let shared = Arc::new(SharedStats::default());
    if let Err(e) = spawn_supervisor(
        Arc::clone(&shared),
        Arc::clone(&notifier),
        args.status_interval_s,
        l.rate_hz,
    ) {
        eprintln!("microgripd: cannot start the supervisor thread: {e}");
        return ExitCode::FAILURE;
    }

    let life: &'static Lifecycle = &LIFE;
    // The link's sample ring holds 0.8 s of ticks: slack for an IPC thread that stalls.
    let (mut rt_end, ipc_end) = link(16_384, Arc::clone(&shared));
    // The services come first: a second daemon of the same name is refused before it touches
    // the card. The IPC thread is SCHED_OTHER and unpinned too; it owns every iceoryx2 port.
    let mut ipc_params = IpcParams::from_spec(&spec);
    ipc_params.fixed_prefix = args.inject_ipc_prefix.clone();
    let ipc_thread = match ipc::spawn(ipc_params, ipc_end, Arc::clone(&shared), life) {
        Ok(h) => h,
        Err(e) => {
            eprintln!("microgripd: cannot start: {e}");
            // A domain that cannot be trusted or reached stays so across restarts.
            return match e {
                ipc::server::PortsError::Domain(
                    microgrip_wire::domain::DomainError::Unsafe { .. }
                    | microgrip_wire::domain::DomainError::NotPermitted { .. },
                ) => ExitCode::from(EX_CONFIG),
                // SIGTERM during start-up: nothing was driven yet.
                ipc::server::PortsError::Interrupted => ExitCode::SUCCESS,
                _ => ExitCode::FAILURE,
            };
        }
    };
    let finish_ipc = |life: &Lifecycle, threads: ipc::IpcThreads| {
        life.mark_finished();
        match threads.join_within(IPC_EXIT_BOUND) {
            Some(true) => {}
            Some(false) => eprintln!("microgripd: an IPC thread panicked"),
            // A stalled IPC thread must not keep the process (its outputs are parked already):
            // the exit ends it.
            None => eprintln!(
                "microgripd: the IPC threads did not end within {IPC_EXIT_BOUND:?}; exiting without them"
            ),
        }
    };
    eprintln!(
        "microgripd: serving microgrip/{}/{{state,telemetry,command}}",
        spec.ipc.name
    );
    let backend = match backend::open(&spec) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("microgripd: cannot open the backend: {e}");
            finish_ipc(life, ipc_thread);
            return if e.is_config_error() {
                ExitCode::from(EX_CONFIG)
            } else {
                ExitCode::FAILURE
            };
        }
    };
    eprintln!("microgripd: backend {} open", backend.name());
    let mut tick = match Tick::new(&spec, backend) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("microgripd: {e}");
            finish_ipc(life, ipc_thread);
            return ExitCode::FAILURE;
        }
    };
    let report = rt::setup_current_thread(l.cpu, l.sched_fifo_priority);
    shared.rt_flags.store(report.flags(), Ordering::Relaxed);
    for p in &report.parts {
        match &p.result {
            Ok(()) => eprintln!("microgripd: real-time {}: active", p.name()),
            Err(e) => eprintln!("microgripd: real-time {}: FAILED: {e}", p.name()),
        }
    }
    // Another process's real-time thread on the loop's CPU takes the CPU from the loop
    // (a second daemon, an emulated card left there): said before the loop starts.
    let competing = microgrip_wire::sched::realtime_threads_on(l.cpu as usize);
    if !competing.is_empty() {
        eprintln!(
            "microgripd: WARNING: the control loop's CPU {} also runs real-time threads of other processes: {}. They compete with the loop (missed periods, stale samples): move them to another CPU (microgrip-card --cpu 0) or choose another loop.cpu",
            l.cpu,
            microgrip_wire::sched::describe(&competing, 4)
        );
    }
    if !report.is_realtime() {
        let allowed = args.allow_non_rt || !l.require_realtime;
        let missing = rt_flags::names(rt_flags::REQUIRED & !report.flags()).join(", ");
        eprintln!(
            "microgripd: WARNING: NOT REAL-TIME (missing: {missing}; {}). {}",
            report.failures().join("; "),
            if allowed {
                "Continuing because the config or --allow-non-rt allows it; the state reports it."
            } else {
                "Refusing to run: loop.require_realtime is true (pass --allow-non-rt to override)."
            }
        );
        if !allowed {
            let _ = tick.backend_mut().close();
            finish_ipc(life, ipc_thread);
            return ExitCode::FAILURE;
        }
    }
    let mut params = LoopParams::from_spec(l, args.run_ticks);
    if let Some(ms) = args.inject_stall_after_ms {
        eprintln!("microgripd: FAULT INJECTION: the control loop stalls after {ms} ms");
        params.stall_after_ticks = Some((ms * l.rate_hz as u64 / 1000).max(1));
    }
    // Everything is up: the real-time set-up, the backend, the services.
    if let Err(e) = notifier.send("READY=1\nSTATUS=running") {
        eprintln!("microgripd: could not notify systemd (READY=1): {e}");
    }
    let summary = run(&mut tick, &params, &LIFE, &shared, &mut rt_end);
    let parked = tick.park();
    let closed = tick.backend_mut().close();
    // The IPC thread publishes the last samples (the ramp), answers what is in flight, exits.
    finish_ipc(life, ipc_thread);
    let fault = summary
        .fault
        .map(|f| f.to_string())
        .unwrap_or_else(|| "none".into());
    eprintln!(
        "microgripd: stopped after {} ticks, {} missed periods, lateness p50 {:.2} us p99 {:.2} us p99.9 {:.2} us max {:.1} us, compute p50 {:.2} us max {:.1} us, fault {fault}",
        summary.ticks,
        summary.missed_periods,
        summary.lateness.quantile_ns(0.5) as f64 / 1e3,
        summary.lateness.quantile_ns(0.99) as f64 / 1e3,
        summary.lateness.quantile_ns(0.999) as f64 / 1e3,
        summary.lateness.max_ns() as f64 / 1e3,
        summary.compute.quantile_ns(0.5) as f64 / 1e3,
        summary.compute.max_ns() as f64 / 1e3,
    );
    if let Err(e) = parked.and(closed) {
        eprintln!("microgripd: could not park the outputs at 0 V: {e}");
        return ExitCode::FAILURE;
    }
    if life.ipc_lost() {
        eprintln!(
            "microgripd: exiting with failure: the IPC thread was lost (outputs parked at 0 V)"
        );
        return ExitCode::FAILURE;
    }
    ExitCode::SUCCESS
}

/// What a fault's value (`Tick::fault_at`) means, in words.
fn fault_value_text(code: microgrip_wire::FaultCode, value: f64) -> String {
    use microgrip_wire::FaultCode as F;
    match code {
        F::StrokeExceeded => format!("the measured deflection was {value:.3} um"),
        F::Saturated => format!("the command was held at its limit, {value:.1} V"),
        F::StaleSample => format!("{value:.0} ticks without a valid sample"),
        F::IoRead | F::IoWrite => std::io::Error::from_raw_os_error(value as i32).to_string(),
        F::Overrun => format!("{value:.0} consecutive missed periods"),
        F::Unknown(_) => format!("value {value}"),
    }
}

/// The supervisor (SCHED_OTHER): status lines on stderr every `interval_s`; for systemd,
/// `STATUS=` with mode, fault and missed periods, `WATCHDOG=1` only when both the tick
/// counter and the IPC thread's cycle counter moved since the last beat (a stalled loop, or a
/// stalled IPC thread, goes unheard even if every other thread runs), and `STOPPING=1` once
/// the final ramp starts.
fn spawn_supervisor(
    stats: Arc<SharedStats>,
    notifier: Arc<Notifier>,
    interval_s: f64,
    rate_hz: u32,
) -> std::io::Result<()> {
    let interval = Duration::from_secs_f64(interval_s);
    // Beats at half the watchdog period; 100 ms otherwise (STOPPING=1 is that prompt).
    let beat = notifier.watchdog().map_or(Duration::from_millis(100), |w| {
        (w / 2).min(Duration::from_millis(100))
    });
    let rate = rate_hz as f64;
    std::thread::Builder::new()
        .name("microgripd-sup".into())
        .spawn(move || {
            let mut heartbeat = Heartbeat::new(0, 0);
            let mut last_line = std::time::Instant::now();
            let mut said_stopping = false;
            let mut said_fault = 0u32;
            let mut lost = false;
            let mut send = |what: &str, n: &Notifier| {
                if let Err(e) = n.send(what)
                    && !lost
                {
                    eprintln!("microgripd: systemd notification failed ({what:?}): {e}");
                    lost = true;
                }
            };
            loop {
                std::thread::sleep(beat);
                let g = SharedStats::get;
                let s = &stats;
                let ticks = g(&s.ticks);
                if notifier.is_active() {
                    let ipc_cycles = g(&s.ipc_cycles);
                    if notifier.watchdog().is_some() && heartbeat.advanced(ticks, ipc_cycles) {
                        send("WATCHDOG=1", &notifier);
                    }
                    if LIFE.is_stopping() && !said_stopping {
                        send("STOPPING=1\nSTATUS=stopping: ramping the outputs to 0 V", &notifier);
                        said_stopping = true;
                    }
                }
                // A fault is said at once (within a beat), once, with its tick and value.
                let f = s.fault.load(Ordering::Acquire);
                if f != said_fault {
                    said_fault = f;
                    if let Some(fault) =
                        microgrip_wire::Fault::decode((f & 0xffff) as u16, (f >> 16) as u8, 0)
                    {
                        let value = f64::from_bits(s.fault_value_bits.load(Ordering::Relaxed));
                        eprintln!(
                            "microgripd: FAULT {fault} at tick {}: {}; the outputs go to 0 V (gripctl clear-fault to resume)",
                            s.fault_tick.load(Ordering::Relaxed),
                            fault_value_text(fault.code, value)
                        );
                    }
                }
                if last_line.elapsed() < interval {
                    continue;
                }
                last_line = std::time::Instant::now();
                let mode = microgrip_wire::mode_name(s.mode.load(Ordering::Relaxed) as u8);
                let f = s.fault.load(Ordering::Relaxed);
                let fault = microgrip_wire::Fault::decode((f & 0xffff) as u16, (f >> 16) as u8, 0)
                    .map_or("none".to_string(), |f| f.to_string());
                // Before the first tick the set-up is still running (READY=1 not sent yet).
                if notifier.is_active() && !said_stopping && ticks > 0 {
                    send(
                        &format!(
                            "STATUS=mode {mode}, fault {fault}, {} missed periods, {ticks} ticks",
                            g(&s.missed_periods)
                        ),
                        &notifier,
                    );
                }
                // Wall time since the first tick, beside the ticks' own time: they differ by
                // the missed periods (the ticks' time alone read as wall time). Lateness
                // figures are published once a second: before that there are none to show.
                let first = g(&s.first_tick_ns);
                let wall_s = if first > 0 {
                    (microgripd::clock::now_ns() as u64).saturating_sub(first) as f64 / 1e9
                } else {
                    0.0
                };
                let late_ticks = g(&s.lateness_ticks);
                let lateness = if late_ticks == 0 {
                    "lateness not measured yet (published each second)".to_string()
                } else {
                    format!(
                        "lateness over {late_ticks} ticks p50 {:.1} us p99 {:.1} us p99.9 {:.1} us max {:.1} us",
                        g(&s.lateness_p50_ns) as f64 / 1e3,
                        g(&s.lateness_p99_ns) as f64 / 1e3,
                        g(&s.lateness_p999_ns) as f64 / 1e3,
                        g(&s.lateness_max_ns) as f64 / 1e3,
                    )
                };
                eprintln!(
                    "microgripd: ticks {} in {wall_s:.1} s of wall time ({:.1} s of periods), mode {mode}, fault {fault}, missed periods {}, {lateness}, compute max {:.1} us",
                    ticks,
                    ticks as f64 / rate,
                    g(&s.missed_periods),
                    g(&s.compute_max_ns) as f64 / 1e3,
                );
            }
        })
        .map(|_| ())
}
