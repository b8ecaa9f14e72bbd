use microgrip_control::Complex;
use microgrip_control::analysis::*;
use microgrip_control::bezout::design_rst;
use microgrip_control::models::*;
use microgrip_control::paper;
fn main() {
    let v: PlantVariant = std::env::var("V")
        .unwrap_or("modal".into())
        .parse()
        .unwrap();
    let a0 = paper::ALPHA0_UM_V;
    let ppf = PpfParams::default();
    let hac = HacParams::default();
    let g = plant_tf(a0, v);
    let k = ppf.tf();
    let h = hac.tf();
    let l = |w: f64| {
        let gg = g.freq(w);
        let gd = gg / (Complex::new(1.0, 0.0) - k.freq(w) * gg);
        h.freq(w) * gd
    };
    let m = margins(l, 1.0, 1e5, 20000);
    println!("{:?}", m);
    let gd = damped_plant_ss(a0, v, &ppf).unwrap();
    for md in oscillatory_modes(&gd.poles()) {
        println!("mode {:?}", md);
    }
    let cl = hac_lac_closed_loop_ss(a0, v, &ppf, &hac).unwrap();
    let r = step_response(&cl, 1e-5, 0.1);
    println!("t5 {:?}", step_metrics(&r, 1.0));
    let r = step_response(&plant_ss(a0, v), 1e-5, 0.2);
    println!("ol t5 {:?}", step_metrics(&r, a0));
    for tf_s in [1e3, 1.0] {
        let rst = design_rst(&g.den, &g.num, 3.47e-3, tf_s, 5000.0).unwrap();
        println!("rst order {} resid {:e}", rst.order(), rst.bezout_residual);
        let lr = |w: f64| rst.feedback_tf(Complex::new(0.0, w)) * g.freq(w);
        let m = margins(lr, 1.0, 1e5, 20000);
        println!("rst {:?} {:?}", m.gain_margin_db, m.phase_margin_deg);
        // closed loop: plant with controller
        let c = rst.controller_ss();
        println!(
            "ctrl poles {:?}",
            c.poles()
                .iter()
                .map(|p| p.re)
                .fold(f64::NEG_INFINITY, f64::max)
        );
    }
}
