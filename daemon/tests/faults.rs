//! The safety paths: a bad sensor, a failing card or too many missed periods raise a fault
//! that names its cause and arm, the outputs ramp to 0 V, setpoints are refused until the
//! fault is cleared.

use microgrip_config::Config;
use microgrip_control::arm::Mode;
use microgrip_wire::{Arm, Fault, FaultCode};
use microgripd::backend::sim::SimBackend;
use microgripd::backend::{Backend, BackendClock, IoError, IoOp, IoRanges};
use microgripd::control_loop::{LoopParams, NoHooks, run};
use microgripd::lifecycle::Lifecycle;
use microgripd::stats::SharedStats;
use microgripd::tick::{Tick, TickCommand, TickRefusal};

/// The simulated plant, whose left input reads `bad` from exchange `from` on: either a volt
/// value (out of range, NaN) or an error.
struct Faulty {
    sim: SimBackend,
    n: u64,
    from: u64,
    bad: Result<f64, IoError>,
}

impl Backend for Faulty {
    fn name(&self) -> &'static str {
        "faulty"
    }
    fn clock(&self) -> BackendClock {
        BackendClock::Simulated
    }
    fn ranges(&self) -> IoRanges {
        self.sim.ranges()
    }
    fn exchange(&mut self, dac_v: [f64; 2]) -> Result<[f64; 2], IoError> {
        self.n += 1;
        let r = self.sim.exchange(dac_v)?;
        if self.n > self.from {
            return self.bad.map(|v| [v, r[1]]);
        }
        Ok(r)
    }
    fn park(&mut self) -> Result<(), IoError> {
        self.sim.park()
    }
    fn close(&mut self) -> Result<(), IoError> {
        self.sim.close()
    }
}

fn settled_tick(bad: Result<f64, IoError>, from: u64) -> Tick<Faulty> {
    let spec = Config::embedded_default();
    let mut t = Tick::new(
        &spec,
        Faulty {
            sim: SimBackend::open(spec.sim_plant().unwrap()),
            n: 0,
            from,
            bad,
        },
    )
    .unwrap();
    t.apply(TickCommand::SetDeflections {
        um: [2.5, 2.5],
        speed_um_s: 0.0,
        shaping: microgrip_wire::Shaping::Default,
    })
    .unwrap();
    t
}

/// Steps until the fault, checks the refusals and the ramp to 0 V.
fn ramps_down_after(t: &mut Tick<Faulty>, want: Fault) {
    assert_eq!(t.fault(), Some(want));
    assert_eq!(
        t.apply(TickCommand::SetMode(Mode::HacLac)),
        Err(TickRefusal::Faulted(want))
    );
    assert_eq!(
        t.apply(TickCommand::SetDeflections {
            um: [1.0, 1.0],
            speed_um_s: 0.0,
            shaping: microgrip_wire::Shaping::Default,
        }),
        Err(TickRefusal::Faulted(want))
    );
    // The stop ramp (200 ms = 4000 ticks) brings both outputs to 0 V.
    let mut s = t.step(0);
    for _ in 0..4100 {
        s = t.step(0);
    }
    assert_eq!((s.left.command_v, s.right.command_v), (0.0, 0.0));
    assert!(t.is_parked());
    assert_eq!(s.fault(), Some(want), "the state names the fault");
    assert_eq!(t.apply(TickCommand::ClearFault), Ok(()));
    assert_eq!(t.fault(), None);
}

#[test]
fn out_of_range_sensor_raises_a_stale_sample_fault_and_ramps_to_zero() {
    for bad in [f64::NAN, 12.0, -11.0] {
        let mut t = settled_tick(Ok(bad), 4000);
        let mut last = None;
        for _ in 0..4000 {
            last = Some(t.step(0));
        }
        let v0 = last.unwrap().left.command_v;
        assert!(v0 > 20.0 && t.fault().is_none());
        // The limit is 20 stale samples: before it, the last good sample is held.
        for _ in 0..19 {
            let s = t.step(0);
            assert_ne!(s.left.flags & microgrip_wire::arm_flags::SAMPLE_HELD, 0);
        }
        assert_eq!(t.fault(), None, "{bad}");
        t.step(0);
        ramps_down_after(&mut t, Fault::new(FaultCode::StaleSample, Some(Arm::Left)));
    }
}

#[test]
fn a_device_error_is_an_io_fault_at_once_a_timeout_only_after_the_stale_limit() {
    let gone = IoError {
        op: IoOp::Read,
        arm: Some(Arm::Right),
        errno: libc::ENODEV,
    };
    let mut t = settled_tick(Err(gone), 100);
    for _ in 0..101 {
        t.step(0);
    }
    ramps_down_after(
        &mut t,
        Fault::new(FaultCode::IoRead, Some(Arm::Right)).with_detail(libc::ENODEV),
    );
    let stalled = IoError {
        op: IoOp::Read,
        arm: None,
        errno: libc::ETIMEDOUT,
    };
    let mut t = settled_tick(Err(stalled), 100);
    for _ in 0..119 {
        t.step(0);
    }
    assert_eq!(t.fault(), None, "19 stale samples are held");
    t.step(0);
    assert_eq!(t.fault().map(|f| f.code), Some(FaultCode::StaleSample));
    let write = IoError {
        op: IoOp::Write,
        arm: Some(Arm::Left),
        errno: libc::EIO,
    };
    let mut t = settled_tick(Err(write), 10);
    for _ in 0..11 {
        t.step(0);
    }
    assert_eq!(
        t.fault(),
        Some(Fault::new(FaultCode::IoWrite, Some(Arm::Left)).with_detail(libc::EIO))
    );
}

/// After a fault is cleared and a mode set, the arms hold where they are: the setpoint from
/// before the fault is not gone back to. And in mode off a motion is refused (it would move the
/// setpoint and nothing else).
#[test]
fn after_a_cleared_fault_the_arms_restart_from_where_they_are_and_mode_off_refuses_motion() {
    let mut t = settled_tick(Ok(f64::NAN), 4000);
    for _ in 0..4020 {
        t.step(0);
    }
    // At 2.5 um when the fault came; ramped to 0 V and left to come back towards rest.
    ramps_down_after(&mut t, Fault::new(FaultCode::StaleSample, Some(Arm::Left)));
    let motion = TickCommand::SetDeflections {
        um: [1.0, 1.0],
        speed_um_s: 0.0,
        shaping: microgrip_wire::Shaping::Default,
    };
    assert_eq!(
        t.apply(motion),
        Err(TickRefusal::ModeOff),
        "a motion in mode off"
    );
    t.apply(TickCommand::SetMode(Mode::HacLac)).unwrap();
    let s = t.step(0);
    for (arm, a) in [("left", s.left), ("right", s.right)] {
        assert!(
            (a.setpoint_um - a.measured_um).abs() < 0.05,
            "{arm}: setpoint {} um, measured {} um: the old setpoint (2.5 um) came back",
            a.setpoint_um,
            a.measured_um
        );
    }
    // The right arm's sensor works: at 0 V it came back from 2.5 um (the left one's reads
    // NaN, its last good sample is held).
    assert!(
        s.right.setpoint_um < 2.0,
        "right: {} um",
        s.right.setpoint_um
    );
    assert_eq!(t.apply(motion), Ok(()), "a motion once a mode is set");
    // The same after a plain stop.
    t.apply(TickCommand::Stop).unwrap();
    assert_eq!(t.apply(motion), Err(TickRefusal::ModeOff));
}

#[test]
fn a_stop_while_stopping_keeps_the_running_ramp() {
    let mut t = settled_tick(Ok(0.0), u64::MAX);
    for _ in 0..4000 {
        t.step(0);
    }
    t.apply(TickCommand::Stop).unwrap();
    // Every 100 ticks another stop: the ramp must still end within its 4000 ticks.
    let mut ticks = 0u32;
    while !t.is_parked() {
        if ticks.is_multiple_of(100) {
            t.apply(TickCommand::Stop).unwrap();
        }
        t.step(0);
        ticks += 1;
        assert!(
            ticks <= 4001,
            "the ramp restarted: not parked after {ticks} ticks"
        );
    }
}

#[test]
fn consecutive_overruns_raise_the_overrun_fault() {
    let spec = Config::embedded_default();
    let mut t = Tick::new(&spec, SimBackend::open(spec.sim_plant().unwrap())).unwrap();
    // A 1 us period cannot be met: every tick misses.
    let p = LoopParams {
        period_ns: 1_000,
        spin_ns: 0,
        max_consecutive_overruns: 50,
        max_ticks: Some(200),
        stats_every: 1000,
        stall_after_ticks: None,
    };
    let s = run(
        &mut t,
        &p,
        &Lifecycle::new(),
        &SharedStats::default(),
        &mut NoHooks,
    );
    assert_eq!(s.fault, Some(Fault::new(FaultCode::Overrun, None)));
    assert!(s.missed_periods >= 50, "{}", s.missed_periods);
}

#[test]
fn skip_ahead_counts_missed_periods_and_never_bursts() {
    // A backend whose exchange stalls 300 us every 100th tick: the loop skips the periods it
    // missed (counted) instead of running them back to back.
    struct Stall(SimBackend, u64);
    impl Backend for Stall {
        fn name(&self) -> &'static str {
            "stall"
        }
        fn clock(&self) -> BackendClock {
            BackendClock::Simulated
        }
        fn ranges(&self) -> IoRanges {
            self.0.ranges()
        }
        fn exchange(&mut self, v: [f64; 2]) -> Result<[f64; 2], IoError> {
            self.1 += 1;
            if self.1.is_multiple_of(100) {
                let t = std::time::Instant::now();
                while t.elapsed() < std::time::Duration::from_micros(300) {}
            }
            self.0.exchange(v)
        }
        fn park(&mut self) -> Result<(), IoError> {
            self.0.park()
        }
        fn close(&mut self) -> Result<(), IoError> {
            self.0.close()
        }
    }
    let spec = Config::embedded_default();
    let mut t = Tick::new(&spec, Stall(SimBackend::open(spec.sim_plant().unwrap()), 0)).unwrap();
    t.apply(TickCommand::SetMode(Mode::Off)).unwrap();
    let p = LoopParams {
        period_ns: 50_000,
        spin_ns: 10_000,
        max_consecutive_overruns: 0,
        max_ticks: Some(2000),
        stats_every: 1000,
        stall_after_ticks: None,
    };
    let start = std::time::Instant::now();
    let s = run(
        &mut t,
        &p,
        &Lifecycle::new(),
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
    let spec = Config::embedded_default();
    let mut t = Tick::new(&spec, SimBackend::open(spec.sim_plant().unwrap())).unwrap();
    t.apply(TickCommand::SetDeflections {
        um: [2.5, 2.5],
        speed_um_s: 0.0,
        shaping: microgrip_wire::Shaping::Default,
    })
    .unwrap();
    let shared = SharedStats::default();
    let life = Lifecycle::new();
    let p = LoopParams {
        period_ns: 50_000,
        spin_ns: 10_000,
        max_consecutive_overruns: 0,
        max_ticks: None,
        stats_every: 20_000,
        stall_after_ticks: None,
    };
    // Let it track for a while on a separate thread of its own, then lose the IPC side.
    std::thread::scope(|sc| {
        let h = sc.spawn(|| run(&mut t, &p, &life, &shared, &mut NoHooks));
        std::thread::sleep(std::time::Duration::from_millis(300));
        life.mark_ipc_lost();
        let s = h.join().unwrap();
        // It ended by itself (no stop request, no tick limit), after the 200 ms ramp.
        assert!(s.ticks >= 4000, "{}", s.ticks);
    });
    assert!(t.is_parked(), "outputs at 0 V");
}
