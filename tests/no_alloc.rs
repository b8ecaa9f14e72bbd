//! No controller or plant step allocates: a counting global allocator over many steps after
//! warm-up, in every controller mode, shaped and not, through mode switches and the
//! feedforward's catch-up over missed periods.

#[path = "common/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::{Counting, count, counting};
use microgrip_config::Config;
use microgrip_control::arm::{ArmController, Mode};
use microgrip_plant_sim::gripper::GripperPlant;

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn controller_and_plant_steps_do_not_allocate() {
    let spec = Config::embedded_default();
    let mut plant = GripperPlant::new(*spec.sim_plant().unwrap());
    let mut ctrl = [
        ArmController::new(&spec.controller.arms[0]).unwrap(),
        ArmController::new(&spec.controller.arms[1]).unwrap(),
    ];
    let arms = spec.gripper.arms;
    let tick = |plant: &mut GripperPlant, ctrl: &mut [ArmController; 2], r: f64| {
        let y = plant.read();
        let mut dac = [0.0; 2];
        for i in 0..2 {
            dac[i] = arms[i].dac_v(ctrl[i].step(r, arms[i].deflection_um(y[i].adc_v)).command_v);
        }
        plant.write(dac);
    };
    for _ in 0..1000 {
        tick(&mut plant, &mut ctrl, 0.0);
    }
    counting(true);
    let before = count();
    let mut ticks = 0;
    for mode in [
        Mode::OpenLoop,
        Mode::Ppf,
        Mode::HacLac,
        Mode::Rst,
        Mode::HacLac,
        Mode::Off,
    ] {
        for c in ctrl.iter_mut() {
            c.switch_mode(mode, 1.0, 0.0);
        }
        for k in 0..20_000 {
            let r = if k < 10_000 { 2.0 } else { -1.0 };
            // The second half of each tracking mode through the feedforward (sim.ron designs
            // it), with the catch-up over missed periods every 50 ticks.
            if k == 5_000 {
                for c in ctrl.iter_mut() {
                    c.set_shaping(matches!(mode, Mode::HacLac | Mode::Rst), 2.0, 2.0);
                }
            }
            if k % 50 == 0 {
                for c in ctrl.iter_mut() {
                    c.advance_feedforward(r);
                }
            }
            tick(&mut plant, &mut ctrl, r);
            ticks += 1;
        }
    }
    for c in ctrl.iter_mut() {
        c.stop(100);
    }
    for _ in 0..200 {
        tick(&mut plant, &mut ctrl, 0.0);
    }
    let allocs = count() - before;
    // The counter does count: a Vec allocates.
    let v: Vec<u8> = Vec::with_capacity(16);
    let counted = count() - before - allocs;
    counting(false);
    assert_eq!(allocs, 0, "{allocs} allocations in {ticks} ticks");
    assert_eq!(counted, 1, "the counter saw the Vec ({})", v.capacity());
}
