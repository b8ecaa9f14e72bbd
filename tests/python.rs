//! The Python client (python/) in the main test run: its own tests (layout against
//! docs/wire.md, a 5 um step, rejections, telemetry into numpy, the version refusal) against
//! this build's daemon, and the same ticks seen by a Python recorder and a Rust one, byte for
//! byte. `.ci/setup` installs the pinned iceoryx2 wheel and numpy.

mod common;

use common::{Daemon, collect};
use microgrip_client::TelemetrySample;
use std::process::Command;
use std::time::Duration;

const PYTHON_DIR: &str = concat!(env!("MICROGRIP_ROOT"), "/python");

fn python() -> Command {
    let mut c = Command::new("python3");
    c.env("PYTHONPATH", PYTHON_DIR);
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
        .expect("python3 (.ci/setup installs iceoryx2==0.10.0 and numpy)");
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("{err}");
    assert!(out.status.success(), "the Python tests failed:\n{err}");
    assert!(
        !err.contains("skipped"),
        "a Python test was skipped:\n{err}"
    );
    assert!(err.contains("Ran 12 tests"), "{err}");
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
