"""The wire contract in Python: ctypes mirrors of the #[repr(C)] records and the codes.

The authority is the Rust crate `microgrip-wire`; `docs/wire.md` is generated from it, and
`tests/test_layout.py` checks every size, alignment and field offset here, and every code,
against that file. Bump WIRE_VERSION with the Rust one.
"""

import ctypes
import enum

WIRE_VERSION = 6
WIRE_VERSION_KEY = "microgrip.wire-version"
TELEMETRY_BATCH = 64


class _Record(ctypes.Structure):
    _type_name = ""

    @classmethod
    def type_name(cls) -> str:
        """The iceoryx2 type name, the same in every language."""
        return cls._type_name

    def to_dict(self) -> dict:
        out = {}
        for name, _ in self._fields_:
            if name.startswith("_pad"):
                continue
            v = getattr(self, name)
            out[name] = v.to_dict() if isinstance(v, _Record) else v
        return out


class ArmSample(_Record):
    _type_name = "microgrip::ArmSample"
    _fields_ = [
        ("setpoint_um", ctypes.c_double),
        ("reference_um", ctypes.c_double),
        ("measured_um", ctypes.c_double),
        ("command_v", ctypes.c_double),
        ("feedforward_v", ctypes.c_double),
        ("adc_v", ctypes.c_double),
        ("dac_v", ctypes.c_double),
        ("flags", ctypes.c_uint32),
        ("_pad0", ctypes.c_uint32),
    ]


class TelemetrySample(_Record):
    _type_name = "microgrip::TelemetrySample"
    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("time_ns", ctypes.c_uint64),
        ("mode", ctypes.c_uint8),
        ("shaping", ctypes.c_uint8),
        ("fault_arm", ctypes.c_uint8),
        ("_pad0", ctypes.c_uint8),
        ("fault_code", ctypes.c_uint16),
        ("_pad1", ctypes.c_uint16),
        ("fault_detail", ctypes.c_int32),
        ("_pad2", ctypes.c_uint32),
        ("opening_um", ctypes.c_double),
        ("opening_setpoint_um", ctypes.c_double),
        ("left", ArmSample),
        ("right", ArmSample),
    ]

    def fault(self):
        """The fault, or None."""
        return Fault.decode(self.fault_code, self.fault_arm, self.fault_detail)

    def __repr__(self) -> str:
        f = self.fault()
        return (
            f"TelemetrySample(tick={self.tick}, mode={name_of(Mode, self.mode, 'mode')}, "
            f"fault={f if f else 'none'}, opening_um={self.opening_um:.3f}, "
            f"opening_setpoint_um={self.opening_setpoint_um:.3f})"
        )


class TelemetryBatch(_Record):
    _type_name = "microgrip::TelemetryBatch"
    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("count", ctypes.c_uint32),
        ("_pad0", ctypes.c_uint32),
        ("samples", TelemetrySample * TELEMETRY_BATCH),
    ]


class State(_Record):
    _type_name = "microgrip::State"
    _fields_ = [
        ("sample", TelemetrySample),
        ("wire_version", ctypes.c_uint32),
        ("rate_hz", ctypes.c_uint32),
        ("daemon_pid", ctypes.c_uint32),
        ("cpu", ctypes.c_uint32),
        ("rt_flags", ctypes.c_uint32),
        ("realtime", ctypes.c_uint8),
        ("lifecycle", ctypes.c_uint8),
        ("_pad0", ctypes.c_uint16),
        ("published_ns", ctypes.c_uint64),
        ("missed_periods", ctypes.c_uint64),
        ("lateness_p50_ns", ctypes.c_uint64),
        ("lateness_p99_ns", ctypes.c_uint64),
        ("lateness_p999_ns", ctypes.c_uint64),
        ("lateness_max_ns", ctypes.c_uint64),
        ("compute_last_ns", ctypes.c_uint64),
        ("compute_max_ns", ctypes.c_uint64),
        ("commands_accepted", ctypes.c_uint64),
        ("commands_rejected", ctypes.c_uint64),
        ("samples_dropped", ctypes.c_uint64),
        ("rest_gap_um", ctypes.c_double),
        ("connections_dropped", ctypes.c_uint64),
        ("clients_reclaimed", ctypes.c_uint64),
    ]

    def raw_dict(self) -> dict:
        """Every field as the record holds it (codes as numbers)."""
        return _Record.to_dict(self)

    def to_dict(self) -> dict:
        """The state as `gripctl status --json` gives it: the same keys, names for codes
        (mode, lifecycle, fault, real-time parts and arm flags), times in us and s."""

        def us(ns):
            return ns / 1e3

        def arm(a):
            return {
                "setpoint_um": a.setpoint_um,
                "reference_um": a.reference_um,
                "measured_um": a.measured_um,
                "command_v": a.command_v,
                "feedforward_v": a.feedforward_v,
                "adc_v": a.adc_v,
                "dac_v": a.dac_v,
                "flags": [n for n, b in ARM_FLAGS.items() if a.flags & b],
            }

        t = self.sample
        f = t.fault()
        return {
            "tick": t.tick,
            "time_s": t.time_ns / 1e9,
            "age_us": us(max(self.published_ns - t.time_ns, 0)),
            "rate_hz": self.rate_hz,
            "daemon_pid": self.daemon_pid,
            "wire_version": self.wire_version,
            "lifecycle": name_of(Lifecycle, self.lifecycle, "lifecycle"),
            "mode": name_of(Mode, t.mode, "mode"),
            "fault": str(f) if f else None,
            "realtime": bool(self.realtime),
            "rt_flags": rt_flag_names(self.rt_flags),
            "rt_missing": rt_flag_names(RT_REQUIRED & ~self.rt_flags),
            "cpu": self.cpu,
            "opening_um": t.opening_um,
            "opening_setpoint_um": t.opening_setpoint_um,
            "rest_gap_um": self.rest_gap_um,
            "left": arm(t.left),
            "right": arm(t.right),
            "missed_periods": self.missed_periods,
            "lateness_p50_us": us(self.lateness_p50_ns),
            "lateness_p99_us": us(self.lateness_p99_ns),
            "lateness_p999_us": us(self.lateness_p999_ns),
            "lateness_max_us": us(self.lateness_max_ns),
            "compute_last_us": us(self.compute_last_ns),
            "compute_max_us": us(self.compute_max_ns),
            "commands_accepted": self.commands_accepted,
            "commands_rejected": self.commands_rejected,
            "samples_dropped": self.samples_dropped,
            "connections_dropped": self.connections_dropped,
            "clients_reclaimed": self.clients_reclaimed,
        }

    def __repr__(self) -> str:
        t = self.sample
        f = t.fault()
        missing = rt_flag_names(RT_REQUIRED & ~self.rt_flags)
        rt = "yes" if self.realtime else f"NO (missing {','.join(missing)})"
        return (
            f"State(tick={t.tick}, {name_of(Lifecycle, self.lifecycle, 'lifecycle')}, "
            f"mode={name_of(Mode, t.mode, 'mode')}, fault={f if f else 'none'}, rt={rt}, "
            f"opening_um={t.opening_um:.3f}, opening_setpoint_um={t.opening_setpoint_um:.3f}, "
            f"missed_periods={self.missed_periods})"
        )


class Command(_Record):
    _type_name = "microgrip::Command"
    _fields_ = [
        ("id", ctypes.c_uint64),
        ("kind", ctypes.c_uint8),
        ("mode", ctypes.c_uint8),
        ("shaping", ctypes.c_uint8),
        ("_pad0", ctypes.c_uint8),
        ("_pad1", ctypes.c_uint32),
        ("opening_um", ctypes.c_double),
        ("left_um", ctypes.c_double),
        ("right_um", ctypes.c_double),
        ("speed_um_s", ctypes.c_double),
    ]


class Reply(_Record):
    _type_name = "microgrip::Reply"
    _fields_ = [
        ("id", ctypes.c_uint64),
        ("effective_tick", ctypes.c_uint64),
        ("accepted", ctypes.c_uint8),
        ("reason", ctypes.c_uint8),
        ("arm", ctypes.c_uint8),
        ("_pad0", ctypes.c_uint8),
        ("fault_code", ctypes.c_uint16),
        ("_pad1", ctypes.c_uint16),
        ("received_ns", ctypes.c_uint64),
        ("handed_ns", ctypes.c_uint64),
        ("fault_detail", ctypes.c_int32),
        ("_pad2", ctypes.c_uint32),
        ("value", ctypes.c_double),
        ("limit_low", ctypes.c_double),
        ("limit_high", ctypes.c_double),
    ]


RECORDS = [ArmSample, TelemetrySample, TelemetryBatch, State, Command, Reply]


class _Named(enum.IntEnum):
    """A code with its wire name (`hac-lac`, `stale-sample`)."""

    def __str__(self) -> str:
        return self.wire_name

    @property
    def wire_name(self) -> str:
        return self.name.lower().replace("_", "-")


class Mode(_Named):
    OFF = 0
    OPEN_LOOP = 1
    PPF = 2
    HAC_LAC = 3
    RST = 4


class CommandKind(enum.IntEnum):
    SetOpening = 1
    SetDeflections = 2
    SetMode = 3
    Stop = 4
    ClearFault = 5


class Shaping(_Named):
    DEFAULT = 0
    OFF = 1
    ON = 2


class FaultCode(_Named):
    STALE_SAMPLE = 1
    IO_READ = 2
    IO_WRITE = 3
    OVERRUN = 4
    STROKE_EXCEEDED = 5
    SATURATED = 6


class Reason(_Named):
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


class Lifecycle(_Named):
    RUNNING = 1
    STOPPING = 2


RT_FLAGS = {
    "mlockall": 1,
    "prefault": 2,
    "affinity": 4,
    "sched-fifo": 8,
    "timer-slack": 16,
    "cpu-dma-latency": 32,
    "heap-prefault": 64,
    "ipc-fifo": 128,
    "ipc-affinity": 256,
}

# The parts every real-time daemon needs (`rt_flags::REQUIRED`).
RT_REQUIRED = 1 | 2 | 4 | 8 | 64


def rt_flag_names(bits: int) -> list:
    """The names of the set `rt_flags` bits, unknown bits as `unknown-bit-N` (as Rust names them)."""
    names = [n for n, b in RT_FLAGS.items() if bits & b]
    known = sum(RT_FLAGS.values())
    names += [f"unknown-bit-{i}" for i in range(32) if bits & ~known & (1 << i)]
    return names


ARM_FLAGS = {"limited-high": 1, "limited-low": 2, "sample-held": 4, "shaped": 8, "at-envelope": 16}

ARMS = {1: "left", 2: "right"}


def name_of(enum_type, code: int, what: str) -> str:
    """A code's name, or `unknown <what> <code>` (a newer daemon's code is never shown as
    another meaning)."""
    try:
        return enum_type(code).wire_name
    except ValueError:
        return f"unknown {what} {code}"


class Fault:
    """A fault as the daemon reports it: code, arm (None: both or none) and errno detail."""

    def __init__(self, code: int, arm: int, detail: int):
        self.code = code
        self.arm = ARMS.get(arm)
        self.detail = detail

    @staticmethod
    def decode(code: int, arm: int, detail: int):
        return None if code == 0 else Fault(code, arm, detail)

    def __str__(self) -> str:
        s = name_of(FaultCode, self.code, "fault")
        if self.arm:
            s += f" ({self.arm})"
        if self.detail:
            import os

            s += f": {os.strerror(self.detail)}"
        return s

    def __repr__(self) -> str:
        return f"Fault({self})"
