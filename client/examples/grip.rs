//! Close the gripper on a 95 um opening in HAC/LAC, wait until it settles, then release.
//! Run `microgripd` first: `cargo run --release -p microgripd`.
//!
//! cargo run --release -p microgrip-client --example grip [GRIPPER]

use microgrip_client::{ClientError, Gripper, Mode};
use std::time::Duration;

fn main() -> Result<(), ClientError> {
    let name = std::env::args().nth(1).unwrap_or_else(|| "default".into());
    let mut g = Gripper::connect(&name)?;
    g.set_mode(Mode::HacLac)?;
    let ack = g.set_opening_um(95.0)?;
    println!("closing: applied at tick {}", ack.effective_tick);
    let s = g.wait_settled(0.05, Duration::from_secs(2))?;
    println!(
        "settled at {:.3} um (tick {}), left arm {:.2} V",
        s.sample.opening_um, s.sample.tick, s.sample.left.command_v
    );
    // A slower release: 500 um/s per arm.
    g.move_opening_um(100.0, 500.0)?;
    let s = g.wait_settled(0.05, Duration::from_secs(2))?;
    println!("released to {:.3} um", s.sample.opening_um);
    Ok(())
}
