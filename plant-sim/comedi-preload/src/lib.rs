//! A stand-in for the Comedi kernel driver, loaded with `LD_PRELOAD`: it answers `open`,
//! `ioctl` and `close` for the device paths named in `MICROGRIP_CARD_DEVICE` (colon-separated)
//! and forwards every other call to libc. The unmodified libcomedi (and its tools, such as
//! `comedi_board_info`) then drives the emulated board of `microgrip-card` through the kernel
//! interface: device, subdevice, channel and range information, and instruction lists.
//!
//! The device's descriptor is a real one (the card's shared-memory file), so `fstat`, `flock`
//! and `close` work on it. Conversions come from the card process; when they stop, a read first
//! returns the last conversion, then fails: with `ENODEV` once the card process is gone (its
//! liveness lock is free), with `ETIMEDOUT` when it is alive but stalled for longer than
//! `MICROGRIP_CARD_STALL_MS` (default 50 ms), with `EAGAIN` when the conversion block stays
//! torn (a card killed mid-write, which the next card start heals). The instruction path
//! allocates nothing.
//!
//! Subdevice locks behave as the kernel's: `COMEDI_LOCK` of a subdevice anyone holds is
//! `EBUSY`; an instruction or `COMEDI_UNLOCK` on a subdevice another open holds is `EACCES`;
//! closing the device (or the owner's death) releases them.

use core::ffi::{c_char, c_int, c_uint, c_ulong, c_void};
use core::sync::atomic::{AtomicI32, AtomicPtr, Ordering};
use microgrip_comedi_abi::*;
use microgrip_plant_sim::card::board::{self, SUBDEVICES};
use microgrip_plant_sim::card::shm::{CardMapping, MAGIC, now_ns};
use microgrip_plant_sim::card::{AI_CHANNELS, AO_CHANNELS};
use std::ffi::CStr;
use std::sync::OnceLock;

type OpenFn = unsafe extern "C" fn(*const c_char, c_int, c_uint) -> c_int;
type CloseFn = unsafe extern "C" fn(c_int) -> c_int;
type IoctlFn = unsafe extern "C" fn(c_int, c_ulong, *mut c_void) -> c_int;

/// The next definition of `name` after this library (libc's).
fn next_symbol(name: &CStr) -> *mut c_void {
    // SAFETY: dlsym with RTLD_NEXT and a valid C string has no other precondition.
    unsafe { libc::dlsym(libc::RTLD_NEXT, name.as_ptr()) }
}

struct Real {
    open: OpenFn,
    open64: OpenFn,
    close: CloseFn,
    ioctl: IoctlFn,
}

fn real() -> &'static Real {
    static REAL: OnceLock<Real> = OnceLock::new();
    REAL.get_or_init(|| {
        let f = |n: &CStr| {
            let p = next_symbol(n);
            assert!(!p.is_null(), "microgrip-comedi-preload: libc has no {n:?}");
            p
        };
        // SAFETY: these are libc's `open`, `open64`, `close` and `ioctl`; on x86_64 and aarch64
        // the variadic third argument is passed exactly like a fixed one, so the fixed
        // signatures below call them correctly.
        unsafe {
            Real {
                open: core::mem::transmute::<*mut c_void, OpenFn>(f(c"open")),
                open64: core::mem::transmute::<*mut c_void, OpenFn>(f(c"open64")),
                close: core::mem::transmute::<*mut c_void, CloseFn>(f(c"close")),
                ioctl: core::mem::transmute::<*mut c_void, IoctlFn>(f(c"ioctl")),
            }
        }
    })
}

/// The emulated device paths, from `MICROGRIP_CARD_DEVICE`.
fn devices() -> &'static [String] {
    static D: OnceLock<Vec<String>> = OnceLock::new();
    D.get_or_init(|| {
        std::env::var("MICROGRIP_CARD_DEVICE")
            .unwrap_or_default()
            .split(':')
            .filter(|s| !s.is_empty())
            .map(str::to_string)
            .collect()
    })
}

fn stall_ns() -> u64 {
    static S: OnceLock<u64> = OnceLock::new();
    *S.get_or_init(|| {
        std::env::var("MICROGRIP_CARD_STALL_MS")
            .ok()
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or(50)
            * 1_000_000
    })
}

const SLOTS: usize = 8;

/// Open emulated devices: the descriptor, the mapping behind it, and the open's number
/// (its subdevice locks are kept under it, as the kernel keeps them under the file).
struct Slot {
    fd: AtomicI32,
    map: AtomicPtr<CardMapping>,
    open: core::sync::atomic::AtomicU32,
}

static OPEN: [Slot; SLOTS] = [const {
    Slot {
        fd: AtomicI32::new(-1),
        map: AtomicPtr::new(core::ptr::null_mut()),
        open: core::sync::atomic::AtomicU32::new(0),
    }
}; SLOTS];

fn slot_of(fd: c_int) -> Option<&'static Slot> {
    if fd < 0 {
        return None;
    }
    OPEN.iter().find(|s| s.fd.load(Ordering::Acquire) == fd)
}

fn set_errno(e: c_int) -> c_int {
    // SAFETY: __errno_location returns this thread's errno slot.
    unsafe { *libc::__errno_location() = e };
    -1
}

fn open_emulated(path: &CStr) -> Option<c_int> {
    let p = path.to_str().ok()?;
    if !devices().iter().any(|d| d == p) {
        return None;
    }
    // No card has ever run for this device: like a device node without a driver. Any other
    // failure (a card of another user: EACCES) is said as it is.
    let m = match CardMapping::open(p) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Some(set_errno(libc::ENODEV));
        }
        // A card of another build: its registers cannot be read with this layout.
        Err(e) if e.kind() == std::io::ErrorKind::InvalidData => {
            eprintln!("microgrip-comedi-preload: {e}");
            return Some(set_errno(libc::ENODEV));
        }
        Err(e) => return Some(set_errno(e.raw_os_error().unwrap_or(libc::EIO))),
    };
    let fd = m.fd();
    let open = m.shm().next_open();
    let boxed = Box::into_raw(Box::new(m));
    for s in &OPEN {
        if s.fd
            .compare_exchange(-1, -2, Ordering::AcqRel, Ordering::Acquire)
            .is_ok()
        {
            s.open.store(open, Ordering::Release);
            s.map.store(boxed, Ordering::Release);
            s.fd.store(fd, Ordering::Release);
            return Some(fd);
        }
    }
    // SAFETY: `boxed` came from Box::into_raw above and was not shared.
    drop(unsafe { Box::from_raw(boxed) });
    Some(set_errno(libc::EMFILE))
}

/// # Safety
/// As libc's `open`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn open(path: *const c_char, flags: c_int, mode: c_uint) -> c_int {
    if !path.is_null() {
        // SAFETY: the caller passes a NUL-terminated path, as for open(2).
        if let Some(fd) = open_emulated(unsafe { CStr::from_ptr(path) }) {
            return fd;
        }
    }
    // SAFETY: forwarding the caller's arguments to libc's open.
    unsafe { (real().open)(path, flags, mode) }
}

/// # Safety
/// As libc's `open64`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn open64(path: *const c_char, flags: c_int, mode: c_uint) -> c_int {
    if !path.is_null() {
        // SAFETY: as in `open`.
        if let Some(fd) = open_emulated(unsafe { CStr::from_ptr(path) }) {
            return fd;
        }
    }
    // SAFETY: forwarding the caller's arguments to libc's open64.
    unsafe { (real().open64)(path, flags, mode) }
}

/// # Safety
/// As libc's `close`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn close(fd: c_int) -> c_int {
    if let Some(s) = slot_of(fd) {
        let m = s.map.swap(core::ptr::null_mut(), Ordering::AcqRel);
        s.fd.store(-1, Ordering::Release);
        if !m.is_null() {
            // SAFETY: `m` is the slot's live mapping (taken out of the slot just now).
            unsafe { &*m }
                .shm()
                .release_locks(s.open.load(Ordering::Acquire));
            // SAFETY: `m` came from Box::into_raw in open_emulated and was taken out of the
            // slot exactly once (swap); dropping it unmaps and closes the descriptor, through
            // this hook, which now forwards it (the slot is free).
            drop(unsafe { Box::from_raw(m) });
        }
        return 0;
    }
    // SAFETY: forwarding to libc's close.
    unsafe { (real().close)(fd) }
}

/// # Safety
/// As libc's `ioctl`; for an emulated device, `arg` points to the structure the request's
/// number says (as the kernel requires).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ioctl(fd: c_int, request: c_ulong, arg: *mut c_void) -> c_int {
    let Some(s) = slot_of(fd) else {
        // SAFETY: forwarding to libc's ioctl.
        return unsafe { (real().ioctl)(fd, request, arg) };
    };
    let m = s.map.load(Ordering::Acquire);
    if m.is_null()
        || arg.is_null()
            && !matches!(
                request as u32,
                COMEDI_LOCK | COMEDI_UNLOCK | COMEDI_CANCEL | COMEDI_POLL
            )
    {
        return set_errno(libc::EFAULT);
    }
    // SAFETY: the slot's mapping lives until close(fd) removes it.
    let card = unsafe { &*m };
    let open = s.open.load(Ordering::Acquire);
    // SAFETY: the request number names the structure behind `arg` (the caller's contract).
    match unsafe { handle(card, open, request as u32, arg) } {
        Ok(n) => n,
        Err(e) => set_errno(e),
    }
}

fn copy_name(dst: &mut [c_char; COMEDI_NAMELEN], s: &str) {
    for (d, b) in dst.iter_mut().zip(s.bytes().chain(core::iter::repeat(0))) {
        *d = b as c_char;
    }
    dst[COMEDI_NAMELEN - 1] = 0;
}

/// `COMEDI_LOCK` / `COMEDI_UNLOCK` of the subdevice numbered by `arg` (the kernel interface
/// passes the number itself), for open `open`.
fn lock(card: &CardMapping, open: u32, request: u32, arg: *mut c_void) -> Result<c_int, c_int> {
    let sub = arg as usize;
    if sub >= SUBDEVICES.len() {
        return Err(libc::EINVAL);
    }
    let shm = card.shm();
    match request {
        COMEDI_LOCK => shm.lock_subdevice(sub, open).map_err(|_| libc::EBUSY)?,
        _ => shm.unlock_subdevice(sub, open).map_err(|_| libc::EACCES)?,
    }
    Ok(0)
}

/// # Safety
/// `arg` points to the structure `request` names.
unsafe fn handle(
    card: &CardMapping,
    open: u32,
    request: u32,
    arg: *mut c_void,
) -> Result<c_int, c_int> {
    match request {
        COMEDI_DEVINFO => {
            let mut d = ComediDevinfo {
                version_code: board::VERSION_CODE,
                n_subdevs: SUBDEVICES.len() as u32,
                driver_name: [0; COMEDI_NAMELEN],
                board_name: [0; COMEDI_NAMELEN],
                read_subdevice: -1,
                write_subdevice: -1,
                unused: [0; 30],
            };
            copy_name(&mut d.driver_name, board::DRIVER_NAME);
            copy_name(&mut d.board_name, board::BOARD_NAME);
            // SAFETY: `arg` points to a comedi_devinfo (the caller's contract).
            unsafe { arg.cast::<ComediDevinfo>().write(d) };
            Ok(0)
        }
        COMEDI_SUBDINFO => {
            let out = arg.cast::<ComediSubdinfo>();
            for (i, s) in SUBDEVICES.iter().enumerate() {
                let info = ComediSubdinfo {
                    type_: s.type_,
                    n_chan: s.n_chan,
                    subd_flags: s.flags,
                    maxdata: s.maxdata,
                    range_type: board::range_type(i as u32),
                    len_chanlist: s.n_chan.max(1),
                    insn_bits_support: s.insn_bits,
                    ..ComediSubdinfo::default()
                };
                // SAFETY: the kernel interface passes an array of n_subdevs entries.
                unsafe { out.add(i).write(info) };
            }
            Ok(0)
        }
        COMEDI_CHANINFO => {
            // SAFETY: `arg` points to a comedi_chaninfo.
            let ci = unsafe { &*arg.cast::<ComediChaninfo>() };
            let s = SUBDEVICES.get(ci.subdev as usize).ok_or(libc::EINVAL)?;
            for c in 0..s.n_chan as usize {
                // SAFETY: each non-NULL list has n_chan entries (the caller's contract).
                unsafe {
                    if !ci.maxdata_list.is_null() {
                        ci.maxdata_list.add(c).write(s.maxdata);
                    }
                    if !ci.flaglist.is_null() {
                        ci.flaglist.add(c).write(s.flags);
                    }
                    if !ci.rangelist.is_null() {
                        ci.rangelist.add(c).write(board::range_type(ci.subdev));
                    }
                }
            }
            Ok(0)
        }
        COMEDI_RANGEINFO => {
            // SAFETY: `arg` points to a comedi_rangeinfo.
            let ri = unsafe { &*arg.cast::<ComediRangeinfo>() };
            let table = board::ranges_of(ri.range_type).ok_or(libc::EINVAL)?;
            let out = ri.range_ptr.cast::<ComediKrange>();
            if out.is_null() {
                return Err(libc::EFAULT);
            }
            for (i, r) in table.iter().enumerate() {
                // SAFETY: range_ptr has RANGE_LENGTH(range_type) entries.
                unsafe { out.add(i).write(r.krange()) };
            }
            Ok(0)
        }
        COMEDI_INSNLIST => {
            // SAFETY: `arg` points to a comedi_insnlist.
            let il = unsafe { &*arg.cast::<ComediInsnlist>() };
            for i in 0..il.n_insns as usize {
                // SAFETY: insns has n_insns entries.
                let insn = unsafe { &*il.insns.add(i) };
                // SAFETY: the instruction's data has n entries.
                unsafe { do_insn(card, open, insn) }?;
            }
            Ok(il.n_insns as c_int)
        }
        COMEDI_INSN => {
            // SAFETY: `arg` points to a comedi_insn.
            let insn = unsafe { &*arg.cast::<ComediInsn>() };
            // SAFETY: as above.
            unsafe { do_insn(card, open, insn) }
        }
        COMEDI_LOCK | COMEDI_UNLOCK => lock(card, open, request, arg),
        COMEDI_CANCEL | COMEDI_POLL => Ok(0),
        _ => Err(libc::ENOTTY),
    }
}

/// The latest conversion of an analog input, or why there is none.
fn latest_ai(card: &CardMapping, chan: u32) -> Result<f64, c_int> {
    let shm = card.shm();
    if shm.magic.load(Ordering::Acquire) != MAGIC {
        return Err(libc::ENODEV);
    }
    let Ok((v, t)) = shm.read_ai(chan) else {
        // Torn: the card died mid-write (ENODEV), or is alive and will heal it only when it
        // starts again: no conversion for now (EAGAIN: the daemon holds the last sample, and
        // faults stale after its limit).
        return Err(if card.card_alive() {
            libc::EAGAIN
        } else {
            libc::ENODEV
        });
    };
    let rate = shm.rate_hz.load(Ordering::Relaxed).max(1) as u64;
    // More than four conversion periods without a new one: is the card still there?
    let age = now_ns().saturating_sub(t);
    if age > 4 * 1_000_000_000 / rate {
        if !card.card_alive() {
            return Err(libc::ENODEV);
        }
        if age > stall_ns() {
            return Err(libc::ETIMEDOUT);
        }
    }
    Ok(v)
}

static DIO_BITS: core::sync::atomic::AtomicU32 = core::sync::atomic::AtomicU32::new(0);

/// # Safety
/// `insn.data` points to `insn.n` samples.
unsafe fn do_insn(card: &CardMapping, open: u32, insn: &ComediInsn) -> Result<c_int, c_int> {
    let n = insn.n as usize;
    if n > 0 && insn.data.is_null() {
        return Err(libc::EFAULT);
    }
    let data: &mut [Lsampl] = if n == 0 {
        &mut []
    } else {
        // SAFETY: data has n samples (the caller's contract) and is not NULL (checked).
        unsafe { core::slice::from_raw_parts_mut(insn.data, n) }
    };
    if insn.insn == INSN_GTOD {
        if n != 2 {
            return Err(libc::EINVAL);
        }
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: writes one timespec through a valid pointer.
        unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &mut ts) };
        data[0] = ts.tv_sec as Lsampl;
        data[1] = (ts.tv_nsec / 1000) as Lsampl;
        return Ok(2);
    }
    let sub = insn.subdev;
    let s = SUBDEVICES.get(sub as usize).ok_or(libc::EINVAL)?;
    // Another open's locked subdevice: the kernel's "device locked".
    card.shm()
        .may_use(sub as usize, open)
        .map_err(|_| libc::EACCES)?;
    let chan = cr_chan(insn.chanspec);
    let range = cr_range(insn.chanspec) as usize;
    if s.type_ == COMEDI_SUBD_UNUSED
        || chan >= s.n_chan
        || (range >= s.ranges.len() && !matches!(insn.insn, INSN_BITS | INSN_CONFIG))
    {
        return Err(libc::EINVAL);
    }
    match (insn.insn, s.type_) {
        (INSN_READ, COMEDI_SUBD_AI) => {
            let r = &s.ranges[range];
            for d in data.iter_mut() {
                *d = board::volts_to_code(r, s.maxdata, latest_ai(card, chan)?);
            }
            Ok(n as c_int)
        }
        (INSN_WRITE, COMEDI_SUBD_AO) => {
            let r = &s.ranges[range];
            let shm = card.shm();
            for &code in data.iter() {
                let code = code.min(s.maxdata);
                shm.write_ao(
                    chan,
                    board::code_to_volts(r, s.maxdata, code),
                    code,
                    now_ns(),
                );
            }
            Ok(n as c_int)
        }
        (INSN_READ, COMEDI_SUBD_AO) => {
            let code = card.shm().ao[chan as usize]
                .last_code
                .load(Ordering::Relaxed);
            data.fill(code);
            Ok(n as c_int)
        }
        (INSN_BITS, COMEDI_SUBD_DIO) => {
            if n < 2 {
                return Err(libc::EINVAL);
            }
            let (mask, bits) = (data[0], data[1]);
            let old = DIO_BITS.load(Ordering::Relaxed);
            let new = (old & !mask) | (bits & mask);
            DIO_BITS.store(new, Ordering::Relaxed);
            data[1] = new;
            Ok(n as c_int)
        }
        (INSN_CONFIG, COMEDI_SUBD_DIO) => Ok(n as c_int),
        // The calibration DACs accept writes (comedi_calibrate's), without effect here.
        (INSN_WRITE, COMEDI_SUBD_CALIB) => Ok(n as c_int),
        (INSN_READ, COMEDI_SUBD_COUNTER) => {
            // A card process that is gone counts nothing: the device is gone, as for the
            // analog inputs.
            if !card.card_alive() {
                return Err(libc::ENODEV);
            }
            let n_conv = card.shm().conversions.load(Ordering::Acquire) as Lsampl;
            data.fill(n_conv);
            Ok(n as c_int)
        }
        (INSN_READ, COMEDI_SUBD_MEMORY) => {
            data.fill(0);
            Ok(n as c_int)
        }
        _ => Err(libc::EINVAL),
    }
}

const _: () = assert!(AI_CHANNELS as usize == 32 && AO_CHANNELS as usize == 4);
