//! One owner per card, and a conversion clock that fits the loop.
//!
//! Ownership: a controller (the daemon, `microgripd park`, `microgrip-design identify`) takes
//! an exclusive `flock` on the device's own descriptor for as long as it has the device open,
//! besides the driver's subdevice locks (`comedi_lock`, which the backend takes too). The
//! kernel drops both when the process ends, however it ends. A second controller is refused
//! with the owner's pid and name (from `/proc/locks`), instead of both writing the outputs
//! (issue #21: a second daemon, `park` and `identify` all drove a card a daemon held).
//!
//! The conversion clock: a card that converts on a clock of its own (the emulated card, or a
//! card running a timed acquisition) hands out its latest conversion at each read. At another
//! rate than the loop's, every sample is read many times (1 kHz: steps overshot by 13 %, with
//! no warning) or conversions are lost. A counter of conversions tells the rate; it is
//! measured at start and a mismatch refuses the configuration.

use super::OpenError;
use super::lib::Handle;
use crate::backend::Mismatch;
use microgrip_config::ConversionClockConfig;
use std::os::unix::fs::MetadataExt;
use std::time::{Duration, Instant};

/// How a card is opened: who owns it, and whether its conversion clock must fit the loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OpenOptions {
    pub ownership: Ownership,
    /// The daemon and identification need samples at the loop's rate; parking needs none.
    pub check_clock: bool,
}

impl OpenOptions {
    /// To control the gripper (the daemon, identification): taken for this process, its
    /// clock checked.
    pub const CONTROL: OpenOptions = OpenOptions {
        ownership: Ownership::Exclusive,
        check_clock: true,
    };

    /// To drive the outputs to 0 V (`microgripd park`), whatever the card's clock.
    pub fn park(force: bool) -> OpenOptions {
        OpenOptions {
            ownership: if force {
                Ownership::Force
            } else {
                Ownership::Exclusive
            },
            check_clock: false,
        }
    }
}

/// Whether opening a card takes it for this process.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ownership {
    /// The card's lock file and its subdevice locks; refused while another process holds
    /// them.
    Exclusive,
    /// Neither (`--force`): for a lock file held by a process that does not drive the card.
    /// The driver still refuses a second writer while the owner's subdevice locks live.
    Force,
}

/// The process holding an exclusive `flock` on the file behind `fd`: its pid and command
/// name, from `/proc/locks` (None when it cannot be told).
pub fn lock_holder(fd: libc::c_int) -> Option<(u32, String)> {
    let meta = std::fs::metadata(format!("/proc/self/fd/{fd}")).ok()?;
    // /proc/locks names the file as MAJOR:MINOR:INODE (hex, hex, decimal).
    let id = format!(
        "{:02x}:{:02x}:{}",
        libc::major(meta.dev()),
        libc::minor(meta.dev()),
        meta.ino()
    );
    let locks = std::fs::read_to_string("/proc/locks").ok()?;
    let pid: u32 = locks
        .lines()
        .map(|l| l.split_whitespace().collect::<Vec<_>>())
        .find(|f| f.len() >= 6 && f[1] == "FLOCK" && f[5] == id)
        .and_then(|f| f[4].parse().ok())?;
    let comm = std::fs::read_to_string(format!("/proc/{pid}/comm"))
        .map(|c| c.trim().to_string())
        .unwrap_or_else(|_| "?".into());
    Some((pid, comm))
}

/// Takes the device's exclusive `flock` for this open (held until the descriptor closes).
pub fn take(h: &Handle, device: &str) -> Result<(), OpenError> {
    let fd = h.fd();
    // SAFETY: fd is the open device's descriptor, valid while the device is open.
    if unsafe { libc::flock(fd, libc::LOCK_EX | libc::LOCK_NB) } == 0 {
        return Ok(());
    }
    let e = std::io::Error::last_os_error();
    if e.raw_os_error() != Some(libc::EWOULDBLOCK) {
        return Err(OpenError::Device {
            device: device.into(),
            source: std::io::Error::other(format!("cannot lock the device file: {e}")),
        });
    }
    Err(OpenError::Owned {
        device: device.into(),
        owner: lock_holder(fd),
    })
}

/// Conversions counted over windows of this length; the fastest window counts (a stall of the
/// card's process can only lose conversions).
const RATE_WINDOW: Duration = Duration::from_millis(40);
const RATE_WINDOWS: usize = 3;
/// The ratio of the measured rate to the loop's outside of which the card does not fit.
const RATE_TOLERANCE: (f64, f64) = (0.8, 1.25);

/// The card's conversion rate (Hz), measured on its counter: the fastest of a few windows.
pub fn conversion_rate_hz(h: &Handle, subdevice: u32, channel: u32) -> Result<f64, String> {
    let read = || {
        h.read_code(subdevice, channel).map_err(|e| {
            format!(
                "cannot read the conversion counter (subdevice {subdevice}, channel {channel}): {}",
                h.lib.error_text(e)
            )
        })
    };
    let mut best: f64 = 0.0;
    for _ in 0..RATE_WINDOWS {
        let (c0, t0) = (read()?, Instant::now());
        std::thread::sleep(RATE_WINDOW);
        let (c1, t1) = (read()?, Instant::now());
        best = best.max(c1.wrapping_sub(c0) as f64 / (t1 - t0).as_secs_f64());
    }
    Ok(best)
}

/// The check of the card's conversion clock against the loop's rate: what it is, or the
/// mismatch.
pub fn check_clock(
    h: &Handle,
    clock: ConversionClockConfig,
    loop_rate_hz: u32,
) -> Result<String, Mismatch> {
    let (subdevice, channel) = match clock {
        ConversionClockConfig::OnDemand => {
            return Ok("conversion clock: on demand (each read converts)".into());
        }
        ConversionClockConfig::Counter { subdevice, channel } => (subdevice, channel),
    };
    let field = "backend.Comedi.conversion_clock".to_string();
    let rate = conversion_rate_hz(h, subdevice, channel).map_err(|e| Mismatch {
        field: field.clone(),
        device_has: e,
        asked: format!("a conversion counter on subdevice {subdevice}, channel {channel}"),
    })?;
    let ratio = rate / loop_rate_hz as f64;
    if ratio < RATE_TOLERANCE.0 || ratio > RATE_TOLERANCE.1 {
        return Err(Mismatch {
            field,
            device_has: format!(
                "conversions at {rate:.0} Hz (counter: subdevice {subdevice}, channel {channel}): {}",
                if ratio < 1.0 {
                    format!(
                        "each conversion would be read {:.1} times",
                        1.0 / ratio.max(1e-9)
                    )
                } else {
                    format!("only one conversion in {ratio:.1} would be read, the others lost")
                }
            ),
            asked: format!(
                "the loop's {loop_rate_hz} Hz (loop.rate_hz): run the card at that rate, or the loop at the card's"
            ),
        });
    }
    Ok(format!(
        "conversion clock: {rate:.0} Hz measured on the counter (subdevice {subdevice}, channel {channel}), the loop's {loop_rate_hz} Hz"
    ))
}
