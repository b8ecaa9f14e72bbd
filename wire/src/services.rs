//! Service names and the wire version.

/// Version of the records and codes in this crate. Bump it on any change of a layout or of the
/// meaning of a code; the daemon publishes it as the attribute [`WIRE_VERSION_KEY`] of every
/// service, and clients refuse a daemon of another version.
pub const WIRE_VERSION: u32 = 6;

/// The service attribute key that carries [`WIRE_VERSION`].
pub const WIRE_VERSION_KEY: &str = "microgrip.wire-version";

/// The services of one gripper, under `microgrip/<gripper>/`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Service {
    /// Pub/sub, latest value ([`crate::State`]); also an event service of the same name that
    /// wakes blocked readers when a new state is published.
    State,
    /// Pub/sub, every tick in batches ([`crate::TelemetryBatch`]).
    Telemetry,
    /// Request/response ([`crate::Command`] -> [`crate::Reply`]); also an event service of the
    /// same name on which clients notify the daemon after sending.
    Command,
    /// Event service: a notification stops the gripper (ramp to 0 V, then off) like a `Stop`
    /// command. It is the way in when the command service is at its client capacity: a stopper
    /// holds its notifier only for the call, so connected clients never use its slots up.
    Stop,
}

/// The event id a stop notification carries on [`Service::Stop`].
pub const STOP_EVENT_ID: usize = 1;
/// Notifiers the stop service admits at once (each is held only while stopping).
pub const MAX_STOPPERS: usize = 16;

impl Service {
    pub fn leaf(self) -> &'static str {
        match self {
            Service::State => "state",
            Service::Telemetry => "telemetry",
            Service::Command => "command",
            Service::Stop => "stop",
        }
    }
}

/// The longest gripper name (the service names must fit iceoryx2's 255 bytes with room to spare).
pub const MAX_GRIPPER_NAME: usize = 64;

/// Checks a gripper name: 1 to 64 characters of `[A-Za-z0-9_-]`.
pub fn check_gripper_name(name: &str) -> Result<(), String> {
    let ok = !name.is_empty()
        && name.len() <= MAX_GRIPPER_NAME
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(())
    } else {
        Err(format!(
            "{} must be 1-{MAX_GRIPPER_NAME} characters of [A-Za-z0-9_-]",
            quote_prefix(name, 40)
        ))
    }
}

/// `microgrip/<gripper>/<leaf>`.
pub fn service_path(gripper: &str, s: Service) -> String {
    format!("microgrip/{gripper}/{}", s.leaf())
}

/// The gripper of a service path made by [`service_path`] for `s`, if it is one (a valid
/// gripper name between the prefix and `s`'s leaf).
pub fn gripper_of_service(path: &str, s: Service) -> Option<&str> {
    let g = path
        .strip_prefix("microgrip/")?
        .strip_suffix(s.leaf())?
        .strip_suffix('/')?;
    check_gripper_name(g).is_ok().then_some(g)
}

/// A value quoted for an error message, cut to at most `max` characters (a 40 MB value must not
/// come back whole in a message).
pub fn quote_prefix(v: &str, max: usize) -> String {
    let n = v.chars().count();
    if n <= max {
        format!("{v:?}")
    } else {
        let head: String = v.chars().take(max).collect();
        format!("{head:?}... ({n} characters)")
    }
}
