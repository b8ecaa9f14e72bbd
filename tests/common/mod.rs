//! Helpers for tests that run microgripd and gripctl as real processes.
#![allow(dead_code)]

pub mod domain;
pub mod nspawn;
pub mod ptrace;
pub mod python;
pub mod quiet;
pub mod users;
pub mod view;

use microgrip_client::{Gripper, TelemetrySample, TelemetrySubscriber};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// A workspace binary, built by `cargo test --workspace` beside this test's executable.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test exe");
    let dir = exe.parent().and_then(|d| d.parent()).expect("target dir");
    let p = dir.join(name);
    assert!(
        p.exists(),
        "{} is not built: run the tests with `cargo test --release --workspace`",
        p.display()
    );
    p
}

/// The environment variable under which a skipped test fails instead (`.ci/run` sets it).
pub const NO_SKIPS: &str = "MICROGRIP_NO_SKIPS";

/// Says loudly that `test` did not run and why; panics instead when skips are failures
/// ([`NO_SKIPS`] set to 1, as in CI).
pub fn skip(test: &str, why: &str) {
    if std::env::var(NO_SKIPS).is_ok_and(|v| v == "1") {
        panic!("{test} would be SKIPPED ({why}), and {NO_SKIPS}=1 makes a skip a failure");
    }
    eprintln!("SKIPPED {test}: {why}");
}

pub fn unique_name(tag: &str) -> String {
    static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    format!(
        "{tag}-{}-{}",
        std::process::id(),
        N.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    )
}

/// A running microgripd; SIGKILLed on drop if still alive.
pub struct Daemon {
    pub child: Child,
    pub name: String,
}

/// A microgripd command line for `name`, on `config` (None: the embedded sim).
pub fn daemon_command(name: &str, config: Option<&Path>) -> Command {
    let mut c = Command::new(bin("microgripd"));
    c.args([
        "--name",
        name,
        "--allow-non-rt",
        "--status-interval-s",
        "60",
    ]);
    if let Some(p) = config {
        c.arg("--config").arg(p);
    }
    c.stdout(Stdio::null()).stderr(Stdio::piped());
    c
}

impl Daemon {
    pub fn start(tag: &str) -> Daemon {
        Daemon::start_named(&unique_name(tag))
    }

    pub fn start_named(name: &str) -> Daemon {
        Daemon::spawn(name, daemon_command(name, None))
    }

    /// Starts `cmd` (a [`daemon_command`], perhaps with more environment) and waits until it
    /// serves `name`.
    pub fn spawn(name: &str, mut cmd: Command) -> Daemon {
        let child = cmd.spawn().expect("spawn microgripd");
        let mut d = Daemon {
            child,
            name: name.to_string(),
        };
        d.wait_ready();
        d
    }

    fn wait_ready(&mut self) {
        let start = Instant::now();
        loop {
            if Gripper::connect(&self.name).is_ok() {
                return;
            }
            if let Some(status) = self.child.try_wait().unwrap() {
                let (_, err) = self.wait_exit(Duration::from_secs(1));
                panic!(
                    "microgripd {} exited with {status} before serving:\n{err}",
                    self.name
                );
            }
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "microgripd {} did not come up",
                self.name
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    pub fn client(&self) -> Gripper {
        Gripper::connect(&self.name).expect("connect")
    }

    pub fn signal(&self, sig: i32) {
        // SAFETY: kill takes plain integers; the pid is our own child.
        unsafe { libc::kill(self.child.id() as i32, sig) };
    }

    /// Waits for the exit; returns the status and the stderr.
    pub fn wait_exit(&mut self, timeout: Duration) -> (std::process::ExitStatus, String) {
        wait_child_exit(&mut self.child, timeout)
    }
}

/// Waits for `child` to exit (failing the test after `timeout`: a hang); returns the status and
/// its stderr (when piped).
pub fn wait_child_exit(
    child: &mut std::process::Child,
    timeout: Duration,
) -> (std::process::ExitStatus, String) {
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            start.elapsed() < timeout,
            "microgripd did not exit within {timeout:?}"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    let mut err = String::new();
    if let Some(mut e) = child.stderr.take() {
        use std::io::Read;
        let _ = e.read_to_string(&mut err);
    }
    (status, err)
}

impl Drop for Daemon {
    /// Kills the daemon if it still runs. When the test failed, says why from the daemon's
    /// side first: the fault in its last state (by name) and its log.
    fn drop(&mut self) {
        let alive = self.child.try_wait().ok().flatten().is_none();
        if std::thread::panicking() {
            let fault = match Gripper::connect(&self.name).and_then(|mut g| g.state()) {
                Ok(s) => s
                    .sample
                    .fault()
                    .map_or("none".to_string(), |f| f.to_string()),
                Err(e) => format!("unknown (no state: {e})"),
            };
            eprintln!(
                "microgripd {}: the test failed; the daemon's fault: {fault}",
                self.name
            );
        }
        if alive {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
        if std::thread::panicking()
            && let Some(mut e) = self.child.stderr.take()
        {
            use std::io::Read;
            let mut log = String::new();
            let _ = e.read_to_string(&mut log);
            eprintln!("microgripd {}'s log:\n{log}", self.name);
        }
    }
}

pub fn gripctl(name: &str, args: &[&str]) -> Output {
    Command::new(bin("gripctl"))
        .arg("--gripper")
        .arg(name)
        .args(args)
        .output()
        .expect("run gripctl")
}

/// The sample count in gripctl record's closing line ("recorded N samples in ...").
pub fn recorded_samples(said: &str) -> u64 {
    said.split("recorded ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no sample count in gripctl's output: {said}"))
}

/// `gripctl record` into `path` for 30 s, with the daemon SIGKILLed once the recording has
/// begun (its file holds samples) and half a second has passed: what gripctl said and how it
/// ended. A fixed half second alone let a loaded machine kill the daemon before the recorder
/// had connected (it then said "no microgripd is running", one CI run).
pub fn record_until_the_daemon_dies(d: &mut Daemon, path: &Path) -> Output {
    let _ = std::fs::remove_file(path);
    let rec = Command::new(bin("gripctl"))
        .args(["--gripper", &d.name, "record", "--seconds", "30", "--out"])
        .arg(path)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    // Begun: more than the header and the metadata were written (the writer's buffer is
    // flushed as it fills, so a growing file is a recording under way).
    while std::fs::metadata(path).map_or(0, |m| m.len()) < 64 * 1024 {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the recorder never began"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(500));
    d.child.kill().unwrap();
    let _ = d.child.wait();
    rec.wait_with_output().unwrap()
}

/// Collects telemetry until `until(samples)` is true or `timeout`; checks sequence contiguity.
pub fn collect(
    sub: &TelemetrySubscriber,
    timeout: Duration,
    mut until: impl FnMut(&[TelemetrySample]) -> bool,
) -> Vec<TelemetrySample> {
    let start = Instant::now();
    let mut out: Vec<TelemetrySample> = Vec::new();
    let mut last_seq = None;
    while start.elapsed() < timeout {
        let mut got = false;
        while let Some(b) = sub.receive().expect("telemetry") {
            got = true;
            if let Some(prev) = last_seq {
                assert_eq!(b.seq, prev + 1, "telemetry batch lost");
            }
            last_seq = Some(b.seq);
            out.extend_from_slice(&b.samples[..b.count as usize]);
        }
        if until(&out) {
            break;
        }
        if !got {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    out
}

/// The interposer library (a cdylib no test target builds): built once per test process with
/// the same cargo, so it is always the current source's.
pub fn preload_library() -> PathBuf {
    static BUILT: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    BUILT
        .get_or_init(|| {
            let out = Command::new(env!("CARGO"))
                .args([
                    "build",
                    "--release",
                    "-p",
                    "microgrip-comedi-preload",
                    "-p",
                    "microgrip-plant-sim",
                    "--lib",
                    "--bin",
                    "microgrip-card",
                ])
                .current_dir(env!("MICROGRIP_ROOT"))
                .output()
                .expect("run cargo");
            assert!(
                out.status.success(),
                "cargo build of the interposer: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            let p = bin("libmicrogrip_comedi_preload.so");
            assert!(p.exists(), "{}", p.display());
            p
        })
        .clone()
}

/// Sets the environment that makes libcomedi reach the emulated card at `device`.
pub fn with_card_env(c: &mut Command, device: &str) {
    c.env("LD_PRELOAD", preload_library())
        .env("MICROGRIP_CARD_DEVICE", device);
}

/// A running microgrip-card for a device of its own; SIGKILLed on drop, its config removed.
pub struct Card {
    pub child: Child,
    pub device: String,
    config: PathBuf,
}

impl Card {
    /// A new emulated device path (tests run in parallel).
    pub fn device(tag: &str) -> String {
        format!("/dev/comedi-{}", unique_name(tag))
    }

    pub fn start(device: &str) -> Card {
        Card::start_with(device, &[])
    }

    /// A card on `config/card.ron` with `edits` (from, to) applied.
    pub fn start_with(device: &str, edits: &[(&str, &str)]) -> Card {
        preload_library();
        let mut text =
            std::fs::read_to_string(concat!(env!("MICROGRIP_ROOT"), "/config/card.ron")).unwrap();
        for (from, to) in edits {
            assert!(text.contains(from), "fixture: {from:?} not in card.ron");
            text = text.replacen(from, to, 1);
        }
        let config =
            std::env::temp_dir().join(format!("card-{}.ron", device.trim_start_matches("/dev/")));
        std::fs::write(&config, text).unwrap();
        let child = Command::new(bin("microgrip-card"))
            .args([
                "--config",
                config.to_str().unwrap(),
                "--device",
                device,
                // Its own CPU and a priority below the daemon's: a card's converters do not
                // wait for the host's other work.
                "--cpu",
                "0",
                "--priority",
                "70",
            ])
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(Card::log_path(device)).unwrap())
            .spawn()
            .expect("spawn microgrip-card");
        let start = Instant::now();
        let shm = microgrip_plant_sim::card::shm::shm_path(device);
        // Ready once its registers carry a fresh conversion.
        loop {
            if let Ok(m) = microgrip_plant_sim::card::shm::CardMapping::open(device) {
                let s = m.shm();
                let t = s.read_ai(0).map_or(0, |(_, t)| t);
                if s.magic.load(std::sync::atomic::Ordering::Acquire)
                    == microgrip_plant_sim::card::shm::MAGIC
                    && s.pid.load(std::sync::atomic::Ordering::Relaxed) == child.id()
                    && microgrip_plant_sim::card::shm::now_ns().saturating_sub(t) < 10_000_000
                {
                    break;
                }
            }
            assert!(
                start.elapsed() < Duration::from_secs(10),
                "microgrip-card did not come up ({shm})"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        Card {
            child,
            device: device.to_string(),
            config,
        }
    }

    /// Where the card's stderr goes.
    pub fn log_path(device: &str) -> PathBuf {
        std::env::temp_dir().join(format!("card-{}.log", device.trim_start_matches("/dev/")))
    }

    /// What the card has said so far.
    pub fn log(&self) -> String {
        std::fs::read_to_string(Card::log_path(&self.device)).unwrap_or_default()
    }

    pub fn signal(&self, sig: i32) {
        // SAFETY: kill takes plain integers; the pid is our own child.
        unsafe { libc::kill(self.child.id() as i32, sig) };
    }

    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Card {
    fn drop(&mut self) {
        self.kill();
        // The card's config, written for this run only.
        let _ = std::fs::remove_file(&self.config);
    }
}

/// Removes a device's registers, liveness and log files (at the end of a test).
pub fn remove_card_file(device: &str) {
    let _ = std::fs::remove_file(Card::log_path(device));
    let _ = std::fs::remove_file(microgrip_plant_sim::card::shm::shm_path(device));
    let _ = std::fs::remove_file(microgrip_plant_sim::card::shm::alive_path(device));
}

/// `config/hil.ron` for `device`, with `edits` (from, to) applied, written to a temp file.
pub fn hil_config(device: &str, edits: &[(&str, &str)]) -> PathBuf {
    let mut text = std::fs::read_to_string(concat!(env!("MICROGRIP_ROOT"), "/config/hil.ron"))
        .unwrap()
        .replace("\"/dev/comedi0\"", &format!("{device:?}"));
    for (from, to) in edits {
        assert!(text.contains(from), "fixture: {from:?} not in hil.ron");
        text = text.replacen(from, to, 1);
    }
    let path = std::env::temp_dir().join(format!("{}.ron", device.trim_start_matches("/dev/")));
    std::fs::write(&path, text).unwrap();
    path
}

/// t5 (ms) of the measured opening after `from_tick`, from telemetry: the last exit from the
/// +-5 % band around the final value (mean of the last 10 ms).
pub fn t5_ms(samples: &[TelemetrySample], from_tick: u64, initial: f64, rate_hz: f64) -> f64 {
    settling_ms(samples, from_tick, initial, rate_hz, 0.05)
}

/// The same for a band of `band` x the step.
pub fn settling_ms(
    samples: &[TelemetrySample],
    from_tick: u64,
    initial: f64,
    rate_hz: f64,
    band: f64,
) -> f64 {
    let after: Vec<&TelemetrySample> = samples.iter().filter(|s| s.tick >= from_tick).collect();
    let tail = (0.010 * rate_hz) as usize;
    let final_v = after[after.len() - tail..]
        .iter()
        .map(|s| s.opening_um)
        .sum::<f64>()
        / tail as f64;
    let band = band * (final_v - initial).abs();
    let last_out = after
        .iter()
        .rposition(|s| (s.opening_um - final_v).abs() > band)
        .expect("the step moved");
    (after[last_out + 1].tick - from_tick) as f64 / rate_hz * 1e3
}

/// A 5 um opening step (100 -> 95 um) in `mode` on a running daemon, the feedback loop's own
/// (the design report's closed loop: not shaped, whatever the mode's default): the t5 from
/// telemetry, after checking the command took effect exactly at the tick its reply names.
pub fn opening_step_t5_ms(g: &mut Gripper, mode: microgrip_client::Mode) -> f64 {
    opening_step_t5_ms_shaped(g, mode, microgrip_client::Shaping::Off)
}

/// The same step with `shaping`.
pub fn opening_step_t5_ms_shaped(
    g: &mut Gripper,
    mode: microgrip_client::Mode,
    shaping: microgrip_client::Shaping,
) -> f64 {
    opening_step(g, mode, shaping).t5_ms
}

/// What an opening step did: its t5 (ms), and the longest run of periods the loop missed
/// inside it (from the ticks' wake-up times; 0 when every period ran).
pub struct OpeningStep {
    pub t5_ms: f64,
    /// The settling times for bands of 6 and 4 % (ms): where t5 sits on a band's edge (a
    /// peak at 5 %), the range it could have been.
    pub t6_ms: f64,
    pub t4_ms: f64,
    pub longest_stall_periods: u64,
}

/// The step of [`opening_step_t5_ms_shaped`], with the loop's stalls during it.
pub fn opening_step(
    g: &mut Gripper,
    mode: microgrip_client::Mode,
    shaping: microgrip_client::Shaping,
) -> OpeningStep {
    g.set_mode(mode).unwrap();
    g.set_opening_um(100.0).unwrap();
    g.wait_settled(0.02, Duration::from_secs(5)).unwrap();
    let sub = g.telemetry().unwrap();
    std::thread::sleep(Duration::from_millis(20));
    let ack = g.move_opening_shaped_um(95.0, 0.0, shaping).unwrap();
    let end = ack.effective_tick + 2000; // 100 ms
    let samples = collect(&sub, Duration::from_secs(5), |s| {
        s.last().is_some_and(|l| l.tick >= end)
    });
    assert!(samples.last().unwrap().tick >= end, "telemetry stopped");
    let at = samples
        .iter()
        .find(|s| s.tick == ack.effective_tick)
        .expect("effective tick in telemetry");
    let before = samples
        .iter()
        .find(|s| s.tick == ack.effective_tick - 1)
        .expect("tick before");
    assert_eq!(before.left.setpoint_um, 0.0);
    assert_eq!(at.left.setpoint_um, 2.5);
    let period_ns = 1e9 / 20_000.0;
    let in_step: Vec<&TelemetrySample> = samples
        .iter()
        .filter(|s| s.tick >= ack.effective_tick && s.tick <= end)
        .collect();
    let longest_stall_periods = in_step
        .windows(2)
        .map(|w| {
            let periods = (w[1].time_ns.saturating_sub(w[0].time_ns) as f64 / period_ns).round();
            periods.max(1.0) as u64 - 1
        })
        .max()
        .unwrap_or(0);
    let band = |b: f64| settling_ms(&samples, ack.effective_tick, 100.0, 20_000.0, b);
    OpeningStep {
        t5_ms: band(0.05),
        t6_ms: band(0.06),
        t4_ms: band(0.04),
        longest_stall_periods,
    }
}

/// The embedded `config/sim.ron` with `edits` (from, to) applied, written to a temp file.
pub fn sim_config(tag: &str, edits: &[(&str, &str)]) -> PathBuf {
    let mut text = microgrip_config::EMBEDDED_SIM_RON.to_string();
    for (from, to) in edits {
        assert!(text.contains(from), "fixture: {from:?} not in sim.ron");
        text = text.replacen(from, to, 1);
    }
    let path = std::env::temp_dir().join(format!("{}.ron", unique_name(tag)));
    std::fs::write(&path, text).unwrap();
    path
}

/// Where the plant section of `config/sim.ron` and `config/card.ron` ends: per-arm truths go
/// after it.
pub const PLANT_END: &str = "object: None,";

/// The config edit that gives each arm of the simulated plant (the sim's or the emulated
/// card's) its own truth, `left` and `right` being `ArmTruthConfig` fields
/// (`gain_scale: 1.2, mode_frequency_scales: (..), ..`).
pub fn arm_truths_edit(left: &str, right: &str) -> (&'static str, String) {
    (
        PLANT_END,
        format!("{PLANT_END}\n        left: Some(({left})),\n        right: Some(({right})),"),
    )
}

/// Issue #17's two off-nominal grippers with unequal arms (left, right truths), commissioned
/// on the simulation (tests/commission.rs) and on the emulated card (tests/commission_card.rs).
pub const OFF_NOMINAL_GRIPPERS: [(&str, &str); 2] = [
    (
        "gain_scale: 0.85, mode_frequency_scales: (1.15, 0.9), mode_damping_scales: (1.5, 0.8), sensor_scale: 1.0",
        "gain_scale: 1.2, mode_frequency_scales: (0.85, 1.2), mode_damping_scales: (0.7, 1.3), sensor_scale: 1.05",
    ),
    (
        "gain_scale: 1.3, mode_frequency_scales: (1.3, 1.3), mode_damping_scales: (0.6, 0.6), sensor_scale: 0.95",
        "gain_scale: 1.1, mode_frequency_scales: (1.2, 1.25), mode_damping_scales: (0.8, 1.8), sensor_scale: 1.0",
    ),
];
