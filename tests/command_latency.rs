//! From a client's send to the tick that applies the command, measured from recorded
//! telemetry, with the event-driven IPC thread (from the Rust client and from the Python
//! module, in alternating rounds) and with the former fixed 250 us poll side by side in one
//! run; every command is applied exactly at the tick its reply names, in every case.
//! Also the CPU each daemon thread uses at idle, in both modes. Prints the figures
//! (BENCHMARKS.md); it asserts what is exact, not latencies.
//! `cargo test --release --test command_latency -- --nocapture`

mod common;

use common::{Daemon, collect, daemon_command, sim_config, unique_name};
use microgrip_client::{Ack, Mode};
use std::time::Duration;

fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: writes one timespec through a valid pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn daemon(wake: &str) -> Daemon {
    let name = unique_name("latency");
    let cfg = sim_config("latency", &[("wake: Events,", &format!("wake: {wake},"))]);
    Daemon::spawn(&name, daemon_command(&name, Some(&cfg)))
}

/// One command's way from the client to the tick that applied it (CLOCK_MONOTONIC, ns): sent
/// (before `set_opening_um`), taken by the IPC thread, handed to the control thread, and the
/// wake-up of the tick that applied it (its telemetry `time_ns`).
#[derive(Clone, Copy, Debug)]
struct Trip {
    sent: u64,
    /// The client had sent the request and notified the daemon.
    notified: u64,
    received: u64,
    handed: u64,
    applied: u64,
}

impl Trip {
    fn total_us(&self) -> f64 {
        (self.applied - self.sent) as f64 / 1e3
    }
}

/// How a client sends `n` commands: for each, the client's clock before the call, the reply,
/// and the setpoint it asked for.
type Sender<'a> = &'a mut dyn FnMut(&str, usize) -> Vec<(u64, Ack, f64)>;

/// The opening of command `k` (alternating) and the nap after it (not in phase with the ticks),
/// for every client alike.
fn opening_of(k: usize) -> f64 {
    if k.is_multiple_of(2) { 98.0 } else { 99.0 }
}

/// The Rust client's `n` commands.
fn rust_sends(name: &str, n: usize) -> Vec<(u64, Ack, f64)> {
    let mut g = microgrip_client::Gripper::connect(name).unwrap();
    let mut sent = Vec::new();
    for k in 0..n {
        let opening = opening_of(k);
        let t = now_ns();
        let ack = g.set_opening_um(opening).unwrap();
        sent.push((t, ack, (100.0 - opening) / 2.0));
        std::thread::sleep(Duration::from_micros(700 + (k as u64 * 37) % 300));
    }
    sent
}

/// The same commands from the Python module (tests/python/latency.py, the same openings and
/// naps), as another process: its clock is the same CLOCK_MONOTONIC.
fn python_sends(name: &str, n: usize) -> Vec<(u64, Ack, f64)> {
    let out = std::process::Command::new("python3")
        .env("PYTHONPATH", common::python::module_dir())
        .arg(concat!(env!("MICROGRIP_ROOT"), "/tests/python/latency.py"))
        .arg(name)
        .arg(n.to_string())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "latency.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| {
            let v: Vec<serde_json::Value> = serde_json::from_str(l).unwrap();
            let int = |i: usize| v[i].as_u64().expect("an integer");
            let ack = Ack {
                effective_tick: int(1),
                sent_ns: int(2),
                received_ns: int(3),
                handed_ns: int(4),
            };
            (int(0), ack, (100.0 - v[5].as_f64().unwrap()) / 2.0)
        })
        .collect()
}

/// `n` commands from `send`, each checked against telemetry recorded by a thread of its own
/// (so that a slow round cannot outlast the telemetry buffer): every one applied exactly at
/// the tick its reply names, none missing.
fn trips(d: &Daemon, n: usize, send: Sender<'_>) -> Vec<Trip> {
    let mut g = d.client();
    g.set_mode(Mode::HacLac).unwrap();
    g.set_opening_um(99.0).unwrap();
    g.wait_settled(0.02, Duration::from_secs(5)).unwrap();
    let name = d.name.clone();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let done = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(u64::MAX));
    let until = std::sync::Arc::clone(&done);
    let recorder = std::thread::spawn(move || {
        let g = microgrip_client::Gripper::connect(&name).unwrap();
        let sub = g.telemetry().unwrap();
        ready_tx.send(()).unwrap();
        collect(&sub, Duration::from_secs(600), |s| {
            s.last()
                .is_some_and(|l| l.tick > until.load(std::sync::atomic::Ordering::Acquire))
        })
    });
    ready_rx.recv().unwrap();
    std::thread::sleep(Duration::from_millis(10));
    let sent = send(&d.name, n);
    let last = sent.last().unwrap().1.effective_tick;
    done.store(last + 10, std::sync::atomic::Ordering::Release);
    let s = recorder.join().unwrap();
    let mut out = Vec::new();
    for (t_send, ack, setpoint) in &sent {
        let i = s
            .iter()
            .position(|x| x.tick == ack.effective_tick)
            .expect("effective tick in telemetry");
        assert_eq!(
            s[i].left.setpoint_um, *setpoint,
            "applied at the named tick"
        );
        assert_ne!(s[i - 1].left.setpoint_um, *setpoint, "not before it");
        assert!(
            s[i].time_ns > *t_send,
            "a command cannot act before it was sent"
        );
        // The daemon's own times lie between the send and the tick that applied it.
        assert!(
            *t_send < ack.received_ns && ack.received_ns <= ack.handed_ns,
            "{ack:?} sent at {t_send}"
        );
        assert!(*t_send < ack.sent_ns, "{ack:?} sent at {t_send}");
        assert!(
            ack.handed_ns <= s[i].time_ns + 50_000,
            "{ack:?} applied at {}",
            s[i].time_ns
        );
        out.push(Trip {
            sent: *t_send,
            notified: ack.sent_ns,
            received: ack.received_ns,
            handed: ack.handed_ns,
            applied: s[i].time_ns,
        });
    }
    assert_eq!(out.len(), n, "every command measured");
    out
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(|a, b| a.total_cmp(b));
    v
}

fn q(v: &[f64], p: f64) -> f64 {
    v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

/// CPU time (ticks of 1/100 s) of each named thread of `pid`.
fn thread_cpu(pid: u32) -> Vec<(String, u64)> {
    let mut out = Vec::new();
    for t in std::fs::read_dir(format!("/proc/{pid}/task"))
        .unwrap()
        .flatten()
    {
        let comm = std::fs::read_to_string(t.path().join("comm")).unwrap();
        let stat = std::fs::read_to_string(t.path().join("stat")).unwrap();
        let f: Vec<&str> = stat
            .rsplit(')')
            .next()
            .unwrap()
            .split_whitespace()
            .collect();
        let cpu: u64 = f[11].parse::<u64>().unwrap() + f[12].parse::<u64>().unwrap();
        out.push((comm.trim().to_string(), cpu));
    }
    out.sort();
    out
}

fn idle_cpu_percent(d: &Daemon, seconds: u64) -> Vec<(String, f64)> {
    let pid = d.child.id();
    let a = thread_cpu(pid);
    std::thread::sleep(Duration::from_secs(seconds));
    let b = thread_cpu(pid);
    a.iter()
        .zip(&b)
        .map(|((n, x), (_, y))| (n.clone(), (y - x) as f64 / seconds as f64))
        .collect()
}

#[test]
fn send_to_actuation_event_driven_and_polled_side_by_side() {
    let n: usize = std::env::var("LATENCY_COMMANDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(400);
    let mut rows = Vec::new();
    // The event-driven daemon serves the Rust client and the Python module (issue #19: its
    // p99 against the Rust client's, same daemon, same run), in alternating rounds.
    let d = daemon("Events");
    let (mut rust, mut python) = (Vec::new(), Vec::new());
    for _ in 0..2 {
        rust.extend(trips(&d, n / 2, &mut rust_sends));
        python.extend(trips(&d, n / 2, &mut python_sends));
    }
    let idle = idle_cpu_percent(&d, 3);
    rows.push(("events, Rust client", rust, idle.clone()));
    rows.push(("events, Python module", python, idle));
    drop(d);
    let d = daemon("Poll(250)");
    let t = trips(&d, n / 2 * 2, &mut rust_sends);
    let idle = idle_cpu_percent(&d, 3);
    rows.push(("poll 250 us, Rust client", t, idle));
    for (label, t, idle) in &rows {
        let lat = sorted(t.iter().map(Trip::total_us).collect());
        let part = |f: &dyn Fn(&Trip) -> u64| sorted(t.iter().map(|x| f(x) as f64 / 1e3).collect());
        let in_client = part(&|x| x.notified - x.sent);
        // The client's clock read after its notify can come after the daemon took the
        // request: signed.
        let wake = sorted(
            t.iter()
                .map(|x| (x.received as f64 - x.notified as f64) / 1e3)
                .collect(),
        );
        let in_ipc = part(&|x| x.handed - x.received);
        // The handed command waits for the next tick's wake-up; a negative part is a command
        // handed just after its tick woke, applied in that tick's command poll.
        let to_tick = sorted(
            t.iter()
                .map(|x| (x.applied as f64 - x.handed as f64) / 1e3)
                .collect(),
        );
        eprintln!(
            "{label}: send -> actuation over {} commands: p50 {:.0} us, p90 {:.0} us, p99 {:.0} us, max {:.0} us",
            lat.len(),
            q(&lat, 0.5),
            q(&lat, 0.9),
            q(&lat, 0.99),
            q(&lat, 1.0)
        );
        for (what, v) in [
            ("client: loan, send, notify", &in_client),
            ("notified -> IPC thread takes it", &wake),
            ("IPC thread -> handed to the loop", &in_ipc),
            ("handed -> the applying tick's wake-up", &to_tick),
        ] {
            eprintln!(
                "    {what}: p50 {:.1} us, p90 {:.1} us, p99 {:.1} us, max {:.1} us",
                q(v, 0.5),
                q(v, 0.9),
                q(v, 0.99),
                q(v, 1.0)
            );
        }
        eprintln!(
            "    idle CPU per thread (% of one CPU): {}",
            idle.iter()
                .map(|(n, p)| format!("{n} {p:.1}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        assert_eq!(t.len(), n / 2 * 2, "{label}: every command measured");
    }
}
