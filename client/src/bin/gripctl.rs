//! `gripctl`: the microgripd client on the command line.
//!
//! ```text
//! gripctl [--gripper NAME] status [--json]
//! gripctl [--gripper NAME] open UM [--speed UM_S] [--wait TOL_UM]
//! gripctl [--gripper NAME] deflect LEFT_UM RIGHT_UM [--speed UM_S]
//! gripctl [--gripper NAME] mode off|open-loop|ppf|hac-lac|rst
//! gripctl [--gripper NAME] stop | clear-fault
//! gripctl [--gripper NAME] watch [--interval-ms MS] [--count N]
//! gripctl [--gripper NAME] record --seconds S --out FILE.csv
//! ```
//! Exit codes: 0 ok, 1 failure, 2 usage, 3 rejected, 4 daemon not running or gone, 5 timeout.

use microgrip_client::{ClientError, Gripper, Mode, State};
use serde::Serialize;
use std::io::Write;
use std::process::ExitCode;
use std::time::{Duration, Instant};

const USAGE: &str = "usage: gripctl [--gripper NAME] <status [--json] | open UM [--speed UM_S] [--wait TOL_UM] | deflect LEFT_UM RIGHT_UM [--speed UM_S] | mode NAME | stop | clear-fault | watch [--interval-ms MS] [--count N] | record --seconds S --out FILE.csv>";

#[derive(Serialize)]
struct ArmJson {
    setpoint_um: f64,
    reference_um: f64,
    measured_um: f64,
    command_v: f64,
}

#[derive(Serialize)]
struct StatusJson {
    tick: u64,
    time_s: f64,
    rate_hz: u32,
    daemon_pid: u32,
    mode: &'static str,
    fault: u32,
    realtime: bool,
    rt_flags: u32,
    cpu: u32,
    opening_um: f64,
    opening_setpoint_um: f64,
    rest_gap_um: f64,
    left: ArmJson,
    right: ArmJson,
    missed_periods: u64,
    lateness_p50_us: f64,
    lateness_p99_us: f64,
    lateness_p999_us: f64,
    lateness_max_us: f64,
    compute_last_us: f64,
    compute_max_us: f64,
    commands_accepted: u64,
    commands_rejected: u64,
    samples_dropped: u64,
}

fn mode_name(code: u8) -> &'static str {
    Mode::from_code(code).map(Mode::name).unwrap_or("unknown")
}

fn json(s: &State) -> StatusJson {
    let arm = |a: &microgrip_client::wire::ArmSample| ArmJson {
        setpoint_um: a.setpoint_um,
        reference_um: a.reference_um,
        measured_um: a.measured_um,
        command_v: a.command_v,
    };
    let us = |ns: u64| ns as f64 / 1e3;
    StatusJson {
        tick: s.tick,
        time_s: s.time_ns as f64 / 1e9,
        rate_hz: s.rate_hz,
        daemon_pid: s.daemon_pid,
        mode: mode_name(s.mode),
        fault: s.fault,
        realtime: s.realtime,
        rt_flags: s.rt_flags,
        cpu: s.cpu,
        opening_um: s.opening_um,
        opening_setpoint_um: s.opening_setpoint_um,
        rest_gap_um: s.rest_gap_um,
        left: arm(&s.left),
        right: arm(&s.right),
        missed_periods: s.missed_periods,
        lateness_p50_us: us(s.lateness_p50_ns),
        lateness_p99_us: us(s.lateness_p99_ns),
        lateness_p999_us: us(s.lateness_p999_ns),
        lateness_max_us: us(s.lateness_max_ns),
        compute_last_us: us(s.compute_last_ns),
        compute_max_us: us(s.compute_max_ns),
        commands_accepted: s.commands_accepted,
        commands_rejected: s.commands_rejected,
        samples_dropped: s.samples_dropped,
    }
}

fn line(s: &State) -> String {
    format!(
        "tick {:>9}  mode {:<9} fault {}  rt {}  opening {:>8.3} um (set {:>7.3})  L {:>6.3} um {:>7.2} V  R {:>6.3} um {:>7.2} V  missed {}  late p99 {:.1} us",
        s.tick,
        mode_name(s.mode),
        s.fault,
        if s.realtime { "yes" } else { "NO" },
        s.opening_um,
        s.opening_setpoint_um,
        s.left.measured_um,
        s.left.command_v,
        s.right.measured_um,
        s.right.command_v,
        s.missed_periods,
        s.lateness_p99_ns as f64 / 1e3
    )
}

enum Failure {
    Usage(String),
    Client(ClientError),
    Other(String),
}

impl From<ClientError> for Failure {
    fn from(e: ClientError) -> Self {
        Failure::Client(e)
    }
}

fn num(name: &str, v: Option<&String>) -> Result<f64, Failure> {
    let v = v.ok_or_else(|| Failure::Usage(format!("{name} needs a value")))?;
    v.parse::<f64>()
        .map_err(|_| Failure::Usage(format!("{name}: {v:?} is not a number")))
}

fn flag<'a>(args: &'a [String], name: &str) -> Option<&'a String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
}

fn record(g: &mut Gripper, seconds: f64, out: &str) -> Result<(), Failure> {
    g.state()?;
    let sub = g.telemetry()?;
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(out).map_err(|e| Failure::Other(format!("{out}: {e}")))?,
    );
    let w = |f: &mut std::io::BufWriter<std::fs::File>, s: String| {
        f.write_all(s.as_bytes())
            .map_err(|e| Failure::Other(format!("{out}: {e}")))
    };
    w(&mut f, "tick,time_s,mode,fault,opening_um,left_setpoint_um,left_reference_um,left_measured_um,left_command_v,right_setpoint_um,right_reference_um,right_measured_um,right_command_v\n".into())?;
    let start = Instant::now();
    let (mut batches, mut samples, mut gaps, mut last_seq): (u64, u64, u64, Option<u64>) =
        (0, 0, 0, None);
    while start.elapsed().as_secs_f64() < seconds {
        let mut got = false;
        while let Some(b) = sub.receive().map_err(ClientError::from)? {
            got = true;
            if let Some(prev) = last_seq
                && b.seq != prev + 1
            {
                gaps += b.seq.saturating_sub(prev + 1);
            }
            last_seq = Some(b.seq);
            batches += 1;
            for s in &b.samples[..b.count as usize] {
                samples += 1;
                let (l, r) = (&s.left, &s.right);
                w(
                    &mut f,
                    format!(
                        "{},{:.6},{},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}\n",
                        s.tick,
                        s.time_ns as f64 / 1e9,
                        mode_name(s.mode),
                        s.fault,
                        s.opening_um,
                        l.setpoint_um,
                        l.reference_um,
                        l.measured_um,
                        l.command_v,
                        r.setpoint_um,
                        r.reference_um,
                        r.measured_um,
                        r.command_v
                    ),
                )?;
            }
        }
        if !got {
            // Batches arrive every 3.2 ms; a 1 ms nap keeps up without spinning.
            std::thread::sleep(Duration::from_millis(1));
            g.state()?; // detects a daemon that went away
        }
    }
    f.flush()
        .map_err(|e| Failure::Other(format!("{out}: {e}")))?;
    eprintln!(
        "gripctl: recorded {samples} samples in {batches} batches to {out}, {gaps} batches lost"
    );
    if gaps > 0 {
        return Err(Failure::Other(format!(
            "{gaps} telemetry batches were lost (the recording has gaps)"
        )));
    }
    Ok(())
}

fn run(args: &[String]) -> Result<(), Failure> {
    let (gripper, rest) = match args.first().map(String::as_str) {
        Some("--gripper") => (
            args.get(1)
                .cloned()
                .ok_or(Failure::Usage("--gripper needs a name".into()))?,
            &args[2.min(args.len())..],
        ),
        _ => ("default".to_string(), args),
    };
    let cmd = rest
        .first()
        .ok_or(Failure::Usage("missing command".into()))?
        .as_str();
    let a = &rest[1..];
    if ![
        "status",
        "open",
        "deflect",
        "mode",
        "stop",
        "clear-fault",
        "watch",
        "record",
    ]
    .contains(&cmd)
    {
        return Err(Failure::Usage(format!("unknown command {cmd:?}")));
    }
    // Parse everything before connecting, so usage errors do not depend on the daemon.
    let speed = match flag(a, "--speed") {
        Some(v) => num("--speed", Some(v))?,
        None => 0.0,
    };
    let mode = if cmd == "mode" {
        let n = a
            .first()
            .ok_or(Failure::Usage("mode needs a name".into()))?;
        Some(Mode::from_name(n).ok_or_else(|| {
            Failure::Usage(format!(
                "unknown mode {n:?} (off, open-loop, ppf, hac-lac, rst)"
            ))
        })?)
    } else {
        None
    };
    let mut g = Gripper::connect(&gripper)?;
    match cmd {
        "status" => {
            let s = g.state()?;
            if a.iter().any(|x| x == "--json") {
                println!("{}", serde_json::to_string(&json(&s)).expect("serializes"));
            } else {
                println!("{}", line(&s));
            }
        }
        "open" => {
            let um = num("open", a.first())?;
            let ack = g.move_opening_um(um, speed)?;
            println!("accepted, effective at tick {}", ack.effective_tick);
            if let Some(tol) = flag(a, "--wait") {
                let tol = num("--wait", Some(tol))?;
                let s = g.wait_settled(tol, Duration::from_secs(5))?;
                println!("settled: opening {:.3} um at tick {}", s.opening_um, s.tick);
            }
        }
        "deflect" => {
            let (l, r) = (num("left", a.first())?, num("right", a.get(1))?);
            let ack = g.set_deflections_um(l, r, speed)?;
            println!("accepted, effective at tick {}", ack.effective_tick);
        }
        "mode" => {
            let ack = g.set_mode(mode.expect("parsed above"))?;
            println!("accepted, effective at tick {}", ack.effective_tick);
        }
        "stop" => println!("accepted, effective at tick {}", g.stop()?.effective_tick),
        "clear-fault" => println!(
            "accepted, effective at tick {}",
            g.clear_fault()?.effective_tick
        ),
        "watch" => {
            let interval = Duration::from_secs_f64(
                flag(a, "--interval-ms")
                    .map(|v| num("--interval-ms", Some(v)))
                    .transpose()?
                    .unwrap_or(200.0)
                    / 1e3,
            );
            let count = flag(a, "--count")
                .map(|v| num("--count", Some(v)))
                .transpose()?
                .map(|c| c as u64);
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
        "record" => {
            let seconds = num("--seconds", flag(a, "--seconds"))?;
            let out =
                flag(a, "--out").ok_or(Failure::Usage("record needs --out FILE.csv".into()))?;
            record(&mut g, seconds, out)?;
        }
        _ => unreachable!("checked above"),
    }
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Usage(e)) => {
            eprintln!("gripctl: {e}\n{USAGE}");
            ExitCode::from(2)
        }
        Err(Failure::Client(e)) => {
            eprintln!("gripctl: {e}");
            ExitCode::from(match e {
                ClientError::Rejected { .. } => 3,
                ClientError::DaemonNotRunning(_) | ClientError::DaemonGone => 4,
                ClientError::Timeout => 5,
                ClientError::Ipc(_) => 1,
            })
        }
        Err(Failure::Other(e)) => {
            eprintln!("gripctl: {e}");
            ExitCode::FAILURE
        }
    }
}
