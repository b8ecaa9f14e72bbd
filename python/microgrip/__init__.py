"""microgrip: command and watch microgripd, the piezo microgripper's control daemon, from
Python. This is the Rust client (`microgrip-client`) itself, built into the extension module
`microgrip._native` by maturin: the same services, the same errors, the same limits, and in a
deployed domain the same group access as `gripctl` (README, "From Python").

    import microgrip
    g = microgrip.connect("default")
    g.set_mode(microgrip.Mode.HAC_LAC)
    ack = g.set_opening_um(95.0)
    s = g.wait_settled(0.05, timeout_s=1.0)
    print(s.sample.opening_um)
"""

import enum as _enum

from . import _native
from ._native import (
    CONNECT_TIMEOUT_S,
    LIVENESS_BOUND_S,
    REPLY_TIMEOUT_S,
    TELEMETRY_BATCH,
    WIRE_VERSION,
    Ack,
    ArmSample,
    BadName,
    ClientError,
    DaemonGone,
    DaemonNotRunning,
    DomainError,
    DomainFull,
    Gripper,
    GripperFull,
    IpcError,
    NotPermitted,
    Rejected,
    Settled,
    State,
    Telemetry,
    TelemetrySample,
    Timeout,
    VersionMismatch,
    connect,
    gripper_names,
    layout,
    notify_stop,
    telemetry_dtype,
    vocabulary,
)


class _Vocabulary(_enum.IntEnum):
    """A vocabulary of the wire contract: members named as in Python (`HAC_LAC`), each with its
    name as gripctl and the daemon say it (`wire_name`, `"hac-lac"`)."""

    @property
    def wire_name(self) -> str:
        return self._wire_names[self.value]


def _vocabulary(name, entries):
    members = {n.upper().replace("-", "_"): code for n, code in entries}
    cls = _Vocabulary(name, members, module=__name__)
    cls._wire_names = {code: n for n, code in entries}
    return cls


# Built from the Rust vocabularies at import (`_native.vocabulary()`), so a mode added in Rust
# is here with the next build.
_vocabs = dict(vocabulary())
Mode = _vocabulary("Mode", _vocabs["Mode"])
Shaping = _vocabulary("Shaping", _vocabs["Shaping"])
Reason = _vocabulary("Reason", _vocabs["Reason"])
Lifecycle = _vocabulary("Lifecycle", _vocabs["Lifecycle"])
Arm = _vocabulary("Arm", _vocabs["Arm"])
CommandKind = _vocabulary("CommandKind", _vocabs["CommandKind"])
FaultCode = _vocabulary("FaultCode", _vocabs["FaultCode"])
del _vocabs

__all__ = [
    "CONNECT_TIMEOUT_S",
    "LIVENESS_BOUND_S",
    "REPLY_TIMEOUT_S",
    "TELEMETRY_BATCH",
    "WIRE_VERSION",
    "Ack",
    "Arm",
    "ArmSample",
    "BadName",
    "ClientError",
    "CommandKind",
    "DaemonGone",
    "DaemonNotRunning",
    "DomainError",
    "DomainFull",
    "FaultCode",
    "Gripper",
    "GripperFull",
    "IpcError",
    "Lifecycle",
    "Mode",
    "NotPermitted",
    "Reason",
    "Rejected",
    "Settled",
    "Shaping",
    "State",
    "Telemetry",
    "TelemetrySample",
    "Timeout",
    "VersionMismatch",
    "connect",
    "gripper_names",
    "layout",
    "notify_stop",
    "telemetry_dtype",
    "vocabulary",
]
