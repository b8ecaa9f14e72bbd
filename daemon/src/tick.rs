//! One control tick for both arms: exchange with the card (last tick's outputs out, this
//! tick's inputs in) and the conversion of volts to deflections, the safety checks, the two
//! arms' loops (`microgrip-core`'s [`ArmLoop`]: reference shaping, controller step, limits),
//! and the record. The tick writes the wire record ([`TelemetrySample`]) itself, once: state
//! and telemetry are copies of it. Allocation-free; the only system call is the backend's I/O.

// Both arms are indexed together across calibration, controllers and samples.
#![allow(clippy::needless_range_loop)]

use crate::backend::{Backend, IoOp};
use microgrip_config::{GripperSpec, SafetySpec, Spec};
use microgrip_control::arm::{ArmController, Mode};
use microgrip_control::error::DesignError;
use microgrip_core::{ArmLoop, ArmLoopCommand};
use microgrip_wire::{Arm, ArmSample, Fault, FaultCode, TelemetrySample, arm_flags};

/// A command as the control thread applies it (validated for range by the IPC thread).
pub use microgrip_config::command::ValidCommand as TickCommand;

/// Why the control thread refused a command (the stateful checks).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TickRefusal {
    /// The latched fault, until `clear-fault`.
    Faulted(Fault),
    ShuttingDown,
    /// A motion in mode off: it would move the setpoint and nothing else.
    ModeOff,
}

/// The controllers could not be built.
#[derive(Debug, thiserror::Error)]
#[error("cannot build the {arm} arm's controller: {source}")]
pub struct TickBuildError {
    pub arm: Arm,
    #[source]
    pub source: DesignError,
}

/// What the outputs do on a fault. The detectors (the tick's checks, the loop's overrun count,
/// the backend's errors) only report a [`Fault`]; this is the one place that decides.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reaction {
    /// Both outputs ramp to 0 V over the configured stop ramp (`safety.stop_ramp_ms`), gently
    /// for a sample the arms may hold.
    StopRamp,
    /// The faulting arm's output goes to 0 V at the slew limit at once (the other ramps): its
    /// cure is less voltage now, and the stop ramp would keep it outside for most of its
    /// length (issue #21: ~25 ms beyond the stroke).
    SlewToZero,
}

/// The reaction to a fault of `code`.
pub fn reaction(code: FaultCode) -> Reaction {
    match code {
        FaultCode::StrokeExceeded => Reaction::SlewToZero,
        _ => Reaction::StopRamp,
    }
}

pub use microgrip_core::MAX_CATCH_UP_TICKS;

pub struct Tick<B: Backend> {
    backend: B,
    arms: [ArmLoop; 2],
    gripper: GripperSpec,
    safety: SafetySpec,
    /// Consecutive ticks without a valid sample, per arm.
    stale: [u32; 2],
    /// Consecutive ticks with the command at a voltage or slew limit, per arm.
    saturated: [u32; 2],
    /// The measured deflection window per arm (um): the stroke plus its margin.
    envelope_um: [(f64, f64); 2],
    fault: Option<Fault>,
    /// The tick of the first fault and the value that raised it.
    fault_at: (u64, f64),
    tick: u64,
    last_y_um: [f64; 2],
    last_adc_v: [f64; 2],
    /// The outputs this tick computed, written at the next exchange.
    pending_dac_v: [f64; 2],
    shutting_down: bool,
}

impl<B: Backend> Tick<B> {
    pub fn new(spec: &Spec, backend: B) -> Result<Self, TickBuildError> {
        let mk = |i: usize| {
            spec.controller
                .arm_loop(i, &spec.gripper, spec.controller.start_mode)
                .map_err(|source| TickBuildError {
                    arm: Arm::from_index(i),
                    source,
                })
        };
        Ok(Tick {
            backend,
            arms: [mk(0)?, mk(1)?],
            gripper: spec.gripper,
            safety: spec.safety,
            stale: [0; 2],
            saturated: [0; 2],
            envelope_um: [0, 1].map(|i| {
                let a = &spec.gripper.arms[i];
                let m = spec.safety.stroke_margin_um;
                (a.min_deflection_um - m, a.max_deflection_um + m)
            }),
            fault: None,
            fault_at: (0, 0.0),
            tick: 0,
            last_y_um: [0.0; 2],
            last_adc_v: [0.0; 2],
            pending_dac_v: [0.0; 2],
            shutting_down: false,
        })
    }

    pub fn backend(&self) -> &B {
        &self.backend
    }

    pub fn backend_mut(&mut self) -> &mut B {
        &mut self.backend
    }

    pub fn mode(&self) -> Mode {
        self.arms[0].mode()
    }

    /// Arm `i`'s controller (0 left, 1 right), for tests and tools.
    pub fn controller(&self, i: usize) -> &ArmController {
        self.arms[i].controller()
    }

    pub fn fault(&self) -> Option<Fault> {
        self.fault
    }

    /// The tick at which the first fault was raised and its value: the measured deflection
    /// (um) of a stroke fault, the command (V) held at a limit, the ticks without a valid
    /// sample, the errno of an I/O fault, the consecutive missed periods of an overrun.
    pub fn fault_at(&self) -> (u64, f64) {
        self.fault_at
    }

    pub fn tick_count(&self) -> u64 {
        self.tick
    }

    pub fn gripper(&self) -> &GripperSpec {
        &self.gripper
    }

    /// Both arms' loops, the same command.
    fn command_both(&mut self, c: ArmLoopCommand) {
        for a in &mut self.arms {
            a.command(c);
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
                self.fault = None;
                self.stale = [0; 2];
                self.saturated = [0; 2];
                Ok(())
            }
            _ if self.shutting_down => Err(TickRefusal::ShuttingDown),
            TickCommand::SetMode(Mode::Off) => {
                self.stop();
                Ok(())
            }
            _ if let Some(f) = self.fault => Err(TickRefusal::Faulted(f)),
            TickCommand::SetMode(m) => {
                // Bumpless, and out of off the arms hold where they are (`ArmLoop::command`).
                self.command_both(ArmLoopCommand::SetMode(m));
                Ok(())
            }
            TickCommand::SetDeflections { .. } if self.mode() == Mode::Off => {
                Err(TickRefusal::ModeOff)
            }
            TickCommand::SetDeflections {
                um,
                speed_um_s,
                shaping,
            } => {
                // The IPC thread admits `On` only when the config has a feedforward.
                for i in 0..2 {
                    self.arms[i].command(ArmLoopCommand::MoveTo {
                        um: um[i],
                        speed_um_s,
                        shaping,
                    });
                }
                Ok(())
            }
        }
    }

    /// Periods the loop missed (`ticks` of them, after an overrun) while the plant's time went
    /// on (a card's; the control loop calls this only on a real clock): the shaped reference
    /// path of each arm (setpoint shaper, trajectory, feedforward) advances over them, at most
    /// [`MAX_CATCH_UP_TICKS`], so that it stays in time with the plant
    /// (`ArmController::advance_feedforward`). O(min(ticks, cap)), allocation-free.
    pub fn skip_periods(&mut self, ticks: u64) {
        for a in &mut self.arms {
            a.skip(ticks);
        }
    }

    /// Records the first fault, with the tick and the value that raised it (what
    /// [`Tick::fault_at`] says), and drives the outputs safe as [`reaction`] decides. Later
    /// faults do not overwrite the first: it is the cause (their reaction still applies, so a
    /// stroke exceeded during the ramp of an earlier fault still gets its fast one).
    pub fn raise_fault(&mut self, f: Fault, value: f64) {
        if self.fault.is_none() {
            self.fault = Some(f);
            self.fault_at = (self.tick, value);
        }
        match reaction(f.code) {
            Reaction::StopRamp => self.stop(),
            Reaction::SlewToZero => {
                self.stop();
                match f.arm {
                    Some(a) => self.arms[a.index()].command(ArmLoopCommand::StopAtSlewLimit),
                    None => self.command_both(ArmLoopCommand::StopAtSlewLimit),
                }
            }
        }
    }

    /// From now on only stop and clear-fault are accepted; the loop ramps down.
    pub fn begin_shutdown(&mut self) {
        self.shutting_down = true;
        self.stop();
    }

    pub fn is_shutting_down(&self) -> bool {
        self.shutting_down
    }

    /// Ramps both outputs to 0 V over the configured stop ramp, then holds them off. A stop
    /// while already stopping keeps the ramp that runs.
    pub fn stop(&mut self) {
        self.command_both(ArmLoopCommand::Stop {
            ramp_ticks: self.safety.stop_ramp_ticks,
        });
    }

    /// True once both outputs are at 0 V in mode off.
    pub fn is_parked(&self) -> bool {
        self.arms.iter().all(|a| a.is_parked())
    }

    /// The backend's outputs to 0 V now (after the loop, or when giving up).
    pub fn park(&mut self) -> Result<(), crate::backend::IoError> {
        self.pending_dac_v = [0.0; 2];
        self.backend.park()
    }

    /// One tick. `woke_ns` is the tick's wake-up time (CLOCK_MONOTONIC), recorded in the sample.
    #[inline]
    pub fn step(&mut self, woke_ns: i64) -> TelemetrySample {
        let mut held = [false; 2];
        match self.backend.exchange(self.pending_dac_v) {
            Ok(volts) => {
                for i in 0..2 {
                    let v = volts[i];
                    if v >= self.safety.sensor_min_v && v <= self.safety.sensor_max_v {
                        self.last_adc_v[i] = v;
                        self.last_y_um[i] = self.gripper.arms[i].deflection_um(v);
                    } else {
                        held[i] = true;
                    }
                }
            }
            Err(e) if e.op == IoOp::Read && e.is_transient() => held = [true; 2],
            Err(e) => {
                let code = match e.op {
                    IoOp::Read => FaultCode::IoRead,
                    IoOp::Write => FaultCode::IoWrite,
                };
                self.raise_fault(Fault::new(code, e.arm).with_detail(e.errno), e.errno as f64);
                held = [true; 2];
            }
        }
        // Hold the last good measurement; after too many, drive the outputs safe. A measured
        // deflection beyond the stroke and its margin parks the outputs at once.
        for i in 0..2 {
            let (lo, hi) = self.envelope_um[i];
            let y = self.last_y_um[i];
            // `contains` is false for NaN too: a NaN reading is out of the envelope.
            let inside = (lo..=hi).contains(&y);
            if !held[i] && !inside {
                self.raise_fault(
                    Fault::new(FaultCode::StrokeExceeded, Some(Arm::from_index(i))),
                    y,
                );
            }
            if held[i] {
                self.stale[i] += 1;
                if self.stale[i] >= self.safety.stale_sample_limit {
                    self.raise_fault(
                        Fault::new(FaultCode::StaleSample, Some(Arm::from_index(i))),
                        self.stale[i] as f64,
                    );
                }
            } else {
                self.stale[i] = 0;
            }
        }
        let mut reference = [0.0; 2];
        let mut command = [0.0; 2];
        let mut feedforward = [0.0; 2];
        let mut flags = [0u32; 2];
        for i in 0..2 {
            let cmd = self.arms[i].step(self.last_y_um[i]);
            self.pending_dac_v[i] = self.gripper.arms[i].dac_v(cmd.command_v);
            reference[i] = cmd.reference_um;
            command[i] = cmd.command_v;
            feedforward[i] = cmd.feedforward_v;
            // Held at a limit for too long: the loop cannot do what it is asked (an
            // unreachable setpoint, a plant that left its model): park. The envelope of a
            // mode without integral action is not a limit reached: it holds the command there
            // by design (`at_envelope`).
            if cmd.limited != 0.0 && self.arms[i].mode() != Mode::Off {
                self.saturated[i] += 1;
                if self.saturated[i] > self.safety.saturation_limit_ticks {
                    self.raise_fault(
                        Fault::new(FaultCode::Saturated, Some(Arm::from_index(i))),
                        cmd.command_v,
                    );
                }
            } else {
                self.saturated[i] = 0;
            }
            flags[i] = if cmd.limited > 0.0 {
                arm_flags::LIMITED_HIGH
            } else if cmd.limited < 0.0 {
                arm_flags::LIMITED_LOW
            } else {
                0
            } | if held[i] { arm_flags::SAMPLE_HELD } else { 0 }
                | if cmd.shaped { arm_flags::SHAPED } else { 0 }
                | if cmd.at_envelope {
                    arm_flags::AT_ENVELOPE
                } else {
                    0
                };
        }
        let arm = |i: usize| ArmSample {
            setpoint_um: self.arms[i].setpoint_um(),
            reference_um: reference[i],
            measured_um: self.last_y_um[i],
            command_v: command[i],
            feedforward_v: feedforward[i],
            adc_v: self.last_adc_v[i],
            dac_v: self.pending_dac_v[i],
            flags: flags[i],
            _pad0: 0,
        };
        let (fault_code, fault_arm, fault_detail) = Fault::encode(self.fault);
        // Every field written once, in place (the record is 176 bytes).
        let s = TelemetrySample {
            tick: self.tick,
            time_ns: woke_ns as u64,
            mode: self.arms[0].mode() as u8,
            shaping: self.arms[0].is_shaped() as u8,
            fault_arm,
            _pad0: 0,
            fault_code,
            _pad1: 0,
            fault_detail,
            _pad2: 0,
            opening_um: self.gripper.opening_um(self.last_y_um),
            opening_setpoint_um: self
                .gripper
                .opening_um(self.arms.each_ref().map(|a| a.setpoint_um())),
            left: arm(0),
            right: arm(1),
        };
        self.tick += 1;
        s
    }
}
