//! The Python module (python/: the Rust client through PyO3, issue #19) in the main test run.
//! The module is built and installed as a user would, `pip install ./python` (maturin as pip's
//! build backend, into a directory every user may read); then its own tests (python/tests:
//! a 5 um step, rejections, telemetry into numpy, the records through the wire layout, the
//! type stubs) run against this build's daemon, a Python recorder and a Rust one see the same
//! ticks byte for byte, and a member of a deployed gripper's group, not the daemon's user,
//! commands and records from Python while a non-member is refused. `.ci/setup` installs
//! maturin and numpy.

mod common;

use common::domain::{TmpfsDomain, sim_config_in};
use common::python::module_dir;
use common::users::{LocalUsers, as_user, public_bins, root_or_skip};
use common::{Daemon, collect};
use microgrip_client::TelemetrySample;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::python::PYTHON_DIR;

/// python3 with the installed module on its path (and not python/microgrip, the sources,
/// which lack the built extension).
fn python() -> Command {
    let mut c = Command::new("python3");
    c.env("PYTHONPATH", module_dir());
    c
}

#[test]
fn the_python_tests_pass_against_this_daemon() {
    let bin_dir = common::bin("microgripd").parent().unwrap().to_path_buf();
    let out = python()
        .args(["-m", "unittest", "discover", "-v", "-s"])
        .arg(format!("{PYTHON_DIR}/tests"))
        .env("MICROGRIP_BIN_DIR", &bin_dir)
        .output()
        .expect("python3");
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("{err}");
    assert!(out.status.success(), "the Python tests failed:\n{err}");
    assert!(
        !err.contains("skipped"),
        "a Python test was skipped:\n{err}"
    );
    assert!(err.contains("Ran 14 tests"), "{err}");
    // The installed module is the built extension, not the sources.
    assert!(
        std::fs::read_dir(module_dir().join("microgrip"))
            .unwrap()
            .any(|e| e
                .unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with("_native.")),
        "no extension module installed"
    );
}

/// What the member's and the outsider's Python runs: connect (waiting for the daemon up to
/// 20 s), then command a move and record it into numpy, and print what it saw as JSON.
const MEMBER_SCRIPT: &str = r#"
import json, sys, time
import numpy as np
import microgrip
name = sys.argv[1]
start = time.monotonic()
while True:
    try:
        g = microgrip.connect(name)
        break
    except (microgrip.DaemonNotRunning, microgrip.DaemonGone):
        if time.monotonic() - start > 20:
            raise
        time.sleep(0.1)
    except microgrip.NotPermitted as e:
        print(json.dumps({"refused": type(e).__name__, "message": str(e)}))
        sys.exit(0)
g.set_mode("hac-lac")
t = g.telemetry()
ack = g.set_opening_um(96.0)
s = g.wait_settled(0.05, 3.0)
parts = []
end = time.monotonic() + 1.0
while time.monotonic() < end:
    parts.append(t.read_numpy())
    time.sleep(0.005)
a = np.concatenate(parts)
print(json.dumps({
    "effective_tick": ack.effective_tick,
    "opening_um": s.sample.opening_um,
    "samples": int(len(a)),
    "lost_batches": t.lost_batches,
    "contiguous": bool((np.diff(a["tick"].astype(np.int64)) == 1).all()),
    "first_tick": int(a["tick"][0]),
    "commanded": bool((a["opening_setpoint_um"] == 96.0).any()),
    "daemon_pid": s.daemon_pid,
}))
"#;

/// Issue #19: another user's Python in a deployed domain. The daemon runs as its service user
/// in a domain as deployed (a tmpfs of its own, 2770, the group's); a member of the group,
/// with Debian's /usr/bin/python3 (not root's interpreter), commands a move, sees it settle
/// and records every tick of it into numpy; a user outside the group gets `NotPermitted`.
#[test]
fn a_group_member_commands_and_records_from_python_in_the_deployed_domain() {
    if !root_or_skip("a_group_member_commands_and_records_from_python_in_the_deployed_domain") {
        return;
    }
    let module = module_dir();
    let mut users = LocalUsers::new("pyd");
    let service = users.service_user();
    let member = users.user("m", true);
    let outsider = users.user("x", false);
    let bins = public_bins(&["microgripd"]);
    let domain = TmpfsDomain::mount("pyd", &service, &users.group, 32);
    let name = format!("pyd-{}", std::process::id());
    let config = sim_config_in(&name, &domain.dir, 16);
    let mut daemon = as_user(&service, &bins.join("microgripd"))
        .arg("--config")
        .arg(&config)
        .args(["--status-interval-s", "60"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let run_as = |user: &str| {
        let out = as_user(user, Path::new("/usr/bin/python3"))
            .current_dir("/")
            .env("PYTHONPATH", module)
            .env("MICROGRIP_DOMAIN", &domain.dir)
            .arg("-c")
            .arg(MEMBER_SCRIPT)
            .arg(&name)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{user}'s Python failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice::<serde_json::Value>(&out.stdout).expect("one JSON line")
    };
    let started = Instant::now();
    let seen = run_as(&member);
    let refused = run_as(&outsider);
    // SAFETY: kill takes plain integers; the pid is our child (setpriv execs the daemon).
    unsafe { libc::kill(daemon.id() as i32, libc::SIGTERM) };
    let status = daemon.wait().unwrap();
    let mut err = String::new();
    use std::io::Read;
    daemon
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert!(status.success(), "the daemon: {err}");
    eprintln!(
        "member: {seen}\noutsider: {refused}\n({:?})",
        started.elapsed()
    );
    assert!(
        seen.get("refused").is_none(),
        "the member was refused: {seen}"
    );
    assert_eq!(seen["daemon_pid"].as_u64(), Some(daemon.id() as u64));
    assert!(
        (seen["opening_um"].as_f64().unwrap() - 96.0).abs() <= 0.05,
        "{seen}"
    );
    assert!(seen["samples"].as_u64().unwrap() > 10_000, "{seen}");
    assert_eq!(seen["lost_batches"].as_u64(), Some(0), "{seen}");
    assert_eq!(seen["contiguous"], true, "every tick, in order: {seen}");
    assert_eq!(
        seen["commanded"], true,
        "the move is in the recording: {seen}"
    );
    assert!(seen["first_tick"].as_u64().unwrap() < seen["effective_tick"].as_u64().unwrap());
    assert_eq!(refused["refused"], "NotPermitted", "{refused}");
}

/// The rows of a .npy file of TelemetrySample records.
fn npy_samples(path: &std::path::Path) -> Vec<TelemetrySample> {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..6], b"\x93NUMPY");
    let header_len = match b[6] {
        1 => u16::from_le_bytes([b[8], b[9]]) as usize + 10,
        _ => u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize + 12,
    };
    let header = String::from_utf8_lossy(&b[..header_len]);
    assert!(header.contains("'fortran_order': False"), "{header}");
    b[header_len..]
        .chunks_exact(176)
        .map(|c| TelemetrySample::from_bytes(c).unwrap())
        .collect()
}

#[test]
fn a_python_recorder_and_a_rust_one_see_identical_samples() {
    // The module first: its build takes seconds, which the subscription below must not wait.
    module_dir();
    let d = Daemon::start("pyrec");
    let g = d.client();
    let sub = g.telemetry().unwrap();
    let out = std::env::temp_dir().join(format!("{}.npy", d.name));
    let mut py = python()
        .arg(format!("{PYTHON_DIR}/examples/record.py"))
        .args([&d.name, "1.5"])
        .arg(&out)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The Rust recording covers the Python one whatever the machine's load: it runs until the
    // Python recorder has exited (its start can take seconds on a loaded machine), then a
    // batch more.
    let mut status = None;
    let rust = collect(&sub, Duration::from_secs(120), |_| {
        if status.is_none() {
            status = py.try_wait().unwrap();
            return false;
        }
        true
    });
    let status = status.unwrap_or_else(|| py.wait().unwrap());
    let mut summary = String::new();
    use std::io::Read;
    py.stdout
        .take()
        .unwrap()
        .read_to_string(&mut summary)
        .unwrap();
    assert!(
        status.success(),
        "the Python recorder lost batches: {summary}"
    );
    let pysamples = npy_samples(&out);
    assert!(
        pysamples.len() > 10_000,
        "{} Python samples",
        pysamples.len()
    );
    let by_tick: std::collections::HashMap<u64, &TelemetrySample> =
        rust.iter().map(|s| (s.tick, s)).collect();
    let mut same = 0;
    for p in &pysamples {
        let r = by_tick
            .get(&p.tick)
            .unwrap_or_else(|| panic!("tick {} missing in the Rust recording", p.tick));
        assert_eq!(p.as_bytes(), r.as_bytes(), "tick {}", p.tick);
        same += 1;
    }
    eprintln!("{same} ticks identical in both recordings ({summary})");
    let _ = std::fs::remove_file(out);
}
