//! The identification procedure, run through the daemon's backend interface against the
//! simulated plant, recovers what the plant was configured with, and its RON fragment is a
//! design model the config accepts.

use microgrip_config::{Config, EMBEDDED_SIM_RON};
use microgrip_control::models::Dynamics;
use microgrip_design::identify::{
    Driver, identify_hysteresis, identify_modes, modal_gain_from_antiresonance, ron_fragment,
};
use microgripd::backend;

#[test]
fn hysteresis_identification_through_the_backend() {
    let spec = Config::embedded_default();
    let mut b = backend::open(&spec).unwrap();
    let mut d = Driver::new(&mut b, &spec, 0);
    let q = identify_hysteresis(&mut d, 100.0, 0.5, true).unwrap();
    // Same as the static analysis of the report (0.0637, 0.0131) within sensor effects.
    assert!((q.alpha0_um_v - 0.0637).abs() < 0.0005, "{q:?}");
    assert!((q.alpha_e_um_v - 0.0131).abs() < 0.0005, "{q:?}");
}

#[test]
fn swept_sine_finds_both_modes_and_the_antiresonance() {
    let spec = Config::embedded_default();
    let mut b = backend::open(&spec).unwrap();
    let mut d = Driver::new(&mut b, &spec, 0);
    let m = identify_modes(&mut d, 2.0, 120, true).unwrap();
    assert_eq!(
        m.modes.len(),
        2,
        "{:?}",
        m.modes.iter().map(|m| m.wn_rad_s).collect::<Vec<_>>()
    );
    assert!((m.modes[0].wn_rad_s / 1597.1 - 1.0).abs() < 0.01);
    assert!((m.modes[1].wn_rad_s / 5934.1 - 1.0).abs() < 0.01);
    // Mode 2 dominates (k2 = 0.89): its -3 dB damping is accurate. Mode 1 sits next to the
    // antiresonance, which biases the -3 dB estimate upward (2.5 % for 1.97 %).
    assert!(
        (m.modes[1].zeta - 0.0212).abs() < 0.002,
        "{}",
        m.modes[1].zeta
    );
    assert!(
        m.modes[0].zeta > 0.0197 && m.modes[0].zeta < 0.03,
        "{}",
        m.modes[0].zeta
    );
    // The antiresonance of the modal form sits at 1685 rad/s; the paper fixes k2 from it.
    let wa = m.antiresonance_rad_s.expect("a dip between the modes");
    assert!((wa / 1685.0 - 1.0).abs() < 0.02, "{wa}");
    let Some(Dynamics::Modal([m1, m2])) = m.dynamics() else {
        panic!("two modes")
    };
    eprintln!("joint fit: {m1:?} {m2:?}");
    // The joint fit recovers what the plant was built with (Table I, k2 from N_c).
    assert!((m2.gain - 0.8904).abs() < 0.01, "k2 {}", m2.gain);
    assert!(
        (m1.wn_rad_s / 1597.1 - 1.0).abs() < 0.005,
        "{}",
        m1.wn_rad_s
    );
    assert!(
        (m2.wn_rad_s / 5934.1 - 1.0).abs() < 0.005,
        "{}",
        m2.wn_rad_s
    );
    assert!((m1.zeta - 0.0197).abs() < 0.003, "{}", m1.zeta);
    assert!((m2.zeta - 0.0212).abs() < 0.002, "{}", m2.zeta);
    // The paper's closed form from the antiresonance alone is the rougher estimate.
    let k2_dip = modal_gain_from_antiresonance(m.modes[0].wn_rad_s, m.modes[1].wn_rad_s, wa);
    assert!((k2_dip - 0.8904).abs() < 0.05, "k2 from the dip {k2_dip}");
}

#[test]
fn the_modal_gain_comes_back_from_the_exact_antiresonance() {
    // An independent reference: the undamped zeros of k1/M1 + k2/M2 with Table I and k2 from N_c.
    let [m1, m2] = microgrip_control::models::modal_terms();
    let (w1, w2, k2) = (m1.wn_rad_s, m2.wn_rad_s, m2.gain);
    // D(jw) ~ (1-k2)/(1 - x/w1^2) + k2/(1 - x/w2^2) = 0  =>  x = w1^2 w2^2 / ((1-k2) w1^2 + k2 w2^2)
    let wa = (w1 * w1 * w2 * w2 / ((1.0 - k2) * w1 * w1 + k2 * w2 * w2)).sqrt();
    assert!(
        (wa - 1685.0).abs() < 1.0,
        "the conventions' antiresonance: {wa}"
    );
    let back = modal_gain_from_antiresonance(w1, w2, wa);
    assert!((back - k2).abs() < 1e-12, "{back} vs {k2}");
}

#[test]
fn the_ron_fragment_is_a_design_model_the_config_accepts() {
    let spec = Config::embedded_default();
    let mut b = backend::open(&spec).unwrap();
    let mut d = Driver::new(&mut b, &spec, 0);
    let q = identify_hysteresis(&mut d, 100.0, 0.5, true).unwrap();
    let m = identify_modes(&mut d, 2.0, 60, true).unwrap();
    let fragment = ron_fragment("// test\n", &q, &m).unwrap();
    // Replace the controller's model with the fragment's lines, as a user would paste it.
    let mut text = EMBEDDED_SIM_RON.to_string();
    for key in [
        "alpha0_um_v: 0.0640,",
        "alpha_e_um_v: 0.0122,",
        "dynamics: Paper(\"modal\"),\n        ppf",
    ] {
        assert!(text.contains(key), "fixture: {key}");
    }
    text = text
        .replacen("alpha0_um_v: 0.0640,", "", 1)
        .replacen("alpha_e_um_v: 0.0122,", "", 1)
        .replacen(
            "dynamics: Paper(\"modal\"),\n        ppf",
            &format!("{fragment}\n        ppf"),
            1,
        );
    let s = Config::from_ron(&text, "identified.ron").unwrap_or_else(|e| panic!("{e}\n{text}"));
    assert!((s.controller.designs[0].alpha0_um_v - 0.0637).abs() < 0.0005);
    let Dynamics::Modal([m1, m2]) = s.controller.designs[0].dynamics else {
        panic!("modal")
    };
    assert!((m1.wn_rad_s / 1597.1 - 1.0).abs() < 0.01 && (m2.wn_rad_s / 5934.1 - 1.0).abs() < 0.01);
}
