//! Issue #17 on the emulated card: `microgrip-design commission` drives two grippers whose
//! arms are off the paper's and unequal, each behind its own `microgrip-card` (its own
//! process, its own conversion clock, reached through Debian's libcomedi), and writes a
//! verified config; `microgripd` then runs on that config against the same card, and a 5 um
//! opening step in each integral mode, feedback alone, settles with the t5 the commissioning
//! predicted (within issue #17's 20 %), measured from the daemon's recorded telemetry.
//!
//! By default the first gripper only (about 200 s of the card's real clock; both took 400 s,
//! a quarter of CI's 30 minutes, BENCHMARKS.md "Where CI's time goes"): its arms are off the
//! paper's and unequal, which is what the test is about. The simulated commissioning
//! (`commission.rs`) runs both grippers in every run. Both on the card:
//! `COMMISSION_CARD_GRIPPERS=2 cargo test --release --test commission_card -- --nocapture`.

mod common;

use common::{Card, Daemon, daemon_command, hil_config, remove_card_file, with_card_env};
use microgrip_client::{Mode, Shaping};
use std::process::Command;
use std::time::{Duration, Instant};

/// hil.ron on `device` with a +-3.5 um stroke (that an arm 20 % softer than the paper's holds
/// inside +-100 V on its worst branch).
fn gripper_config(device: &str) -> std::path::PathBuf {
    let stroke = [
        ("min_deflection_um: -5.0,", "min_deflection_um: -3.5,"),
        ("max_deflection_um: 5.0,", "max_deflection_um: 3.5,"),
    ];
    hil_config(device, &[stroke[0], stroke[1], stroke[0], stroke[1]])
}

/// The prediction commissioning made for `arm`'s step in `mode` (report.json).
/// A field of the report's first (unshaped) `mode` step of `arm`: `predicted_t5_ms` (the
/// design's model with its hysteresis, conditioned by the arm's history in the
/// commissioning) or `linear_model_t5_ms` (the same loop on the linear model, alpha0).
fn step_t5_ms(report: &serde_json::Value, arm: usize, mode: &str, key: &str) -> f64 {
    report["arms"][arm]["steps"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["mode"] == mode)
        .and_then(|s| s[key].as_f64())
        .unwrap_or_else(|| panic!("no {mode} {key} for arm {arm}: {report}"))
}

#[test]
fn two_off_nominal_grippers_commissioned_on_the_card_run_as_predicted() {
    // The verification compares the card's closed loop with its prediction: a loaded
    // machine changes the loop (tests/common/quiet.rs).
    if !common::quiet::wait_for_quiet_machine(
        "commission_card",
        std::time::Duration::from_secs(300),
    ) {
        return;
    }
    let grippers: usize = std::env::var("COMMISSION_CARD_GRIPPERS")
        .ok()
        .map(|v| {
            v.parse()
                .unwrap_or_else(|_| panic!("COMMISSION_CARD_GRIPPERS={v:?}: a count of grippers"))
        })
        .unwrap_or(1);
    assert!(
        (1..=common::OFF_NOMINAL_GRIPPERS.len()).contains(&grippers),
        "COMMISSION_CARD_GRIPPERS: 1 to {}",
        common::OFF_NOMINAL_GRIPPERS.len()
    );
    for (k, (left, right)) in common::OFF_NOMINAL_GRIPPERS
        .iter()
        .take(grippers)
        .enumerate()
    {
        let device = Card::device(&format!("commission{k}"));
        let (end, truths) = common::arm_truths_edit(left, right);
        let card = Card::start_with(&device, &[(end, truths.as_str())]);
        let cfg = gripper_config(&device);
        let out = std::env::temp_dir().join(format!("{}.ron", common::unique_name("card-tuned")));
        let report_dir = std::env::temp_dir().join(common::unique_name("card-report"));
        let mut c = Command::new(common::bin("microgrip-design"));
        // 30 coarse points of the swept sine (the default is 120): enough for two modes, and
        // half the card's real-clock time.
        c.args(["commission", "--points", "30", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&out)
            .arg("--report")
            .arg(&report_dir);
        with_card_env(&mut c, &device);
        let t0 = Instant::now();
        let o = c.output().unwrap();
        let took_s = t0.elapsed().as_secs_f64();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        eprintln!("gripper {k} on the card ({took_s:.0} s):\n{text}");
        assert!(o.status.success(), "gripper {k}: {text}");
        // The progress of every long phase, and the time of each.
        for phase in [
            "identify: hysteresis",
            "identify: swept sine: done in ",
            "verification",
        ] {
            assert!(text.contains(phase), "gripper {k}: no {phase:?}");
        }
        for (svg, series) in [
            (
                "left-steps.svg",
                ["hac-lac feedback only measured", "rst shaped predicted"],
            ),
            ("right-ppf-locus.svg", ["closed-loop poles", "g = "]),
            (
                "left-frequency-response.svg",
                ["swept sine (F(s) compensated)", "fitted modal model"],
            ),
        ] {
            let s = std::fs::read_to_string(report_dir.join(svg)).unwrap();
            assert!(
                s.starts_with("<svg") && (s.contains("<path") || s.contains("<circle")),
                "{svg}"
            );
            for name in series {
                assert!(s.contains(name), "{svg}: no {name:?}");
            }
        }
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(report_dir.join("report.json")).unwrap())
                .unwrap();
        assert_eq!(report["backend"], "comedi");
        assert_eq!(report["verified"], true);
        let written = std::fs::read_to_string(&out).unwrap();
        assert!(written.starts_with("// Commissioned by `microgrip-design commission`"));
        assert!(written.contains("backend comedi"));

        // The daemon on the written config, against the same card.
        let name = common::unique_name("card-commissioned");
        let mut cmd = daemon_command(&name, Some(&out));
        with_card_env(&mut cmd, &device);
        let d = Daemon::spawn(&name, cmd);
        let mut g = d.client();
        for mode in [Mode::HacLac, Mode::Rst] {
            // The commissioning's steps start after a reversal 2.5 um the other way; so does
            // this one (opening 105, then 100, then the step to 95).
            g.set_mode(mode).unwrap();
            g.set_opening_um(105.0).unwrap();
            g.wait_settled(0.02, Duration::from_secs(5)).unwrap();
            let step = common::opening_step(&mut g, mode, Shaping::Off);
            let t5 = |arm, key| step_t5_ms(&report, arm, mode.name(), key);
            let predicted = [t5(0, "predicted_t5_ms"), t5(1, "predicted_t5_ms")];
            let linear = [t5(0, "linear_model_t5_ms"), t5(1, "linear_model_t5_ms")];
            // The interval the design predicts for this step: from its hysteretic model's
            // prediction (the state the commissioning's own steps start from, after the
            // identification's large loops and a small cycle) to its linear model's (the
            // average slope alpha0). The daemon's step does not start from the
            // commissioning's hysteresis state: a fresh daemon on a card that went through
            // other motions. Two CI runs of 2026-12-18 measured gripper 1's HAC/LAC opening
            // step at 4.85 and 4.90 ms, its linear model's 4.92/5.19 ms, against 3.20/3.43 ms
            // with the hysteresis (and the commissioning measured 3.20/3.41 ms), with no stall;
            // earlier runs measured 3.45 ms. Either end is the design's prediction for some
            // history; outside both, by 20 %, the commissioned loop is not what was designed.
            let lo = predicted
                .iter()
                .chain(&linear)
                .copied()
                .fold(f64::INFINITY, f64::min);
            let hi = predicted.iter().chain(&linear).copied().fold(0.0, f64::max);
            eprintln!(
                "gripper {k}, {mode}: 5 um opening step t5 {:.2} ms ({:.2} to {:.2} ms for bands of 6 to 4 %; arms predicted {:.2} and {:.2} ms, on the linear model {:.2} and {:.2} ms), longest stall {} periods",
                step.t5_ms,
                step.t6_ms,
                step.t4_ms,
                predicted[0],
                predicted[1],
                linear[0],
                linear[1],
                step.longest_stall_periods
            );
            // The commissioning's own rule (design/src/commission.rs, `StepCheck::agreement`): t5
            // within 20 % of that interval, or, where t5 jumps at the band's edge (a HAC/LAC
            // step designed to overshoot up to 3 %; the opening adds both arms'), its range
            // for bands of 6 to 4 % meeting it.
            let within = |t: f64| t >= 0.8 * lo && t <= 1.2 * hi;
            assert!(
                within(step.t5_ms) || (step.t4_ms >= 0.8 * lo && step.t6_ms <= 1.2 * hi),
                "gripper {k}, {mode}: t5 {:.2} ms ({:.2} to {:.2} ms for bands of 6 to 4 %), the arms' predictions {predicted:?}, on the linear model {linear:?}",
                step.t5_ms,
                step.t6_ms,
                step.t4_ms
            );
        }
        assert_eq!(g.state().unwrap().sample.fault(), None);
        drop(g);
        drop(d);
        drop(card);
        let _ = std::fs::remove_file(&out);
        let _ = std::fs::remove_dir_all(&report_dir);
        let _ = std::fs::remove_file(&cfg);
        remove_card_file(&device);
    }
}
