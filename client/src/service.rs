//! The iceoryx2 services under `microgrip/<name>/`, and non-generic wrappers for both sides
//! (all iceoryx2 generics live in this crate: one place to compile them).

use crate::wire::{Command, Reply, State, TelemetryBatch};
use core::fmt;
use core::time::Duration;
use iceoryx2::active_request::ActiveRequest;
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::server::Server;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

/// Telemetry messages a subscriber may hold (256 x 3.2 ms = 0.8 s of slack).
pub const TELEMETRY_BUFFER: usize = 256;
pub const MAX_CLIENTS: usize = 32;
pub const MAX_SUBSCRIBERS: usize = 32;
pub const MAX_NODES: usize = 64;

/// An IPC failure, with what was being done.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IpcError {
    pub what: &'static str,
    pub detail: String,
}

impl fmt::Display for IpcError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.what, self.detail)
    }
}

impl std::error::Error for IpcError {}

fn err<E: fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> IpcError {
    move |e| IpcError {
        what,
        detail: format!("{e:?}"),
    }
}

/// Service name `microgrip/<gripper>/<leaf>`.
pub fn service_name(gripper: &str, leaf: &str) -> Result<ServiceName, IpcError> {
    let s = format!("microgrip/{gripper}/{leaf}");
    ServiceName::new(&s).map_err(err("service name"))
}

fn node(name: &str) -> Result<Node<ipc::Service>, IpcError> {
    // Quiet by default (the "no config file" warning); IOX2_LOG_LEVEL overrides.
    set_log_level_from_env_or(LogLevel::Error);
    let n: NodeName = name.try_into().map_err(err("node name"))?;
    NodeBuilder::new()
        .name(&n)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(err("create node"))
}

type CommandServer = Server<ipc::Service, Command, (), Reply, ()>;
type HeldRequest = ActiveRequest<ipc::Service, Command, (), Reply, ()>;

/// The daemon's side: publishes state and telemetry, serves commands. Exactly one per gripper
/// name (max one publisher and one server): a second daemon fails with `AlreadyRunning`.
pub struct DaemonPorts {
    _node: Node<ipc::Service>,
    state: Publisher<ipc::Service, State, ()>,
    state_notifier: Notifier<ipc::Service>,
    telemetry: Publisher<ipc::Service, TelemetryBatch, ()>,
    server: CommandServer,
    held: Vec<(u64, HeldRequest)>,
    next_token: u64,
}

/// Why the daemon's ports could not be created.
#[derive(Debug)]
pub enum DaemonPortsError {
    /// Another live daemon serves this gripper name.
    AlreadyRunning(String),
    Ipc(IpcError),
}

impl fmt::Display for DaemonPortsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DaemonPortsError::AlreadyRunning(n) => {
                write!(f, "another microgripd already serves gripper {n:?}")
            }
            DaemonPortsError::Ipc(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for DaemonPortsError {}

impl DaemonPorts {
    pub fn create(gripper: &str) -> Result<Self, DaemonPortsError> {
        let ipc_err = DaemonPortsError::Ipc;
        let node = node(&format!("microgripd-{gripper}")).map_err(ipc_err)?;
        // Node creation already removed the resources of dead nodes (e.g. a SIGKILLed daemon).
        let _ = node.try_cleanup_dead_nodes();
        let state_svc = node
            .service_builder(&service_name(gripper, "state").map_err(ipc_err)?)
            .publish_subscribe::<State>()
            .history_size(1)
            .subscriber_max_buffer_size(1)
            .enable_safe_overflow(true)
            .max_publishers(1)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| ipc_err(err("state service")(e)))?;
        let state = state_svc
            .publisher_builder()
            .create()
            .map_err(|e| match e {
                iceoryx2::port::publisher::PublisherCreateError::ExceedsMaxSupportedPublishers => {
                    DaemonPortsError::AlreadyRunning(gripper.to_string())
                }
                other => ipc_err(err("state publisher")(other)),
            })?;
        let event = node
            .service_builder(&service_name(gripper, "state").map_err(ipc_err)?)
            .event()
            .max_listeners(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| ipc_err(err("state event service")(e)))?;
        let state_notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| ipc_err(err("state notifier")(e)))?;
        let tel_svc = node
            .service_builder(&service_name(gripper, "telemetry").map_err(ipc_err)?)
            .publish_subscribe::<TelemetryBatch>()
            .history_size(0)
            .subscriber_max_buffer_size(TELEMETRY_BUFFER)
            .enable_safe_overflow(true)
            .max_publishers(1)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| ipc_err(err("telemetry service")(e)))?;
        let telemetry = tel_svc
            .publisher_builder()
            .create()
            .map_err(|e| ipc_err(err("telemetry publisher")(e)))?;
        let cmd_svc = node
            .service_builder(&service_name(gripper, "command").map_err(ipc_err)?)
            .request_response::<Command, Reply>()
            .max_servers(1)
            .max_clients(MAX_CLIENTS)
            .max_active_requests_per_client(4)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| ipc_err(err("command service")(e)))?;
        let server = cmd_svc.server_builder().create().map_err(|e| match e {
            iceoryx2::service::port_factory::server::ServerCreateError::ExceedsMaxSupportedServers => {
                DaemonPortsError::AlreadyRunning(gripper.to_string())
            }
            other => ipc_err(err("command server")(other)),
        })?;
        Ok(DaemonPorts {
            _node: node,
            state,
            state_notifier,
            telemetry,
            server,
            held: Vec::with_capacity(64),
            next_token: 1,
        })
    }

    pub fn publish_state(&self, s: &State) -> Result<(), IpcError> {
        self.state.send_copy(*s).map_err(err("publish state"))?;
        // Wakes blocked clients; coalesces when nobody drained the previous notification.
        self.state_notifier.notify().map_err(err("notify state"))?;
        Ok(())
    }

    pub fn publish_telemetry(&self, b: &TelemetryBatch) -> Result<(), IpcError> {
        let sample = self
            .telemetry
            .loan_uninit()
            .map_err(err("loan telemetry"))?;
        sample
            .write_payload(*b)
            .send()
            .map_err(err("send telemetry"))?;
        Ok(())
    }

    /// Takes the next request, if any; answer it later with [`DaemonPorts::respond`] and the
    /// returned token.
    pub fn receive_command(&mut self) -> Result<Option<(u64, Command)>, IpcError> {
        match self.server.receive().map_err(err("receive command"))? {
            None => Ok(None),
            Some(req) => {
                let cmd = *req;
                let token = self.next_token;
                self.next_token += 1;
                self.held.push((token, req));
                Ok(Some((token, cmd)))
            }
        }
    }

    pub fn respond(&mut self, token: u64, reply: Reply) -> Result<(), IpcError> {
        if let Some(i) = self.held.iter().position(|(t, _)| *t == token) {
            let (_, req) = self.held.swap_remove(i);
            // A client that vanished mid-request is not an error of the daemon's.
            let _ = req.send_copy(reply);
        }
        Ok(())
    }

    /// Requests waiting for the control loop's acknowledgement.
    pub fn pending_replies(&self) -> usize {
        self.held.len()
    }
}

type CmdClient = Client<ipc::Service, Command, (), Reply, ()>;
pub type PendingReply = PendingResponse<ipc::Service, Command, (), Reply, ()>;

/// Why connecting failed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ConnectError {
    /// No daemon serves this gripper name.
    DaemonNotRunning(String),
    Ipc(IpcError),
}

impl fmt::Display for ConnectError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConnectError::DaemonNotRunning(n) => {
                write!(f, "no microgripd is running for gripper {n:?}")
            }
            ConnectError::Ipc(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for ConnectError {}

/// A service that does not exist means no daemon serves the name; any other open error
/// (incompatible types, corrupted service) is reported as it is.
fn open_error<E: fmt::Debug>(gripper: &str, what: &'static str) -> impl FnOnce(E) -> ConnectError {
    let g = gripper.to_string();
    move |e| {
        let detail = format!("{e:?}");
        if detail.contains("DoesNotExist") {
            ConnectError::DaemonNotRunning(g)
        } else {
            ConnectError::Ipc(IpcError { what, detail })
        }
    }
}

/// The client's side of the services.
pub struct ClientPorts {
    node: Node<ipc::Service>,
    gripper: String,
    state: Subscriber<ipc::Service, State, ()>,
    listener: Listener<ipc::Service>,
    command: CmdClient,
}

impl ClientPorts {
    pub fn connect(gripper: &str) -> Result<Self, ConnectError> {
        let node =
            node(&format!("microgrip-client-{}", std::process::id())).map_err(ConnectError::Ipc)?;
        let name = service_name(gripper, "state").map_err(ConnectError::Ipc)?;
        let state_svc = node
            .service_builder(&name)
            .publish_subscribe::<State>()
            .open()
            .map_err(open_error(gripper, "open state"))?;
        let state = state_svc
            .subscriber_builder()
            .create()
            .map_err(|e| ConnectError::Ipc(err("state subscriber")(e)))?;
        let event = node
            .service_builder(&name)
            .event()
            .open()
            .map_err(open_error(gripper, "open state event"))?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| ConnectError::Ipc(err("state listener")(e)))?;
        let cmd_svc = node
            .service_builder(&service_name(gripper, "command").map_err(ConnectError::Ipc)?)
            .request_response::<Command, Reply>()
            .open()
            .map_err(open_error(gripper, "open command"))?;
        let command = cmd_svc
            .client_builder()
            .create()
            .map_err(|e| ConnectError::Ipc(err("command client")(e)))?;
        Ok(ClientPorts {
            node,
            gripper: gripper.to_string(),
            state,
            listener,
            command,
        })
    }

    /// The newest state received so far, draining the buffer.
    pub fn latest_state(&self) -> Result<Option<State>, IpcError> {
        let mut last = None;
        while let Some(s) = self.state.receive().map_err(err("receive state"))? {
            last = Some(*s);
        }
        Ok(last)
    }

    /// Blocks (no spinning) until the daemon signals new state or `timeout` passes.
    pub fn wait_for_state_event(&self, timeout: Duration) -> Result<(), IpcError> {
        self.listener
            .timed_wait(|_| {}, timeout)
            .map_err(err("wait for state"))?;
        Ok(())
    }

    pub fn send(&self, c: Command) -> Result<PendingReply, IpcError> {
        self.command.send_copy(c).map_err(err("send command"))
    }

    pub fn receive_reply(pending: &PendingReply) -> Result<Option<Reply>, IpcError> {
        Ok(pending.receive().map_err(err("receive reply"))?.map(|r| *r))
    }

    pub fn telemetry(&self) -> Result<TelemetrySubscriber, IpcError> {
        let svc = self
            .node
            .service_builder(&service_name(&self.gripper, "telemetry")?)
            .publish_subscribe::<TelemetryBatch>()
            .open()
            .map_err(err("open telemetry"))?;
        let sub = svc
            .subscriber_builder()
            .buffer_size(TELEMETRY_BUFFER)
            .create()
            .map_err(err("telemetry subscriber"))?;
        Ok(TelemetrySubscriber { sub })
    }
}

/// Full-rate telemetry, in batches.
pub struct TelemetrySubscriber {
    sub: Subscriber<ipc::Service, TelemetryBatch, ()>,
}

impl TelemetrySubscriber {
    pub fn receive(&self) -> Result<Option<TelemetryBatch>, IpcError> {
        Ok(self
            .sub
            .receive()
            .map_err(err("receive telemetry"))?
            .map(|s| *s))
    }
}
