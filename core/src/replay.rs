//! Replaying a recorded sensor trace through both arms' loops, open loop: at each tick the
//! commands recorded for it, then both arms stepped with the recorded measurements. The host
//! (`tests/firmware_qemu.rs`) and the microcontroller (`firmware/`) replay with this same code,
//! so that their outputs can be compared bit for bit.

use crate::arm::ArmCommand;
use crate::arm_loop::{ArmLoop, ArmLoopCommand};
use serde::{Deserialize, Serialize};

/// A command given to both arms before the step of `tick`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplayEvent {
    pub tick: u32,
    pub command: ArmLoopCommand,
}

/// What one arm's step gave, as the replay writes it back (little-endian f64s).
pub const OUTPUT_F64S_PER_ARM: usize = 4;

/// The commands of a replay, in tick order, and how far it has got.
pub struct Replay<'a> {
    events: &'a [ReplayEvent],
    next: usize,
}

impl<'a> Replay<'a> {
    /// `events` sorted by tick.
    pub fn new(events: &'a [ReplayEvent]) -> Self {
        Replay { events, next: 0 }
    }

    /// Gives both loops the commands of tick `k` (those before it too, if skipped).
    pub fn commands_until(&mut self, k: u32, loops: &mut [ArmLoop; 2]) {
        while let Some(e) = self.events.get(self.next)
            && e.tick <= k
        {
            for l in loops.iter_mut() {
                l.command(e.command);
            }
            self.next += 1;
        }
    }
}

/// One two-arm step: both loops with this tick's measurements (um).
#[inline]
pub fn step_both(loops: &mut [ArmLoop; 2], y_um: [f64; 2]) -> [ArmCommand; 2] {
    [loops[0].step(y_um[0]), loops[1].step(y_um[1])]
}

/// The output record of one arm's step.
pub fn output_of(c: &ArmCommand) -> [f64; OUTPUT_F64S_PER_ARM] {
    [c.command_v, c.reference_um, c.feedforward_v, c.limited]
}
