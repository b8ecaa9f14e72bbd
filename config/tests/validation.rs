//! Every malformed or inconsistent config fails with the file, the field and the problem; the
//! shipped files are valid; the paper's values in sim.ron are those of control/src/paper.rs.

use microgrip_config::{BackendSpec, Config, EMBEDDED_SIM_RON};
use microgrip_control::models::{Dynamics, PlantVariant};
use microgrip_control::paper;

fn with(from: &str, to: &str) -> String {
    assert!(
        EMBEDDED_SIM_RON.contains(from),
        "fixture: {from:?} not in sim.ron"
    );
    EMBEDDED_SIM_RON.replacen(from, to, 1)
}

fn error_of(text: &str) -> String {
    match Config::from_ron(text, "test.ron") {
        Ok(_) => panic!("must be rejected"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn embedded_default_is_valid() {
    let c = Config::embedded_default();
    assert_eq!(c.tick_s(), 50e-6);
    assert_eq!(c.controller.start_mode.name(), "hac-lac");
    assert_eq!(c.controller.designs[0].rst.order(), 9);
    assert_eq!(c.controller.designs[1].rst.order(), 9);
    assert_eq!(c.backend.name(), "sim");
    assert_eq!(c.safety.stop_ramp_ticks, 4000);
}

#[test]
fn the_paper_values_in_sim_ron_are_those_of_paper_rs() {
    let c = Config::embedded_default();
    // Both arms share the paper's design in sim.ron.
    for k in &c.controller.designs {
        assert_eq!(k.section, "controller");
        assert_eq!(k.alpha0_um_v, paper::ALPHA0_UM_V, "section IV.C");
        assert_eq!(k.alpha_e_um_v, paper::ALPHA_E_UM_V, "section IV.C");
        assert_eq!(
            (k.ppf.gain, k.ppf.wf_rad_s, k.ppf.zeta),
            (paper::PPF_GAIN, paper::PPF_WF_RAD_S, paper::PPF_ZETA),
            "eq (13)"
        );
        assert_eq!(
            (k.hac.gain_per_s, k.hac.lead_s, k.hac.lag_s),
            (paper::HAC_GAIN_PER_S, paper::HAC_LEAD_S, paper::HAC_LAG_S),
            "eq (16)"
        );
        assert_eq!(
            k.dynamics,
            Dynamics::paper(PlantVariant::Modal),
            "Table I, eq (4)"
        );
    }
    assert!(
        (c.config.controller.rst.tc_ms * 1e-3 - paper::RST_TC_S).abs() < 1e-15,
        "section VI"
    );
    assert_eq!(
        c.loop_.rate_hz as f64,
        paper::SAMPLE_RATE_HZ,
        "section III.A"
    );
    for a in &c.gripper.arms {
        assert_eq!(
            a.physics.amplifier_gain,
            paper::AMPLIFIER_GAIN,
            "section III.A"
        );
        assert_eq!(a.physics.amplifier_max_v, paper::PIEZO_VOLTAGE_MAX_V);
        assert_eq!(a.limits.max_v, paper::PIEZO_VOLTAGE_MAX_V);
    }
    let BackendSpec::Sim(p) = &c.backend else {
        panic!("sim")
    };
    assert_eq!(p.arms[0].dynamics, Dynamics::paper(PlantVariant::Modal));
    // The feedforward's hysteresis model: eq (6) with alpha per piezo volt (the x50 reading,
    // docs/paper-conventions.md).
    let h = c.controller.arms[0]
        .feedforward
        .as_ref()
        .and_then(|f| f.hysteresis)
        .expect("sim.ron compensates the hysteresis");
    assert_eq!(
        (h.a_um_v, h.b_um_v),
        (paper::COLEMAN_A_UM_V, paper::COLEMAN_B_UM_V),
        "eq (6)"
    );
    assert!(
        (h.alpha_per_v - paper::COLEMAN_ALPHA_PER_V / paper::AMPLIFIER_GAIN).abs() < 1e-18,
        "eq (6)"
    );
}

#[test]
fn shipped_files_are_valid() {
    for f in ["sim.ron", "hil.ron", "rig.ron"] {
        let path = format!("{}/{f}", env!("CARGO_MANIFEST_DIR"));
        let s = Config::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            s.backend.name(),
            if f == "sim.ron" { "sim" } else { "comedi" },
            "{f}"
        );
    }
    let rig = Config::from_file(&format!("{}/rig.ron", env!("CARGO_MANIFEST_DIR"))).unwrap();
    assert!(
        rig.loop_.require_realtime,
        "a real piezo requires real time"
    );
    let text = std::fs::read_to_string(format!("{}/card.ron", env!("CARGO_MANIFEST_DIR"))).unwrap();
    let card: microgrip_plant_sim::config::CardConfig = ron::from_str(&text).unwrap();
    card.validate().unwrap();
}

#[test]
fn unknown_field_is_named_with_its_position() {
    let e = error_of(&with("rate_hz: 20000,", "rate_hz: 20000, rate_khz: 20,"));
    assert!(e.contains("test.ron") && e.contains("rate_khz"), "{e}");
}

#[test]
fn missing_field_is_named() {
    let e = error_of(&with("        cpu: 1,\n", ""));
    assert!(e.contains("cpu"), "{e}");
}

#[test]
fn wrong_type_is_reported() {
    let e = error_of(&with("rate_hz: 20000,", "rate_hz: \"fast\","));
    assert!(
        e.contains("test.ron") && e.contains("field `rate_hz`") && e.contains("line 7"),
        "{e}"
    );
}

#[test]
fn out_of_range_values_name_field_and_unit() {
    let cases = [
        ("rate_hz: 20000,", "rate_hz: 5,", "loop.rate_hz"),
        (
            "sched_fifo_priority: 80,",
            "sched_fifo_priority: 120,",
            "loop.sched_fifo_priority",
        ),
        (
            "spin_margin_us: 25.0,",
            "spin_margin_us: 80.0,",
            "loop.spin_margin_us",
        ),
        (
            "\n            max_v: 100.0,",
            "\n            max_v: 150.0,",
            "gripper.left.max_v",
        ),
        (
            "slew_v_per_s: 50000.0,",
            "slew_v_per_s: -1.0,",
            "gripper.left.slew_v_per_s",
        ),
        (
            "dynamics: Paper(\"modal\"),\n            coleman",
            "dynamics: Paper(\"modall\"),\n            coleman",
            "backend.Sim.plant.dynamics",
        ),
        (
            "t5_ms: 2.5,",
            "t5_ms: 0.2,",
            "controller.feedforward.hac_lac.t5_ms",
        ),
        (
            "tracking: Inverse,",
            "tracking: Invert,",
            // A parse error names the field and its line and column.
            "tracking",
        ),
        (
            "min_zero_damping: 0.035,",
            "min_zero_damping: -0.1,",
            "controller.feedforward.rst.min_zero_damping",
        ),
        (
            "min_mode_damping: 0.03,",
            "min_mode_damping: 1.5,",
            "controller.feedforward.rst.min_mode_damping",
        ),
        (
            "b_um_v: 0.0635,",
            "b_um_v: -0.0635,",
            "controller.feedforward.hysteresis.b_um_v",
        ),
        (
            "coleman: \"default\",",
            "coleman: \"sideways\",",
            "backend.Sim.plant.coleman",
        ),
        (
            "start_mode: \"hac-lac\",",
            "start_mode: \"pid\",",
            "controller.start_mode",
        ),
        ("name: \"default\"", "name: \"has space\"", "ipc.name"),
        (
            "stale_sample_limit: 20,",
            "stale_sample_limit: 0,",
            "safety.stale_sample_limit",
        ),
        (
            "object: None,",
            "object: Some((width_um: 50.0, stiffness_n_per_um: 1.0)),",
            "backend.Sim.plant.object.stiffness_n_per_um",
        ),
        (
            "alpha_e_um_v: 0.0122,",
            "alpha_e_um_v: 0.5,",
            "controller.alpha_e_um_v",
        ),
        (
            "dac: (bits: 16, range_v: 10.0),",
            "dac: (bits: 16, range_v: 1.0),",
            "gripper.left.max_v",
        ),
        (
            "rest_gap_um: 100.0,",
            "rest_gap_um: -100.0,",
            "gripper.rest_gap_um",
        ),
    ];
    for (from, to, field) in cases {
        let e = error_of(&with(from, to));
        assert!(
            e.contains(&format!("field `{field}`")) && e.contains("test.ron"),
            "{to}: {e}"
        );
    }
}

#[test]
fn a_ppf_gain_unstable_over_the_alpha_range_is_rejected() {
    // g alpha0 = 0.96 < 1 but g (alpha0 + alphaE) > 1.
    let e = error_of(&with("ppf: (gain: 4.7,", "ppf: (gain: 15.0,"));
    assert!(e.contains("controller.ppf"), "{e}");
}

#[test]
fn nan_is_rejected() {
    let e = error_of(&with("wf_rad_s: 2258.0", "wf_rad_s: NaN"));
    assert!(e.contains("controller.ppf"), "{e}");
}

#[test]
fn unreadable_file_names_the_file() {
    let e = Config::from_file("/nonexistent/x.ron")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("/nonexistent/x.ron") && e.contains("cannot read"),
        "{e}"
    );
}

#[test]
fn a_config_of_the_old_layout_says_what_moved_where() {
    let old = include_str!("legacy-sim.ron");
    let e = error_of(old);
    for moved in [
        "gripper.left",
        "gripper.rest_gap_um",
        "backend.Sim.plant",
        "backend.Sim.dac",
        "controller.dynamics",
    ] {
        assert!(e.contains(moved), "{moved}: {e}");
    }
}

#[test]
fn a_comedi_backend_is_validated_before_any_device_is_opened() {
    let hil = std::fs::read_to_string(format!("{}/hil.ron", env!("CARGO_MANIFEST_DIR"))).unwrap();
    let bad = [
        (
            "device: \"/dev/comedi0\"",
            "device: \"comedi0\"",
            "backend.Comedi.device",
        ),
        (
            "right_channel: 1, range: Volts(-10.0, 10.0)",
            "right_channel: 0, range: Volts(-10.0, 10.0)",
            "backend.Comedi.analog_input.right_channel",
        ),
        (
            "range: Volts(-2.0, 2.0)",
            "range: Volts(2.0, -2.0)",
            "backend.Comedi.analog_output.range",
        ),
    ];
    for (from, to, field) in bad {
        assert!(hil.contains(from), "fixture {from}");
        let e = error_of(&hil.replacen(from, to, 1));
        assert!(e.contains(&format!("field `{field}`")), "{to}: {e}");
    }
}

#[test]
fn configs_that_validated_before_but_must_not_are_refused_with_the_field_and_the_range() {
    let cases = [
        (
            "stop_ramp_ms: 200.0,",
            "stop_ramp_ms: 1e300,",
            "safety.stop_ramp_ms",
            "1e300",
        ),
        (
            "rst: (tc_ms: 3.47,",
            "rst: (tc_ms: 1e-9,",
            "controller.rst.tc_ms",
            "outside",
        ),
        // 1 us is in range, but the loop it designs has no margin at all.
        (
            "rst: (tc_ms: 3.47,",
            "rst: (tc_ms: 0.001,",
            "controller.rst",
            "RST loop",
        ),
        ("cpu: 1,", "cpu: 99,", "loop.cpu", "not available"),
        (
            "sensor_min_v: -9.9,",
            "sensor_min_v: 9.9,",
            "safety.sensor_max_v",
            "above sensor_min_v",
        ),
        (
            "sensor_v_per_um: 0.5,",
            "sensor_v_per_um: 1e-300,",
            "gripper.left.sensor_v_per_um",
            "outside",
        ),
        (
            "max_speed_um_s: 10000.0,",
            "max_speed_um_s: 1e-300,",
            "controller.max_speed_um_s",
            "outside",
        ),
        (
            "max_speed_um_s: 10000.0,",
            "max_speed_um_s: 1e308,",
            "controller.max_speed_um_s",
            "outside",
        ),
        (
            "slew_v_per_s: 50000.0,",
            "slew_v_per_s: 1e-300,",
            "gripper.left.slew_v_per_s",
            "outside",
        ),
        (
            "slew_v_per_s: 50000.0,",
            "slew_v_per_s: 1e308,",
            "gripper.left.slew_v_per_s",
            "outside",
        ),
        // Slow enough to be in range, too slow for the 200 ms stop ramp to reach 0 V.
        (
            "slew_v_per_s: 50000.0,",
            "slew_v_per_s: 100.0,",
            "gripper.left.slew_v_per_s",
            "stop_ramp_ms",
        ),
        (
            "saturation_limit_ms: 100.0,",
            "saturation_limit_ms: 2.0,",
            "safety.saturation_limit_ms",
            "full swing",
        ),
        (
            "bumpless_fade_ms: 20.0,",
            "bumpless_fade_ms: 1e308,",
            "controller.bumpless_fade_ms",
            "outside",
        ),
        (
            "stroke_margin_um: 1.0,",
            "stroke_margin_um: -1.0,",
            "safety.stroke_margin_um",
            "outside",
        ),
        (
            "hac: (gain_per_s: 2389.0,",
            "hac: (gain_per_s: 30000.0,",
            "controller.hac",
            "HAC/LAC loop",
        ),
    ];
    for (from, to, field, says) in cases {
        let e = error_of(&with(from, to));
        assert!(
            e.contains(&format!("field `{field}`")) && e.contains(says),
            "{to}: want {field} and {says:?}: {e}"
        );
        assert!(e.len() < 400, "{to}: a bounded message: {e}");
    }
}

#[test]
fn a_huge_bad_value_is_quoted_as_a_bounded_prefix() {
    let huge = "x".repeat(40_000_000);
    for (from, to, field) in [
        ("name: \"default\"", format!("name: \"{huge}\""), "ipc.name"),
        (
            "start_mode: \"hac-lac\",",
            format!("start_mode: \"{huge}\","),
            "controller.start_mode",
        ),
        (
            "coleman: \"default\",",
            format!("coleman: \"{huge}\","),
            "backend.Sim.plant.coleman",
        ),
    ] {
        let e = error_of(&with(from, &to));
        assert!(e.contains(field), "{e:.300}");
        assert!(e.len() < 400, "{} bytes: {e:.300}", e.len());
        assert!(e.contains("40000000 characters"), "{e:.300}");
    }
}

#[test]
fn the_stop_ramp_fits_inside_the_units_stop_timeout() {
    let unit = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/microgripd.service"))
        .unwrap();
    let timeout_s: f64 = unit
        .lines()
        .find_map(|l| l.strip_prefix("TimeoutStopSec="))
        .and_then(|v| v.trim().parse().ok())
        .expect("TimeoutStopSec in the unit");
    assert!(
        microgrip_config::MAX_STOP_RAMP_MS * 1e-3 * 2.0 <= timeout_s,
        "the longest ramp ({} ms) must end well inside TimeoutStopSec={timeout_s}",
        microgrip_config::MAX_STOP_RAMP_MS
    );
    let e = error_of(&with("stop_ramp_ms: 200.0,", "stop_ramp_ms: 6000.0,"));
    assert!(
        e.contains("safety.stop_ramp_ms") && e.contains("stop timeout"),
        "{e}"
    );
}

#[test]
fn controllers_must_hold_the_simulated_plant_not_only_their_model() {
    // The design model is unchanged; the simulated truth has twice its static gain.
    let e = error_of(&with("gain_scale: 1.0,", "gain_scale: 2.0,"));
    assert!(
        e.contains("field `backend.Sim.plant`")
            && e.contains("controller.ppf")
            && e.contains("gain_scale 2"),
        "{e}"
    );
    // 1.5 times the gain at twice the frequencies: the loops hold it. The feedforward, open
    // loop, does not: a shaped full-stroke move overshoots past the stroke fault's envelope.
    let text = EMBEDDED_SIM_RON
        .replacen("gain_scale: 1.0,", "gain_scale: 1.5,", 1)
        .replacen("frequency_scale: 1.0,", "frequency_scale: 2.0,", 1);
    let e = Config::from_ron(&text, "test.ron").unwrap_err().to_string();
    assert!(
        e.contains("field `controller.feedforward.")
            && e.contains("gain_scale 1.5")
            && e.contains("outside the stroke's envelope"),
        "{e}"
    );
    assert!(Config::from_ron(&without_feedforward(&text), "test.ron").is_ok());
    // The issue #11 perturbations fit: +-10 % gain, +-5 % modes (a weaker arm with a
    // narrower stroke: it holds less after any history, as tests/feedforward.rs runs it).
    for (gain, modes) in [
        (1.1, 1.0),
        (0.95, 1.0),
        (0.9, 1.0),
        (1.0, 1.05),
        (1.0, 0.95),
    ] {
        let mut text = EMBEDDED_SIM_RON
            .replacen("gain_scale: 1.0,", &format!("gain_scale: {gain},"), 1)
            .replacen(
                "frequency_scale: 1.0,",
                &format!("frequency_scale: {modes},"),
                1,
            );
        if gain < 1.0 {
            text = text
                .replace("min_deflection_um: -5.0,", "min_deflection_um: -4.5,")
                .replace("max_deflection_um: 5.0,", "max_deflection_um: 4.5,");
        }
        if let Err(e) = Config::from_ron(&text, "test.ron") {
            panic!("gain {gain}, modes {modes}: {e}");
        }
    }
}

/// `text` with its `controller.feedforward` removed (so `None`).
fn without_feedforward(text: &str) -> String {
    let start = text.find("        feedforward: Some((").unwrap();
    let end = start + text[start..].find("        )),\n").unwrap() + "        )),\n".len();
    format!("{}{}", &text[..start], &text[end..])
}

#[test]
fn a_stroke_out_of_reach_of_the_voltage_limits_is_rejected() {
    // On the controllers' hysteresis model, +6 um takes 109 V on the branch up from a
    // reversal at -100 V (about 100 V after -6 um, 81 V on a fresh piezo's first move): the
    // edge cannot be held after every history (issue #21: `open 112; open 100; open 88`
    // saturated). The message gives the voltage and the stroke that fits.
    let e = error_of(&with("max_deflection_um: 5.0,", "max_deflection_um: 6.0,"));
    assert!(
        e.contains("field `gripper.left.max_deflection_um`")
            && e.contains("controller.feedforward.hysteresis")
            && e.contains("109.1 V")
            && e.contains("the edges that can be held are -5.17 to 5.17 um"),
        "{e}"
    );
    // Without a hysteresis model, the quadrilateral's lowest static gain: 0.0518 um/V x 100 V.
    let e = error_of(&without_feedforward(&with(
        "max_deflection_um: 5.0,",
        "max_deflection_um: 5.5,",
    )));
    assert!(
        e.contains("field `gripper.left.max_deflection_um`") && e.contains("0.0518 um/V"),
        "{e}"
    );
    // The model holds 5 um; the simulated arm at 0.95 of its gain does not.
    let e = error_of(&with("gain_scale: 1.0,", "gain_scale: 0.95,"));
    assert!(
        e.contains("field `backend.Sim.plant`")
            && e.contains("the simulated plant's hysteresis")
            && e.contains("max_deflection_um"),
        "{e}"
    );
}

#[test]
fn a_sensor_that_cannot_show_the_stroke_with_its_margin_is_rejected() {
    // 1.75 V/um x 6 um (the stroke and its margin) = 10.5 V, beyond the 9.9 V sensor range:
    // the stroke fault could never fire before the sensor saturates.
    let e = error_of(&with("sensor_v_per_um: 0.5,", "sensor_v_per_um: 1.75,"));
    assert!(
        e.contains("field `gripper.left.sensor_v_per_um`") && e.contains("10.500 V"),
        "{e}"
    );
}
