//! Hardware in the loop without hardware: `microgrip-card` (the plant on its own clock, behind
//! an emulated NI PXI-6259) + `microgripd` on the Comedi backend, reaching the card through
//! Debian's unmodified libcomedi and the interposer, + clients. Each test has a device of its
//! own; the tests that time the loop run one at a time (two 20 kHz loops on one CPU would
//! time each other, not the system).

mod common;

use common::{Card, Daemon, daemon_command, hil_config, remove_card_file, with_card_env};
use microgrip_client::{ClientError, FaultCode, Mode};
use microgrip_design::design::{DesignSetup, report};
use std::process::Command;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// One real-time HIL run at a time.
static TIMED: Mutex<()> = Mutex::new(());

fn timed() -> std::sync::MutexGuard<'static, ()> {
    TIMED.lock().unwrap_or_else(|e| e.into_inner())
}

fn hil_daemon(tag: &str, card: &Card) -> Daemon {
    let name = common::unique_name(tag);
    let cfg = hil_config(&card.device, &[]);
    let mut cmd = daemon_command(&name, Some(&cfg));
    with_card_env(&mut cmd, &card.device);
    Daemon::spawn(&name, cmd)
}

#[test]
fn comedi_board_info_prints_the_emulated_board() {
    let device = Card::device("board-info");
    let _card = Card::start(&device);
    let mut c = Command::new("comedi_board_info");
    c.arg(&device);
    with_card_env(&mut c, &device);
    let out = c
        .output()
        .expect("comedi_board_info (Debian libcomedi0; .ci/setup installs it)");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for want in [
        "driver name: ni_pcimio",
        "board name: pxi-6259",
        "number of subdevices: 7",
        "type: 6 (counter)",
        "type: 1 (analog input)",
        "number of channels: 32",
        "max data value: 65535",
        "[-10 V,10 V] [-5 V,5 V] [-2 V,2 V] [-1 V,1 V] [-0.5 V,0.5 V] [-0.2 V,0.2 V] [-0.1 V,0.1 V]",
        "type: 2 (analog output)",
        "[-10 V,10 V] [-5 V,5 V] [-10*EXT V,10*EXT V]",
        "type: 5 (digital I/O)",
        "type: 9 (calibration)",
        "type: 8 (memory)",
    ] {
        assert!(text.contains(want), "missing {want:?} in:\n{text}");
    }
    // Without the interposer the same path is no device at all.
    let bare = Command::new("comedi_board_info")
        .arg(&device)
        .output()
        .unwrap();
    assert!(!bare.status.success());
    remove_card_file(&device);
}

#[test]
fn probe_lists_the_device_and_says_the_config_fits() {
    let device = Card::device("probe");
    let _card = Card::start(&device);
    let cfg = hil_config(&device, &[]);
    let mut c = Command::new(common::bin("microgripd"));
    c.args(["probe", "--config", cfg.to_str().unwrap()]);
    with_card_env(&mut c, &device);
    let out = c.output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for want in [
        "driver ni_pcimio, board pxi-6259",
        "subdevice 0: analog input, 32 channels, maxdata 65535",
        "ranges: 0 [-10, 10] V, 1 [-5, 5] V, 2 [-2, 2] V",
        "no calibration file at",
        "ok    backend.Comedi.analog_output.left_channel: channel 0, range 1 [-5, 5] V",
        "ok    gripper.left.max_v: 100 V is 2 V at the card",
        "ok    calibration: the range table's linear conversion",
        "the configuration fits the device",
    ] {
        assert!(text.contains(want), "missing {want:?} in:\n{text}");
    }
    remove_card_file(&device);
}

#[test]
fn configs_that_do_not_fit_the_device_are_refused_with_the_field_and_the_capabilities() {
    let device = Card::device("mismatch");
    let _card = Card::start(&device);
    // (config edits, the field named, what the device is said to have)
    type Case<'a> = (&'a [(&'a str, &'a str)], &'a str, &'a str);
    let cases: [Case; 6] = [
        (
            &[(
                "analog_input: (subdevice: 0,",
                "analog_input: (subdevice: 9,",
            )],
            "backend.Comedi.analog_input.subdevice",
            "7 subdevices (0 to 6)",
        ),
        (
            &[(
                "analog_input: (subdevice: 0,",
                "analog_input: (subdevice: 1,",
            )],
            "backend.Comedi.analog_input.subdevice",
            "subdevice 1 of type analog output",
        ),
        (
            &[(
                "left_channel: 0, right_channel: 1, range: Volts(-10.0, 10.0)",
                "left_channel: 40, right_channel: 1, range: Volts(-10.0, 10.0)",
            )],
            "backend.Comedi.analog_input.left_channel",
            "32 channels (0 to 31) on subdevice 0",
        ),
        (
            &[("range: Volts(-2.0, 2.0)", "range: Index(7)")],
            "backend.Comedi.analog_output.range",
            "ranges 0 [-10, 10] V, 1 [-5, 5] V, 2 [-10, 10] V (external reference)",
        ),
        (
            &[("range: Volts(-10.0, 10.0)", "range: Volts(-20.0, 20.0)")],
            "backend.Comedi.analog_input.range",
            "0 [-10, 10] V",
        ),
        (
            // x15 amplifiers: 100 V needs 6.7 V at the card, beyond the +-5 V range asked for.
            &[
                ("range: Volts(-2.0, 2.0)", "range: Index(1)"),
                ("amplifier_gain: 50.0,", "amplifier_gain: 15.0,"),
            ],
            "gripper.left.max_v",
            "analog output range 1 (subdevice 1, channel 0) [-5, 5] V",
        ),
    ];
    for (edits, field, has) in cases {
        let cfg = hil_config(&device, edits);
        let mut c = Command::new(common::bin("microgripd"));
        c.args([
            "--config",
            cfg.to_str().unwrap(),
            "--name",
            &common::unique_name("mm"),
            "--allow-non-rt",
        ]);
        with_card_env(&mut c, &device);
        let out = c.output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(78), "{edits:?}: {err}");
        assert!(
            err.contains(&format!("field `{field}`")) && err.contains(has),
            "{edits:?}: want {field} and {has:?} in {err}"
        );
    }
    // No card for the path: the device does not exist (a restart may cure it: exit 1).
    let cfg = hil_config("/dev/comedi-nobody-here", &[]);
    let mut c = Command::new(common::bin("microgripd"));
    c.args([
        "--config",
        cfg.to_str().unwrap(),
        "--name",
        &common::unique_name("nodev"),
        "--allow-non-rt",
    ]);
    with_card_env(&mut c, "/dev/comedi-nobody-here");
    let out = c.output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("cannot open /dev/comedi-nobody-here: No such device"),
        "{err}"
    );
    remove_card_file(&device);
}

/// The design report's shaped nominal step (`microgrip-design report`'s feedforward table).
fn feedforward_t5_ms(r: &microgrip_design::design::Report, mode: &str) -> f64 {
    r.feedforward
        .iter()
        .find(|c| c.mode == mode && c.case == "nominal" && c.tracking.as_deref() == Some("inverse"))
        .and_then(|c| c.t5_ms)
        .expect("the report has the nominal shaped step")
}

#[test]
fn the_opening_step_settles_on_the_card_like_the_design_report() {
    let _one = timed();
    let device = Card::device("step");
    let card = Card::start(&device);
    let d = hil_daemon("hil-step", &card);
    let mut g = d.client();
    let r = report(&DesignSetup::default()).unwrap();
    let mut feedback_t5 = [0.0; 2];
    for (i, (mode, design)) in [
        (Mode::HacLac, r.discrete.hac_lac.closed_loop.t5_ms.unwrap()),
        (Mode::Rst, r.discrete.rst.closed_loop.t5_ms.unwrap()),
    ]
    .into_iter()
    .enumerate()
    {
        let t5 = common::opening_step_t5_ms(&mut g, mode);
        feedback_t5[i] = t5;
        eprintln!(
            "HIL {} 5 um opening step: t5 {t5:.2} ms (design, discrete: {design:.2} ms)",
            mode.name()
        );
        assert!(
            (t5 - design).abs() <= 0.2 * design,
            "{}: t5 {t5:.2} ms vs design {design:.2} ms",
            mode.name()
        );
    }
    // Shaped (issue #11; `hil.ron` shapes by default, asked here explicitly), through
    // libcomedi and the emulated card: the design report's 2.6-2.7 ms; measured here
    // 2.5-3.0 ms in most steps. The loop misses a few periods in nearly every step on this VM
    // (the longest run 3-9 periods; the host steals whole milliseconds at times). The card
    // holds the outputs meanwhile: held in the fast part of a shaped move, they excite the
    // second mode and cost up to ~4 ms (a 2.5 ms stall costs 8-11 ms: `daemon/tests/stall.rs`
    // measures that on its own). So each mode takes three steps and the best of them is
    // bounded at 1.5 x the design: what the controller does on the card when the loop runs on
    // time. Every step is printed. (Before the feedforward's hysteresis model forgot the
    // dither at rest, these took 5.6-34 ms.)
    for (mode, design) in [
        (Mode::Rst, feedforward_t5_ms(&r, "rst")),
        (Mode::HacLac, feedforward_t5_ms(&r, "hac-lac")),
    ] {
        let alone = feedback_t5[if mode == Mode::HacLac { 0 } else { 1 }];
        let mut best = f64::MAX;
        for attempt in 1..=3 {
            let s = common::opening_step(&mut g, mode, microgrip_client::Shaping::On);
            eprintln!(
                "HIL {} 5 um opening step, shaped: t5 {:.2} ms (design {design:.2} ms, feedback \
                 alone {alone:.2} ms; step {attempt} of 3, longest stall {} periods)",
                mode.name(),
                s.t5_ms,
                s.longest_stall_periods
            );
            best = best.min(s.t5_ms);
        }
        assert!(
            best <= 1.5 * design,
            "{}: shaped t5 at best {best:.2} ms vs design {design:.2} ms",
            mode.name(),
        );
    }
    let s = g.state().unwrap();
    assert_eq!(s.sample.fault(), None);
    drop(d);
    remove_card_file(&device);
}

#[test]
fn a_killed_card_faults_the_daemon_which_keeps_serving_and_resumes_after_a_restart() {
    let _one = timed();
    let device = Card::device("kill");
    let mut card = Card::start(&device);
    let mut d = hil_daemon("hil-kill", &card);
    let mut g = d.client();
    g.set_mode(Mode::HacLac).unwrap();
    g.set_opening_um(95.0).unwrap();
    g.wait_settled(0.05, Duration::from_secs(5)).unwrap();
    let before = g.state().unwrap().sample.tick;
    card.kill();
    let killed = Instant::now();
    // The fault comes within the stale limit (20 ticks = 1 ms) plus the daemon's notice of a
    // dead card (four conversion periods): well within 100 ms even with host steal.
    let faulted = loop {
        let s = g.next_state(Duration::from_secs(2)).unwrap();
        if let Some(f) = s.sample.fault() {
            break (s, f);
        }
        assert!(
            killed.elapsed() < Duration::from_secs(2),
            "no fault after the card died"
        );
    };
    let (s, f) = faulted;
    eprintln!(
        "card killed: fault {f} at tick {} ({} ticks after the hold)",
        s.sample.tick,
        s.sample.tick - before
    );
    assert!(
        matches!(f.code, FaultCode::IoRead | FaultCode::StaleSample),
        "{f}"
    );
    assert_eq!(f.detail, libc::ENODEV, "the device is gone: {f}");
    assert!(f.to_string().starts_with("io-read ("), "{f}");
    // It keeps serving state (the fault named), refuses motion, and does not exit.
    match g.set_opening_um(96.0) {
        Err(ClientError::Rejected { reason, detail }) => {
            assert_eq!(reason, microgrip_client::Reason::Faulted);
            // The refusal names the fault it was refused for.
            assert_eq!(detail.fault, Some(f), "{detail}");
            assert!(
                detail.to_string().contains(&format!("holds the fault {f}")),
                "{detail}"
            );
        }
        other => panic!("{other:?}"),
    }
    std::thread::sleep(Duration::from_millis(500));
    let later = g.state().unwrap();
    assert!(later.sample.tick > s.sample.tick + 5000, "still ticking");
    assert_eq!(later.sample.fault(), Some(f), "the first cause stays");
    assert_eq!(later.sample.mode, Mode::Off as u8, "parked");
    assert!(
        d.child.try_wait().unwrap().is_none(),
        "the daemon did not exit"
    );
    // The card comes back: clear the fault, close again.
    let _card = Card::start(&device);
    g.clear_fault().unwrap();
    g.set_mode(Mode::HacLac).unwrap();
    g.set_opening_um(95.0).unwrap();
    let settled = g.wait_settled(0.05, Duration::from_secs(5)).unwrap();
    assert_eq!(settled.sample.fault(), None);
    assert!((settled.sample.opening_um - 95.0).abs() < 0.05);
    d.signal(libc::SIGTERM);
    let (status, err) = d.wait_exit(Duration::from_secs(10));
    assert_eq!(status.code(), Some(0), "{err}");
    remove_card_file(&device);
}

#[test]
fn a_stalled_card_goes_stale_and_faults() {
    let _one = timed();
    let device = Card::device("stall");
    let card = Card::start(&device);
    let d = hil_daemon("hil-stall", &card);
    let mut g = d.client();
    g.set_mode(Mode::HacLac).unwrap();
    card.signal(libc::SIGSTOP);
    let start = Instant::now();
    let f = loop {
        let s = g.next_state(Duration::from_secs(2)).unwrap();
        if let Some(f) = s.sample.fault() {
            break f;
        }
        assert!(
            start.elapsed() < Duration::from_secs(2),
            "no fault while the card stalls"
        );
    };
    card.signal(libc::SIGCONT);
    eprintln!(
        "card stalled: fault {f} after {:.1} ms",
        start.elapsed().as_secs_f64() * 1e3
    );
    assert_eq!(f.code, FaultCode::StaleSample, "{f}");
    // The daemon said so at once, with the tick and what raised it (off the control thread:
    // its supervisor prints within a beat).
    std::thread::sleep(Duration::from_millis(300));
    drop(g);
    let mut d = d;
    d.signal(libc::SIGTERM);
    let (_, log) = d.wait_exit(Duration::from_secs(10));
    let line = log
        .lines()
        .find(|l| l.starts_with("microgripd: FAULT stale-sample"))
        .unwrap_or_else(|| panic!("no fault line in:\n{log}"));
    assert!(
        line.contains(" at tick ") && line.contains("ticks without a valid sample"),
        "{line}"
    );
    remove_card_file(&device);
}

#[test]
fn identification_on_the_card_recovers_its_plant() {
    let _one = timed();
    let device = Card::device("identify");
    let _card = Card::start(&device);
    let cfg = hil_config(&device, &[]);
    let out_path =
        std::env::temp_dir().join(format!("{}-identified.ron", common::unique_name("id")));
    let mut c = Command::new(common::bin("microgrip-design"));
    c.args([
        "identify",
        "--config",
        cfg.to_str().unwrap(),
        "--points",
        "40",
        "--out",
        out_path.to_str().unwrap(),
    ]);
    with_card_env(&mut c, &device);
    let out = c.output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{text}{err}");
    assert!(
        err.contains("identify: swept sine: done in "),
        "the progress is shown: {err}"
    );
    eprintln!("{text}");
    let fragment = std::fs::read_to_string(&out_path).unwrap();
    let num = |key: &str| -> f64 {
        fragment
            .lines()
            .find_map(|l| l.trim().strip_prefix(key))
            .and_then(|v| v.trim_end_matches(',').trim().parse().ok())
            .unwrap_or_else(|| panic!("{key} in {fragment}"))
    };
    // The accuracy documented for the in-process simulation (tests/identify.rs).
    assert!((num("alpha0_um_v:") - 0.0637).abs() < 0.0005, "{fragment}");
    assert!((num("alpha_e_um_v:") - 0.0131).abs() < 0.0005, "{fragment}");
    let modes: Vec<(f64, f64, f64)> = fragment
        .lines()
        .filter(|l| l.contains("wn_rad_s"))
        .map(|l| {
            let f = |k: &str| {
                l.split(k)
                    .nth(1)
                    .unwrap()
                    .split([',', ')'])
                    .next()
                    .unwrap()
                    .trim()
                    .parse::<f64>()
                    .unwrap()
            };
            (f("gain:"), f("wn_rad_s:"), f("zeta:"))
        })
        .collect();
    assert_eq!(modes.len(), 2, "{fragment}");
    assert!((modes[0].1 / 1597.1 - 1.0).abs() < 0.01, "{modes:?}");
    assert!((modes[1].1 / 5934.1 - 1.0).abs() < 0.01, "{modes:?}");
    assert!((modes[1].0 - 0.8904).abs() < 0.02, "{modes:?}");
    assert!((modes[1].2 - 0.0212).abs() < 0.003, "{modes:?}");
    let _ = std::fs::remove_file(out_path);
    remove_card_file(&device);
}

/// The last voltage written to an analog output of the emulated card (V at its terminals).
fn last_ao_v(device: &str, chan: u32) -> f64 {
    let m = microgrip_plant_sim::card::shm::CardMapping::open(device).unwrap();
    let shm = m.shm();
    let head = shm.ao[chan as usize]
        .head
        .load(std::sync::atomic::Ordering::Acquire);
    let mut last = f64::NAN;
    shm.ao_writes_since(chan, head.saturating_sub(1), |_, _, v| last = v);
    last
}

#[test]
fn after_a_sigkill_the_units_stop_post_command_parks_both_outputs() {
    let _one = timed();
    let device = Card::device("park");
    let card = Card::start(&device);
    let cfg = hil_config(&card.device, &[]);
    let name = common::unique_name("hil-park");
    let mut cmd = daemon_command(&name, Some(&cfg));
    with_card_env(&mut cmd, &card.device);
    let mut d = Daemon::spawn(&name, cmd);
    let mut g = d.client();
    g.set_mode(Mode::HacLac).unwrap();
    // Both arms closed by 5 um: about 78 V on each piezo, 1.6 V at the card.
    g.set_opening_um(90.0).unwrap();
    g.wait_settled(0.05, Duration::from_secs(5)).unwrap();
    d.signal(libc::SIGKILL);
    let _ = d.wait_exit(Duration::from_secs(5));
    let held = [last_ao_v(&device, 0), last_ao_v(&device, 1)];
    assert!(
        held.iter().all(|v| v.abs() > 1.0),
        "the killed daemon left {held:?} V: the card holds its last voltage"
    );
    // The unit's ExecStopPost, pointed at this build and this config.
    let unit = std::fs::read_to_string(concat!(
        env!("MICROGRIP_ROOT"),
        "/config/microgripd.service"
    ))
    .unwrap();
    let post = unit
        .lines()
        .find_map(|l| l.strip_prefix("ExecStopPost="))
        .expect("ExecStopPost in the unit");
    let argv: Vec<String> = post
        .split_whitespace()
        .map(|a| match a {
            "/usr/local/bin/microgripd" => common::bin("microgripd").display().to_string(),
            "/etc/microgrip/microgripd.ron" => cfg.display().to_string(),
            other => other.to_string(),
        })
        .collect();
    let mut park = std::process::Command::new(&argv[0]);
    park.args(&argv[1..]);
    with_card_env(&mut park, &card.device);
    let out = park.output().unwrap();
    assert!(
        out.status.success(),
        "{post}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("both outputs at 0 V"));
    // 0 V to the converter's resolution: the code nearest 0 V on the +-2 V, 16-bit range.
    let lsb_v = 4.0 / 65535.0;
    let parked = [last_ao_v(&device, 0), last_ao_v(&device, 1)];
    assert!(
        parked.iter().all(|v| v.abs() <= 1.5 * lsb_v),
        "after park: {parked:?} V"
    );
    drop(card);
    remove_card_file(&device);
}
