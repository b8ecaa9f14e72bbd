//! One control tick for both arms: read, safety check, reference shaping, controller step,
//! limits, write. Allocation-free; the only syscalls are the backend's I/O.

// Both arms are indexed together across calibration, controllers and samples.
#![allow(clippy::needless_range_loop)]

use crate::backend::Backend;
use microgrip_config::ValidConfig;
use microgrip_control::arm::{ArmController, Mode};
use microgrip_control::runtime::RateLimiter;

/// Fault codes (0 = none), as published in the state.
pub mod fault {
    pub const NONE: u32 = 0;
    /// The sensor reading left its valid range, or reads failed, for too many ticks.
    pub const SENSOR: u32 = 1;
    /// A write to the outputs failed.
    pub const OUTPUT: u32 = 2;
    /// Too many consecutive missed periods.
    pub const OVERRUN: u32 = 3;
}

/// Calibration and setpoint limits of one arm.
#[derive(Clone, Copy, Debug)]
pub struct ArmIo {
    pub sensor_v_per_um: f64,
    pub sensor_offset_v: f64,
    pub amplifier_gain: f64,
    pub min_deflection_um: f64,
    pub max_deflection_um: f64,
}

/// What one tick did (copied into the state and the telemetry).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TickSample {
    pub tick: u64,
    /// `Mode` code.
    pub mode: u8,
    /// Measured opening: rest gap minus both measured deflections (um).
    pub opening_um: f64,
    pub setpoint_um: [f64; 2],
    pub reference_um: [f64; 2],
    pub measured_um: [f64; 2],
    pub command_v: [f64; 2],
    pub fault: u32,
}

pub struct Tick<B: Backend> {
    backend: B,
    ctrl: [ArmController; 2],
    shaper: [RateLimiter; 2],
    setpoint_um: [f64; 2],
    io: [ArmIo; 2],
    sensor_range_v: (f64, f64),
    stale_limit: u32,
    stale: u32,
    stop_ramp_ticks: u64,
    fault: u32,
    tick: u64,
    last_y_um: [f64; 2],
    rest_gap_um: f64,
    max_speed_um_s: f64,
    tick_s: f64,
    shutting_down: bool,
}

/// A command as the control thread applies it (validated for range by the IPC thread).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TickCommand {
    /// Deflection setpoints per arm and the reference speed (um/s; 0 = configured maximum).
    SetDeflections {
        um: [f64; 2],
        speed_um_s: f64,
    },
    SetMode(Mode),
    Stop,
    ClearFault,
}

/// Why the control thread refused a command (the stateful checks).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TickRefusal {
    Faulted,
    ShuttingDown,
}

impl<B: Backend> Tick<B> {
    pub fn new(cfg: &ValidConfig, backend: B) -> Result<Self, String> {
        let c = &cfg.config;
        let io = |a: &microgrip_config::ArmConfig| ArmIo {
            sensor_v_per_um: a.sensor_v_per_um,
            sensor_offset_v: a.sensor_offset_v,
            amplifier_gain: a.amplifier_gain,
            min_deflection_um: a.min_deflection_um,
            max_deflection_um: a.max_deflection_um,
        };
        let mk = |i: usize| ArmController::new(&cfg.arms[i]).map_err(|e| format!("arm {i}: {e}"));
        let shaper = RateLimiter::new(0.0, c.controller.max_speed_um_s, cfg.tick_s)
            .map_err(|e| e.to_string())?;
        let microgrip_config::BackendConfig::Sim(sim) = &c.backend;
        let mut t = Tick {
            backend,
            ctrl: [mk(0)?, mk(1)?],
            shaper: [shaper; 2],
            setpoint_um: [0.0; 2],
            io: [io(&c.arms.left), io(&c.arms.right)],
            sensor_range_v: (c.safety.sensor_min_v, c.safety.sensor_max_v),
            stale_limit: c.safety.stale_sample_limit,
            stale: 0,
            stop_ramp_ticks: (c.safety.stop_ramp_ms * 1e-3 / cfg.tick_s).ceil() as u64,
            fault: fault::NONE,
            tick: 0,
            last_y_um: [0.0; 2],
            rest_gap_um: sim.rest_gap_um,
            max_speed_um_s: c.controller.max_speed_um_s,
            tick_s: cfg.tick_s,
            shutting_down: false,
        };
        for c in &mut t.ctrl {
            c.switch_mode(cfg.start_mode, 0.0, 0.0);
        }
        Ok(t)
    }

    pub fn backend(&self) -> &B {
        &self.backend
    }

    pub fn mode(&self) -> Mode {
        self.ctrl[0].mode()
    }

    pub fn fault(&self) -> u32 {
        self.fault
    }

    pub fn tick_count(&self) -> u64 {
        self.tick
    }

    /// Sets both arms' deflection setpoints (already validated against the stroke limits).
    pub fn set_setpoints(&mut self, um: [f64; 2]) {
        self.setpoint_um = um;
    }

    /// Switches both arms bumplessly; the reference restarts from the measurement so that the
    /// integrating controllers start from a steady state.
    pub fn set_mode(&mut self, mode: Mode) {
        for i in 0..2 {
            let y = self.last_y_um[i];
            if mode.has_integral_action() {
                self.shaper[i].reset_to(y);
            }
            self.ctrl[i].switch_mode(mode, self.shaper[i].value(), y);
        }
    }

    /// Applies a command now (before this tick's controller step). Range checks are the IPC
    /// thread's; the checks here depend on the loop's state. O(1), allocation-free.
    pub fn apply(&mut self, c: TickCommand) -> Result<(), TickRefusal> {
        match c {
            TickCommand::Stop => {
                self.stop();
                Ok(())
            }
            TickCommand::ClearFault => {
                self.fault = fault::NONE;
                self.stale = 0;
                Ok(())
            }
            _ if self.shutting_down => Err(TickRefusal::ShuttingDown),
            TickCommand::SetMode(Mode::Off) => {
                self.stop();
                Ok(())
            }
            _ if self.fault != fault::NONE => Err(TickRefusal::Faulted),
            TickCommand::SetMode(m) => {
                self.set_mode(m);
                Ok(())
            }
            TickCommand::SetDeflections { um, speed_um_s } => {
                let speed = if speed_um_s > 0.0 {
                    speed_um_s
                } else {
                    self.max_speed_um_s
                };
                for sh in &mut self.shaper {
                    sh.set_rate(speed, self.tick_s);
                }
                self.setpoint_um = um;
                Ok(())
            }
        }
    }

    /// Records the first fault and drives the outputs safe (ramp to 0 V, then off). Later
    /// faults do not overwrite the first: it is the cause.
    pub fn raise_fault(&mut self, code: u32) {
        if self.fault == fault::NONE {
            self.fault = code;
            self.stop();
        }
    }

    /// From now on only stop and clear-fault are accepted; the loop ramps down.
    pub fn begin_shutdown(&mut self) {
        self.shutting_down = true;
        self.stop();
    }

    pub fn rest_gap_um(&self) -> f64 {
        self.rest_gap_um
    }

    /// Ramps both outputs to 0 V over the configured stop ramp, then holds them off.
    pub fn stop(&mut self) {
        for c in &mut self.ctrl {
            c.stop(self.stop_ramp_ticks);
        }
    }

    /// True once both outputs are at 0 V in mode off.
    pub fn is_parked(&self) -> bool {
        self.ctrl
            .iter()
            .all(|c| c.mode() == Mode::Off && c.last_command_v() == 0.0)
    }

    pub fn park(&mut self) -> Result<(), String> {
        self.backend.park().map_err(|e| e.to_string())
    }

    pub fn stop_ramp_ticks(&self) -> u64 {
        self.stop_ramp_ticks
    }

    #[inline]
    pub fn step(&mut self) -> TickSample {
        let mut s = TickSample {
            tick: self.tick,
            mode: self.ctrl[0].mode() as u8,
            setpoint_um: self.setpoint_um,
            ..TickSample::default()
        };
        let read = self.backend.read();
        let mut sample_ok = read.is_ok();
        let volts = read.unwrap_or([f64::NAN; 2]);
        for v in volts {
            if !(v >= self.sensor_range_v.0 && v <= self.sensor_range_v.1) {
                sample_ok = false;
            }
        }
        if sample_ok {
            self.stale = 0;
            for i in 0..2 {
                self.last_y_um[i] =
                    (volts[i] - self.io[i].sensor_offset_v) / self.io[i].sensor_v_per_um;
            }
        } else {
            // Hold the last good measurement; after too many, drive the outputs safe.
            self.stale += 1;
            if self.stale >= self.stale_limit {
                self.raise_fault(fault::SENSOR);
            }
        }
        let mut dac = [0.0; 2];
        for i in 0..2 {
            let r = self.shaper[i].step(self.setpoint_um[i]);
            let y = self.last_y_um[i];
            let cmd = self.ctrl[i].step(r, y);
            s.reference_um[i] = r;
            s.measured_um[i] = y;
            s.command_v[i] = cmd.command_v;
            dac[i] = cmd.command_v / self.io[i].amplifier_gain;
        }
        if self.backend.write(dac).is_err() {
            self.raise_fault(fault::OUTPUT);
        }
        s.fault = self.fault;
        s.opening_um = self.rest_gap_um - s.measured_um[0] - s.measured_um[1];
        self.tick += 1;
        s
    }
}
