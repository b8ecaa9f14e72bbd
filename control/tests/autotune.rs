//! The automatic design (issue #17) on the paper's model and on off-nominal ones drawn with a
//! fixed seed: each claim is checked again here with the loops' own checks and the closed
//! loops' poles, not taken from the search; the paper's hand design is measured by the same
//! criteria beside it; models the method cannot handle are refused with what was found.

use microgrip_control::analysis::is_stable_continuous;
use microgrip_control::autotune::{
    ArmModel, ArmTuning, TuneError, TuneTargets, design_hac, hac_margins, ppf_worst_damping,
    tune_arm,
};
use microgrip_control::loops;
use microgrip_control::models::{
    Dynamics, HacParams, ModalTerm, PlantVariant, PpfParams, damped_plant_ss,
    hac_lac_closed_loop_ss, modal_terms,
};

const TICK_S: f64 = 50e-6;

fn paper() -> ArmModel {
    ArmModel {
        alpha0_um_v: 0.0640,
        alpha_e_um_v: 0.0122,
        dynamics: Dynamics::paper(PlantVariant::Modal),
    }
}

/// A tuning's claims, checked independently of the search.
fn assert_holds(m: &ArmModel, t: &ArmTuning, targets: &TuneTargets, what: &str) {
    let tau = loops::runtime_delay_s(TICK_S, 1);
    for a in m.alphas() {
        // The negative-imaginary DC condition with its margin.
        let dc_db = -20.0 * (t.ppf.params.gain * a).log10();
        assert!(
            dc_db >= targets.ppf_dc_margin_db - 1e-9,
            "{what}: g alpha {dc_db} dB"
        );
        let ppf = loops::check_ppf(a, &m.dynamics, &t.ppf.params, TICK_S, tau);
        assert!(
            ppf.holds(loops::MIN_PPF_GAIN_MARGIN_DB, -180.0),
            "{what}: {ppf:?}"
        );
        let l = loops::check_hac_lac(a, &m.dynamics, &t.ppf.params, &t.hac.params, TICK_S, tau);
        assert!(
            l.holds(targets.min_gain_margin_db, targets.min_phase_margin_deg),
            "{what}: HAC/LAC at alpha {a}: GM {:?} PM {:?}",
            l.gain_margin_db(),
            l.phase_margin_deg()
        );
        // The delay-free closed loop's poles, by its state space.
        let cl = hac_lac_closed_loop_ss(a, &m.dynamics, &t.ppf.params, &t.hac.params).unwrap();
        assert!(is_stable_continuous(&cl.poles()), "{what}: alpha {a}");
        let r = loops::check_rst(a, &m.dynamics, &t.rst.design, TICK_S, tau).unwrap();
        assert!(
            r.holds(targets.min_gain_margin_db, targets.min_phase_margin_deg),
            "{what}: RST at alpha {a}: GM {:?} PM {:?}",
            r.gain_margin_db(),
            r.phase_margin_deg()
        );
    }
    assert!(!t.ppf.why.is_empty() && !t.hac.why.is_empty() && !t.rst.why.is_empty());
}

#[test]
fn on_the_paper_model_the_automatic_design_meets_the_targets_and_damps_at_least_as_well() {
    let m = paper();
    let targets = TuneTargets::default();
    let t = tune_arm(&m, &targets, TICK_S).unwrap();
    assert_holds(&m, &t, &targets, "paper");
    let hand_ppf = PpfParams::default();
    // The paper's PPF is not robust to the issue's +-10 % in the modal frequencies: with the
    // modes 10 % low at alpha0 + alphaE its spillover destabilizes the second mode (the
    // F(s) filter makes the plant not negative-imaginary there). The automatic one holds the
    // whole set (checked here on the damped plant's poles).
    assert_eq!(ppf_worst_damping(&m, &targets, &hand_ppf), None);
    for k in [0.9, 1.0, 1.1] {
        for a in m.alphas() {
            let d = m.dynamics.frequency_scaled(k);
            let poles = damped_plant_ss(a, &d, &t.ppf.params).unwrap().poles();
            assert!(is_stable_continuous(&poles), "modes x{k}, alpha {a}");
        }
    }
    // On the nominal modes (no spread), the first mode's least damping: both designs.
    let nominal = TuneTargets {
        frequency_spread: 0.0,
        ..targets
    };
    let hand = ppf_worst_damping(&m, &nominal, &hand_ppf).unwrap();
    let auto = ppf_worst_damping(&m, &nominal, &t.ppf.params).unwrap();
    eprintln!(
        "PPF: automatic g {:.3} wf {:.0} zeta {:.3}: least first-mode damping {:.4} over the set, {auto:.4} on the nominal modes; the paper's (g 4.7, wf 2258, zeta 0.5): unstable over the set, {hand:.4} on the nominal modes",
        t.ppf.params.gain, t.ppf.params.wf_rad_s, t.ppf.params.zeta, t.ppf.worst_damping
    );
    assert!(auto >= hand, "{auto} < {hand}");
    let hand_hac = hac_margins(&m, &hand_ppf, &HacParams::default(), TICK_S).unwrap();
    eprintln!(
        "HAC: automatic k {:.0} lead {:.2e} lag {:.2e}: GM {:.1} dB PM {:.1} deg crossover {:.0} rad/s; the paper's: GM {:.1} dB PM {:.1} deg crossover {:.0} rad/s",
        t.hac.params.gain_per_s,
        t.hac.params.lead_s,
        t.hac.params.lag_s,
        t.hac.gain_margin_db,
        t.hac.phase_margin_deg,
        t.hac.crossover_rad_s,
        hand_hac.0,
        hand_hac.1,
        hand_hac.2
    );
    eprintln!("RST: {}", t.rst.why);
    // The paper's horizon on the paper's model.
    assert!((t.rst.tc_s - microgrip_control::paper::RST_TC_S).abs() < 1e-12);
}

/// xorshift64*, seeded: the same plants every run.
struct Draw(u64);

impl Draw {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let u = (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64;
        lo + (hi - lo) * u
    }
}

/// Issue #17's off-nominal set: modal frequencies x0.7 to x1.4 each, damping x0.5 to x2,
/// static gain x0.7 to x1.4 (its uncertainty radius in proportion).
fn off_nominal(d: &mut Draw) -> ArmModel {
    let [m1, m2] = modal_terms();
    let mode = |m: ModalTerm, d: &mut Draw| ModalTerm {
        gain: m.gain,
        wn_rad_s: m.wn_rad_s * d.uniform(0.7, 1.4),
        zeta: m.zeta * d.uniform(0.5, 2.0),
    };
    let (a, b) = (mode(m1, d), mode(m2, d));
    let k = d.uniform(0.7, 1.4);
    ArmModel {
        alpha0_um_v: 0.0640 * k,
        alpha_e_um_v: 0.0122 * k,
        dynamics: Dynamics::Modal([a, b]),
    }
}

#[test]
fn off_nominal_models_drawn_with_a_fixed_seed_are_all_designed_within_the_targets() {
    let targets = TuneTargets::default();
    // A CI-sized part of the set; `TUNE_PLANTS=100` for a longer run.
    let plants: usize = std::env::var("TUNE_PLANTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(4);
    let mut d = Draw(0x5eed_0017);
    for i in 0..plants {
        let m = off_nominal(&mut d);
        let t = tune_arm(&m, &targets, TICK_S).unwrap_or_else(|e| panic!("plant {i} {m:?}: {e}"));
        assert_holds(&m, &t, &targets, &format!("plant {i}"));
        eprintln!(
            "plant {i}: alpha0 {:.4}, PPF g {:.2} wf {:.0} zeta {:.2} (damping {:.3}), HAC crossover {:.0} rad/s, RST tc {:.2} ms",
            m.alpha0_um_v,
            t.ppf.params.gain,
            t.ppf.params.wf_rad_s,
            t.ppf.params.zeta,
            t.ppf.worst_damping,
            t.hac.crossover_rad_s,
            t.rst.tc_s * 1e3
        );
    }
}

fn with_modes(w1: f64, w2: f64) -> ArmModel {
    let [m1, m2] = modal_terms();
    ArmModel {
        dynamics: Dynamics::Modal([
            ModalTerm { wn_rad_s: w1, ..m1 },
            ModalTerm { wn_rad_s: w2, ..m2 },
        ]),
        ..paper()
    }
}

fn refusal(m: &ArmModel) -> String {
    match tune_arm(m, &TuneTargets::default(), TICK_S) {
        Err(e @ TuneError::Unsupported(_)) => e.to_string(),
        Err(e) => panic!("refused for another reason: {e}"),
        Ok(t) => panic!("designed: {:?}", t.ppf.params),
    }
}

#[test]
fn models_the_method_cannot_handle_are_refused_naming_what_was_found() {
    let e = refusal(&with_modes(420.0, 5934.1));
    assert!(e.contains("first mode is at 420 rad/s"), "{e}");
    let e = refusal(&with_modes(1597.1, 1900.0));
    assert!(e.contains("1900 rad/s") && e.contains("1597 rad/s"), "{e}");
    let e = refusal(&ArmModel {
        alpha0_um_v: -0.064,
        ..paper()
    });
    assert!(e.contains("sign reversal"), "{e}");
}

/// Given the paper's PPF and the paper's margins as its targets (16.2 dB and 71.5 deg are
/// what the paper's HAC has over alpha0 +- alphaE here, the delay included), the automatic
/// HAC recovers the paper's hand design: the same lead/lag structure (the grid's 0.2 and
/// 0.4 / w1) and k within 2 %. No faster HAC on the grid has those margins: the paper's
/// choice is on the front the method searches.
#[test]
fn given_the_paper_s_ppf_and_margins_the_hac_design_recovers_the_paper_s_hac() {
    let m = paper();
    let hand = HacParams::default();
    let (gm, pm, wc) = hac_margins(&m, &PpfParams::default(), &hand, TICK_S).unwrap();
    let t = TuneTargets {
        min_gain_margin_db: gm - 0.01,
        min_phase_margin_deg: pm - 0.01,
        ..TuneTargets::default()
    };
    let h = design_hac(&m, &PpfParams::default(), &t, TICK_S).unwrap();
    eprintln!(
        "paper's HAC: k {} lead {:.2e} lag {:.2e}, {gm:.1} dB {pm:.1} deg, crossover {wc:.0} rad/s; recovered: k {:.0} lead {:.2e} lag {:.2e}, crossover {:.0} rad/s",
        hand.gain_per_s,
        hand.lead_s,
        hand.lag_s,
        h.params.gain_per_s,
        h.params.lead_s,
        h.params.lag_s,
        h.crossover_rad_s
    );
    assert!(
        (h.params.gain_per_s / hand.gain_per_s - 1.0).abs() < 0.02,
        "{h:?}"
    );
    assert!((h.params.lead_s / hand.lead_s - 1.0).abs() < 0.1, "{h:?}");
    assert!((h.params.lag_s / hand.lag_s - 1.0).abs() < 0.1, "{h:?}");
    assert!(h.crossover_rad_s >= wc * 0.99);
}
