//! The state in names and units (`gripctl status --json`, the Python binding's
//! `State.to_dict()`): one form for every reader that has no record layout.

use microgrip_wire::{ArmSample, Lifecycle, State, mode_name, rt_flags};
use serde::Serialize;

/// One arm in [`StatusJson`].
#[derive(Clone, Debug, Serialize)]
pub struct ArmJson {
    pub setpoint_um: f64,
    pub reference_um: f64,
    pub measured_um: f64,
    pub command_v: f64,
    pub feedforward_v: f64,
    pub adc_v: f64,
    pub dac_v: f64,
    pub flags: Vec<&'static str>,
}

/// The state as `gripctl status --json` prints it (README, "Status"), and as the Python
/// binding's `State.to_dict()` returns it: names and units a reader needs no layout for.
#[derive(Clone, Debug, Serialize)]
pub struct StatusJson {
    pub tick: u64,
    pub time_s: f64,
    pub age_us: f64,
    pub rate_hz: u32,
    pub daemon_pid: u32,
    pub wire_version: u32,
    pub lifecycle: &'static str,
    pub mode: String,
    pub fault: Option<String>,
    pub realtime: bool,
    pub rt_flags: Vec<String>,
    /// The required real-time parts that are not active (empty when `realtime`).
    pub rt_missing: Vec<String>,
    pub cpu: u32,
    pub opening_um: f64,
    pub opening_setpoint_um: f64,
    pub rest_gap_um: f64,
    pub left: ArmJson,
    pub right: ArmJson,
    pub missed_periods: u64,
    pub lateness_p50_us: f64,
    pub lateness_p99_us: f64,
    pub lateness_p999_us: f64,
    pub lateness_max_us: f64,
    pub compute_last_us: f64,
    pub compute_max_us: f64,
    pub commands_accepted: u64,
    pub commands_rejected: u64,
    pub samples_dropped: u64,
    pub connections_dropped: u64,
    pub clients_reclaimed: u64,
}

impl ArmJson {
    pub fn of(a: &ArmSample) -> ArmJson {
        ArmJson {
            setpoint_um: a.setpoint_um,
            reference_um: a.reference_um,
            measured_um: a.measured_um,
            command_v: a.command_v,
            feedforward_v: a.feedforward_v,
            adc_v: a.adc_v,
            dac_v: a.dac_v,
            flags: flag_names(a.flags),
        }
    }
}

/// The names of an arm's flags that are set (`limited_high`, `shaped`, ...: docs/wire.md).
pub fn flag_names(flags: u32) -> Vec<&'static str> {
    microgrip_wire::arm_flags::NAMES
        .iter()
        .filter(|(b, _)| flags & b != 0)
        .map(|(_, n)| *n)
        .collect()
}

/// The lifecycle's name (`running`, ...), `unknown` for a code this build does not know.
pub fn lifecycle(s: &State) -> &'static str {
    Lifecycle::from_code(s.lifecycle).map_or("unknown", Lifecycle::name)
}

impl StatusJson {
    pub fn of(s: &State) -> StatusJson {
        let us = |ns: u64| ns as f64 / 1e3;
        let t = &s.sample;
        StatusJson {
            tick: t.tick,
            time_s: t.time_ns as f64 / 1e9,
            age_us: us(s.published_ns.saturating_sub(t.time_ns)),
            rate_hz: s.rate_hz,
            daemon_pid: s.daemon_pid,
            wire_version: s.wire_version,
            lifecycle: lifecycle(s),
            mode: mode_name(t.mode),
            fault: t.fault().map(|f| f.to_string()),
            realtime: s.realtime != 0,
            rt_flags: rt_flags::names(s.rt_flags),
            rt_missing: rt_flags::names(rt_flags::REQUIRED & !s.rt_flags),
            cpu: s.cpu,
            opening_um: t.opening_um,
            opening_setpoint_um: t.opening_setpoint_um,
            rest_gap_um: s.rest_gap_um,
            left: ArmJson::of(&t.left),
            right: ArmJson::of(&t.right),
            missed_periods: s.missed_periods,
            lateness_p50_us: us(s.lateness_p50_ns),
            lateness_p99_us: us(s.lateness_p99_ns),
            lateness_p999_us: us(s.lateness_p999_ns),
            lateness_max_us: us(s.lateness_max_ns),
            compute_last_us: us(s.compute_last_ns),
            compute_max_us: us(s.compute_max_ns),
            commands_accepted: s.commands_accepted,
            commands_rejected: s.commands_rejected,
            samples_dropped: s.samples_dropped,
            connections_dropped: s.connections_dropped,
            clients_reclaimed: s.clients_reclaimed,
        }
    }
}
