//! The IPC thread (SCHED_OTHER, unpinned): owns every iceoryx2 port. It drains the control
//! thread's samples into telemetry batches and the latest-value state, validates commands
//! (the stateless checks), hands them to the control thread, and answers each with the tick at
//! which it took effect.
//!
//! Why a separate thread: iceoryx2's loan allocates (48 B per loan, see docs/iceoryx2.md) and
//! its ports are `!Send`; the control thread must not allocate or make system calls beyond its
//! I/O and timer. The state is therefore refreshed at the IPC thread's pace, while telemetry
//! carries every tick.

pub mod server;

use crate::clock::now_ns;
use crate::lifecycle::Lifecycle;
use crate::rt_link::{IpcEnd, LinkCommand};
use crate::stats::SharedStats;
use crate::tick::TickRefusal;
use iceoryx2::prelude::{CallbackProgression, SignalHandlingMode, WaitSetBuilder};
use microgrip_config::Spec;
use microgrip_config::command::{CommandLimits, validate};
use microgrip_wire::{
    Lifecycle as WireLifecycle, Reason, Reply, State, TELEMETRY_BATCH, TelemetryBatch,
    TelemetrySample, WIRE_VERSION, rt_flags,
};
use server::{DaemonPorts, PortsError, Wakeups};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::Duration;

/// How the IPC thread waits between cycles (`ipc.wake`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Wake {
    /// On clients' notifications, and at least every interval (state and telemetry).
    Events(Duration),
    /// A fixed poll (the former behaviour, kept to compare).
    Poll(Duration),
}

/// The longest sleep of the event-driven IPC thread: state and telemetry go out at least this
/// often (iceoryx2's WaitSet waits in whole milliseconds).
pub const EVENT_INTERVAL: Duration = Duration::from_millis(1);

/// What the IPC thread needs to know of the configuration (all from the one spec).
#[derive(Clone, Debug)]
pub struct IpcParams {
    pub gripper_name: String,
    pub wake: Wake,
    pub limits: CommandLimits,
    pub rate_hz: u32,
    pub cpu: u32,
    pub capacity: server::Capacity,
    pub domain: microgrip_wire::domain::Domain,
    /// Fault injection (`--inject-ipc-prefix`): a fixed prefix instead of a random one.
    pub fixed_prefix: Option<String>,
    /// SCHED_FIFO priority of the IPC thread (`ipc.sched_fifo_priority`).
    pub fifo_priority: u8,
}

impl IpcParams {
    pub fn from_spec(s: &Spec) -> Self {
        IpcParams {
            gripper_name: s.ipc.name.clone(),
            wake: match s.ipc.wake {
                microgrip_config::WakeConfig::Events => Wake::Events(EVENT_INTERVAL),
                microgrip_config::WakeConfig::Poll(us) => {
                    Wake::Poll(Duration::from_micros(us as u64))
                }
            },
            limits: CommandLimits::from_spec(s),
            rate_hz: s.loop_.rate_hz,
            cpu: s.loop_.cpu,
            capacity: server::Capacity {
                clients: s.ipc.max_clients as usize,
                recorders: s.ipc.max_recorders as usize,
            },
            domain: s.ipc.domain.clone(),
            fixed_prefix: None,
            fifo_priority: s.ipc.sched_fifo_priority,
        }
    }
}

struct Counters {
    accepted: u64,
    rejected: u64,
}

fn state(
    s: &TelemetrySample,
    p: &IpcParams,
    shared: &SharedStats,
    life: &Lifecycle,
    c: &Counters,
) -> State {
    let g = SharedStats::get;
    let flags = shared.rt_flags.load(std::sync::atomic::Ordering::Relaxed)
        | shared.ipc_rt.load(std::sync::atomic::Ordering::Relaxed);
    State {
        sample: *s,
        wire_version: WIRE_VERSION,
        rate_hz: p.rate_hz,
        daemon_pid: std::process::id(),
        cpu: p.cpu,
        rt_flags: flags,
        realtime: (flags & rt_flags::REQUIRED == rt_flags::REQUIRED) as u8,
        lifecycle: if life.is_stopping() {
            WireLifecycle::Stopping
        } else {
            WireLifecycle::Running
        } as u8,
        _pad0: 0,
        published_ns: now_ns() as u64,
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
        rest_gap_um: p.limits.gripper.rest_gap_um,
    }
}

fn outcome(r: Result<u64, TickRefusal>) -> Result<u64, Reason> {
    r.map_err(|e| match e {
        TickRefusal::Faulted => Reason::Faulted,
        TickRefusal::ShuttingDown => Reason::ShuttingDown,
    })
}

/// The token of a stop that came as a notification: no request waits for its answer
/// ([`DaemonPorts::respond`] ignores it, as request tokens start at 1).
const STOP_NOTIFICATION_TOKEN: u64 = 0;

/// The IPC thread's state between cycles.
struct Cycle {
    batch: TelemetryBatch,
    counters: Counters,
    /// A stop notification not yet handed to the control thread (its ring was full).
    stop_pending: bool,
}

fn report(what: &str, e: &dyn std::fmt::Display) {
    eprintln!("microgripd: ipc: {what}: {e}");
}

impl Cycle {
    /// One pass: stop notifications, samples into telemetry and state, acknowledgements into
    /// replies, new requests into the command ring. True once the loop finished and every
    /// sample is out.
    fn run(
        &mut self,
        ports: &mut DaemonPorts,
        wake: &Wakeups,
        p: &IpcParams,
        end: &mut IpcEnd,
        shared: &SharedStats,
        life: &Lifecycle,
    ) -> bool {
        let finished = life.is_finished();
        match wake.stop_requested() {
            Ok(stop) => self.stop_pending |= stop,
            Err(e) => report("stop", &e),
        }
        // Token 0: nobody waits for the acknowledgement of a stop notification.
        if self.stop_pending
            && !finished
            && end.commands.push(LinkCommand {
                token: STOP_NOTIFICATION_TOKEN,
                command: crate::tick::TickCommand::Stop,
            })
        {
            self.stop_pending = false;
        }
        // Requests first: a woken IPC thread hands a command to the control thread before
        // it spends time publishing.
        loop {
            match ports.receive_command() {
                Ok(None) => break,
                Ok(Some((token, cmd))) => {
                    let verdict = if finished {
                        Err(Reason::ShuttingDown)
                    } else {
                        validate(&cmd, &p.limits)
                    };
                    let refused = match verdict {
                        Ok(command) if end.commands.push(LinkCommand { token, command }) => None,
                        Ok(_) => Some(Reason::Busy),
                        Err(reason) => Some(reason),
                    };
                    if let Some(reason) = refused {
                        self.counters.rejected += 1;
                        ports.respond(token, |c| Reply::rejected(c.id, reason));
                    }
                }
                Err(e) => {
                    report("commands", &e);
                    break;
                }
            }
        }
        let batch = &mut self.batch;
        let mut latest = None;
        while let Some(s) = end.samples.pop() {
            batch.samples[batch.count as usize] = s;
            batch.count += 1;
            if batch.count as usize == TELEMETRY_BATCH {
                if let Err(e) = ports.publish_telemetry(batch) {
                    report("telemetry", &e);
                }
                batch.seq += 1;
                batch.count = 0;
            }
            latest = Some(s);
        }
        let counters = &mut self.counters;
        while let Some(a) = end.acks.pop() {
            let r = outcome(a.result);
            if r.is_ok() {
                counters.accepted += 1;
            } else {
                counters.rejected += 1;
            }
            ports.respond(a.token, |c| match r {
                Ok(tick) => Reply::accepted(c.id, tick),
                Err(reason) => Reply::rejected(c.id, reason),
            });
        }
        if let Some(s) = latest
            && let Err(e) = ports.publish_state(&state(&s, p, shared, life, counters))
        {
            report("state", &e);
        }
        if finished && end.samples.is_empty() {
            if batch.count > 0 {
                let _ = ports.publish_telemetry(batch);
            }
            // Requests the control loop will never answer now.
            ports.respond_all(|c| Reply::rejected(c.id, Reason::ShuttingDown));
            return true;
        }
        false
    }
}

/// While requests wait for the control thread's acknowledgement (at most two ticks), the IPC
/// thread naps this long between looks instead of sleeping to its interval.
pub const ACK_NAP: Duration = Duration::from_micros(20);

fn run(
    ports: &mut DaemonPorts,
    wake: &Wakeups,
    p: &IpcParams,
    mut end: IpcEnd,
    shared: &SharedStats,
    life: &Lifecycle,
) -> Result<(), server::IpcError> {
    let mut cycle = Cycle {
        batch: TelemetryBatch::default(),
        counters: Counters {
            accepted: 0,
            rejected: 0,
        },
        stop_pending: false,
    };
    match p.wake {
        Wake::Poll(period) => {
            while !cycle.run(ports, wake, p, &mut end, shared, life) {
                std::thread::sleep(period);
            }
        }
        Wake::Events(interval) => {
            let ws = WaitSetBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<iceoryx2::service::ipc::Service>()
                .map_err(server::ipc("create the WaitSet"))?;
            let command = ws
                .attach_notification(&wake.command)
                .map_err(server::ipc("attach the command listener"))?;
            let _stop = ws
                .attach_notification(&wake.stop)
                .map_err(server::ipc("attach the stop listener"))?;
            while !cycle.run(ports, wake, p, &mut end, shared, life) {
                if ports.pending_replies() > 0 {
                    std::thread::sleep(ACK_NAP);
                    continue;
                }
                // Sleeps until a client notifies (a request, a stop) or the interval passes
                // (state and telemetry go out then).
                let woke = ws.wait_and_process_once_with_timeout(
                    |id| {
                        if id.has_event_from(&command)
                            && let Err(e) = wake.drain_command()
                        {
                            report("command events", &e);
                        }
                        CallbackProgression::Continue
                    },
                    interval,
                );
                if let Err(e) = woke {
                    report("wait", &e);
                    std::thread::sleep(interval);
                }
            }
        }
    }
    Ok(())
}

/// How long creating the ports may take (iceoryx2's own creation timeout is 2 s per resource).
pub const SET_UP_BOUND: Duration = Duration::from_secs(10);

/// Creates the daemon's ports on a new thread and runs it. Returns once the ports exist, or
/// the reason they could not be created (e.g. another daemon serves the same name).
pub fn spawn(
    p: IpcParams,
    end: IpcEnd,
    shared: Arc<SharedStats>,
    life: &'static Lifecycle,
) -> Result<JoinHandle<()>, PortsError> {
    let (ready_tx, ready_rx) = mpsc::channel();
    let handle = std::thread::Builder::new()
        .name("microgripd-ipc".into())
        .spawn(move || {
            // The IPC thread sleeps on short deadlines: no 50 us timer slack.
            crate::rt::set_timer_slack_ns(1);
            // Woken by clients, it must run at once: SCHED_FIFO below the control thread, and
            // off the control thread's CPU when there is another one.
            shared.ipc_rt.store(
                crate::rt::setup_ipc_thread(p.cpu, p.fifo_priority),
                Ordering::Relaxed,
            );
            let (mut ports, wake) = match DaemonPorts::create(
                &p.gripper_name,
                p.capacity,
                &p.domain,
                p.fixed_prefix.as_deref(),
            ) {
                Ok(ports) => {
                    let _ = ready_tx.send(Ok(()));
                    ports
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return;
                }
            };
            // Whatever ends this thread while the loop still runs (a panic included) is a
            // failure the control loop must see.
            let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                run(&mut ports, &wake, &p, end, &shared, life)
            }));
            if let Ok(Err(e)) = &result {
                eprintln!("microgripd: the IPC thread failed: {e}");
            }
            if !matches!(result, Ok(Ok(()))) || !life.is_finished() {
                eprintln!("microgripd: the IPC thread ended unexpectedly; ramping down");
                life.mark_ipc_lost();
            }
        })
        .map_err(|e| {
            PortsError::Ipc(server::IpcError {
                what: "spawn the IPC thread",
                source: Box::new(e),
            })
        })?;
    // Bounded: a damaged segment must not hang the daemon before it serves (it would be
    // deaf to SIGTERM too). On a timeout the caller exits; the stuck thread goes with it.
    match ready_rx.recv_timeout(SET_UP_BOUND) {
        Ok(Ok(())) => Ok(handle),
        Ok(Err(e)) => {
            let _ = handle.join();
            Err(e)
        }
        Err(mpsc::RecvTimeoutError::Timeout) => Err(PortsError::SetUpTimeout(SET_UP_BOUND)),
        Err(mpsc::RecvTimeoutError::Disconnected) => Err(PortsError::Ipc(server::IpcError {
            what: "the IPC thread ended during start-up",
            source: "no ports".into(),
        })),
    }
}
