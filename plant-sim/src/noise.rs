//! Seeded, allocation-free noise for the sensor model.

/// SplitMix64: small, fast, good enough statistically for a sensor-noise model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    #[inline(always)]
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    #[inline(always)]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Approximately standard normal: the sum of four uniforms (Irwin-Hall, variance 4/12),
    /// rescaled. Bounded at +-3.46 sigma, which a sensor-noise model tolerates; cheaper than
    /// Box-Muller on the tick. Each 64-bit draw gives two 32-bit uniforms.
    #[inline(always)]
    pub fn gaussian(&mut self) -> f64 {
        const SCALE: f64 = 1.0 / 4_294_967_296.0;
        let (a, b) = (self.next_u64(), self.next_u64());
        let s = ((a >> 32) as f64
            + (a & 0xFFFF_FFFF) as f64
            + (b >> 32) as f64
            + (b & 0xFFFF_FFFF) as f64)
            * SCALE;
        (s - 2.0) * 1.732_050_807_568_877_2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_has_unit_variance_and_zero_mean() {
        let mut r = SplitMix64::new(42);
        let n = 200_000;
        let (mut s, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let g = r.gaussian();
            s += g;
            s2 += g * g;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.02, "{var}");
    }

    #[test]
    fn same_seed_same_sequence() {
        let (mut a, mut b) = (SplitMix64::new(7), SplitMix64::new(7));
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
    }
}
