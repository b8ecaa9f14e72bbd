//! The card's registers in shared memory, between the card process (which converts) and the
//! host's driver stand-in (which reads conversions and writes outputs). Every field is an
//! atomic; the analog-input block is a seqlock so that both channels of one conversion are read
//! together; analog-output writes are logged with their time so the card applies each from the
//! moment it was written.
//!
//! The card process holds an exclusive `flock` on a file of its own beside the registers
//! (`<registers>.card`) while it runs: the host side tells a dead card (lock free) from a
//! stalled one (lock held, no new conversion). The registers file itself is the device's
//! descriptor on the host side, which a controller `flock`s to own the card, as it would a
//! real device node.
//!
//! A card process killed while it wrote the analog-input block leaves its sequence odd. The
//! next card process makes it even again when it starts (it holds the liveness lock, so no
//! writer is left), and a host's read waits for an odd sequence only a bounded number of
//! tries: a sequence that stays odd is a torn block ([`Torn`]), never a hang.
//!
//! The subdevice locks (`COMEDI_LOCK`) are kept here, one word per subdevice: the owner's
//! pid and the number of its open, as the kernel keeps the owning file. A lock whose owner
//! process is gone is free, as the kernel frees it when the file closes.

use super::{AI_CHANNELS, AO_CHANNELS};
use core::sync::atomic::{AtomicU32, AtomicU64, Ordering, fence};
use std::ffi::CString;
use std::io;

pub const MAGIC: u64 = u64::from_le_bytes(*b"MGCARD01");
pub const LAYOUT_VERSION: u32 = 3;
/// Subdevice locks kept (at least the board's subdevices).
pub const LOCKS: usize = 8;
/// Reads of an odd (being written) sequence before a read gives up (a few microseconds): a
/// card writes its block in well under a microsecond, so a sequence still odd after them is
/// a writer that died mid-write (or was preempted there: the read then misses one sample).
/// The read is in the control loop's tick, which it must not hold up.
pub const TORN_TRIES: u32 = 200;

/// An analog-input block that stayed mid-write for [`TORN_TRIES`] reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Torn;
/// Analog-output writes remembered per channel: 51 ms at 20 kHz, longer than the card
/// process catches up after a stall (20 ms), so that a card process the host kept from
/// running still applies every write made meanwhile at its time, as a real DAC would have.
/// With 16 (0.8 ms), a stall of a millisecond, common on a VM, replaced the loop's commands
/// of that time with the voltage from before it: the emulated arm moved less than commanded,
/// and closed-loop steps measured on the card came out up to 1.5x slower than predicted.
pub const AO_LOG: usize = 1024;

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
    /// Per subdevice: 0 free, else `pid << 32 | open number` of the owner.
    pub locks: [AtomicU64; LOCKS],
    /// Opens of the device so far (each gets the next number).
    pub opens: AtomicU32,
    pub _pad: AtomicU32,
}

/// Why a subdevice lock was refused: another live owner holds it (the kernel's EBUSY).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LockHeld {
    pub pid: u32,
}

/// True when process `pid` exists (another user's included: EPERM means it does).
fn process_exists(pid: u32) -> bool {
    // SAFETY: kill with signal 0 only checks for the process; pid is a plain integer.
    let r = unsafe { libc::kill(pid as libc::pid_t, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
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
    /// Card side: publishes the latest conversion of every analog input, after `periods`
    /// periods of the card's conversion clock (the conversion counter counts the clock's
    /// periods, as a counter on a card's convert clock does, whether or not a host read them;
    /// a card process that wakes late publishes only the latest of them).
    pub fn publish_ai(&self, time_ns: u64, volts: &[f64; AI_CHANNELS as usize], periods: u64) {
        let s = self.ai_seq.load(Ordering::Relaxed);
        self.ai_seq.store(s.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        for (slot, v) in self.ai_volts_bits.iter().zip(volts) {
            slot.store(v.to_bits(), Ordering::Relaxed);
        }
        self.ai_time_ns.store(time_ns, Ordering::Relaxed);
        self.conversions.fetch_add(periods, Ordering::Relaxed);
        self.ai_seq.store(s.wrapping_add(2), Ordering::Release);
    }

    /// Host side: the latest conversion of `chan` and its time. Lock-free; retries while the
    /// card is writing (a few hundred nanoseconds), at most [`TORN_TRIES`] times.
    #[inline]
    pub fn read_ai(&self, chan: u32) -> Result<(f64, u64), Torn> {
        for _ in 0..TORN_TRIES {
            let s1 = self.ai_seq.load(Ordering::Acquire);
            if s1 & 1 == 1 {
                core::hint::spin_loop();
                continue;
            }
            let v = self.ai_volts_bits[chan as usize].load(Ordering::Relaxed);
            let t = self.ai_time_ns.load(Ordering::Relaxed);
            fence(Ordering::Acquire);
            if self.ai_seq.load(Ordering::Relaxed) == s1 {
                return Ok((f64::from_bits(v), t));
            }
        }
        Err(Torn)
    }

    /// Card side, at start (holding the liveness lock, so no other writer exists): a sequence
    /// left odd by a card that died mid-write becomes even again. True if it was torn.
    pub fn heal_torn_sequence(&self) -> bool {
        let s = self.ai_seq.load(Ordering::Acquire);
        if s & 1 == 1 {
            self.ai_seq.store(s.wrapping_add(1), Ordering::Release);
            true
        } else {
            false
        }
    }

    /// Host side: a number for a new open of the device (its locks are kept under it).
    pub fn next_open(&self) -> u32 {
        self.opens.fetch_add(1, Ordering::AcqRel).wrapping_add(1)
    }

    /// The owner word of this process's open `open`.
    fn owner(open: u32) -> u64 {
        (std::process::id() as u64) << 32 | open as u64
    }

    /// Host side: `COMEDI_LOCK` of `subdevice` for open `open`. Refused while anyone holds it
    /// (the kernel refuses even its own file a second lock), unless its owner process is gone.
    pub fn lock_subdevice(&self, subdevice: usize, open: u32) -> Result<(), LockHeld> {
        let slot = &self.locks[subdevice];
        let me = Self::owner(open);
        loop {
            let held = slot.load(Ordering::Acquire);
            if held != 0 && process_exists((held >> 32) as u32) {
                return Err(LockHeld {
                    pid: (held >> 32) as u32,
                });
            }
            if slot
                .compare_exchange(held, me, Ordering::AcqRel, Ordering::Acquire)
                .is_ok()
            {
                return Ok(());
            }
        }
    }

    /// Host side: `COMEDI_UNLOCK`: releases a lock open `open` holds; another live owner's is
    /// refused (the kernel's EACCES).
    pub fn unlock_subdevice(&self, subdevice: usize, open: u32) -> Result<(), LockHeld> {
        let slot = &self.locks[subdevice];
        let me = Self::owner(open);
        match slot.compare_exchange(me, 0, Ordering::AcqRel, Ordering::Acquire) {
            Ok(_) | Err(0) => Ok(()),
            Err(held) if !process_exists((held >> 32) as u32) => Ok(()),
            Err(held) => Err(LockHeld {
                pid: (held >> 32) as u32,
            }),
        }
    }

    /// Host side: may open `open` use `subdevice`? Not while another live owner locks it.
    #[inline]
    pub fn may_use(&self, subdevice: usize, open: u32) -> Result<(), LockHeld> {
        let held = self
            .locks
            .get(subdevice)
            .map_or(0, |l| l.load(Ordering::Acquire));
        if held == 0 || held == Self::owner(open) {
            return Ok(());
        }
        let pid = (held >> 32) as u32;
        if process_exists(pid) {
            Err(LockHeld { pid })
        } else {
            Ok(())
        }
    }

    /// Host side, at close: every lock open `open` holds is released.
    pub fn release_locks(&self, open: u32) {
        let me = Self::owner(open);
        for slot in &self.locks {
            let _ = slot.compare_exchange(me, 0, Ordering::AcqRel, Ordering::Relaxed);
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
    /// `(number, time_ns, volts)`. Returns how many of them the log no longer held (older
    /// than [`AO_LOG`] writes, or overwritten while being read): writes lost.
    pub fn ao_writes_since(&self, chan: u32, from: u64, mut f: impl FnMut(u64, u64, f64)) -> u64 {
        let r = &self.ao[chan as usize];
        let head = r.head.load(Ordering::Acquire);
        let start = from.max(head.saturating_sub(AO_LOG as u64));
        let mut lost = start.saturating_sub(from);
        for n in start..head {
            let e = &r.log[(n as usize) % AO_LOG];
            let t = e.time_ns.load(Ordering::Relaxed);
            let v = e.volts_bits.load(Ordering::Relaxed);
            fence(Ordering::Acquire);
            if e.index.load(Ordering::Relaxed) == n + 1 {
                f(n + 1, t, f64::from_bits(v));
            } else {
                lost += 1;
            }
        }
        lost
    }
}

/// A mapping of a card's registers, with the file descriptor kept open, and the card's
/// liveness lock file.
pub struct CardMapping {
    fd: libc::c_int,
    alive_fd: libc::c_int,
    ptr: *mut CardShm,
}

/// The card process's liveness lock file beside the registers.
pub fn alive_path(device: &str) -> String {
    format!("{}.card", shm_path(device))
}

fn open_file(path: &str, create: bool) -> io::Result<libc::c_int> {
    let path = cpath(path)?;
    let flags = libc::O_RDWR | libc::O_CLOEXEC | if create { libc::O_CREAT } else { 0 };
    // SAFETY: `path` is a valid NUL-terminated string; open has no other precondition.
    let fd = unsafe { libc::open(path.as_ptr(), flags, 0o660 as libc::c_uint) };
    if fd < 0 {
        Err(io::Error::last_os_error())
    } else {
        Ok(fd)
    }
}

fn close_fd(fd: libc::c_int) {
    // SAFETY: fd is a descriptor we own and do not use after this.
    unsafe { libc::close(fd) };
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
    /// the file of `device`, takes the exclusive liveness lock and maps it. Fails with
    /// `WouldBlock` when another card process holds the lock.
    pub fn create(device: &str) -> io::Result<CardMapping> {
        let alive_fd = open_file(&alive_path(device), true)?;
        // SAFETY: alive_fd is a valid descriptor we own.
        if unsafe { libc::flock(alive_fd, libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let e = io::Error::last_os_error();
            close_fd(alive_fd);
            return Err(e);
        }
        let fd = match open_file(&shm_path(device), true) {
            Ok(fd) => fd,
            Err(e) => {
                close_fd(alive_fd);
                return Err(e);
            }
        };
        CardMapping::map(fd, alive_fd)
    }

    /// Host side: maps an existing card file. The descriptor is returned to callers that want
    /// to hand it out as the device's (so `fstat`, `flock` and `close` work on it).
    pub fn open(device: &str) -> io::Result<CardMapping> {
        CardMapping::open_paths(&shm_path(device), &alive_path(device))
    }

    /// Maps a card's registers and liveness files at these paths (a tool that reaches them
    /// from outside their mount namespace, through `/proc/<pid>/root`).
    pub fn open_paths(registers: &str, alive: &str) -> io::Result<CardMapping> {
        let fd = open_file(registers, false)?;
        let alive_fd = match open_file(alive, false) {
            Ok(a) => a,
            Err(e) => {
                close_fd(fd);
                return Err(e);
            }
        };
        let m = CardMapping::map(fd, alive_fd)?;
        let shm = m.shm();
        let layout = shm.layout.load(Ordering::Relaxed);
        if shm.magic.load(Ordering::Acquire) == MAGIC && layout != LAYOUT_VERSION {
            return Err(io::Error::new(
                io::ErrorKind::InvalidData,
                format!(
                    "{registers}: the card's registers are of layout {layout}, this library's of layout {LAYOUT_VERSION}: run a microgrip-card and an interposer library of the same build"
                ),
            ));
        }
        Ok(m)
    }

    fn map(fd: libc::c_int, alive_fd: libc::c_int) -> io::Result<CardMapping> {
        let size = core::mem::size_of::<CardShm>();
        let fail = |e: io::Error| {
            close_fd(fd);
            close_fd(alive_fd);
            Err(e)
        };
        // Grown to this layout's size when smaller (with zeros, which is a valid `CardShm`: all
        // atomics zero), never shrunk: shrinking the registers of a card process that maps a
        // larger layout would end it with SIGBUS (an old interposer library did that).
        // SAFETY: a zeroed stat is a valid buffer for fstat to fill.
        let mut st: libc::stat = unsafe { core::mem::zeroed() };
        // SAFETY: fd is a valid descriptor and `st` a writable stat buffer.
        if unsafe { libc::fstat(fd, &mut st) } != 0 {
            return fail(io::Error::last_os_error());
        }
        if (st.st_size as u64) < size as u64
            // SAFETY: fd is a valid descriptor; ftruncate only sets the file size.
            && unsafe { libc::ftruncate(fd, size as libc::off_t) } != 0
        {
            return fail(io::Error::last_os_error());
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
            return fail(io::Error::last_os_error());
        }
        Ok(CardMapping {
            fd,
            alive_fd,
            ptr: p.cast(),
        })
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
        // SAFETY: alive_fd is a valid descriptor we own.
        let r = unsafe { libc::flock(self.alive_fd, libc::LOCK_SH | libc::LOCK_NB) };
        if r == 0 {
            // SAFETY: as above; we release the shared lock we just took.
            unsafe { libc::flock(self.alive_fd, libc::LOCK_UN) };
            false
        } else {
            true
        }
    }
}

impl Drop for CardMapping {
    fn drop(&mut self) {
        // SAFETY: unmapping our own mapping of the same size (no reference into it outlives
        // `self`: the borrow checker ties them to `&self`); then each descriptor is closed
        // once.
        unsafe {
            libc::munmap(self.ptr.cast(), core::mem::size_of::<CardShm>());
        }
        close_fd(self.fd);
        close_fd(self.alive_fd);
    }
}
