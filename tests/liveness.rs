//! A dead daemon is told from a slow one by its heartbeat (a new state every IPC cycle), not
//! by `kill(pid, 0)`: a stopped, zombie or killed daemon is reported as gone within the
//! liveness bound, a command in flight included; a daemon that resumes is alive again.
//! After SIGSTOP/SIGCONT the ticks stay consecutive and only the time jumps.

mod common;

use common::{Daemon, collect};
use microgrip_client::{ClientError, LIVENESS_BOUND, REPLY_TIMEOUT};
use std::time::{Duration, Instant};

fn expect_gone<T: std::fmt::Debug>(what: &str, r: Result<T, ClientError>, since: Instant) {
    let took = since.elapsed();
    match r {
        Err(ClientError::DaemonGone(why)) => {
            eprintln!("{what}: daemon gone after {} ms ({why})", took.as_millis());
            // The point of the heartbeat: the wait ends on liveness, not on the reply timeout.
            assert!(
                took < REPLY_TIMEOUT,
                "{what}: gone only after {took:?} (reply timeout {REPLY_TIMEOUT:?})"
            );
        }
        other => panic!("{what}: expected DaemonGone, got {other:?} after {took:?}"),
    }
}

#[test]
fn a_stopped_daemon_is_gone_for_commands_in_flight_and_alive_again_after_sigcont() {
    let d = Daemon::start("stopped");
    let mut g = d.client();
    g.set_opening_um(98.0).unwrap();
    d.signal(libc::SIGSTOP);
    let t = Instant::now();
    expect_gone("command in flight", g.set_opening_um(97.0), t);
    let t = Instant::now();
    expect_gone("state", g.next_state(Duration::from_secs(5)), t);
    d.signal(libc::SIGCONT);
    // A slow daemon is not a dead one: once it publishes again, the same client works.
    let s = g.next_state(Duration::from_secs(2)).unwrap();
    assert!(s.sample.tick > 0);
    g.set_opening_um(97.0).unwrap();
}

#[test]
fn a_zombie_daemon_is_gone() {
    let d = Daemon::start("zombie");
    let mut g = d.client();
    g.set_opening_um(98.0).unwrap();
    let pid = d.child.id() as i32;
    d.signal(libc::SIGKILL);
    // Not reaped: the process is a zombie, which `kill(pid, 0)` still finds.
    let start = Instant::now();
    loop {
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
        let state = stat.rsplit(')').next().unwrap().trim_start().chars().next();
        if state == Some('Z') {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "no zombie: {stat}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    // SAFETY: kill with signal 0 only checks the pid.
    let found = unsafe { libc::kill(pid, 0) };
    assert_eq!(found, 0, "the zombie is not findable");
    let t = Instant::now();
    expect_gone("command to a zombie", g.set_opening_um(97.0), t);
    let t = Instant::now();
    expect_gone("state of a zombie", g.state(), t);
    drop(d); // reaps
}

#[test]
fn the_documented_bound_is_what_a_client_waits() {
    // A client that saw the daemon a moment ago waits at least the bound (no false alarm from
    // one slow publish) and ends on it.
    let d = Daemon::start("bound");
    let mut g = d.client();
    g.state().unwrap();
    d.signal(libc::SIGSTOP);
    let t = Instant::now();
    // A state published just before the stop took effect may still be unread: skip those.
    let r = loop {
        match g.next_state(Duration::from_secs(5)) {
            Ok(_) if t.elapsed() < Duration::from_secs(5) => continue,
            other => break other,
        }
    };
    let took = t.elapsed();
    d.signal(libc::SIGCONT);
    assert!(matches!(r, Err(ClientError::DaemonGone(_))), "{r:?}");
    assert!(
        took >= LIVENESS_BOUND - Duration::from_millis(20),
        "gone after {took:?}"
    );
}

#[test]
fn ticks_stay_consecutive_across_sigstop_and_only_time_jumps() {
    let d = Daemon::start("ticks");
    let g = d.client();
    let sub = g.telemetry().unwrap();
    let before = collect(&sub, Duration::from_secs(2), |s| s.len() >= 2000);
    d.signal(libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(300));
    d.signal(libc::SIGCONT);
    let mut all = before;
    // `collect` asserts that no batch was lost.
    all.extend(collect(&sub, Duration::from_secs(3), |s| s.len() >= 4000));
    for w in all.windows(2) {
        assert_eq!(w[1].tick, w[0].tick + 1, "ticks not consecutive");
    }
    let jump_ns = all
        .windows(2)
        .map(|w| w[1].time_ns - w[0].time_ns)
        .max()
        .unwrap();
    assert!(
        jump_ns >= 250_000_000,
        "the stop shows as no time jump: largest step {jump_ns} ns"
    );
}
