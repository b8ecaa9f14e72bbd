//! Validation: every check names the field and the problem, and the runtime parameters are
//! derived here, once, into a [`Spec`]: the daemon's only source of configuration.
//!
//! - `spec`: the validated types ([`Spec`] and its sections, [`ConfigError`]);
//! - `sections`: each section's checks, into its part of the spec;
//! - `on_model`: the checks that need the models (reach, margins, the controllers on the
//!   simulated plant);
//! - here: the order in which [`Config::validate`] runs them.

use crate::schema::*;
use microgrip_control::check::{Checker, FieldError, quote, short};
use microgrip_wire::services::check_gripper_name;

mod on_model;
mod sections;
mod spec;

use on_model::*;
use sections::*;
pub use spec::*;

impl ConfigError {
    pub fn at(file: &str, e: FieldError) -> ConfigError {
        ConfigError {
            file: file.to_string(),
            field: e.field,
            problem: e.problem,
        }
    }
}

impl Config {
    pub fn validate(self, file: &str) -> Result<Spec, ConfigError> {
        self.validate_with(file, TruthChecks::Check)
    }

    pub fn validate_with(self, file: &str, truth: TruthChecks) -> Result<Spec, ConfigError> {
        self.checked(file, truth)
            .map_err(|e| ConfigError::at(file, e))
    }

    /// Every section's checks, in order, into the spec.
    fn checked(self, origin: &str, truth: TruthChecks) -> Result<Spec, FieldError> {
        let top = Checker::new("");
        let c = top.sub("loop");
        let l = &self.loop_;
        c.int_range("rate_hz", l.rate_hz, 1_000, 100_000, "Hz")?;
        let tick_s = 1.0 / l.rate_hz as f64;
        c.int_range("sched_fifo_priority", l.sched_fifo_priority, 1, 99, "")?;
        c.range(
            "spin_margin_us",
            l.spin_margin_us,
            0.0,
            tick_s * 1e6,
            "us (0 to one period)",
        )?;
        c.int_range(
            "max_consecutive_overruns",
            l.max_consecutive_overruns,
            0,
            1_000_000,
            "periods",
        )?;
        let cpus = allowed_cpus();
        if !cpus.is_empty() && !cpus.contains(&(l.cpu as usize)) {
            return Err(c.err(
                "cpu",
                format!(
                    "CPU {} is not available to this process (allowed: {})",
                    l.cpu,
                    cpus.iter()
                        .map(|c| c.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        }
        let loop_ = LoopSpec {
            rate_hz: l.rate_hz,
            period_ns: (1e9 / l.rate_hz as f64).round() as i64,
            tick_s,
            cpu: l.cpu,
            sched_fifo_priority: l.sched_fifo_priority,
            spin_ns: (l.spin_margin_us * 1e3).round() as i64,
            max_consecutive_overruns: l.max_consecutive_overruns,
            require_realtime: l.require_realtime,
        };

        let c = top.sub("gripper");
        let g = &self.gripper;
        c.range("rest_gap_um", g.rest_gap_um, 1.0, 1e4, "um")?;
        let gripper = GripperSpec {
            rest_gap_um: g.rest_gap_um,
            arms: [
                arm(&c.sub("left"), &g.left, tick_s)?,
                arm(&c.sub("right"), &g.right, tick_s)?,
            ],
        };

        let s = &self.safety;
        let c = top.sub("safety");
        c.range("sensor_min_v", s.sensor_min_v, -100.0, 100.0, "V")?;
        c.range("sensor_max_v", s.sensor_max_v, -100.0, 100.0, "V")?;
        if s.sensor_max_v <= s.sensor_min_v {
            return Err(c.err(
                "sensor_max_v",
                format!(
                    "{} V must be above sensor_min_v ({} V)",
                    s.sensor_max_v, s.sensor_min_v
                ),
            ));
        }
        c.int_range(
            "stale_sample_limit",
            s.stale_sample_limit,
            1,
            100_000,
            "ticks",
        )?;
        c.range(
            "stop_ramp_ms",
            s.stop_ramp_ms,
            1.0,
            MAX_STOP_RAMP_MS,
            "ms (it must end inside the unit's stop timeout)",
        )?;
        c.range("stroke_margin_um", s.stroke_margin_um, 0.0, 10.0, "um")?;
        c.range(
            "saturation_limit_ms",
            s.saturation_limit_ms,
            1.0,
            10_000.0,
            "ms",
        )?;
        for (name, a) in ["left", "right"].iter().zip(&gripper.arms) {
            let ac = top.sub(&format!("gripper.{name}"));
            // The sensor must show the stroke with its margin, so that the stroke fault, not
            // the sensor's range, catches an arm beyond it.
            let (lo_um, hi_um) = (
                a.min_deflection_um - s.stroke_margin_um,
                a.max_deflection_um + s.stroke_margin_um,
            );
            let (v_lo, v_hi) = (a.adc_v(lo_um), a.adc_v(hi_um));
            let (v_lo, v_hi) = (v_lo.min(v_hi), v_lo.max(v_hi));
            if v_lo < s.sensor_min_v || v_hi > s.sensor_max_v {
                return Err(ac.err(
                    "sensor_v_per_um",
                    format!(
                        "{} V/um (offset {} V) puts the stroke with its margin ({lo_um} to {hi_um} um) at {v_lo:.3} to {v_hi:.3} V, outside safety.sensor_min_v..sensor_max_v = {} to {} V",
                        short(a.physics.sensor_v_per_um),
                        a.physics.sensor_offset_v,
                        s.sensor_min_v,
                        s.sensor_max_v
                    ),
                ));
            }
            let slew = a.limits.max_step_v / tick_s;
            // The stop ramp must be able to reach 0 V in its time at the slew limit.
            let swing = a.limits.max_v.max(-a.limits.min_v);
            let need = swing / (s.stop_ramp_ms * 1e-3);
            if slew < need * (1.0 - 1e-9) {
                return Err(ac.err(
                    "slew_v_per_s",
                    format!(
                        "{slew} V/s cannot ramp {swing} V to 0 V within safety.stop_ramp_ms = {} ms (it needs at least {need} V/s)",
                        s.stop_ramp_ms
                    ),
                ));
            }
            // A full swing at the slew limit must not count as saturation.
            let full_swing_ms = (a.limits.max_v - a.limits.min_v) / slew * 1e3;
            if s.saturation_limit_ms < 2.0 * full_swing_ms {
                return Err(c.err(
                    "saturation_limit_ms",
                    format!(
                        "{} ms is shorter than twice the {name} arm's full swing at its slew limit ({full_swing_ms:.2} ms)",
                        s.saturation_limit_ms
                    ),
                ));
            }
        }
        let safety = SafetySpec {
            sensor_min_v: s.sensor_min_v,
            sensor_max_v: s.sensor_max_v,
            stale_sample_limit: s.stale_sample_limit,
            stop_ramp_ticks: (s.stop_ramp_ms * 1e-3 / tick_s).ceil() as u64,
            stroke_margin_um: s.stroke_margin_um,
            saturation_limit_ticks: (s.saturation_limit_ms * 1e-3 / tick_s).ceil() as u32,
        };

        let backend = backend(&top, &self.backend, &gripper, &safety, &loop_)?;

        let controller = controller(
            &top.sub("controller"),
            &self.controller,
            &gripper,
            &safety,
            tick_s,
        )?;
        if let (BackendSpec::Sim(plant), BackendConfig::Sim(sim), TruthChecks::Check) =
            (&backend, &self.backend, truth)
        {
            check_loops_on_the_simulated_plant(
                &top.sub("backend.Sim.plant"),
                &sim.plant,
                plant,
                &gripper,
                &controller,
                tick_s,
            )?;
            check_shaped_moves_on_the_simulated_plant(
                &sim.plant,
                plant,
                &gripper,
                &controller,
                &safety,
            )?;
        }
        check_gripper_name(&self.ipc.name).map_err(|p| top.err("ipc.name", p))?;
        let ic = top.sub("ipc");
        let domain = match &self.ipc.domain {
            DomainConfig::Default => microgrip_wire::domain::Domain::Default,
            DomainConfig::Dir(d) => {
                let ok = d.starts_with('/')
                    && d.len() <= 128
                    && d.chars()
                        .all(|c| c.is_ascii_alphanumeric() || "/-_.".contains(c))
                    && !d.split('/').any(|part| part == "..");
                if !ok {
                    return Err(ic.err(
                        "domain",
                        format!(
                            "Dir({}) must be an absolute path of at most 128 characters of [A-Za-z0-9/_.-] without ..",
                            quote(d)
                        ),
                    ));
                }
                microgrip_wire::domain::Domain::Dir(d.into())
            }
        };
        ic.int_range(
            "sched_fifo_priority",
            self.ipc.sched_fifo_priority,
            1,
            self.loop_.sched_fifo_priority.saturating_sub(1).max(1),
            "(below loop.sched_fifo_priority)",
        )?;
        if self.ipc.sched_fifo_priority >= self.loop_.sched_fifo_priority {
            return Err(ic.err(
                "sched_fifo_priority",
                format!(
                    "{} must be below loop.sched_fifo_priority ({}): the IPC thread must never preempt the control thread",
                    self.ipc.sched_fifo_priority, self.loop_.sched_fifo_priority
                ),
            ));
        }
        if let WakeConfig::Poll(us) = self.ipc.wake {
            ic.int_range("wake", us, 50, 10_000, "us (Poll)")?;
        }
        let ipc = IpcSpec {
            name: self.ipc.name.clone(),
            domain,
            wake: self.ipc.wake,
            sched_fifo_priority: self.ipc.sched_fifo_priority,
            max_clients: ic.int_range(
                "max_clients",
                self.ipc.max_clients,
                1,
                MAX_IPC_CLIENTS,
                "",
            )?,
            max_recorders: ic.int_range(
                "max_recorders",
                self.ipc.max_recorders,
                1,
                MAX_IPC_RECORDERS,
                "",
            )?,
        };
        Ok(Spec {
            origin: origin.to_string(),
            config: self,
            loop_,
            gripper,
            backend,
            controller,
            ipc,
            safety,
        })
    }
}
