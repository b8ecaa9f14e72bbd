//! The systemd notify protocol, with this test standing in for systemd's notify socket
//! (systemd is not PID 1 here): READY=1 once the daemon serves, STATUS= with mode, fault and
//! missed periods, WATCHDOG=1 at half the watchdog period while the loop advances and never
//! while it is stalled (even though the IPC thread runs on), STOPPING=1 on SIGTERM.

mod common;

use common::{Daemon, daemon_command, unique_name};
use microgrip_client::Gripper;
use std::os::unix::net::UnixDatagram;
use std::time::{Duration, Instant};

struct FakeSystemd {
    socket: UnixDatagram,
    path: std::path::PathBuf,
}

impl FakeSystemd {
    fn new(tag: &str) -> FakeSystemd {
        let path = std::env::temp_dir().join(format!("{}.notify", unique_name(tag)));
        let _ = std::fs::remove_file(&path);
        let socket = UnixDatagram::bind(&path).unwrap();
        socket
            .set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        FakeSystemd { socket, path }
    }

    /// Messages received until `until` is true or `timeout`, each with its arrival time.
    fn collect(
        &self,
        timeout: Duration,
        mut until: impl FnMut(&[(Instant, String)]) -> bool,
    ) -> Vec<(Instant, String)> {
        let start = Instant::now();
        let mut out = Vec::new();
        let mut buf = [0u8; 4096];
        while start.elapsed() < timeout && !until(&out) {
            if let Ok(n) = self.socket.recv(&mut buf) {
                out.push((
                    Instant::now(),
                    String::from_utf8_lossy(&buf[..n]).into_owned(),
                ));
            }
        }
        out
    }
}

impl Drop for FakeSystemd {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

fn spawn(name: &str, sd: &FakeSystemd, extra: &[&str]) -> std::process::Child {
    let mut c = daemon_command(name, None);
    c.env("NOTIFY_SOCKET", &sd.path)
        .env("WATCHDOG_USEC", "200000")
        .args(extra);
    c.spawn().unwrap()
}

fn has(msgs: &[(Instant, String)], what: &str) -> bool {
    msgs.iter().any(|(_, m)| m.lines().any(|l| l == what))
}

/// Voluntary context switches of the daemon's thread named `comm` (it sleeps every cycle).
fn switches_of(pid: u32, comm: &str) -> u64 {
    for t in std::fs::read_dir(format!("/proc/{pid}/task"))
        .unwrap()
        .flatten()
    {
        let p = t.path();
        if std::fs::read_to_string(p.join("comm")).is_ok_and(|c| c.trim() == comm) {
            let status = std::fs::read_to_string(p.join("status")).unwrap();
            return status
                .lines()
                .find_map(|l| l.strip_prefix("voluntary_ctxt_switches:"))
                .unwrap()
                .trim()
                .parse()
                .unwrap();
        }
    }
    panic!("no thread {comm} in {pid}");
}

#[test]
fn ready_status_heartbeats_and_stopping() {
    let sd = FakeSystemd::new("notify");
    let name = unique_name("notify");
    let child = spawn(&name, &sd, &[]);
    let mut d = Daemon {
        child,
        name: name.clone(),
    };
    let msgs = sd.collect(Duration::from_secs(20), |m| has(m, "READY=1"));
    assert!(has(&msgs, "READY=1"), "no READY=1: {msgs:?}");
    // READY means served: a client connects at once and sees the real-time report.
    let mut g = Gripper::connect(&name).expect("connect right after READY=1");
    let s = g.state().unwrap();
    assert_ne!(s.rt_flags, 0, "the real-time set-up ran before READY=1");
    // One second of beats at half the 200 ms watchdog period (the cadence, loosely: a loaded
    // CI machine may delay a few).
    let t0 = Instant::now();
    let msgs = sd.collect(Duration::from_millis(1500), |_| false);
    let beats = msgs.iter().filter(|(_, m)| m == "WATCHDOG=1").count();
    let per_s = beats as f64 / t0.elapsed().as_secs_f64();
    eprintln!("{beats} heartbeats in {:?} ({per_s:.1}/s)", t0.elapsed());
    assert!((5.0..=15.0).contains(&per_s), "{per_s} beats/s: {msgs:?}");
    // STATUS= once per status interval (60 s in tests): none yet is fine; SIGTERM then says
    // STOPPING=1 before the ramp ends.
    d.signal(libc::SIGTERM);
    let msgs = sd.collect(Duration::from_secs(5), |m| {
        m.iter().any(|(_, s)| s.starts_with("STOPPING=1"))
    });
    assert!(
        msgs.iter().any(|(_, s)| s.starts_with("STOPPING=1")),
        "no STOPPING=1: {msgs:?}"
    );
    let (status, err) = d.wait_exit(Duration::from_secs(10));
    assert_eq!(status.code(), Some(0), "{err}");
}

#[test]
fn status_names_mode_fault_and_missed_periods() {
    let sd = FakeSystemd::new("status");
    let name = unique_name("status");
    // A status line every 200 ms.
    let mut c = std::process::Command::new(common::bin("microgripd"));
    c.args([
        "--name",
        &name,
        "--allow-non-rt",
        "--status-interval-s",
        "0.2",
    ])
    .env("NOTIFY_SOCKET", &sd.path)
    .stdout(std::process::Stdio::null())
    .stderr(std::process::Stdio::null());
    let _d = Daemon::spawn(&name, c);
    let msgs = sd.collect(Duration::from_secs(5), |m| {
        m.iter().any(|(_, s)| s.starts_with("STATUS=mode"))
    });
    let status = msgs
        .iter()
        .find(|(_, s)| s.starts_with("STATUS=mode"))
        .map(|(_, s)| s.clone())
        .unwrap_or_else(|| panic!("no STATUS=: {msgs:?}"));
    assert!(
        status.contains("mode hac-lac")
            && status.contains("fault none")
            && status.contains("missed periods"),
        "{status}"
    );
    // Without WATCHDOG_USEC there is no watchdog to feed.
    assert!(!msgs.iter().any(|(_, s)| s == "WATCHDOG=1"), "{msgs:?}");
}

#[test]
fn a_stalled_loop_gets_no_heartbeat_while_the_ipc_thread_runs() {
    let sd = FakeSystemd::new("stall");
    let name = unique_name("stall");
    let mut child = spawn(&name, &sd, &["--inject-stall-after-ms", "1000"]);
    let pid = child.id();
    let msgs = sd.collect(Duration::from_secs(20), |m| has(m, "READY=1"));
    assert!(has(&msgs, "READY=1"), "{msgs:?}");
    let ready = Instant::now();
    // Beats while the loop runs, then none: collect 3 s.
    let msgs = sd.collect(Duration::from_secs(3), |_| false);
    let beats: Vec<Duration> = msgs
        .iter()
        .filter(|(_, m)| m == "WATCHDOG=1")
        .map(|(t, _)| t.duration_since(ready))
        .collect();
    assert!(!beats.is_empty(), "no heartbeat before the stall");
    let last = *beats.last().unwrap();
    eprintln!(
        "{} heartbeats, the last {last:?} after READY=1",
        beats.len()
    );
    assert!(
        last < Duration::from_millis(1600),
        "heartbeats went on after the loop stalled (last at {last:?})"
    );
    // The IPC thread is alive and cycling all the while.
    let before = switches_of(pid, "microgripd-ipc");
    std::thread::sleep(Duration::from_millis(500));
    let after = switches_of(pid, "microgripd-ipc");
    assert!(after > before + 100, "IPC thread idle: {before} -> {after}");
    let quiet = sd.collect(Duration::from_millis(600), |_| false);
    assert!(
        !quiet.iter().any(|(_, m)| m == "WATCHDOG=1"),
        "a heartbeat for a stalled loop"
    );
    let _ = child.kill();
    let _ = child.wait();
}
