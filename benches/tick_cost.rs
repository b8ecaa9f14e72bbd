//! Wall-clock cost of the tick's parts (criterion). Deterministic instruction counts of the same
//! parts come from `benches/callgrind.sh`; host steal makes these wall-clock figures noisy.
//!
//! cargo bench --bench tick_cost

use criterion::{Criterion, criterion_group, criterion_main};
use microgrip_config::Config;
use microgrip_control::arm::ArmControllerDesign;
use microgrip_control::arm::{ArmController, Mode};
use microgrip_plant_sim::arm::ArmPlant;
use microgrip_plant_sim::gripper::GripperPlant;
use microgrip_wire::State;
use microgripd::backend::{self, AnyBackend};
use microgripd::control_loop::TickHooks;
use microgripd::ipc::server::DaemonPorts;
use microgripd::rt_link::{LinkCommand, link};
use microgripd::stats::SharedStats;
use microgripd::tick::{Tick, TickCommand};
use std::hint::black_box;
use std::sync::Arc;

/// Controller step in closed loop with the simulated arm (a +-2 um square-wave reference keeps
/// it in its linear regime; fed a measurement that never responds, it winds into the voltage
/// limit, where the anti-windup freezes the state and the step is artificially cheap). The
/// figure includes one arm's plant step: subtract `plant_step/arm`.
fn controllers(c: &mut Criterion) {
    let cfg = Config::embedded_default();
    let k_v = cfg.gripper.arms[0].physics.sensor_v_per_um;
    for mode in [Mode::HacLac, Mode::Rst, Mode::OpenLoop] {
        let mut ctrl = ArmController::new(&cfg.controller.arms[0]).unwrap();
        ctrl.switch_mode(mode, 0.0, 0.0);
        let mut plant = ArmPlant::new(cfg.sim_plant().unwrap().arms[0]);
        let mut k = 0u32;
        c.bench_function(&format!("controller_and_arm_plant/{}", mode.name()), |b| {
            b.iter(|| {
                k = k.wrapping_add(1);
                let y = plant.read().adc_v / k_v;
                let r = if k & 2048 == 0 { 2.0 } else { -2.0 };
                let u = ctrl.step(black_box(r), black_box(y)).command_v;
                plant.write(u / 50.0, 0.0);
                black_box(u)
            })
        });
    }
}

fn plants(c: &mut Criterion) {
    let cfg = Config::embedded_default();
    let mut arm = ArmPlant::new(cfg.sim_plant().unwrap().arms[0]);
    let mut k = 0u32;
    c.bench_function("plant_step/arm", |b| {
        b.iter(|| {
            k = k.wrapping_add(1);
            let r = arm.read();
            arm.write(black_box(if k & 1024 == 0 { 0.5 } else { -0.5 }), 0.0);
            black_box(r)
        })
    });
    let mut g = GripperPlant::new(*cfg.sim_plant().unwrap());
    c.bench_function("plant_step/gripper", |b| {
        b.iter(|| {
            k = k.wrapping_add(1);
            let r = g.read();
            let u = if k & 1024 == 0 { 0.5 } else { -0.5 };
            g.write(black_box([u, u]));
            black_box(r)
        })
    });
}

/// The daemon's tick on the control thread: command poll, read, two arms of HAC/LAC, write,
/// sample hand-off to the IPC thread (drained here every 1024 ticks, as the IPC thread would).
fn full_tick(c: &mut Criterion) {
    let cfg = Config::embedded_default();
    let shared = Arc::new(SharedStats::default());
    let (mut rt_end, mut ipc_end) = link(16_384, shared);
    let mut tick = Tick::new(&cfg, backend::open(&cfg).unwrap()).unwrap();
    tick.apply(TickCommand::SetDeflections {
        um: [2.5, 2.5],
        speed_um_s: 0.0,
        shaping: microgrip_wire::Shaping::Default,
    })
    .unwrap();
    let mut k = 0u64;
    c.bench_function("full_tick/hac_lac_two_arms_with_link", |b| {
        b.iter(|| {
            k += 1;
            if k.is_multiple_of(1024) {
                while ipc_end.samples.pop().is_some() {}
                while ipc_end.acks.pop().is_some() {}
                let d = (k / 1024 % 4) as f64;
                let _ = ipc_end.commands.push(LinkCommand {
                    token: k,
                    command: TickCommand::SetDeflections {
                        um: [d, d],
                        speed_um_s: 0.0,
                        shaping: microgrip_wire::Shaping::Default,
                    },
                });
            }
            rt_end.before_step(&mut tick);
            let s = tick.step(k as i64);
            TickHooks::<AnyBackend>::after_step(&mut rt_end, &s);
            black_box(s)
        })
    });
}

/// Off the control thread: the IPC thread's iceoryx2 state publish (send_copy + notify).
fn ipc_publish(c: &mut Criterion) {
    let name = format!("bench-{}", std::process::id());
    let cap = microgripd::ipc::server::Capacity {
        clients: 128,
        recorders: 8,
    };
    let (ports, _wake, _config) = DaemonPorts::<microgripd::ipc::server::DefaultService>::create(
        &name,
        cap,
        &microgrip_wire::domain::Domain::Default,
        None,
        std::sync::Arc::new(microgripd::stats::SharedStats::default()),
    )
    .expect("iceoryx2 ports");
    let mut st = State::default();
    c.bench_function("ipc_thread/publish_state", |b| {
        b.iter(|| {
            st.sample.tick += 1;
            ports.publish_state(black_box(&st)).unwrap()
        })
    });
}

criterion_group!(benches, controllers, plants, full_tick, ipc_publish);
criterion_main!(benches);
