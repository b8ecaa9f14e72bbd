"""The Python client of microgripd, over the iceoryx2 wheel: the same names and meanings as
the Rust `microgrip_client::Gripper` (README, "From Python")."""

import ctypes
import os
import time

import iceoryx2 as iox2

from . import wire

# As in the Rust client.
CONNECT_TIMEOUT_S = 2.0
REPLY_TIMEOUT_S = 2.0
LIVENESS_BOUND_S = 0.5
DEPLOYED_DOMAIN_DIR = "/run/microgrip"
DOMAIN_ENV = "MICROGRIP_DOMAIN"


class ClientError(Exception):
    """Any failure of the client."""


class DaemonNotRunning(ClientError):
    pass


class DaemonGone(ClientError):
    """No new state within the liveness bound: killed, exited, hung or stopped."""


class VersionMismatch(ClientError):
    def __init__(self, daemon, client):
        self.daemon, self.client = daemon, client
        shown = "(none: older than 2)" if daemon is None else str(daemon)
        super().__init__(
            f"wire version mismatch: the daemon speaks version {shown}, this client version {client}"
        )


class NotPermitted(ClientError):
    pass


class DomainUnsupported(ClientError):
    """The gripper is deployed (a domain directory): its shared memory is files under that
    directory (microgrip's DomainService), which the iceoryx2 wheel cannot open."""


class Rejected(ClientError):
    """The daemon refused the command; the loop keeps controlling as before. `limit` is
    (value, low, high) for out-of-range and bad-speed, `fault` the latched fault of faulted."""

    def __init__(self, reason_code: int, reply=None):
        self.reason_code = reason_code
        self.reason = wire.name_of(wire.Reason, reason_code, "reason")
        self.limit = None
        self.fault = None
        self.arm = None
        detail = ""
        if reply is not None:
            self.arm = wire.ARMS.get(reply.arm)
            if reply.limit_high > reply.limit_low:
                self.limit = (reply.value, reply.limit_low, reply.limit_high)
            self.fault = wire.Fault.decode(reply.fault_code, reply.arm, reply.fault_detail)
        if self.limit and reason_code == wire.Reason.OUT_OF_RANGE:
            what = f"the {self.arm} arm's deflection" if self.arm else "the opening"
            v, lo, hi = self.limit
            detail = f" ({what} {v:g} um is outside the configured stroke: {lo:g} to {hi:g} um)"
        elif self.limit and reason_code == wire.Reason.BAD_SPEED:
            detail = f" ({self.limit[0]:g} um/s: at most the configured maximum, {self.limit[2]:g} um/s)"
        elif self.fault and reason_code == wire.Reason.FAULTED:
            detail = f" (the daemon holds the fault {self.fault}: clear-fault, then set a mode)"
        super().__init__(f"rejected: {self.reason}{detail}")


class Timeout(ClientError):
    pass


class Ack:
    """An accepted command: the tick at which it took effect."""

    def __init__(self, effective_tick: int):
        self.effective_tick = effective_tick

    def __repr__(self) -> str:
        return f"Ack(effective_tick={self.effective_tick})"


def _domain_config(gripper: str):
    """iceoryx2's configuration for the gripper's domain (docs/deployment.md)."""
    cfg = iox2.config.global_config()
    cfg.global_cfg.creation_timeout = iox2.Duration.from_secs(2)
    d = os.environ.get(DOMAIN_ENV) or (
        DEPLOYED_DOMAIN_DIR if os.path.lexists(DEPLOYED_DOMAIN_DIR) else None
    )
    if d is None:
        return cfg
    path = os.path.join(d, f"{gripper}.domain")
    try:
        with open(path) as f:
            text = f.read()
    except FileNotFoundError:
        if not os.access(d, os.R_OK | os.X_OK):
            raise NotPermitted(
                f"the gripper domain {d} is not accessible: only members of its group may use it"
            )
        raise DaemonNotRunning(f"no microgripd serves gripper {gripper!r} in the domain {d}")
    except PermissionError as e:
        raise NotPermitted(f"the gripper domain {d} is not accessible ({e})")
    if not any(l.startswith("prefix=") for l in text.splitlines()):
        raise ClientError(f"{path} is malformed")
    # A member, and a daemon there: but a deployed gripper's resources are files under the
    # domain (wire/src/domain_service.rs), and the wheel is iceoryx2's ipc::Service, whose
    # segments are in /dev/shm. Say so, instead of failing later as if the daemon hung.
    raise DomainUnsupported(
        f"gripper {gripper!r} is deployed in the domain {d}, whose shared memory is files under "
        "it; the iceoryx2 wheel speaks only iceoryx2's default service type, so Python "
        "reaches a daemon in the default domain only (docs/deployment.md). Use gripctl or "
        "the Rust client (microgrip-client) for this gripper."
    )


def _service(gripper: str, leaf: str):
    return iox2.ServiceName.new(f"microgrip/{gripper}/{leaf}")


def _is(e, name: str) -> bool:
    return name in str(e) or name in type(e).__name__


def _open(what: str, gripper: str, opener):
    """Opens a service; a missing one means no daemon (or one still starting)."""
    try:
        return opener()
    except Exception as e:
        if _is(e, "DoesNotExist"):
            raise DaemonNotRunning(f"no microgripd is running for gripper {gripper!r}") from e
        raise ClientError(f"open {what}: {e}") from e


class TelemetryReader:
    """Full-rate telemetry: every tick, in numbered batches; `lost` counts missing batches."""

    def __init__(self, subscriber):
        self._sub = subscriber
        self._last_seq = None
        self._first = None
        self.lost = 0

    def _receive(self):
        if self._first is not None:
            b, self._first = self._first, None
            return b
        s = self._sub.receive()
        if s is None:
            return None
        return wire.TelemetryBatch.from_buffer_copy(
            ctypes.string_at(ctypes.addressof(s.payload().contents), ctypes.sizeof(wire.TelemetryBatch))
        )

    def wait_connected(self, timeout_s: float) -> bool:
        """Waits for the first batch (kept for `read`): the daemon connects a new subscriber at
        its next IPC cycle, and ticks before that are never seen (as the Rust client)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            b = self._receive()
            if b is not None:
                self._first = b
                return True
            time.sleep(0.001)
        return False

    def read(self) -> list:
        """The samples received since the last call (TelemetrySample copies), in tick order."""
        out = []
        while True:
            b = self._receive()
            if b is None:
                return out
            if self._last_seq is not None and b.seq != self._last_seq + 1:
                self.lost += b.seq - self._last_seq - 1
            self._last_seq = b.seq
            out.extend(b.samples[: min(b.count, wire.TELEMETRY_BATCH)])

    def read_numpy(self):
        """As `read`, as a numpy structured array with the record's fields (numpy needed)."""
        import numpy as np

        samples = self.read()
        dtype = np.dtype(wire.TelemetrySample)
        raw = b"".join(bytes(s) for s in samples)
        return np.frombuffer(raw, dtype=dtype)


class Gripper:
    """A connection to one gripper's daemon."""

    def __init__(self, gripper: str = "default"):
        iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
        self.gripper = gripper
        cfg = _domain_config(gripper)
        self._node = (
            iox2.NodeBuilder.new()
            .config(cfg)
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        node = self._node
        event = _open(
            "the state event", gripper, lambda: node.service_builder(_service(gripper, "state")).event().open()
        )
        daemon = None
        for a in event.attributes.values:
            if a.key.to_string() == wire.WIRE_VERSION_KEY:
                try:
                    daemon = int(a.value.to_string())
                except ValueError:
                    daemon = None
        if daemon != wire.WIRE_VERSION:
            raise VersionMismatch(daemon, wire.WIRE_VERSION)
        self._listener = event.listener_builder().create()
        state_svc = _open(
            "the state",
            gripper,
            lambda: node.service_builder(_service(gripper, "state")).publish_subscribe(wire.State).open(),
        )
        self._state = state_svc.subscriber_builder().create()
        cmd_svc = _open(
            "the command service",
            gripper,
            lambda: node.service_builder(_service(gripper, "command"))
            .request_response(wire.Command, wire.Reply)
            .open(),
        )
        self._client = cmd_svc.client_builder().create()
        cmd_event = _open(
            "the command event", gripper, lambda: node.service_builder(_service(gripper, "command")).event().open()
        )
        self._notifier = cmd_event.notifier_builder().create()
        self._next_id = 1
        self._last = None
        self._last_fresh = time.monotonic()
        # A daemon that just created its services may still be setting up: wait for its first
        # state up to the connect timeout.
        try:
            self.next_state(CONNECT_TIMEOUT_S)
        except Timeout:
            raise DaemonGone(
                f"no first state within {CONNECT_TIMEOUT_S * 1e3:.0f} ms: the daemon is starting slowly or hangs"
            )

    # --- state -----------------------------------------------------------------------------

    def _refresh(self):
        latest = None
        while True:
            s = self._state.receive()
            if s is None:
                break
            latest = wire.State.from_buffer_copy(
                ctypes.string_at(ctypes.addressof(s.payload().contents), ctypes.sizeof(wire.State))
            )
        if latest is not None:
            if self._last is None or latest.published_ns != self._last.published_ns:
                self._last_fresh = time.monotonic()
            self._last = latest
        return latest

    def _check_alive(self, call_start: float):
        if self._last is None:
            return  # no heartbeat yet to miss: the caller's timeout applies
        quiet = min(time.monotonic() - self._last_fresh, time.monotonic() - call_start)
        if quiet >= LIVENESS_BOUND_S:
            raise DaemonGone(
                f"no new state for {quiet * 1e3:.0f} ms (liveness bound {LIVENESS_BOUND_S * 1e3:.0f} ms)"
            )

    def state(self) -> wire.State:
        """The newest state (without waiting if one is fresh)."""
        self._refresh()
        if self._last is not None and time.monotonic() - self._last_fresh < LIVENESS_BOUND_S:
            return self._last
        return self.next_state(1.0)

    def next_state(self, timeout_s: float) -> wire.State:
        """Blocks until a state newer than the last one seen arrives."""
        start = time.monotonic()
        seen = None if self._last is None else self._last.sample.tick
        while True:
            s = self._refresh()
            if s is not None and s.sample.tick != seen:
                return s
            self._check_alive(start)
            left = timeout_s - (time.monotonic() - start)
            if left <= 0:
                raise Timeout("timed out")
            self._listener.timed_wait(iox2.Duration.from_millis(int(max(1, min(50, left * 1e3)))))

    def wait_settled(self, tolerance_um: float, timeout_s: float) -> wire.State:
        """Until both references reached their setpoints and the measured opening stayed within
        `tolerance_um` of its setpoint for 10 ms."""
        start = time.monotonic()
        inside_since = None
        while True:
            left = timeout_s - (time.monotonic() - start)
            if left <= 0:
                raise Timeout("timed out")
            s = self.next_state(left)
            t = s.sample
            shaped = (
                t.left.reference_um == t.left.setpoint_um
                and t.right.reference_um == t.right.setpoint_um
            )
            if shaped and abs(t.opening_um - t.opening_setpoint_um) <= tolerance_um:
                inside_since = inside_since or time.monotonic()
                if time.monotonic() - inside_since >= 0.010:
                    return s
            else:
                inside_since = None

    # --- commands --------------------------------------------------------------------------

    def _command(self, c: wire.Command) -> Ack:
        c.id = self._next_id
        self._next_id += 1
        pending = self._client.send_copy(c)
        self._notifier.notify()
        start = time.monotonic()
        checked = start
        while True:
            r = pending.receive()
            if r is not None:
                reply = wire.Reply.from_buffer_copy(
                    ctypes.string_at(ctypes.addressof(r.payload().contents), ctypes.sizeof(wire.Reply))
                )
                if reply.accepted:
                    return Ack(reply.effective_tick)
                raise Rejected(reply.reason, reply)
            now = time.monotonic()
            if now - checked >= 0.005:
                self._refresh()
                self._check_alive(start)
                checked = now
            if now - start > REPLY_TIMEOUT_S:
                raise Timeout("no reply")
            time.sleep(0.0001)

    def set_opening_um(
        self, opening_um: float, speed_um_s: float = 0.0, shaping: "wire.Shaping" = wire.Shaping.DEFAULT
    ) -> Ack:
        """Symmetric grip: both arms move to (rest gap - opening) / 2 (speed 0: the maximum).

        `shaping`: ON takes the two-degree-of-freedom path for this motion (Rejected with
        BAD_SHAPING when the daemon's config has no feedforward), OFF feedback alone,
        DEFAULT the mode's configured default (Rust: `move_opening_shaped_um`).
        """
        return self._command(
            wire.Command(
                kind=wire.CommandKind.SetOpening,
                opening_um=opening_um,
                speed_um_s=speed_um_s,
                shaping=int(shaping),
            )
        )

    def set_deflections_um(self, left_um: float, right_um: float, speed_um_s: float = 0.0) -> Ack:
        return self._command(
            wire.Command(
                kind=wire.CommandKind.SetDeflections,
                left_um=left_um,
                right_um=right_um,
                speed_um_s=speed_um_s,
            )
        )

    def set_mode(self, mode) -> Ack:
        """Switches the mode (bumpless): a `wire.Mode`, its name as gripctl takes it
        (`"hac-lac"`, `"rst"`, `"ppf"`, `"open-loop"`, `"off"`), or its code."""
        if isinstance(mode, str):
            names = {m.wire_name: m for m in wire.Mode}
            if mode not in names:
                raise ValueError(f"unknown mode {mode!r} (expected one of {', '.join(names)})")
            mode = names[mode]
        return self._command(wire.Command(kind=wire.CommandKind.SetMode, mode=int(mode)))

    def stop(self) -> Ack:
        """Ramps both outputs to 0 V, then mode off."""
        return self._command(wire.Command(kind=wire.CommandKind.Stop))

    def clear_fault(self) -> Ack:
        return self._command(wire.Command(kind=wire.CommandKind.ClearFault))

    def send_raw(self, c: wire.Command) -> Ack:
        return self._command(c)

    def telemetry(self) -> TelemetryReader:
        svc = (
            self._node.service_builder(_service(self.gripper, "telemetry"))
            .publish_subscribe(wire.TelemetryBatch)
            .open()
        )
        t = TelemetryReader(svc.subscriber_builder().buffer_size(256).create())
        # Returned once connected: every tick from here on reaches it.
        if not t.wait_connected(CONNECT_TIMEOUT_S):
            raise Timeout(f"no telemetry within {CONNECT_TIMEOUT_S * 1e3:.0f} ms")
        return t


def connect(gripper: str = "default") -> Gripper:
    """Connects to the daemon serving `gripper` and waits for its first state."""
    return Gripper(gripper)
