//! The raw excitation and response of identification and commissioning as MCAP (issue #20,
//! `microgrip-design identify|commission --save-raw FILE.mcap`): every tick a `Driver` ran,
//! with the voltage it applied and the deflection it measured, one channel per arm and phase
//! (`/design/left/hysteresis`, `/design/left/swept_sine`, `/design/right/steps`, ...), so a
//! fit can be checked or redone from what the arm went through.
//!
//! A driver keeps its phase's ticks in memory and hands them over when the phase ends (or the
//! driver is dropped): the writing (compression) happens outside the paced loop, never inside
//! a tick. The encoding is the recording's: ros2msg schema, CDR, zstd chunks with indexes
//! (docs/recording.md).

use std::collections::BTreeMap;
use std::sync::Mutex;

/// The schema of every `/design/...` channel.
pub const DESIGN_SAMPLE_SCHEMA: &str = "\
# One tick of a microgrip-design measurement: what the arm was driven with and what it measured.
uint64 tick
# The drive's clock (s from the driver's start): the real clock on a card, ticks on a simulation.
float64 time_s
# The piezo voltage applied this tick, after the arm's voltage and slew limits (V).
float64 command_v
# The deflection measured this tick (um); the last one again when `fresh` is false.
float64 measured_um
# A new conversion (false: none came this tick and the last was held, as the daemon does).
bool fresh
";
pub const DESIGN_SAMPLE_TYPE: &str = "microgrip_msgs/msg/DesignSample";

/// One tick of a drive.
#[derive(Clone, Copy, Debug)]
pub struct RawTick {
    pub tick: u64,
    /// The log time (ns): CLOCK_MONOTONIC of the tick's deadline on a real clock, the tick's
    /// time from the driver's start on a simulation.
    pub log_time_ns: u64,
    pub time_s: f64,
    pub command_v: f64,
    pub measured_um: f64,
    pub fresh: bool,
}

struct RawLog {
    w: mcap::Writer<std::io::BufWriter<std::fs::File>>,
    schema: u16,
    channels: BTreeMap<String, u16>,
    sequence: u32,
    messages: u64,
    path: std::path::PathBuf,
}

static LOG: Mutex<Option<RawLog>> = Mutex::new(None);

/// Whether `--save-raw` is on (drivers keep their ticks only then).
pub fn active() -> bool {
    LOG.lock().unwrap().is_some()
}

/// Starts the raw log at `path`.
pub fn start(path: &std::path::Path, what: &str) -> Result<(), String> {
    let fail = |e: mcap::McapError| format!("--save-raw {}: {e}", path.display());
    let file =
        std::fs::File::create(path).map_err(|e| format!("--save-raw {}: {e}", path.display()))?;
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_level(1)
        .profile("ros2")
        .library(format!("microgrip-design {}", env!("CARGO_PKG_VERSION")))
        .create(std::io::BufWriter::with_capacity(1 << 20, file))
        .map_err(fail)?;
    let schema = w
        .add_schema(
            DESIGN_SAMPLE_TYPE,
            "ros2msg",
            DESIGN_SAMPLE_SCHEMA.as_bytes(),
        )
        .map_err(fail)?;
    w.write_metadata(&mcap::records::Metadata {
        name: "microgrip-design".into(),
        metadata: BTreeMap::from([
            ("run".to_string(), what.to_string()),
            (
                "log_time".to_string(),
                "CLOCK_MONOTONIC of each tick's deadline on a real clock; the tick's time from the driver's start on a simulation (ns)".to_string(),
            ),
        ]),
    })
    .map_err(fail)?;
    *LOG.lock().unwrap() = Some(RawLog {
        w,
        schema,
        channels: BTreeMap::new(),
        sequence: 0,
        messages: 0,
        path: path.to_path_buf(),
    });
    Ok(())
}

/// Writes one phase's ticks on `/design/<arm>/<phase>` (nothing when the log is off).
pub fn write_phase(arm: &str, phase: &str, ticks: &[RawTick]) -> Result<(), String> {
    let mut guard = LOG.lock().unwrap();
    let Some(log) = guard.as_mut() else {
        return Ok(());
    };
    let fail = |e: mcap::McapError| format!("--save-raw: {e}");
    let topic = format!("/design/{arm}/{phase}");
    let channel = match log.channels.get(&topic) {
        Some(c) => *c,
        None => {
            let c = log
                .w
                .add_channel(log.schema, &topic, "cdr", &BTreeMap::new())
                .map_err(fail)?;
            log.channels.insert(topic, c);
            c
        }
    };
    let mut buf = Vec::with_capacity(48);
    for t in ticks {
        encode(&mut buf, t);
        log.sequence = log.sequence.wrapping_add(1);
        log.w
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: channel,
                    sequence: log.sequence,
                    log_time: t.log_time_ns,
                    publish_time: t.log_time_ns,
                },
                &buf,
            )
            .map_err(fail)?;
    }
    log.messages += ticks.len() as u64;
    Ok(())
}

/// Ends the log: its summary written; returns (path, messages).
pub fn finish() -> Result<Option<(std::path::PathBuf, u64)>, String> {
    let Some(mut log) = LOG.lock().unwrap().take() else {
        return Ok(None);
    };
    log.w
        .finish()
        .map_err(|e| format!("--save-raw {}: {e}", log.path.display()))?;
    Ok(Some((log.path, log.messages)))
}

/// Little-endian CDR of `DesignSample`: every field at its aligned offset from the end of
/// the 4-byte encapsulation header.
fn encode(buf: &mut Vec<u8>, t: &RawTick) {
    buf.clear();
    buf.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
    buf.extend_from_slice(&t.tick.to_le_bytes());
    buf.extend_from_slice(&t.time_s.to_le_bytes());
    buf.extend_from_slice(&t.command_v.to_le_bytes());
    buf.extend_from_slice(&t.measured_um.to_le_bytes());
    buf.push(t.fresh as u8);
}
