//! The client's side of the iceoryx2 services under `microgrip/<gripper>/` (the daemon's side
//! is in microgripd's `ipc::server`; the contract both use is `microgrip-wire`).

use crate::error::{ConnectError, IpcError};
use core::time::Duration;
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::listener::ListenerCreateError;
use iceoryx2::port::notifier::NotifierCreateError;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::prelude::*;
use iceoryx2::service::Service as IoxService;
use iceoryx2::service::builder::event::EventOpenError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::builder::request_response::RequestResponseOpenError;
use iceoryx2::service::port_factory::client::ClientCreateError;
use microgrip_wire::domain_service::DomainService;
use microgrip_wire::services::{STOP_EVENT_ID, Service, service_path};
use microgrip_wire::{Command, Reply, State, TelemetryBatch, WIRE_VERSION, WIRE_VERSION_KEY};
use std::cell::Cell;

/// Telemetry messages this client may hold (the daemon's buffer).
pub const TELEMETRY_BUFFER: usize = 256;

pub(crate) fn ipc<E: std::error::Error + Send + Sync + 'static>(
    what: &'static str,
) -> impl FnOnce(E) -> IpcError {
    move |e| IpcError {
        what,
        source: Box::new(e),
    }
}

fn name(gripper: &str, s: Service) -> Result<ServiceName, IpcError> {
    ServiceName::new(&service_path(gripper, s)).map_err(ipc("service name"))
}

type CmdClient<S> = Client<S, Command, (), Reply, ()>;

/// The client's ports, on one iceoryx2 service type: `ipc::Service` in the default domain,
/// `DomainService` in a deployed one (microgrip_wire::domain_service).
struct Ports<S: IoxService> {
    node: Node<S>,
    gripper: String,
    state: Subscriber<S, State, ()>,
    listener: Listener<S>,
    command: CmdClient<S>,
    /// Wakes the daemon's IPC thread after each request.
    command_notifier: iceoryx2::port::notifier::Notifier<S>,
}

/// The client's ports, whichever the domain's service type.
pub struct ClientPorts(AnyPorts);

enum AnyPorts {
    Posix(Ports<ipc::Service>),
    Domain(Ports<DomainService>),
}

/// A request in flight.
pub struct PendingReply(AnyPending);

enum AnyPending {
    Posix(PendingResponse<ipc::Service, Command, (), Reply, ()>),
    Domain(PendingResponse<DomainService, Command, (), Reply, ()>),
}

/// Runs `$e` with `$p` bound to the ports of either service type.
macro_rules! each {
    ($self:expr, $p:ident => $e:expr) => {
        match &$self.0 {
            AnyPorts::Posix($p) => $e,
            AnyPorts::Domain($p) => $e,
        }
    };
}

/// The wire version a service advertises (None: it advertises none, an older daemon).
fn advertised_version(attrs: &iceoryx2::service::attribute::AttributeSet) -> Option<u32> {
    attrs
        .iter()
        .find(|a| a.key() == WIRE_VERSION_KEY)
        .and_then(|a| a.value().to_string().parse().ok())
}

/// `gripper`'s domain (docs/deployment.md) and its iceoryx2 configuration.
fn domain_config(
    gripper: &str,
) -> Result<(microgrip_wire::domain::Domain, iceoryx2::config::Config), ConnectError> {
    use microgrip_wire::domain::{Domain, DomainError};
    let domain = Domain::for_client();
    let config = domain.client_config(gripper).map_err(|e| match e {
        DomainError::NotServed { .. } => ConnectError::DaemonNotRunning(gripper.to_string()),
        DomainError::NotPermitted { .. } => ConnectError::NotPermitted(e.to_string()),
        other => ConnectError::Domain(other.to_string()),
    })?;
    Ok((domain, config))
}

fn node_for_client<S: IoxService>(
    config: &iceoryx2::config::Config,
) -> Result<Node<S>, ConnectError> {
    // Quiet by default (the "no config file" warning); IOX2_LOG_LEVEL overrides.
    set_log_level_from_env_or(LogLevel::Error);
    static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let node_name: NodeName = format!("microgrip-client-{}-{n}", std::process::id())
        .as_str()
        .try_into()
        .map_err(ipc("node name"))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .map_err(|e| {
            // iceoryx2 says `UnableToGenerateUniqueNodeId`: say whose directory is in the way.
            microgrip_wire::domain::unwritable_iceoryx2_dir(config)
                .map_or_else(|| ipc("create node")(e).into(), ConnectError::NotPermitted)
        })
}

impl ClientPorts {
    /// The gripper these ports reach.
    pub fn gripper(&self) -> &str {
        each!(self, p => &p.gripper)
    }

    pub fn connect(gripper: &str) -> Result<Self, ConnectError> {
        microgrip_wire::services::check_gripper_name(gripper).map_err(ConnectError::BadName)?;
        let (domain, config) = domain_config(gripper)?;
        match &domain {
            microgrip_wire::domain::Domain::Default => Ok(ClientPorts(AnyPorts::Posix(
                Ports::connect(gripper, &config)?,
            ))),
            microgrip_wire::domain::Domain::Dir(dir) => {
                match Ports::connect(gripper, &config) {
                    Ok(p) => Ok(ClientPorts(AnyPorts::Domain(p))),
                    // A full tmpfs is why this client's segments could not be made: say so.
                    Err(ConnectError::Ipc(e)) => Err(microgrip_wire::domain::full_message(dir)
                        .map_or(ConnectError::Ipc(e), ConnectError::DomainFull)),
                    Err(e) => Err(e),
                }
            }
        }
    }

    /// The newest state received so far, draining the buffer.
    pub fn latest_state(&self) -> Result<Option<State>, IpcError> {
        each!(self, p => p.latest_state())
    }

    /// Blocks (no spinning) until the daemon signals new state or `timeout` passes.
    pub fn wait_for_state_event(&self, timeout: Duration) -> Result<(), IpcError> {
        each!(self, p => p.wait_for_state_event(timeout))
    }

    /// Sends a request and wakes the daemon's IPC thread for it.
    pub fn send(&self, c: Command) -> Result<PendingReply, IpcError> {
        Ok(PendingReply(match &self.0 {
            AnyPorts::Posix(p) => AnyPending::Posix(p.send(c)?),
            AnyPorts::Domain(p) => AnyPending::Domain(p.send(c)?),
        }))
    }

    pub fn receive_reply(pending: &PendingReply) -> Result<Option<Reply>, IpcError> {
        Ok(match &pending.0 {
            AnyPending::Posix(r) => r.receive().map_err(ipc("receive reply"))?.map(|r| *r),
            AnyPending::Domain(r) => r.receive().map_err(ipc("receive reply"))?.map(|r| *r),
        })
    }

    pub fn telemetry(&self) -> Result<TelemetrySubscriber, ConnectError> {
        Ok(TelemetrySubscriber {
            sub: match &self.0 {
                AnyPorts::Posix(p) => AnySubscriber::Posix(p.telemetry()?),
                AnyPorts::Domain(p) => AnySubscriber::Domain(p.telemetry()?),
            },
            last_seq: Cell::new(None),
            lost: Cell::new(0),
            first: Cell::new(None),
        })
    }
}

impl<S: IoxService> Ports<S> {
    fn connect(gripper: &str, config: &iceoryx2::config::Config) -> Result<Self, ConnectError> {
        let node = node_for_client::<S>(config)?;
        let not_running = || ConnectError::DaemonNotRunning(gripper.to_string());
        let full = |what| ConnectError::Full {
            gripper: gripper.to_string(),
            what,
        };
        const NODES: &str = "no more nodes may open its services (ipc.max_clients)";
        // The event service has no payload type: it opens whatever the daemon's version, so
        // the version check can name both versions instead of failing on a type mismatch.
        let event = node
            .service_builder(&name(gripper, Service::State)?)
            .event()
            .open()
            .map_err(|e| match e {
                EventOpenError::DoesNotExist => not_running(),
                EventOpenError::ExceedsMaxNumberOfNodes => full(NODES),
                other => ipc("open state event")(other).into(),
            })?;
        let daemon = advertised_version(event.attributes());
        if daemon != Some(WIRE_VERSION) {
            return Err(ConnectError::VersionMismatch {
                daemon,
                client: WIRE_VERSION,
            });
        }
        let listener = event.listener_builder().create().map_err(|e| match e {
            ListenerCreateError::ExceedsMaxSupportedListeners => {
                full("no more state listeners (ipc.max_clients)")
            }
            other => ipc("state listener")(other).into(),
        })?;
        let state_svc = node
            .service_builder(&name(gripper, Service::State)?)
            .publish_subscribe::<State>()
            .open()
            .map_err(|e| match e {
                PublishSubscribeOpenError::DoesNotExist => not_running(),
                PublishSubscribeOpenError::ExceedsMaxNumberOfNodes => full(NODES),
                other => ipc("open state")(other).into(),
            })?;
        let state = state_svc
            .subscriber_builder()
            .create()
            .map_err(|e| match e {
                SubscriberCreateError::ExceedsMaxSupportedSubscribers => {
                    full("no more state subscribers (ipc.max_clients)")
                }
                other => ipc("state subscriber")(other).into(),
            })?;
        let cmd_svc = node
            .service_builder(&name(gripper, Service::Command)?)
            .request_response::<Command, Reply>()
            .open()
            .map_err(|e| match e {
                RequestResponseOpenError::DoesNotExist => not_running(),
                RequestResponseOpenError::ExceedsMaxNumberOfNodes => full(NODES),
                other => ipc("open command")(other).into(),
            })?;
        let command = cmd_svc.client_builder().create().map_err(|e| match e {
            ClientCreateError::ExceedsMaxSupportedClients => {
                full("no more command clients (ipc.max_clients)")
            }
            other => ipc("command client")(other).into(),
        })?;
        let cmd_event = node
            .service_builder(&name(gripper, Service::Command)?)
            .event()
            .open()
            .map_err(|e| match e {
                EventOpenError::DoesNotExist => not_running(),
                EventOpenError::ExceedsMaxNumberOfNodes => full(NODES),
                other => ipc("open command event")(other).into(),
            })?;
        let command_notifier = cmd_event.notifier_builder().create().map_err(|e| match e {
            NotifierCreateError::ExceedsMaxSupportedNotifiers => {
                full("no more command notifiers (ipc.max_clients)")
            }
            other => ipc("command notifier")(other).into(),
        })?;
        Ok(Ports {
            node,
            gripper: gripper.to_string(),
            state,
            listener,
            command,
            command_notifier,
        })
    }

    fn latest_state(&self) -> Result<Option<State>, IpcError> {
        let mut last = None;
        while let Some(s) = self.state.receive().map_err(ipc("receive state"))? {
            last = Some(*s);
        }
        Ok(last)
    }

    fn wait_for_state_event(&self, timeout: Duration) -> Result<(), IpcError> {
        self.listener
            .timed_wait(|_| {}, timeout)
            .map_err(ipc("wait for state"))?;
        Ok(())
    }

    fn send(&self, c: Command) -> Result<PendingResponse<S, Command, (), Reply, ()>, IpcError> {
        let pending = self.command.send_copy(c).map_err(ipc("send command"))?;
        self.command_notifier
            .notify()
            .map_err(ipc("notify the command"))?;
        Ok(pending)
    }

    fn telemetry(&self) -> Result<Subscriber<S, TelemetryBatch, ()>, ConnectError> {
        let full = |what| ConnectError::Full {
            gripper: self.gripper.clone(),
            what,
        };
        let svc = self
            .node
            .service_builder(&name(&self.gripper, Service::Telemetry)?)
            .publish_subscribe::<TelemetryBatch>()
            .open()
            .map_err(|e| match e {
                PublishSubscribeOpenError::ExceedsMaxNumberOfNodes => {
                    full("no more nodes may open its telemetry (ipc.max_recorders)")
                }
                other => ipc("open telemetry")(other).into(),
            })?;
        let sub = svc
            .subscriber_builder()
            .buffer_size(TELEMETRY_BUFFER)
            .create()
            .map_err(|e| match e {
                SubscriberCreateError::ExceedsMaxSupportedSubscribers => {
                    full("no more telemetry subscribers (ipc.max_recorders)")
                }
                other => ipc("telemetry subscriber")(other).into(),
            })?;
        Ok(sub)
    }
}

/// Full-rate telemetry, in batches, with the count of batches lost.
///
/// Each subscriber's buffer holds [`TELEMETRY_BUFFER`] batches (of 64 ticks: 0.82 s at 20 kHz);
/// a consumer that stalls longer loses the oldest. Nothing is lost silently:
/// every batch is numbered, and [`TelemetrySubscriber::lost_batches`] counts the numbers that
/// never arrived.
pub struct TelemetrySubscriber {
    sub: AnySubscriber,
    last_seq: Cell<Option<u64>>,
    lost: Cell<u64>,
    /// The batch that showed the subscription connected ([`TelemetrySubscriber::wait_connected`]),
    /// handed out first.
    first: Cell<Option<Box<TelemetryBatch>>>,
}

enum AnySubscriber {
    Posix(Subscriber<ipc::Service, TelemetryBatch, ()>),
    Domain(Subscriber<DomainService, TelemetryBatch, ()>),
}

impl TelemetrySubscriber {
    /// Waits (napping 1 ms) until the first batch arrives, at most `bound`; true if it did.
    /// A new subscriber is connected by the daemon's IPC thread at its next cycle: until then
    /// ticks go by unseen, so a command sent right after subscribing could take effect in a
    /// tick this subscriber never gets (seen under load). The batch is kept and handed out
    /// first by [`TelemetrySubscriber::receive`].
    pub fn wait_connected(&self, bound: Duration) -> Result<bool, IpcError> {
        let start = std::time::Instant::now();
        loop {
            if let Some(b) = self.receive()? {
                self.first.set(Some(Box::new(b)));
                return Ok(true);
            }
            if start.elapsed() >= bound {
                return Ok(false);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// The next batch, if one is there.
    pub fn receive(&self) -> Result<Option<TelemetryBatch>, IpcError> {
        if let Some(b) = self.first.take() {
            return Ok(Some(*b));
        }
        let r = ipc("receive telemetry");
        let b = match &self.sub {
            AnySubscriber::Posix(s) => s.receive().map_err(r)?.map(|s| *s),
            AnySubscriber::Domain(s) => s.receive().map_err(r)?.map(|s| *s),
        };
        if let Some(b) = &b {
            if let Some(prev) = self.last_seq.get() {
                self.lost
                    .set(self.lost.get() + b.seq.saturating_sub(prev.saturating_add(1)));
            }
            self.last_seq.set(Some(b.seq));
        }
        Ok(b)
    }

    /// Batches that never reached this subscriber since it was made (the gaps in `seq`
    /// between the batches it received).
    pub fn lost_batches(&self) -> u64 {
        self.lost.get()
    }
}

/// Stops `gripper` (ramp to 0 V, then off) through its `stop` event service, without a
/// connection: a stopper holds a notifier only for this call, so it gets through when the
/// daemon is at its client capacity. Returns once the daemon's listener was notified; the
/// ramp then runs as for a `Stop` command (a stop while stopping keeps the running ramp).
pub fn notify_stop(gripper: &str) -> Result<(), ConnectError> {
    microgrip_wire::services::check_gripper_name(gripper).map_err(ConnectError::BadName)?;
    let (domain, config) = domain_config(gripper)?;
    match domain {
        microgrip_wire::domain::Domain::Default => notify_stop_on::<ipc::Service>(gripper, &config),
        microgrip_wire::domain::Domain::Dir(_) => notify_stop_on::<DomainService>(gripper, &config),
    }
}

fn notify_stop_on<S: IoxService>(
    gripper: &str,
    config: &iceoryx2::config::Config,
) -> Result<(), ConnectError> {
    let node = node_for_client::<S>(config)?;
    let full = |what| ConnectError::Full {
        gripper: gripper.to_string(),
        what,
    };
    let svc = node
        .service_builder(&name(gripper, Service::Stop)?)
        .event()
        .open()
        .map_err(|e| match e {
            EventOpenError::DoesNotExist => ConnectError::DaemonNotRunning(gripper.to_string()),
            EventOpenError::ExceedsMaxNumberOfNodes => {
                full("no more nodes may open its stop service (stoppers at once)")
            }
            other => ipc("open stop")(other).into(),
        })?;
    let daemon = advertised_version(svc.attributes());
    if daemon != Some(WIRE_VERSION) {
        return Err(ConnectError::VersionMismatch {
            daemon,
            client: WIRE_VERSION,
        });
    }
    let notifier = svc
        .notifier_builder()
        .default_event_id(EventId::new(STOP_EVENT_ID))
        .create()
        .map_err(|e| match e {
            NotifierCreateError::ExceedsMaxSupportedNotifiers => {
                full("no more stop notifiers (stoppers at once)")
            }
            other => ipc("stop notifier")(other).into(),
        })?;
    let reached = notifier.notify().map_err(ipc("notify stop"))?;
    if reached == 0 {
        // The service exists but no daemon listens: it is gone.
        return Err(ConnectError::DaemonNotRunning(gripper.to_string()));
    }
    Ok(())
}

/// The gripper names published in this client's domain ([`microgrip_wire::domain::Domain::for_client`]):
/// in the default domain, every `microgrip/<name>/state` service iceoryx2 lists (a daemon
/// killed a moment ago may still be listed: connect to tell); in a deployed one, every
/// `<name>.domain` file. Sorted, without duplicates.
pub fn gripper_names() -> Result<Vec<String>, ConnectError> {
    use microgrip_wire::domain::Domain;
    let mut names = Vec::new();
    match Domain::for_client() {
        Domain::Default => {
            let config = Domain::Default
                .client_config("default")
                .map_err(|e| ConnectError::Domain(e.to_string()))?;
            ipc::Service::list(&config, |s| {
                let name = s.static_details.name().to_string();
                if let Some(g) = microgrip_wire::services::gripper_of_service(&name, Service::State)
                {
                    names.push(g.to_string());
                }
                CallbackProgression::Continue
            })
            .map_err(|e| {
                microgrip_wire::domain::unwritable_iceoryx2_dir(&config).map_or_else(
                    || ConnectError::Ipc(ipc("list the iceoryx2 services")(e)),
                    ConnectError::NotPermitted,
                )
            })?;
        }
        Domain::Dir(dir) => {
            let entries = std::fs::read_dir(&dir).map_err(|e| {
                ConnectError::NotPermitted(format!(
                    "the gripper domain {} cannot be listed: {e}",
                    dir.display()
                ))
            })?;
            for e in entries.flatten() {
                let f = e.file_name().to_string_lossy().into_owned();
                if let Some(g) = f.strip_suffix(".domain")
                    && microgrip_wire::services::check_gripper_name(g).is_ok()
                {
                    names.push(g.to_string());
                }
            }
        }
    }
    names.sort();
    names.dedup();
    Ok(names)
}
