//! From a client's send to the tick that applies the command, measured from recorded
//! telemetry, with the event-driven IPC thread and with the former fixed 250 us poll side by
//! side in one run; every command is applied exactly at the tick its reply names, in both.
//! Also the CPU each daemon thread uses at idle, in both modes. Prints the figures
//! (BENCHMARKS.md); it asserts what is exact, not latencies.
//! `cargo test --release --test command_latency -- --nocapture`

mod common;

use common::{Daemon, collect, daemon_command, sim_config, unique_name};
use microgrip_client::Mode;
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

/// Send-to-actuation latencies (us) of `n` commands, each checked against telemetry.
fn latencies(d: &Daemon, n: usize) -> Vec<f64> {
    let mut g = d.client();
    g.set_mode(Mode::HacLac).unwrap();
    g.set_opening_um(99.0).unwrap();
    g.wait_settled(0.02, Duration::from_secs(5)).unwrap();
    let sub = g.telemetry().unwrap();
    std::thread::sleep(Duration::from_millis(10));
    let mut lat_us = Vec::new();
    // In rounds that fit the telemetry buffer (0.8 s): send, then read back.
    let mut k = 0usize;
    while k < n {
        let mut sent = Vec::new();
        for _ in 0..n.min(k + 300) - k {
            let opening = if k.is_multiple_of(2) { 98.0 } else { 99.0 };
            let t = now_ns();
            let ack = g.set_opening_um(opening).unwrap();
            sent.push((t, ack.effective_tick, (100.0 - opening) / 2.0));
            // Not in phase with the ticks.
            std::thread::sleep(Duration::from_micros(700 + (k as u64 * 37) % 300));
            k += 1;
        }
        let last = sent.last().unwrap().1;
        let s = collect(&sub, Duration::from_secs(5), |s| {
            s.last().is_some_and(|l| l.tick > last + 10)
        });
        for (t_send, tick, setpoint) in &sent {
            let i = s
                .iter()
                .position(|x| x.tick == *tick)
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
            lat_us.push((s[i].time_ns - t_send) as f64 / 1e3);
        }
    }
    lat_us.sort_by(|a, b| a.partial_cmp(b).unwrap());
    lat_us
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
    for (label, wake) in [("events", "Events"), ("poll 250 us", "Poll(250)")] {
        let d = daemon(wake);
        let lat = latencies(&d, n);
        let idle = idle_cpu_percent(&d, 3);
        rows.push((label, lat, idle));
    }
    for (label, lat, idle) in &rows {
        eprintln!(
            "{label}: send -> actuation over {} commands: p50 {:.0} us, p90 {:.0} us, p99 {:.0} us, max {:.0} us; idle CPU per thread (% of one CPU): {}",
            lat.len(),
            q(lat, 0.5),
            q(lat, 0.9),
            q(lat, 0.99),
            q(lat, 1.0),
            idle.iter()
                .map(|(n, p)| format!("{n} {p:.1}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
}
