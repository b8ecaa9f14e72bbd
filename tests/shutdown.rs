//! SIGTERM completes within `safety.stop_ramp_ms` plus a small bound in every case: while
//! controlling, during a client's stop ramp (after repeated stops), and on a second SIGTERM.
//! The bound is [`SHUTDOWN_SLACK`]: the ramp runs in ticks, the rest is joining the IPC
//! thread and releasing the ports.

mod common;

use common::Daemon;
use microgrip_client::Mode;
use std::time::{Duration, Instant};

/// `stop_ramp_ms` of the embedded config/sim.ron.
const STOP_RAMP: Duration = Duration::from_millis(200);
/// What shutdown may take beyond the ramp (documented in the README).
const SHUTDOWN_SLACK: Duration = Duration::from_secs(1);

fn sigterm_takes(d: &mut Daemon, extra_sigterm: bool) -> Duration {
    let sent = Instant::now();
    d.signal(libc::SIGTERM);
    if extra_sigterm {
        std::thread::sleep(Duration::from_millis(50));
        d.signal(libc::SIGTERM);
    }
    let (status, err) = d.wait_exit(Duration::from_secs(10));
    let took = sent.elapsed();
    assert_eq!(status.code(), Some(0), "{err}");
    assert!(err.contains("fault none"), "{err}");
    took
}

fn controlling(tag: &str) -> (Daemon, microgrip_client::Gripper) {
    let d = Daemon::start(tag);
    let mut g = d.client();
    g.set_mode(Mode::HacLac).unwrap();
    g.set_opening_um(95.0).unwrap();
    g.wait_settled(0.05, Duration::from_secs(2)).unwrap();
    (d, g)
}

fn within_bound(case: &str, took: Duration) {
    eprintln!("{case}: SIGTERM to exit {} ms", took.as_millis());
    assert!(
        took <= STOP_RAMP + SHUTDOWN_SLACK,
        "{case}: shutdown took {took:?}, more than the {STOP_RAMP:?} ramp plus {SHUTDOWN_SLACK:?}"
    );
}

#[test]
fn sigterm_while_controlling() {
    let (mut d, _g) = controlling("term-run");
    let took = sigterm_takes(&mut d, false);
    within_bound("controlling", took);
    assert!(took >= STOP_RAMP, "exited before its ramp: {took:?}");
}

#[test]
fn sigterm_during_a_stop_ramp_after_repeated_stops() {
    let (mut d, mut g) = controlling("term-stops");
    // Stops every 20 ms: each one must keep the running ramp, not restart it.
    for _ in 0..5 {
        g.stop().unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }
    within_bound("after repeated stops", sigterm_takes(&mut d, false));
}

#[test]
fn a_second_sigterm_does_not_restart_the_ramp() {
    let (mut d, _g) = controlling("term-twice");
    within_bound("two SIGTERMs", sigterm_takes(&mut d, true));
}

#[test]
fn repeated_stops_end_at_zero_volts_within_one_ramp() {
    let (_d, mut g) = controlling("stops");
    let sub = g.telemetry().unwrap();
    let first = g.stop().unwrap().effective_tick;
    for _ in 0..10 {
        std::thread::sleep(Duration::from_millis(10));
        g.stop().unwrap();
    }
    let ramp_ticks = STOP_RAMP.as_secs_f64() * 20_000.0;
    let s = common::collect(&sub, Duration::from_secs(3), |s| {
        s.last()
            .is_some_and(|t| t.tick > first + 2 * ramp_ticks as u64)
    });
    let parked = s
        .iter()
        .find(|t| t.tick >= first && t.left.command_v == 0.0 && t.right.command_v == 0.0)
        .expect("never reached 0 V");
    let ticks = parked.tick - first;
    assert!(
        ticks as f64 <= ramp_ticks + 2.0,
        "the ramp took {ticks} ticks for a {ramp_ticks}-tick stop ramp: stops restarted it"
    );
}
