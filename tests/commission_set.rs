//! Issue #17's randomized set: grippers drawn with a fixed seed off the paper's plant (modal
//! frequencies x0.7 to x1.4 independently per mode, damping x0.5 to x2, static gain x0.7 to
//! x1.4, the two arms of one gripper up to 15 % apart), each commissioned on the in-process
//! simulation by the same code as `microgrip-design commission`. Every plant must succeed:
//! the written config validates in full (each arm's controllers against its simulated truth),
//! the designed margins over alpha0 +- alphaE hold 10 dB / 60 deg, the margins measured by
//! the closed-loop sweep agree with the design within 2 dB / 10 deg, and each step's t5 is
//! within 20 % of the design model's.
//!
//! CI runs `COMMISSION_PLANTS` (default 3) plants; BENCHMARKS.md has the 100-plant run:
//! `COMMISSION_PLANTS=100 cargo test --release --test commission_set every -- --nocapture`.
//! To look into one plant: `COMMISSION_ONLY=49` runs only it (the draws stay the same),
//! `COMMISSION_REPORTS=DIR` writes each plant's report there, and `COMMISSION_DUMP=1` with it
//! prints every step's measured and predicted samples.

mod common;

use microgrip_config::BackendSpec;
use microgrip_config::Config;
use microgrip_control::autotune::TuneTargets;
use microgrip_design::commission::{ArmCommissioning, CommissionRun, commission_gripper};
use microgrip_plant_sim::noise::SplitMix64;
use microgripd::backend::sim::SimBackend;

/// One gripper of the set: each arm's (gain, (f1, f2), (zeta1, zeta2)) factors.
#[derive(Clone, Copy, Debug)]
struct Draw {
    arms: [(f64, [f64; 2], [f64; 2]); 2],
}

fn uniform(r: &mut SplitMix64, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * r.uniform()
}

fn log_uniform(r: &mut SplitMix64, lo: f64, hi: f64) -> f64 {
    uniform(r, lo.ln(), hi.ln()).exp()
}

/// The gripper's factors, then each arm within +-7.5 % of them (so the arms differ by up to
/// 15 %), kept inside the ranges.
fn draw(r: &mut SplitMix64) -> Draw {
    let g = uniform(r, 0.7, 1.4);
    let f = [uniform(r, 0.7, 1.4), uniform(r, 0.7, 1.4)];
    let z = [log_uniform(r, 0.5, 2.0), log_uniform(r, 0.5, 2.0)];
    let mut arm = || {
        let mut near = |x: f64, lo: f64, hi: f64| (x * uniform(r, 0.925, 1.075)).clamp(lo, hi);
        (
            near(g, 0.7, 1.4),
            [near(f[0], 0.7, 1.4), near(f[1], 0.7, 1.4)],
            [near(z[0], 0.5, 2.0), near(z[1], 0.5, 2.0)],
        )
    };
    Draw {
        arms: [arm(), arm()],
    }
}

/// sim.ron with the drawn truths and a stroke of +-3 um, which the softest arm of the set
/// (0.7 x 0.925 of the paper's gain) still holds inside +-100 V on its worst branch.
fn config_text(d: &Draw) -> String {
    let truth = |(g, f, z): (f64, [f64; 2], [f64; 2])| {
        format!(
            "gain_scale: {g}, mode_frequency_scales: ({}, {}), mode_damping_scales: ({}, {}), sensor_scale: 1.0",
            f[0], f[1], z[0], z[1]
        )
    };
    let mut text = microgrip_config::EMBEDDED_SIM_RON.to_string();
    let (end, truths) = common::arm_truths_edit(&truth(d.arms[0]), &truth(d.arms[1]));
    assert!(text.contains(end));
    text = text.replacen(end, &truths, 1);
    for (from, to) in [
        ("min_deflection_um: -5.0,", "min_deflection_um: -3.0,"),
        ("max_deflection_um: 5.0,", "max_deflection_um: 3.0,"),
    ] {
        assert_eq!(text.matches(from).count(), 2);
        text = text.replace(from, to);
    }
    text
}

/// A quiet run on the in-process simulation with the identification's default points.
fn run(file: &str, targets: TuneTargets) -> CommissionRun<'_> {
    CommissionRun {
        backend_name: "sim",
        file,
        points: 120,
        quiet: true,
        targets,
    }
}

/// min, median, max.
fn spread(mut xs: Vec<f64>) -> (f64, f64, f64) {
    xs.sort_by(f64::total_cmp);
    (xs[0], xs[xs.len() / 2], xs[xs.len() - 1])
}

#[derive(Default)]
struct Figures {
    rows: Vec<(&'static str, Vec<f64>)>,
}

impl Figures {
    fn push(&mut self, name: &'static str, x: f64) {
        match self.rows.iter_mut().find(|r| r.0 == name) {
            Some(r) => r.1.push(x),
            None => self.rows.push((name, vec![x])),
        }
    }

    fn arm(&mut self, a: &ArmCommissioning) {
        self.push(
            "designed HAC/LAC least GM (dB)",
            a.tuning.hac.gain_margin_db,
        );
        self.push(
            "designed HAC/LAC least PM (deg)",
            a.tuning.hac.phase_margin_deg,
        );
        self.push("designed RST least GM (dB)", a.tuning.rst.gain_margin_db);
        self.push("designed RST least PM (deg)", a.tuning.rst.phase_margin_deg);
        self.push("PPF least first-mode damping", a.tuning.ppf.worst_damping);
        for c in &a.steps {
            let (m, p) = (
                c.measured.t5_ms.unwrap_or(f64::NAN),
                c.predicted.t5_ms.unwrap_or(f64::NAN),
            );
            let gap = microgrip_design::commission::largest_gap_pct(&c.measured, &c.predicted);
            if c.shaped {
                let (t5, ratio, g) = match c.mode.name() {
                    "hac-lac" => (
                        "HAC/LAC shaped step t5 measured (ms)",
                        "HAC/LAC shaped t5 measured / predicted",
                        "HAC/LAC shaped step: largest gap (% of step)",
                    ),
                    _ => (
                        "RST shaped step t5 measured (ms)",
                        "RST shaped t5 measured / predicted",
                        "RST shaped step: largest gap (% of step)",
                    ),
                };
                self.push(t5, m);
                self.push(ratio, m / p);
                self.push(g, gap);
                continue;
            }
            if c.mode.name() == "hac-lac" {
                self.push(
                    "HAC/LAC step: largest gap measured - predicted (% of step)",
                    gap,
                );
                self.push("HAC/LAC step t5 measured (ms)", m);
                self.push("HAC/LAC t5 measured / predicted", m / p);
                self.push("HAC/LAC overshoot measured (%)", c.measured.overshoot_pct);
            } else {
                self.push(
                    "RST step: largest gap measured - predicted (% of step)",
                    gap,
                );
                self.push("RST step t5 measured (ms)", m);
                self.push("RST t5 measured / predicted", m / p);
            }
        }
        for m in &a.margins {
            let d = |x: Option<f64>, y: Option<f64>| match (x, y) {
                (Some(x), Some(y)) => x - y,
                _ => f64::NAN,
            };
            let gm = d(m.measured_gain_margin_db, m.designed_gain_margin_db);
            let pm = d(m.measured_phase_margin_deg, m.designed_phase_margin_deg);
            if m.mode == "hac-lac" {
                self.push("HAC/LAC GM measured - designed (dB)", gm);
                self.push("HAC/LAC PM measured - designed (deg)", pm);
            } else {
                self.push("RST GM measured - designed (dB)", gm);
                self.push("RST PM measured - designed (deg)", pm);
            }
        }
        self.push(
            "wall time per arm (s)",
            a.phases_s.iter().map(|p| p.1).sum::<f64>(),
        );
    }
}

#[test]
fn every_plant_of_the_seeded_set_is_commissioned_and_verified() {
    let plants: usize = std::env::var("COMMISSION_PLANTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3);
    let mut rng = SplitMix64::new(17);
    let mut figures = Figures::default();
    let mut failures = Vec::new();
    // Arms whose configured trajectory (2.5 ms) had to be lengthened for a shaped step to
    // follow it (`ArmCommissioning::trajectory_changes`).
    let (mut arms, mut lengthened) = (0usize, 0usize);
    // COMMISSION_ONLY=3,17 runs those plants of the set alone (the draws stay the same).
    let only: Option<Vec<usize>> = std::env::var("COMMISSION_ONLY")
        .ok()
        .map(|v| v.split(',').filter_map(|k| k.trim().parse().ok()).collect());
    for k in 0..plants {
        let d = draw(&mut rng);
        if only.as_ref().is_some_and(|o| !o.contains(&k)) {
            continue;
        }
        let text = config_text(&d);
        let file = format!("<set plant {k}>");
        let spec = Config::parse(&text, &file)
            .and_then(|c| c.validate_with(&file, microgrip_config::TruthChecks::Skip))
            .unwrap_or_else(|e| panic!("plant {k} {d:?}: {e}"));
        let BackendSpec::Sim(plant) = &spec.backend else {
            panic!("sim.ron names the sim")
        };
        let mut b = SimBackend::open(plant);
        let outcome = commission_gripper(
            &mut b,
            &spec,
            &run(&file, TuneTargets::default()),
            &mut |_| {},
        );
        match outcome {
            Ok(c) => {
                if let Some(dir) = std::env::var_os("COMMISSION_REPORTS") {
                    let dir = std::path::Path::new(&dir).join(format!("plant-{k}"));
                    let why: Vec<String> = c.arms.iter().flat_map(|a| a.disagreements()).collect();
                    microgrip_design::commission_report::write(&dir, &spec, "sim", &c, &why)
                        .unwrap();
                    if std::env::var_os("COMMISSION_DUMP").is_some() {
                        for a in &c.arms {
                            for s in &a.steps {
                                for (j, (m, p)) in s
                                    .measured
                                    .y_um
                                    .iter()
                                    .zip(&s.predicted.y_um)
                                    .enumerate()
                                    .step_by(10)
                                {
                                    eprintln!(
                                        "{} {} {:.2} {m:.4} {p:.4}",
                                        a.name,
                                        s.mode.name(),
                                        j as f64 * 0.05
                                    );
                                }
                            }
                        }
                    }
                }
                // The config as written, header and all, validates in full.
                if let Err(e) = Config::from_ron(&c.config_text, &file) {
                    failures.push(format!("plant {k}: the written config: {e}"));
                }
                for a in &c.arms {
                    figures.arm(a);
                    for why in a.disagreements() {
                        failures.push(format!("plant {k} {d:?}: {why}"));
                    }
                    arms += 1;
                    // The set's truths have two modes: a third one found is a false peak.
                    if !a.unmodelled_modes.is_empty() {
                        failures.push(format!(
                            "plant {k}: the {} arm's swept sine found a third mode: {:?}",
                            a.name, a.unmodelled_modes
                        ));
                    }
                    if !a.trajectory_changes.is_empty() {
                        eprintln!("plant {k}: {}", a.trajectory_changes.join("; "));
                        lengthened += 1;
                    }
                }
            }
            Err(e) => failures.push(format!("plant {k} {d:?}: {e}")),
        }
    }
    let failed_plants = {
        let mut p: Vec<&str> = failures
            .iter()
            .map(|f| f.split(':').next().unwrap_or(""))
            .collect();
        p.dedup();
        p.len()
    };
    let ran = only
        .as_ref()
        .map_or(plants, |o| o.iter().filter(|k| **k < plants).count());
    eprintln!(
        "commission set: {ran} of {plants} plants (seed 17), {} succeeded ({:.0} %)",
        ran - failed_plants,
        100.0 * (ran - failed_plants) as f64 / ran as f64
    );
    eprintln!(
        "shaped steps within 20 % of the configured 2.5 ms trajectory: {} of {arms} arms (the others' trajectories lengthened)",
        arms - lengthened
    );
    eprintln!("| figure (per arm) | min | median | max |\n|---|---|---|---|");
    for (name, xs) in &figures.rows {
        let (lo, mid, hi) = spread(xs.clone());
        eprintln!("| {name} | {lo:.3} | {mid:.3} | {hi:.3} |");
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Issue #17's first check, on the paper's plant (`sim.ron` as shipped): the automatic design
/// against the paper's hand design (sim.ron's controller), all measured by the same code on
/// the same simulated arm. With the default targets (10 dB, 60 deg) it settles faster than the
/// hand design. With the paper's margins as its targets (16.6 dB, 78.6 deg) it holds them,
/// settles within the 11.5 ms, and damps the first mode more than the hand design.
/// The PPF that damps most is not the one chosen: it raises the damped plant's gain, and at
/// the paper's margins its HAC settled in 13.7 ms; the joint design keeps half its damping for
/// a faster HAC
/// (`autotune::design_ppf_and_hac`, BENCHMARKS.md).
#[test]
fn on_the_paper_plant_the_automatic_design_is_at_least_as_good_as_the_hand_design() {
    use microgrip_control::arm::{ArmControllerParams, Mode};
    use microgrip_control::autotune::{hac_margins, ppf_worst_damping};
    use microgrip_design::commission::closed_loop_step;
    use microgrip_design::loop_sweep::measure_margins;
    let spec = Config::embedded_default();
    let BackendSpec::Sim(plant) = &spec.backend else {
        panic!("sim.ron names the sim")
    };
    let paper_targets = TuneTargets {
        min_gain_margin_db: 16.6,
        min_phase_margin_deg: 78.6,
        ..TuneTargets::default()
    };
    let commission = |t: &TuneTargets| {
        commission_gripper(
            &mut SimBackend::open(plant),
            &spec,
            &run("<paper plant>", *t),
            &mut |_| {},
        )
        .unwrap()
    };
    let (fast, strict) = (
        commission(&TuneTargets::default()),
        commission(&paper_targets),
    );
    let m = fast.arms[0].model;
    let tick = spec.tick_s();
    let nominal = TuneTargets {
        frequency_spread: 0.0,
        ..TuneTargets::default()
    };
    struct Column {
        p: ArmControllerParams,
        gm_pm: (f64, f64),
        measured: (f64, f64),
        t5_ms: f64,
        overshoot_pct: f64,
        shaped_t5_ms: f64,
        damping: f64,
    }
    let column = |p: &ArmControllerParams| {
        let mut s = spec.clone();
        s.controller.arms[0] = p.clone();
        let settle_s = microgrip_design::loop_sweep::settle_time_s(&m.dynamics);
        let step = closed_loop_step(
            &mut SimBackend::open(plant),
            &s,
            p,
            0,
            Mode::HacLac,
            false,
            settle_s,
        )
        .unwrap();
        let shaped = closed_loop_step(
            &mut SimBackend::open(plant),
            &s,
            p,
            0,
            Mode::HacLac,
            true,
            settle_s,
        )
        .unwrap();
        let sweep = measure_margins(
            &mut SimBackend::open(plant),
            &s,
            0,
            Mode::HacLac,
            m.alpha0_um_v,
            &m.dynamics,
            true,
        )
        .unwrap();
        let (gm, pm, _) = hac_margins(&m, &p.ppf, &p.hac, tick).unwrap();
        Column {
            p: p.clone(),
            gm_pm: (gm, pm),
            measured: (
                sweep.measured_gain_margin_db.unwrap_or(f64::NAN),
                sweep.measured_phase_margin_deg.unwrap_or(f64::NAN),
            ),
            t5_ms: step.t5_ms.unwrap_or(f64::NAN),
            overshoot_pct: step.overshoot_pct,
            shaped_t5_ms: shaped.t5_ms.unwrap_or(f64::NAN),
            damping: ppf_worst_damping(&m, &nominal, &p.ppf).unwrap_or(f64::NAN),
        }
    };
    let cols = [
        column(&spec.controller.arms[0]),
        column(&fast.tuned.controller.arms[0]),
        column(&strict.tuned.controller.arms[0]),
    ];
    eprintln!(
        "| the paper's plant, left arm | the paper's (by hand, sim.ron) | automatic, 10 dB / 60 deg | automatic, 16.6 dB / 78.6 deg |"
    );
    eprintln!("|---|---|---|---|");
    let row = |name: &str, f: &dyn Fn(&Column) -> String| {
        eprintln!(
            "| {name} | {} |",
            cols.iter().map(f).collect::<Vec<_>>().join(" | ")
        );
    };
    row("PPF g, wf, zeta_f", &|c| {
        format!(
            "{:.2}, {:.0} rad/s, {:.2}",
            c.p.ppf.gain, c.p.ppf.wf_rad_s, c.p.ppf.zeta
        )
    });
    row(
        "first mode's least damping (nominal modes, alpha0 +- alphaE)",
        &|c| format!("{:.3}", c.damping),
    );
    row("HAC k, lead, lag", &|c| {
        format!(
            "{:.0} /s, {:.2e} s, {:.2e} s",
            c.p.hac.gain_per_s, c.p.hac.lead_s, c.p.hac.lag_s
        )
    });
    row("HAC/LAC least GM, PM over alpha0 +- alphaE", &|c| {
        format!("{:.1} dB, {:.1} deg", c.gm_pm.0, c.gm_pm.1)
    });
    row("HAC/LAC GM, PM measured (closed-loop sweep)", &|c| {
        format!("{:.1} dB, {:.1} deg", c.measured.0, c.measured.1)
    });
    row("2.5 um step, feedback alone: t5, overshoot", &|c| {
        format!("{:.2} ms, {:.1} %", c.t5_ms, c.overshoot_pct)
    });
    row(
        "2.5 um step, shaped (the feedforward's 2.5 ms trajectory): t5",
        &|c| format!("{:.2} ms", c.shaped_t5_ms),
    );
    // Both designs verify on the backend, shaped steps included, on the configured trajectory.
    for c in [&fast, &strict] {
        let why = c.arms[0].disagreements();
        assert!(why.is_empty(), "{why:?}");
        assert!(
            c.arms[0].trajectory_changes.is_empty(),
            "{:?}",
            c.arms[0].trajectory_changes
        );
    }
    eprintln!("{}", strict.arms[0].against_paper.differences.join("\n"));
    // The report says where the automatic design differs from the paper's and why.
    let against = &strict.arms[0].against_paper.differences;
    assert_eq!(against.len(), 3, "{against:?}");
    assert!(
        against[0].starts_with("PPF: the paper's (g 4.70"),
        "{against:?}"
    );
    let [hand, fast, strict] = &cols;
    assert!(fast.t5_ms < hand.t5_ms, "{} vs {}", fast.t5_ms, hand.t5_ms);
    assert!(
        fast.gm_pm.0 >= 10.0 - 1e-9 && fast.gm_pm.1 >= 60.0,
        "{:?}",
        fast.gm_pm
    );
    // The target: at the paper's margins, feedback alone within 11.5 ms.
    assert!(
        strict.gm_pm.0 >= 16.6 - 1e-9 && strict.gm_pm.1 >= 78.6,
        "{:?}",
        strict.gm_pm
    );
    assert!(strict.t5_ms <= 11.5, "{} ms", strict.t5_ms);
    assert!(
        strict.damping > hand.damping,
        "{} vs {}",
        strict.damping,
        hand.damping
    );
    // Higher margins cost speed.
    assert!(
        strict.t5_ms > fast.t5_ms,
        "{} vs {}",
        strict.t5_ms,
        fast.t5_ms
    );
}

/// A trajectory faster than the arm can follow (the paper's plant asked for 1 ms where it
/// follows 2.5) is lengthened by commissioning until the shaped step follows it within 20 %,
/// and the written config carries the lengthened t5, not the one asked for.
#[test]
fn a_trajectory_the_arm_cannot_follow_is_lengthened_until_it_does() {
    let text = microgrip_config::EMBEDDED_SIM_RON.replace("t5_ms: 2.5,", "t5_ms: 1.0,");
    assert_eq!(text.matches("t5_ms: 1.0,").count(), 2);
    let file = "<sim.ron, 1 ms trajectories>";
    let spec = Config::from_ron(&text, file).unwrap();
    let BackendSpec::Sim(plant) = &spec.backend else {
        panic!("sim.ron names the sim")
    };
    let c = commission_gripper(
        &mut SimBackend::open(plant),
        &spec,
        &run(file, TuneTargets::default()),
        &mut |l| eprintln!("{l}"),
    )
    .unwrap();
    for a in &c.arms {
        assert!(a.disagreements().is_empty(), "{:?}", a.disagreements());
        assert!(
            a.trajectory_changes
                .iter()
                .any(|w| w.starts_with("hac-lac: trajectory t5 lengthened from 1 to 1.25 ms")),
            "{:?}",
            a.trajectory_changes
        );
    }
    let written = Config::from_ron(&c.config_text, file).unwrap();
    for (i, a) in written.controller.arms.iter().enumerate() {
        let ff = a.feedforward.as_ref().expect("sim.ron has a feedforward");
        let shaped: Vec<_> = c.arms[i].steps.iter().filter(|s| s.shaped).collect();
        for s in shaped {
            let t5 = ff.per_mode[s.mode]
                .as_ref()
                .expect("a shaped step's mode has a feedforward")
                .t5_s;
            assert!(
                t5 > 1.0e-3,
                "the written trajectory is still the one asked for"
            );
            // The step that passed ran on the written trajectory.
            let predicted = s.predicted.t5_ms.unwrap();
            assert!(
                (predicted / (t5 * 1e3) - 1.0).abs() < 0.25,
                "{predicted} ms against {t5} s"
            );
        }
    }
}
