//! The two arms of one gripper differ (issue #17): each may have its own design (model, PPF,
//! HAC, RST, feedforward) beside the shared one, and the simulated plant its own truth
//! (static gain, modes, damping, sensor scale). Checked per arm, named per arm.

use microgrip_config::{Config, EMBEDDED_SIM_RON, Spec};
use microgrip_control::models::Dynamics;
use microgrip_plant_sim::gripper::GripperPlant;

/// The right arm 10 % stiffer in gain than the left (the shared design's) and its modes 5 %
/// higher: a design of its own with alpha0 x1.1 and the paper's modes x1.05, and loop gains
/// scaled back so that its loops are the shared ones' (PPF g alpha0 and HAC gain alpha0
/// unchanged). Its hysteresis model scales with it (eq. 6 is linear in (w, a, b)).
const RIGHT_DESIGN: &str = r#"
        right: Some((
            alpha0_um_v: 0.0704,
            alpha_e_um_v: 0.0134,
            dynamics: DYNAMICS,
            ppf: (gain: 4.2727, wf_rad_s: 2258.0, zeta: 0.5),
            hac: (gain_per_s: 2171.8, lead_s: 0.00012, lag_s: 0.00024),
            rst: (tc_ms: 3.47, tf_ms: 1000000.0),
            feedforward: FEEDFORWARD,
        )),
"#;

/// The right arm's truth: 10 % more static gain, the modes of its design, a sensor 5 % off.
const RIGHT_TRUTH: &str = r#"
            right: Some((
                gain_scale: 1.1,
                mode_frequency_scales: (1.05, 1.05),
                mode_damping_scales: (1.0, 1.0),
                sensor_scale: 1.05,
            )),
"#;

/// sim.ron's shared feedforward, with the hysteresis model scaled by `k`.
fn feedforward(k: f64) -> String {
    let start = EMBEDDED_SIM_RON.find("feedforward: Some((").unwrap() + "feedforward: ".len();
    let end =
        start + EMBEDDED_SIM_RON[start..].find("\n        )),").unwrap() + "\n        ))".len();
    let f = &EMBEDDED_SIM_RON[start..end];
    let shared = "Coleman(a_um_v: 0.9998, b_um_v: 0.0635, alpha_per_v: 0.00028)";
    assert!(f.contains(shared), "fixture: {f}");
    f.replace(
        shared,
        &format!(
            "Coleman(a_um_v: {}, b_um_v: {}, alpha_per_v: 0.00028)",
            0.9998 * k,
            0.0635 * k
        ),
    )
}

/// sim.ron with `design` inserted at the end of the controller section and `truth` at the
/// end of the simulated plant.
fn config(design: &str, truth: &str) -> String {
    let mut text = EMBEDDED_SIM_RON.to_string();
    let controller_end = text
        .find("\n    ),\n    ipc:")
        .expect("fixture: controller's end");
    text.insert_str(controller_end, design.trim_end());
    let plant_end =
        text.find("object: None,").expect("fixture: plant's object") + "object: None,".len();
    text.insert_str(plant_end, truth.trim_end());
    text
}

fn spec(text: &str) -> Spec {
    Config::from_ron(text, "per-arm.ron").unwrap_or_else(|e| panic!("{e}"))
}

fn error_of(text: &str) -> String {
    match Config::from_ron(text, "per-arm.ron") {
        Ok(_) => panic!("must be rejected"),
        Err(e) => e.to_string(),
    }
}

/// The paper's modes (eq. 4, Table I) with their frequencies times `k`, as RON.
fn paper_modes_scaled(k: f64) -> String {
    let [m1, m2] = microgrip_control::models::modal_terms();
    format!(
        "Modal([(gain: {}, wn_rad_s: {}, zeta: {}), (gain: {}, wn_rad_s: {}, zeta: {})])",
        m1.gain,
        m1.wn_rad_s * k,
        m1.zeta,
        m2.gain,
        m2.wn_rad_s * k,
        m2.zeta
    )
}

fn right_design() -> String {
    RIGHT_DESIGN
        .replace("FEEDFORWARD", &feedforward(1.1))
        .replace("DYNAMICS", &paper_modes_scaled(1.05))
}

#[test]
fn an_arm_with_a_design_of_its_own_gets_its_own_controllers() {
    let s = spec(&config(&right_design(), RIGHT_TRUTH));
    let [left, right] = &s.controller.designs;
    assert_eq!(left.section, "controller");
    assert_eq!(right.section, "controller.right");
    assert_eq!(left.alpha0_um_v, 0.0640);
    assert_eq!(right.alpha0_um_v, 0.0704);
    assert_eq!(right.alpha_e_um_v, 0.0134);
    let Dynamics::Modal([m1, m2]) = right.dynamics else {
        panic!("{:?}", right.dynamics)
    };
    let [p1, p2] = microgrip_control::models::modal_terms();
    assert_eq!(m1.wn_rad_s, p1.wn_rad_s * 1.05);
    assert_eq!(m2.wn_rad_s, p2.wn_rad_s * 1.05);
    assert_eq!(
        left.dynamics,
        Dynamics::paper(microgrip_control::models::PlantVariant::Modal)
    );
    // The controllers the daemon builds are the arms' own.
    let [pl, pr] = &s.controller.arms;
    assert_eq!(pl.ppf.gain, 4.7);
    assert_eq!(pr.ppf.gain, 4.2727);
    assert_eq!(pr.hac.gain_per_s, 2171.8);
    assert_eq!(pr.alpha0_um_v, 0.0704);
    // The RST is designed on each arm's own model: another plant, another controller.
    assert_ne!(left.rst.s, right.rst.s);
    assert_eq!(
        pr.feedforward.as_ref().unwrap().hysteresis.unwrap().b_um_v,
        0.0635 * 1.1
    );
}

#[test]
fn an_arm_without_a_design_of_its_own_uses_the_shared_one() {
    let s = spec(&config("", ""));
    let [left, right] = &s.controller.designs;
    assert_eq!(right.section, "controller");
    assert_eq!(left.alpha0_um_v, right.alpha0_um_v);
    assert_eq!(left.rst.s, right.rst.s);
}

#[test]
fn each_arm_of_the_simulated_plant_has_its_own_truth() {
    let s = spec(&config(&right_design(), RIGHT_TRUTH));
    let plant = s.sim_plant().unwrap();
    let [l, r] = &plant.arms;
    assert_eq!(l.gain_scale, 1.0);
    assert!((r.gain_scale - 1.1).abs() < 1e-12);
    let sensor = s.gripper.arms[1].physics.sensor_v_per_um;
    assert!((r.sensor.v_per_um - 1.05 * sensor).abs() < 1e-12);
    assert_eq!(l.sensor.v_per_um, s.gripper.arms[0].physics.sensor_v_per_um);
    // The same DAC volts, held: the right arm deflects 10 % more, and its sensor reads 5 %
    // more volts per um on top.
    let mut g = GripperPlant::new(*plant);
    let mut reading = g.read();
    for _ in 0..20_000 {
        reading = g.exchange([1.0, 1.0]);
    }
    let (dl, dr) = (g.arm(0).true_deflection_um(), g.arm(1).true_deflection_um());
    assert!(dl > 1.0, "{dl} um");
    let gain_ratio = dr / dl;
    assert!(
        (gain_ratio - 1.1).abs() < 0.01,
        "deflection ratio {gain_ratio}"
    );
    let volts = |i: usize| reading[i].adc_v - s.gripper.arms[i].physics.sensor_offset_v;
    let sensed_ratio = volts(1) / volts(0);
    assert!(
        (sensed_ratio - 1.1 * 1.05 * sensor / s.gripper.arms[0].physics.sensor_v_per_um).abs()
            < 0.02,
        "sensed ratio {sensed_ratio}"
    );
}

#[test]
fn an_arms_modes_and_damping_of_its_own() {
    let truth = RIGHT_TRUTH
        .replace(
            "mode_frequency_scales: (1.05, 1.05)",
            "mode_frequency_scales: (1.05, 0.95)",
        )
        .replace(
            "mode_damping_scales: (1.0, 1.0)",
            "mode_damping_scales: (0.8, 1.25)",
        )
        .replace("gain_scale: 1.1", "gain_scale: 1.0");
    let s = spec(&config("", &truth));
    let plant = s.sim_plant().unwrap();
    let (Dynamics::Modal(l), Dynamics::Modal(r)) = (plant.arms[0].dynamics, plant.arms[1].dynamics)
    else {
        panic!("modal dynamics expected")
    };
    assert!((r[0].wn_rad_s / l[0].wn_rad_s - 1.05).abs() < 1e-12);
    assert!((r[1].wn_rad_s / l[1].wn_rad_s - 0.95).abs() < 1e-12);
    assert!((r[0].zeta / l[0].zeta - 0.8).abs() < 1e-12);
    assert!((r[1].zeta / l[1].zeta - 1.25).abs() < 1e-12);
}

#[test]
fn a_bad_field_of_an_arms_design_is_named_under_that_arm() {
    // g alpha >= 1 over the right arm's whole static-gain range.
    let bad = right_design().replace("ppf: (gain: 4.2727,", "ppf: (gain: 20.0,");
    let e = error_of(&config(&bad, RIGHT_TRUTH));
    assert!(e.contains("controller.right.ppf.gain"), "{e}");
    let bad = right_design().replace("alpha_e_um_v: 0.0134,", "alpha_e_um_v: 0.09,");
    let e = error_of(&config(&bad, RIGHT_TRUTH));
    assert!(e.contains("controller.right.alpha_e_um_v"), "{e}");
}

#[test]
fn the_arms_must_agree_on_having_a_feedforward() {
    let none = right_design().replace(&feedforward(1.1), "None");
    let e = error_of(&config(&none, RIGHT_TRUTH));
    assert!(
        e.contains("controller.right.feedforward") && e.contains("shapes both arms or neither"),
        "{e}"
    );
}

#[test]
fn the_shared_design_must_hold_an_arm_whose_truth_departs_from_it() {
    // No design of its own for the right arm, whose truth is 60 % stiffer: the shared loops
    // do not hold it, and the message says which arm and which truth.
    let truth = RIGHT_TRUTH.replace("gain_scale: 1.1", "gain_scale: 1.6");
    let e = error_of(&config("", &truth));
    assert!(e.contains("right arm"), "{e}");
    // With a design of its own that fits it, it validates.
    let design = right_design()
        .replace("alpha0_um_v: 0.0704", "alpha0_um_v: 0.1024")
        .replace("alpha_e_um_v: 0.0134", "alpha_e_um_v: 0.0195")
        .replace("gain: 4.2727", "gain: 2.9375")
        .replace("gain_per_s: 2171.8", "gain_per_s: 1493.1")
        .replace(&feedforward(1.1), &feedforward(1.6));
    let s = spec(&config(&design, &truth));
    assert_eq!(s.controller.designs[1].alpha0_um_v, 0.1024);
}

#[test]
fn an_arms_truth_is_range_checked_under_its_name() {
    let truth = RIGHT_TRUTH.replace("sensor_scale: 1.05", "sensor_scale: 3.0");
    let e = error_of(&config("", &truth));
    assert!(e.contains("backend.Sim.plant.right.sensor_scale"), "{e}");
    let truth = RIGHT_TRUTH.replace(
        "mode_damping_scales: (1.0, 1.0)",
        "mode_damping_scales: (1.0, NaN)",
    );
    assert!(Config::from_ron(&config("", &truth), "x.ron").is_err());
}
