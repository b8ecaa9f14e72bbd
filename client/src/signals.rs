//! A stop asked for by SIGINT or SIGTERM, for the long-running tools on the client side
//! (`gripctl view`, `microgrip-design`'s measurements): they poll [`stop_requested`] where
//! ending is safe, instead of dying wherever the signal finds them. Installed explicitly: a
//! process started in the background by a shell inherits SIGINT ignored, and Ctrl-C to its
//! group would not end it otherwise.

use std::sync::atomic::{AtomicBool, Ordering};

static STOP_REQUESTED: AtomicBool = AtomicBool::new(false);

extern "C" fn request_stop(_: libc::c_int) {
    // Async-signal-safe: one atomic store.
    STOP_REQUESTED.store(true, Ordering::Relaxed);
}

/// From now on SIGINT and SIGTERM set [`stop_requested`] instead of ending the process.
pub fn stop_on_signals() {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed sigaction with an emptied mask is valid; the handler only stores
        // to an atomic, which is async-signal-safe.
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = request_stop as *const () as usize;
            libc::sigemptyset(&mut sa.sa_mask);
            libc::sigaction(sig, &sa, std::ptr::null_mut());
        }
    }
}

/// Whether SIGINT or SIGTERM came since [`stop_on_signals`].
pub fn stop_requested() -> bool {
    STOP_REQUESTED.load(Ordering::Relaxed)
}
