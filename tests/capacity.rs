//! Client capacity: configured per daemon, well above 32 by default, and a full house never
//! blocks a stop (`gripctl stop` falls back to the stop service, which holds no slot).

mod common;

use common::{Daemon, daemon_command, gripctl, sim_config, unique_name};
use microgrip_client::{ClientError, Gripper, Mode};
use std::time::{Duration, Instant};

#[test]
fn a_full_house_never_blocks_a_stop() {
    let name = unique_name("full");
    let cfg = sim_config(
        "full",
        &[
            ("max_clients: 128,", "max_clients: 3,"),
            ("max_recorders: 8,", "max_recorders: 1,"),
        ],
    );
    let _d = Daemon::spawn(&name, daemon_command(&name, Some(&cfg)));
    let mut house: Vec<Gripper> = (0..3).map(|_| Gripper::connect(&name).unwrap()).collect();
    house[0].set_mode(Mode::HacLac).unwrap();
    house[0].set_opening_um(95.0).unwrap();
    house[0].wait_settled(0.05, Duration::from_secs(2)).unwrap();

    // A fourth connection is refused, naming the capacity.
    match Gripper::connect(&name) {
        Err(ClientError::Full { what, .. }) => assert!(what.contains("ipc.max_clients"), "{what}"),
        Err(e) => panic!("expected Full, got {e}"),
        Ok(_) => panic!("a fourth client connected to a house of three"),
    }
    let status = gripctl(&name, &["status"]);
    assert_eq!(status.status.code(), Some(7), "{status:?}");
    // One recorder is admitted, the second is refused.
    let _recorder = house[1].telemetry().unwrap();
    match house[2].telemetry() {
        Err(ClientError::Full { what, .. }) => {
            assert!(what.contains("ipc.max_recorders"), "{what}")
        }
        Err(e) => panic!("expected Full, got {e}"),
        Ok(_) => panic!("a second recorder was admitted with max_recorders 1"),
    }

    // The stop still gets through.
    let out = gripctl(&name, &["stop"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{out:?}");
    assert!(text.contains("stop service"), "{text}");
    let start = Instant::now();
    loop {
        let s = house[0].next_state(Duration::from_secs(1)).unwrap();
        let t = s.sample;
        if t.mode == Mode::Off.code() && t.left.command_v == 0.0 && t.right.command_v == 0.0 {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(3),
            "the stop notification did not stop the gripper: {t:?}"
        );
    }
    let _ = std::fs::remove_file(cfg);
}

#[test]
fn the_default_capacity_admits_far_more_than_32_clients() {
    let d = Daemon::start("many");
    let mut clients: Vec<Gripper> = (0..100).map(|_| d.client()).collect();
    // The last one commands, the others idle: the loop answers.
    let last = clients.last_mut().unwrap();
    last.set_mode(Mode::HacLac).unwrap();
    last.set_opening_um(97.0).unwrap();
    let s = last.wait_settled(0.05, Duration::from_secs(2)).unwrap();
    assert!((s.sample.opening_um - 97.0).abs() <= 0.05);
}

#[test]
fn notify_stop_without_a_daemon_says_not_running() {
    match microgrip_client::notify_stop(&unique_name("nobody")) {
        Err(microgrip_client::ConnectError::DaemonNotRunning(_)) => {}
        other => panic!("expected DaemonNotRunning, got {other:?}"),
    }
}
