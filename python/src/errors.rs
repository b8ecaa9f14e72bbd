//! The client's errors as Python exceptions: one class per `ClientError` variant, all under
//! `microgrip.ClientError`, with the Rust error's message and its data as attributes
//! (`Rejected.reason`, `.limit`, `.arm`, `.fault`; `VersionMismatch.daemon`, `.client`).

use microgrip_client::ClientError as Rust;
use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;

create_exception!(
    microgrip,
    ClientError,
    PyException,
    "Any failure of the client."
);
create_exception!(
    microgrip,
    DaemonNotRunning,
    ClientError,
    "No microgripd serves this gripper name."
);
create_exception!(
    microgrip,
    DaemonGone,
    ClientError,
    "No new state within the liveness bound: the daemon was killed, exited, hung or stopped."
);
create_exception!(
    microgrip,
    VersionMismatch,
    ClientError,
    "The daemon speaks another version of the wire contract (`daemon`, `client`)."
);
create_exception!(
    microgrip,
    Rejected,
    ClientError,
    "The daemon refused the command; the loop keeps controlling as before. `reason` is its name \
     (`out-of-range`), `reason_code` its code, `limit` (value, low, high) for out-of-range and \
     bad-speed, `arm` the arm concerned, `fault` the latched fault of faulted."
);
create_exception!(
    microgrip,
    Timeout,
    ClientError,
    "Nothing happened in time (the daemon is alive)."
);
create_exception!(
    microgrip,
    BadName,
    ClientError,
    "The gripper's name is not a valid service name."
);
create_exception!(
    microgrip,
    GripperFull,
    ClientError,
    "The daemon admits no more peers of this kind (`ipc.max_clients`, `ipc.max_recorders`); \
     `notify_stop` still gets through."
);
create_exception!(
    microgrip,
    NotPermitted,
    ClientError,
    "This user may not use the gripper (not in the group of its domain)."
);
create_exception!(
    microgrip,
    DomainError,
    ClientError,
    "The gripper's domain cannot be trusted or used."
);
create_exception!(
    microgrip,
    DomainFull,
    ClientError,
    "The domain's file system has no room for this client's shared memory."
);
create_exception!(
    microgrip,
    IpcError,
    ClientError,
    "An iceoryx2 failure, with what was being done."
);

/// The exception for `e`, its message the Rust error's.
pub fn to_py(e: Rust) -> PyErr {
    let msg = e.to_string();
    match e {
        Rust::DaemonNotRunning(_) => DaemonNotRunning::new_err(msg),
        Rust::DaemonGone(_) => DaemonGone::new_err(msg),
        Rust::VersionMismatch { daemon, client } => Python::attach(|py| {
            let err = VersionMismatch::new_err(msg);
            let v = err.value(py);
            let _ = v.setattr("daemon", daemon);
            let _ = v.setattr("client", client);
            err
        }),
        Rust::Rejected { reason, detail } => Python::attach(|py| {
            let err = Rejected::new_err(msg);
            let v = err.value(py);
            let _ = v.setattr("reason", reason.name());
            let _ = v.setattr("reason_code", reason.code());
            let _ = v.setattr("limit", detail.limit.map(|l| (l.value, l.low, l.high)));
            let _ = v.setattr("arm", detail.arm.map(|a| a.name()));
            let _ = v.setattr("fault", detail.fault.map(|f| f.to_string()));
            err
        }),
        Rust::Timeout => Timeout::new_err(msg),
        Rust::BadName(_) => BadName::new_err(msg),
        Rust::Full { .. } => GripperFull::new_err(msg),
        Rust::NotPermitted(_) => NotPermitted::new_err(msg),
        Rust::Domain(_) => DomainError::new_err(msg),
        Rust::DomainFull(_) => DomainFull::new_err(msg),
        Rust::Ipc(_) => IpcError::new_err(msg),
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("ClientError", py.get_type::<ClientError>())?;
    m.add("DaemonNotRunning", py.get_type::<DaemonNotRunning>())?;
    m.add("DaemonGone", py.get_type::<DaemonGone>())?;
    m.add("VersionMismatch", py.get_type::<VersionMismatch>())?;
    m.add("Rejected", py.get_type::<Rejected>())?;
    m.add("Timeout", py.get_type::<Timeout>())?;
    m.add("BadName", py.get_type::<BadName>())?;
    m.add("GripperFull", py.get_type::<GripperFull>())?;
    m.add("NotPermitted", py.get_type::<NotPermitted>())?;
    m.add("DomainError", py.get_type::<DomainError>())?;
    m.add("DomainFull", py.get_type::<DomainFull>())?;
    m.add("IpcError", py.get_type::<IpcError>())?;
    Ok(())
}
