//! `microgrip-design commission` (issue #17) on simulated grippers whose arms are off the
//! paper's and unequal: it identifies each arm, designs its controllers, verifies them with
//! closed-loop steps and writes a config that validates in full (the controllers checked
//! against the simulated truth); the daemon then runs on it. And a gripper wired wrong is
//! refused with the reason, writing nothing.

mod common;

use common::{Daemon, daemon_command, sim_config, unique_name};
use microgrip_client::Mode;
use microgrip_config::Config;
use std::path::Path;
use std::process::{Command, Output};
use std::time::Duration;

/// sim.ron with each arm's truth, and a stroke of +-3.5 um (that an arm 20 % softer than the
/// paper's still holds inside +-100 V on its worst branch).
fn gripper(tag: &str, left: &str, right: &str) -> std::path::PathBuf {
    let (end, truths) = common::arm_truths_edit(left, right);
    sim_config(
        tag,
        &[
            (end, truths.as_str()),
            ("min_deflection_um: -5.0,", "min_deflection_um: -3.5,"),
            ("max_deflection_um: 5.0,", "max_deflection_um: 3.5,"),
            ("min_deflection_um: -5.0,", "min_deflection_um: -3.5,"),
            ("max_deflection_um: 5.0,", "max_deflection_um: 3.5,"),
        ],
    )
}

fn commission(config: &Path, out: &Path) -> (Output, String) {
    commission_with(config, out, &[])
}

fn commission_with(config: &Path, out: &Path, more: &[&str]) -> (Output, String) {
    let o = Command::new(common::bin("microgrip-design"))
        .args(["commission", "--quiet", "--config"])
        .arg(config)
        .arg("--out")
        .arg(out)
        .args(more)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    (o, text)
}

#[test]
fn two_off_nominal_grippers_with_unequal_arms_are_commissioned_and_run() {
    for (k, (left, right)) in common::OFF_NOMINAL_GRIPPERS.iter().enumerate() {
        let cfg = gripper(&format!("comm{k}"), left, right);
        // The paper's shared design does not hold these arms: the config as written is
        // refused, which is what commissioning is for.
        assert!(
            Config::from_file(cfg.to_str().unwrap()).is_err(),
            "gripper {k}: the shared design holds it (no test)"
        );
        let out = std::env::temp_dir().join(format!("{}.ron", unique_name("tuned")));
        // The second one with --json: stdout is one JSON object, the account on stderr.
        let json = k == 1;
        let (o, text) = commission_with(&cfg, &out, if json { &["--json"] } else { &[] });
        eprintln!("gripper {k}:\n{text}");
        assert!(o.status.success(), "gripper {k}: {text}");
        if json {
            let r: serde_json::Value = serde_json::from_slice(&o.stdout)
                .unwrap_or_else(|e| panic!("stdout is not JSON ({e}): {text}"));
            assert_eq!(r["verified"], true);
            assert_eq!(r["backend"], "sim");
            for arm in 0..2 {
                // Each integral mode fed back alone and shaped (sim.ron has a feedforward).
                let steps = r["arms"][arm]["steps"].as_array().unwrap();
                let kinds: Vec<(&str, bool)> = steps
                    .iter()
                    .map(|s| (s["mode"].as_str().unwrap(), s["shaped"].as_bool().unwrap()))
                    .collect();
                assert_eq!(
                    kinds,
                    [
                        ("hac-lac", false),
                        ("hac-lac", true),
                        ("rst", false),
                        ("rst", true)
                    ]
                );
                assert_eq!(r["arms"][arm]["margins"].as_array().unwrap().len(), 2);
            }
        }
        for phase in [
            "sanity",
            "hysteresis",
            "swept sine",
            "design",
            "verification",
        ] {
            assert!(text.contains(phase), "gripper {k}: no {phase}");
        }
        // Validated in full: each arm's own controllers against its simulated truth.
        let spec =
            Config::from_file(out.to_str().unwrap()).unwrap_or_else(|e| panic!("gripper {k}: {e}"));
        let [l, r] = &spec.controller.designs;
        assert_eq!(
            (l.section.as_str(), r.section.as_str()),
            ("controller.left", "controller.right")
        );
        assert!(l.alpha0_um_v != r.alpha0_um_v && l.ppf != r.ppf);
        // The identified static gains follow the truths (the sensor's scale included).
        let ratio = r.alpha0_um_v / l.alpha0_um_v;
        let truth = if k == 0 {
            1.2 * 1.05 / 0.85
        } else {
            1.1 / (1.3 * 0.95)
        };
        assert!(
            (ratio / truth - 1.0).abs() < 0.1,
            "gripper {k}: right/left alpha0 {ratio:.3}, truth {truth:.3}"
        );
        // The daemon on the commissioned config: 5 um steps in each integral mode settle.
        let name = unique_name("commissioned");
        let d = Daemon::spawn(&name, daemon_command(&name, Some(&out)));
        let mut g = d.client();
        for mode in [Mode::HacLac, Mode::Rst] {
            g.set_mode(mode).unwrap();
            for opening in [95.0, 100.0] {
                g.set_opening_um(opening).unwrap();
                let s = g
                    .wait_settled(0.02, Duration::from_secs(5))
                    .unwrap_or_else(|e| panic!("gripper {k} {mode} {opening}: {e}"));
                assert!((s.sample.opening_um - opening).abs() < 0.05);
            }
        }
        assert_eq!(g.state().unwrap().sample.fault(), None);
        let _ = std::fs::remove_file(&out);
        let _ = std::fs::remove_file(&cfg);
    }
}

#[test]
fn a_gripper_wired_wrong_is_refused_with_the_reason_and_nothing_is_written() {
    // The right arm's sensor reversed: the calibration says +0.5 V/um, the truth -0.5.
    let cfg = gripper(
        "commrev",
        "gain_scale: 1.0, mode_frequency_scales: (1.0, 1.0), mode_damping_scales: (1.0, 1.0), sensor_scale: 1.0",
        "gain_scale: 1.0, mode_frequency_scales: (1.0, 1.0), mode_damping_scales: (1.0, 1.0), sensor_scale: -1.0",
    );
    let out = std::env::temp_dir().join(format!("{}.ron", unique_name("never")));
    let (o, text) = commission(&cfg, &out);
    assert!(!o.status.success(), "{text}");
    assert!(text.contains("right arm's sign is reversed"), "{text}");
    assert!(!out.exists(), "a config was written");
    let _ = std::fs::remove_file(&cfg);
}

#[test]
fn a_first_mode_under_500_rad_s_is_found_named_and_refused() {
    // The left arm's first mode at 0.55 x 0.5 of the paper's 1597 rad/s: 439 rad/s, under the
    // coarse grid's 600 rad/s, where the swept sine's low scan finds it.
    let (end, truths) = common::arm_truths_edit(
        "gain_scale: 1.0, mode_frequency_scales: (0.5, 1.0), mode_damping_scales: (1.0, 1.0), sensor_scale: 1.0",
        "gain_scale: 1.0, mode_frequency_scales: (1.0, 1.0), mode_damping_scales: (1.0, 1.0), sensor_scale: 1.0",
    );
    let cfg = sim_config(
        "commlow",
        &[
            (end, truths.as_str()),
            ("frequency_scale: 1.0,", "frequency_scale: 0.55,"),
        ],
    );
    let out = std::env::temp_dir().join(format!("{}.ron", unique_name("never")));
    let (o, text) = commission(&cfg, &out);
    assert!(!o.status.success(), "{text}");
    assert!(
        text.contains("left arm: the method cannot handle this arm: its first mode is at")
            && text.contains("under 500 rad/s"),
        "{text}"
    );
    assert!(!out.exists(), "a config was written");
    let _ = std::fs::remove_file(&cfg);
}

/// Issue #17: a third mode near the first is a plant the method cannot handle. The right
/// arm's simulated truth has one at 2000 rad/s (x1.25 of the first, 1597 rad/s) beside eq
/// (4)'s two; the swept sine must find it, and commissioning must refuse naming every mode
/// found, and write nothing.
#[test]
fn a_third_mode_near_the_first_is_found_named_and_refused() {
    let cfg = gripper(
        "comm3",
        "gain_scale: 1.0, mode_frequency_scales: (1.0, 1.0), mode_damping_scales: (1.0, 1.0), sensor_scale: 1.0",
        "gain_scale: 1.0, mode_frequency_scales: (1.0, 1.0), mode_damping_scales: (1.0, 1.0), sensor_scale: 1.0, extra_mode: Some((gain: 0.2, wn_rad_s: 2000.0, zeta: 0.02))",
    );
    let out = std::env::temp_dir().join(format!("{}.ron", unique_name("never")));
    let (o, text) = commission(&cfg, &out);
    eprintln!("{text}");
    assert!(!o.status.success(), "{text}");
    assert!(
        text.contains("right arm: the method cannot handle this arm: its swept sine found 3 lightly damped modes")
            && text.contains("within a factor 1.5 of the first"),
        "{text}"
    );
    // The left arm, the paper's, was commissioned before the right one was refused.
    assert!(text.contains("left arm: sanity"), "{text}");
    assert!(!out.exists(), "a config was written");
    let _ = std::fs::remove_file(&cfg);
}

#[test]
fn ctrl_c_parks_and_writes_nothing() {
    let cfg = gripper(
        "commint",
        "gain_scale: 1.0, mode_frequency_scales: (1.0, 1.0), mode_damping_scales: (1.0, 1.0), sensor_scale: 1.0",
        "gain_scale: 1.0, mode_frequency_scales: (1.0, 1.0), mode_damping_scales: (1.0, 1.0), sensor_scale: 1.0",
    );
    let out = std::env::temp_dir().join(format!("{}.ron", unique_name("never")));
    let child = Command::new(common::bin("microgrip-design"))
        .args(["commission", "--quiet", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Mid-way through the left arm (its identification and design take about 2 s).
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let o = child.wait_with_output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    // It ended on its own, not killed by the signal, and said why.
    assert_eq!(o.status.code(), Some(1), "{text}");
    assert!(
        text.contains("stopped by a signal: the outputs are parked at 0 V and nothing was written"),
        "{text}"
    );
    assert!(!out.exists(), "a config was written");
    let _ = std::fs::remove_file(&cfg);
}
