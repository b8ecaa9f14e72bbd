//! A stall of the control loop in the middle of a shaped move (the thread descheduled for
//! 2.5 ms: the host's steal on this VM, `BENCHMARKS.md`), on the simulated plant through the
//! daemon's tick, in process: the card holds the outputs as last written while the plant goes
//! on, then the loop runs again and learns how many periods it missed.
//!
//! The feedforward is open-loop in time: for tens of ms after a move its voltage rings to
//! cancel the plant's lightly damped antiresonance. Resumed where it stopped, it lands 2.5 ms
//! late on the plant for the rest of that ringing and excites the first mode; advanced over
//! the missed periods (`Tick::skip_periods`, which the control loop calls after an overrun),
//! it resumes in phase and only the hold itself disturbs the plant.

use microgrip_config::Config;
use microgrip_control::arm::Mode;
use microgrip_wire::Shaping;
use microgripd::backend::{self, AnyBackend};
use microgripd::tick::{Tick, TickCommand};

/// t5 (ms) of a 5 um shaped opening step (100 -> 95 um) with a stall of `stall_ticks` at
/// `stall_at` ticks after the step; `catch_up`: the loop's `skip_periods` after it.
fn t5_ms_with_a_stall(mode: Mode, stall_at: u64, stall_ticks: u64, catch_up: bool) -> f64 {
    let spec = Config::embedded_default();
    let mut t = Tick::new(&spec, backend::open(&spec).unwrap()).unwrap();
    t.apply(TickCommand::SetMode(mode)).unwrap();
    for _ in 0..4000 {
        t.step(0);
    }
    let target_um = 95.0;
    t.apply(TickCommand::SetDeflections {
        um: t.gripper().deflections_for(target_um),
        speed_um_s: 0.0,
        shaping: Shaping::On,
    })
    .unwrap();
    // Time in ticks of the plant's clock, stall included.
    let (mut now, mut last_out) = (0u64, 0u64);
    while now < 2400 {
        let s = t.step(0);
        assert!(s.fault().is_none(), "{:?}", s.fault());
        if (s.opening_um - target_um).abs() > 0.05 * 5.0 {
            last_out = now;
        }
        now += 1;
        if now == stall_at {
            let AnyBackend::Sim(b) = t.backend_mut() else {
                unreachable!("sim.ron")
            };
            b.hold_outputs(stall_ticks);
            now += stall_ticks;
            if catch_up {
                t.skip_periods(stall_ticks);
            }
        }
    }
    (last_out + 1) as f64 / 20.0
}

#[test]
fn after_a_stall_the_feedforward_resumes_in_phase_with_the_plant() {
    for mode in [Mode::HacLac, Mode::Rst] {
        let undisturbed = t5_ms_with_a_stall(mode, u64::MAX, 0, true);
        for stall_at in [40, 130] {
            let late = t5_ms_with_a_stall(mode, stall_at, 50, false);
            let in_phase = t5_ms_with_a_stall(mode, stall_at, 50, true);
            eprintln!(
                "{mode}: a 2.5 ms stall {:.2} ms into the step: t5 {late:.2} ms resumed where it \
                 stopped, {in_phase:.2} ms advanced over it ({undisturbed:.2} ms without a stall)",
                stall_at as f64 / 20.0
            );
            assert!(in_phase < late, "{mode}: {in_phase:.2} vs {late:.2} ms");
        }
    }
}
