//! `microgrip._native`: the Python binding of `microgrip-client` (issue #19). Python gets the
//! Rust client itself, not a second copy of the contract: the same `Gripper`, its errors as
//! exceptions, and the records read through the wire crate's own layout
//! (`microgrip_wire::layout`), so a field added in Rust is in Python with the next build.
//!
//! `python/microgrip/__init__.py` re-exports this module and builds the vocabularies (`Mode`,
//! `Shaping`, ...) as `IntEnum`s from [`vocabulary`]; `python/microgrip/__init__.pyi` types it.

mod errors;
mod records;
mod telemetry;

use errors::to_py;
use microgrip_client::{
    Ack as RustAck, CONNECT_TIMEOUT, Gripper as RustGripper, LIVENESS_BOUND, Mode, REPLY_TIMEOUT,
    Shaping, WIRE_VERSION,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use records::{PyState, PyTelemetrySample};
use std::time::Duration;

/// A timeout in seconds from Python: finite and not negative.
fn seconds(what: &str, s: f64) -> PyResult<Duration> {
    Duration::try_from_secs_f64(s).map_err(|_| {
        PyValueError::new_err(format!(
            "{what} must be a finite number of seconds >= 0, got {s}"
        ))
    })
}

/// A vocabulary entry from Python: its code (an `IntEnum` member or a plain int) or its name
/// as gripctl takes it (`"hac-lac"`).
fn code_or_name<T: Copy>(
    v: &Bound<'_, PyAny>,
    what: &str,
    from_name: impl Fn(&str) -> Option<T>,
    code: impl Fn(T) -> u8,
    names: impl Fn() -> String,
) -> PyResult<u8> {
    if let Ok(s) = v.extract::<String>() {
        return from_name(&s).map(code).ok_or_else(|| {
            PyValueError::new_err(format!(
                "unknown {what} {s:?} (expected one of {})",
                names()
            ))
        });
    }
    let c: i64 = v
        .extract()
        .map_err(|_| PyValueError::new_err(format!("a {what} is its name or its code, got {v}")))?;
    // Codes the vocabulary does not have still go to the daemon, which refuses them with its
    // reason (as the Rust client's `set_mode_code`); a code that is no u8 cannot be sent.
    u8::try_from(c).map_err(|_| PyValueError::new_err(format!("{what} code {c} is not 0..=255")))
}

/// An accepted command.
#[pyclass(module = "microgrip", name = "Ack", frozen, eq)]
#[derive(Clone, PartialEq)]
struct PyAck(RustAck);

#[pymethods]
impl PyAck {
    /// The control tick at which the command took effect.
    #[getter]
    fn effective_tick(&self) -> u64 {
        self.0.effective_tick
    }
    /// CLOCK_MONOTONIC (ns) when this client had sent the request and notified the daemon.
    #[getter]
    fn sent_ns(&self) -> u64 {
        self.0.sent_ns
    }
    /// CLOCK_MONOTONIC (ns) when the daemon's IPC thread took the request.
    #[getter]
    fn received_ns(&self) -> u64 {
        self.0.received_ns
    }
    /// CLOCK_MONOTONIC (ns) when the daemon handed it to the control thread.
    #[getter]
    fn handed_ns(&self) -> u64 {
        self.0.handed_ns
    }
    fn __repr__(&self) -> String {
        format!("Ack(effective_tick={})", self.0.effective_tick)
    }
}

/// A settled grip: the state that ended the wait and the command's settling time.
#[pyclass(module = "microgrip", name = "Settled", frozen)]
struct PySettled {
    #[pyo3(get)]
    state: PyState,
    /// The tick from which the opening stayed within the tolerance.
    #[pyo3(get)]
    inside_from_tick: u64,
    /// Ticks from the command's effective tick to `inside_from_tick`, and that in seconds.
    #[pyo3(get)]
    settling_ticks: u64,
    #[pyo3(get)]
    settling_s: f64,
}

#[pymethods]
impl PySettled {
    fn __repr__(&self) -> String {
        format!(
            "Settled(settling_s={}, inside_from_tick={})",
            self.settling_s, self.inside_from_tick
        )
    }
}

/// A connection to one gripper's daemon (`microgrip_client::Gripper`). The calls that wait
/// (`next_state`, `wait_settled`, a command's reply) sleep on the daemon's events and hold
/// the GIL meanwhile: a connection belongs to the thread that made it.
#[pyclass(module = "microgrip", name = "Gripper", unsendable)]
struct PyGripper(RustGripper);

#[pymethods]
impl PyGripper {
    /// Connects to the daemon serving `gripper` and waits for its first state.
    #[new]
    #[pyo3(signature = (gripper = "default"))]
    fn new(gripper: &str) -> PyResult<Self> {
        RustGripper::connect(gripper).map(PyGripper).map_err(to_py)
    }

    /// The gripper's name, as connected to.
    #[getter]
    fn name(&self) -> String {
        self.0.name().to_string()
    }

    /// The newest state (without waiting if one is fresh).
    fn state(&mut self) -> PyResult<PyState> {
        self.0.state().map(PyState).map_err(to_py)
    }

    /// Blocks until a state newer than the last one seen arrives, at most `timeout_s`.
    fn next_state(&mut self, timeout_s: f64) -> PyResult<PyState> {
        let t = seconds("timeout_s", timeout_s)?;
        self.0.next_state(t).map(PyState).map_err(to_py)
    }

    /// Symmetric grip: both arms move to (rest gap - opening) / 2, at `speed_um_s` per arm
    /// (0: the configured maximum). `shaping`: `Shaping.ON` takes the two-degree-of-freedom
    /// path for this motion (rejected with `bad-shaping` when the daemon's config has no
    /// feedforward), `OFF` feedback alone, `DEFAULT` the mode's configured default.
    #[pyo3(signature = (opening_um, speed_um_s = 0.0, shaping = None))]
    fn set_opening_um(
        &mut self,
        opening_um: f64,
        speed_um_s: f64,
        shaping: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyAck> {
        let shaping = match shaping {
            None => Shaping::Default,
            Some(v) => {
                let c = code_or_name(v, "shaping", Shaping::from_name, Shaping::code, || {
                    Shaping::ALL.map(Shaping::name).join(", ")
                })?;
                Shaping::from_code(c)
                    .ok_or_else(|| PyValueError::new_err(format!("unknown shaping code {c}")))?
            }
        };
        self.0
            .move_opening_shaped_um(opening_um, speed_um_s, shaping)
            .map(PyAck)
            .map_err(to_py)
    }

    /// Sets each arm's inward deflection (um), at `speed_um_s` per arm (0: the maximum).
    #[pyo3(signature = (left_um, right_um, speed_um_s = 0.0))]
    fn set_deflections_um(
        &mut self,
        left_um: f64,
        right_um: f64,
        speed_um_s: f64,
    ) -> PyResult<PyAck> {
        self.0
            .set_deflections_um(left_um, right_um, speed_um_s)
            .map(PyAck)
            .map_err(to_py)
    }

    /// Switches the mode (bumpless): a `Mode`, its name as gripctl takes it (`"hac-lac"`),
    /// or a code (one outside `Mode` is refused by the daemon with `unknown-mode`).
    fn set_mode(&mut self, mode: &Bound<'_, PyAny>) -> PyResult<PyAck> {
        let code = code_or_name(
            mode,
            "mode",
            |s| s.parse::<Mode>().ok(),
            Mode::code,
            Mode::names,
        )?;
        self.0.set_mode_code(code).map(PyAck).map_err(to_py)
    }

    /// Ramps both outputs to 0 V, then mode off (through the stop event first, which the
    /// control thread acts on whatever the IPC thread does).
    fn stop(&mut self) -> PyResult<PyAck> {
        self.0.stop().map(PyAck).map_err(to_py)
    }

    /// Clears a fault: the daemon stays in mode off at 0 V and accepts commands again.
    fn clear_fault(&mut self) -> PyResult<PyAck> {
        self.0.clear_fault().map(PyAck).map_err(to_py)
    }

    /// Until both references reached their setpoints and the measured opening stayed within
    /// `tolerance_um` of its setpoint for 10 ms; the state that ended the wait.
    fn wait_settled(&mut self, tolerance_um: f64, timeout_s: f64) -> PyResult<PyState> {
        let t = seconds("timeout_s", timeout_s)?;
        self.0
            .wait_settled(tolerance_um, t)
            .map(PyState)
            .map_err(to_py)
    }

    /// `wait_settled` for the command `ack` answered, with its settling time.
    fn wait_settled_after(
        &mut self,
        ack: &PyAck,
        tolerance_um: f64,
        timeout_s: f64,
    ) -> PyResult<PySettled> {
        let t = seconds("timeout_s", timeout_s)?;
        let s = self
            .0
            .wait_settled_after(&ack.0, tolerance_um, t)
            .map_err(to_py)?;
        Ok(PySettled {
            state: PyState(s.state),
            inside_from_tick: s.inside_from_tick,
            settling_ticks: s.settling_ticks,
            settling_s: s.settling_s,
        })
    }

    /// A subscriber to full-rate telemetry, returned once connected: every tick from then on
    /// reaches it.
    fn telemetry(&self) -> PyResult<telemetry::PyTelemetry> {
        self.0
            .telemetry()
            .map(telemetry::PyTelemetry::new)
            .map_err(to_py)
    }

    fn __repr__(&self) -> String {
        format!("Gripper({:?})", self.0.name())
    }
}

/// Connects to the daemon serving `gripper` and waits for its first state.
#[pyfunction]
#[pyo3(signature = (gripper = "default"))]
fn connect(gripper: &str) -> PyResult<PyGripper> {
    PyGripper::new(gripper)
}

/// The grippers whose daemons run here (in the default domain and the deployed one).
#[pyfunction]
fn gripper_names() -> PyResult<Vec<String>> {
    microgrip_client::gripper_names().map_err(|e| to_py(e.into()))
}

/// Stops `gripper` (ramp to 0 V, then off) through its stop event, without a connection:
/// it gets through when the daemon admits no more clients.
#[pyfunction]
fn notify_stop(gripper: &str) -> PyResult<()> {
    microgrip_client::notify_stop(gripper).map_err(|e| to_py(e.into()))
}

/// The vocabularies of the wire contract, `[("Mode", [(name, code), ...]), ...]`, from which
/// `microgrip` builds its `IntEnum`s (open vocabularies: their known entries).
#[pyfunction]
fn vocabulary() -> Vec<(&'static str, Vec<(&'static str, u16)>)> {
    use microgrip_client::wire::{Arm, CommandKind, FaultCode, Lifecycle, Reason};
    fn of<T: Copy>(
        all: &[T],
        name: fn(T) -> &'static str,
        code: fn(T) -> u16,
    ) -> Vec<(&'static str, u16)> {
        all.iter().map(|&v| (name(v), code(v))).collect()
    }
    vec![
        ("Mode", of(&Mode::ALL, Mode::name, |v| v.code().into())),
        (
            "Shaping",
            of(&Shaping::ALL, Shaping::name, |v| v.code().into()),
        ),
        (
            "Reason",
            of(&Reason::KNOWN, Reason::name, |v| v.code().into()),
        ),
        (
            "Lifecycle",
            of(&Lifecycle::ALL, Lifecycle::name, |v| v.code().into()),
        ),
        ("Arm", of(&Arm::ALL, Arm::name, |v| v.code().into())),
        (
            "CommandKind",
            of(&CommandKind::ALL, CommandKind::name, |v| v.code().into()),
        ),
        (
            "FaultCode",
            of(&FaultCode::KNOWN, FaultCode::name, FaultCode::code),
        ),
    ]
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyGripper>()?;
    m.add_class::<PyAck>()?;
    m.add_class::<PySettled>()?;
    m.add_class::<PyState>()?;
    m.add_class::<PyTelemetrySample>()?;
    m.add_class::<records::PyArmSample>()?;
    m.add_class::<telemetry::PyTelemetry>()?;
    m.add_function(wrap_pyfunction!(connect, m)?)?;
    m.add_function(wrap_pyfunction!(gripper_names, m)?)?;
    m.add_function(wrap_pyfunction!(notify_stop, m)?)?;
    m.add_function(wrap_pyfunction!(vocabulary, m)?)?;
    m.add_function(wrap_pyfunction!(records::layout, m)?)?;
    m.add_function(wrap_pyfunction!(telemetry::telemetry_dtype, m)?)?;
    m.add("WIRE_VERSION", WIRE_VERSION)?;
    m.add("CONNECT_TIMEOUT_S", CONNECT_TIMEOUT.as_secs_f64())?;
    m.add("REPLY_TIMEOUT_S", REPLY_TIMEOUT.as_secs_f64())?;
    m.add("LIVENESS_BOUND_S", LIVENESS_BOUND.as_secs_f64())?;
    m.add("TELEMETRY_BATCH", microgrip_client::TELEMETRY_BATCH)?;
    errors::register(m)?;
    Ok(())
}
