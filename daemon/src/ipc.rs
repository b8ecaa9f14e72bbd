//! The IPC thread (SCHED_OTHER, unpinned): owns every iceoryx2 port. It drains the control
//! thread's samples into telemetry batches and the latest-value state, validates commands
//! (the stateless checks: finite, in range, known), hands them to the control thread, and
//! answers each with the tick at which it took effect.
//!
//! Why a separate thread: iceoryx2's loan allocates (48 B per loan, notes/iceoryx2-0.10.md)
//! and its ports are `!Send`; the control thread must not allocate or make syscalls beyond
//! its I/O and timer. The state is therefore refreshed at the IPC poll rate (every 250 us,
//! with the newest tick), while telemetry carries every tick.

use crate::control_loop::SharedStats;
use crate::rt_link::{IpcEnd, LinkCommand, LinkSample};
use crate::tick::{TickCommand, TickRefusal};
use microgrip_client::service::DaemonPorts;
use microgrip_client::wire::{
    ArmSample, Command, Reason, Reply, State, TELEMETRY_BATCH, TelemetryBatch, TelemetrySample,
    kind,
};
use microgrip_config::ValidConfig;
use microgrip_control::arm::Mode;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::Duration;

/// What the IPC thread needs to know of the configuration.
#[derive(Clone, Debug)]
pub struct IpcParams {
    pub gripper: String,
    pub poll: Duration,
    /// (min, max) deflection setpoint per arm (um).
    pub deflection_limits_um: [(f64, f64); 2],
    pub max_speed_um_s: f64,
    pub rest_gap_um: f64,
    pub rate_hz: u32,
    pub cpu: u32,
}

impl IpcParams {
    pub fn from_config(c: &ValidConfig) -> Self {
        let a = &c.config.arms;
        let microgrip_config::BackendConfig::Sim(sim) = &c.config.backend;
        IpcParams {
            gripper: c.config.ipc.name.clone(),
            poll: Duration::from_micros(250),
            deflection_limits_um: [
                (a.left.min_deflection_um, a.left.max_deflection_um),
                (a.right.min_deflection_um, a.right.max_deflection_um),
            ],
            max_speed_um_s: c.config.controller.max_speed_um_s,
            rest_gap_um: sim.rest_gap_um,
            rate_hz: c.config.loop_.rate_hz,
            cpu: c.config.loop_.cpu,
        }
    }
}

/// The stateless checks. Anything that depends on the loop's state (a fault, a shutdown) is
/// the control thread's to refuse.
pub fn validate(c: &Command, p: &IpcParams) -> Result<TickCommand, Reason> {
    let speed = |s: f64| {
        if !s.is_finite() {
            Err(Reason::NotFinite)
        } else if s < 0.0 || s > p.max_speed_um_s {
            Err(Reason::BadSpeed)
        } else {
            Ok(s)
        }
    };
    let in_stroke = |um: [f64; 2]| {
        if um.iter().any(|v| !v.is_finite()) {
            return Err(Reason::NotFinite);
        }
        for (v, (lo, hi)) in um.iter().zip(p.deflection_limits_um) {
            if *v < lo || *v > hi {
                return Err(Reason::OutOfRange);
            }
        }
        Ok(um)
    };
    match c.kind {
        kind::SET_OPENING => {
            if !c.opening_um.is_finite() {
                return Err(Reason::NotFinite);
            }
            let d = (p.rest_gap_um - c.opening_um) / 2.0;
            Ok(TickCommand::SetDeflections {
                um: in_stroke([d, d])?,
                speed_um_s: speed(c.speed_um_s)?,
            })
        }
        kind::SET_DEFLECTIONS => Ok(TickCommand::SetDeflections {
            um: in_stroke([c.left_um, c.right_um])?,
            speed_um_s: speed(c.speed_um_s)?,
        }),
        kind::SET_MODE => Mode::from_u8(c.mode)
            .map(TickCommand::SetMode)
            .ok_or(Reason::UnknownMode),
        kind::STOP => Ok(TickCommand::Stop),
        kind::CLEAR_FAULT => Ok(TickCommand::ClearFault),
        _ => Err(Reason::UnknownCommand),
    }
}

fn arm(s: &LinkSample, i: usize) -> ArmSample {
    let t = &s.sample;
    ArmSample {
        setpoint_um: t.setpoint_um[i],
        reference_um: t.reference_um[i],
        measured_um: t.measured_um[i],
        command_v: t.command_v[i],
    }
}

fn telemetry_sample(s: &LinkSample) -> TelemetrySample {
    TelemetrySample {
        tick: s.sample.tick,
        time_ns: s.woke_ns as u64,
        mode: s.sample.mode,
        fault: s.sample.fault,
        left: arm(s, 0),
        right: arm(s, 1),
        opening_um: s.sample.opening_um,
    }
}

struct Counters {
    accepted: u64,
    rejected: u64,
}

fn state(s: &LinkSample, p: &IpcParams, shared: &SharedStats, c: &Counters) -> State {
    let g = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
    let t = &s.sample;
    State {
        tick: t.tick,
        time_ns: s.woke_ns as u64,
        rate_hz: p.rate_hz,
        daemon_pid: std::process::id(),
        mode: t.mode,
        realtime: shared.realtime.load(Ordering::Relaxed),
        fault: t.fault,
        rt_flags: g(&shared.rt_flags) as u32,
        cpu: p.cpu,
        left: arm(s, 0),
        right: arm(s, 1),
        opening_um: t.opening_um,
        opening_setpoint_um: p.rest_gap_um - t.setpoint_um[0] - t.setpoint_um[1],
        rest_gap_um: p.rest_gap_um,
        missed_periods: g(&shared.missed_periods),
        lateness_p50_ns: g(&shared.lateness_p50_ns),
        lateness_p99_ns: g(&shared.lateness_p99_ns),
        lateness_p999_ns: g(&shared.lateness_p999_ns),
        lateness_max_ns: g(&shared.lateness_max_ns),
        compute_last_ns: g(&shared.compute_last_ns),
        compute_max_ns: g(&shared.compute_max_ns),
        commands_accepted: c.accepted,
        commands_rejected: c.rejected,
        samples_dropped: g(&shared.samples_dropped),
    }
}

fn reply(id: u64, r: Result<u64, Reason>) -> Reply {
    match r {
        Ok(tick) => Reply {
            id,
            accepted: true,
            reason: Reason::None as u8,
            effective_tick: tick,
        },
        Err(reason) => Reply {
            id,
            accepted: false,
            reason: reason as u8,
            effective_tick: 0,
        },
    }
}

fn run(ports: &mut DaemonPorts, p: &IpcParams, mut end: IpcEnd, shared: &SharedStats) {
    let mut batch = TelemetryBatch::default();
    let mut counters = Counters {
        accepted: 0,
        rejected: 0,
    };
    // Client ids of the requests handed to the control thread, by token.
    let mut in_flight: Vec<(u64, u64)> = Vec::with_capacity(64);
    let report = |what: &str, e: &dyn std::fmt::Display| eprintln!("microgripd: ipc: {what}: {e}");
    loop {
        let finished = shared.finished.load(Ordering::Acquire);
        let mut latest = None;
        while let Some(s) = end.samples.pop() {
            batch.samples[batch.count as usize] = telemetry_sample(&s);
            batch.count += 1;
            if batch.count as usize == TELEMETRY_BATCH {
                if let Err(e) = ports.publish_telemetry(&batch) {
                    report("telemetry", &e);
                }
                batch.seq += 1;
                batch.count = 0;
            }
            latest = Some(s);
        }
        while let Some(a) = end.acks.pop() {
            if let Some(i) = in_flight.iter().position(|(t, _)| *t == a.token) {
                let (token, id) = in_flight.swap_remove(i);
                let r = a.result.map_err(|e| match e {
                    TickRefusal::Faulted => Reason::Faulted,
                    TickRefusal::ShuttingDown => Reason::ShuttingDown,
                });
                if r.is_ok() {
                    counters.accepted += 1;
                } else {
                    counters.rejected += 1;
                }
                let _ = ports.respond(token, reply(id, r));
            }
        }
        if let Some(s) = latest
            && let Err(e) = ports.publish_state(&state(&s, p, shared, &counters))
        {
            report("state", &e);
        }
        loop {
            match ports.receive_command() {
                Ok(None) => break,
                Ok(Some((token, cmd))) => {
                    let verdict = if finished {
                        Err(Reason::ShuttingDown)
                    } else {
                        validate(&cmd, p)
                    };
                    match verdict {
                        Ok(command) if end.commands.push(LinkCommand { token, command }) => {
                            in_flight.push((token, cmd.id))
                        }
                        Ok(_) => {
                            counters.rejected += 1;
                            let _ = ports.respond(token, reply(cmd.id, Err(Reason::Busy)));
                        }
                        Err(reason) => {
                            counters.rejected += 1;
                            let _ = ports.respond(token, reply(cmd.id, Err(reason)));
                        }
                    }
                }
                Err(e) => {
                    report("commands", &e);
                    break;
                }
            }
        }
        if finished && end.samples.is_empty() {
            if batch.count > 0 {
                let _ = ports.publish_telemetry(&batch);
            }
            // Requests the control loop will never answer now.
            for (token, id) in in_flight.drain(..) {
                let _ = ports.respond(token, reply(id, Err(Reason::ShuttingDown)));
            }
            return;
        }
        std::thread::sleep(p.poll);
    }
}

/// Creates the daemon's ports on a new thread and runs it. Returns once the ports exist, or
/// the reason they could not be created (e.g. another daemon serves the same name).
pub fn spawn(
    p: IpcParams,
    end: IpcEnd,
    shared: Arc<SharedStats>,
) -> Result<JoinHandle<()>, String> {
    let (ready_tx, ready_rx) = mpsc::channel();
    let handle = std::thread::Builder::new()
        .name("microgripd-ipc".into())
        .spawn(move || {
            unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0) };
            let mut ports = match DaemonPorts::create(&p.gripper) {
                Ok(ports) => {
                    let _ = ready_tx.send(Ok(()));
                    ports
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e.to_string()));
                    return;
                }
            };
            // Whatever ends this thread while the loop still runs (a panic included) is a
            // failure the control loop must see.
            let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                run(&mut ports, &p, end, &shared)
            }));
            if result.is_err() || !shared.finished.load(Ordering::Acquire) {
                eprintln!("microgripd: the IPC thread ended unexpectedly; ramping down");
                shared.ipc_failed.store(true, Ordering::Release);
            }
        })
        .map_err(|e| format!("cannot start the IPC thread: {e}"))?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(handle),
        Ok(Err(e)) => {
            let _ = handle.join();
            Err(e)
        }
        Err(_) => Err("the IPC thread ended during start-up".into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> IpcParams {
        IpcParams::from_config(&microgrip_config::Config::embedded_default())
    }

    fn cmd(kind: u8) -> Command {
        Command {
            id: 7,
            kind,
            ..Command::default()
        }
    }

    #[test]
    fn opening_maps_to_symmetric_deflections() {
        let c = Command {
            opening_um: 95.0,
            ..cmd(kind::SET_OPENING)
        };
        assert_eq!(
            validate(&c, &params()),
            Ok(TickCommand::SetDeflections {
                um: [2.5, 2.5],
                speed_um_s: 0.0
            })
        );
    }

    #[test]
    fn bad_commands_get_their_reason() {
        let p = params();
        let cases = [
            (
                Command {
                    opening_um: f64::NAN,
                    ..cmd(kind::SET_OPENING)
                },
                Reason::NotFinite,
            ),
            (
                Command {
                    opening_um: f64::INFINITY,
                    ..cmd(kind::SET_OPENING)
                },
                Reason::NotFinite,
            ),
            (
                Command {
                    opening_um: 50.0,
                    ..cmd(kind::SET_OPENING)
                },
                Reason::OutOfRange,
            ),
            (
                Command {
                    left_um: 7.0,
                    right_um: 0.0,
                    ..cmd(kind::SET_DEFLECTIONS)
                },
                Reason::OutOfRange,
            ),
            (
                Command {
                    left_um: 1.0,
                    right_um: -f64::INFINITY,
                    ..cmd(kind::SET_DEFLECTIONS)
                },
                Reason::NotFinite,
            ),
            (
                Command {
                    opening_um: 99.0,
                    speed_um_s: -1.0,
                    ..cmd(kind::SET_OPENING)
                },
                Reason::BadSpeed,
            ),
            (
                Command {
                    opening_um: 99.0,
                    speed_um_s: 1e9,
                    ..cmd(kind::SET_OPENING)
                },
                Reason::BadSpeed,
            ),
            (
                Command {
                    opening_um: 99.0,
                    speed_um_s: f64::NAN,
                    ..cmd(kind::SET_OPENING)
                },
                Reason::NotFinite,
            ),
            (
                Command {
                    mode: 17,
                    ..cmd(kind::SET_MODE)
                },
                Reason::UnknownMode,
            ),
            (cmd(99), Reason::UnknownCommand),
        ];
        for (c, want) in cases {
            assert_eq!(validate(&c, &p), Err(want), "{c:?}");
        }
    }

    #[test]
    fn wire_mode_codes_match_the_controller_modes() {
        for m in microgrip_client::Mode::ALL {
            let c = Mode::from_u8(m as u8).expect("same code");
            assert_eq!(c.name(), m.name());
        }
    }
}
