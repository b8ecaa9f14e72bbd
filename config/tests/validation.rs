//! Every malformed or inconsistent config fails with the file, the field and the problem.

use microgrip_config::{Config, EMBEDDED_SIM_RON};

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
fn embedded_default_is_valid_and_matches_the_paper() {
    let c = Config::embedded_default();
    assert_eq!(c.tick_s, 50e-6);
    assert_eq!(c.start_mode.name(), "hac-lac");
    assert_eq!(c.ppf.gain, 4.7);
    assert_eq!(c.rst.order(), 9);
}

#[test]
fn shipped_files_are_valid() {
    for f in ["sim.ron"] {
        let path = format!("{}/{f}", env!("CARGO_MANIFEST_DIR"));
        Config::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
    }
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
        e.contains("test.ron") && e.contains("field `rate_hz`") && e.contains("line 5"),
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
            "arms.left.max_v",
        ),
        (
            "slew_v_per_s: 50000.0,",
            "slew_v_per_s: -1.0,",
            "arms.left.slew_v_per_s",
        ),
        (
            "plant: \"modal\",",
            "plant: \"modall\",",
            "backend.Sim.plant",
        ),
        (
            "coleman: \"default\",",
            "coleman: \"sideways\",",
            "backend.Sim.coleman",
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
            "backend.Sim.object.stiffness_n_per_um",
        ),
        (
            "alpha_e_um_v: 0.0122,",
            "alpha_e_um_v: 0.5,",
            "controller.alpha_e_um_v",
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
