//! Nothing shortens a running stop. Issue #21: `gripctl open 88 --shaping on; gripctl stop;
//! gripctl open 88 --shaping off` within a few ms ramped 73.65 V to 0 V in 5.65 ms instead of
//! 200 ms: the motion command's `set_shaping` went through `switch_mode(Off)`, which restarted
//! the off mode at the slew limit.

use microgrip_config::Config;
use microgrip_control::arm::Mode;
use microgrip_wire::Shaping;
use microgripd::backend;
use microgripd::tick::{Tick, TickCommand};

#[test]
fn a_motion_command_after_a_stop_keeps_the_stop_ramp() {
    let spec = Config::embedded_default();
    let ramp = spec.safety.stop_ramp_ticks;
    for shaping_after in [Shaping::Off, Shaping::On, Shaping::Default] {
        let mut t = Tick::new(&spec, backend::open(&spec).unwrap()).unwrap();
        let closed = t.gripper().deflections_for(
            spec.gripper
                .opening_um([spec.gripper.arms[0].max_deflection_um; 2]),
        );
        let motion = |shaping| TickCommand::SetDeflections {
            um: closed,
            speed_um_s: 0.0,
            shaping,
        };
        t.apply(motion(Shaping::On)).unwrap();
        for _ in 0..2000 {
            t.step(0);
        }
        t.apply(TickCommand::Stop).unwrap();
        let v0 = t.controller(0).last_command_v();
        assert!(v0 > 50.0, "{v0} V before the stop");
        for _ in 0..40 {
            t.step(0);
        }
        // A motion command in mode off (gripctl's next one, 2 ms later) must not touch the ramp.
        let _ = t.apply(motion(shaping_after));
        assert_eq!(t.mode(), Mode::Off);
        let per_tick = v0 / ramp as f64;
        let mut prev = t.controller(0).last_command_v();
        let mut ticks = 40;
        while prev > 0.0 {
            let v = t.step(0).left.command_v;
            assert!(
                prev - v <= per_tick * (1.0 + 1e-9),
                "{shaping_after:?}: {prev} -> {v} V in one tick (the ramp is {per_tick} V a tick)"
            );
            prev = v;
            ticks += 1;
            assert!(ticks <= ramp + 1, "the ramp did not end");
        }
        assert!(
            ticks >= ramp - 1,
            "{shaping_after:?}: at 0 V after {ticks} ticks, the ramp is {ramp}"
        );
    }
}
