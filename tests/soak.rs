//! Soak: the daemon on the simulated plant under four command-flooding client processes (valid
//! and invalid commands, mode switches among them), one full-rate telemetry recorder, one slow
//! state reader, the mode switched between HAC/LAC and RST every few seconds, and a fifth
//! client SIGKILLed every minute (and replaced). Checked: no unanswered command, no telemetry
//! gap, no fault, no dropped sample, every period a tick or a counted skip, RSS flat.
//! `SOAK_SECONDS=N cargo test --release --test soak -- --nocapture` (default 5 s, where the
//! kills and switches come proportionally faster; CI runs the default, the one-hour run is in
//! BENCHMARKS.md).

mod common;

use common::{Daemon, bin};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn rss_kib(pid: u32) -> u64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    s.lines()
        .find(|l| l.starts_with("VmRSS:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap()
}

#[test]
fn soak_under_command_flood_with_a_killed_client() {
    let seconds: f64 = std::env::var("SOAK_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5.0);
    let d = Daemon::start("soak");
    let pid = d.child.id();
    let mut g = d.client();
    g.set_mode(microgrip_client::Mode::HacLac).unwrap();
    let s0 = g.state().unwrap();
    let t0 = Instant::now();
    let path = std::env::temp_dir().join(format!("{}.csv", d.name));
    let recorder = Command::new(bin("gripctl"))
        .args([
            "--gripper",
            &d.name,
            "record",
            "--seconds",
            &format!("{seconds}"),
            "--out",
            path.to_str().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let count = (seconds * 5.0).ceil() as u64;
    let reader = Command::new(bin("gripctl"))
        .args([
            "--gripper",
            &d.name,
            "watch",
            "--interval-ms",
            "200",
            "--count",
            &count.to_string(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let client = |seed: u64, secs: f64| {
        Command::new(bin("microgrip-soak-client"))
            .args([
                "--gripper",
                &d.name,
                "--seconds",
                &format!("{secs}"),
                "--seed",
                &seed.to_string(),
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let clients: Vec<_> = (1..=4).map(|k| client(k, seconds)).collect();
    // A minute between kills and 3 s between mode switches in a long run; in a short run, three
    // kills and ten switches.
    let kill_every = Duration::from_secs_f64((seconds / 3.0).min(60.0));
    let switch_every = Duration::from_secs_f64((seconds / 10.0).min(3.0));
    let warm_up = Duration::from_secs_f64((seconds * 0.2).min(60.0));
    let (mut victim, mut victim_since) = (client(99, seconds), Instant::now());
    let (mut kills, mut switches, mut last_switch) = (0u32, 0u32, Instant::now());
    let mut rss_warm = None;
    let mut rss_max = 0u64;
    let mut last_rss = Instant::now();
    let end = t0 + Duration::from_secs_f64(seconds);
    while Instant::now() < end {
        std::thread::sleep(Duration::from_millis(20));
        if victim_since.elapsed() >= kill_every {
            victim.kill().unwrap(); // SIGKILL, most likely with a request in flight
            let _ = victim.wait();
            kills += 1;
            let left = end.saturating_duration_since(Instant::now()).as_secs_f64();
            (victim, victim_since) = (client(100 + kills as u64, left), Instant::now());
        }
        if last_switch.elapsed() >= switch_every {
            let mode = if switches % 2 == 0 {
                microgrip_client::Mode::Rst
            } else {
                microgrip_client::Mode::HacLac
            };
            g.set_mode(mode).expect("mode switch");
            switches += 1;
            last_switch = Instant::now();
        }
        if t0.elapsed() >= warm_up && last_rss.elapsed() >= Duration::from_secs(1) {
            let r = rss_kib(pid);
            rss_warm.get_or_insert(r);
            rss_max = rss_max.max(r);
            last_rss = Instant::now();
        }
    }
    let _ = victim.kill();
    let _ = victim.wait();
    let rss_warm = rss_warm.unwrap_or_else(|| rss_kib(pid));
    let mut totals = (0u64, 0u64, 0u64);
    for c in clients {
        let out = c.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "client: {err}");
        let v: serde_json::Value = serde_json::from_slice(&out.stdout)
            .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)));
        let n = |k: &str| v[k].as_u64().unwrap();
        eprintln!("soak client: {v}");
        assert_eq!(
            n("wrong"),
            0,
            "replies that did not match the command: {err}"
        );
        assert_eq!(n("timeouts"), 0, "unanswered requests");
        assert_eq!(n("errors"), 0, "a client lost the daemon: {err}");
        assert_eq!(
            n("sent"),
            n("accepted") + n("rejected_as_expected"),
            "every request answered"
        );
        assert!(n("sent") > 100, "the client ran: {v}");
        totals = (
            totals.0 + n("sent"),
            totals.1 + n("accepted"),
            totals.2 + n("rejected_as_expected"),
        );
    }
    let rec = recorder.wait_with_output().unwrap();
    let rec_err = String::from_utf8_lossy(&rec.stderr);
    assert!(rec.status.success(), "recorder (a gap fails it): {rec_err}");
    let rd = reader.wait_with_output().unwrap();
    assert!(
        rd.status.success(),
        "slow reader: {}",
        String::from_utf8_lossy(&rd.stderr)
    );
    let rss_end = rss_kib(pid);
    let s1 = g.state().unwrap();
    let elapsed_s = (s1.sample.time_ns - s0.sample.time_ns) as f64 / 1e9;
    let periods = (s1.sample.tick - s0.sample.tick) + (s1.missed_periods - s0.missed_periods);
    let expected = elapsed_s * s1.rate_hz as f64;
    let rows = std::fs::read_to_string(&path).unwrap().lines().count() - 1;
    let _ = std::fs::remove_file(&path);
    eprintln!(
        "soak {seconds} s: {} commands ({} accepted, {} rejected as expected) from 4 clients, {kills} clients SIGKILLed, \
         {switches} mode switches; {rows} telemetry rows, 0 gaps; ticks {} + missed {} = {periods} periods for {expected:.0} expected; \
         RSS {rss_warm} KiB after warm-up, max {rss_max} KiB, {rss_end} KiB at the end ({:+} KiB); lateness p50 {:.1} us p99 {:.1} us p99.9 {:.1} us max {:.1} us; \
         compute max {:.1} us; samples dropped {}; wall {:.1} s",
        totals.0,
        totals.1,
        totals.2,
        s1.sample.tick - s0.sample.tick,
        s1.missed_periods - s0.missed_periods,
        rss_end as i64 - rss_warm as i64,
        s1.lateness_p50_ns as f64 / 1e3,
        s1.lateness_p99_ns as f64 / 1e3,
        s1.lateness_p999_ns as f64 / 1e3,
        s1.lateness_max_ns as f64 / 1e3,
        s1.compute_max_ns as f64 / 1e3,
        s1.samples_dropped,
        t0.elapsed().as_secs_f64()
    );
    assert_eq!(s1.sample.fault(), None, "valid traffic raised a fault");
    assert_eq!(s1.samples_dropped, 0, "the control thread dropped samples");
    // Every period is either a tick or a counted skip.
    assert!(
        (periods as f64 - expected).abs() <= 0.01 * expected + 2.0,
        "{periods} periods vs {expected:.0}"
    );
    assert!(
        rss_end.max(rss_max) <= rss_warm + 1024,
        "RSS grew by {} KiB",
        rss_end.max(rss_max) as i64 - rss_warm as i64
    );
    assert!(
        kills >= 1 && switches >= 2,
        "{kills} kills, {switches} switches"
    );
    // The daemon still answers after it all.
    assert!(g.set_opening_um(97.0).is_ok());
}
