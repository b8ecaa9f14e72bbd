//! A mode switch during a move. Issue #21's soak faulted `stroke-exceeded`: a switch from
//! HAC/LAC to RST during a fast shaped move restarted the reference at the measurement, at
//! rest, and nothing held the arm's momentum: it went 1.4 um past its trajectory, beyond the
//! stroke plus its margin. Between the two modes with integral action the motion now goes on
//! and only the feedback changes.

use microgrip_config::{Config, Spec};
use microgrip_control::arm::Mode;
use microgrip_wire::Shaping;
use microgripd::backend::{self, AnyBackend};
use microgripd::tick::{Tick, TickCommand};

fn tick(spec: &Spec) -> Tick<AnyBackend> {
    Tick::new(spec, backend::open(spec).unwrap()).unwrap()
}

/// From rest at the open edge to the closed edge in `from`, shaped or not; at `switch_after`
/// ticks into the move (mid-way, at speed) the mode becomes `to`. The highest measured
/// deflection, and how far the arm went past the reference it tracked.
fn switch_mid_move(
    spec: &Spec,
    from: Mode,
    to: Mode,
    shaping: Shaping,
    switch_after: u32,
) -> (f64, f64) {
    let mut t = tick(spec);
    let a = &spec.gripper.arms[0];
    t.apply(TickCommand::SetMode(from)).unwrap();
    let move_to = |t: &mut Tick<AnyBackend>, um: f64| {
        t.apply(TickCommand::SetDeflections {
            um: [um; 2],
            speed_um_s: 0.0,
            shaping,
        })
        .unwrap()
    };
    move_to(&mut t, a.min_deflection_um);
    for _ in 0..4000 {
        t.step(0);
    }
    move_to(&mut t, a.max_deflection_um);
    let (mut highest, mut past) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    for k in 0..4000 {
        if k == switch_after {
            t.apply(TickCommand::SetMode(to)).unwrap();
        }
        let s = t.step(0);
        assert_eq!(s.fault(), None, "{from} -> {to} {shaping:?}");
        highest = highest.max(s.left.measured_um);
        past = past.max(s.left.measured_um - s.left.reference_um.max(a.min_deflection_um));
    }
    (highest, past)
}

#[test]
fn a_switch_between_the_integral_modes_mid_move_keeps_the_arm_on_its_way() {
    let spec = Config::embedded_default();
    let edge = spec.gripper.arms[0].max_deflection_um;
    let mut report = Vec::new();
    for (from, to) in [(Mode::HacLac, Mode::Rst), (Mode::Rst, Mode::HacLac)] {
        for shaping in [Shaping::On, Shaping::Off] {
            // A shaped move is fastest ~1 ms in; the feedback alone a few ms in.
            for switch_after in [10, 20, 30, 60, 100] {
                let (highest, past) = switch_mid_move(&spec, from, to, shaping, switch_after);
                report.push((
                    highest,
                    format!(
                        "{from} -> {to} {shaping:?} at tick {switch_after}: highest {highest:.3} um, {past:.3} um past the reference"
                    ),
                ));
            }
        }
    }
    let text: Vec<&str> = report.iter().map(|(_, t)| t.as_str()).collect();
    eprintln!("{}", text.join("\n"));
    // At most a quarter of the stroke's margin past the edge: the motion went on.
    for (highest, line) in &report {
        assert!(
            *highest < edge + 0.25 * spec.safety.stroke_margin_um,
            "{line}"
        );
    }
}

#[test]
fn mode_switches_every_few_ms_during_moves_at_the_edges_never_fault() {
    // The soak's load in process: moves among the stroke's edges and the middle, a mode switch
    // between HAC/LAC and RST every 2 ms whether the arm moves or not.
    let spec = Config::embedded_default();
    let a = &spec.gripper.arms[0];
    let m = spec.safety.stroke_margin_um;
    let targets = [
        a.max_deflection_um,
        0.0,
        a.min_deflection_um,
        a.max_deflection_um * 0.9,
    ];
    for shaping in [Shaping::On, Shaping::Off] {
        let mut t = tick(&spec);
        t.apply(TickCommand::SetMode(Mode::HacLac)).unwrap();
        let (mut lo, mut hi) = (0.0f64, 0.0f64);
        for k in 0..60_000u32 {
            if k % 150 == 0 {
                let um = targets[(k / 150) as usize % targets.len()];
                t.apply(TickCommand::SetDeflections {
                    um: [um; 2],
                    speed_um_s: 0.0,
                    shaping,
                })
                .unwrap();
            }
            if k % 40 == 17 {
                let m = if t.mode() == Mode::HacLac {
                    Mode::Rst
                } else {
                    Mode::HacLac
                };
                t.apply(TickCommand::SetMode(m)).unwrap();
            }
            let s = t.step(0);
            assert_eq!(s.fault(), None, "{shaping:?}: tick {k}");
            lo = lo.min(s.left.measured_um);
            hi = hi.max(s.left.measured_um);
        }
        eprintln!("{shaping:?}: {lo:.3} to {hi:.3} um");
        assert!(
            lo > a.min_deflection_um - 0.5 * m && hi < a.max_deflection_um + 0.5 * m,
            "{shaping:?}: {lo} to {hi} um"
        );
    }
}
