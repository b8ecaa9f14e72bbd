//! microgripd, the client crate and gripctl as real processes on the simulated plant.

mod common;

use common::{Daemon, collect, gripctl};
use microgrip_client::{ClientError, Command, Gripper, Mode, Reason, TelemetrySample};
use microgrip_design::design::{DesignSetup, report};
use std::time::{Duration, Instant};

const STEP_UM: f64 = 5.0;

fn settle_at(g: &mut Gripper, mode: Mode, opening_um: f64) {
    g.set_mode(mode).unwrap();
    g.set_opening_um(opening_um).unwrap();
    g.wait_settled(0.02, Duration::from_secs(5)).unwrap();
}

fn step_t5(mode: Mode) -> (f64, f64) {
    let d = Daemon::start("step");
    let mut g = d.client();
    let t5 = common::opening_step_t5_ms(&mut g, mode);
    (t5, design_t5_ms(mode))
}

/// The design report's t5 of the discrete loop (ms).
fn design_t5_ms(mode: Mode) -> f64 {
    let r = report(&DesignSetup::default()).unwrap();
    match mode {
        Mode::HacLac => r.discrete.hac_lac.closed_loop.t5_ms.unwrap(),
        _ => r.discrete.rst.closed_loop.t5_ms.unwrap(),
    }
}

#[test]
fn status_json_answers_with_units_in_the_names() {
    let d = Daemon::start("status");
    let out = gripctl(&d.name, &["status", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    for key in [
        "/tick",
        "/mode",
        "/opening_um",
        "/realtime",
        "/rt_flags",
        "/left/measured_um",
        "/right/command_v",
        "/missed_periods",
        "/lateness_p99_us",
        "/lateness_max_us",
        "/fault",
    ] {
        assert!(v.pointer(key).is_some(), "missing {key} in {v}");
    }
    assert_eq!(v["mode"], "hac-lac");
    assert!(v["tick"].as_u64().unwrap() > 0);
    let out = gripctl("no-such-gripper", &["status"]);
    assert_eq!(
        out.status.code(),
        Some(4),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn hac_lac_step_settles_like_the_design_report() {
    let (t5, design) = step_t5(Mode::HacLac);
    eprintln!("HAC/LAC 5 um opening step: t5 {t5:.2} ms (design, discrete: {design:.2} ms)");
    assert!(
        (t5 - design).abs() <= 0.2 * design,
        "t5 {t5:.2} ms vs design {design:.2} ms"
    );
}

#[test]
fn rst_step_settles_like_the_design_report() {
    let (t5, design) = step_t5(Mode::Rst);
    eprintln!("RST 5 um opening step: t5 {t5:.2} ms (design, discrete: {design:.2} ms)");
    assert!(
        (t5 - design).abs() <= 0.2 * design,
        "t5 {t5:.2} ms vs design {design:.2} ms"
    );
}

#[test]
fn live_switch_between_hac_lac_and_rst_is_bumpless() {
    let d = Daemon::start("switch");
    let mut g = d.client();
    settle_at(&mut g, Mode::HacLac, 100.0 - STEP_UM);
    let sub = g.telemetry().unwrap();
    for to in [Mode::Rst, Mode::HacLac] {
        std::thread::sleep(Duration::from_millis(20));
        let ack = g.set_mode(to).unwrap();
        let end = ack.effective_tick + 200;
        let s = collect(&sub, Duration::from_secs(5), |s| {
            s.last().is_some_and(|l| l.tick >= end)
        });
        let i = s
            .iter()
            .position(|x| x.tick == ack.effective_tick)
            .expect("switch tick in telemetry");
        assert_eq!(s[i].mode, to as u8);
        assert_ne!(s[i - 1].mode, to as u8);
        for arm in [
            |x: &TelemetrySample| x.left.command_v,
            |x: &TelemetrySample| x.right.command_v,
        ] {
            let jump = (arm(&s[i]) - arm(&s[i - 1])).abs();
            let after = (i + 1..i + 100)
                .map(|k| (arm(&s[k]) - arm(&s[k - 1])).abs())
                .fold(0.0, f64::max);
            // Both modes shape by default: the trajectory restarts from the measurement, which
            // is off the setpoint by the sensor's noise and resolution, and the feedforward
            // moves it there (12 mV on this machine). A bump is what the sensor could see:
            // bounded at a quarter of the voltage of one resolution step (0.01 um / alpha0).
            // Under CI's load the switch's tick moved 57.9 mV against 56.9 mV at most in the
            // 100 ticks after (the shaped move goes on through the switch): the same size. A
            // bump is the two controllers' difference, volts; half a tick's move more is not.
            let below_resolution_v = 0.25 * 0.01 / 0.064;
            assert!(
                jump <= 1.5 * after.max(below_resolution_v),
                "switch to {}: {jump} V at the switch, {after} V/tick after",
                to.name()
            );
        }
    }
}

#[test]
fn bad_commands_are_rejected_while_the_loop_keeps_controlling() {
    let d = Daemon::start("bad");
    let mut g = d.client();
    settle_at(&mut g, Mode::HacLac, 95.0);
    let before = g.state().unwrap();
    let cases: [(Command, Reason); 8] = [
        (
            Command {
                kind: 1,
                opening_um: f64::NAN,
                ..Command::default()
            },
            Reason::NotFinite,
        ),
        (
            Command {
                kind: 1,
                opening_um: f64::INFINITY,
                ..Command::default()
            },
            Reason::NotFinite,
        ),
        (
            Command {
                kind: 1,
                opening_um: 20.0,
                ..Command::default()
            },
            Reason::OutOfRange,
        ),
        (
            Command {
                kind: 2,
                left_um: 7.0,
                right_um: 0.0,
                ..Command::default()
            },
            Reason::OutOfRange,
        ),
        (
            Command {
                kind: 1,
                opening_um: 96.0,
                speed_um_s: -5.0,
                ..Command::default()
            },
            Reason::BadSpeed,
        ),
        (
            Command {
                kind: 3,
                mode: 42,
                ..Command::default()
            },
            Reason::UnknownMode,
        ),
        (
            Command {
                kind: 77,
                ..Command::default()
            },
            Reason::UnknownCommand,
        ),
        (
            Command {
                kind: 2,
                left_um: f64::NEG_INFINITY,
                right_um: 1.0,
                ..Command::default()
            },
            Reason::NotFinite,
        ),
    ];
    for (c, want) in cases {
        match g.send_raw(c) {
            Err(ClientError::Rejected { reason, .. }) => assert_eq!(reason, want, "{c:?}"),
            other => panic!("{c:?}: expected rejection {want:?}, got {other:?}"),
        }
    }
    let out = gripctl(&d.name, &["mode", "pid"]);
    assert_eq!(out.status.code(), Some(2));
    let out = gripctl(&d.name, &["open", "1000"]);
    let said = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{said}");
    // The refusal names the range, from the config (rest gap 100 um, strokes -5..5 um).
    assert!(
        said.contains("the opening 1000 um is outside the configured stroke: 90 to 110 um"),
        "{said}"
    );
    let out = gripctl(&d.name, &["open", "96", "--speed", "1e9"]);
    let said = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{said}");
    assert!(said.contains("at most the configured maximum, "), "{said}");
    std::thread::sleep(Duration::from_millis(50));
    let after = g.state().unwrap();
    assert!(
        after.sample.tick > before.sample.tick + 500,
        "the loop kept ticking: {} -> {}",
        before.sample.tick,
        after.sample.tick
    );
    assert_eq!(after.sample.mode, Mode::HacLac as u8);
    assert_eq!(after.sample.fault(), None);
    assert!(
        (after.sample.opening_um - 95.0).abs() < 0.05,
        "opening held: {}",
        after.sample.opening_um
    );
    assert!(after.commands_rejected >= 9, "{}", after.commands_rejected);
}

#[test]
fn sigterm_ramps_to_zero_volts_and_exits_zero() {
    let mut d = Daemon::start("term");
    let mut g = d.client();
    settle_at(&mut g, Mode::HacLac, 95.0);
    let v0 = g.state().unwrap().sample.left.command_v;
    assert!(v0 > 20.0, "{v0}");
    let sub = g.telemetry().unwrap();
    std::thread::sleep(Duration::from_millis(10));
    d.signal(libc::SIGTERM);
    let s = collect(&sub, Duration::from_secs(3), |s| {
        s.last()
            .is_some_and(|l| l.left.command_v == 0.0 && l.right.command_v == 0.0)
    });
    let (status, err) = d.wait_exit(Duration::from_secs(5));
    assert_eq!(status.code(), Some(0), "{err}");
    let last = s.last().expect("telemetry during the ramp");
    assert_eq!((last.left.command_v, last.right.command_v), (0.0, 0.0));
    // The ramp: from ~v0 to 0 V, never faster than v0 over the 200 ms stop ramp per tick.
    let start = s
        .iter()
        .position(|x| x.mode == Mode::Off as u8)
        .expect("mode off during the ramp");
    let max_step = s[start..]
        .windows(2)
        .map(|w| (w[1].left.command_v - w[0].left.command_v).abs())
        .fold(0.0, f64::max);
    assert!(
        max_step <= v0 / 4000.0 * 1.01 + 1e-9,
        "ramp step {max_step} V/tick for {v0} V over 4000 ticks"
    );
    let ramp_ticks = s.len() - start;
    assert!(ramp_ticks >= 3900, "ramp lasted {ramp_ticks} ticks");
}

#[test]
fn sigkill_then_restart_works_and_clients_see_daemon_gone() {
    let name = common::unique_name("kill");
    let mut d = Daemon::start_named(&name);
    let mut g = d.client();
    g.set_opening_um(98.0).unwrap();
    d.signal(libc::SIGKILL);
    let _ = d.wait_exit(Duration::from_secs(5));
    // The old client gets "daemon gone" from a command and from a wait, not a hang.
    let t = Instant::now();
    match g.set_opening_um(97.0) {
        Err(ClientError::DaemonGone(_)) => {}
        other => panic!("expected DaemonGone, got {other:?}"),
    }
    match g.next_state(Duration::from_secs(5)) {
        Err(ClientError::DaemonGone(_)) => {}
        other => panic!("expected DaemonGone, got {other:?}"),
    }
    assert!(t.elapsed() < Duration::from_secs(10));
    // A new daemon with the same name starts (stale resources cleaned) and serves.
    let d2 = Daemon::start_named(&name);
    let mut g2 = d2.client();
    let ack = g2.set_opening_um(97.0).unwrap();
    assert!(ack.effective_tick > 0);
    let out = gripctl(&name, &["status", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_second_daemon_with_the_same_name_refuses_to_start() {
    let d = Daemon::start("dup");
    let out = std::process::Command::new(common::bin("microgripd"))
        .args(["--name", &d.name, "--allow-non-rt"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("another microgripd already serves"), "{err}");
    // The first one is unaffected.
    assert!(d.client().state().unwrap().sample.tick > 0);
}

/// After `stop`, a motion is refused with the reason (it would change the setpoint and move
/// nothing; `--wait` used to time out); a mode set again holds the arms where they are, not at
/// the setpoint from before the stop.
#[test]
fn after_stop_motion_is_refused_and_a_new_mode_holds_where_the_arms_are() {
    let d = Daemon::start("modeoff");
    let mut g = d.client();
    settle_at(&mut g, Mode::HacLac, 95.0);
    let out = gripctl(&d.name, &["stop"]);
    assert!(out.status.success(), "{out:?}");
    let out = gripctl(&d.name, &["open", "97", "--wait", "0.05"]);
    let said = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{said}");
    assert!(
        said.contains("mode-off") && said.contains("set a mode first"),
        "{said}"
    );
    // Parked at 0 V, the arms go back towards rest (opening 100 um, hysteresis keeps some).
    std::thread::sleep(Duration::from_millis(400));
    let parked = g.state().unwrap().sample.opening_um;
    assert!(parked > 97.0, "still near the old setpoint: {parked} um");
    let out = gripctl(&d.name, &["mode", "hac-lac"]);
    assert!(out.status.success(), "{out:?}");
    std::thread::sleep(Duration::from_millis(200));
    let s = g.state().unwrap();
    assert!(
        (s.sample.opening_setpoint_um - parked).abs() < 0.3
            && (s.sample.opening_um - parked).abs() < 0.3,
        "parked at {parked} um; after the mode: setpoint {} um, opening {} um (the old setpoint was 95 um)",
        s.sample.opening_setpoint_um,
        s.sample.opening_um
    );
    let out = gripctl(&d.name, &["open", "97", "--wait", "0.05"]);
    assert!(out.status.success(), "{out:?}");
}

#[test]
fn gripctl_record_writes_full_rate_csv() {
    let d = Daemon::start("record");
    let path = std::env::temp_dir().join(format!("{}.csv", d.name));
    let out = gripctl(
        &d.name,
        &[
            "record",
            "--seconds",
            "0.5",
            "--out",
            path.to_str().unwrap(),
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    // Every field of the sample, the flags by name, and the gap marks.
    let mut want = vec![
        "tick".to_string(),
        "time_s".into(),
        "missed_before".into(),
        "lost_before".into(),
        "mode".into(),
        "shaping".into(),
        "fault".into(),
        "opening_um".into(),
        "opening_setpoint_um".into(),
    ];
    for arm in ["left", "right"] {
        for c in [
            "setpoint_um",
            "reference_um",
            "measured_um",
            "command_v",
            "feedforward_v",
            "adc_v",
            "dac_v",
            "limited_high",
            "limited_low",
            "sample_held",
            "shaped",
            "at_envelope",
        ] {
            want.push(format!("{arm}_{c}"));
        }
    }
    assert_eq!(header, want);
    let ticks: Vec<u64> = lines
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert!(ticks.len() > 5000, "{} rows in 0.5 s", ticks.len());
    assert!(
        ticks.windows(2).all(|w| w[1] == w[0] + 1),
        "every tick, in order"
    );
    let _ = std::fs::remove_file(path);
}

/// A daemon that dies mid-recording leaves a file that says so in its last line, and gripctl
/// exits non-zero (4: the daemon is gone); before, the partial file said nothing.
#[test]
fn a_recording_cut_by_the_daemons_death_says_so_and_fails() {
    let mut d = Daemon::start("recdeath");
    let path = std::env::temp_dir().join(format!("{}.csv", d.name));
    let out = common::record_until_the_daemon_dies(&mut d, &path);
    let said = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "{said}");
    assert!(said.contains("is INCOMPLETE"), "{said}");
    let text = std::fs::read_to_string(&path).unwrap();
    let last = text.lines().last().unwrap();
    assert!(
        last.starts_with("# INCOMPLETE: the recording ended early after ") && last.contains("gone"),
        "{last}"
    );
    assert!(
        text.lines().count() > 2000,
        "the rows before the death are kept"
    );
    let _ = std::fs::remove_file(path);
}

/// `record --around-next-command 20` waits for a command to take effect and keeps 20 ms
/// before it (400 ticks at 20 kHz), like a scope's pre-trigger.
#[test]
fn a_capture_around_the_next_command_keeps_its_pre_trigger() {
    let d = Daemon::start("rectrig");
    let mut g = d.client();
    settle_at(&mut g, Mode::HacLac, 95.0);
    let path = std::env::temp_dir().join(format!("{}.csv", d.name));
    let rec = std::process::Command::new(common::bin("gripctl"))
        .args(["--gripper", &d.name, "record", "--seconds", "0.1"])
        .args(["--around-next-command", "20", "--out"])
        .arg(&path)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(400));
    let ack = g.set_opening_um(97.0).unwrap();
    let out = rec.wait_with_output().unwrap();
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{said}");
    let text = std::fs::read_to_string(&path).unwrap();
    let rows: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let first_tick: u64 = rows[0][0].parse().unwrap();
    let setpoints: Vec<f64> = rows.iter().map(|r| r[9].parse().unwrap()).collect();
    let change = setpoints
        .windows(2)
        .position(|w| w[0] != w[1])
        .expect("the setpoint change is in the capture")
        + 1;
    let change_tick: u64 = rows[change][0].parse().unwrap();
    assert_eq!(change_tick, ack.effective_tick, "{said}");
    assert_eq!(change, 400, "20 ms of pre-trigger at 20 kHz");
    assert_eq!(change_tick - first_tick, 400);
    // Then 0.1 s after the trigger, counted in the loop's periods: the rows and the periods
    // the loop missed between them (`missed_before`). (Counted on the recorder's own clock it
    // came out short when its last batch came later than the trigger's: 1909 rows and 24
    // missed periods on one CI run.)
    let missed_after: usize = rows[change..]
        .iter()
        .map(|r| r[2].parse::<usize>().unwrap())
        .sum();
    assert!(
        rows.len() - change + missed_after >= 2000,
        "{} rows and {missed_after} missed periods after",
        rows.len() - change
    );
    let _ = std::fs::remove_file(path);
}
