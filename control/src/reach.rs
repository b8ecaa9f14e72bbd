//! Which voltages hold a stroke's edges on a piezo with hysteresis: the worst branches.
//!
//! A piezo's deflection at a voltage depends on where it came from. Holding the upper edge
//! of the stroke right after the lower one takes the most voltage: the ascending branch from
//! the lower edge's reversal is the major loop's lowest (eq. 6 with return-point memory,
//! `hysteresis.rs`). A fresh piezo's first excursion (the virgin curve) takes less, so a
//! stroke checked at the nominal static gain, or on the first move only, can be out of
//! reach after an ordinary sequence (issue #21: `open 112; open 100; open 88` saturated).
//! Worse still is a reversal at the opposite voltage limit, where a controller's transient
//! can take the voltage on its way to the lower edge: the piezo remembers it, and the branch
//! up from there is the lowest any history inside the limits leaves. With the paper's model
//! and +-100 V, +6 um takes 99.9 V after -6 um, but 109 V after -100 V.
//! The walks here move the model's voltage in small monotone steps, as a controller holding
//! the edges would, and record the voltage at which each edge is reached.

use crate::hysteresis::{Hysteresis, HysteresisParams};

/// The voltage step of a walk (V): the model is exact along a monotone path, so the step sets
/// only the resolution of the reported voltage.
const WALK_STEP_V: f64 = 0.01;

/// The voltages that reach a stroke's edges on their worst branches.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EdgeVoltages {
    /// The largest voltage that reaching `hi_um` takes (V): from rest, and after the lower
    /// edge.
    pub up_v: f64,
    /// The lowest (most negative) voltage that reaching `lo_um` takes (V).
    pub down_v: f64,
}

/// Moves the model's input from where it is in the direction `dir` (+1 up, -1 down) until
/// its output times `gain` reaches `target_um`; the voltage there, or None if it does not
/// within `bound_v` volts of 0.
fn walk_to(h: &mut Hysteresis, gain: f64, target_um: f64, dir: f64, bound_v: f64) -> Option<f64> {
    let mut u = h.input_v();
    if (h.output_um() * gain - target_um) * dir >= 0.0 {
        return Some(u);
    }
    while u.abs() <= bound_v {
        u += dir * WALK_STEP_V;
        if (h.step(u) * gain - target_um) * dir >= 0.0 {
            return Some(u);
        }
    }
    None
}

/// The worst-branch voltages of the stroke `lo_um..hi_um` (lo < 0 < hi) for the hysteresis
/// `p` scaled by `gain` (the static gain's scale: 1 for the model itself), for any history
/// inside the voltage limits `min_v..max_v`. The sequences walked, each from a fresh
/// (demagnetized) piezo: up to the upper edge; down to the lower edge, then up; down to
/// `min_v`, then up; and the mirror images. Return-point memory makes every later
/// alternation retrace one of these branches, and a reversal deeper than `min_v` cannot
/// happen, so they bound every history. None when an edge is not reached within twice the
/// limits.
pub fn edge_voltages(
    p: HysteresisParams,
    gain: f64,
    lo_um: f64,
    hi_um: f64,
    min_v: f64,
    max_v: f64,
) -> Option<EdgeVoltages> {
    let bound_v = 2.0 * max_v.max(-min_v);
    let mut up_v = f64::NEG_INFINITY;
    let mut down_v = f64::INFINITY;
    /// Where the piezo turns before it heads for an edge.
    enum Turn {
        Fresh,
        AtEdge(f64),
        AtVoltage(f64),
    }
    for (turn, up) in [
        (Turn::Fresh, true),
        (Turn::AtEdge(lo_um), true),
        (Turn::AtVoltage(min_v), true),
        (Turn::Fresh, false),
        (Turn::AtEdge(hi_um), false),
        (Turn::AtVoltage(max_v), false),
    ] {
        let mut h = Hysteresis::new(p);
        let dir = if up { -1.0 } else { 1.0 };
        match turn {
            Turn::Fresh => {}
            Turn::AtEdge(um) => {
                walk_to(&mut h, gain, um, dir, bound_v)?;
            }
            Turn::AtVoltage(v) => {
                h.step(v);
            }
        }
        if up {
            up_v = up_v.max(walk_to(&mut h, gain, hi_um, 1.0, bound_v)?);
        } else {
            down_v = down_v.min(walk_to(&mut h, gain, lo_um, -1.0, bound_v)?);
        }
    }
    Some(EdgeVoltages { up_v, down_v })
}

/// The stroke's edges that can be held inside `min_v..max_v` after any history: the
/// deflection at `max_v` on the branch up from a reversal at `min_v` (the lowest branch any
/// history leaves), and its mirror image. `(lo_um, hi_um)`, the model's output times `gain`.
pub fn holdable_stroke(p: HysteresisParams, gain: f64, min_v: f64, max_v: f64) -> (f64, f64) {
    let end = |from_v: f64, to_v: f64| {
        let mut h = Hysteresis::new(p);
        h.step(from_v);
        h.step(to_v) * gain
    };
    (end(max_v, min_v), end(min_v, max_v))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::paper;

    fn params() -> HysteresisParams {
        HysteresisParams {
            a_um_v: paper::COLEMAN_A_UM_V,
            b_um_v: paper::COLEMAN_B_UM_V,
            alpha_per_v: paper::COLEMAN_ALPHA_PER_V / paper::AMPLIFIER_GAIN,
        }
    }

    #[test]
    fn the_worst_branch_is_the_one_up_from_the_opposite_limit() {
        let up = |turn: Option<f64>| {
            let mut h = Hysteresis::new(params());
            if let Some(t) = turn {
                walk_to(&mut h, 1.0, t, -1.0, 200.0).unwrap();
            }
            walk_to(&mut h, 1.0, 6.0, 1.0, 200.0).unwrap()
        };
        // A fresh piezo's first move to +6 um (the virgin curve), then after -6 um (the major
        // loop between the edges), then after a reversal at -100 V.
        let (first, after_edge) = (up(None), up(Some(-6.0)));
        assert!((80.0..82.0).contains(&first), "{first}");
        assert!((99.0..101.0).contains(&after_edge), "{after_edge}");
        let e = edge_voltages(params(), 1.0, -6.0, 6.0, -100.0, 100.0).unwrap();
        assert!(e.up_v > after_edge + 5.0, "{e:?}");
        assert!((e.up_v + e.down_v).abs() < 0.05, "symmetric: {e:?}");
        // With +-100 V, +-5 um is within reach after any history; +-6 um is not.
        let e5 = edge_voltages(params(), 1.0, -5.0, 5.0, -100.0, 100.0).unwrap();
        assert!(e5.up_v < 100.0 && e5.down_v > -100.0, "{e5:?}");
    }

    #[test]
    fn the_holdable_stroke_is_where_the_worst_branch_meets_the_limit() {
        let (lo, hi) = holdable_stroke(params(), 1.0, -90.0, 90.0);
        assert!((lo + hi).abs() < 1e-6 && hi > 3.0 && hi < 6.0, "{lo} {hi}");
        // Its edges take exactly the limits on their worst branches.
        let e = edge_voltages(params(), 1.0, lo + 1e-6, hi - 1e-6, -90.0, 90.0).unwrap();
        assert!(
            (e.up_v - 90.0).abs() < 0.02 && (e.down_v + 90.0).abs() < 0.02,
            "{e:?}"
        );
        // A stronger piezo (gain 1.2) holds more; with +-100 V, +-5.17 um.
        assert!(holdable_stroke(params(), 1.2, -90.0, 90.0).1 > hi);
        let (_, hi100) = holdable_stroke(params(), 1.0, -100.0, 100.0);
        assert!((hi100 - 5.17).abs() < 0.01, "{hi100}");
    }
}
