//! An IPC thread that stalls alone (stopped by ptrace; the control loop and the supervisor
//! run on). Issue #21: `WATCHDOG=1` kept coming for 3 s while clients reported the daemon gone,
//! and a `gripctl stop` was lost (rc 4). Now the watchdog needs both threads to advance, and a
//! stop goes through the stop thread to the control loop without the IPC thread.

mod common;

use common::ptrace::{ThreadStop, thread_named};
use common::{Daemon, gripctl, unique_name};
use std::os::unix::net::UnixDatagram;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// This test standing in for systemd's notify socket: the `WATCHDOG=1` arrival times.
fn watchdog_beats(socket: &UnixDatagram, for_: Duration) -> Vec<Instant> {
    let start = Instant::now();
    let mut beats = Vec::new();
    let mut buf = [0u8; 4096];
    while start.elapsed() < for_ {
        if let Ok(n) = socket.recv(&mut buf)
            && String::from_utf8_lossy(&buf[..n])
                .lines()
                .any(|l| l == "WATCHDOG=1")
        {
            beats.push(Instant::now());
        }
    }
    beats
}

#[test]
fn a_stalled_ipc_thread_gets_no_heartbeat() {
    let name = unique_name("ipcwd");
    let path = std::env::temp_dir().join(format!("{name}.notify"));
    let _ = std::fs::remove_file(&path);
    let socket = UnixDatagram::bind(&path).unwrap();
    socket
        .set_read_timeout(Some(Duration::from_millis(20)))
        .unwrap();
    let mut c = Command::new(common::bin("microgripd"));
    c.args([
        "--name",
        &name,
        "--allow-non-rt",
        "--status-interval-s",
        "60",
    ])
    .env("NOTIFY_SOCKET", &path)
    .env("WATCHDOG_USEC", "200000")
    .stdout(Stdio::null())
    .stderr(Stdio::piped());
    let d = Daemon::spawn(&name, c);
    assert!(
        !watchdog_beats(&socket, Duration::from_millis(500)).is_empty(),
        "no beats"
    );
    let stalled = ThreadStop::new(thread_named(d.child.id(), "microgripd-ipc"));
    // One beat may already be on its way; then none for as long as the thread is stopped.
    let during = watchdog_beats(&socket, Duration::from_millis(1200));
    let late: Vec<_> = during
        .iter()
        .filter(|t| t.elapsed() < Duration::from_millis(1000))
        .collect();
    assert!(
        late.is_empty(),
        "{} heartbeats with the IPC thread stopped",
        late.len()
    );
    drop(stalled);
    assert!(
        !watchdog_beats(&socket, Duration::from_millis(500)).is_empty(),
        "no beats after the IPC thread resumed"
    );
    let _ = std::fs::remove_file(&path);
}

#[test]
fn a_stop_gets_through_while_the_ipc_thread_is_stalled() {
    let name = unique_name("ipcstop");
    let mut c = Command::new(common::bin("microgripd"));
    c.args([
        "--name",
        &name,
        "--allow-non-rt",
        "--status-interval-s",
        "0.1",
    ])
    .stdout(Stdio::null())
    .stderr(Stdio::piped());
    let mut d = Daemon::spawn(&name, c);
    let mut g = d.client();
    g.set_opening_um(95.0).unwrap();
    g.wait_settled(0.05, Duration::from_secs(5)).unwrap();
    drop(g);
    let stalled = ThreadStop::new(thread_named(d.child.id(), "microgripd-ipc"));
    let out = gripctl(&name, &["stop"]);
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "rc {:?}: {said}", out.status.code());
    assert!(
        said.contains("stop delivered through the stop service"),
        "{said}"
    );
    // The ramp (200 ms) runs while the IPC thread is still stopped.
    std::thread::sleep(Duration::from_millis(600));
    drop(stalled);
    let mut g = d.client();
    let s = g.state().unwrap();
    let resumed_tick = s.sample.tick;
    assert_eq!(s.sample.mode, microgrip_client::Mode::Off as u8);
    assert_eq!(s.sample.left.command_v, 0.0);
    drop(g);
    d.signal(libc::SIGTERM);
    let (_, log) = d.wait_exit(Duration::from_secs(5));
    // The supervisor's status lines (every 100 ms, from the tick counter): mode off well before
    // the IPC thread resumed.
    let off_at = log
        .lines()
        .filter(|l| l.contains("mode off"))
        .filter_map(|l| {
            l.strip_prefix("microgripd: ticks ")?
                .split_whitespace()
                .next()?
                .parse::<u64>()
                .ok()
        })
        .next()
        .unwrap_or_else(|| panic!("no status line in mode off:\n{log}"));
    assert!(
        off_at + 4000 <= resumed_tick,
        "mode off at tick {off_at}, the IPC thread resumed at {resumed_tick}:\n{log}"
    );
}
