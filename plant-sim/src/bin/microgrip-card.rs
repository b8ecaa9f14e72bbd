//! `microgrip-card`: the emulated DAQ card. Both arms of the simulated plant run here, in
//! their own process and on the card's own free-running clock, the way a card's converters run
//! independently of the host loop: an analog-output write takes effect from the moment it was
//! written (within a quarter of the conversion period), and an analog-input read returns the
//! latest conversion. The interposer library (`libmicrogrip_comedi_preload.so`) lets libcomedi
//! reach it as the device configured here.
//!
//! ```text
//! microgrip-card --config config/card.ron [--device PATH] [--seconds S] [--cpu C] [--priority P | --no-realtime]
//! ```
//! By default the card's clock runs at SCHED_FIFO 70 pinned to CPU 0 with its memory locked,
//! as a card's converters run regardless of the host's load: unpinned and at normal priority
//! it was starved by the daemon's own loop (stale samples, a compute max of 100 ms). It says
//! loudly when it cannot, when it runs without real time (`--no-realtime`), and when its CPU
//! already has another process's real-time thread.
//! SIGTERM / SIGINT: exit 0 (the registers file stays, so a restarted card serves hosts that
//! still have the device open).

use microgrip_plant_sim::card::dac::DacSchedule;
use microgrip_plant_sim::card::shm::{CardMapping, LAYOUT_VERSION, MAGIC, now_ns};
use microgrip_plant_sim::card::{AI_CHANNELS, AO_CHANNELS, SUBSTEPS};
use microgrip_plant_sim::config::{CardConfig, CardSpec};
use microgrip_plant_sim::gripper::GripperPlant;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::Relaxed);
}

const HELP: &str = "\
microgrip-card: the emulated DAQ card (an NI PXI-6259 running both simulated arms)

usage: microgrip-card --config FILE [--device PATH] [--seconds S] [--cpu C] [--priority P | --no-realtime]

  --config FILE    the card's configuration (config/card.ron)
  --device PATH    the device it emulates (default: the config's, /dev/comedi0)
  --seconds S      stop after S seconds (default: until SIGTERM or SIGINT)
  --cpu C          the CPU of the card's clock (default 0: not the daemon's loop.cpu, 1 in hil.ron)
  --priority P     its SCHED_FIFO priority, 1..99 (default 70, below the daemon's loop)
  --no-realtime    an ordinary process instead (warned: the daemon's loop starves it)
  -h, --help       this text

Exit codes: 0 stopped by a signal or after --seconds, 1 failure, 2 usage, 78 configuration error.
The daemon reaches it through libcomedi with the interposer:
  LD_PRELOAD=target/release/libmicrogrip_comedi_preload.so MICROGRIP_CARD_DEVICE=/dev/comedi0 \\
      target/release/microgripd --config config/hil.ron
";

fn usage(why: &str) -> ExitCode {
    eprintln!(
        "microgrip-card: {why}\nusage: microgrip-card --config FILE [--device PATH] [--seconds S] [--cpu C] [--priority P | --no-realtime] (--help says more)"
    );
    ExitCode::from(2)
}

/// Where the card's clock runs by default: CPU 0 (the shipped configs put the daemon's loop
/// on CPU 1) at SCHED_FIFO 70 (the daemon's loop runs at 80).
const DEFAULT_CPU: usize = 0;
const DEFAULT_PRIORITY: i32 = 70;

fn load(path: &str, device: Option<String>) -> Result<CardSpec, String> {
    // A regular file of at most 1 MiB: a FIFO or /dev/zero must not hang or exhaust the card.
    let text =
        microgrip_wire::file::read_regular(path, 1 << 20).map_err(|e| format!("{path}: {e}"))?;
    let mut cfg: CardConfig = ron::from_str(&text).map_err(|e| format!("{path}: {e}"))?;
    if let Some(d) = device {
        cfg.device = d;
    }
    cfg.validate().map_err(|e| format!("{path}: {e}"))
}

/// SCHED_FIFO at `priority`, pinned and locked; each part that fails is said.
fn realtime(cpu: Option<usize>, priority: i32) {
    // SAFETY: mlockall has no memory-safety preconditions.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
        eprintln!(
            "microgrip-card: WARNING: mlockall failed: {}",
            std::io::Error::last_os_error()
        );
    }
    if let Some(c) = cpu {
        // SAFETY: a zeroed cpu_set_t is a valid empty set; c is below CPU_SETSIZE (checked).
        let r = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(c, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if r != 0 {
            eprintln!(
                "microgrip-card: WARNING: pin to CPU {c} failed: {}",
                std::io::Error::last_os_error()
            );
        }
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: a valid sched_param by reference.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
        eprintln!(
            "microgrip-card: WARNING: SCHED_FIFO {priority} failed ({}): the card's clock shares the CPU with everything else",
            std::io::Error::last_os_error()
        );
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (mut config, mut device, mut seconds) = (None, None, None::<f64>);
    let (mut cpu, mut priority, mut no_rt) = (None::<usize>, None::<i32>, false);
    let mut it = args.into_iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "-h" | "--help" => {
                print!("{HELP}");
                return ExitCode::SUCCESS;
            }
            "--config" => match it.next() {
                Some(c) => config = Some(c),
                None => return usage("--config needs a file"),
            },
            "--device" => match it.next() {
                Some(d) => device = Some(d),
                None => return usage("--device needs a path"),
            },
            "--seconds" => match it.next().map(|v| (v.parse::<f64>(), v)) {
                Some((Ok(s), _)) if s.is_finite() && s > 0.0 => seconds = Some(s),
                Some((_, v)) => {
                    eprintln!(
                        "microgrip-card: --seconds {v:?} is not a positive, finite number of seconds"
                    );
                    return ExitCode::from(2);
                }
                None => return usage("--seconds needs a number"),
            },
            "--cpu" => match it.next().and_then(|v| v.parse().ok()) {
                Some(c) if c < libc::CPU_SETSIZE as usize => cpu = Some(c),
                _ => return usage("--cpu needs a CPU number"),
            },
            "--priority" => match it.next().and_then(|v| v.parse().ok()) {
                Some(p) if (1..=99).contains(&p) => priority = Some(p),
                _ => return usage("--priority needs a SCHED_FIFO priority, 1..99"),
            },
            "--no-realtime" => no_rt = true,
            other => return usage(&format!("unknown argument {other:?}")),
        }
    }
    let Some(config) = config else {
        return usage("--config FILE is required");
    };
    if no_rt && priority.is_some() {
        return usage("--priority and --no-realtime exclude each other");
    }
    let spec = match load(&config, device) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("microgrip-card: configuration error: {e}");
            return ExitCode::from(78);
        }
    };
    for sig in [libc::SIGTERM, libc::SIGINT] {
        // SAFETY: a zeroed sigaction with an async-signal-safe handler (one atomic store).
        let r = unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_signal as *const () as usize;
            libc::sigemptyset(&mut sa.sa_mask);
            libc::sigaction(sig, &sa, std::ptr::null_mut())
        };
        if r != 0 {
            eprintln!(
                "microgrip-card: sigaction: {}",
                std::io::Error::last_os_error()
            );
            return ExitCode::FAILURE;
        }
    }
    let map = match CardMapping::create(&spec.device) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
            eprintln!(
                "microgrip-card: another microgrip-card already emulates {}",
                spec.device
            );
            return ExitCode::FAILURE;
        }
        Err(e) => {
            eprintln!(
                "microgrip-card: {}: {e}",
                microgrip_plant_sim::card::shm::shm_path(&spec.device)
            );
            return ExitCode::FAILURE;
        }
    };
    // SAFETY: PR_SET_TIMERSLACK takes an integer; a 50 us slack would stretch every period.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0) };
    let cpu = cpu.unwrap_or(DEFAULT_CPU);
    if no_rt {
        eprintln!(
            "microgrip-card: WARNING: running without real time (--no-realtime): the card's clock shares the CPUs with everything else, and a daemon's SCHED_FIFO loop starves it (stale samples, missed periods)"
        );
    } else {
        realtime(Some(cpu), priority.unwrap_or(DEFAULT_PRIORITY));
        let others = microgrip_wire::sched::realtime_threads_on(cpu);
        if !others.is_empty() {
            eprintln!(
                "microgrip-card: WARNING: CPU {cpu} already runs real-time threads of other processes ({}): the card's clock competes with them; give it another CPU (--cpu) or move them",
                microgrip_wire::sched::describe(&others, 4)
            );
        }
    }
    let shm = map.shm();
    if shm.heal_torn_sequence() {
        eprintln!(
            "microgrip-card: the analog-input block was left mid-write by a card that died; made whole again"
        );
    }
    let period_ns = (1e9 / spec.rate_hz as f64).round() as u64;
    let step_ns = period_ns / SUBSTEPS as u64;
    let mut plant = GripperPlant::new(spec.plant);
    let mut ai = [0.0f64; AI_CHANNELS as usize];
    // Writes from before this start are history: the outputs start at 0 V.
    let mut dacs: Vec<DacSchedule> = (0..AO_CHANNELS)
        .map(|ch| DacSchedule::new(shm.ao[ch as usize].head.load(Ordering::Acquire)))
        .collect();
    // Stalls longer than the catch-up, and the plant time they cost (ns).
    let (mut long_stalls, mut skipped_ns) = (0u64, 0u64);
    let mut t_plant = now_ns();
    let r = plant.read();
    ai[spec.ai_channels[0] as usize] = r[0].adc_v;
    ai[spec.ai_channels[1] as usize] = r[1].adc_v;
    shm.publish_ai(t_plant, &ai, 1);
    shm.rate_hz.store(spec.rate_hz, Ordering::Relaxed);
    shm.layout.store(LAYOUT_VERSION, Ordering::Relaxed);
    shm.pid.store(std::process::id(), Ordering::Relaxed);
    let generation = shm.generation.fetch_add(1, Ordering::Relaxed) + 1;
    shm.magic.store(MAGIC, Ordering::Release);
    eprintln!(
        "microgrip-card: emulating {} ({} {}) at {} Hz, generation {generation}; AI {:?}, AO {:?}",
        spec.device,
        microgrip_plant_sim::card::board::DRIVER_NAME,
        microgrip_plant_sim::card::board::BOARD_NAME,
        spec.rate_hz,
        spec.ai_channels,
        spec.ao_channels
    );
    // Saturating: a very long run (1e30 s) runs until stopped, not for a wrapped-around instant.
    let end = seconds.map(|s| t_plant.saturating_add((s * 1e9).min(u64::MAX as f64) as u64));
    // After a stall (SIGSTOP, host steal) the plant catches up at most this much; longer
    // gaps are skipped, as time the plant did not see.
    let max_catchup_steps = (0.02 / (step_ns as f64 * 1e-9)) as u64;
    let mut deadline = t_plant + period_ns;
    // Plant steps not yet counted as whole conversion periods.
    let mut substeps_since = 0u64;
    while !STOP.load(Ordering::Relaxed) && end.is_none_or(|e| t_plant < e) {
        let ts = libc::timespec {
            tv_sec: (deadline / 1_000_000_000) as libc::time_t,
            tv_nsec: (deadline % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: a valid absolute deadline; EINTR only ends the sleep early.
        unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        let now = now_ns();
        for &ch in &spec.ao_channels {
            dacs[ch as usize].take_writes(shm, ch);
        }
        let mut steps = now.saturating_sub(t_plant) / step_ns;
        if steps > max_catchup_steps {
            long_stalls += 1;
            skipped_ns += (steps - max_catchup_steps) * step_ns;
            t_plant += (steps - max_catchup_steps) * step_ns;
            // The card's clock ran on through them: its counter counts them.
            substeps_since += steps - max_catchup_steps;
            steps = max_catchup_steps;
        }
        for _ in 0..steps {
            // A write made before the middle of this step drives it.
            let mid = t_plant + step_ns / 2;
            plant.write([
                dacs[spec.ao_channels[0] as usize].value_at(mid),
                dacs[spec.ao_channels[1] as usize].value_at(mid),
            ]);
            t_plant += step_ns;
        }
        substeps_since += steps;
        if steps > 0 {
            let r = plant.read();
            ai[spec.ai_channels[0] as usize] = r[0].adc_v;
            ai[spec.ai_channels[1] as usize] = r[1].adc_v;
            let periods = substeps_since / SUBSTEPS as u64;
            substeps_since %= SUBSTEPS as u64;
            shm.publish_ai(t_plant, &ai, periods);
        }
        deadline += period_ns;
        if deadline <= now {
            deadline = now + period_ns - (now - deadline) % period_ns;
        }
    }
    let lost: u64 = dacs.iter().map(|d| d.lost).sum();
    eprintln!(
        "microgrip-card: stopping after {} conversions; {long_stalls} stalls longer than the 20 ms catch-up skipped {:.1} ms of plant time; {lost} analog-output writes lost{}",
        shm.conversions.load(Ordering::Relaxed),
        skipped_ns as f64 * 1e-6,
        if lost > 0 {
            " (the card process stalled longer than its register log of writes)"
        } else {
            ""
        }
    );
    ExitCode::SUCCESS
}
