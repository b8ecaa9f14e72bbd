//! Fixed-bucket latency histogram (copper-rs / LinuxCNC style): constant memory, O(1) record,
//! no allocation after construction.

/// 1 us buckets up to 1 ms, then 100 us buckets up to 100 ms, then an overflow bucket.
pub const FINE_BUCKETS: usize = 1000;
pub const COARSE_BUCKETS: usize = 990;
const FINE_NS: u64 = 1_000;
const COARSE_NS: u64 = 100_000;

#[derive(Clone, Debug)]
pub struct LatencyHistogram {
    counts: Box<[u64; FINE_BUCKETS + COARSE_BUCKETS + 1]>,
    total: u64,
    max_ns: u64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        LatencyHistogram {
            counts: Box::new([0; FINE_BUCKETS + COARSE_BUCKETS + 1]),
            total: 0,
            max_ns: 0,
        }
    }
}

impl LatencyHistogram {
    #[inline]
    pub fn record(&mut self, ns: u64) {
        let i = if ns < FINE_NS * FINE_BUCKETS as u64 {
            (ns / FINE_NS) as usize
        } else {
            (FINE_BUCKETS + ((ns - FINE_NS * FINE_BUCKETS as u64) / COARSE_NS) as usize)
                .min(FINE_BUCKETS + COARSE_BUCKETS)
        };
        self.counts[i] += 1;
        self.total += 1;
        if ns > self.max_ns {
            self.max_ns = ns;
        }
    }

    pub fn total(&self) -> u64 {
        self.total
    }

    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// Upper edge (ns) of the bucket holding the `q` quantile (0..=1); the overflow bucket
    /// reports the maximum seen.
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.total == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return if i < FINE_BUCKETS {
                    (i as u64 + 1) * FINE_NS
                } else if i < FINE_BUCKETS + COARSE_BUCKETS {
                    FINE_NS * FINE_BUCKETS as u64 + (i - FINE_BUCKETS + 1) as u64 * COARSE_NS
                } else {
                    self.max_ns
                }
                .min(self.max_ns.max(1));
            }
        }
        self.max_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_against_a_sorted_reference() {
        let mut h = LatencyHistogram::default();
        let mut v: Vec<u64> = (0..10_000u64)
            .map(|k| (k * 7919) % 50_000 + (k % 97) * 20_000)
            .collect();
        for &x in &v {
            h.record(x);
        }
        v.sort();
        for q in [0.5, 0.9, 0.99, 0.999] {
            let exact = v[((q * v.len() as f64).ceil() as usize).max(1) - 1];
            let got = h.quantile_ns(q);
            // The answer is the upper edge of the exact value's bucket.
            let width = if exact < 1_000_000 { 1_000 } else { 100_000 };
            assert!(
                got >= exact && got <= exact + width,
                "q={q}: {got} vs {exact}"
            );
        }
        assert_eq!(h.max_ns(), *v.last().unwrap());
        assert_eq!(h.total(), 10_000);
    }

    #[test]
    fn overflow_reports_the_maximum() {
        let mut h = LatencyHistogram::default();
        h.record(500_000_000);
        assert_eq!(h.quantile_ns(0.5), 500_000_000);
    }
}
