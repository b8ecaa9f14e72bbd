//! MCAP recordings (issue #20) read back by an independent reader: the Python `mcap` library
//! and `mcap-ros2-support`'s ros2msg/CDR decoder (tests/recording/mcap_dump.py; `.ci/setup`
//! installs them). What the Rust client received must come back sample for sample and field
//! for field, the gaps must be marked, and `gripctl record` must write MCAP by default.

mod common;

use common::{Daemon, gripctl};
use microgrip_client::mcap::{McapRecorder, RecordingInfo};
use microgrip_client::wire::{arm_flags, mode_name};
use microgrip_client::{ArmSample, Mode, TelemetrySample};
use serde_json::Value;
use std::path::Path;
use std::time::{Duration, Instant};

/// The Python reader's view of `path`.
fn read_back(path: &Path) -> Value {
    let out = std::process::Command::new("python3")
        .arg(concat!(
            env!("MICROGRIP_ROOT"),
            "/tests/recording/mcap_dump.py"
        ))
        .arg(path)
        .output()
        .expect("python3 (.ci/setup installs mcap and mcap-ros2-support)");
    assert!(
        out.status.success(),
        "the Python reader failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("the reader's JSON")
}

fn arm_matches(m: &Value, a: &ArmSample) -> Result<(), String> {
    let f = |k: &str| m[k].as_f64().ok_or(format!("{k} missing"));
    let b = |k: &str| m[k].as_bool().ok_or(format!("{k} missing"));
    let want = [
        ("setpoint_um", a.setpoint_um),
        ("reference_um", a.reference_um),
        ("measured_um", a.measured_um),
        ("command_v", a.command_v),
        ("feedforward_v", a.feedforward_v),
        ("adc_v", a.adc_v),
        ("dac_v", a.dac_v),
    ];
    for (k, v) in want {
        // Exact: JSON carries the shortest decimal that round-trips an f64.
        if f(k)? != v {
            return Err(format!("{k}: {} against {v}", f(k)?));
        }
    }
    let flags = [
        ("limited_high", arm_flags::LIMITED_HIGH),
        ("limited_low", arm_flags::LIMITED_LOW),
        ("sample_held", arm_flags::SAMPLE_HELD),
        ("shaped", arm_flags::SHAPED),
        ("at_envelope", arm_flags::AT_ENVELOPE),
    ];
    for (k, bit) in flags {
        if b(k)? != (a.flags & bit != 0) {
            return Err(format!("{k}: {} against {}", m[k], a.flags & bit != 0));
        }
    }
    if m["flags"].as_u64() != Some(a.flags as u64) {
        return Err(format!("flags: {} against {}", m["flags"], a.flags));
    }
    Ok(())
}

fn gripper_matches(m: &Value, s: &TelemetrySample, lost_before: u64) -> Result<(), String> {
    let checks = [
        ("tick", m["tick"].as_u64() == Some(s.tick)),
        ("time_ns", m["time_ns"].as_u64() == Some(s.time_ns)),
        (
            "lost_before",
            m["lost_before"].as_u64() == Some(lost_before),
        ),
        (
            "mode",
            m["mode"].as_str() == Some(mode_name(s.mode).as_str()),
        ),
        ("shaping", m["shaping"].as_bool() == Some(s.shaping != 0)),
        (
            "fault",
            m["fault"].as_str()
                == Some(s.fault().map_or(String::new(), |f| f.to_string()).as_str()),
        ),
        (
            "fault_arm",
            m["fault_arm"].as_u64() == Some(s.fault_arm as u64),
        ),
        (
            "fault_code",
            m["fault_code"].as_u64() == Some(s.fault_code as u64),
        ),
        (
            "fault_detail",
            m["fault_detail"].as_i64() == Some(s.fault_detail as i64),
        ),
        ("opening_um", m["opening_um"].as_f64() == Some(s.opening_um)),
        (
            "opening_setpoint_um",
            m["opening_setpoint_um"].as_f64() == Some(s.opening_setpoint_um),
        ),
    ];
    match checks.iter().find(|(_, ok)| !ok) {
        Some((k, _)) => Err(format!("{k}: {} in the file", m[*k])),
        None => Ok(()),
    }
}

/// A recording of a move, written by the client's recorder while the test keeps every sample
/// it received, with 100 ticks withheld in the middle as a lost stretch: the Python reader
/// must find every kept sample with every field of both arms equal, the one channel, its ros2msg schema
/// and zstd chunks, and the withheld ticks as a gap in the messages and in the metadata.
#[test]
fn an_mcap_recording_holds_every_sample_and_field_and_its_gaps() {
    let d = Daemon::start("mcaprec");
    let mut g = d.client();
    let sub = g.telemetry().unwrap();
    assert!(sub.wait_connected(Duration::from_secs(5)).unwrap());
    let path = std::env::temp_dir().join(format!("{}.mcap", d.name));
    let file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
    let mut rec = McapRecorder::new(
        file,
        &RecordingInfo {
            gripper: d.name.clone(),
            rate_hz: 20_000,
            recorder: "tests/recording.rs".into(),
        },
    )
    .unwrap();
    let mut kept: Vec<TelemetrySample> = Vec::new();
    let (mut seen, mut moved) = (0usize, false);
    let start = Instant::now();
    while kept.len() < 8000 && start.elapsed() < Duration::from_secs(20) {
        let Some(b) = sub.receive().unwrap() else {
            std::thread::sleep(Duration::from_millis(1));
            continue;
        };
        assert_eq!(sub.lost_batches(), 0, "a batch was really lost");
        for s in b.samples() {
            seen += 1;
            // The withheld stretch: ticks 3000 to 3099 of the recording.
            if (3000..3100).contains(&seen) {
                continue;
            }
            rec.write(s).unwrap();
            kept.push(*s);
        }
        if !moved && kept.len() > 1000 {
            g.set_mode(Mode::HacLac).unwrap();
            g.set_opening_um(96.0).unwrap();
            moved = true;
        }
    }
    assert!(kept.len() >= 8000, "{} samples in 20 s", kept.len());
    let file = rec.finish().unwrap();
    drop(file);
    let v = read_back(&path);
    let messages = v["messages"].as_array().unwrap();
    assert_eq!(messages.len(), kept.len());
    assert_eq!(v["counts"]["/gripper"].as_u64(), Some(kept.len() as u64));
    assert_eq!(
        v["schemas"]["microgrip_msgs/msg/GripperSample"].as_str(),
        Some("ros2msg")
    );
    assert!(v["chunks"].as_u64().unwrap() >= 1);
    assert_eq!(v["compression"], serde_json::json!(["zstd"]));
    // The move shows: the setpoint changed within the recording.
    assert!(
        kept.first().unwrap().left.setpoint_um != kept.last().unwrap().left.setpoint_um,
        "the recording holds a move"
    );
    let mut gap_seen = false;
    for (k, (s, m)) in kept.iter().zip(messages).enumerate() {
        assert_eq!(m["topic"].as_str(), Some("/gripper"));
        assert_eq!(m["encoding"].as_str(), Some("cdr"));
        assert_eq!(m["log_time"].as_u64(), Some(s.time_ns));
        let lost_before = if k > 0 {
            s.tick - kept[k - 1].tick - 1
        } else {
            0
        };
        gap_seen |= lost_before == 100;
        gripper_matches(&m["msg"], s, lost_before)
            .unwrap_or_else(|e| panic!("tick {} gripper: {e}", s.tick));
        for (name, arm) in [("left", &s.left), ("right", &s.right)] {
            arm_matches(&m["msg"][name], arm)
                .unwrap_or_else(|e| panic!("tick {} {name} arm: {e}", s.tick));
        }
    }
    assert!(gap_seen, "the withheld stretch is a gap of 100 ticks");
    let recording = &v["metadata"]["recording"];
    assert_eq!(
        recording["samples"].as_str(),
        Some(kept.len().to_string().as_str())
    );
    assert_eq!(recording["lost_ticks"].as_str(), Some("100"));
    assert_eq!(recording["lost_ranges"].as_str(), Some("1"));
    assert_eq!(recording["complete"].as_str(), Some("true"));
    let first_lost = kept
        .iter()
        .find(|s| s.tick > kept[0].tick + 2999)
        .unwrap()
        .tick
        - 100;
    assert!(
        recording["lost_ranges_listed"]
            .as_str()
            .unwrap()
            .starts_with(&format!("{first_lost}+100 ")),
        "{recording}"
    );
    assert_eq!(
        v["metadata"]["microgrip"]["gripper"].as_str(),
        Some(d.name.as_str())
    );
    let _ = std::fs::remove_file(path);
}

/// `gripctl record` writes MCAP unless told otherwise: every tick in order on its channel,
/// as many samples as it says it recorded, and a complete recording.
#[test]
fn gripctl_records_mcap_by_default() {
    let d = Daemon::start("mcapctl");
    let path = std::env::temp_dir().join(format!("{}.mcap", d.name));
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
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{said}");
    assert!(said.contains("(MCAP)"), "{said}");
    let samples = common::recorded_samples(&said);
    assert!(samples > 5000, "{samples} samples in 0.5 s");
    let v = read_back(&path);
    assert_eq!(v["counts"]["/gripper"].as_u64(), Some(samples));
    let ticks: Vec<u64> = v["messages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["msg"]["tick"].as_u64().unwrap())
        .collect();
    assert_eq!(ticks.len() as u64, samples);
    assert!(
        ticks.windows(2).all(|w| w[1] == w[0] + 1),
        "every tick in order"
    );
    assert_eq!(
        v["metadata"]["recording"]["complete"].as_str(),
        Some("true")
    );
    assert_eq!(v["metadata"]["recording"]["lost_ticks"].as_str(), Some("0"));
    let _ = std::fs::remove_file(path);
}

/// A daemon that dies mid-recording leaves an MCAP file that a reader still opens, whose
/// `recording` metadata says it is incomplete and why, and gripctl exits 4 (the daemon is
/// gone).
#[test]
fn an_mcap_recording_cut_by_the_daemons_death_says_so() {
    let mut d = Daemon::start("mcapdeath");
    let path = std::env::temp_dir().join(format!("{}.mcap", d.name));
    let out = common::record_until_the_daemon_dies(&mut d, &path);
    let said = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "{said}");
    assert!(said.contains("is INCOMPLETE"), "{said}");
    let v = read_back(&path);
    let recording = &v["metadata"]["recording"];
    assert_eq!(recording["complete"].as_str(), Some("false"), "{recording}");
    assert!(
        recording["incomplete_because"].as_str().is_some_and(|w| w
            .starts_with("the recording ended early after ")
            && w.contains("gone")),
        "{recording}"
    );
    let kept = v["counts"]["/gripper"].as_u64().unwrap();
    assert!(kept > 2000, "the samples before the death are kept: {kept}");
    let _ = std::fs::remove_file(path);
}
