//! The identification procedure, run through the daemon's backend interface against the
//! simulated plant, recovers what the plant was configured with.

use microgrip::identify::{Calibration, identify_hysteresis, identify_modes};
use microgrip_config::Config;
use microgripd::backend::sim::SimBackend;

#[test]
fn hysteresis_identification_through_the_backend() {
    let cfg = Config::embedded_default();
    let cal = Calibration::of(&cfg, 0);
    let mut b = SimBackend::new(cfg.plant);
    let q = identify_hysteresis(&mut b, &cal, cfg.tick_s, 100.0, 0.5).unwrap();
    // Same as the static analysis of the report (0.0637, 0.0131) within sensor effects.
    assert!((q.alpha0_um_v - 0.0637).abs() < 0.0005, "{q:?}");
    assert!((q.alpha_e_um_v - 0.0131).abs() < 0.0005, "{q:?}");
}

#[test]
fn swept_sine_finds_both_modes() {
    let cfg = Config::embedded_default();
    let cal = Calibration::of(&cfg, 0);
    let mut b = SimBackend::new(cfg.plant);
    let m = identify_modes(&mut b, &cal, cfg.tick_s, 2.0).unwrap();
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
}
