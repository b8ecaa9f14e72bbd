# Types of the `microgrip` module for editors and type checkers. The module is the Rust client
# (python/src/lib.rs); python/tests/test_stubs.py checks that this file names every class,
# function, exception, vocabulary member and record field the built module has.
import enum
from typing import Any, Optional, Tuple, Union

import numpy

WIRE_VERSION: int
CONNECT_TIMEOUT_S: float
REPLY_TIMEOUT_S: float
LIVENESS_BOUND_S: float
TELEMETRY_BATCH: int

class _Vocabulary(enum.IntEnum):
    @property
    def wire_name(self) -> str: ...

class Mode(_Vocabulary):
    OFF = 0
    OPEN_LOOP = 1
    PPF = 2
    HAC_LAC = 3
    RST = 4

class Shaping(_Vocabulary):
    DEFAULT = 0
    OFF = 1
    ON = 2

class Reason(_Vocabulary):
    NOT_FINITE = 1
    OUT_OF_RANGE = 2
    UNKNOWN_MODE = 3
    UNKNOWN_COMMAND = 4
    FAULTED = 5
    BAD_SPEED = 6
    BUSY = 7
    SHUTTING_DOWN = 8
    BAD_SHAPING = 9
    MODE_OFF = 10

class Lifecycle(_Vocabulary):
    RUNNING = 1
    STOPPING = 2

class Arm(_Vocabulary):
    LEFT = 1
    RIGHT = 2

class CommandKind(_Vocabulary):
    SET_OPENING = 1
    SET_DEFLECTIONS = 2
    SET_MODE = 3
    STOP = 4
    CLEAR_FAULT = 5

class FaultCode(_Vocabulary):
    STALE_SAMPLE = 1
    IO_READ = 2
    IO_WRITE = 3
    OVERRUN = 4
    STROKE_EXCEEDED = 5
    SATURATED = 6

class ClientError(Exception):
    """Any failure of the client."""

class DaemonNotRunning(ClientError):
    """No microgripd serves this gripper name."""

class DaemonGone(ClientError):
    """No new state within the liveness bound: killed, exited, hung or stopped."""

class VersionMismatch(ClientError):
    """The daemon speaks another version of the wire contract."""
    daemon: Optional[int]
    client: int

class Rejected(ClientError):
    """The daemon refused the command; the loop keeps controlling as before."""
    reason: str
    """The reason's name, as the daemon says it (`"out-of-range"`)."""
    reason_code: int
    limit: Optional[Tuple[float, float, float]]
    """(value, low, high) for out-of-range and bad-speed."""
    arm: Optional[str]
    fault: Optional[str]

class Timeout(ClientError):
    """Nothing happened in time (the daemon is alive)."""

class BadName(ClientError): ...

class GripperFull(ClientError):
    """The daemon admits no more peers of this kind; `notify_stop` still gets through."""

class NotPermitted(ClientError):
    """This user may not use the gripper (not in the group of its domain)."""

class DomainError(ClientError):
    """The gripper's domain cannot be trusted or used."""

class DomainFull(ClientError):
    """The domain's file system has no room for this client's shared memory."""

class IpcError(ClientError):
    """An iceoryx2 failure, with what was being done."""

class ArmSample:
    """One arm at one tick (docs/wire.md)."""
    setpoint_um: float
    reference_um: float
    measured_um: float
    command_v: float
    feedforward_v: float
    adc_v: float
    dac_v: float
    flags: int
    def flag_names(self) -> list[str]: ...
    def to_bytes(self) -> bytes: ...
    def fields(self) -> dict[str, Any]: ...

class TelemetrySample:
    """The whole gripper at one tick (docs/wire.md)."""
    tick: int
    time_ns: int
    mode: int
    shaping: int
    fault_arm: int
    fault_code: int
    fault_detail: int
    opening_um: float
    opening_setpoint_um: float
    left: ArmSample
    right: ArmSample
    @property
    def mode_name(self) -> str: ...
    def fault(self) -> Optional[str]: ...
    def to_bytes(self) -> bytes: ...
    def fields(self) -> dict[str, Any]: ...

class State:
    """The daemon's latest state (docs/wire.md)."""
    sample: TelemetrySample
    wire_version: int
    rate_hz: int
    daemon_pid: int
    cpu: int
    rt_flags: int
    realtime: int
    lifecycle: int
    published_ns: int
    missed_periods: int
    lateness_p50_ns: int
    lateness_p99_ns: int
    lateness_p999_ns: int
    lateness_max_ns: int
    compute_last_ns: int
    compute_max_ns: int
    commands_accepted: int
    commands_rejected: int
    samples_dropped: int
    rest_gap_um: float
    connections_dropped: int
    clients_reclaimed: int
    def to_dict(self) -> dict[str, Any]:
        """As `gripctl status --json` prints it."""
    def to_bytes(self) -> bytes: ...
    def fields(self) -> dict[str, Any]: ...

class Ack:
    """An accepted command."""
    effective_tick: int
    sent_ns: int
    received_ns: int
    handed_ns: int

class Settled:
    state: State
    inside_from_tick: int
    settling_ticks: int
    settling_s: float

class Telemetry:
    """Full-rate telemetry; `lost_batches` counts the batches that never arrived."""
    lost_batches: int
    def read_numpy(self) -> numpy.ndarray:
        """The samples since the last call, one row per tick, the dtype `telemetry_dtype()`."""
    def read_bytes(self) -> bytes: ...
    def read(self) -> list[TelemetrySample]: ...

_ModeLike = Union[Mode, int, str]
_ShapingLike = Union[Shaping, int, str]

class Gripper:
    """A connection to one gripper's daemon; it belongs to the thread that made it."""
    def __init__(self, gripper: str = "default") -> None: ...
    @property
    def name(self) -> str: ...
    def state(self) -> State: ...
    def next_state(self, timeout_s: float) -> State: ...
    def set_opening_um(
        self, opening_um: float, speed_um_s: float = 0.0, shaping: Optional[_ShapingLike] = None
    ) -> Ack: ...
    def set_deflections_um(self, left_um: float, right_um: float, speed_um_s: float = 0.0) -> Ack: ...
    def set_mode(self, mode: _ModeLike) -> Ack: ...
    def stop(self) -> Ack: ...
    def clear_fault(self) -> Ack: ...
    def wait_settled(self, tolerance_um: float, timeout_s: float) -> State: ...
    def wait_settled_after(self, ack: Ack, tolerance_um: float, timeout_s: float) -> Settled: ...
    def telemetry(self) -> Telemetry: ...

def connect(gripper: str = "default") -> Gripper: ...
def gripper_names() -> list[str]: ...
def notify_stop(gripper: str) -> None: ...
def vocabulary() -> list[tuple[str, list[tuple[str, int]]]]: ...
def layout() -> list[tuple[str, str, int, list[tuple[str, int, int, str]]]]: ...
def telemetry_dtype() -> numpy.dtype: ...
