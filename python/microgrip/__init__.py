"""microgrip: the Python client of microgripd (the piezo microgripper's control daemon).

    import microgrip
    g = microgrip.connect("default")
    g.set_mode(microgrip.Mode.HAC_LAC)
    ack = g.set_opening_um(95.0)
    s = g.wait_settled(0.05, timeout_s=1.0)
"""

from .client import (
    Ack,
    ClientError,
    DaemonGone,
    DaemonNotRunning,
    DomainUnsupported,
    Gripper,
    NotPermitted,
    Rejected,
    TelemetryReader,
    Timeout,
    VersionMismatch,
    connect,
)
from .wire import (
    WIRE_VERSION,
    Command,
    CommandKind,
    Fault,
    FaultCode,
    Lifecycle,
    Mode,
    Reason,
    Reply,
    Shaping,
    State,
    TelemetryBatch,
    TelemetrySample,
)
