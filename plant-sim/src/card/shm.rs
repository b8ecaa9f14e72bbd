//! The card's registers in shared memory, between the card process (which converts) and the
//! host's driver stand-in (which reads conversions and writes outputs). Every field is an
//! atomic; the analog-input block is a seqlock so that both channels of one conversion are read
//! together; analog-output writes are logged with their time so the card applies each from the
//! moment it was written.
//!
//! The card process holds an exclusive `flock` on the file while it runs: the host side tells a
//! dead card (lock free) from a stalled one (lock held, no new conversion).

use super::{AI_CHANNELS, AO_CHANNELS};
use core::sync::atomic::{AtomicU32, AtomicU64, Ordering, fence};
use std::ffi::CString;
use std::io;

pub const MAGIC: u64 = u64::from_le_bytes(*b"MGCARD01");
pub const LAYOUT_VERSION: u32 = 1;
/// Analog-output writes remembered per channel (the card reads them at least every period).
pub const AO_LOG: usize = 16;

#[repr(C)]
pub struct AoWrite {
    /// The write's number plus one (0: never written), set last.
    pub index: AtomicU64,
    pub time_ns: AtomicU64,
    pub volts_bits: AtomicU64,
}

#[repr(C)]
pub struct AoRegister {
    /// Writes so far.
    pub head: AtomicU64,
    /// The last code written (read-back of an analog output).
    pub last_code: AtomicU32,
    pub _pad: AtomicU32,
    pub log: [AoWrite; AO_LOG],
}

#[repr(C)]
pub struct CardShm {
    pub magic: AtomicU64,
    pub layout: AtomicU32,
    /// Incremented by each start of the card process.
    pub generation: AtomicU32,
    pub pid: AtomicU32,
    pub rate_hz: AtomicU32,
    /// Seqlock of the analog-input block: odd while the card writes it.
    pub ai_seq: AtomicU64,
    /// CLOCK_MONOTONIC of the latest conversion (ns).
    pub ai_time_ns: AtomicU64,
    pub conversions: AtomicU64,
    pub ai_volts_bits: [AtomicU64; AI_CHANNELS as usize],
    pub ao: [AoRegister; AO_CHANNELS as usize],
}

/// The shared-memory file of an emulated device path: `/dev/shm/microgrip-card` followed by
/// the path with `/` replaced by `_` (`/dev/comedi0` -> `/dev/shm/microgrip-card_dev_comedi0`).
pub fn shm_path(device: &str) -> String {
    format!("/dev/shm/microgrip-card{}", device.replace('/', "_"))
}

pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer; CLOCK_MONOTONIC is
    // always available on Linux, so it cannot fail.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

impl CardShm {
    /// Card side: publishes one conversion of every analog input.
    pub fn publish_ai(&self, time_ns: u64, volts: &[f64; AI_CHANNELS as usize]) {
        let s = self.ai_seq.load(Ordering::Relaxed);
        self.ai_seq.store(s.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        for (slot, v) in self.ai_volts_bits.iter().zip(volts) {
            slot.store(v.to_bits(), Ordering::Relaxed);
        }
        self.ai_time_ns.store(time_ns, Ordering::Relaxed);
        self.conversions.fetch_add(1, Ordering::Relaxed);
        self.ai_seq.store(s.wrapping_add(2), Ordering::Release);
    }

    /// Host side: the latest conversion of `chan` and its time. Lock-free; retries only while
    /// the card is writing (a few hundred nanoseconds).
    #[inline]
    pub fn read_ai(&self, chan: u32) -> (f64, u64) {
        loop {
            let s1 = self.ai_seq.load(Ordering::Acquire);
            if s1 & 1 == 1 {
                core::hint::spin_loop();
                continue;
            }
            let v = self.ai_volts_bits[chan as usize].load(Ordering::Relaxed);
            let t = self.ai_time_ns.load(Ordering::Relaxed);
            fence(Ordering::Acquire);
            if self.ai_seq.load(Ordering::Relaxed) == s1 {
                return (f64::from_bits(v), t);
            }
        }
    }

    /// Host side: an analog-output write of `volts` (code `code`) at `time_ns`.
    #[inline]
    pub fn write_ao(&self, chan: u32, volts: f64, code: u32, time_ns: u64) {
        let r = &self.ao[chan as usize];
        let h = r.head.load(Ordering::Relaxed);
        let e = &r.log[(h as usize) % AO_LOG];
        e.index.store(0, Ordering::Relaxed);
        fence(Ordering::Release);
        e.time_ns.store(time_ns, Ordering::Relaxed);
        e.volts_bits.store(volts.to_bits(), Ordering::Relaxed);
        e.index.store(h + 1, Ordering::Release);
        r.last_code.store(code, Ordering::Relaxed);
        r.head.store(h + 1, Ordering::Release);
    }

    /// Card side: the writes of `chan` after write number `from` (oldest first), as
    /// `(number, time_ns, volts)`; writes older than the log are skipped.
    pub fn ao_writes_since(&self, chan: u32, from: u64, mut f: impl FnMut(u64, u64, f64)) {
        let r = &self.ao[chan as usize];
        let head = r.head.load(Ordering::Acquire);
        let start = from.max(head.saturating_sub(AO_LOG as u64));
        for n in start..head {
            let e = &r.log[(n as usize) % AO_LOG];
            let t = e.time_ns.load(Ordering::Relaxed);
            let v = e.volts_bits.load(Ordering::Relaxed);
            fence(Ordering::Acquire);
            if e.index.load(Ordering::Relaxed) == n + 1 {
                f(n + 1, t, f64::from_bits(v));
            }
        }
    }
}

/// A mapping of a card's registers, with the file descriptor kept open.
pub struct CardMapping {
    fd: libc::c_int,
    ptr: *mut CardShm,
}

// SAFETY: the mapping is shared memory made only of atomics; any thread may use it.
unsafe impl Send for CardMapping {}
// SAFETY: as above: every access goes through atomics.
unsafe impl Sync for CardMapping {}

fn cpath(p: &str) -> io::Result<CString> {
    CString::new(p).map_err(|_| io::Error::from(io::ErrorKind::InvalidInput))
}

impl CardMapping {
    /// Card side: creates (or reuses, so that hosts mapping it keep working across a restart)
    /// the file of `device`, takes its exclusive lock and maps it. Fails with `WouldBlock`
    /// when another card process holds the lock.
    pub fn create(device: &str) -> io::Result<CardMapping> {
        let path = cpath(&shm_path(device))?;
        // SAFETY: `path` is a valid NUL-terminated string; open has no other precondition.
        let fd = unsafe {
            libc::open(
                path.as_ptr(),
                libc::O_RDWR | libc::O_CREAT | libc::O_CLOEXEC,
                0o660 as libc::c_uint,
            )
        };
        if fd < 0 {
            return Err(io::Error::last_os_error());
        }
        let m = CardMapping::map(fd)?;
        // SAFETY: fd is a valid descriptor we own.
        if unsafe { libc::flock(fd, libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(m)
    }

    /// Host side: maps an existing card file. The descriptor is returned to callers that want
    /// to hand it out as the device's (so `fstat` and `close` work on it).
    pub fn open(device: &str) -> io::Result<CardMapping> {
        let path = cpath(&shm_path(device))?;
        // SAFETY: as in `create`.
        let fd = unsafe { libc::open(path.as_ptr(), libc::O_RDWR | libc::O_CLOEXEC) };
        if fd < 0 {
            return Err(io::Error::last_os_error());
        }
        CardMapping::map(fd)
    }

    fn map(fd: libc::c_int) -> io::Result<CardMapping> {
        let size = core::mem::size_of::<CardShm>();
        // SAFETY: fd is a valid descriptor; ftruncate only sets the file size (growing it with
        // zeros, which is a valid `CardShm`: all atomics zero).
        if unsafe { libc::ftruncate(fd, size as libc::off_t) } != 0 {
            let e = io::Error::last_os_error();
            // SAFETY: fd is ours and not used after this.
            unsafe { libc::close(fd) };
            return Err(e);
        }
        // SAFETY: a fresh shared mapping of `size` bytes of our file; the kernel picks the
        // address. The result is checked against MAP_FAILED before use.
        let p = unsafe {
            libc::mmap(
                core::ptr::null_mut(),
                size,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                fd,
                0,
            )
        };
        if p == libc::MAP_FAILED {
            let e = io::Error::last_os_error();
            // SAFETY: as above.
            unsafe { libc::close(fd) };
            return Err(e);
        }
        Ok(CardMapping { fd, ptr: p.cast() })
    }

    pub fn fd(&self) -> libc::c_int {
        self.fd
    }

    pub fn shm(&self) -> &CardShm {
        // SAFETY: `ptr` is a live mapping of at least size_of::<CardShm>() bytes, page aligned,
        // and `CardShm` is made only of atomics, for which any bit pattern is valid and shared
        // access from several processes is sound.
        unsafe { &*self.ptr }
    }

    /// Host side: true while a card process holds the file's lock (alive, perhaps stalled).
    /// One `flock` system call; used only when conversions stopped arriving.
    pub fn card_alive(&self) -> bool {
        // SAFETY: fd is a valid descriptor we own.
        let r = unsafe { libc::flock(self.fd, libc::LOCK_SH | libc::LOCK_NB) };
        if r == 0 {
            // SAFETY: as above; we release the shared lock we just took.
            unsafe { libc::flock(self.fd, libc::LOCK_UN) };
            false
        } else {
            true
        }
    }

    /// Releases the mapping but keeps the descriptor (the caller closes it).
    pub fn into_fd(self) -> libc::c_int {
        let fd = self.fd;
        // SAFETY: unmapping our own mapping of the same size; no reference into it outlives
        // `self` (the borrow checker ties them to `&self`).
        unsafe { libc::munmap(self.ptr.cast(), core::mem::size_of::<CardShm>()) };
        core::mem::forget(self);
        fd
    }
}

impl Drop for CardMapping {
    fn drop(&mut self) {
        // SAFETY: as in `into_fd`; then the descriptor is closed once.
        unsafe {
            libc::munmap(self.ptr.cast(), core::mem::size_of::<CardShm>());
            libc::close(self.fd);
        }
    }
}
