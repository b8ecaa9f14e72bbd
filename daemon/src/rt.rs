//! Real-time set-up of the control thread, LinuxCNC-RTAPI style: mlockall, stack prefault,
//! CPU affinity, SCHED_FIFO, timer slack, /dev/cpu_dma_latency. Each part reports whether it
//! is active, so the state can say exactly which parts of real time hold.

use std::fs::File;
use std::io::Write;

/// One part of the real-time set-up and its outcome.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RtPart {
    pub name: &'static str,
    pub result: Result<(), String>,
}

/// The outcome of the whole set-up. `dma_latency` keeps the file open (closing it releases the
/// request).
#[derive(Debug)]
pub struct RtReport {
    pub parts: Vec<RtPart>,
    pub dma_latency: Option<File>,
}

/// Bits of [`RtReport::flags`], as published in the state.
pub mod flags {
    pub const MLOCKALL: u32 = 1 << 0;
    pub const PREFAULT: u32 = 1 << 1;
    pub const AFFINITY: u32 = 1 << 2;
    pub const SCHED_FIFO: u32 = 1 << 3;
    pub const TIMER_SLACK: u32 = 1 << 4;
    pub const DMA_LATENCY: u32 = 1 << 5;
    /// All of the parts that real-time operation requires.
    pub const REQUIRED: u32 = MLOCKALL | PREFAULT | AFFINITY | SCHED_FIFO;
}

impl RtReport {
    pub fn flags(&self) -> u32 {
        self.parts
            .iter()
            .filter(|p| p.result.is_ok())
            .map(|p| match p.name {
                "mlockall" => flags::MLOCKALL,
                "prefault" => flags::PREFAULT,
                "affinity" => flags::AFFINITY,
                "sched_fifo" => flags::SCHED_FIFO,
                "timer_slack" => flags::TIMER_SLACK,
                "cpu_dma_latency" => flags::DMA_LATENCY,
                _ => 0,
            })
            .fold(0, |a, b| a | b)
    }

    pub fn is_realtime(&self) -> bool {
        self.flags() & flags::REQUIRED == flags::REQUIRED
    }

    pub fn failures(&self) -> Vec<String> {
        self.parts
            .iter()
            .filter_map(|p| p.result.as_ref().err().map(|e| format!("{}: {e}", p.name)))
            .collect()
    }
}

fn errno_text() -> String {
    std::io::Error::last_os_error().to_string()
}

/// Touches `bytes` of stack so the pages are resident before the loop (with mlockall they stay).
#[inline(never)]
pub fn prefault_stack(bytes: usize) {
    const CHUNK: usize = 4096;
    let mut buf = [0u8; 64 * 1024];
    let n = bytes.min(buf.len());
    let mut i = 0;
    while i < n {
        // SAFETY: i < n <= buf.len(), so the pointer stays inside buf. The volatile write keeps
        // the touch from being optimized away.
        unsafe { std::ptr::write_volatile(buf.as_mut_ptr().add(i), 1) };
        i += CHUNK;
    }
    std::hint::black_box(&buf);
}

/// The outcome of one set-up call that returns 0 on success and sets errno otherwise (read
/// here, right after the call).
fn part(name: &'static str, r: libc::c_int, what: impl FnOnce() -> String) -> RtPart {
    let result = if r == 0 {
        Ok(())
    } else {
        Err(format!("{}: {}", what(), errno_text()))
    };
    RtPart { name, result }
}

/// Applies every part for the calling thread.
pub fn setup_current_thread(cpu: u32, priority: u8) -> RtReport {
    let mut parts = Vec::new();
    // mlockall: no page faults once the loop runs (MCL_FUTURE also populates later mappings,
    // which is the heap's prefault).
    let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    parts.push(part("mlockall", r, || "mlockall".into()));
    prefault_stack(64 * 1024);
    parts.push(RtPart {
        name: "prefault",
        result: Ok(()),
    });
    if (cpu as usize) < libc::CPU_SETSIZE as usize {
        let r = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_ZERO(&mut set);
            libc::CPU_SET(cpu as usize, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        parts.push(part("affinity", r, || format!("pin to CPU {cpu}")));
    } else {
        parts.push(RtPart {
            name: "affinity",
            result: Err(format!("CPU {cpu} is beyond CPU_SETSIZE")),
        });
    }
    let param = libc::sched_param {
        sched_priority: priority as i32,
    };
    let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    parts.push(part("sched_fifo", r, || {
        format!("SCHED_FIFO priority {priority}")
    }));
    // Timer slack: 1 ns (SCHED_FIFO has none, but if FIFO failed the default 50 us would
    // stretch every 50 us sleep by half).
    let r = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0) };
    parts.push(part("timer_slack", r, || "PR_SET_TIMERSLACK".into()));
    let dma = File::options()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .and_then(|mut f| f.write_all(&0i32.to_ne_bytes()).map(|_| f));
    let (dma_latency, result) = match dma {
        Ok(f) => (Some(f), Ok(())),
        Err(e) => (None, Err(format!("/dev/cpu_dma_latency: {e}"))),
    };
    parts.push(RtPart {
        name: "cpu_dma_latency",
        result,
    });
    RtReport { parts, dma_latency }
}
