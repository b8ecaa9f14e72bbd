//! The safety envelope on the simulated plant: the sequence that once ran an arm away (the
//! stroke's edges, alternating, 40 times) in every mode, the stroke and saturation faults,
//! and a plant that stays physical.

use microgrip_config::{Config, EMBEDDED_SIM_RON};
use microgrip_control::arm::Mode;
use microgrip_wire::{Arm, Fault, FaultCode};
use microgripd::backend::{self, AnyBackend};
use microgripd::tick::{Tick, TickCommand};

fn tick(spec: &microgrip_config::Spec) -> Tick<AnyBackend> {
    Tick::new(spec, backend::open(spec).unwrap()).unwrap()
}

fn true_um(t: &Tick<AnyBackend>, arm: usize) -> f64 {
    match t.backend() {
        AnyBackend::Sim(b) => b.plant().arm(arm).true_deflection_um(),
        _ => unreachable!("the simulated plant"),
    }
}

#[test]
fn the_run_away_sequence_stays_in_the_envelope_without_a_fault_in_every_mode() {
    // The stroke's edges (sim.ron: +-5 um per arm, openings 90 and 110), alternating 40
    // times at gripctl's pace. The eq (6) plant without return-point memory ratcheted an arm
    // to 19.5 um here; a mode without integral action left the envelope on the steep
    // branches (issue #21: 8.31 um); an integral mode saturated where the worst branch needed
    // more than the voltage limit.
    let spec = Config::embedded_default();
    let m = spec.safety.stroke_margin_um;
    let a = &spec.gripper.arms[0];
    let (lo, hi) = (a.min_deflection_um - m, a.max_deflection_um + m);
    let closed = spec.gripper.opening_um([a.max_deflection_um; 2]);
    let open = spec.gripper.opening_um([a.min_deflection_um; 2]);
    for mode in [Mode::OpenLoop, Mode::Ppf, Mode::HacLac, Mode::Rst] {
        let mut t = tick(&spec);
        t.apply(TickCommand::SetMode(mode)).unwrap();
        let (mut lowest, mut highest, mut worst_true) = (0.0f64, 0.0f64, 0.0f64);
        for k in 0..80 {
            let opening = if k % 2 == 0 { closed } else { open };
            let d = t.gripper().deflections_for(opening);
            t.apply(TickCommand::SetDeflections {
                um: d,
                speed_um_s: 0.0,
                shaping: microgrip_wire::Shaping::Default,
            })
            .unwrap_or_else(|e| panic!("{mode}: step {k} refused: {e:?}"));
            // gripctl's pace: a command every 100 ms.
            for _ in 0..2000 {
                let s = t.step(0);
                assert_eq!(s.fault(), None, "{mode}: step {k}");
                for arm in [&s.left, &s.right] {
                    lowest = lowest.min(arm.measured_um);
                    highest = highest.max(arm.measured_um);
                }
                worst_true = worst_true
                    .max(true_um(&t, 0).abs())
                    .max(true_um(&t, 1).abs());
            }
        }
        eprintln!(
            "{mode}: measured {lowest:.2} to {highest:.2} um, largest true deflection {worst_true:.2} um"
        );
        assert!(
            lowest >= lo && highest <= hi,
            "{mode}: {lowest} to {highest} um, outside the envelope {lo} to {hi} um"
        );
        // The tip itself may run ahead of the measurement by F(s)'s lag (the stroke fault acts
        // on what the sensor shows), but it stays near the stroke.
        assert!(
            worst_true < hi + 1.0,
            "{mode}: the true deflection reached {worst_true} um"
        );
    }
}

#[test]
fn a_measured_deflection_beyond_the_stroke_faults_with_the_arm_and_is_driven_back_at_once() {
    // The stroke narrowed to +-2 um (margin 0.3). HAC/LAC tracks 1.9 um on the left arm
    // without overshoot: no fault. Open loop with its envelope removed (validation derives
    // one from the stroke; removing it in the validated spec is an arm steeper than its
    // model, which only the runtime monitor can catch) overshoots (hysteresis, ringing): the
    // fault names the arm, and that arm's voltage goes to 0 V at the slew limit, not over the
    // 200 ms stop ramp (issue #21: the arm stayed outside for ~25 ms).
    let text = EMBEDDED_SIM_RON
        .replacen(
            "min_deflection_um: -5.0,\n            max_deflection_um: 5.0,",
            "min_deflection_um: -2.0,\n            max_deflection_um: 2.0,",
            1,
        )
        .replacen("stroke_margin_um: 1.0,", "stroke_margin_um: 0.3,", 1);
    let mut spec = Config::from_ron(&text, "narrow.ron").unwrap();
    for arm in &mut spec.controller.arms {
        arm.guard = microgrip_control::arm::NoIntegralGuard::unguarded(&arm.limits);
    }
    let (hi, step_v) = (2.3, spec.controller.arms[0].limits.max_step_v);
    for (mode, want) in [
        (Mode::HacLac, None),
        (
            Mode::OpenLoop,
            Some(Fault::new(FaultCode::StrokeExceeded, Some(Arm::Left))),
        ),
    ] {
        let mut t = tick(&spec);
        t.apply(TickCommand::SetMode(mode)).unwrap();
        t.apply(TickCommand::SetDeflections {
            um: [1.9, 0.1],
            speed_um_s: 0.0,
            shaping: microgrip_wire::Shaping::Default,
        })
        .unwrap();
        let mut fault = None;
        for _ in 0..20_000 {
            if let Some(f) = t.step(0).fault() {
                fault = Some(f);
                break;
            }
        }
        assert_eq!(fault, want, "{mode}");
        if fault.is_none() {
            continue;
        }
        // From the fault on: the left arm's command falls by the slew step every tick to 0 V;
        // the right one ramps as a stop does; the left measurement is back inside within a
        // few ticks.
        let (mut prev, mut outside, mut right_prev) = (
            t.controller(0).last_command_v(),
            0,
            t.controller(1).last_command_v(),
        );
        assert!(prev > 10.0, "{prev} V at the fault");
        for k in 0..400 {
            let s = t.step(0);
            let v = s.left.command_v;
            let want_v = (prev - step_v).max(0.0);
            assert!((v - want_v).abs() < 1e-9, "tick {k}: {prev} -> {v} V");
            prev = v;
            if s.left.measured_um > hi {
                outside += 1;
            }
            // The right arm ramps no faster than the stop ramp (4000 ticks from ~1.5 V here).
            assert!(
                (right_prev - s.right.command_v).abs() < 0.01,
                "{right_prev}"
            );
            right_prev = s.right.command_v;
        }
        assert_eq!(prev, 0.0);
        assert!(outside < 40, "{outside} ticks outside after the fault");
        eprintln!("{mode}: outside the envelope for {outside} ticks after the fault");
    }
}

#[test]
fn a_command_held_at_its_limit_faults_as_saturated() {
    // 60 V of reach: 5 um (78 V at the nominal gain) is unreachable; HAC/LAC holds the limit
    // until the fault.
    // Validation refuses such a config (the stroke is out of reach of max_v), so the limit is
    // lowered in the validated spec: the situation of a real arm weaker than its config says,
    // which only the runtime monitor can catch.
    let mut spec = Config::embedded_default();
    spec.gripper.arms[0].limits.max_v = 60.0;
    spec.controller.arms[0].limits.max_v = 60.0;
    let mut t = tick(&spec);
    t.apply(TickCommand::SetDeflections {
        um: [5.0, 0.0],
        speed_um_s: 0.0,
        shaping: microgrip_wire::Shaping::Default,
    })
    .unwrap();
    // The ticks the left command has been at its high limit without a break.
    let (mut at, mut run) = (None, 0);
    for k in 0..10_000u32 {
        let s = t.step(0);
        if s.left.flags & microgrip_wire::arm_flags::LIMITED_HIGH != 0 {
            run += 1;
        } else {
            run = 0;
        }
        if let Some(f) = s.fault() {
            at = Some((k, f));
            break;
        }
    }
    let (k, f) = at.expect("a fault");
    assert_eq!(f, Fault::new(FaultCode::Saturated, Some(Arm::Left)));
    // 100 ms at the limit (sim.ron), counted from when the command reached it: the fault
    // comes on the tick after the limit's count, however long the (shaped) move took to get
    // there.
    let limit = spec.safety.saturation_limit_ticks;
    assert_eq!(limit, 2000);
    assert_eq!(
        run,
        limit + 1,
        "fault at tick {k} after {run} ticks at the limit"
    );
}
