//! Instruction-count harness for valgrind callgrind (run by `benches/callgrind.sh`). Each
//! component is called through a `black_box`ed function pointer, so it exists out of line
//! whatever the inliner does elsewhere; callgrind collects only inside the component's own
//! functions (`--toggle-collect`), and the script divides by the number of calls.
//!
//! Usage: step_cost <controller-hac-lac|controller-rst|controller-open-loop|controller-hac-lac-ff|controller-rst-ff|arm-loops-hac-lac[-ff]|arm-loops-rst[-ff]|plant-arm|plant-gripper|full-tick|comedi-exchange> N [CONFIG]
//! (`comedi-exchange` needs a Comedi config and the device: `benches/callgrind.sh` starts the
//! emulated card and preloads the interposer.)

use microgrip_config::Config;
use microgrip_control::arm::ArmControllerDesign;
use microgrip_control::arm::{ArmCommand, ArmController, Mode};
use microgrip_core::{ArmLoop, ArmLoopCommand};
use microgrip_plant_sim::arm::{ArmPlant, ArmReading};
use microgrip_plant_sim::gripper::GripperPlant;
use microgripd::backend::comedi::ComediBackend;
use microgripd::backend::{self, AnyBackend, Backend};
use microgripd::control_loop::TickHooks;
use microgripd::rt_link::{RtEnd, link};
use microgripd::stats::SharedStats;
use microgripd::tick::{Tick, TickCommand};
use std::hint::black_box;

/// The whole tick of the daemon's control thread (one measured function): command poll,
/// read, both arms, write, sample hand-off.
#[inline(never)]
fn daemon_tick(tick: &mut Tick<AnyBackend>, rt: &mut RtEnd) -> f64 {
    rt.before_step(tick);
    let s = tick.step(0);
    TickHooks::<AnyBackend>::after_step(rt, &s);
    // One value out, as the daemon's loop keeps nothing of the record but the hand-off.
    s.left.command_v
}

/// The Comedi backend's exchange of one tick (both outputs and inputs, one instruction list).
#[inline(never)]
fn comedi_exchange(b: &mut ComediBackend, dac_v: f64) -> f64 {
    b.exchange([dac_v, -dac_v])
        .map(|v| v[0])
        .unwrap_or(f64::NAN)
}

/// One arm's plant tick (read, then write), as the simulated backend does it.
#[inline(never)]
fn arm_plant_tick(p: &mut ArmPlant, dac_v: f64) -> ArmReading {
    let r = p.read();
    p.write(dac_v, 0.0);
    r
}

/// Both arms' loops (`microgrip-core`'s ArmLoop) with this tick's measurements: the two-arm
/// step the firmware counts on the Cortex-M7 (tests/firmware_qemu.rs), here on the host.
#[inline(never)]
fn arm_loops_step(loops: &mut [ArmLoop; 2], y_um: [f64; 2]) -> [ArmCommand; 2] {
    microgrip_core::replay::step_both(loops, y_um)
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
        "controller-hac-lac"
        | "controller-rst"
        | "controller-open-loop"
        | "controller-hac-lac-ff"
        | "controller-rst-ff" => {
            let mode = match what {
                "controller-hac-lac" | "controller-hac-lac-ff" => Mode::HacLac,
                "controller-rst" | "controller-rst-ff" => Mode::Rst,
                _ => Mode::OpenLoop,
            };
            // In closed loop on the simulated arm with a +-2 um square-wave reference, so the
            // controller works in its linear regime (an open-loop harness winds it into the
            // voltage limit, where the anti-windup freezes the state and the cost is not the
            // real one). Only ArmController::step is collected.
            let mut c = ArmController::new(&cfg.controller.arms[0]).unwrap();
            c.switch_mode(mode, 0.0, 0.0);
            // The two-degree-of-freedom path (sim.ron designs it; off by default).
            assert!(c.set_shaping(what.ends_with("-ff"), 0.0, 0.0));
            let mut plant = ArmPlant::new(cfg.sim_plant().unwrap().arms[0]);
            let k_v = cfg.gripper.arms[0].physics.sensor_v_per_um;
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
        "arm-loops-hac-lac" | "arm-loops-hac-lac-ff" | "arm-loops-rst" | "arm-loops-rst-ff" => {
            // Both arms in closed loop on the simulated gripper, +-2 um moves every 2048 ticks
            // (the commands outside the measured function), plain or shaped.
            let mode = if what.starts_with("arm-loops-hac-lac") {
                Mode::HacLac
            } else {
                Mode::Rst
            };
            let shaping = if what.ends_with("-ff") {
                microgrip_wire::Shaping::On
            } else {
                microgrip_wire::Shaping::Off
            };
            let mut loops = [0, 1].map(|i| cfg.controller.arm_loop(i, &cfg.gripper, mode).unwrap());
            let mut plant = GripperPlant::new(*cfg.sim_plant().unwrap());
            let arms = cfg.gripper.arms;
            let f = black_box(arm_loops_step as fn(&mut [ArmLoop; 2], [f64; 2]) -> [ArmCommand; 2]);
            for k in 0..n {
                if k % 2048 == 0 {
                    let um = if k & 2048 == 0 { 2.0 } else { -2.0 };
                    for l in &mut loops {
                        l.command(ArmLoopCommand::MoveTo {
                            um,
                            speed_um_s: 0.0,
                            shaping,
                        });
                    }
                }
                let r = plant.read();
                let y = [0, 1].map(|i| arms[i].deflection_um(r[i].adc_v));
                let c = f(&mut loops, y);
                assert_eq!(c[0].shaped, what.ends_with("-ff"));
                plant.write([0, 1].map(|i| arms[i].dac_v(c[i].command_v)));
                acc += c[0].command_v;
            }
        }
        "plant-arm" => {
            let mut p = ArmPlant::new(cfg.sim_plant().unwrap().arms[0]);
            let f = black_box(arm_plant_tick as fn(&mut ArmPlant, f64) -> ArmReading);
            for k in 0..n {
                acc += f(&mut p, if k & 1024 == 0 { 0.5 } else { -0.5 }).adc_v;
            }
        }
        "plant-gripper" => {
            let mut p = GripperPlant::new(*cfg.sim_plant().unwrap());
            let f = black_box(gripper_plant_tick as fn(&mut GripperPlant, f64) -> f64);
            for k in 0..n {
                acc += f(&mut p, if k & 1024 == 0 { 0.5 } else { -0.5 });
            }
        }
        "full-tick" => {
            let shared = std::sync::Arc::new(SharedStats::default());
            let (mut rt, mut ipc) = link(16_384, shared);
            let mut tick = Tick::new(&cfg, backend::open(&cfg).unwrap()).unwrap();
            tick.apply(TickCommand::SetDeflections {
                um: [2.5, 2.5],
                speed_um_s: 0.0,
                shaping: microgrip_wire::Shaping::Default,
            })
            .unwrap();
            let f = black_box(daemon_tick as fn(&mut Tick<AnyBackend>, &mut RtEnd) -> f64);
            for k in 0..n {
                acc += f(&mut tick, &mut rt);
                // Drained outside the measured function, as the IPC thread would.
                if k % 1000 == 999 {
                    while ipc.samples.pop().is_some() {}
                }
            }
        }
        "comedi-exchange" => {
            let path = args
                .get(3)
                .expect("comedi-exchange needs a Comedi config file");
            let spec = Config::from_file(path).unwrap_or_else(|e| panic!("{e}"));
            let microgrip_config::BackendSpec::Comedi(c) = &spec.backend else {
                panic!("{path}: not a Comedi config");
            };
            let mut b = ComediBackend::open(
                c,
                &spec.gripper,
                &spec.safety,
                microgripd::backend::comedi::OpenOptions::CONTROL,
            )
            .unwrap_or_else(|e| panic!("{e}"));
            let f = black_box(comedi_exchange as fn(&mut ComediBackend, f64) -> f64);
            for k in 0..n {
                acc += f(&mut b, if k & 1024 == 0 { 0.5 } else { -0.5 });
            }
            assert!(acc.is_finite(), "an exchange failed");
        }
        other => {
            eprintln!("unknown component {other}");
            std::process::exit(2);
        }
    }
    println!("{acc}");
}
