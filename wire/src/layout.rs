//! Record layouts as data: the single description from which `docs/wire.md` is generated and
//! through which the Python module reads the records (python/src/records.rs).

/// One field of a record.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FieldLayout {
    pub name: &'static str,
    /// Byte offset from the start of the record.
    pub offset: usize,
    pub size: usize,
    /// The Rust type as written in the source (`u64`, `f64`, `[u8; 2]`, `ArmSample`, ...).
    pub ty: &'static str,
}

/// A record type of the wire contract.
pub trait WireRecord {
    /// The iceoryx2 type name (identical in every language).
    const TYPE_NAME: &'static str;
    const SIZE: usize;
    const ALIGN: usize;
    const FIELDS: &'static [FieldLayout];
}

/// One record's description.
#[derive(Clone, Copy, Debug)]
pub struct RecordLayout {
    pub rust_name: &'static str,
    pub type_name: &'static str,
    pub size: usize,
    pub align: usize,
    pub fields: &'static [FieldLayout],
}

impl RecordLayout {
    pub fn of<T: WireRecord>(rust_name: &'static str) -> RecordLayout {
        RecordLayout {
            rust_name,
            type_name: T::TYPE_NAME,
            size: T::SIZE,
            align: T::ALIGN,
            fields: T::FIELDS,
        }
    }
}

/// Every record of the contract, in dependency order.
#[cfg(feature = "std")]
pub fn all() -> Vec<RecordLayout> {
    use crate::records::*;
    vec![
        RecordLayout::of::<ArmSample>("ArmSample"),
        RecordLayout::of::<TelemetrySample>("TelemetrySample"),
        RecordLayout::of::<TelemetryBatch>("TelemetryBatch"),
        RecordLayout::of::<State>("State"),
        RecordLayout::of::<Command>("Command"),
        RecordLayout::of::<Reply>("Reply"),
    ]
}

#[cfg(feature = "std")]
/// The Markdown of `docs/wire.md` (generated; `cargo run -p microgrip-wire --example wire_doc`
/// rewrites the file, and a test fails when it is out of date).
pub fn markdown() -> String {
    use crate::vocab::*;
    let mut s = String::new();
    s.push_str("# The wire contract (generated)\n\n");
    s.push_str("Generated from `wire/src/records.rs` and `wire/src/vocab.rs` by\n");
    s.push_str("`cargo run -p microgrip-wire --example wire_doc > docs/wire.md`; the test\n");
    s.push_str("`wire/tests/layout_doc.rs` fails when this file and the code disagree.\n\n");
    s.push_str(&format!(
        "Wire version: **{}**, published by the daemon as the service attribute `{}` of every\n",
        crate::WIRE_VERSION,
        crate::WIRE_VERSION_KEY
    ));
    s.push_str("service; a client of another version is refused with both versions named.\n\n");
    s.push_str(
        "All integers are little-endian (x86_64, aarch64), `f64` is IEEE 754 binary64, every\n",
    );
    s.push_str(
        "record is `#[repr(C)]` with explicit padding fields (`_pad*`, always zero) and no\n",
    );
    s.push_str("implicit padding. Offsets and sizes are in bytes.\n\n");
    for r in all() {
        s.push_str(&format!(
            "## `{}` (type name `{}`, size {}, alignment {})\n\n",
            r.rust_name, r.type_name, r.size, r.align
        ));
        s.push_str("| field | offset | size | type |\n| --- | ---: | ---: | --- |\n");
        for f in r.fields {
            s.push_str(&format!(
                "| `{}` | {} | {} | `{}` |\n",
                f.name, f.offset, f.size, f.ty
            ));
        }
        s.push('\n');
    }
    s.push_str("## Codes\n\n");
    s.push_str("| mode | code |\n| --- | ---: |\n");
    for m in Mode::ALL {
        s.push_str(&format!("| `{}` | {} |\n", m.name(), m.code()));
    }
    s.push_str("\n| command kind | code |\n| --- | ---: |\n");
    for k in CommandKind::ALL {
        s.push_str(&format!("| `{:?}` | {} |\n", k, k.code()));
    }
    s.push_str("\n| shaping | code |\n| --- | ---: |\n");
    for k in Shaping::ALL {
        s.push_str(&format!("| `{}` | {} |\n", k.name(), k.code()));
    }
    s.push_str("\n| fault (`fault_code`; 0 = none) | code |\n| --- | ---: |\n");
    for f in FaultCode::KNOWN {
        s.push_str(&format!("| `{}` | {} |\n", f.name(), f.code()));
    }
    s.push_str("\n`fault_arm`: 0 none or both, 1 left, 2 right. `fault_detail`: the errno of `io-read` and `io-write`, else 0.\n");
    s.push_str("\n| rejection reason (`Reply::reason`; 0 = accepted) | code |\n| --- | ---: |\n");
    for r in Reason::KNOWN {
        s.push_str(&format!("| `{}` | {} |\n", r.name(), r.code()));
    }
    s.push_str("\n| real-time flag (`State::rt_flags`) | bit value |\n| --- | ---: |\n");
    for (b, n) in rt_flags::NAMES {
        s.push_str(&format!("| `{n}` | {b} |\n"));
    }
    s.push_str(
        "\n| required real-time flag (`rt_flags::REQUIRED`: `State::realtime` is 1 when all are set) | bit value |\n| --- | ---: |\n",
    );
    for (b, n) in rt_flags::NAMES {
        if rt_flags::REQUIRED & b != 0 {
            s.push_str(&format!("| `{n}` | {b} |\n"));
        }
    }
    s.push_str("\n| arm flag (`ArmSample::flags`) | bit value |\n| --- | ---: |\n");
    for (b, n) in arm_flags::NAMES {
        s.push_str(&format!("| `{n}` | {b} |\n"));
    }
    s.push_str("\n| lifecycle (`State::lifecycle`) | code |\n| --- | ---: |\n");
    for l in [Lifecycle::Running, Lifecycle::Stopping] {
        s.push_str(&format!("| `{}` | {} |\n", l.name(), l as u8));
    }
    s.push_str("\nA code this build does not know is shown as unknown (e.g. `unknown fault 17`), never as another meaning.\n");
    s
}

/// Types for which every bit pattern is a valid value and which have no padding: fixed-width
/// integers, `f64`, arrays of them, and the records (whose fields are all `Plain`, checked by
/// `wire_record!`). A `Plain` value can be read from any bytes of its size.
///
/// # Safety
/// Implement only for types that satisfy both properties.
pub unsafe trait Plain: Copy + 'static {}

// SAFETY: fixed-width integers and IEEE floats have no invalid bit patterns and no padding.
unsafe impl Plain for u8 {}
// SAFETY: as above.
unsafe impl Plain for u16 {}
// SAFETY: as above.
unsafe impl Plain for u32 {}
// SAFETY: as above.
unsafe impl Plain for u64 {}
// SAFETY: as above.
unsafe impl Plain for i32 {}
// SAFETY: as above.
unsafe impl Plain for f64 {}
// SAFETY: an array of Plain elements has no padding between them and no invalid value.
unsafe impl<T: Plain, const N: usize> Plain for [T; N] {}

/// Compile-time proof that a field type is [`Plain`] (used by `wire_record!`).
pub const fn assert_plain<T: Plain>() {}
