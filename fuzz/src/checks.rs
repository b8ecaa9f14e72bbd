//! The properties the fuzz targets check, as plain functions: the targets call them on
//! libFuzzer's inputs, and `tests/fuzz_regressions.rs` (stable, in the main test run) calls them
//! on every seed and every saved crash under `fuzz/seeds/` and `fuzz/regressions/`, so that a
//! crash found once stays a test.

use microgrip_config::Config;
use microgrip_config::command::{CommandLimits, ValidCommand, validate};
use microgrip_wire::{
    Command, Lifecycle, Reply, State, TELEMETRY_BATCH, TelemetryBatch, TelemetrySample, mode_name,
    rt_flags,
};
use std::sync::OnceLock;

fn limits() -> &'static CommandLimits {
    static L: OnceLock<CommandLimits> = OnceLock::new();
    L.get_or_init(|| CommandLimits::from_spec(&Config::embedded_default()))
}

/// Command validation on raw `Command` bytes (zero-padded or cut to 48): a reason, or a
/// command the control thread can apply as is (finite, inside the stroke, a known mode, a
/// speed within the configured maximum).
pub fn command(data: &[u8]) {
    let mut bytes = [0u8; 48];
    let n = data.len().min(48);
    bytes[..n].copy_from_slice(&data[..n]);
    let c = Command::from_bytes(&bytes).expect("48 bytes");
    let p = limits();
    match validate(&c, p) {
        Err(rejection) => assert!(!rejection.to_string().is_empty()),
        Ok(ValidCommand::SetDeflections { um, speed_um_s, .. }) => {
            assert!(
                speed_um_s.is_finite() && (0.0..=p.max_speed_um_s).contains(&speed_um_s),
                "speed {speed_um_s}: {c:?}"
            );
            for (v, a) in um.iter().zip(&p.gripper.arms) {
                assert!(
                    (a.min_deflection_um..=a.max_deflection_um).contains(v),
                    "{v} um outside the stroke: {c:?}"
                );
            }
        }
        Ok(ValidCommand::SetMode(m)) => assert_eq!(m.code(), c.mode),
        Ok(ValidCommand::Stop) | Ok(ValidCommand::ClearFault) => {}
    }
}

/// Config parsing plus validation on arbitrary text: an error with a bounded message, or a
/// spec whose derived numbers are what the daemon relies on. Never a panic.
pub fn config(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Config::from_ron(text, "fuzz.ron") {
        Err(e) => {
            let m = e.to_string();
            assert!(m.len() < 4096, "an error message of {} bytes", m.len());
        }
        Ok(spec) => {
            assert!(spec.tick_s().is_finite() && spec.tick_s() > 0.0);
            assert!(spec.safety.stop_ramp_ticks > 0);
            for a in &spec.gripper.arms {
                assert!(a.min_deflection_um < a.max_deflection_um);
                assert!(a.limits.min_v < a.limits.max_v && a.limits.max_step_v > 0.0);
            }
        }
    }
}

fn describe(s: &TelemetrySample) -> String {
    format!(
        "{} {} {:?} {} {}",
        s.tick,
        mode_name(s.mode),
        s.fault().map(|f| f.to_string()),
        s.left.command_v,
        s.right.measured_um
    )
}

/// Wire decoding of state, replies and telemetry from arbitrary bytes (zero-padded to each
/// record's size), as a client reads shared memory: every code decodes to a value or to
/// "unknown", every accessor stays inside its record, and a client's text is produced.
pub fn wire(data: &[u8]) {
    let pad = |n: usize| {
        let mut v = data.to_vec();
        v.resize(n, 0);
        v
    };
    let s = State::from_bytes(&pad(size_of::<State>())).expect("a State's size");
    let _ = describe(&s.sample);
    let _ = Lifecycle::from_code(s.lifecycle).map(|l| l.name());
    let _ = rt_flags::names(s.rt_flags);
    let r = Reply::from_bytes(&pad(size_of::<Reply>())).expect("a Reply's size");
    if let Err(reason) = r.outcome() {
        assert!(!reason.to_string().is_empty());
    }
    let b = TelemetryBatch::from_bytes(&pad(size_of::<TelemetryBatch>()))
        .expect("a TelemetryBatch's size");
    let samples = b.samples();
    assert!(samples.len() <= TELEMETRY_BATCH);
    for t in samples {
        let _ = describe(t);
    }
    // Any other length is refused (the size follows the wire version: 312 bytes at v5).
    if data.len() != size_of::<State>() {
        assert!(State::from_bytes(data).is_none());
    }
}
