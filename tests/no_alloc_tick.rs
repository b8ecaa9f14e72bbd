//! The control thread allocates nothing per tick: the real loop (`control_loop::run`) with the
//! real link to an IPC side that sends commands and drains samples on another thread. The
//! counting allocator counts only the control thread's allocations. Two runs of different
//! lengths must allocate the same amount (set-up only): nothing grows with the tick count.

#[path = "common/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::{Counting, count, counting};
use microgrip_config::Config;
use microgrip_control::arm::Mode;
use microgripd::backend;
use microgripd::control_loop::{LoopParams, run};
use microgripd::lifecycle::Lifecycle;
use microgripd::rt_link::{LinkCommand, link};
use microgripd::stats::SharedStats;
use microgripd::tick::{Tick, TickCommand};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Runs `ticks` ticks with commands flowing; returns (control-thread allocations, commands
/// acknowledged, samples received).
fn allocations_over(ticks: u64) -> (usize, u64, u64) {
    let spec = Config::embedded_default();
    let shared = Arc::new(SharedStats::default());
    let (mut rt_end, mut ipc_end) = link(16_384, Arc::clone(&shared));
    let mut tick = Tick::new(&spec, backend::open(&spec).unwrap()).unwrap();
    let done = Arc::new(AtomicBool::new(false));
    let done2 = Arc::clone(&done);
    let ipc = std::thread::spawn(move || {
        let (mut acks, mut samples, mut token) = (0u64, 0u64, 0u64);
        let modes = [Mode::HacLac, Mode::Rst, Mode::HacLac, Mode::Ppf];
        while !done2.load(Ordering::Acquire) {
            token += 1;
            let command = if token % 3 == 0 {
                TickCommand::SetMode(modes[(token / 3) as usize % modes.len()])
            } else {
                let d = (token % 5) as f64 * 0.5;
                TickCommand::SetDeflections {
                    um: [d, d],
                    speed_um_s: 0.0,
                    // Every other motion through the feedforward (sim.ron designs it).
                    shaping: if token % 2 == 0 {
                        microgrip_wire::Shaping::On
                    } else {
                        microgrip_wire::Shaping::Off
                    },
                }
            };
            let _ = ipc_end.commands.push(LinkCommand { token, command });
            while ipc_end.acks.pop().is_some() {
                acks += 1;
            }
            while ipc_end.samples.pop().is_some() {
                samples += 1;
            }
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
        while ipc_end.samples.pop().is_some() {
            samples += 1;
        }
        (acks, samples)
    });
    let params = LoopParams {
        max_consecutive_overruns: 0,
        ..LoopParams::from_spec(&spec.loop_, Some(ticks))
    };
    let life = Lifecycle::new();
    let before = count();
    counting(true);
    let summary = run(&mut tick, &params, &life, &shared, &mut rt_end);
    counting(false);
    let allocs = count() - before;
    done.store(true, Ordering::Release);
    let (acks, samples) = ipc.join().unwrap();
    assert!(summary.ticks >= ticks);
    (allocs, acks, samples)
}

#[test]
fn ticks_do_not_allocate_with_commands_flowing() {
    let (short, acks_s, _) = allocations_over(2_000);
    let (long, acks_l, samples_l) = allocations_over(40_000);
    eprintln!(
        "control-thread allocations: {short} in a 2000-tick run, {long} in a 40000-tick run; {acks_l} commands applied, {samples_l} samples"
    );
    assert!(
        acks_s > 10 && acks_l > 200,
        "commands flowed: {acks_s}, {acks_l}"
    );
    assert!(samples_l >= 40_000);
    assert_eq!(short, long, "allocations grew with the number of ticks");
    // The run's own set-up (two histogram boxes) is all there is.
    assert!(long <= 2, "{long}");
}
