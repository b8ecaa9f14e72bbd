//! The feedforward's voltage stays bounded over a long alternation. Issue #21: 5,100
//! alternations of 90/110 um raised the feedforward voltage at the 90 um setpoint from 41.8 V
//! to 139.5 V in 70 s, the integral compensating (the total stayed about 75 V); other runs
//! reached 766 V. The incremental inverse of the hysteresis divides each increment by the
//! slope of the branch the applied command is on: around a cycle those increments need not
//! sum to zero, and nothing took the sum back.

use microgrip_config::Config;
use microgrip_control::arm::Mode;
use microgrip_wire::Shaping;
use microgripd::backend;
use microgripd::tick::{Tick, TickCommand};

/// Alternations and the ticks each one lasts: 70 s of 5,100 at 20 kHz.
const ALTERNATIONS: usize = 5_100;
const TICKS_EACH: usize = 274;

#[test]
fn a_long_alternation_keeps_the_feedforward_voltage_bounded() {
    let spec = Config::embedded_default();
    for mode in [Mode::HacLac, Mode::Rst] {
        let mut t = Tick::new(&spec, backend::open(&spec).unwrap()).unwrap();
        t.apply(TickCommand::SetMode(mode)).unwrap();
        let a = &spec.gripper.arms[0];
        let (closed, open) = (
            t.gripper().deflections_for(90.0),
            t.gripper().deflections_for(110.0),
        );
        assert!(closed[0] <= a.max_deflection_um && open[0] >= a.min_deflection_um);
        // The feedforward voltage at the end of each closed (90 um) hold after a full move
        // (from the open edge: the first closed hold moved from rest, half as far), and the
        // largest ever.
        let (mut first, mut last, mut largest) = (None, 0.0f64, 0.0f64);
        for k in 0..ALTERNATIONS {
            let um = if k % 2 == 0 { closed } else { open };
            t.apply(TickCommand::SetDeflections {
                um,
                speed_um_s: 0.0,
                shaping: Shaping::On,
            })
            .unwrap();
            let mut s = t.step(0);
            for _ in 1..TICKS_EACH {
                s = t.step(0);
                largest = largest.max(s.left.feedforward_v.abs());
                assert_eq!(s.fault(), None, "{mode}: alternation {k}");
            }
            if k % 2 == 0 && k > 0 {
                first.get_or_insert(s.left.feedforward_v);
                last = s.left.feedforward_v;
            }
        }
        let first = first.unwrap();
        eprintln!(
            "{mode}: feedforward at 90 um {first:.1} V after the first full move, {last:.1} V after {ALTERNATIONS}; largest {largest:.1} V"
        );
        // Bounded by one move's worth: a move across the stroke (10 um) needs at most ~160 V
        // of command on the worst branch; the feedforward's share must not grow past that.
        assert!(largest < 200.0, "{mode}: {largest} V");
        assert!(
            (last - first).abs() < 10.0,
            "{mode}: the feedforward at the same setpoint drifted from {first} to {last} V"
        );
    }
}
