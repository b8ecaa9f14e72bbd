//! The safety paths: a bad sensor or too many missed periods raise a fault, the outputs ramp
//! to 0 V, setpoints are refused until the fault is cleared.

use microgrip_config::Config;
use microgrip_control::arm::Mode;
use microgripd::backend::sim::SimBackend;
use microgripd::backend::{Backend, BackendError};
use microgripd::control_loop::{LoopParams, NoHooks, SharedStats, run};
use microgripd::tick::{Tick, TickCommand, TickRefusal, fault};
use std::sync::atomic::AtomicBool;

/// The simulated plant, whose sensor reads `bad_v` from tick `from` on.
struct FaultySensor {
    sim: SimBackend,
    n: u64,
    from: u64,
    bad_v: f64,
}

impl Backend for FaultySensor {
    fn name(&self) -> &'static str {
        "faulty"
    }
    fn read(&mut self) -> Result<[f64; 2], BackendError> {
        self.n += 1;
        let r = self.sim.read()?;
        Ok(if self.n > self.from {
            [self.bad_v, r[1]]
        } else {
            r
        })
    }
    fn write(&mut self, v: [f64; 2]) -> Result<(), BackendError> {
        self.sim.write(v)
    }
}

fn settled_tick(bad_v: f64, from: u64) -> Tick<FaultySensor> {
    let cfg = Config::embedded_default();
    let mut t = Tick::new(
        &cfg,
        FaultySensor {
            sim: SimBackend::new(cfg.plant),
            n: 0,
            from,
            bad_v,
        },
    )
    .unwrap();
    t.apply(TickCommand::SetDeflections {
        um: [2.5, 2.5],
        speed_um_s: 0.0,
    })
    .unwrap();
    t
}

#[test]
fn out_of_range_sensor_raises_a_fault_and_ramps_to_zero() {
    for bad in [f64::NAN, 12.0, -11.0] {
        let mut t = settled_tick(bad, 4000);
        let mut last = None;
        for _ in 0..4000 {
            last = Some(t.step());
        }
        let v0 = last.unwrap().command_v[0];
        assert!(v0 > 20.0 && t.fault() == fault::NONE);
        // The limit is 20 stale samples: before it, the last good sample is held.
        for _ in 0..19 {
            t.step();
        }
        assert_eq!(t.fault(), fault::NONE, "{bad}");
        t.step();
        assert_eq!(t.fault(), fault::SENSOR, "{bad}");
        assert_eq!(
            t.apply(TickCommand::SetMode(Mode::HacLac)),
            Err(TickRefusal::Faulted)
        );
        assert_eq!(
            t.apply(TickCommand::SetDeflections {
                um: [1.0, 1.0],
                speed_um_s: 0.0
            }),
            Err(TickRefusal::Faulted)
        );
        // The stop ramp (200 ms = 4000 ticks) brings both outputs to 0 V.
        let mut s = t.step();
        for _ in 0..4100 {
            s = t.step();
        }
        assert_eq!(s.command_v, [0.0, 0.0], "{bad}");
        assert!(t.is_parked());
        assert_eq!(t.apply(TickCommand::ClearFault), Ok(()));
        assert_eq!(t.fault(), fault::NONE);
    }
}

#[test]
fn consecutive_overruns_raise_the_overrun_fault() {
    let cfg = Config::embedded_default();
    let mut t = Tick::new(&cfg, SimBackend::new(cfg.plant)).unwrap();
    // A 1 us period cannot be met: every tick misses.
    let p = LoopParams {
        period_ns: 1_000,
        spin_ns: 0,
        max_consecutive_overruns: 50,
        max_ticks: Some(200),
        stats_every: 1000,
    };
    let s = run(
        &mut t,
        &p,
        &AtomicBool::new(false),
        &SharedStats::default(),
        &mut NoHooks,
    );
    assert_eq!(s.fault, fault::OVERRUN);
    assert!(s.missed_periods >= 50, "{}", s.missed_periods);
}

#[test]
fn skip_ahead_counts_missed_periods_and_never_bursts() {
    // A backend whose write stalls 300 us every 100th tick: the loop skips the periods it
    // missed (counted) instead of running them back to back.
    struct Stall(SimBackend, u64);
    impl Backend for Stall {
        fn name(&self) -> &'static str {
            "stall"
        }
        fn read(&mut self) -> Result<[f64; 2], BackendError> {
            self.0.read()
        }
        fn write(&mut self, v: [f64; 2]) -> Result<(), BackendError> {
            self.1 += 1;
            if self.1 % 100 == 0 {
                let t = std::time::Instant::now();
                while t.elapsed() < std::time::Duration::from_micros(300) {}
            }
            self.0.write(v)
        }
    }
    let cfg = Config::embedded_default();
    let mut t = Tick::new(&cfg, Stall(SimBackend::new(cfg.plant), 0)).unwrap();
    t.apply(TickCommand::SetMode(Mode::Off)).unwrap();
    let p = LoopParams {
        period_ns: 50_000,
        spin_ns: 10_000,
        max_consecutive_overruns: 0,
        max_ticks: Some(2000),
        stats_every: 1000,
    };
    let start = std::time::Instant::now();
    let s = run(
        &mut t,
        &p,
        &AtomicBool::new(false),
        &SharedStats::default(),
        &mut NoHooks,
    );
    let elapsed = start.elapsed().as_secs_f64();
    // 20 stalls of 300 us each skip at least 5 periods each.
    assert!(s.missed_periods >= 100, "{}", s.missed_periods);
    // Wall time covers ticks plus skipped periods: no burst to catch up.
    let periods = (s.ticks + s.missed_periods) as f64;
    assert!(
        elapsed >= 0.9 * periods * 50e-6,
        "{elapsed} s for {periods} periods"
    );
}

#[test]
fn a_lost_ipc_thread_ramps_the_outputs_down_and_ends_the_loop() {
    let cfg = Config::embedded_default();
    let mut t = Tick::new(&cfg, SimBackend::new(cfg.plant)).unwrap();
    t.apply(TickCommand::SetDeflections {
        um: [2.5, 2.5],
        speed_um_s: 0.0,
    })
    .unwrap();
    let shared = SharedStats::default();
    let p = LoopParams {
        period_ns: 50_000,
        spin_ns: 10_000,
        max_consecutive_overruns: 0,
        max_ticks: None,
        stats_every: 20_000,
    };
    // Let it track for a while on a separate thread of its own, then lose the IPC side.
    std::thread::scope(|sc| {
        let h = sc.spawn(|| run(&mut t, &p, &AtomicBool::new(false), &shared, &mut NoHooks));
        std::thread::sleep(std::time::Duration::from_millis(300));
        shared
            .ipc_failed
            .store(true, std::sync::atomic::Ordering::Release);
        let s = h.join().unwrap();
        // It ended by itself (no stop flag, no tick limit), after the 200 ms ramp.
        assert!(s.ticks >= 4000, "{}", s.ticks);
    });
    assert!(t.is_parked(), "outputs at 0 V");
}
