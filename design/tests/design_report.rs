//! The design report reproduces `docs/paper-conventions.md` (continuous, alpha0,
//! default plant), and the discretized loop agrees with the continuous one.

use microgrip_control::models::PlantVariant;
use microgrip_design::design::{DesignSetup, Report, report};
use std::process::Command;
use std::sync::OnceLock;

fn default_report() -> &'static Report {
    static R: OnceLock<Report> = OnceLock::new();
    R.get_or_init(|| report(&DesignSetup::default()).expect("report"))
}

fn near(what: &str, got: f64, want: f64, tol: f64) {
    assert!(
        (got - want).abs() <= tol,
        "{what}: got {got}, want {want} +- {tol}"
    );
}

#[test]
fn hac_lac_margins_match_the_conventions() {
    let h = &default_report().hac_lac.closed_loop;
    // The note rounds 16.6353 (modal) to 16.63; the N_c form gives 16.626 (test below).
    near("GM dB", h.gain_margin_db.unwrap(), 16.63, 0.006);
    near(
        "phase crossover",
        h.phase_crossover_rad_s.unwrap(),
        1521.0,
        1.0,
    );
    near("PM deg", h.phase_margin_deg.unwrap(), 78.60, 0.005);
    near(
        "gain crossover",
        h.gain_crossover_rad_s.unwrap(),
        217.55,
        0.005,
    );
    near("t5 ms", h.t5_ms.unwrap(), 11.5, 0.05);
    near(
        "open-loop t5 ms",
        default_report().hac_lac.open_loop_t5_ms.unwrap(),
        29.8,
        0.05,
    );
    assert!(h.stable);
    // Every crossing is listed; the headline is the smallest |GM|.
    assert!(h.phase_crossings.len() >= 2);
    assert!(
        h.phase_crossings
            .iter()
            .all(|c| c.margin.abs() >= h.gain_margin_db.unwrap().abs())
    );
}

#[test]
fn corrected_numerator_form_agrees() {
    let r = report(&DesignSetup::default().with_variant(PlantVariant::NCorrected)).unwrap();
    near(
        "GM dB (N_c)",
        r.hac_lac.closed_loop.gain_margin_db.unwrap(),
        16.63,
        0.005,
    );
    near(
        "PM deg (N_c)",
        r.hac_lac.closed_loop.phase_margin_deg.unwrap(),
        78.60,
        0.005,
    );
}

#[test]
fn ppf_damping_of_the_structural_modes() {
    let p = &default_report().ppf;
    assert!(p.stable);
    near(
        "mode 1 zeta %",
        p.structural_modes[0].zeta * 100.0,
        3.66,
        0.005,
    );
    near(
        "mode 2 zeta %",
        p.structural_modes[1].zeta * 100.0,
        1.15,
        0.005,
    );
    near("mode 2 wn", p.structural_modes[1].wn_rad_s, 5870.0, 1.0);
    near(
        "PPF stability limit alpha",
        p.stable_up_to_alpha_um_v,
        0.128,
        0.0005,
    );
}

#[test]
fn alpha_sweep_stays_stable() {
    let s = &default_report().hac_lac_alpha_sweep;
    assert!(s.len() >= 3);
    let alphas: Vec<f64> = s.iter().map(|p| p.alpha_um_v).collect();
    near("alpha min", alphas[0], 0.0640 - 0.0122, 1e-12);
    near("alpha max", alphas[2], 0.0640 + 0.0122, 1e-12);
    assert!(
        s.iter()
            .all(|p| p.closed_loop.stable && p.closed_loop.gain_margin_db.unwrap() > 6.0)
    );
}

#[test]
fn discrete_loop_agrees_with_continuous() {
    let r = default_report();
    let (c, d) = (&r.hac_lac.closed_loop, &r.discrete.hac_lac.closed_loop);
    assert_eq!(r.discrete.rate_hz, 20_000.0);
    assert!(d.stable);
    near(
        "discrete GM",
        d.gain_margin_db.unwrap(),
        c.gain_margin_db.unwrap(),
        0.3,
    );
    near(
        "discrete PM",
        d.phase_margin_deg.unwrap(),
        c.phase_margin_deg.unwrap(),
        1.0,
    );
    near("discrete t5", d.t5_ms.unwrap(), c.t5_ms.unwrap(), 0.5);
    let (c, d) = (&r.rst.closed_loop, &r.discrete.rst.closed_loop);
    assert!(d.stable);
    near(
        "discrete RST GM",
        d.gain_margin_db.unwrap(),
        c.gain_margin_db.unwrap(),
        0.3,
    );
    near(
        "discrete RST PM",
        d.phase_margin_deg.unwrap(),
        c.phase_margin_deg.unwrap(),
        1.0,
    );
    near("discrete RST t5", d.t5_ms.unwrap(), c.t5_ms.unwrap(), 0.5);
}

#[test]
fn rst_settles_in_about_11_ms_with_the_conventions_margins() {
    let r = &default_report().rst;
    assert_eq!(r.order, 9);
    assert!(r.closed_loop.stable);
    near("RST t5 ms", r.closed_loop.t5_ms.unwrap(), 11.0, 1.0);
    near(
        "RST GM dB",
        r.closed_loop.gain_margin_db.unwrap(),
        20.0,
        1.0,
    );
    near(
        "RST PM deg",
        r.closed_loop.phase_margin_deg.unwrap(),
        82.0,
        1.0,
    );
    assert!(r.bezout_residual < 1e-10, "{}", r.bezout_residual);
}

#[test]
fn hysteresis_quadrilateral_matches_the_default_reading() {
    let h = &default_report().hysteresis;
    near("alpha0", h.alpha0_um_v, 0.0637, 0.00005);
    near("alphaE", h.alpha_e_um_v, 0.0131, 0.00005);
    near("stroke", h.stroke_um, 6.37, 0.005);
}

#[test]
fn plant_section_of_the_report() {
    let p = &default_report().plant;
    near("antiresonance", p.antiresonance_rad_s, 1685.0, 1.0);
    near(
        "filter attenuation",
        p.filter_attenuation_10khz_db,
        78.1,
        0.05,
    );
    // The modes of the modal form are Table I by construction; those of eq (5)'s printed
    // M(s) are not: its roots must agree with Table I to the printed precision.
    let p = &report(&DesignSetup::default().with_variant(PlantVariant::NCorrected))
        .unwrap()
        .plant;
    near("eq 5 mode 1", p.modes[0].wn_rad_s, 1597.1, 2.0);
    near("eq 5 mode 1 zeta", p.modes[0].zeta, 0.0197, 0.0005);
    near("eq 5 mode 2", p.modes[1].wn_rad_s, 5934.1, 5.0);
    near("eq 5 mode 2 zeta", p.modes[1].zeta, 0.0212, 0.0005);
}

fn design_tool(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_microgrip-design"))
        .args(args)
        .output()
        .expect("run microgrip-design")
}

#[test]
fn json_report_from_the_binary_has_the_keys_with_units() {
    let out = design_tool(&["report", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    for path in [
        "/plant/modes/0/wn_rad_s",
        "/plant/modes/0/zeta",
        "/plant/antiresonance_rad_s",
        "/plant/filter_attenuation_10khz_db",
        "/ppf/structural_modes/1/wn_rad_s",
        "/ppf/stable",
        "/hac_lac/gain_margin_db",
        "/hac_lac/phase_crossover_rad_s",
        "/hac_lac/phase_margin_deg",
        "/hac_lac/gain_crossover_rad_s",
        "/hac_lac/t5_ms",
        "/hac_lac/open_loop_t5_ms",
        "/hac_lac/stable",
        "/hac_lac_alpha_sweep/2/alpha_um_v",
        "/hac_lac_alpha_sweep/0/gain_margin_db",
        "/rst/tc_ms",
        "/rst/tf_ms",
        "/rst/order",
        "/rst/gain_margin_db",
        "/rst/phase_margin_deg",
        "/rst/gain_crossover_rad_s",
        "/rst/t5_ms",
        "/rst/stable",
        "/rst/bezout_residual",
        "/discrete/rate_hz",
        "/discrete/hac_lac/gain_margin_db",
        "/discrete/rst/t5_ms",
        "/hysteresis/amplitude_v",
        "/hysteresis/frequency_hz",
        "/hysteresis/alpha_max_um_v",
        "/hysteresis/alpha_min_um_v",
        "/hysteresis/alpha0_um_v",
        "/hysteresis/alpha_e_um_v",
    ] {
        assert!(v.pointer(path).is_some(), "missing {path}");
    }
    near(
        "json GM",
        v.pointer("/hac_lac/gain_margin_db")
            .unwrap()
            .as_f64()
            .unwrap(),
        16.63,
        0.006,
    );
}

#[test]
fn options_change_the_model_and_bad_options_are_refused() {
    let out = design_tool(&[
        "report",
        "--json",
        "--plant",
        "eq5-printed",
        "--coleman",
        "as-printed",
        "--rst-tc-ms",
        "5",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let anti = v
        .pointer("/plant/antiresonance_rad_s")
        .unwrap()
        .as_f64()
        .unwrap();
    near("misprinted antiresonance", anti, 6661.0, 1.0);
    let a0 = v
        .pointer("/hysteresis/alpha0_um_v")
        .unwrap()
        .as_f64()
        .unwrap();
    assert!(a0 > 0.2, "as printed, the loop is far too large: {a0}");
    assert_eq!(v.pointer("/rst/tc_ms").unwrap().as_f64().unwrap(), 5.0);
    for bad in [
        &["report", "--plant", "nope"][..],
        &["report", "--rst-tc-ms", "-1"],
        &["frobnicate"],
        &["report", "--bogus"],
    ] {
        let out = design_tool(bad);
        assert_eq!(out.status.code(), Some(2), "{bad:?}");
        assert!(!out.stderr.is_empty());
    }
}

#[test]
fn config_file_option_reads_a_microgripd_config() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/sim.ron");
    let out = design_tool(&["report", "--json", "--config", path]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bad = design_tool(&["report", "--config", "/nonexistent.ron"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("/nonexistent.ron"));
}

#[test]
fn plot_writes_the_figures() {
    let dir = std::env::temp_dir().join(format!("microgrip-plots-{}", std::process::id()));
    let out = design_tool(&["plot", "--out", dir.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let read = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap();
    for f in [
        "bode.svg",
        "ppf_root_locus.svg",
        "steps.svg",
        "feedforward_steps.svg",
        "hysteresis.svg",
    ] {
        let text = read(f);
        assert!(
            text.starts_with("<svg") && (text.contains("<path") || text.contains("<circle")),
            "{f}"
        );
    }
    // What a control engineer reads them for (issue #23): the Bode diagram is one figure
    // with the loop's crossovers and margins, the loop's magnitude without a unit; the
    // locus marks its open-loop poles and zeros on an s-plane in rad/s; the steps show the
    // reference and the +-5 % band and say which step convention they use.
    let bode = read("bode.svg");
    assert!(bode.contains("margin 78.6 deg"), "the paper's PM, marked");
    assert!(bode.contains("margin 16.6 dB"), "the paper's GM, marked");
    assert!(bode.contains("|L| (dB, no unit)") && bode.contains("dB re 1 um/V"));
    assert!(!bode.contains("(dB, um/V)"));
    let locus = read("ppf_root_locus.svg");
    assert!(locus.contains("open-loop poles (g = 0)") && locus.contains("open-loop zeros"));
    assert!(locus.contains("Re s (rad/s)") && locus.contains("Im s (rad/s)"));
    assert!(
        locus.contains("clip-path"),
        "branches off the plot are clipped"
    );
    for f in ["steps.svg", "feedforward_steps.svg"] {
        let t = read(f);
        assert!(t.contains("reference"), "{f}: no reference trace");
        assert!(t.contains("+-5 % of the step"), "{f}: no settling band");
        assert!(
            t.contains("step of each arm&apos;s deflection")
                || t.contains("step of each arm's deflection"),
            "{f}"
        );
    }
    // Eight feedforward curves, eight colours (solid and dashed by mode).
    let ff = read("feedforward_steps.svg");
    let strokes: std::collections::HashSet<(String, bool)> = ff
        .lines()
        .filter(|l| l.starts_with("<path") && l.contains("stroke-width=\"1.6\""))
        .map(|l| {
            let c = l
                .split("stroke=\"")
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap();
            (c.to_string(), l.contains("dasharray"))
        })
        .collect();
    assert_eq!(
        strokes.len(),
        9,
        "8 cases and the reference, each its own style: {strokes:?}"
    );
    let _ = std::fs::remove_dir_all(dir);
}
