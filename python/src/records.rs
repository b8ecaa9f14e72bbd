//! The wire records as Python objects, read through the wire crate's layout: every field of
//! `microgrip_wire::layout` is an attribute (`state.sample.left.measured_um`), found by name in
//! `WireRecord::FIELDS`, so nothing here lists the fields and nothing can drift from Rust.
//! A field of a type this module cannot show fails its test (python/tests), not silently.

use microgrip_client::wire::layout::{FieldLayout, RecordLayout, WireRecord};
use microgrip_client::wire::mode_name;
use microgrip_client::{ArmSample, State, TelemetrySample};
use pyo3::exceptions::{PyAttributeError, PyTypeError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

/// The value of the field `name` of a record whose bytes are `b`.
fn field<'py>(
    py: Python<'py>,
    record: &'static str,
    fields: &'static [FieldLayout],
    b: &[u8],
    name: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let f = fields
        .iter()
        .find(|f| f.name == name && !f.name.starts_with('_'))
        .ok_or_else(|| PyAttributeError::new_err(format!("{record} has no field {name:?}")))?;
    let b = &b[f.offset..f.offset + f.size];
    macro_rules! num {
        ($t:ty) => {
            <$t>::from_ne_bytes(b.try_into().expect("the layout's size"))
                .into_pyobject(py)?
                .into_any()
        };
    }
    Ok(match f.ty {
        "u64" => num!(u64),
        "u32" => num!(u32),
        "u16" => num!(u16),
        "u8" => num!(u8),
        "i32" => num!(i32),
        "f64" => num!(f64),
        "ArmSample" => {
            Bound::new(py, PyArmSample(ArmSample::from_bytes(b).expect("size")))?.into_any()
        }
        "TelemetrySample" => Bound::new(
            py,
            PyTelemetrySample(TelemetrySample::from_bytes(b).expect("size")),
        )?
        .into_any(),
        ty => {
            return Err(PyTypeError::new_err(format!(
                "{record}.{name} is a {ty}, which this build of microgrip cannot show"
            )));
        }
    })
}

/// The visible fields' names (the padding left out), for `dir()`.
fn names(fields: &'static [FieldLayout]) -> Vec<&'static str> {
    fields
        .iter()
        .map(|f| f.name)
        .filter(|n| !n.starts_with('_'))
        .collect()
}

/// The layout of a field's type when it is a nested record: (name, fields).
pub fn nested(ty: &str) -> Option<(&'static str, &'static [FieldLayout])> {
    match ty {
        "ArmSample" => Some(("ArmSample", ArmSample::FIELDS)),
        "TelemetrySample" => Some(("TelemetrySample", TelemetrySample::FIELDS)),
        _ => None,
    }
}

/// The record's fields as a dict, nested records as dicts.
fn to_dict<'py>(
    py: Python<'py>,
    record: &'static str,
    fields: &'static [FieldLayout],
    b: &[u8],
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for f in fields.iter().filter(|f| !f.name.starts_with('_')) {
        match nested(f.ty) {
            Some((name, inner)) => d.set_item(
                f.name,
                to_dict(py, name, inner, &b[f.offset..f.offset + f.size])?,
            )?,
            None => d.set_item(f.name, field(py, record, fields, b, f.name)?)?,
        }
    }
    Ok(d)
}

/// A record's class: the generic attribute access, `dir`, equality, bytes and dict, and the
/// record's own methods (`$methods`), in one `#[pymethods]` block.
macro_rules! record_class {
    ($py_name:literal, $class:ident, $rust:ty, { $($methods:tt)* }) => {
        #[pyclass(module = "microgrip", name = $py_name, frozen)]
        #[derive(Clone)]
        pub struct $class(pub $rust);

        impl $class {
            fn get<'py>(&self, py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
                field(py, $py_name, <$rust>::FIELDS, self.0.as_bytes(), name)
            }
        }

        #[pymethods]
        impl $class {
            fn __getattr__<'py>(&self, py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
                self.get(py, name)
            }

            fn __dir__(&self) -> Vec<&'static str> {
                names(<$rust>::FIELDS)
            }

            fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
                other
                    .cast::<$class>()
                    .is_ok_and(|o| o.get().0.as_bytes() == self.0.as_bytes())
            }

            /// The record's bytes as they are in shared memory (`docs/wire.md`).
            fn to_bytes<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
                PyBytes::new(py, self.0.as_bytes())
            }

            /// Every field by name, nested records as dicts (the raw codes: see `to_dict` of
            /// `State` for names and units).
            fn fields<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
                to_dict(py, $py_name, <$rust>::FIELDS, self.0.as_bytes())
            }

            $($methods)*
        }
    };
}

record_class!("ArmSample", PyArmSample, ArmSample, {
    /// The names of the flags set (`limited_high`, `shaped`, ...: `docs/wire.md`).
    fn flag_names(&self) -> Vec<&'static str> {
        microgrip_client::status::flag_names(self.0.flags)
    }

    fn __repr__(&self) -> String {
        let a = &self.0;
        format!(
            "ArmSample(measured_um={}, setpoint_um={}, command_v={})",
            a.measured_um, a.setpoint_um, a.command_v
        )
    }
});

record_class!("TelemetrySample", PyTelemetrySample, TelemetrySample, {
    /// The latched fault as microgripd says it (`"stroke (left)"`), or None.
    fn fault(&self) -> Option<String> {
        self.0.fault().map(|f| f.to_string())
    }

    /// The mode's name (`"hac-lac"`).
    #[getter]
    fn mode_name(&self) -> String {
        mode_name(self.0.mode)
    }

    fn __repr__(&self) -> String {
        let t = &self.0;
        format!(
            "TelemetrySample(tick={}, mode={}, opening_um={})",
            t.tick,
            mode_name(t.mode),
            t.opening_um
        )
    }
});

record_class!("State", PyState, State, {
    /// The state as `gripctl status --json` prints it: names, units, flags as lists.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let text = serde_json::to_string(&microgrip_client::status::StatusJson::of(&self.0))
            .expect("the status serializes");
        py.import("json")?.call_method1("loads", (text,))
    }

    fn __repr__(&self) -> String {
        let t = &self.0.sample;
        format!(
            "State(tick={}, {}, mode={}, fault={}, opening_um={}, opening_setpoint_um={})",
            t.tick,
            microgrip_client::status::lifecycle(&self.0),
            mode_name(t.mode),
            t.fault().map_or("none".to_string(), |f| f.to_string()),
            t.opening_um,
            t.opening_setpoint_um
        )
    }
});

/// One field: (name, offset, size, Rust type).
type FieldRow = (&'static str, usize, usize, &'static str);
/// One record: (Rust name, iceoryx2 type name, size, fields).
type RecordRow = (&'static str, &'static str, usize, Vec<FieldRow>);

/// Every record of the wire contract, as `docs/wire.md` shows them.
#[pyfunction]
pub fn layout() -> Vec<RecordRow> {
    microgrip_client::wire::layout::all()
        .iter()
        .map(|r: &RecordLayout| {
            (
                r.rust_name,
                r.type_name,
                r.size,
                r.fields
                    .iter()
                    .map(|f| (f.name, f.offset, f.size, f.ty))
                    .collect(),
            )
        })
        .collect()
}
