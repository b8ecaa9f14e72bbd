//! The feedforward's hysteresis model against the simulated piezo it compensates, through the
//! daemon's tick (in process: the loop's dither at rest, which decides what the model
//! remembers, is the same in every run). The model is driven by the commands the controller
//! applies; the plant by the same commands through its 16-bit DAC. A fresh loop holds 0 um
//! with a dither of a few millivolts, makes a first excursion and comes back, then takes the
//! 5 um shaped opening step.
//!
//! When the dither's first reversal stayed in the model's memory for ever, the branch back
//! from the excursion closed onto it: the model sat up to 0.38 um off the plant at the start
//! (the DAC-quantized plant never saw the dither), and the step took up to 6.6 ms in HAC/LAC
//! (`control/src/hysteresis.rs` now wipes the first reversal out past its mirror image).

use microgrip_config::{Config, EMBEDDED_SIM_RON};
use microgrip_control::arm::Mode;
use microgrip_wire::Shaping;
use microgripd::backend::{self, AnyBackend};
use microgripd::tick::{Tick, TickCommand};

const REST_GAP_UM: f64 = 100.0;

fn open_to(t: &mut Tick<AnyBackend>, opening_um: f64, shaping: Shaping) {
    let d = t.gripper().deflections_for(opening_um);
    t.apply(TickCommand::SetDeflections {
        um: d,
        speed_um_s: 0.0,
        shaping,
    })
    .unwrap();
}

fn run(t: &mut Tick<AnyBackend>, ticks: usize) {
    for _ in 0..ticks {
        let s = t.step(0);
        assert!(s.fault().is_none(), "{:?}", s.fault());
    }
}

/// Model minus plant (um), per arm.
fn model_error_um(t: &Tick<AnyBackend>) -> [f64; 2] {
    let AnyBackend::Sim(b) = t.backend() else {
        unreachable!("sim.ron")
    };
    [0, 1].map(|i| {
        t.controller(i).hysteresis_model().unwrap().output_um() - b.plant().arm(i).hysteresis_um()
    })
}

#[test]
fn after_a_first_excursion_the_model_is_on_the_plant_s_branch_and_the_step_meets_3_ms() {
    let spec = Config::parse(EMBEDDED_SIM_RON, "sim.ron")
        .unwrap()
        .validate("sim.ron")
        .unwrap();
    assert_eq!(spec.gripper.rest_gap_um, REST_GAP_UM);
    let target_um = 95.0;
    for mode in [Mode::HacLac, Mode::Rst] {
        for before_um in [95.0, 96.0, 97.0, 103.0, 106.0] {
            for rest_ticks in [1000, 4000] {
                let case = format!("{mode}, {rest_ticks} ticks at rest, then to {before_um} um");
                let mut t = Tick::new(&spec, backend::open(&spec).unwrap()).unwrap();
                t.apply(TickCommand::SetMode(mode)).unwrap();
                run(&mut t, rest_ticks);
                open_to(&mut t, before_um, Shaping::Default);
                run(&mut t, 8000);
                open_to(&mut t, REST_GAP_UM, Shaping::Default);
                run(&mut t, 8000);
                let before_step = model_error_um(&t);
                open_to(&mut t, target_um, Shaping::On);
                let mut last_out = None;
                for k in 0..1200 {
                    let s = t.step(0);
                    assert!(s.fault().is_none(), "{case}: {:?}", s.fault());
                    if (s.opening_um - target_um).abs() > 0.05 * (REST_GAP_UM - target_um) {
                        last_out = Some(k);
                    }
                }
                // Compared at rest: while moving, the model is a tick ahead of the plant (it
                // takes this tick's command, the plant gets it at the next exchange).
                let after_step = model_error_um(&t);
                let t5_ms = (last_out.expect("the step moved") + 1) as f64 / 20.0;
                eprintln!(
                    "{case}: model - plant {:+.4} / {:+.4} um before the step, \
                     {:+.4} / {:+.4} after; t5 {t5_ms:.2} ms",
                    before_step[0], before_step[1], after_step[0], after_step[1]
                );
                for e in before_step.iter().chain(&after_step) {
                    assert!(
                        e.abs() < 0.01,
                        "{case}: the model is {e:+.3} um off the plant"
                    );
                }
                assert!(t5_ms <= 3.0, "{case}: t5 {t5_ms:.2} ms");
            }
        }
    }
}
