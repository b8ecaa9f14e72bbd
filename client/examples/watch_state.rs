//! Print the latest state ten times a second; blocks on the daemon's event, no spinning.
//!
//! cargo run --release -p microgrip-client --example watch_state [GRIPPER]

use microgrip_client::wire::mode_name;
use microgrip_client::{ClientError, Gripper};
use std::time::Duration;

fn main() -> Result<(), ClientError> {
    let name = std::env::args().nth(1).unwrap_or_else(|| "default".into());
    let mut g = Gripper::connect(&name)?;
    for _ in 0..50 {
        let s = g.next_state(Duration::from_secs(1))?;
        let t = &s.sample;
        let fault = t.fault().map_or("none".into(), |f| f.to_string());
        println!(
            "tick {:>9}  {:<9} fault {fault}  opening {:>8.3} um  real-time {}  missed {}  lateness p99 {:.1} us",
            t.tick,
            mode_name(t.mode),
            t.opening_um,
            s.realtime != 0,
            s.missed_periods,
            s.lateness_p99_ns as f64 / 1e3
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    Ok(())
}
