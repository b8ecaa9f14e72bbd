//! Instruction-count harness for valgrind callgrind (run by `benches/callgrind.sh`): steps one
//! component `N` times inside a non-inlined function, after warm-up. Callgrind collects only
//! inside that function (`--toggle-collect`), so Ir / N is the cost of one step.
//!
//! Usage: step_cost <controller-hac-lac|controller-rst|controller-open-loop|plant-arm|plant-gripper> N

use microgrip_config::Config;
use microgrip_control::arm::{ArmController, Mode};
use microgrip_plant_sim::arm::ArmPlant;
use microgrip_plant_sim::gripper::GripperPlant;
use std::hint::black_box;

#[inline(never)]
fn measured_controller_steps(c: &mut ArmController, n: usize, y: f64) -> f64 {
    let mut acc = 0.0;
    for k in 0..n {
        acc += c
            .step(black_box(2.0), black_box(y + (k & 7) as f64 * 1e-3))
            .command_v;
    }
    acc
}

#[inline(never)]
fn measured_arm_plant_steps(p: &mut ArmPlant, n: usize) -> f64 {
    let mut acc = 0.0;
    for k in 0..n {
        acc += p.read().adc_v;
        p.write(black_box(if k & 1024 == 0 { 0.5 } else { -0.5 }), 0.0);
    }
    acc
}

#[inline(never)]
fn measured_gripper_plant_steps(p: &mut GripperPlant, n: usize) -> f64 {
    let mut acc = 0.0;
    for k in 0..n {
        acc += p.read()[0].adc_v;
        let u = if k & 1024 == 0 { 0.5 } else { -0.5 };
        p.write(black_box([u, u]));
    }
    acc
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let what = args
        .get(1)
        .map(String::as_str)
        .unwrap_or("controller-hac-lac");
    let n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(10_000);
    let cfg = Config::embedded_default();
    let out = match what {
        "controller-hac-lac" | "controller-rst" | "controller-open-loop" => {
            let mode = match what {
                "controller-hac-lac" => Mode::HacLac,
                "controller-rst" => Mode::Rst,
                _ => Mode::OpenLoop,
            };
            let mut c = ArmController::new(&cfg.arms[0]).unwrap();
            c.switch_mode(mode, 0.0, 0.0);
            measured_controller_steps(&mut c, 1000, 1.0); // warm-up (not collected: same fn, see script)
            measured_controller_steps(&mut c, n, 1.0)
        }
        "plant-arm" => {
            let mut p = ArmPlant::new(cfg.plant.arms[0]);
            measured_arm_plant_steps(&mut p, n)
        }
        "plant-gripper" => {
            let mut p = GripperPlant::new(cfg.plant);
            measured_gripper_plant_steps(&mut p, n)
        }
        other => {
            eprintln!("unknown component {other}");
            std::process::exit(2);
        }
    };
    println!("{out}");
}
