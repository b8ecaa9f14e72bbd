//! Design of one arm's controller: [`ArmControllerDesign::new`] builds its parts (the PPF,
//! the HAC, the RST, the feedforwards) from [`ArmControllerParams`]; the controller that runs
//! them, its mode state machine and bumpless switching, is `microgrip-core`'s.

use crate::bezout::RstDesign;
use crate::error::{DesignError, require_positive};
use crate::feedforward::{Feedforward, FeedforwardDesign, FeedforwardParams, InvertedPlant};
use crate::hysteresis::HysteresisParams;
use crate::models::{Dynamics, HacParams, PpfParams};
use crate::runtime::{Design, Hac, OutputLimits, Ppf, Rst};
pub use microgrip_core::ModeTable;
pub use microgrip_core::arm::{
    ArmCommand, ArmController, ArmControllerParts, Mode, NoIntegralGuard, SHAPED_SLEW_FRACTION,
    TwoDofParts,
};

/// Everything needed to build an arm's controller.
#[derive(Clone, Debug)]
pub struct ArmControllerParams {
    pub tick_s: f64,
    /// Nominal static gain used by the feed-forward of the open-loop and PPF modes (um/V).
    pub alpha0_um_v: f64,
    pub ppf: PpfParams,
    pub hac: HacParams,
    pub rst: RstDesign,
    pub limits: OutputLimits,
    /// What keeps the modes without integral action (open loop, PPF) inside the stroke.
    pub guard: NoIntegralGuard,
    /// Time constant with which the bumpless offset of the modes without integral action
    /// (open loop, PPF) fades out (s).
    pub bumpless_fade_s: f64,
    /// The two-degree-of-freedom path (None: the modes track with their feedback alone).
    pub feedforward: Option<ArmFeedforwardParams>,
}

/// The feedforwards (`feedforward.rs`) of the modes that have one (HAC/LAC and RST), on the
/// design model.
#[derive(Clone, Debug)]
pub struct ArmFeedforwardParams {
    /// Per mode, its feedforward's design (`None`: that mode is not shaped).
    pub per_mode: ModeTable<Option<FeedforwardParams>>,
    /// The controllers' design model of D(s) (the feedforwards invert it).
    pub dynamics: Dynamics,
    /// The hysteresis both compensate (None: the linear inverse alone).
    pub hysteresis: Option<HysteresisParams>,
}

/// Design of an [`ArmController`].
pub trait ArmControllerDesign: Sized {
    fn new(p: &ArmControllerParams) -> Result<Self, DesignError>;
}

impl ArmControllerDesign for ArmController {
    fn new(p: &ArmControllerParams) -> Result<Self, DesignError> {
        require_positive("tick_s", p.tick_s)?;
        require_positive("alpha0_um_v", p.alpha0_um_v)?;
        require_positive("bumpless_fade_s", p.bumpless_fade_s)?;
        let ppf = Ppf::new(&p.ppf, p.tick_s)?;
        let g_alpha = p.ppf.gain * p.alpha0_um_v;
        if g_alpha >= 1.0 {
            return Err(DesignError::InvalidParameter {
                name: "ppf.gain",
                value: p.ppf.gain,
                reason: "g * alpha0 must be < 1 (static stability of the positive feedback)",
            });
        }
        let two_dof = match &p.feedforward {
            None => None,
            Some(f) => {
                let error_design = RstDesign {
                    t: p.rst.r.clone(),
                    ..p.rst.clone()
                };
                let plant = InvertedPlant::bare(p.alpha0_um_v, &f.dynamics)?;
                // (The hysteresis is validated where it is built, by the core.)
                Some(TwoDofParts {
                    feedforwards: f
                        .per_mode
                        .clone()
                        .try_map(|_, d| d.map(|d| Feedforward::new(&d, &plant)).transpose())?,
                    ppf_on_reference: Ppf::new(&p.ppf, p.tick_s)?,
                    rst_on_error: Rst::new(&error_design, p.tick_s)?,
                    hysteresis: f.hysteresis,
                })
            }
        };
        Ok(ArmController::from_parts(ArmControllerParts {
            tick_s: p.tick_s,
            ppf,
            hac: Hac::new(&p.hac, p.tick_s)?,
            rst: Rst::new(&p.rst, p.tick_s)?,
            limits: p.limits,
            guard: p.guard,
            open_loop_v_per_um: 1.0 / p.alpha0_um_v,
            ppf_ff_v_per_um: (1.0 - g_alpha) / p.alpha0_um_v,
            bias_decay: (-p.tick_s / p.bumpless_fade_s).exp(),
            two_dof,
        })?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arm::ArmFeedforwardParams;
    use crate::bezout::design_rst;
    use crate::models::{PlantVariant, plant_tf};
    use crate::paper;

    pub(crate) fn params() -> ArmControllerParams {
        let g = plant_tf(paper::ALPHA0_UM_V, &PlantVariant::Modal.into());
        let rst = design_rst(&g.den, &g.num, paper::RST_TC_S, 1e3, 5000.0).unwrap();
        ArmControllerParams {
            tick_s: 1.0 / paper::SAMPLE_RATE_HZ,
            alpha0_um_v: paper::ALPHA0_UM_V,
            ppf: PpfParams::default(),
            hac: HacParams::default(),
            rst,
            limits: OutputLimits::new(-100.0, 100.0, 2e5, 1.0 / paper::SAMPLE_RATE_HZ).unwrap(),
            guard: NoIntegralGuard {
                min_v: -100.0,
                max_v: 100.0,
                max_speed_um_s: f64::INFINITY,
            },
            bumpless_fade_s: 0.02,
            feedforward: None,
        }
    }

    #[test]
    fn mode_names_round_trip() {
        for m in Mode::ALL {
            assert_eq!(m.name().parse::<Mode>().unwrap(), m);
            assert_eq!(Mode::from_code(m as u8), Some(m));
        }
        assert!("hac".parse::<Mode>().is_err());
        assert_eq!(Mode::from_code(9), None);
    }

    #[test]
    fn off_ramps_to_zero_within_slew() {
        let mut c = ArmController::new(&params()).unwrap();
        c.switch_mode(Mode::OpenLoop, 0.0, 0.0);
        for _ in 0..1000 {
            c.step(3.0, 0.0);
        }
        let v0 = c.last_command_v();
        assert!((v0 - 3.0 / paper::ALPHA0_UM_V).abs() < 1e-6, "{v0}");
        c.stop(100);
        let mut prev = v0;
        for _ in 0..100 {
            let u = c.step(3.0, 0.0).command_v;
            assert!(u <= prev + 1e-12 && (prev - u) <= v0 / 100.0 + 1e-9);
            prev = u;
        }
        assert!(prev.abs() < 1e-9, "{prev}");
    }

    fn with_feedforward() -> ArmControllerParams {
        use crate::feedforward::{FeedforwardParams, Tracking};
        use crate::hysteresis::HysteresisParams;
        let tick_s = 1.0 / paper::SAMPLE_RATE_HZ;
        ArmControllerParams {
            feedforward: Some(ArmFeedforwardParams {
                per_mode: ModeTable::with([
                    (
                        Mode::HacLac,
                        FeedforwardParams {
                            tick_s,
                            t5_s: 2.5e-3,
                            delay_s: 1.5 * tick_s,
                            alpha0_um_v: paper::ALPHA0_UM_V,
                            min_zero_damping: 0.0,
                            min_mode_damping: 0.0,
                            tracking: Tracking::Inverse,
                        },
                    ),
                    (
                        Mode::Rst,
                        FeedforwardParams {
                            tick_s,
                            t5_s: 2.5e-3,
                            delay_s: 1.5 * tick_s,
                            alpha0_um_v: paper::ALPHA0_UM_V,
                            min_zero_damping: 0.035,
                            min_mode_damping: 0.03,
                            tracking: Tracking::Inverse,
                        },
                    ),
                ]),
                dynamics: PlantVariant::Modal.into(),
                hysteresis: Some(HysteresisParams {
                    a_um_v: paper::COLEMAN_A_UM_V,
                    b_um_v: paper::COLEMAN_B_UM_V,
                    alpha_per_v: paper::COLEMAN_ALPHA_PER_V / paper::AMPLIFIER_GAIN,
                }),
            }),
            ..params()
        }
    }

    /// The feedforwards are a table indexed by mode: a mode without an entry tracks with its
    /// feedback alone while shaping is on, another mode shapes on its own, and a switch
    /// between the two holds the command (no bump from a reference path left behind).
    #[test]
    fn a_mode_without_a_feedforward_in_the_table_tracks_with_its_feedback_alone() {
        let mut p = with_feedforward();
        p.feedforward.as_mut().unwrap().per_mode[Mode::HacLac] = None;
        let mut c = ArmController::new(&p).unwrap();
        assert!(c.set_shaping(true, 0.0, 0.0));
        assert_eq!(c.feedforward_mode(), Some(Mode::Rst));
        c.switch_mode(Mode::HacLac, 0.0, 0.0);
        assert!(!c.is_shaped());
        for _ in 0..200 {
            assert!(!c.step(1.0, 0.5).shaped);
        }
        assert_eq!(
            c.feedforward_mode(),
            Some(Mode::Rst),
            "HAC/LAC has none to run"
        );
        // The integral action holds some volts now; the arm arrives (no error).
        let before_v = c.last_command_v();
        assert!(before_v.abs() > 1.0, "{before_v}");
        c.switch_mode(Mode::Rst, 1.0, 1.0);
        assert!(c.is_shaped());
        let first = c.step(1.0, 1.0);
        assert!(first.shaped);
        assert!(
            (first.command_v - before_v).abs() < 1e-6 * before_v.abs(),
            "the switch moved the command from {before_v} to {} V",
            first.command_v
        );
        // A table with no feedforward at all is no two-degree-of-freedom path.
        let mut empty = with_feedforward();
        empty.feedforward.as_mut().unwrap().per_mode = ModeTable::from_fn(|_| None);
        assert!(ArmController::new(&empty).is_err());
    }

    /// The feedforward is outside the loop: at a constant reference, the controller's answer
    /// to whatever the measurement does is the same with and without it, in both modes that
    /// have one (so the loop's transfer functions and margins are those of the design).
    #[test]
    fn the_loop_answers_the_measurement_alike_with_and_without_the_feedforward() {
        for mode in [Mode::HacLac, Mode::Rst] {
            let mut plain = ArmController::new(&with_feedforward()).unwrap();
            let mut shaped = ArmController::new(&with_feedforward()).unwrap();
            for c in [&mut plain, &mut shaped] {
                c.switch_mode(mode, 1.0, 1.0);
            }
            assert!(shaped.set_shaping(true, 1.0, 1.0));
            let mut worst: f64 = 0.0;
            for k in 0..4000u64 {
                // A disturbance-like measurement: steps and a chirp around the reference.
                let t = k as f64 / paper::SAMPLE_RATE_HZ;
                let y = 1.0 + 0.3 * ((k / 500) % 2) as f64 + 0.05 * (2000.0 * t * t).sin();
                let (a, b) = (plain.step(1.0, y), shaped.step(1.0, y));
                assert!(b.shaped && !a.shaped);
                assert!(
                    b.feedforward_v.abs() < 1e-12,
                    "{mode}: no motion, no feedforward"
                );
                worst = worst.max((a.command_v - b.command_v).abs());
            }
            assert!(worst < 1e-9, "{mode}: the loop differs by {worst} V");
        }
    }

    #[test]
    fn shaping_needs_a_feedforward_and_switches_without_a_jump() {
        let mut c = ArmController::new(&params()).unwrap();
        assert!(!c.has_feedforward());
        assert!(!c.set_shaping(true, 0.0, 0.0), "no feedforward configured");
        let mut c = ArmController::new(&with_feedforward()).unwrap();
        c.switch_mode(Mode::HacLac, 0.0, 0.0);
        for _ in 0..2000 {
            c.step(2.0, 0.06 * c.last_command_v());
        }
        let before = c.last_command_v();
        assert!(c.set_shaping(true, 2.0, 0.06 * before));
        let after = c.step(2.0, 0.06 * before).command_v;
        assert!((after - before).abs() < 0.05, "{before} -> {after}");
        assert!(c.set_shaping(false, 2.0, 0.06 * after));
        let back = c.step(2.0, 0.06 * after).command_v;
        assert!((back - after).abs() < 0.05, "{after} -> {back}");
    }

    /// A switch between the integral modes mid-move keeps the move's feedforward until the
    /// move is over; at rest the new mode's own takes over at once. The command never jumps.
    #[test]
    fn a_switch_mid_move_keeps_the_moves_feedforward_until_it_is_over() {
        let mut c = ArmController::new(&with_feedforward()).unwrap();
        c.switch_mode(Mode::HacLac, 0.0, 0.0);
        assert!(c.set_shaping(true, 0.0, 0.0));
        // A crude plant: the measurement is the static gain times the command.
        let mut y = 0.0;
        for _ in 0..20 {
            y = paper::ALPHA0_UM_V * c.step(2.0, y).command_v;
        }
        let before = c.last_command_v();
        c.switch_mode(Mode::Rst, 2.0, y);
        assert_eq!(c.mode(), Mode::Rst);
        assert_eq!(c.feedforward_mode(), Some(Mode::HacLac), "mid-move");
        let after = c.step(2.0, y).command_v;
        assert!((after - before).abs() < 1.0, "{before} -> {after} V");
        let mut prev = after;
        let mut handed_at = None;
        for k in 0..40_000 {
            y = paper::ALPHA0_UM_V * prev;
            let u = c.step(2.0, y).command_v;
            if handed_at.is_none() && c.feedforward_mode() == Some(Mode::Rst) {
                handed_at = Some(k);
                assert!(
                    (u - prev).abs() < 0.5,
                    "the hand-over jumped {prev} -> {u} V"
                );
            }
            prev = u;
        }
        assert!(handed_at.is_some_and(|k| k > 40), "{handed_at:?}");
        // At rest, the other way: at once.
        c.switch_mode(Mode::HacLac, 2.0, y);
        assert_eq!(c.feedforward_mode(), Some(Mode::HacLac));
    }

    #[test]
    fn voltage_and_slew_limits_hold_in_every_mode() {
        for (mode, shaped) in Mode::ALL
            .into_iter()
            .map(|m| (m, false))
            .chain([(Mode::HacLac, true), (Mode::Rst, true)])
        {
            let mut c = ArmController::new(&with_feedforward()).unwrap();
            c.switch_mode(mode, 0.0, 0.0);
            c.set_shaping(shaped, 0.0, 0.0);
            let mut prev = 0.0;
            for k in 0..2000 {
                // Huge reference steps and a wild measurement.
                let r = if (k / 100) % 2 == 0 { 500.0 } else { -500.0 };
                let y = ((k * 7919) % 13) as f64 - 6.0;
                let u = c.step(r, y).command_v;
                assert!((-100.0..=100.0).contains(&u), "{mode}: {u}");
                assert!(
                    (u - prev).abs() <= c.limits().max_step_v + 1e-9,
                    "{mode}: slew"
                );
                prev = u;
            }
        }
    }
}
