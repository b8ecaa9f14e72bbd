//! Receive one second of full-rate telemetry and check that no batch was lost.
//!
//! cargo run --release -p microgrip-client --example record [GRIPPER]

use microgrip_client::{ClientError, Gripper};
use std::time::{Duration, Instant};

fn main() -> Result<(), ClientError> {
    let name = std::env::args().nth(1).unwrap_or_else(|| "default".into());
    let g = Gripper::connect(&name)?;
    let sub = g.telemetry()?;
    let (mut samples, mut lost, mut last_seq) = (0u64, 0u64, None);
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(1) {
        while let Some(b) = sub.receive()? {
            if let Some(prev) = last_seq {
                lost += b.seq - prev - 1;
            }
            last_seq = Some(b.seq);
            samples += b.count as u64;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    println!("{samples} samples in 1 s, {lost} batches lost");
    Ok(())
}
