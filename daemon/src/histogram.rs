//! Fixed-bucket latency histogram (copper-rs / LinuxCNC style): constant memory, O(1) record,
//! no allocation after construction. Three tiers, so that both a 0.1 us p50 and a 20 ms tail
//! are resolved: 100 ns buckets to 100 us, 10 us buckets to 10 ms, 1 ms buckets to 1 s, then
//! an overflow bucket (reported as the maximum seen).

/// (bucket width ns, buckets) per tier.
const TIERS: [(u64, usize); 3] = [(100, 1000), (10_000, 990), (1_000_000, 990)];
const BUCKETS: usize = 1000 + 990 + 990 + 1;

#[derive(Clone, Debug)]
pub struct LatencyHistogram {
    counts: Box<[u64; BUCKETS]>,
    total: u64,
    max_ns: u64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        LatencyHistogram {
            counts: Box::new([0; BUCKETS]),
            total: 0,
            max_ns: 0,
        }
    }
}

/// Bucket index of a value, and the upper edge of a bucket.
fn index(ns: u64) -> usize {
    let (mut base_ns, mut base_i) = (0u64, 0usize);
    for (width, n) in TIERS {
        let top = base_ns + width * n as u64;
        if ns < top {
            return base_i + ((ns - base_ns) / width) as usize;
        }
        base_ns = top;
        base_i += n;
    }
    BUCKETS - 1
}

fn upper_edge(i: usize) -> Option<u64> {
    let (mut base_ns, mut base_i) = (0u64, 0usize);
    for (width, n) in TIERS {
        if i < base_i + n {
            return Some(base_ns + (i - base_i + 1) as u64 * width);
        }
        base_ns += width * n as u64;
        base_i += n;
    }
    None
}

impl LatencyHistogram {
    #[inline]
    pub fn record(&mut self, ns: u64) {
        self.counts[index(ns)] += 1;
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

    /// Upper edge (ns) of the bucket holding the `q` quantile (0..=1), never above the
    /// maximum seen; the overflow bucket reports the maximum.
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.total == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return upper_edge(i).unwrap_or(self.max_ns).min(self.max_ns.max(1));
            }
        }
        self.max_ns
    }

    /// Non-empty buckets as (upper edge ns, count), for reports.
    pub fn buckets(&self) -> impl Iterator<Item = (u64, u64)> + '_ {
        self.counts
            .iter()
            .enumerate()
            .filter(|(_, c)| **c > 0)
            .map(|(i, c)| (upper_edge(i).unwrap_or(self.max_ns), *c))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_against_a_sorted_reference() {
        let mut h = LatencyHistogram::default();
        let mut v: Vec<u64> = (0..20_000u64)
            .map(|k| (k * 7919) % 50_000 + (k % 97) * 20_000 + (k % 1013) * 700)
            .collect();
        for &x in &v {
            h.record(x);
        }
        v.sort();
        for q in [0.5, 0.9, 0.99, 0.999] {
            let exact = v[((q * v.len() as f64).ceil() as usize).max(1) - 1];
            let got = h.quantile_ns(q);
            // The answer is the upper edge of the exact value's bucket.
            let width = if exact < 100_000 {
                100
            } else if exact < 10_000_000 {
                10_000
            } else {
                1_000_000
            };
            assert!(
                got > exact && got <= exact + width || got == *v.last().unwrap(),
                "q={q}: {got} vs {exact}"
            );
        }
        assert_eq!(h.max_ns(), *v.last().unwrap());
        assert_eq!(h.total(), 20_000);
    }

    #[test]
    fn tier_edges() {
        assert_eq!(index(0), 0);
        assert_eq!(index(99), 0);
        assert_eq!(index(100), 1);
        assert_eq!(index(99_999), 999);
        assert_eq!(index(100_000), 1000);
        assert_eq!(upper_edge(1000), Some(110_000));
        assert_eq!(index(10_000_000), 1990);
        assert_eq!(index(2_000_000_000), BUCKETS - 1);
        assert_eq!(upper_edge(BUCKETS - 1), None);
    }

    #[test]
    fn overflow_reports_the_maximum() {
        let mut h = LatencyHistogram::default();
        h.record(5_000_000_000);
        assert_eq!(h.quantile_ns(0.5), 5_000_000_000);
    }
}
