//! microgripd as a real process: starts on the embedded config, reports its real-time
//! status, and on SIGTERM ramps to 0 V and exits 0. Bad configs fail with the field named.

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A daemon under a gripper name of its own (tests run in parallel).
fn daemon() -> Command {
    static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let mut c = Command::new(env!("CARGO_BIN_EXE_microgripd"));
    c.args(["--name", &format!("proc-{}-{n}", std::process::id())]);
    c.stdout(Stdio::null()).stderr(Stdio::piped());
    c
}

#[test]
fn sigterm_ramps_down_and_exits_zero() {
    let mut child = daemon()
        .args(["--allow-non-rt", "--status-interval-s", "0.2"])
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    assert!(
        child.try_wait().unwrap().is_none(),
        "daemon exited on its own"
    );
    let sent = Instant::now();
    // SAFETY: kill takes plain integers; the pid is our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            sent.elapsed() < Duration::from_secs(10),
            "no exit 10 s after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert_eq!(status.code(), Some(0), "{err}");
    // The 200 ms stop ramp is part of the shutdown.
    assert!(
        sent.elapsed() >= Duration::from_millis(200),
        "exited before the stop ramp could run"
    );
    for part in ["mlockall", "affinity", "sched-fifo", "heap-prefault"] {
        assert!(
            err.contains(&format!("real-time {part}:")),
            "{part} not reported:\n{err}"
        );
    }
    assert!(err.contains("stopped after"), "{err}");
    assert!(err.contains("fault none"), "{err}");
}

#[test]
fn bounded_run_counts_ticks() {
    let out = daemon()
        .args(["--allow-non-rt", "--run-ticks", "4000"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    // The run ends after the 4000 ticks plus the stop ramp (200 ms = 4000 ticks at most).
    let ticks: u64 = err
        .split("stopped after ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .expect("tick count");
    assert!((4000..=8001).contains(&ticks), "{ticks}\n{err}");
}

#[test]
fn malformed_config_fails_with_the_field() {
    let dir = std::env::temp_dir().join(format!("microgripd-cfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.ron");
    let text = microgrip_config::EMBEDDED_SIM_RON.replacen(
        "slew_v_per_s: 50000.0",
        "slew_v_per_s: -3.0",
        1,
    );
    std::fs::write(&path, text).unwrap();
    let out = daemon()
        .args(["--config", path.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{err}");
    assert!(
        err.contains("gripper.left.slew_v_per_s") && err.contains("bad.ron"),
        "{err}"
    );
    let out = daemon().arg("--frobnicate").output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = Command::new(env!("CARGO_BIN_EXE_microgripd"))
        .args(["--name", "no spaces allowed"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{err}");
    assert!(err.contains("ipc.name"), "{err}");
    let _ = std::fs::remove_dir_all(dir);
}

fn config_with(dir_tag: &str, from: &str, to: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("microgripd-{dir_tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("cfg.ron");
    assert!(microgrip_config::EMBEDDED_SIM_RON.contains(from));
    std::fs::write(
        &path,
        microgrip_config::EMBEDDED_SIM_RON.replacen(from, to, 1),
    )
    .unwrap();
    path
}

/// The daemon without the capabilities real-time set-up needs (CAP_SYS_NICE for
/// SCHED_FIFO, CAP_IPC_LOCK for mlockall beyond RLIMIT_MEMLOCK): as root, `setpriv`
/// drops them from the bounding set so the exec'd daemon cannot have them; as any
/// other user the daemon lacks them already.
fn daemon_without_rt_capabilities() -> Command {
    // SAFETY: geteuid has no preconditions.
    let root = unsafe { libc::geteuid() } == 0;
    let plain = daemon();
    if !root {
        return plain;
    }
    let mut c = Command::new("setpriv");
    c.args([
        "--bounding-set",
        "-sys_nice,-ipc_lock",
        "--inh-caps",
        "-sys_nice,-ipc_lock",
        "--",
    ]);
    c.arg(plain.get_program());
    c.args(plain.get_args());
    c.stdout(Stdio::null()).stderr(Stdio::piped());
    c
}

#[test]
fn a_failed_real_time_part_is_said_loudly_and_required_real_time_refuses() {
    let out = daemon_without_rt_capabilities()
        .args(["--run-ticks", "2000"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "require_realtime is false in sim.ron: it runs\n{err}"
    );
    assert!(
        err.contains("real-time sched-fifo: FAILED") && err.contains("NOT REAL-TIME"),
        "{err}"
    );
    let path = config_with(
        "rtreq",
        "require_realtime: false,",
        "require_realtime: true,",
    );
    let out = daemon_without_rt_capabilities()
        .args(["--config", path.to_str().unwrap(), "--run-ticks", "2000"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("Refusing to run"), "{err}");
    // --allow-non-rt overrides the requirement.
    let out = daemon_without_rt_capabilities()
        .args([
            "--config",
            path.to_str().unwrap(),
            "--run-ticks",
            "2000",
            "--allow-non-rt",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_cpu_outside_the_affinity_mask_is_a_config_error() {
    let path = config_with("cpu99", "cpu: 1,", "cpu: 99,");
    let out = daemon()
        .args(["--config", path.to_str().unwrap(), "--run-ticks", "2000"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{err}");
    assert!(err.contains("loop.cpu") && err.contains("99"), "{err}");
}
