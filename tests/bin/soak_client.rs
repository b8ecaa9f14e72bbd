//! Soak load generator: sends a mix of valid and invalid commands to microgripd as fast as the
//! replies come, checks each reply against what that command deserves, and prints one JSON
//! line of counts. Used by `tests/soak.rs`.
//!
//! microgrip-soak-client --gripper NAME --seconds S [--seed K]
//!
//! With `--heartbeat`, it sends nothing: it follows the daemon's state for S seconds and
//! prints the longest gap between two states (by the daemon's `published_ns`, so its own wake
//! lateness adds at most its own), and how many it saw (`tests/access.rs`: no client may stall
//! the daemon's IPC thread).

use microgrip_client::{ClientError, Command, Gripper, Reason};
use std::time::{Duration, Instant};

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0 >> 33
    }
    fn unit(&mut self) -> f64 {
        self.next() as f64 / (1u64 << 31) as f64
    }
}

/// Follows the state for `seconds`: the longest gap between the daemon's publications.
fn heartbeat(g: &mut Gripper, seconds: f64) {
    let start = Instant::now();
    let (mut last, mut max_gap_ns, mut states) = (None::<u64>, 0u64, 0u64);
    while start.elapsed() < Duration::from_secs_f64(seconds) {
        match g.next_state(Duration::from_secs(2)) {
            Ok(s) => {
                if let Some(l) = last {
                    max_gap_ns = max_gap_ns.max(s.published_ns.saturating_sub(l));
                }
                last = Some(s.published_ns);
                states += 1;
            }
            Err(e) => {
                eprintln!("soak-client: heartbeat: {e}");
                std::process::exit(4);
            }
        }
    }
    println!(
        "{}",
        serde_json::json!({ "max_gap_ms": max_gap_ns as f64 / 1e6, "states": states })
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let get = |n: &str| {
        args.iter()
            .position(|a| a == n)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let gripper = get("--gripper").unwrap_or_else(|| "default".into());
    let seconds: f64 = get("--seconds").and_then(|s| s.parse().ok()).unwrap_or(5.0);
    let mut rng = Rng(get("--seed").and_then(|s| s.parse().ok()).unwrap_or(1));
    let mut g = match Gripper::connect(&gripper) {
        Ok(g) => g,
        Err(e) => {
            eprintln!("soak-client: {e}");
            std::process::exit(4);
        }
    };
    if args.iter().any(|a| a == "--heartbeat") {
        heartbeat(&mut g, seconds);
        return;
    }
    let (mut sent, mut accepted, mut rejected_ok, mut wrong, mut timeouts, mut errors) =
        (0u64, 0u64, 0u64, 0u64, 0u64, 0u64);
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs_f64(seconds) {
        let pick = rng.next() % 12;
        // (command, the reason it must be rejected with, or None for valid)
        let (c, expect): (Command, Option<Reason>) = match pick {
            0..=3 => (
                Command {
                    kind: 1,
                    opening_um: 90.0 + 10.0 * rng.unit(),
                    ..Command::default()
                },
                None,
            ),
            4 => (
                Command {
                    kind: 2,
                    left_um: 5.0 * rng.unit(),
                    right_um: 5.0 * rng.unit(),
                    speed_um_s: 100.0 + 5000.0 * rng.unit(),
                    ..Command::default()
                },
                None,
            ),
            5 => (
                Command {
                    kind: 3,
                    mode: [3u8, 4][(rng.next() % 2) as usize],
                    ..Command::default()
                },
                None,
            ),
            6 => (
                Command {
                    kind: 1,
                    opening_um: f64::NAN,
                    ..Command::default()
                },
                Some(Reason::NotFinite),
            ),
            7 => (
                Command {
                    kind: 2,
                    left_um: f64::INFINITY,
                    ..Command::default()
                },
                Some(Reason::NotFinite),
            ),
            8 => (
                Command {
                    kind: 1,
                    opening_um: 10.0 + 50.0 * rng.unit(),
                    ..Command::default()
                },
                Some(Reason::OutOfRange),
            ),
            9 => (
                Command {
                    kind: 3,
                    mode: 5 + (rng.next() % 200) as u8,
                    ..Command::default()
                },
                Some(Reason::UnknownMode),
            ),
            10 => (
                Command {
                    kind: 6 + (rng.next() % 100) as u8,
                    ..Command::default()
                },
                Some(Reason::UnknownCommand),
            ),
            _ => (
                Command {
                    kind: 1,
                    opening_um: 95.0,
                    speed_um_s: -1.0 - rng.unit(),
                    ..Command::default()
                },
                Some(Reason::BadSpeed),
            ),
        };
        sent += 1;
        match (g.send_raw(c), expect) {
            (Ok(_), None) => accepted += 1,
            (Err(ClientError::Rejected { reason, .. }), Some(want)) if reason == want => {
                rejected_ok += 1
            }
            (Err(ClientError::Timeout), _) => timeouts += 1,
            (Err(e @ ClientError::DaemonGone(_)), _)
            | (Err(e @ ClientError::DaemonNotRunning(_)), _) => {
                // Said with its detail: the soak's report shows why the client stopped.
                eprintln!("soak-client: after {sent} commands: {e}");
                errors += 1;
                break;
            }
            (other, want) => {
                eprintln!("soak-client: {c:?}: expected {want:?}, got {other:?}");
                wrong += 1;
            }
        }
    }
    println!(
        "{{\"sent\":{sent},\"accepted\":{accepted},\"rejected_as_expected\":{rejected_ok},\"wrong\":{wrong},\"timeouts\":{timeouts},\"errors\":{errors},\"seconds\":{:.3}}}",
        start.elapsed().as_secs_f64()
    );
}
