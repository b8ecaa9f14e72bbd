//! Receive one second of full-rate telemetry and check that no batch was lost.
//!
//! cargo run --release -p microgrip-client --example record [GRIPPER]

use microgrip_client::{ClientError, Gripper};
use std::time::{Duration, Instant};

fn main() -> Result<(), ClientError> {
    let name = std::env::args().nth(1).unwrap_or_else(|| "default".into());
    let g = Gripper::connect(&name)?;
    let sub = g.telemetry()?;
    let mut samples = 0u64;
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(1) {
        while let Some(b) = sub.receive()? {
            samples += b.count as u64;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    // The subscriber counts the batches numbered but never received.
    println!(
        "{samples} samples in 1 s, {} batches lost",
        sub.lost_batches()
    );
    Ok(())
}
