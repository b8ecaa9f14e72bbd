//! A damaged shared segment must not end the daemon without a ramp. The IPC and stop threads
//! map every iceoryx2 segment of the domain, which any member can truncate (SIGBUS on the next
//! access) or scribble on (SIGSEGV through a corrupted offset): "members are trusted", but a
//! member's mistake took the real-time process down with the piezo at its last voltage
//! (issue #22). The control thread touches none of them: only the card and its own rings.
//!
//! So a SIGBUS or SIGSEGV in any thread but the control thread marks the IPC side lost (one
//! atomic store: the control loop then ramps both outputs to 0 V, as a stop does, and the
//! process exits 1 for its supervisor to restart) and parks the faulting thread for good:
//! returning would fault again. In the control thread itself there is nothing to continue:
//! it says so and exits at once, and the unit's `ExecStopPost=microgripd park` parks the card.
//! The handler only stores atomics, writes to stderr and waits (async-signal-safe).

use crate::lifecycle::Lifecycle;
use core::sync::atomic::{AtomicI32, AtomicPtr, Ordering};

/// The control thread's id (`gettid`), 0 before the loop starts.
static CONTROL_TID: AtomicI32 = AtomicI32::new(0);
/// The lifecycle the handler marks.
static LIFE: AtomicPtr<Lifecycle> = AtomicPtr::new(core::ptr::null_mut());

fn gettid() -> i32 {
    // SAFETY: gettid takes no argument and cannot fail.
    unsafe { libc::syscall(libc::SYS_gettid) as i32 }
}

/// Called by the control thread as its loop starts.
pub fn mark_control_thread() {
    CONTROL_TID.store(gettid(), Ordering::Release);
}

fn say(parts: &[&[u8]]) {
    for p in parts {
        // SAFETY: write(2) of a valid buffer is async-signal-safe; a short write only
        // shortens the message.
        unsafe { libc::write(2, p.as_ptr().cast(), p.len()) };
    }
}

extern "C" fn on_fault(sig: libc::c_int, _: *mut libc::siginfo_t, _: *mut libc::c_void) {
    let what: &[u8] = if sig == libc::SIGBUS {
        b"SIGBUS"
    } else {
        b"SIGSEGV"
    };
    let mut name = [0u8; 16];
    // SAFETY: PR_GET_NAME writes at most 16 bytes into a 16-byte buffer.
    unsafe { libc::prctl(libc::PR_GET_NAME, name.as_mut_ptr(), 0, 0, 0) };
    let n = name.iter().position(|&b| b == 0).unwrap_or(16);
    if gettid() == CONTROL_TID.load(Ordering::Acquire) {
        say(&[
            b"microgripd: ",
            what,
            b" in the control thread: exiting at once (the unit's ExecStopPost parks the card)\n",
        ]);
        // SAFETY: _exit is async-signal-safe and does not return.
        unsafe { libc::_exit(1) };
    }
    say(&[
        b"microgripd: ",
        what,
        b" in thread ",
        &name[..n],
        b" (a shared-memory segment of the domain truncated or damaged?): the IPC side is lost; ramping both outputs to 0 V, then exiting\n",
    ]);
    let life = LIFE.load(Ordering::Acquire);
    if !life.is_null() {
        // SAFETY: LIFE points to the daemon's static lifecycle (set once by `install`), whose
        // methods are atomic stores.
        unsafe { &*life }.mark_ipc_lost();
    }
    loop {
        // SAFETY: pause is async-signal-safe; this thread waits here until the process ends.
        unsafe { libc::pause() };
    }
}

/// Installs the handler for SIGBUS and SIGSEGV, marking `life` (the daemon's static
/// lifecycle).
pub fn install(life: &'static Lifecycle) -> std::io::Result<()> {
    LIFE.store(
        life as *const Lifecycle as *mut Lifecycle,
        Ordering::Release,
    );
    for sig in [libc::SIGBUS, libc::SIGSEGV] {
        // SAFETY: a zeroed sigaction is valid; the handler has the SA_SIGINFO signature and
        // is async-signal-safe (atomics, write, prctl, pause, _exit); SA_ONSTACK uses the
        // thread's alternate stack where one is set (Rust's threads have one).
        let r = unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_fault as *const () as usize;
            sa.sa_flags = libc::SA_SIGINFO | libc::SA_ONSTACK;
            libc::sigemptyset(&mut sa.sa_mask);
            libc::sigaction(sig, &sa, std::ptr::null_mut())
        };
        if r != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}
