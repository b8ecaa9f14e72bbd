//! No arm loop (`microgrip-core`'s ArmLoop: shaper, controller, limits) or plant step
//! allocates: a counting global allocator over many steps after warm-up, in every controller
//! mode, shaped and not, through mode switches, moves, stops and the feedforward's catch-up
//! over missed periods.

#[path = "common/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::{Counting, count, counting};
use microgrip_config::Config;
use microgrip_control::arm::Mode;
use microgrip_core::{ArmLoop, ArmLoopCommand};
use microgrip_plant_sim::gripper::GripperPlant;
use microgrip_wire::Shaping;

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn arm_loop_and_plant_steps_do_not_allocate() {
    let spec = Config::embedded_default();
    let mut plant = GripperPlant::new(*spec.sim_plant().unwrap());
    // The daemon's own loops (`microgrip-core`'s ArmLoop, built as the daemon builds them).
    let mut arm_loops = [0, 1].map(|i| {
        spec.controller
            .arm_loop(i, &spec.gripper, Mode::Off)
            .unwrap()
    });
    let arms = spec.gripper.arms;
    // Returns the number of arms the feedforward shaped this tick.
    let tick = |plant: &mut GripperPlant, arm_loops: &mut [ArmLoop; 2]| {
        let y = plant.read();
        let mut dac = [0.0; 2];
        let mut shaped = 0;
        for i in 0..2 {
            let cmd = arm_loops[i].step(arms[i].deflection_um(y[i].adc_v));
            dac[i] = arms[i].dac_v(cmd.command_v);
            shaped += cmd.shaped as usize;
        }
        plant.write(dac);
        shaped
    };
    let both = |arm_loops: &mut [ArmLoop; 2], c: ArmLoopCommand| {
        for a in arm_loops.iter_mut() {
            a.command(c);
        }
    };
    for _ in 0..1000 {
        tick(&mut plant, &mut arm_loops);
    }
    counting(true);
    let before = count();
    let (mut ticks, mut shaped_steps) = (0, 0);
    for mode in [
        Mode::OpenLoop,
        Mode::Ppf,
        Mode::HacLac,
        Mode::Rst,
        Mode::HacLac,
        Mode::Off,
    ] {
        both(&mut arm_loops, ArmLoopCommand::SetMode(mode));
        for k in 0..20_000 {
            // Moves in every mode; the second half of each tracking mode's through the
            // feedforward (sim.ron designs it), with the catch-up over missed periods every 50
            // ticks.
            let shaping = if k >= 5_000 && mode.has_integral_action() {
                Shaping::On
            } else {
                Shaping::Off
            };
            if k == 0 || k == 5_000 || k == 10_000 {
                let um = if k < 10_000 { 2.0 } else { -1.0 };
                both(
                    &mut arm_loops,
                    ArmLoopCommand::MoveTo {
                        um,
                        speed_um_s: 0.0,
                        shaping,
                    },
                );
            }
            if k % 50 == 0 {
                for a in arm_loops.iter_mut() {
                    a.skip(3);
                }
            }
            shaped_steps += tick(&mut plant, &mut arm_loops);
            ticks += 1;
        }
    }
    both(&mut arm_loops, ArmLoopCommand::Stop { ramp_ticks: 100 });
    for _ in 0..200 {
        tick(&mut plant, &mut arm_loops);
    }
    let allocs = count() - before;
    // The counter does count: a Vec allocates.
    let v: Vec<u8> = Vec::with_capacity(16);
    let counted = count() - before - allocs;
    counting(false);
    assert_eq!(allocs, 0, "{allocs} allocations in {ticks} ticks");
    // The feedforward ran (the test covers the shaped path, not only the feedback): the
    // second half of HAC/LAC, RST, HAC/LAC, both arms.
    assert_eq!(shaped_steps, 3 * 15_000 * 2, "shaped steps");
    assert_eq!(counted, 1, "the counter saw the Vec ({})", v.capacity());
}
