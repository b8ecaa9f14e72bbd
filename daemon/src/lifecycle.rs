//! The loop's lifecycle, apart from its statistics: who asked it to stop, whether the IPC side
//! is lost, whether it has finished. Plain atomics, so a signal handler may set them.

use core::sync::atomic::{AtomicBool, Ordering};

/// Set by a signal handler, by the IPC thread and by the loop; read by all of them.
pub struct Lifecycle {
    stop_requested: AtomicBool,
    ipc_lost: AtomicBool,
    stopping: AtomicBool,
    finished: AtomicBool,
}

impl Default for Lifecycle {
    fn default() -> Self {
        Lifecycle::new()
    }
}

impl Lifecycle {
    pub const fn new() -> Lifecycle {
        Lifecycle {
            stop_requested: AtomicBool::new(false),
            ipc_lost: AtomicBool::new(false),
            stopping: AtomicBool::new(false),
            finished: AtomicBool::new(false),
        }
    }

    /// SIGTERM / SIGINT: ramp down, then exit (async-signal-safe: one atomic store).
    pub fn request_stop(&self) {
        self.stop_requested.store(true, Ordering::Relaxed);
    }

    pub fn stop_requested(&self) -> bool {
        self.stop_requested.load(Ordering::Relaxed)
    }

    /// The IPC thread ended while the loop ran: nobody can command the gripper any more.
    pub fn mark_ipc_lost(&self) {
        self.ipc_lost.store(true, Ordering::Release);
    }

    pub fn ipc_lost(&self) -> bool {
        self.ipc_lost.load(Ordering::Acquire)
    }

    /// The loop started its final ramp to 0 V.
    pub fn mark_stopping(&self) {
        self.stopping.store(true, Ordering::Release);
    }

    pub fn is_stopping(&self) -> bool {
        self.stopping.load(Ordering::Acquire)
    }

    /// The loop has ended and the outputs are parked.
    pub fn mark_finished(&self) {
        self.finished.store(true, Ordering::Release);
    }

    pub fn is_finished(&self) -> bool {
        self.finished.load(Ordering::Acquire)
    }
}
