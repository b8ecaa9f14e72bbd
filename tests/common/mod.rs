//! Helpers for tests that run microgripd and gripctl as real processes.
#![allow(dead_code)]

use microgrip_client::{Gripper, TelemetrySample, TelemetrySubscriber};
use std::path::PathBuf;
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

impl Daemon {
    pub fn start(tag: &str) -> Daemon {
        Daemon::start_named(&unique_name(tag))
    }

    pub fn start_named(name: &str) -> Daemon {
        let child = Command::new(bin("microgripd"))
            .args([
                "--name",
                name,
                "--allow-non-rt",
                "--status-interval-s",
                "60",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn microgripd");
        let d = Daemon {
            child,
            name: name.to_string(),
        };
        d.wait_ready();
        d
    }

    fn wait_ready(&self) {
        let start = Instant::now();
        loop {
            if Gripper::connect(&self.name).is_ok() {
                return;
            }
            assert!(
                start.elapsed() < Duration::from_secs(10),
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
        let start = Instant::now();
        let status = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break s;
            }
            assert!(
                start.elapsed() < timeout,
                "microgripd did not exit within {timeout:?}"
            );
            std::thread::sleep(Duration::from_millis(10));
        };
        let mut err = String::new();
        if let Some(mut e) = self.child.stderr.take() {
            use std::io::Read;
            let _ = e.read_to_string(&mut err);
        }
        (status, err)
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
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
