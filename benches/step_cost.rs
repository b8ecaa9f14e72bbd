//! Instruction-count harness for valgrind callgrind (run by `benches/callgrind.sh`). Each
//! component is called through a `black_box`ed function pointer, so it exists out of line
//! whatever the inliner does elsewhere; callgrind collects only inside the component's own
//! functions (`--toggle-collect`), and the script divides by the number of calls.
//!
//! Usage: step_cost <controller-hac-lac|controller-rst|controller-open-loop|plant-arm|plant-gripper|full-tick> N

use microgrip_config::Config;
use microgrip_control::arm::{ArmCommand, ArmController, Mode};
use microgrip_plant_sim::arm::{ArmPlant, ArmReading};
use microgrip_plant_sim::gripper::GripperPlant;
use microgripd::backend::sim::SimBackend;
use microgripd::control_loop::{SharedStats, TickHooks};
use microgripd::rt_link::{RtEnd, link};
use microgripd::tick::{Tick, TickCommand, TickSample};
use std::hint::black_box;

/// The whole tick of the daemon's control thread (one measured function): command poll,
/// read, both arms, write, sample hand-off.
#[inline(never)]
fn daemon_tick(tick: &mut Tick<SimBackend>, rt: &mut RtEnd) -> TickSample {
    rt.before_step(tick);
    let s = tick.step();
    TickHooks::<SimBackend>::after_step(rt, &s, 0);
    s
}

/// One arm's plant tick (read, then write), as the simulated backend does it.
#[inline(never)]
fn arm_plant_tick(p: &mut ArmPlant, dac_v: f64) -> ArmReading {
    let r = p.read();
    p.write(dac_v, 0.0);
    r
}

#[inline(never)]
fn gripper_plant_tick(p: &mut GripperPlant, dac_v: f64) -> f64 {
    let r = p.read();
    p.write([dac_v, dac_v]);
    r[0].adc_v
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let what = args
        .get(1)
        .map(String::as_str)
        .unwrap_or("controller-hac-lac");
    let n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(10_000);
    let cfg = Config::embedded_default();
    let mut acc = 0.0;
    match what {
        "controller-hac-lac" | "controller-rst" | "controller-open-loop" => {
            let mode = match what {
                "controller-hac-lac" => Mode::HacLac,
                "controller-rst" => Mode::Rst,
                _ => Mode::OpenLoop,
            };
            // In closed loop on the simulated arm with a +-2 um square-wave reference, so the
            // controller works in its linear regime (an open-loop harness winds it into the
            // voltage limit, where the anti-windup freezes the state and the cost is not the
            // real one). Only ArmController::step is collected.
            let mut c = ArmController::new(&cfg.arms[0]).unwrap();
            c.switch_mode(mode, 0.0, 0.0);
            let mut plant = ArmPlant::new(cfg.plant.arms[0]);
            let k_v = cfg.config.arms.left.sensor_v_per_um;
            let step: fn(&mut ArmController, f64, f64) -> ArmCommand = ArmController::step;
            let step = black_box(step);
            for k in 0..n {
                let y = plant.read().adc_v / k_v;
                let r = if k & 2048 == 0 { 2.0 } else { -2.0 };
                let u = step(&mut c, r, y).command_v;
                assert!(
                    u.abs() < 99.0,
                    "limited: the measurement would not be the linear regime"
                );
                plant.write(u / 50.0, 0.0);
                acc += u;
            }
        }
        "plant-arm" => {
            let mut p = ArmPlant::new(cfg.plant.arms[0]);
            let f = black_box(arm_plant_tick as fn(&mut ArmPlant, f64) -> ArmReading);
            for k in 0..n {
                acc += f(&mut p, if k & 1024 == 0 { 0.5 } else { -0.5 }).adc_v;
            }
        }
        "plant-gripper" => {
            let mut p = GripperPlant::new(cfg.plant);
            let f = black_box(gripper_plant_tick as fn(&mut GripperPlant, f64) -> f64);
            for k in 0..n {
                acc += f(&mut p, if k & 1024 == 0 { 0.5 } else { -0.5 });
            }
        }
        "full-tick" => {
            let shared = std::sync::Arc::new(SharedStats::default());
            let (mut rt, mut ipc) = link(16_384, shared);
            let mut tick = Tick::new(&cfg, SimBackend::new(cfg.plant)).unwrap();
            tick.apply(TickCommand::SetDeflections {
                um: [2.5, 2.5],
                speed_um_s: 0.0,
            })
            .unwrap();
            let f = black_box(daemon_tick as fn(&mut Tick<SimBackend>, &mut RtEnd) -> TickSample);
            for k in 0..n {
                acc += f(&mut tick, &mut rt).command_v[0];
                // Drained outside the measured function, as the IPC thread would.
                if k % 1000 == 999 {
                    while ipc.samples.pop().is_some() {}
                }
            }
        }
        other => {
            eprintln!("unknown component {other}");
            std::process::exit(2);
        }
    }
    println!("{acc}");
}
