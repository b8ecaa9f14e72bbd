//! The control thread's end of the link to the IPC thread: commands in, acknowledgements and
//! tick samples out, through SPSC rings (no allocation, no lock, no syscall).

use crate::backend::Backend;
use crate::control_loop::TickHooks;
use crate::spsc::{Consumer, Producer, channel};
use crate::stats::SharedStats;
use crate::tick::{Tick, TickCommand, TickRefusal};
use microgrip_wire::TelemetrySample;
use std::sync::Arc;
use std::sync::atomic::Ordering;

/// A command on its way to the control thread; `token` identifies the waiting request.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkCommand {
    pub token: u64,
    pub command: TickCommand,
}

/// The control thread's answer: the tick at which the command took effect, or why not.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkAck {
    pub token: u64,
    pub result: Result<u64, TickRefusal>,
}

/// Commands applied per tick at most (more wait for the next tick).
pub const COMMANDS_PER_TICK: usize = 4;

pub struct RtEnd {
    commands: Consumer<LinkCommand>,
    acks: Producer<LinkAck>,
    samples: Producer<TelemetrySample>,
    shared: Arc<SharedStats>,
    /// The stop notifications already acted on.
    stops_seen: u64,
}

pub struct IpcEnd {
    pub commands: Producer<LinkCommand>,
    pub acks: Consumer<LinkAck>,
    pub samples: Consumer<TelemetrySample>,
}

/// The link, sized for `sample_capacity` ticks of slack on the IPC side.
pub fn link(sample_capacity: usize, shared: Arc<SharedStats>) -> (RtEnd, IpcEnd) {
    let (cp, cc) = channel(256);
    let (ap, ac) = channel(256);
    let (sp, sc) = channel(sample_capacity);
    (
        RtEnd {
            commands: cc,
            acks: ap,
            samples: sp,
            shared,
            stops_seen: 0,
        },
        IpcEnd {
            commands: cp,
            acks: ac,
            samples: sc,
        },
    )
}

impl<B: Backend> TickHooks<B> for RtEnd {
    #[inline]
    fn before_step(&mut self, tick: &mut Tick<B>) {
        // A stop notification, straight from the stop thread: one atomic load a tick, and no
        // dependence on the IPC thread.
        let stops = self.shared.stop_notifications.load(Ordering::Acquire);
        if stops != self.stops_seen {
            self.stops_seen = stops;
            // Stop is never refused.
            let _ = tick.apply(TickCommand::Stop);
        }
        for _ in 0..COMMANDS_PER_TICK {
            let Some(c) = self.commands.pop() else { break };
            let result = tick.apply(c.command).map(|()| tick.tick_count());
            if !self.acks.push(LinkAck {
                token: c.token,
                result,
            }) {
                self.shared.acks_dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    #[inline]
    fn after_step(&mut self, sample: &TelemetrySample) {
        if !self.samples.push(*sample) {
            self.shared.samples_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}
