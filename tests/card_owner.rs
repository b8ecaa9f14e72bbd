//! One owner per card, a dead card that does not poison its successors, and a card whose
//! conversion clock does not fit the loop: issue #21's findings on the emulated card, with
//! real processes (the card, daemons, `microgripd park`, `microgrip-design identify`) through
//! Debian's libcomedi and the interposer.

mod common;

use common::{Card, Daemon, daemon_command, hil_config, remove_card_file, with_card_env};
use microgrip_client::{FaultCode, Mode};
use std::process::{Command, Output};
use std::sync::Mutex;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// One 20 kHz daemon at a time (they would time each other).
static TIMED: Mutex<()> = Mutex::new(());

fn timed() -> std::sync::MutexGuard<'static, ()> {
    TIMED.lock().unwrap_or_else(|e| e.into_inner())
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// The last voltage written to an analog output of the emulated card (V at its terminals) and
/// how many writes it has had.
fn last_ao(device: &str, chan: u32) -> (f64, u64) {
    let m = microgrip_plant_sim::card::shm::CardMapping::open(device).unwrap();
    let shm = m.shm();
    let head = shm.ao[chan as usize].head.load(Ordering::Acquire);
    let mut last = f64::NAN;
    shm.ao_writes_since(chan, head.saturating_sub(1), |_, _, v| last = v);
    (last, head)
}

/// Runs `c` on the emulated `device` to its end, within `bound`: a process that does not end
/// by then (a daemon that did not refuse, a hang) is killed and the test fails.
fn run_bounded(mut c: Command, device: &str, bound: Duration) -> Output {
    with_card_env(&mut c, device);
    let mut child = c
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > bound {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!("{c:?} did not end within {bound:?}: {}", text(&out));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

fn run(c: Command, device: &str) -> Output {
    run_bounded(c, device, Duration::from_secs(20))
}

#[test]
fn a_second_controller_is_refused_while_a_daemon_owns_the_card() {
    let _one = timed();
    let device = Card::device("owner");
    let card = Card::start(&device);
    let cfg = hil_config(&card.device, &[]);
    let name = common::unique_name("hil-owner");
    let mut cmd = daemon_command(&name, Some(&cfg));
    with_card_env(&mut cmd, &card.device);
    let d = Daemon::spawn(&name, cmd);
    let mut g = d.client();
    g.set_mode(Mode::HacLac).unwrap();
    g.set_opening_um(90.0).unwrap();
    let held = g.wait_settled(0.05, Duration::from_secs(5)).unwrap();
    let pid = d.child.id().to_string();
    let refused_by_owner = |o: &Output, what: &str| {
        let t = text(o);
        assert_eq!(o.status.code(), Some(1), "{what}: {t}");
        assert!(
            t.contains("is owned by another controller") && t.contains(&pid),
            "{what}: {t}"
        );
    };
    // A second daemon with another name on the same card.
    let other = common::unique_name("hil-owner-2");
    let out = run(daemon_command(&other, Some(&cfg)), &device);
    refused_by_owner(&out, "a second daemon");
    // park and identify, as the unit's ExecStopPost and a lab member would run them.
    let mut park = Command::new(common::bin("microgripd"));
    park.args(["park", "--config", cfg.to_str().unwrap()]);
    refused_by_owner(&run(park, &device), "park");
    let mut identify = Command::new(common::bin("microgrip-design"));
    identify.args(["identify", "--quiet", "--config", cfg.to_str().unwrap()]);
    refused_by_owner(&run(identify, &device), "identify");
    // Forced, park passes the lock file but the driver's subdevice locks refuse its writes.
    let mut forced = Command::new(common::bin("microgripd"));
    forced.args(["park", "--force", "--config", cfg.to_str().unwrap()]);
    let out = run(forced, &device);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    assert!(text(&out).contains("Permission denied"), "{}", text(&out));
    // probe names the owner.
    let mut probe = Command::new(common::bin("microgripd"));
    probe.args(["probe", "--config", cfg.to_str().unwrap()]);
    let out = run(probe, &device);
    assert!(
        text(&out).contains(&format!("owner: microgripd (pid {pid}) holds the card")),
        "{}",
        text(&out)
    );
    // The owner never noticed: still at 90 um, no fault, its outputs its own.
    std::thread::sleep(Duration::from_millis(100));
    let s = g.state().unwrap();
    assert_eq!(s.sample.fault(), None);
    assert!((s.sample.opening_um - held.sample.opening_um).abs() < 0.05);
    let (v, _) = last_ao(&device, 0);
    assert!(v > 1.0, "the owner's output {v} V at the card");
    // Once the owner is gone, park takes the card and drives both outputs to 0 V.
    drop(g);
    let mut d = d;
    d.signal(libc::SIGKILL);
    let _ = d.wait_exit(Duration::from_secs(5));
    let mut park = Command::new(common::bin("microgripd"));
    park.args(["park", "--config", cfg.to_str().unwrap()]);
    let out = run(park, &device);
    assert!(out.status.success(), "{}", text(&out));
    // 0 V within a DAC step (the code for 0 V is 76 uV off on the +-5 V range).
    for chan in [0, 1] {
        let (v, _) = last_ao(&device, chan);
        assert!(v.abs() < 1e-3, "output {chan} at {v} V");
    }
    drop(card);
    remove_card_file(&device);
}

/// Leaves the registers' analog-input sequence odd, as a card SIGKILLed in the middle of
/// publishing a conversion would (the window is a few hundred ns; its effect is this).
fn tear(device: &str) {
    let m = microgrip_plant_sim::card::shm::CardMapping::open(device).unwrap();
    let seq = &m.shm().ai_seq;
    let s = seq.load(Ordering::Acquire);
    seq.store(s | 1, Ordering::Release);
}

#[test]
fn a_card_killed_mid_write_does_not_poison_its_successors() {
    let _one = timed();
    let device = Card::device("torn");
    let mut card = Card::start(&device);
    card.kill();
    tear(&device);
    let cfg = hil_config(&device, &[]);
    // No card, a torn block: a daemon gives up at its first exchange at once, and says why
    // (it spun at 82 % CPU and ignored SIGTERM before).
    let name = common::unique_name("hil-torn");
    let out = run_bounded(
        daemon_command(&name, Some(&cfg)),
        &device,
        Duration::from_secs(10),
    );
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    assert!(
        text(&out).contains("first exchange") && text(&out).contains("No such device"),
        "{}",
        text(&out)
    );
    // The next card heals the block, and a daemon runs on it as on a fresh one.
    let card = Card::start(&device);
    assert!(card.log().contains("made whole again"), "{}", card.log());
    let mut cmd = daemon_command(&name, Some(&cfg));
    with_card_env(&mut cmd, &device);
    let d = Daemon::spawn(&name, cmd);
    let mut g = d.client();
    g.set_opening_um(95.0).unwrap();
    g.wait_settled(0.05, Duration::from_secs(5)).unwrap();
    let s = g.state().unwrap();
    assert_eq!(s.sample.fault(), None);
    // A block torn under a live card (its parity inverted): reads give up, samples are held,
    // and the daemon faults stale-sample within its limit instead of spinning.
    tear(&device);
    let start = Instant::now();
    let fault = loop {
        let s = g.state().unwrap();
        if let Some(f) = s.sample.fault() {
            break f;
        }
        assert!(start.elapsed() < Duration::from_secs(5), "no fault");
        std::thread::sleep(Duration::from_millis(10));
    };
    assert_eq!(fault.code, FaultCode::StaleSample, "{fault}");
    // And it still answers SIGTERM within its ramp.
    let mut d = d;
    d.signal(libc::SIGTERM);
    let (status, err) = d.wait_exit(Duration::from_secs(5));
    assert!(status.success(), "{err}");
    drop(card);
    remove_card_file(&device);
}

#[test]
fn a_card_at_another_rate_than_the_loop_is_refused() {
    let _one = timed();
    for (rate, what) in [
        ("1000", "each conversion would be read"),
        ("100000", "only one conversion in"),
    ] {
        let device = Card::device(&format!("rate{rate}"));
        let card = Card::start_with(
            &device,
            &[("rate_hz: 20000,", &format!("rate_hz: {rate},"))],
        );
        let cfg = hil_config(&device, &[]);
        // probe says so, naming the field.
        let mut probe = Command::new(common::bin("microgripd"));
        probe.args(["probe", "--config", cfg.to_str().unwrap()]);
        let out = run(probe, &device);
        let t = text(&out);
        assert_eq!(out.status.code(), Some(78), "{t}");
        assert!(
            t.contains("FAIL  field `backend.Comedi.conversion_clock`") && t.contains(what),
            "{rate} Hz: {t}"
        );
        // The daemon refuses the configuration (exit 78: a restart would not help).
        let name = common::unique_name("hil-rate");
        let out = run(daemon_command(&name, Some(&cfg)), &device);
        assert_eq!(out.status.code(), Some(78), "{rate} Hz: {}", text(&out));
        assert!(text(&out).contains(what), "{rate} Hz: {}", text(&out));
        drop(card);
        remove_card_file(&device);
    }
}
