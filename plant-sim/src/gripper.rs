//! Both arms and the gripped object: the grip opening is the rest gap minus the two inward
//! deflections; an object narrower than the rest gap pushes back when the jaws touch it.

use crate::arm::{ArmPlant, ArmPlantParams, ArmReading};

/// Largest `2 * stiffness * compliance` the explicit contact coupling is stable with.
pub const MAX_CONTACT_LOOP_GAIN: f64 = 0.25;

/// An elastic object between the jaws.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactObject {
    pub width_um: f64,
    /// Contact stiffness (N/um). The force is applied explicitly (from the opening at the
    /// start of each tick), which is stable while `2 * stiffness * compliance <= 0.25`
    /// (soft objects, k <= 0.01 N/um with s_p = 12.5 um/N); the config enforces it.
    pub stiffness_n_per_um: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GripperPlantParams {
    pub arms: [ArmPlantParams; 2],
    pub rest_gap_um: f64,
    pub object: Option<ContactObject>,
}

impl GripperPlantParams {
    pub fn paper_default() -> Self {
        let left = ArmPlantParams::paper_default();
        let mut right = left;
        right.sensor.seed = left.sensor.seed.wrapping_add(1);
        GripperPlantParams {
            arms: [left, right],
            rest_gap_um: 100.0,
            object: None,
        }
    }
}

/// The simulated gripper: index 0 is the left arm, 1 the right.
#[derive(Clone, Debug)]
pub struct GripperPlant {
    arms: [ArmPlant; 2],
    rest_gap_um: f64,
    object: Option<ContactObject>,
    force_n: f64,
}

impl GripperPlant {
    pub fn new(p: GripperPlantParams) -> Self {
        GripperPlant {
            arms: [ArmPlant::new(p.arms[0]), ArmPlant::new(p.arms[1])],
            rest_gap_um: p.rest_gap_um,
            object: p.object,
            force_n: 0.0,
        }
    }

    pub fn arm(&self, i: usize) -> &ArmPlant {
        &self.arms[i]
    }

    /// The true opening between the jaws (um).
    pub fn opening_um(&self) -> f64 {
        self.rest_gap_um - self.arms[0].true_deflection_um() - self.arms[1].true_deflection_um()
    }

    /// Contact force on each jaw (N), from the current true opening.
    pub fn contact_force_n(&self) -> f64 {
        self.force_n
    }

    #[inline]
    pub fn read(&mut self) -> [ArmReading; 2] {
        [self.arms[0].read(), self.arms[1].read()]
    }

    /// A DAQ card's exchange at a sampling instant (`ArmPlant::exchange`): both sensors
    /// sampled here, then both outputs applied until the next instant.
    #[inline]
    pub fn exchange(&mut self, dac_v: [f64; 2]) -> [ArmReading; 2] {
        let r = self.read();
        self.write(dac_v);
        r
    }

    /// Applies both DAC outputs for one tick.
    #[inline]
    pub fn write(&mut self, dac_v: [f64; 2]) {
        self.force_n = match self.object {
            Some(o) => (o.width_um - self.opening_um()).max(0.0) * o.stiffness_n_per_um,
            None => 0.0,
        };
        self.arms[0].write(dac_v[0], self.force_n);
        self.arms[1].write(dac_v[1], self.force_n);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn object_pushes_back_with_its_stiffness_through_the_compliance() {
        let mut p = GripperPlantParams::paper_default();
        p.rest_gap_um = 20.0;
        let object = ContactObject {
            width_um: 15.0,
            stiffness_n_per_um: 0.01,
        };
        p.object = Some(object);
        for a in &mut p.arms {
            a.creep_gain = 0.0;
        }
        let mut held = GripperPlant::new(p);
        let mut free = GripperPlant::new(GripperPlantParams { object: None, ..p });
        // 100 V on both arms: free, the jaws close to ~13 um, inside the 15 um object.
        for _ in 0..40_000 {
            held.write([2.0, 2.0]);
            free.write([2.0, 2.0]);
        }
        let f = held.contact_force_n();
        assert!(f > 0.0);
        // Statically F = k (w - opening), and each arm gives way by s_p F (D(0) = 1).
        assert!(
            (f - object.stiffness_n_per_um * (object.width_um - held.opening_um())).abs()
                < 1e-6 * f.max(1.0)
        );
        let give = held.opening_um() - free.opening_um();
        let want = 2.0 * held.arm(0).params().compliance_um_per_n * f;
        assert!((give - want).abs() < 1e-3 * want, "give {give} vs {want}");
    }

    #[test]
    fn stability_limit_of_the_explicit_contact_is_what_the_docs_say() {
        // 2 k s_p = 0.5 (beyond the documented 0.25) diverges; 0.25 settles.
        for (k, stable) in [(0.01, true), (0.02, false)] {
            let mut p = GripperPlantParams::paper_default();
            p.rest_gap_um = 20.0;
            p.object = Some(ContactObject {
                width_um: 15.0,
                stiffness_n_per_um: k,
            });
            let mut g = GripperPlant::new(p);
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for k in 0..40_000 {
                g.write([2.0, 2.0]);
                if k >= 38_000 {
                    lo = lo.min(g.opening_um());
                    hi = hi.max(g.opening_um());
                }
            }
            // Settled: the last 0.1 s moves by less than 0.01 um peak to peak.
            assert_eq!(hi - lo < 0.01, stable, "k = {k}: peak-to-peak {}", hi - lo);
        }
    }
}
