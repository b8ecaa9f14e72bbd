//! Ordinary command sequences at the stroke's edges, in every mode, on the simulated plant
//! through the daemon's tick: none may fault, and none may take a measured deflection outside
//! the stroke's envelope (the stroke plus `safety.stroke_margin_um`).
//!
//! Issue #21 found two that did: `gripctl open 112 --wait 0.05; open 100; open 88` saturated
//! an arm (the stroke was out of reach on the hysteresis's worst branch, while validation
//! checked it at the nominal gain), and in mode `ppf` a command inside the stroke peaked at
//! 8.08 um against an envelope of 7 um (no integral action: the static gain is the branch's,
//! times the positive feedback's amplification).

use microgrip_config::{Config, Spec};
use microgrip_control::arm::Mode;
use microgrip_wire::{Fault, Shaping};
use microgripd::backend::{self, AnyBackend};
use microgripd::tick::{Tick, TickCommand};

fn tick(spec: &Spec) -> Tick<AnyBackend> {
    Tick::new(spec, backend::open(spec).unwrap()).unwrap()
}

/// What a sequence did: the widest measured deflections of both arms, and the first fault.
#[derive(Debug, Default)]
struct Reach {
    lowest_um: f64,
    highest_um: f64,
    fault: Option<Fault>,
}

/// Runs `steps` (opening um, and the mode to switch to first, if any), each held for `hold`
/// ticks: longer than `safety.saturation_limit_ms` (2000 ticks in sim.ron), so that an edge
/// the arm cannot hold faults.
fn run(
    t: &mut Tick<AnyBackend>,
    steps: &[(f64, Option<Mode>)],
    shaping: Shaping,
    hold: u32,
) -> Reach {
    let mut r = Reach::default();
    for &(opening, mode) in steps {
        if r.fault.is_some() {
            break;
        }
        if let Some(m) = mode {
            t.apply(TickCommand::SetMode(m)).unwrap();
        }
        let um = t.gripper().deflections_for(opening);
        t.apply(TickCommand::SetDeflections {
            um,
            speed_um_s: 0.0,
            shaping,
        })
        .unwrap_or_else(|e| panic!("opening {opening}: refused by the tick: {e:?}"));
        for _ in 0..hold {
            let s = t.step(0);
            for a in [&s.left, &s.right] {
                r.lowest_um = r.lowest_um.min(a.measured_um);
                r.highest_um = r.highest_um.max(a.measured_um);
            }
            if r.fault.is_none() {
                r.fault = s.fault();
            }
        }
    }
    r
}

fn envelope(spec: &Spec) -> (f64, f64) {
    let m = spec.safety.stroke_margin_um;
    let a = &spec.gripper.arms;
    (
        a[0].min_deflection_um.min(a[1].min_deflection_um) - m,
        a[0].max_deflection_um.max(a[1].max_deflection_um) + m,
    )
}

/// The openings of both arms at their stroke's edges (the gripper opened and closed as far
/// as the configuration allows).
fn edges(spec: &Spec) -> (f64, f64) {
    let g = &spec.gripper;
    let a = &g.arms[0];
    (
        g.opening_um([a.min_deflection_um; 2]),
        g.opening_um([a.max_deflection_um; 2]),
    )
}

#[test]
fn the_issue_sequence_settles_in_every_mode_without_a_fault() {
    let spec = Config::embedded_default();
    let (open_um, closed_um) = edges(&spec);
    let rest = spec.gripper.rest_gap_um;
    let (lo, hi) = envelope(&spec);
    let mut failed = Vec::new();
    for mode in Mode::ALL.into_iter().filter(|m| *m != Mode::Off) {
        for shaping in [Shaping::Default, Shaping::Off] {
            let mut t = tick(&spec);
            t.apply(TickCommand::SetMode(mode)).unwrap();
            let r = run(
                &mut t,
                &[
                    (open_um, None),
                    (rest, None),
                    (closed_um, None),
                    (rest, None),
                ],
                shaping,
                4000,
            );
            eprintln!(
                "{mode} shaping {shaping:?}: {:.3} to {:.3} um, fault {:?}",
                r.lowest_um, r.highest_um, r.fault
            );
            if r.fault.is_some() || r.lowest_um < lo || r.highest_um > hi {
                failed.push(format!("{mode} {shaping:?}: {r:?}"));
            }
        }
    }
    assert!(
        failed.is_empty(),
        "outside {lo} to {hi} um or faulted: {failed:#?}"
    );
}

#[test]
fn cycling_every_mode_at_the_stroke_edges_stays_inside_the_envelope() {
    let spec = Config::embedded_default();
    let (open_um, closed_um) = edges(&spec);
    let (lo, hi) = envelope(&spec);
    let modes = [Mode::OpenLoop, Mode::Ppf, Mode::HacLac, Mode::Rst];
    let mut steps = Vec::new();
    // Every mode entered at each edge, then both edges in it, twice over.
    for _ in 0..2 {
        for &m in &modes {
            for &(a, b) in &[(open_um, closed_um), (closed_um, open_um)] {
                steps.push((a, Some(m)));
                steps.push((b, None));
                steps.push((a, None));
            }
        }
    }
    for shaping in [Shaping::Default, Shaping::Off] {
        let mut t = tick(&spec);
        let r = run(&mut t, &steps, shaping, 4000);
        eprintln!(
            "every mode, shaping {shaping:?}: {:.3} to {:.3} um, fault {:?}",
            r.lowest_um, r.highest_um, r.fault
        );
        assert_eq!(r.fault, None, "{shaping:?}");
        assert!(
            r.lowest_um >= lo && r.highest_um <= hi,
            "{shaping:?}: {:.3} to {:.3} um, outside {lo} to {hi}",
            r.lowest_um,
            r.highest_um
        );
    }
}
