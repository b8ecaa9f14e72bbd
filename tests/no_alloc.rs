//! No controller or plant `step` allocates: a counting global allocator over many steps after
//! warm-up, in every controller mode and through mode switches.

use microgrip_config::Config;
use microgrip_control::arm::{ArmController, Mode};
use microgrip_plant_sim::gripper::GripperPlant;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn controller_and_plant_steps_do_not_allocate() {
    let cfg = Config::embedded_default();
    let mut plant = GripperPlant::new(cfg.plant);
    let mut ctrl = [
        ArmController::new(&cfg.arms[0]).unwrap(),
        ArmController::new(&cfg.arms[1]).unwrap(),
    ];
    let cal = [
        cfg.config.arms.left.sensor_v_per_um,
        cfg.config.arms.right.sensor_v_per_um,
    ];
    let gain = [
        cfg.config.arms.left.amplifier_gain,
        cfg.config.arms.right.amplifier_gain,
    ];
    let tick = |plant: &mut GripperPlant, ctrl: &mut [ArmController; 2], r: f64| {
        let y = plant.read();
        let mut dac = [0.0; 2];
        for i in 0..2 {
            dac[i] = ctrl[i].step(r, y[i].adc_v / cal[i]).command_v / gain[i];
        }
        plant.write(dac);
    };
    for _ in 0..1000 {
        tick(&mut plant, &mut ctrl, 0.0);
    }
    let before = ALLOCS.load(Ordering::Relaxed);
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
            tick(&mut plant, &mut ctrl, if k < 10_000 { 2.0 } else { -1.0 });
            ticks += 1;
        }
    }
    for c in ctrl.iter_mut() {
        c.stop(100);
    }
    for _ in 0..200 {
        tick(&mut plant, &mut ctrl, 0.0);
    }
    let allocs = ALLOCS.load(Ordering::Relaxed) - before;
    assert_eq!(allocs, 0, "{allocs} allocations in {ticks} ticks");
    // The counter does count: a Vec allocates.
    let v: Vec<u8> = Vec::with_capacity(16);
    assert!(ALLOCS.load(Ordering::Relaxed) > before, "{}", v.capacity());
}
