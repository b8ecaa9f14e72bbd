//! For the few tests whose assertion is the machine's real-time behaviour itself (a closed
//! loop on the emulated card measured against its prediction): they wait for a quiet machine
//! before they start, and skip loudly when none comes (a failure where skips are failures,
//! as in CI, which runs on a quiet machine). Under `stress-ng --cpu 2` the card's measured
//! step took 13 ms where the design predicted 5.6 ms: the tool rightly refused the config,
//! and the test would have failed for the load, not for the code.

use std::time::{Duration, Instant};

/// The CPUs' busy and total jiffies from /proc/stat's first line.
fn jiffies() -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let v: Vec<u64> = stat
        .lines()
        .next()?
        .split_whitespace()
        .skip(1)
        .filter_map(|x| x.parse().ok())
        .collect();
    let total: u64 = v.iter().take(8).sum();
    // idle and iowait are not busy.
    let idle = v.get(3)? + v.get(4).copied().unwrap_or(0);
    Some((total - idle, total))
}

/// The share of all CPUs that was busy over `window`.
pub fn busy_share(window: Duration) -> f64 {
    let before = jiffies();
    std::thread::sleep(window);
    let (Some((b0, t0)), Some((b1, t1))) = (before, jiffies()) else {
        return 0.0;
    };
    (b1 - b0) as f64 / (t1 - t0).max(1) as f64
}

/// Below this busy share over two seconds in a row the machine counts as quiet.
pub const QUIET_BELOW: f64 = 0.3;

/// Waits up to `patience` for a quiet machine (busy under [`QUIET_BELOW`] for two 1 s
/// windows in a row). False, after saying so (`super::skip`), when none came.
pub fn wait_for_quiet_machine(test: &str, patience: Duration) -> bool {
    let start = Instant::now();
    let mut quiet_windows = 0;
    let mut last = 0.0;
    while start.elapsed() < patience {
        last = busy_share(Duration::from_secs(1));
        quiet_windows = if last < QUIET_BELOW {
            quiet_windows + 1
        } else {
            0
        };
        if quiet_windows >= 2 {
            if start.elapsed() > Duration::from_secs(3) {
                eprintln!(
                    "{test}: waited {:.0} s for a quiet machine",
                    start.elapsed().as_secs_f64()
                );
            }
            return true;
        }
    }
    super::skip(
        test,
        &format!(
            "the machine stayed busy for {patience:?} ({:.0} % of the CPUs at the last look); this test measures real-time behaviour and needs a quiet machine",
            last * 100.0
        ),
    );
    false
}
