//! The client's errors, typed, with their causes kept.

use microgrip_wire::{Reason, Rejection};

/// An iceoryx2 failure, with what was being done and the library's own error.
#[derive(Debug, thiserror::Error)]
#[error("{what}: {source:?}")]
pub struct IpcError {
    pub what: &'static str,
    #[source]
    pub source: Box<dyn std::error::Error + Send + Sync>,
}

/// Why connecting failed.
#[derive(Debug, thiserror::Error)]
pub enum ConnectError {
    /// No daemon serves this gripper name.
    #[error("no microgripd is running for gripper {0:?}")]
    DaemonNotRunning(String),
    /// The daemon speaks another version of the wire contract.
    #[error("wire version mismatch: the daemon speaks version {}, this client version {client}", daemon.map_or("(none: older than 2)".to_string(), |v| v.to_string()))]
    VersionMismatch { daemon: Option<u32>, client: u32 },
    #[error("bad gripper name: {0}")]
    BadName(String),
    /// The daemon admits no more peers of this kind (`ipc.max_clients` or
    /// `ipc.max_recorders` in its config); [`crate::notify_stop`] still gets through.
    #[error("gripper {gripper:?} is at its capacity: {what}")]
    Full { gripper: String, what: &'static str },
    /// This user may not use the gripper (not in the group of its domain).
    #[error("{0}")]
    NotPermitted(String),
    /// The gripper's domain cannot be trusted or used.
    #[error("{0}")]
    Domain(String),
    /// The domain's file system has no room for this client's shared memory.
    #[error("{0}")]
    DomainFull(String),
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// Why an operation failed.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// No daemon serves this gripper name.
    #[error("no microgripd is running for gripper {0:?}")]
    DaemonNotRunning(String),
    /// The daemon stopped publishing its state (heartbeat) for longer than the liveness bound:
    /// killed, exited, hung or stopped.
    #[error("the daemon is gone: {0}")]
    DaemonGone(String),
    /// The daemon speaks another version of the wire contract.
    #[error("wire version mismatch: the daemon speaks version {}, this client version {client}", daemon.map_or("(none: older than 2)".to_string(), |v| v.to_string()))]
    VersionMismatch { daemon: Option<u32>, client: u32 },
    /// The daemon refused the command; the loop keeps controlling as before. `detail` says
    /// what it was measured against (the range and the value, the fault).
    #[error("rejected: {detail}")]
    Rejected { reason: Reason, detail: Rejection },
    /// Nothing happened in time (the daemon is alive).
    #[error("timed out")]
    Timeout,
    #[error("bad gripper name: {0}")]
    BadName(String),
    /// The daemon admits no more peers of this kind (`ipc.max_clients` or
    /// `ipc.max_recorders` in its config); [`crate::notify_stop`] still gets through.
    #[error("gripper {gripper:?} is at its capacity: {what}")]
    Full { gripper: String, what: &'static str },
    /// This user may not use the gripper (not in the group of its domain).
    #[error("{0}")]
    NotPermitted(String),
    /// The gripper's domain cannot be trusted or used.
    #[error("{0}")]
    Domain(String),
    /// The domain's file system has no room for this client's shared memory.
    #[error("{0}")]
    DomainFull(String),
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

impl From<ConnectError> for ClientError {
    fn from(e: ConnectError) -> Self {
        match e {
            ConnectError::DaemonNotRunning(n) => ClientError::DaemonNotRunning(n),
            ConnectError::VersionMismatch { daemon, client } => {
                ClientError::VersionMismatch { daemon, client }
            }
            ConnectError::BadName(n) => ClientError::BadName(n),
            ConnectError::Full { gripper, what } => ClientError::Full { gripper, what },
            ConnectError::NotPermitted(m) => ClientError::NotPermitted(m),
            ConnectError::Domain(m) => ClientError::Domain(m),
            ConnectError::DomainFull(m) => ClientError::DomainFull(m),
            ConnectError::Ipc(e) => ClientError::Ipc(e),
        }
    }
}
