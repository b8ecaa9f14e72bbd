//! Full-rate telemetry into Python: the samples of every batch received since the last call,
//! copied once per batch into one buffer that numpy reads in place (`numpy.frombuffer` with
//! the record's dtype, built from the wire crate's layout): no Python object per sample.

use crate::errors::to_py;
use crate::records::PyTelemetrySample;
use microgrip_client::wire::layout::{FieldLayout, WireRecord};
use microgrip_client::{ClientError, TelemetrySample, TelemetrySubscriber};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyBytes, PyDict};

/// numpy's form of a record: a structured dtype with the layout's names, offsets and size,
/// nested records as nested dtypes. The padding fields (`_pad0`, ...) are columns too: a dtype
/// with gaps is not kept by every numpy operation (`numpy.concatenate` packs it, and a saved
/// `.npy` of it no longer holds the wire's bytes), one without gaps is.
fn dtype<'py>(
    np: &Bound<'py, PyModule>,
    record: &str,
    fields: &'static [FieldLayout],
    size: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let py = np.py();
    let (mut names, mut formats, mut offsets) = (vec![], vec![], vec![]);
    for f in fields {
        let format = if let Some((name, inner)) = crate::records::nested(f.ty) {
            dtype(np, name, inner, f.size)?
        } else {
            match f.ty {
                "u64" => "u8".into_pyobject(py)?.into_any(),
                "u32" => "u4".into_pyobject(py)?.into_any(),
                "u16" => "u2".into_pyobject(py)?.into_any(),
                "u8" => "u1".into_pyobject(py)?.into_any(),
                "i32" => "i4".into_pyobject(py)?.into_any(),
                "f64" => "f8".into_pyobject(py)?.into_any(),
                ty => {
                    return Err(PyTypeError::new_err(format!(
                        "{record}.{} is a {ty}, which this build has no numpy type for",
                        f.name
                    )));
                }
            }
        };
        names.push(f.name);
        formats.push(format);
        offsets.push(f.offset);
    }
    let spec = PyDict::new(py);
    spec.set_item("names", names)?;
    spec.set_item("formats", formats)?;
    spec.set_item("offsets", offsets)?;
    spec.set_item("itemsize", size)?;
    np.getattr("dtype")?.call1((spec,))
}

static SAMPLE_DTYPE: PyOnceLock<Py<PyAny>> = PyOnceLock::new();

fn sample_dtype(py: Python<'_>) -> PyResult<&Py<PyAny>> {
    SAMPLE_DTYPE.get_or_try_init(py, || {
        let np = py.import("numpy")?;
        Ok(dtype(
            &np,
            "TelemetrySample",
            TelemetrySample::FIELDS,
            TelemetrySample::SIZE,
        )?
        .unbind())
    })
}

/// The numpy dtype of one telemetry sample (numpy needed).
#[pyfunction]
pub fn telemetry_dtype(py: Python<'_>) -> PyResult<Py<PyAny>> {
    sample_dtype(py).map(|d| d.clone_ref(py))
}

/// Full-rate telemetry, every tick in numbered batches; `lost_batches` counts the numbers that
/// never arrived (a reader that stalls longer than the buffer, 0.82 s at 20 kHz, loses the
/// oldest). From `Gripper.telemetry()`.
#[pyclass(module = "microgrip", name = "Telemetry", unsendable)]
pub struct PyTelemetry {
    sub: TelemetrySubscriber,
    buf: Vec<u8>,
}

impl PyTelemetry {
    pub fn new(sub: TelemetrySubscriber) -> Self {
        PyTelemetry {
            sub,
            buf: Vec::with_capacity(64 * TelemetrySample::SIZE * 64),
        }
    }

    /// Every sample received since the last call, their bytes in `self.buf`.
    fn drain(&mut self) -> PyResult<usize> {
        self.buf.clear();
        let mut n = 0;
        while let Some(b) = self.sub.receive().map_err(|e| to_py(ClientError::Ipc(e)))? {
            for s in b.samples() {
                self.buf.extend_from_slice(s.as_bytes());
            }
            n += b.samples().len();
        }
        Ok(n)
    }
}

#[pymethods]
impl PyTelemetry {
    /// The samples received since the last call, as a numpy structured array (one row per
    /// tick, the fields of `TelemetrySample`, `a["left"]["measured_um"]`), in tick order.
    fn read_numpy<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let dtype = sample_dtype(py)?.bind(py).clone();
        self.drain()?;
        let bytes = PyBytes::new(py, &self.buf);
        py.import("numpy")?
            .getattr("frombuffer")?
            .call1((bytes, dtype))
    }

    /// The samples received since the last call, as their raw records (`docs/wire.md`),
    /// concatenated: for writers that need no numpy.
    fn read_bytes<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        self.drain()?;
        Ok(PyBytes::new(py, &self.buf))
    }

    /// The samples received since the last call, as `TelemetrySample` objects (one Python
    /// object each: `read_numpy` is the way at full rate).
    fn read(&mut self) -> PyResult<Vec<PyTelemetrySample>> {
        self.drain()?;
        Ok(self
            .buf
            .chunks_exact(TelemetrySample::SIZE)
            .map(|c| PyTelemetrySample(TelemetrySample::from_bytes(c).expect("a whole record")))
            .collect())
    }

    /// Batches that never reached this reader since it was made.
    #[getter]
    fn lost_batches(&self) -> u64 {
        self.sub.lost_batches()
    }
}
