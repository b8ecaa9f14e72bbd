//! `gripctl`: the microgripd client on the command line. `gripctl --help` lists the
//! subcommands; `--gripper NAME` works anywhere; every value is checked before anything is
//! sent; `gripctl completions bash` prints shell completions.
//!
//! Exit codes: 0 ok, 1 failure, 2 usage, 3 rejected, 4 daemon not running or gone, 5 timeout,
//! 6 wire version mismatch, 7 the daemon is at its client capacity, 8 not permitted (not in
//! the group of the gripper's domain), 9 the domain's file system is full. `gripctl stop` goes through the stop event service
//! first, which needs no connection and reaches the daemon's control loop even when its IPC
//! thread does not answer: it exits 0 once the stop is delivered, and says when no
//! acknowledgement came.

use clap::{CommandFactory, Parser, Subcommand};
use microgrip_client::status::{StatusJson, lifecycle};
use microgrip_client::wire::{mode_name, rt_flags};
use microgrip_client::{ClientError, Gripper, Mode, Shaping, State};
use std::process::ExitCode;
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(
    name = "gripctl",
    version,
    about = "Command and watch a microgripd gripper",
    after_help = EXIT_CODES
)]
struct Cli {
    /// The gripper's name (the daemon's `ipc.name`, or its `--gripper`); `--name` is the same.
    #[arg(long, visible_alias = "name", global = true, default_value = "default", value_name = "NAME", value_parser = gripper_name)]
    gripper: String,
    #[command(subcommand)]
    command: Cmd,
}

const EXIT_CODES: &str = "\
Exit codes: 0 ok, 1 other failure, 2 usage, 3 rejected (the reason and the limit are printed),
4 daemon not running or gone, 5 timeout, 6 wire version mismatch, 7 the daemon at its client
capacity, 8 not permitted (not in the gripper's group, or another user's iceoryx2 directory),
9 the domain's file system full.";

#[derive(Subcommand)]
enum Cmd {
    /// List the grippers running on this machine (in this user's domain), with their state.
    List,
    /// Print the latest state.
    Status {
        /// One JSON object, units in the keys.
        #[arg(long)]
        json: bool,
    },
    /// Move both arms symmetrically to a grip opening.
    Open {
        /// The opening between the jaws (um).
        #[arg(value_parser = finite, allow_negative_numbers = true)]
        opening_um: f64,
        /// Reference speed per arm (um/s; default: the configured maximum).
        #[arg(long, value_parser = positive, allow_negative_numbers = true)]
        speed: Option<f64>,
        /// The feedforward for this motion: on, off, or default (the mode's configured one).
        #[arg(long, value_parser = parse_shaping, default_value = "default")]
        shaping: Shaping,
        /// Then wait until the opening is within this tolerance (um) for 10 ms.
        #[arg(long, value_parser = positive, value_name = "TOL_UM", allow_negative_numbers = true)]
        wait: Option<f64>,
        /// How long --wait may take (s).
        #[arg(long, value_parser = positive, default_value_t = 5.0, allow_negative_numbers = true)]
        timeout: f64,
    },
    /// Set each arm's inward deflection.
    Deflect {
        /// The left arm's inward deflection (um; within its configured stroke).
        #[arg(value_parser = finite, allow_negative_numbers = true)]
        left_um: f64,
        /// The right arm's inward deflection (um; within its configured stroke).
        #[arg(value_parser = finite, allow_negative_numbers = true)]
        right_um: f64,
        /// Reference speed per arm (um/s; default: the configured maximum).
        #[arg(long, value_parser = positive, allow_negative_numbers = true)]
        speed: Option<f64>,
    },
    /// Switch the control mode (bumpless).
    Mode {
        /// off (ramp to 0 V), open-loop, ppf (damping only), hac-lac (the paper's PPF + HAC)
        /// or rst. Motion is refused in off; out of off the arms hold where they are.
        #[arg(value_parser = mode_parser())]
        mode: Mode,
    },
    /// Ramp both outputs to 0 V, then mode off.
    Stop,
    /// Clear a fault (the daemon stays off at 0 V).
    ClearFault,
    /// Print the state repeatedly.
    Watch {
        /// Time between lines (ms).
        #[arg(long, value_parser = positive, default_value_t = 200.0, allow_negative_numbers = true)]
        interval_ms: f64,
        /// Stop after this many lines.
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        count: Option<u64>,
    },
    /// Record full-rate telemetry to an MCAP or a CSV file (fails if a batch was lost).
    Record {
        /// How long to record (s).
        #[arg(long, value_parser = positive, allow_negative_numbers = true)]
        seconds: f64,
        /// The file to write: every telemetry field of every tick.
        #[arg(long, value_name = "FILE")]
        out: std::path::PathBuf,
        /// `mcap` (Foxglove, PlotJuggler, ros2 bag: ros2msg schemas, CDR, zstd chunks) or
        /// `csv` (one row per tick). Default: `csv` for an `--out` ending in `.csv`, else `mcap`.
        #[arg(long, value_enum)]
        format: Option<RecordFormat>,
        /// Wait for the next command to take effect (from any client) and keep this much
        /// before it (ms), like a scope's pre-trigger; `--seconds` then counts from it.
        #[arg(long, value_parser = positive, value_name = "PRE_MS", allow_negative_numbers = true)]
        around_next_command: Option<f64>,
    },
    /// Serve a live page of the gripper (plots, state, controls) and the same channels over
    /// the Foxglove WebSocket protocol, on one port (docs/view.md). Runs until the daemon is
    /// gone or it is interrupted.
    View {
        /// Where to listen. Loopback admits this user, root and the members of the gripper's
        /// group (each connection's user is checked); beyond loopback needs --token-file.
        #[arg(long, default_value = "127.0.0.1:8787")]
        bind: std::net::SocketAddr,
        /// A file whose first line is the token every request must carry beyond loopback.
        #[arg(long, value_name = "FILE")]
        token_file: Option<std::path::PathBuf>,
        /// Serve the plots and the state without the controls.
        #[arg(long)]
        read_only: bool,
        /// Keep every n-th tick for the plots and Foxglove (20: 1 kHz of a 20 kHz loop).
        #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(1..=20000))]
        decimation: u32,
        /// Frames a second sent to each page.
        #[arg(long, default_value_t = 30.0, value_parser = positive, allow_negative_numbers = true)]
        fps: f64,
    },
    /// Print shell completions.
    Completions {
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, clap::ValueEnum)]
enum RecordFormat {
    Mcap,
    Csv,
}

fn gripper_name(s: &str) -> Result<String, String> {
    microgrip_client::wire::services::check_gripper_name(s).map(|()| s.to_string())
}

fn finite(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(format!("{s:?} is not a finite number")),
    }
}

fn positive(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 1e9 => Ok(v),
        _ => Err(format!("{s:?} is not a positive number")),
    }
}

/// The modes by name, listed in `--help` and in the error for an unknown one.
fn mode_parser() -> impl clap::builder::TypedValueParser<Value = Mode> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(Mode::ALL.map(Mode::name))
        .map(|s| s.parse::<Mode>().expect("a listed mode name parses"))
}

fn parse_shaping(s: &str) -> Result<Shaping, String> {
    Shaping::from_name(s).ok_or_else(|| {
        let names: Vec<&str> = Shaping::ALL.iter().map(|k| k.name()).collect();
        format!("unknown shaping {s:?} (expected one of {names:?})")
    })
}

fn line(s: &State) -> String {
    let t = &s.sample;
    format!(
        "tick {:>9}  {}  mode {:<9} fault {}  rt {}  opening {:>8.3} um (set {:>7.3})  L {:>6.3} um {:>7.2} V  R {:>6.3} um {:>7.2} V  missed {}  late p99 {:.1} us",
        t.tick,
        lifecycle(s),
        mode_name(t.mode),
        t.fault().map_or("none".to_string(), |f| f.to_string()),
        if s.realtime != 0 {
            "yes".to_string()
        } else {
            // What failed, not what holds (the list of active parts read as the missing ones).
            format!(
                "NO (missing {})",
                rt_flags::names(rt_flags::REQUIRED & !s.rt_flags).join(",")
            )
        },
        t.opening_um,
        t.opening_setpoint_um,
        t.left.measured_um,
        t.left.command_v,
        t.right.measured_um,
        t.right.command_v,
        s.missed_periods,
        s.lateness_p99_ns as f64 / 1e3
    )
}

enum Failure {
    Client(ClientError),
    Other(String),
}

impl From<ClientError> for Failure {
    fn from(e: ClientError) -> Self {
        Failure::Client(e)
    }
}

/// What ends the wait for a trigger: the first sample whose setpoints, mode or shaping differ
/// from the one before (a command took effect, whoever sent it).
fn commanded(
    prev: &microgrip_client::TelemetrySample,
    s: &microgrip_client::TelemetrySample,
) -> bool {
    prev.left.setpoint_um != s.left.setpoint_um
        || prev.right.setpoint_um != s.right.setpoint_um
        || prev.mode != s.mode
        || prev.shaping != s.shaping
}

/// Where `gripctl record` writes: MCAP (`microgrip_client::mcap`) or CSV
/// (`microgrip_client::csv`), the same samples and the same gaps either way.
enum Sink {
    // Boxed: the MCAP writer's state is over a kilobyte, the CSV writer's a hundred bytes.
    Mcap(Box<microgrip_client::mcap::McapRecorder<std::io::BufWriter<std::fs::File>>>),
    Csv(microgrip_client::csv::CsvWriter<std::io::BufWriter<std::fs::File>>),
}

impl Sink {
    fn write(&mut self, s: &microgrip_client::TelemetrySample) -> Result<(), String> {
        match self {
            Sink::Mcap(w) => w.write(s).map_err(|e| e.to_string()),
            Sink::Csv(w) => w.write(s).map_err(|e| e.to_string()),
        }
    }

    /// (samples, missed periods, lost ticks) so far.
    fn counts(&self) -> (u64, u64, u64) {
        match self {
            Sink::Mcap(w) => (
                w.gaps().samples,
                w.gaps().missed_periods,
                w.gaps().lost_ticks,
            ),
            Sink::Csv(w) => (w.rows, w.missed_periods, w.lost_ticks),
        }
    }

    fn finish(self, incomplete: Option<&str>) -> Result<(), String> {
        match self {
            Sink::Mcap(mut w) => {
                if let Some(why) = incomplete {
                    w.mark_incomplete(why);
                }
                let mut f = w.finish().map_err(|e| e.to_string())?;
                std::io::Write::flush(&mut f).map_err(|e| e.to_string())
            }
            Sink::Csv(mut w) => {
                if let Some(why) = incomplete {
                    w.mark_incomplete(why).map_err(|e| e.to_string())?;
                }
                w.flush().map_err(|e| e.to_string())
            }
        }
    }
}

/// `gripctl record`: every field of every tick into MCAP or CSV. With `pre_trigger_ms`, it
/// waits for the next command to take effect and keeps that much before it, as a scope's
/// pre-trigger, and `seconds` after it counted in the loop's periods (from the trigger's tick,
/// missed periods included): measured on this process's clock from when it saw the trigger,
/// the window came out short by however much later its last batch arrived than the
/// trigger's (1909 rows and 24 missed periods for 0.1 s, on a CI run). A daemon that goes away mid-recording leaves a file that says so (CSV: its last
/// line; MCAP: its `recording` metadata), and a non-zero exit.
fn record(
    g: &mut Gripper,
    seconds: f64,
    out: &std::path::Path,
    format: RecordFormat,
    pre_trigger_ms: Option<f64>,
) -> Result<(), Failure> {
    let sub = g.telemetry()?;
    let rate_hz = g.state()?.rate_hz;
    let shown = out.display().to_string();
    let failed = |e: String| Failure::Other(format!("{shown}: {e}"));
    let io = |e: std::io::Error| failed(e.to_string());
    // 1 MiB: the MCAP writer hands over a chunk at a time, and CSV's 15 MB a minute in 8 KiB
    // writes was a system call per 4 ms.
    let file = std::io::BufWriter::with_capacity(1 << 20, std::fs::File::create(out).map_err(io)?);
    let mut w = match format {
        RecordFormat::Csv => {
            Sink::Csv(microgrip_client::csv::CsvWriter::new(file, rate_hz).map_err(io)?)
        }
        RecordFormat::Mcap => Sink::Mcap(Box::new(
            microgrip_client::mcap::McapRecorder::new(
                file,
                &microgrip_client::mcap::RecordingInfo {
                    gripper: g.name().to_string(),
                    rate_hz,
                    recorder: format!("gripctl {}", env!("CARGO_PKG_VERSION")),
                },
            )
            .map_err(|e| failed(e.to_string()))?,
        )),
    };
    let mut batches = 0u64;
    // Pre-trigger: the last `pre` samples, until a command shows.
    let pre = pre_trigger_ms.map(|ms| ((ms * 1e-3 * rate_hz as f64).ceil() as usize).max(1));
    let mut ring: std::collections::VecDeque<microgrip_client::TelemetrySample> =
        std::collections::VecDeque::new();
    let mut prev: Option<microgrip_client::TelemetrySample> = None;
    let mut triggered_at: Option<Instant> = if pre.is_none() {
        Some(Instant::now())
    } else {
        None
    };
    // With a pre-trigger: the first tick past the window after the trigger.
    let post_ticks = (seconds * rate_hz as f64).ceil() as u64;
    let mut end_tick: Option<u64> = None;
    if pre.is_some() {
        eprintln!("gripctl: waiting for the next command to take effect (Ctrl-C to give up)");
    }
    let ended = 'recording: loop {
        if pre.is_none() && triggered_at.is_some_and(|t| t.elapsed().as_secs_f64() >= seconds) {
            break None;
        }
        let mut got = false;
        match sub.receive() {
            Err(e) => break Some(ClientError::from(e)),
            Ok(None) => {}
            Ok(Some(b)) => {
                got = true;
                batches += 1;
                for s in b.samples() {
                    if end_tick.is_some_and(|end| s.tick >= end) {
                        // The first sample at or past the window's end, kept: the periods the
                        // loop missed just before it are counted in it.
                        w.write(s).map_err(failed)?;
                        break 'recording None;
                    }
                    if triggered_at.is_none() {
                        if prev.is_some_and(|p| commanded(&p, s)) {
                            eprintln!(
                                "gripctl: triggered at tick {} (a command took effect); {} samples before it",
                                s.tick,
                                ring.len()
                            );
                            for r in ring.drain(..) {
                                w.write(&r).map_err(failed)?;
                            }
                            triggered_at = Some(Instant::now());
                            end_tick = Some(s.tick + post_ticks);
                        } else {
                            ring.push_back(*s);
                            if ring.len() > pre.unwrap_or(0) {
                                ring.pop_front();
                            }
                        }
                    }
                    if triggered_at.is_some() {
                        w.write(s).map_err(failed)?;
                    }
                    prev = Some(*s);
                }
            }
        }
        if !got {
            // Batches arrive every 3.2 ms and the subscriber's buffer holds 0.82 s of them
            // (`TELEMETRY_BUFFER`): a 10 ms nap drains it with margin, and waking a tenth as
            // often as at 1 ms took the recorder's system time from 2.3 s to a few tenths a
            // minute.
            std::thread::sleep(Duration::from_millis(10));
            // Detects a daemon that went away.
            if let Err(e) = g.state() {
                break Some(e);
            }
        }
    };
    let lost_batches = sub.lost_batches();
    let (samples, missed, lost) = w.counts();
    let why = ended
        .as_ref()
        .map(|e| format!("the recording ended early after {samples} samples: {e}"));
    w.finish(why.as_deref()).map_err(failed)?;
    eprintln!(
        "gripctl: recorded {samples} samples in {batches} batches to {shown} ({}): {missed} missed periods and {lost} lost ticks marked (missed_before, lost_before), {lost_batches} batches lost",
        match format {
            RecordFormat::Mcap => "MCAP",
            RecordFormat::Csv => "CSV",
        }
    );
    if let Some(e) = ended {
        eprintln!(
            "gripctl: {shown} is INCOMPLETE ({})",
            match format {
                RecordFormat::Mcap => "its `recording` metadata says so",
                RecordFormat::Csv => "its last line says so",
            }
        );
        return Err(e.into());
    }
    if lost_batches > 0 {
        return Err(Failure::Other(format!(
            "{lost_batches} telemetry batches were lost (the recording has gaps, marked in lost_before)"
        )));
    }
    Ok(())
}

/// A stop: through the stop event service first (no connection slot, no dependence on the
/// daemon's IPC thread: a full house or a stalled IPC thread cannot block it), then as a
/// command for the acknowledgement.
fn stop(gripper: &str) -> Result<(), Failure> {
    let notified = microgrip_client::notify_stop(gripper);
    let acked = Gripper::connect(gripper).and_then(|mut g| g.stop());
    match (notified, acked) {
        (_, Ok(ack)) => {
            accepted(ack);
            Ok(())
        }
        (Ok(()), Err(e)) => {
            println!("stop delivered through the stop service");
            eprintln!(
                "gripctl: no acknowledgement ({e}): the outputs ramp to 0 V if the daemon's control loop runs (systemd's watchdog restarts a daemon that stalls)"
            );
            Ok(())
        }
        (Err(_), Err(e)) => Err(e.into()),
    }
}

/// `gripctl list`: every gripper name published here, and what each says (or why it does not).
fn list() -> Result<(), Failure> {
    let names = microgrip_client::gripper_names().map_err(ClientError::from)?;
    if names.is_empty() {
        println!(
            "no gripper is running in {}",
            microgrip_client::wire::domain::Domain::for_client().describe()
        );
        return Ok(());
    }
    for n in names {
        match Gripper::connect(&n).and_then(|mut g| g.state()) {
            Ok(s) => println!("{n:<20} pid {:<8} {}", s.daemon_pid, line(&s)),
            Err(e) => println!("{n:<20} not answering: {e}"),
        }
    }
    Ok(())
}

fn accepted(ack: microgrip_client::Ack) {
    println!("accepted, effective at tick {}", ack.effective_tick);
}

fn run(cli: Cli) -> Result<(), Failure> {
    if let Cmd::Completions { shell } = cli.command {
        clap_complete::generate(
            shell,
            &mut Cli::command(),
            "gripctl",
            &mut std::io::stdout(),
        );
        return Ok(());
    }
    if let Cmd::Stop = cli.command {
        return stop(&cli.gripper);
    }
    if let Cmd::List = cli.command {
        return list();
    }
    if let Cmd::View {
        bind,
        token_file,
        read_only,
        decimation,
        fps,
    } = cli.command
    {
        return view(&cli.gripper, bind, token_file, read_only, decimation, fps);
    }
    let mut g = Gripper::connect(&cli.gripper)?;
    match cli.command {
        Cmd::Status { json: as_json } => {
            let s = g.state()?;
            if as_json {
                println!(
                    "{}",
                    serde_json::to_string(&StatusJson::of(&s))
                        .map_err(|e| Failure::Other(e.to_string()))?
                );
            } else {
                println!("{}", line(&s));
            }
        }
        Cmd::Open {
            opening_um,
            speed,
            shaping,
            wait,
            timeout,
        } => {
            let ack = g.move_opening_shaped_um(opening_um, speed.unwrap_or(0.0), shaping)?;
            accepted(ack);
            if let Some(tol) = wait {
                let s = g.wait_settled_after(&ack, tol, Duration::from_secs_f64(timeout))?;
                println!(
                    "settled: opening {:.3} um within {tol} um after {:.1} ms ({} ticks from tick {}; from the state, to about 1 ms), held 10 ms, at tick {}",
                    s.state.sample.opening_um,
                    s.settling_s * 1e3,
                    s.settling_ticks,
                    ack.effective_tick,
                    s.state.sample.tick
                );
            }
        }
        Cmd::Deflect {
            left_um,
            right_um,
            speed,
        } => accepted(g.set_deflections_um(left_um, right_um, speed.unwrap_or(0.0))?),
        Cmd::Mode { mode } => accepted(g.set_mode(mode)?),
        Cmd::Stop | Cmd::List | Cmd::View { .. } => unreachable!("handled before connecting"),
        Cmd::ClearFault => accepted(g.clear_fault()?),
        Cmd::Watch { interval_ms, count } => {
            let interval = Duration::from_secs_f64(interval_ms / 1e3);
            let mut n = 0;
            loop {
                println!("{}", line(&g.next_state(Duration::from_secs(2))?));
                n += 1;
                if count.is_some_and(|c| n >= c) {
                    break;
                }
                std::thread::sleep(interval);
            }
        }
        Cmd::Record {
            seconds,
            out,
            format,
            around_next_command,
        } => {
            let format = format.unwrap_or(
                if out
                    .extension()
                    .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
                {
                    RecordFormat::Csv
                } else {
                    RecordFormat::Mcap
                },
            );
            record(&mut g, seconds, &out, format, around_next_command)?
        }
        Cmd::Completions { .. } => unreachable!("handled above"),
    }
    Ok(())
}

fn view(
    gripper: &str,
    bind: std::net::SocketAddr,
    token_file: Option<std::path::PathBuf>,
    read_only: bool,
    decimation: u32,
    fps: f64,
) -> Result<(), Failure> {
    use microgrip_client::view::{ViewError, ViewOptions, hub::HubRates, serve};
    let token = match token_file {
        None => None,
        Some(f) => {
            let text = std::fs::read_to_string(&f)
                .map_err(|e| Failure::Other(format!("--token-file {}: {e}", f.display())))?;
            let t = text.lines().next().unwrap_or("").trim().to_string();
            if t.len() < 16
                || !t
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
            {
                return Err(Failure::Other(format!(
                    "--token-file {}: the token must be at least 16 characters of [A-Za-z0-9_-] (openssl rand -hex 16 makes one)",
                    f.display()
                )));
            }
            Some(t)
        }
    };
    let opts = ViewOptions {
        gripper: gripper.to_string(),
        bind,
        token,
        read_only,
        rates: HubRates {
            decimation,
            frame_hz: fps,
        },
    };
    microgrip_client::signals::stop_on_signals();
    let r = serve(&opts, |u| {
        // The first line of output, for scripts and tests: the URL to open.
        println!("view: {}", u.url);
        println!(
            "view: Foxglove: open a connection to {} (Foxglove WebSocket)",
            u.foxglove_url
        );
        use std::io::Write;
        let _ = std::io::stdout().flush();
    });
    match r {
        Ok(()) => {
            eprintln!("view: stopped");
            Ok(())
        }
        Err(ViewError::Client(e)) => Err(Failure::Client(e)),
        Err(e) => Err(Failure::Other(e.to_string())),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Client(e)) => {
            eprintln!("gripctl: {e}");
            ExitCode::from(match e {
                ClientError::Rejected { .. } => 3,
                ClientError::DaemonNotRunning(_) | ClientError::DaemonGone(_) => 4,
                ClientError::Timeout => 5,
                ClientError::VersionMismatch { .. } => 6,
                ClientError::BadName(_) => 2,
                ClientError::Full { .. } => 7,
                ClientError::NotPermitted(_) => 8,
                ClientError::DomainFull(_) => 9,
                ClientError::Domain(_) => 1,
                ClientError::Ipc(_) => 1,
            })
        }
        Err(Failure::Other(e)) => {
            eprintln!("gripctl: {e}");
            ExitCode::FAILURE
        }
    }
}
