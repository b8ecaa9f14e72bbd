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
use iceoryx2::service::Service as IoxService;
use microgrip_config::Spec;
use microgrip_config::command::{CommandLimits, validate};
use microgrip_wire::domain_service::DomainService;
use microgrip_wire::{
    Lifecycle as WireLifecycle, Reason, Rejection, Reply, State, TELEMETRY_BATCH, TelemetryBatch,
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
        connections_dropped: g(&shared.connections_dropped),
        clients_reclaimed: g(&shared.clients_reclaimed),
    }
}

fn outcome(r: Result<u64, TickRefusal>) -> Result<u64, Rejection> {
    r.map_err(|e| match e {
        TickRefusal::Faulted(f) => Rejection::new(Reason::Faulted).with_fault(f),
        TickRefusal::ShuttingDown => Rejection::new(Reason::ShuttingDown),
        TickRefusal::ModeOff => Rejection::new(Reason::ModeOff),
    })
}

/// The IPC thread's state between cycles.
struct Cycle {
    batch: TelemetryBatch,
    counters: Counters,
    /// When dead clients were last looked for.
    reclaimed_at: std::time::Instant,
}

/// How often the IPC thread looks for dead clients to reclaim (`DaemonPorts::reclaim_dead_clients`).
pub const RECLAIM_INTERVAL: Duration = Duration::from_millis(500);

fn report(what: &str, e: &dyn std::fmt::Display) {
    eprintln!("microgripd: ipc: {what}: {e}");
}

impl Cycle {
    /// One pass: samples into telemetry and state, acknowledgements into replies, new
    /// requests into the command ring (stop notifications are the stop thread's,
    /// [`stop_thread`]). True once the loop finished and every sample is out.
    fn run<S: IoxService>(
        &mut self,
        ports: &mut DaemonPorts<S>,
        p: &IpcParams,
        end: &mut IpcEnd,
        shared: &SharedStats,
        life: &Lifecycle,
    ) -> bool {
        // The watchdog's evidence that this thread works.
        shared.ipc_cycles.fetch_add(1, Ordering::Relaxed);
        let finished = life.is_finished();
        if self.reclaimed_at.elapsed() >= RECLAIM_INTERVAL {
            self.reclaimed_at = std::time::Instant::now();
            let (cleaned, failed) = ports.reclaim_dead_clients();
            shared
                .clients_reclaimed
                .fetch_add(cleaned, Ordering::Relaxed);
            if failed > 0 && shared.reclaim_failures.fetch_add(1, Ordering::Relaxed) == 0 {
                report(
                    "dead clients",
                    &format!("{failed} could not be cleaned up (reported once)"),
                );
            }
        }
        // Requests first: a woken IPC thread hands a command to the control thread before
        // it spends time publishing.
        loop {
            match ports.receive_command() {
                Ok(None) => break,
                Ok(Some((token, cmd))) => {
                    let verdict = if finished {
                        Err(Rejection::new(Reason::ShuttingDown))
                    } else {
                        validate(&cmd, &p.limits)
                    };
                    let refused = match verdict {
                        Ok(command) if end.commands.push(LinkCommand { token, command }) => {
                            ports.mark_handed(token);
                            None
                        }
                        Ok(_) => Some(Rejection::new(Reason::Busy)),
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

fn run<S: IoxService>(
    ports: &mut DaemonPorts<S>,
    wake: &Wakeups<S>,
    p: &IpcParams,
    mut end: IpcEnd,
    shared: &SharedStats,
    life: &Lifecycle,
) -> Result<(), server::IpcError>
where
    iceoryx2::port::listener::Listener<S>: iceoryx2::prelude::SynchronousMultiplexing,
{
    let mut cycle = Cycle {
        batch: TelemetryBatch::default(),
        counters: Counters {
            accepted: 0,
            rejected: 0,
        },
        reclaimed_at: std::time::Instant::now(),
    };
    match p.wake {
        Wake::Poll(period) => {
            while !cycle.run(ports, p, &mut end, shared, life) {
                std::thread::sleep(period);
            }
        }
        Wake::Events(interval) => {
            let ws = WaitSetBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<S>()
                .map_err(server::ipc("create the WaitSet"))?;
            let command = ws
                .attach_notification(&wake.command)
                .map_err(server::ipc("attach the command listener"))?;
            while !cycle.run(ports, p, &mut end, shared, life) {
                if ports.pending_replies() > 0 {
                    std::thread::sleep(ACK_NAP);
                    continue;
                }
                // Sleeps until a client notifies a request or the interval passes (state and
                // telemetry go out then).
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

/// How long the stop thread sleeps between looks at the lifecycle (it wakes at once on a
/// notification).
const STOP_WAIT: Duration = Duration::from_millis(100);

/// The stop thread: the `stop` event's only listener, on a node of its own, at the IPC
/// thread's priority. A notification adds one to `SharedStats::stop_notifications`, which
/// the control thread reads every tick: a stop gets through while the IPC thread is stalled
/// or gone (issue #21: with only the IPC thread stopped, `gripctl stop` was lost).
fn stop_thread<S: IoxService>(
    stop: server::StopListener<S>,
    shared: &SharedStats,
    life: &Lifecycle,
) {
    while !life.is_finished() {
        match stop.wait(STOP_WAIT) {
            Ok(true) => {
                shared.stop_notifications.fetch_add(1, Ordering::Release);
            }
            Ok(false) => {}
            Err(e) => {
                report("stop listener", &e);
                std::thread::sleep(STOP_WAIT);
            }
        }
    }
}

/// Starts the stop thread on `config` (the daemon's domain) for `gripper`.
fn spawn_stop_thread<S: IoxService>(
    config: iceoryx2::config::Config,
    p: &IpcParams,
    shared: Arc<SharedStats>,
    life: &'static Lifecycle,
) -> Result<JoinHandle<()>, PortsError> {
    let (ready_tx, ready_rx) = mpsc::channel();
    let (gripper, cpu, prio) = (p.gripper_name.clone(), p.cpu, p.fifo_priority);
    let handle = std::thread::Builder::new()
        .name("microgripd-stop".into())
        .spawn(move || {
            crate::rt::set_timer_slack_ns(1);
            crate::rt::setup_ipc_thread(cpu, prio, "stop thread");
            match server::StopListener::<S>::create(&config, &gripper) {
                Ok(l) => {
                    let _ = ready_tx.send(Ok(()));
                    stop_thread(l, &shared, life);
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                }
            }
        })
        .map_err(|e| {
            PortsError::Ipc(server::IpcError {
                what: "spawn the stop thread",
                source: Box::new(e),
            })
        })?;
    wait_ready(&ready_rx, SET_UP_BOUND, life, cpu).map(|()| handle)
}

/// How long creating the ports may take (iceoryx2's own creation timeout is 2 s per resource).
pub const SET_UP_BOUND: Duration = Duration::from_secs(10);

/// The daemon's IPC side: the IPC thread and the stop thread.
pub struct IpcThreads {
    pub ipc: JoinHandle<()>,
    pub stop: JoinHandle<()>,
}

impl IpcThreads {
    /// Waits at most `bound` for both to end (after `Lifecycle::mark_finished`): Some(false)
    /// if one panicked, None if one did not end in time (a stalled thread: it is left to the
    /// process's exit).
    pub fn join_within(self, bound: Duration) -> Option<bool> {
        let start = std::time::Instant::now();
        while !(self.ipc.is_finished() && self.stop.is_finished()) {
            if start.elapsed() >= bound {
                return None;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let ipc = self.ipc.join().is_ok();
        Some(self.stop.join().is_ok() && ipc)
    }
}

/// Why the set-up may have timed out: another process's real-time threads on the CPUs of the
/// IPC and stop threads (every CPU but the control loop's), which starve them (seen: a second
/// daemon's loop), named; else the damaged or foreign segment that the bound is for.
pub fn set_up_timeout_cause(control_cpu: u32) -> String {
    let cpus = crate::rt::available_cpus();
    let ipc_cpus: Vec<usize> = (0..cpus)
        .filter(|&c| cpus == 1 || c as u32 != control_cpu)
        .collect();
    let competing: Vec<_> = microgrip_wire::sched::realtime_threads()
        .into_iter()
        .filter(|t| t.cpus.iter().any(|c| ipc_cpus.contains(c)))
        .collect();
    if competing.is_empty() {
        format!(
            "no other process runs a real-time thread on the IPC thread's CPUs ({}), so the likely cause is a damaged or foreign shared-memory segment in the domain",
            microgrip_wire::sched::cpu_list(&ipc_cpus)
        )
    } else {
        format!(
            "the IPC thread (CPUs {}) was likely starved by real-time threads of other processes there: {}. Stop or move them (another daemon's loop? an emulated card?) and start again",
            microgrip_wire::sched::cpu_list(&ipc_cpus),
            microgrip_wire::sched::describe(&competing, 4)
        )
    }
}

/// Waits for a start-up result on `rx` for at most `bound`, giving up at once when a stop
/// (SIGTERM) is requested: no wait of the start-up is deaf to it.
fn wait_ready<T>(
    rx: &mpsc::Receiver<Result<T, PortsError>>,
    bound: Duration,
    life: &Lifecycle,
    control_cpu: u32,
) -> Result<T, PortsError> {
    let start = std::time::Instant::now();
    loop {
        match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(r) => return r,
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                return Err(PortsError::Ipc(server::IpcError {
                    what: "the IPC thread ended during start-up",
                    source: "no ports".into(),
                }));
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
        }
        if life.stop_requested() {
            return Err(PortsError::Interrupted);
        }
        if start.elapsed() >= bound {
            return Err(PortsError::SetUpTimeout {
                bound,
                cause: set_up_timeout_cause(control_cpu),
            });
        }
    }
}

/// Creates the daemon's ports on a new thread and runs it, and starts the stop thread: with
/// iceoryx2's `ipc::Service` in the default domain, with [`DomainService`] (every resource a
/// file under the domain directory) in a deployed one. Returns once the ports exist, or the
/// reason they could not be created (e.g. another daemon serves the same name).
pub fn spawn(
    p: IpcParams,
    end: IpcEnd,
    shared: Arc<SharedStats>,
    life: &'static Lifecycle,
) -> Result<IpcThreads, PortsError> {
    match p.domain {
        microgrip_wire::domain::Domain::Default => {
            spawn_on::<iceoryx2::service::ipc::Service>(p, end, shared, life)
        }
        microgrip_wire::domain::Domain::Dir(_) => spawn_on::<DomainService>(p, end, shared, life),
    }
}

fn spawn_on<S: IoxService>(
    p: IpcParams,
    end: IpcEnd,
    shared: Arc<SharedStats>,
    life: &'static Lifecycle,
) -> Result<IpcThreads, PortsError>
where
    iceoryx2::port::listener::Listener<S>: iceoryx2::prelude::SynchronousMultiplexing,
{
    let (ready_tx, ready_rx) = mpsc::channel();
    let params = p.clone();
    let ipc_shared = Arc::clone(&shared);
    let handle = std::thread::Builder::new()
        .name("microgripd-ipc".into())
        .spawn(move || {
            let shared = ipc_shared;
            // The IPC thread sleeps on short deadlines: no 50 us timer slack.
            crate::rt::set_timer_slack_ns(1);
            // Woken by clients, it must run at once: SCHED_FIFO below the control thread, and
            // off the control thread's CPU when there is another one.
            shared.ipc_rt.store(
                crate::rt::setup_ipc_thread(p.cpu, p.fifo_priority, "IPC thread"),
                Ordering::Relaxed,
            );
            let (mut ports, wake) = match DaemonPorts::<S>::create(
                &p.gripper_name,
                p.capacity,
                &p.domain,
                p.fixed_prefix.as_deref(),
                Arc::clone(&shared),
            ) {
                Ok((ports, wake, config)) => {
                    let _ = ready_tx.send(Ok(config));
                    (ports, wake)
                }
                Err(e) => {
                    // A full tmpfs is why the services could not be made: say so.
                    let e = match (&e, &p.domain) {
                        (PortsError::Ipc(_), microgrip_wire::domain::Domain::Dir(dir)) => {
                            microgrip_wire::domain::full_message(dir)
                                .map_or(e, PortsError::DomainFull)
                        }
                        _ => e,
                    };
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
    let config = match wait_ready(&ready_rx, SET_UP_BOUND, life, params.cpu) {
        Ok(c) => c,
        Err(e) => {
            if !matches!(e, PortsError::SetUpTimeout { .. } | PortsError::Interrupted) {
                let _ = handle.join();
            }
            return Err(e);
        }
    };
    let stop = spawn_stop_thread::<S>(config, &params, shared, life)?;
    Ok(IpcThreads { ipc: handle, stop })
}
