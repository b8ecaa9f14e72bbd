//! The safety envelope on the simulated plant: the sequence that ran an arm away (gripctl open
//! 88 / open 112, alternating, 40 times: each arm +-6 um, the stroke's edges) in every mode,
//! the stroke and saturation faults, and a plant that stays physical.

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
fn the_run_away_sequence_stays_in_the_envelope_or_faults_in_every_mode() {
    let spec = Config::embedded_default();
    let (lo, hi) = (-6.0 - 1.0, 6.0 + 1.0); // stroke +- margin (sim.ron)
    for mode in [Mode::OpenLoop, Mode::Ppf, Mode::HacLac, Mode::Rst] {
        let mut t = tick(&spec);
        t.apply(TickCommand::SetMode(mode)).unwrap();
        let (mut worst_measured, mut worst_true) = (0.0f64, 0.0f64);
        let mut fault = None;
        'sequence: for k in 0..80 {
            let opening = if k % 2 == 0 { 88.0 } else { 112.0 };
            let d = t.gripper().deflections_for(opening);
            if t.apply(TickCommand::SetDeflections {
                um: d,
                speed_um_s: 0.0,
                shaping: microgrip_wire::Shaping::Default,
            })
            .is_err()
            {
                break 'sequence;
            }
            // gripctl's pace: a command every 100 ms.
            for _ in 0..2000 {
                let s = t.step(0);
                if let Some(f) = s.fault() {
                    fault = Some(f);
                    break 'sequence;
                }
                worst_measured = worst_measured
                    .max(s.left.measured_um.abs())
                    .max(s.right.measured_um.abs());
                worst_true = worst_true
                    .max(true_um(&t, 0).abs())
                    .max(true_um(&t, 1).abs());
            }
        }
        eprintln!(
            "{mode}: fault {}, largest deflection measured {worst_measured:.2} um, true {worst_true:.2} um",
            fault.map_or("none".into(), |f: Fault| f.to_string())
        );
        match fault {
            None => assert!(
                worst_measured <= hi,
                "{mode}: {worst_measured} um without a fault"
            ),
            Some(f) => {
                assert!(
                    matches!(f.code, FaultCode::StrokeExceeded | FaultCode::Saturated),
                    "{mode}: {f}"
                );
                // The outputs ramp to 0 V (200 ms) and the piezo comes back toward its remanence
                // (no real piezo stays at 14.5 um with 0 V applied).
                for _ in 0..6000 {
                    t.step(0);
                }
                assert!(t.is_parked(), "{mode}: parked");
                for arm in 0..2 {
                    let y = true_um(&t, arm);
                    assert!(y.abs() < 3.0, "{mode}: arm {arm} at {y} um with 0 V");
                }
            }
        }
        // The tip itself may run ahead of the measurement by F(s)'s lag (the fault acts on what
        // the sensor shows), but it stays near the stroke; the eq (6) plant ran to 19.5 um here.
        assert!(
            worst_true < hi + 2.0,
            "{mode}: the true deflection reached {worst_true} um"
        );
        assert!(lo < -hi + 1e-9);
    }
}

#[test]
fn a_measured_deflection_beyond_the_stroke_faults_with_the_arm() {
    // The stroke narrowed to +-2 um (margin 0.3). HAC/LAC tracks 1.9 um on the left arm
    // without overshoot: no fault. Open loop overshoots it (hysteresis, ringing): the fault
    // names the arm.
    let text = EMBEDDED_SIM_RON
        .replacen(
            "min_deflection_um: -6.0,\n            max_deflection_um: 6.0,",
            "min_deflection_um: -2.0,\n            max_deflection_um: 2.0,",
            1,
        )
        .replacen("stroke_margin_um: 1.0,", "stroke_margin_um: 0.3,", 1);
    let spec = Config::from_ron(&text, "narrow.ron").unwrap();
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
            um: [1.9, 0.0],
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
    }
}

#[test]
fn a_command_held_at_its_limit_faults_as_saturated() {
    // 60 V of reach: 6 um (95 V) is unreachable; HAC/LAC holds the limit until the fault.
    // Validation refuses such a config (the stroke is out of reach of max_v), so the limit is
    // lowered in the validated spec: the situation of a real arm weaker than its config says,
    // which only the runtime monitor can catch.
    let mut spec = Config::embedded_default();
    spec.gripper.arms[0].limits.max_v = 60.0;
    spec.controller.arms[0].limits.max_v = 60.0;
    let mut t = tick(&spec);
    t.apply(TickCommand::SetDeflections {
        um: [6.0, 0.0],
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
