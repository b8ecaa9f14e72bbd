//! `microgrip-design tune` (issue #17) as a lab would use it: the automatic design of one
//! arm's model, written as that arm's section, pasted into the config; the config validates
//! with the arm's own controllers, whose loops keep the targets' margins, and the daemon runs
//! on it and settles a 5 um step in each integral mode.

mod common;

use common::{Daemon, daemon_command, sim_config, unique_name};
use microgrip_client::Mode;
use microgrip_config::Config;
use microgrip_control::autotune::{ArmModel, TuneTargets, hac_margins};
use microgrip_control::loops;
use std::process::Command;
use std::time::Duration;

/// Where sim.ron's controller section ends.
const CONTROLLER_END: &str = "\n    ),\n    ipc:";

#[test]
fn a_tuned_arm_section_validates_and_the_daemon_runs_on_it() {
    let dir = std::env::temp_dir().join(unique_name("tune"));
    std::fs::create_dir_all(&dir).unwrap();
    let section = dir.join("right.ron");
    let sim = format!("{}/config/sim.ron", env!("MICROGRIP_ROOT"));
    let out = Command::new(common::bin("microgrip-design"))
        .args(["tune", "--config", &sim, "--arm", "right", "--out"])
        .arg(&section)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("{text}");
    // Every choice with the criterion that made it.
    for criterion in [
        "of the PPFs keeping at least 50 % of the best achievable first-mode least damping",
        "the one whose HAC reaches the largest crossover",
        "negative-imaginary DC condition",
        "the largest lowest crossover",
        "gain margin >= 10 dB",
        "phase margin >= 60 deg",
        "the paper's horizon",
    ] {
        assert!(text.contains(criterion), "no {criterion:?} in\n{text}");
    }
    let fragment = std::fs::read_to_string(&section).unwrap();
    assert!(fragment.contains("right: Some(("), "{fragment}");
    // Pasted into the controller section: the right arm gets the tuned controllers, the left
    // keeps the paper's.
    let insert = format!("\n{fragment}{CONTROLLER_END}");
    let cfg = sim_config("tune", &[(CONTROLLER_END, &insert)]);
    let spec = Config::from_file(cfg.to_str().unwrap()).unwrap_or_else(|e| panic!("{e}"));
    let [left, right] = &spec.controller.designs;
    assert_eq!(left.section, "controller");
    assert_eq!(right.section, "controller.right");
    assert_eq!(left.ppf.gain, 4.7);
    assert_ne!(right.ppf, left.ppf);
    assert_ne!(right.hac, left.hac);
    // Its loops keep the targets' margins over alpha0 +- alphaE, by the loops' own check.
    let model = ArmModel {
        alpha0_um_v: right.alpha0_um_v,
        alpha_e_um_v: right.alpha_e_um_v,
        dynamics: right.dynamics,
    };
    let targets = TuneTargets::default();
    let (gm, pm, wc) = hac_margins(&model, &right.ppf, &right.hac, spec.tick_s()).unwrap();
    assert!(
        gm >= targets.min_gain_margin_db && pm >= targets.min_phase_margin_deg,
        "GM {gm} PM {pm}"
    );
    let (_, _, wc_paper) = hac_margins(&model, &left.ppf, &left.hac, spec.tick_s()).unwrap();
    eprintln!("crossover: tuned {wc:.0} rad/s, the paper's {wc_paper:.0} rad/s");
    let tau = loops::runtime_delay_s(spec.tick_s(), 1);
    for a in model.alphas() {
        let l = loops::check_rst(a, &right.dynamics, &right.rst, spec.tick_s(), tau).unwrap();
        assert!(l.holds(targets.min_gain_margin_db, targets.min_phase_margin_deg));
    }
    // The daemon runs on it: a 5 um step settles in each integral mode, without a fault.
    let name = unique_name("tuned");
    let d = Daemon::spawn(&name, daemon_command(&name, Some(&cfg)));
    let mut g = d.client();
    for mode in [Mode::HacLac, Mode::Rst] {
        g.set_mode(mode).unwrap();
        for opening in [95.0, 100.0] {
            g.set_opening_um(opening).unwrap();
            let s = g.wait_settled(0.02, Duration::from_secs(5)).unwrap();
            assert!(
                (s.sample.opening_um - opening).abs() < 0.05,
                "{mode}: {opening}"
            );
        }
    }
    assert_eq!(g.state().unwrap().sample.fault(), None);
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_file(&cfg);
}
