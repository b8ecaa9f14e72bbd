//! Checks against independent references: the runtime RST reproduces the continuous
//! controller it was designed as (numerical conditioning of the order-9 realization near
//! z = 1), and the root locus matches a closed form.

use microgrip_control::Complex;
use microgrip_control::analysis::root_locus;
use microgrip_control::bezout::design_rst;
use microgrip_control::models::{PlantVariant, plant_tf};
use microgrip_control::paper;
use microgrip_control::poly::Poly;
use microgrip_control::runtime::Design;
use microgrip_control::runtime::Rst;
use microgrip_control::ss::StateSpace;
use microgrip_control::tf::Tf;

#[test]
fn runtime_rst_reproduces_the_continuous_feedback_part() {
    let h = 1.0 / paper::SAMPLE_RATE_HZ;
    let g = plant_tf(paper::ALPHA0_UM_V, &PlantVariant::Modal.into());
    let design = design_rst(&g.den, &g.num, paper::RST_TC_S, 1e3, 5000.0).unwrap();
    // Frequencies with a whole number of samples per period, so that the correlation window
    // is exact and the integrator's constant offset does not leak into it.
    for period in [1257usize, 419, 126, 63, 21] {
        let w = 2.0 * std::f64::consts::PI / (period as f64 * h);
        // Drive y = sin(w t) with r = 0 through the runtime form; extract the fundamental of
        // u by correlation over whole periods after the transient. u = -(R/S) y.
        let mut rst = Rst::new(&design, h).unwrap();
        let settle = 20 * period.max(200);
        let n = 40 * period;
        let mut us = Vec::with_capacity(n);
        for k in 0..settle + n {
            let y = (w * k as f64 * h).sin();
            let u = rst.output(0.0, y);
            rst.advance(0.0, y);
            if k >= settle {
                us.push((k, u));
            }
        }
        let mean = us.iter().map(|(_, u)| u).sum::<f64>() / n as f64;
        let (mut re, mut im) = (0.0, 0.0);
        for (k, u) in &us {
            let t = *k as f64 * h;
            re += (u - mean) * (w * t).sin();
            im += (u - mean) * (w * t).cos();
        }
        let measured = Complex::new(2.0 * re / n as f64, 2.0 * im / n as f64);
        // Tustin maps s = jw to z = e^{j w_d h} with w = (2/h) tan(w_d h / 2): compare with
        // the continuous controller at the warped frequency.
        let w_c = 2.0 / h * (w * h / 2.0).tan();
        let want = -design.feedback_tf(Complex::new(0.0, w_c));
        let err = (measured - want).norm() / want.norm();
        eprintln!("w = {w:.0} rad/s: relative error {err:.1e}");
        assert!(
            err < 1e-9,
            "w = {w}: runtime {measured} vs continuous {want} (rel err {err:.2e})"
        );
    }
}

#[test]
fn root_locus_of_a_double_pole_loop_matches_the_closed_form() {
    // 1 / (s (s + 2)) under gain K: s^2 + 2 s + K = 0 -> s = -1 +- sqrt(1 - K).
    let g = StateSpace::from_tf(&Tf::new(
        Poly::constant(1.0),
        Poly::new(vec![0.0, 2.0, 1.0]),
    ))
    .unwrap();
    let gains = [0.5, 1.0, 5.0, 17.0];
    for (k, poles) in root_locus(&g, &StateSpace::gain(1.0), -1.0, &gains) {
        let d = Complex::new(1.0 - k, 0.0).sqrt();
        for want in [Complex::new(-1.0, 0.0) + d, Complex::new(-1.0, 0.0) - d] {
            assert!(
                poles.iter().any(|p| (p - want).norm() < 1e-6),
                "K = {k}: {want} not in {poles:?}"
            );
        }
    }
}
