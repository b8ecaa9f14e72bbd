//! Property: every configuration that validates is safe to run. Random configurations are
//! drawn around `config/sim.ron` (several numbers scaled by up to x3 either way, the loop
//! rate among 10, 20 and 40 kHz); each one that validates runs 10 000 ticks on the simulated
//! plant through every mode without a fault, with every command inside its voltage and slew
//! limits. Failures shrink to the fewest, smallest perturbations (proptest).

use microgrip_config::{BackendConfig, Config, EMBEDDED_SIM_RON};
use microgrip_control::arm::Mode;
use microgripd::backend;
use microgripd::tick::{Tick, TickCommand};
use proptest::prelude::*;

/// The numbers a perturbation may scale, by name (for the failure message).
const FIELDS: &[&str] = &[
    "gripper.rest_gap_um",
    "gripper.left.sensor_v_per_um",
    "gripper.left.max_v",
    "gripper.left.min_v",
    "gripper.left.slew_v_per_s",
    "gripper.left.max_deflection_um",
    "gripper.right.min_deflection_um",
    "gripper.right.amplifier_gain",
    "backend.Sim.plant.gain_scale",
    "backend.Sim.plant.frequency_scale",
    "backend.Sim.plant.creep_gain",
    "controller.alpha0_um_v",
    "controller.alpha_e_um_v",
    "controller.ppf.gain",
    "controller.ppf.wf_rad_s",
    "controller.ppf.zeta",
    "controller.hac.gain_per_s",
    "controller.hac.lead_s",
    "controller.hac.lag_s",
    "controller.rst.tc_ms",
    "controller.max_speed_um_s",
    "controller.bumpless_fade_ms",
    "safety.stop_ramp_ms",
    "safety.stroke_margin_um",
    "safety.saturation_limit_ms",
    "safety.sensor_max_v",
];

fn field(c: &mut Config, i: usize) -> &mut f64 {
    let BackendConfig::Sim(sim) = &mut c.backend else {
        unreachable!("sim.ron")
    };
    match i {
        0 => &mut c.gripper.rest_gap_um,
        1 => &mut c.gripper.left.sensor_v_per_um,
        2 => &mut c.gripper.left.max_v,
        3 => &mut c.gripper.left.min_v,
        4 => &mut c.gripper.left.slew_v_per_s,
        5 => &mut c.gripper.left.max_deflection_um,
        6 => &mut c.gripper.right.min_deflection_um,
        7 => &mut c.gripper.right.amplifier_gain,
        8 => &mut sim.plant.gain_scale,
        9 => &mut sim.plant.frequency_scale,
        10 => &mut sim.plant.creep_gain,
        11 => &mut c.controller.alpha0_um_v,
        12 => &mut c.controller.alpha_e_um_v,
        13 => &mut c.controller.ppf.gain,
        14 => &mut c.controller.ppf.wf_rad_s,
        15 => &mut c.controller.ppf.zeta,
        16 => &mut c.controller.hac.gain_per_s,
        17 => &mut c.controller.hac.lead_s,
        18 => &mut c.controller.hac.lag_s,
        19 => &mut c.controller.rst.tc_ms,
        20 => &mut c.controller.max_speed_um_s,
        21 => &mut c.controller.bumpless_fade_ms,
        22 => &mut c.safety.stop_ramp_ms,
        23 => &mut c.safety.stroke_margin_um,
        24 => &mut c.safety.saturation_limit_ms,
        25 => &mut c.safety.sensor_max_v,
        _ => unreachable!(),
    }
}

fn base() -> Config {
    Config::parse(EMBEDDED_SIM_RON, "sim.ron").expect("sim.ron parses")
}

/// Runs 10 000 ticks through every mode; Err names the first violation.
fn run(spec: &microgrip_config::Spec) -> Result<(), String> {
    let mut t = Tick::new(spec, backend::open(spec).map_err(|e| e.to_string())?)
        .map_err(|e| e.to_string())?;
    let g = *t.gripper();
    let arms = &spec.controller.arms;
    let dt = 1.0 / spec.loop_.rate_hz as f64;
    // Closed loops cross 80 % of the stroke each way. Open loop and PPF do not track: the
    // true plant's static gain decides where they go (a gain_scale of 2 doubles a step, and
    // the PPF-damped arm rings on top), and the stroke fault is what catches a large one
    // (tests/envelope.rs). They take small steps here, near where the closed loop left the arm.
    let plan: [(Mode, f64); 5] = [
        (Mode::HacLac, 0.8),
        (Mode::Rst, -0.8),
        (Mode::HacLac, 0.1),
        (Mode::Ppf, 0.15),
        (Mode::OpenLoop, 0.1),
    ];
    let mut last_v = [0.0f64; 2];
    for (k, (mode, frac)) in plan.iter().enumerate() {
        t.apply(TickCommand::SetMode(*mode))
            .map_err(|e| format!("set mode {mode}: {e:?}"))?;
        let um = [0, 1].map(|i| {
            let a = &g.arms[i];
            if *frac >= 0.0 {
                frac * a.max_deflection_um
            } else {
                -frac * a.min_deflection_um
            }
        });
        t.apply(TickCommand::SetDeflections {
            um,
            speed_um_s: 0.0,
            shaping: microgrip_wire::Shaping::Default,
        })
        .map_err(|e| format!("set deflections {um:?}: {e:?}"))?;
        for n in 0..2000 {
            let s = t.step(0);
            if let Some(f) = s.fault() {
                return Err(format!("{mode} (phase {k}), tick {n}: fault {f}"));
            }
            for (i, a) in [s.left, s.right].iter().enumerate() {
                let l = &arms[i].limits;
                let v = a.command_v;
                if !(l.min_v..=l.max_v).contains(&v) {
                    return Err(format!(
                        "{mode}: arm {i} at {v} V outside [{}, {}]",
                        l.min_v, l.max_v
                    ));
                }
                let step = (v - last_v[i]).abs();
                if step > l.max_step_v * (1.0 + 1e-9) + 1e-12 {
                    return Err(format!(
                        "{mode}: arm {i} stepped {step} V in one tick (slew limit {} V/s)",
                        l.max_step_v / dt
                    ));
                }
                last_v[i] = v;
            }
        }
    }
    Ok(())
}

#[test]
fn the_unperturbed_config_passes_the_property() {
    let spec = base().validate("sim.ron").unwrap();
    run(&spec).unwrap();
}

proptest! {
    #![proptest_config(ProptestConfig {
        // PROPTEST_CASES overrides (a longer search: PROPTEST_CASES=2000).
        cases: std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(48),
        max_global_rejects: 4096,
        ..ProptestConfig::default()
    })]

    #[test]
    fn whatever_validates_runs_without_a_fault_inside_the_limits(
        edits in prop::collection::vec((0..FIELDS.len(), -0.477f64..0.477), 1..5),
        rate in prop::sample::select(vec![10_000u32, 20_000, 40_000]),
    ) {
        let mut c = base();
        c.loop_.rate_hz = rate;
        for &(i, log10) in &edits {
            *field(&mut c, i) *= 10f64.powf(log10);
        }
        let described: Vec<String> = edits
            .iter()
            .map(|&(i, l)| format!("{} x{:.3}", FIELDS[i], 10f64.powf(l)))
            .collect();
        let spec = c.validate("perturbed.ron");
        if std::env::var_os("PROPERTY_TRACE").is_some() {
            eprintln!("{} {described:?}", if spec.is_ok() { "VALID" } else { "REJECTED" });
        }
        prop_assume!(spec.is_ok());
        let spec = spec.unwrap();
        if let Err(e) = run(&spec) {
            return Err(TestCaseError::fail(format!("{e}\nconfig: rate {rate} Hz, {described:?}")));
        }
    }
}
