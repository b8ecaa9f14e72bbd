//! The daemon's iceoryx2 ports: publishes state (latest value, plus an event that wakes blocked
//! readers) and telemetry, serves commands. Exactly one server per gripper name: a second
//! daemon fails with [`PortsError::AlreadyRunning`]. Every service carries the wire version as
//! an attribute. Requests waiting for the control thread are held in one table, by token.

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use iceoryx2::service::Service as IoxService;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
use microgrip_wire::services::{MAX_STOPPERS, STOP_EVENT_ID, Service, service_path};
use microgrip_wire::{Command, Reply, State, TelemetryBatch, WIRE_VERSION, WIRE_VERSION_KEY};
use std::collections::HashMap;

/// Telemetry messages a subscriber may hold (256 x 3.2 ms = 0.8 s of slack).
pub const TELEMETRY_BUFFER: usize = 256;
/// Requests one client may have in flight.
pub const MAX_REQUESTS_PER_CLIENT: usize = 4;

/// How many of each kind of peer the services admit (from `ipc.max_clients` and
/// `ipc.max_recorders`).
#[derive(Clone, Copy, Debug)]
pub struct Capacity {
    /// Connections: state subscribers and listeners, command clients.
    pub clients: usize,
    /// Telemetry subscribers.
    pub recorders: usize,
}

impl Capacity {
    /// Nodes a service admits: every connection's node, the daemon's two (the IPC thread's
    /// and the stop thread's), and the transient nodes of stoppers (so a full house of
    /// connections leaves room to stop).
    fn nodes(self) -> usize {
        self.clients + self.recorders + MAX_STOPPERS + 2
    }
}

/// An iceoryx2 failure, with what was being done and the library's own error.
#[derive(Debug, thiserror::Error)]
#[error("{what}: {source:?}")]
pub struct IpcError {
    pub what: &'static str,
    #[source]
    pub source: Box<dyn std::error::Error + Send + Sync>,
}

pub(crate) fn ipc<E: std::error::Error + Send + Sync + 'static>(
    what: &'static str,
) -> impl FnOnce(E) -> IpcError {
    move |e| IpcError {
        what,
        source: Box::new(e),
    }
}

/// Why the daemon's ports could not be created.
#[derive(Debug, thiserror::Error)]
pub enum PortsError {
    /// Another live daemon serves this gripper name.
    #[error("another microgripd already serves gripper {0:?}")]
    AlreadyRunning(String),
    /// The domain directory cannot be trusted or used.
    #[error("{0}")]
    Domain(#[from] microgrip_wire::domain::DomainError),
    /// The domain's file system has no room for the services' shared memory.
    #[error("{0}")]
    DomainFull(String),
    /// This user cannot create its files in iceoryx2's directories (whose, and what to do).
    #[error("{0}")]
    NotPermitted(String),
    /// A stop (SIGTERM) came during start-up.
    #[error("stopped during start-up")]
    Interrupted,
    /// iceoryx2 did not finish setting up in time: `cause` says which of the two causes
    /// seen is the likely one (the IPC thread starved by another process's real-time thread
    /// on its CPUs, named; else a damaged or foreign shared resource).
    #[error("the iceoryx2 set-up did not finish within {bound:?}: {cause}")]
    SetUpTimeout {
        bound: std::time::Duration,
        cause: String,
    },
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// The default domain's iceoryx2 service type (a deployed one uses
/// `microgrip_wire::domain_service::DomainService`).
pub type DefaultService = ipc::Service;

type CommandServer<S> = Server<S, Command, (), Reply, ()>;
type HeldRequest<S> = ActiveRequest<S, Command, (), Reply, ()>;

/// What wakes the IPC thread: clients notify `command` after sending a request. Kept apart
/// from [`DaemonPorts`] so that a WaitSet can borrow it while the ports are used mutably.
pub struct Wakeups<S: IoxService> {
    pub command: Listener<S>,
}

impl<S: IoxService> Wakeups<S> {
    /// Drains the command listener's notifications (the requests themselves are read from the
    /// server).
    pub fn drain_command(&self) -> Result<(), IpcError> {
        self.command
            .try_wait(|_| {})
            .map(|_| ())
            .map_err(ipc("drain command events"))
    }
}

/// The `stop` event's listener, on a node of its own (the stop thread's, `ipc::stop_thread`):
/// stoppers notify it without a connection, and nothing else runs on its thread.
pub struct StopListener<S: IoxService> {
    _node: Node<S>,
    listener: Listener<S>,
}

impl<S: IoxService> StopListener<S> {
    /// Opens the daemon's `stop` service (created by [`DaemonPorts::create`]) in `config`'s
    /// domain and becomes its listener.
    pub fn create(config: &iceoryx2::config::Config, gripper: &str) -> Result<Self, PortsError> {
        let node_name: NodeName = format!("microgripd-{gripper}-stop")
            .as_str()
            .try_into()
            .map_err(ipc("node name"))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<S>()
            .map_err(ipc("create the stop node"))?;
        let svc = node
            .service_builder(&name(gripper, Service::Stop)?)
            .event()
            .open_with_attributes(&version()?)
            .map_err(ipc("open the stop service"))?;
        let listener = svc
            .listener_builder()
            .create()
            .map_err(ipc("stop listener"))?;
        Ok(StopListener {
            _node: node,
            listener,
        })
    }

    /// Waits up to `timeout` for notifications; true when a stop came (drains them all).
    pub fn wait(&self, timeout: std::time::Duration) -> Result<bool, IpcError> {
        let mut stop = false;
        self.listener
            .timed_wait(|e| stop |= e.id.as_value() == STOP_EVENT_ID, timeout)
            .map_err(ipc("receive stop"))?;
        Ok(stop)
    }
}

pub struct DaemonPorts<S: IoxService> {
    _node: Node<S>,
    _stop: iceoryx2::service::port_factory::event::PortFactory<S>,
    state: Publisher<S, State, ()>,
    state_notifier: Notifier<S>,
    telemetry: Publisher<S, TelemetryBatch, ()>,
    server: CommandServer<S>,
    /// The one table of requests handed to the control thread, by token, with when the
    /// request was taken and when it was handed over (`Reply::received_ns`, `handed_ns`).
    held: HashMap<u64, (HeldRequest<S>, u64, u64)>,
    next_token: u64,
}

fn name(gripper: &str, s: Service) -> Result<ServiceName, IpcError> {
    ServiceName::new(&service_path(gripper, s)).map_err(ipc("service name"))
}

fn version() -> Result<AttributeVerifier, IpcError> {
    let key: AttributeKey = WIRE_VERSION_KEY.try_into().map_err(ipc("attribute key"))?;
    let value: AttributeValue = WIRE_VERSION
        .to_string()
        .as_str()
        .try_into()
        .map_err(ipc("attribute value"))?;
    AttributeVerifier::new()
        .require(&key, &value)
        .map_err(ipc("attribute"))
}

impl<S: IoxService> DaemonPorts<S> {
    pub fn create(
        gripper: &str,
        cap: Capacity,
        domain: &microgrip_wire::domain::Domain,
        fixed_prefix: Option<&str>,
        shared: std::sync::Arc<crate::stats::SharedStats>,
    ) -> Result<(Self, Wakeups<S>, iceoryx2::config::Config), PortsError> {
        // A connection to a client that cannot be made at once (its resource unreadable,
        // damaged, or not finished) is dropped and counted, never waited for or logged at
        // every attempt: the client's next change of its ports retries it.
        let dropped = |shared: &std::sync::Arc<crate::stats::SharedStats>| {
            let shared = std::sync::Arc::clone(shared);
            move |_: iceoryx2::port::DegradationCause, _: &iceoryx2::port::DegradationInfo| {
                shared
                    .connections_dropped
                    .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                iceoryx2::port::DegradationAction::Ignore
            }
        };
        // Quiet by default (the "no config file" warning); IOX2_LOG_LEVEL overrides.
        set_log_level_from_env_or(LogLevel::Error);
        let node_name: NodeName = format!("microgripd-{gripper}")
            .as_str()
            .try_into()
            .map_err(ipc("node name"))?;
        let microgrip_wire::domain::DaemonDomain { config, notes } =
            domain.daemon_config(gripper, fixed_prefix)?;
        for n in notes {
            eprintln!("microgripd: note: {n}");
        }
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<S>()
            .map_err(|e| {
                // iceoryx2 says `UnableToGenerateUniqueNodeId`: say whose directory is in the way.
                microgrip_wire::domain::unwritable_iceoryx2_dir(&config)
                    .map_or_else(|| ipc("create node")(e).into(), PortsError::NotPermitted)
            })?;
        // Node creation already removed the resources of dead nodes (e.g. a SIGKILLed daemon).
        let _ = node.try_cleanup_dead_nodes();
        let v = version()?;
        let state_svc = node
            .service_builder(&name(gripper, Service::State)?)
            .publish_subscribe::<State>()
            .history_size(1)
            .subscriber_max_buffer_size(1)
            .enable_safe_overflow(true)
            .max_publishers(1)
            .max_subscribers(cap.clients)
            .max_nodes(cap.nodes())
            .open_or_create_with_attributes(&v)
            .map_err(ipc("state service"))?;
        let state = state_svc
            .publisher_builder()
            .set_degradation_handler(dropped(&shared))
            .create()
            .map_err(|e| match e {
                iceoryx2::port::publisher::PublisherCreateError::ExceedsMaxSupportedPublishers => {
                    PortsError::AlreadyRunning(gripper.to_string())
                }
                other => ipc("state publisher")(other).into(),
            })?;
        let event = node
            .service_builder(&name(gripper, Service::State)?)
            .event()
            .max_listeners(cap.clients)
            .max_notifiers(1)
            .max_nodes(cap.nodes())
            .open_or_create_with_attributes(&v)
            .map_err(ipc("state event service"))?;
        let state_notifier = event
            .notifier_builder()
            .create()
            .map_err(ipc("state notifier"))?;
        let tel_svc = node
            .service_builder(&name(gripper, Service::Telemetry)?)
            .publish_subscribe::<TelemetryBatch>()
            .history_size(0)
            .subscriber_max_buffer_size(TELEMETRY_BUFFER)
            .enable_safe_overflow(true)
            .max_publishers(1)
            .max_subscribers(cap.recorders)
            .max_nodes(cap.nodes())
            .open_or_create_with_attributes(&v)
            .map_err(ipc("telemetry service"))?;
        let telemetry = tel_svc
            .publisher_builder()
            .set_degradation_handler(dropped(&shared))
            .create()
            .map_err(ipc("telemetry publisher"))?;
        let cmd_svc = node
            .service_builder(&name(gripper, Service::Command)?)
            .request_response::<Command, Reply>()
            .max_servers(1)
            .max_clients(cap.clients)
            .max_active_requests_per_client(MAX_REQUESTS_PER_CLIENT)
            .max_nodes(cap.nodes())
            .open_or_create_with_attributes(&v)
            .map_err(ipc("command service"))?;
        let server = cmd_svc
            .server_builder()
            .set_request_degradation_handler(dropped(&shared))
            .set_response_degradation_handler(dropped(&shared))
            .create()
            .map_err(|e| match e {
            iceoryx2::service::port_factory::server::ServerCreateError::ExceedsMaxSupportedServers => {
                PortsError::AlreadyRunning(gripper.to_string())
            }
            other => ipc("command server")(other).into(),
        })?;
        let stop_svc = node
            .service_builder(&name(gripper, Service::Stop)?)
            .event()
            .max_listeners(1)
            .max_notifiers(MAX_STOPPERS)
            .max_nodes(cap.nodes())
            .open_or_create_with_attributes(&v)
            .map_err(ipc("stop service"))?;
        // Its listener is the stop thread's (`StopListener`); the service lives as long as
        // this factory does.
        // Clients notify after each request: the IPC thread sleeps until then (or its interval).
        let cmd_event = node
            .service_builder(&name(gripper, Service::Command)?)
            .event()
            .max_listeners(1)
            .max_notifiers(cap.clients)
            .max_nodes(cap.nodes())
            .open_or_create_with_attributes(&v)
            .map_err(ipc("command event service"))?;
        let command_listener = cmd_event
            .listener_builder()
            .create()
            .map_err(ipc("command listener"))?;
        Ok((
            DaemonPorts {
                _node: node,
                _stop: stop_svc,
                state,
                state_notifier,
                telemetry,
                server,
                held: HashMap::with_capacity(64),
                next_token: 1,
            },
            Wakeups {
                command: command_listener,
            },
            config,
        ))
    }

    pub fn publish_state(&self, s: &State) -> Result<(), IpcError> {
        self.state.send_copy(*s).map_err(ipc("publish state"))?;
        // Wakes blocked clients; coalesces when nobody drained the previous notification.
        self.state_notifier.notify().map_err(ipc("notify state"))?;
        Ok(())
    }

    pub fn publish_telemetry(&self, b: &TelemetryBatch) -> Result<(), IpcError> {
        let sample = self
            .telemetry
            .loan_uninit()
            .map_err(ipc("loan telemetry"))?;
        sample
            .write_payload(*b)
            .send()
            .map_err(ipc("send telemetry"))?;
        Ok(())
    }

    /// Takes the next request, if any, and holds it: answer it with [`DaemonPorts::respond`]
    /// and the returned token.
    pub fn receive_command(&mut self) -> Result<Option<(u64, Command)>, IpcError> {
        match self.server.receive().map_err(ipc("receive command"))? {
            None => Ok(None),
            Some(req) => {
                let cmd = *req;
                let token = self.next_token;
                self.next_token += 1;
                self.held
                    .insert(token, (req, crate::clock::now_ns() as u64, 0));
                Ok(Some((token, cmd)))
            }
        }
    }

    /// Notes that the request `token` was handed to the control thread now.
    pub fn mark_handed(&mut self, token: u64) {
        if let Some(h) = self.held.get_mut(&token) {
            h.2 = crate::clock::now_ns() as u64;
        }
    }

    /// Answers a held request with `f(command)` and its times; an unknown token (already
    /// answered) is ignored.
    pub fn respond(&mut self, token: u64, f: impl FnOnce(&Command) -> Reply) {
        if let Some((req, received_ns, handed_ns)) = self.held.remove(&token) {
            let reply = Reply {
                received_ns,
                handed_ns,
                ..f(&req)
            };
            // A client that vanished mid-request is not an error of the daemon's.
            let _ = req.send_copy(reply);
        }
    }

    /// Answers every held request with `f` (the loop will never answer them now).
    pub fn respond_all(&mut self, f: impl Fn(&Command) -> Reply) {
        for (_, (req, received_ns, handed_ns)) in self.held.drain() {
            let reply = Reply {
                received_ns,
                handed_ns,
                ..f(&req)
            };
            let _ = req.send_copy(reply);
        }
    }

    /// Requests waiting for the control loop's acknowledgement.
    pub fn pending_replies(&self) -> usize {
        self.held.len()
    }

    /// Removes what dead clients left: their ports (so their connection slots count no more)
    /// and their files, whichever member's they were (the deployed domain's directory is not
    /// sticky: the daemon may unlink any member's file). A node is dead when its monitor's
    /// file lock is free: its process is gone, however it ended. Non-blocking file
    /// operations only. Returns (cleaned, failed).
    pub fn reclaim_dead_clients(&self) -> (u64, u64) {
        let c = self._node.try_cleanup_dead_nodes();
        (c.cleanups, c.failed_cleanups)
    }
}
