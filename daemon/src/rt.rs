//! Real-time set-up of the control thread, LinuxCNC-RTAPI style: mlockall, stack and heap
//! prefault (with malloc trimming off, so prefaulted heap is never given back), CPU affinity,
//! SCHED_FIFO (through the `thread-priority` crate), timer slack, /dev/cpu_dma_latency. Each part
//! reports whether it is active, so the state can say exactly which parts of real time hold.

use microgrip_wire::rt_flags;
use std::fs::File;
use std::io::{self, Write};

/// Why one part of the set-up failed, with the underlying cause.
#[derive(Debug, thiserror::Error)]
pub enum RtError {
    #[error("{what}: {source}{}", os_hint(what, source.raw_os_error()))]
    Os {
        what: String,
        #[source]
        source: io::Error,
    },
    #[error("{what}: {}", scheduler_cause(source))]
    Scheduler {
        what: String,
        #[source]
        source: thread_priority::Error,
    },
    #[error("{0}")]
    Invalid(String),
}

/// What to do about a set-up call the system refused, by call and errno: the permission
/// is the usual cause on a development machine, and "error code 1" said nothing of it.
fn os_hint(what: &str, errno: Option<i32>) -> &'static str {
    match (what, errno) {
        ("mlockall", Some(libc::EPERM | libc::ENOMEM)) => {
            ": this user may not lock its memory: run as root, raise RLIMIT_MEMLOCK (ulimit -l unlimited; memlock in /etc/security/limits.conf), grant CAP_IPC_LOCK, or deploy the unit (deploy/install.sh), which grants it"
        }
        ("/dev/cpu_dma_latency", Some(libc::EACCES | libc::EPERM)) => {
            ": only root may hold a CPU latency request (the deployed unit runs without it; see docs/deployment.md)"
        }
        (_, Some(libc::EPERM | libc::EINVAL)) if what.starts_with("pin to CPU") => {
            ": the CPU is not among this process's allowed CPUs (taskset, a cgroup cpuset or the unit's CPUAffinity=)"
        }
        _ => "",
    }
}

/// thread-priority's error with its errno spelled out ("the operating system returned error
/// code 1" is EPERM) and, for EPERM, what grants SCHED_FIFO.
fn scheduler_cause(e: &thread_priority::Error) -> String {
    match e {
        thread_priority::Error::OS(c) => {
            let io = io::Error::from_raw_os_error(*c);
            if *c == libc::EPERM {
                format!(
                    "{io}: this user may not use SCHED_FIFO: run as root, grant CAP_SYS_NICE (sudo setcap cap_sys_nice,cap_ipc_lock+ep microgripd), raise RLIMIT_RTPRIO (rtprio in /etc/security/limits.conf), or deploy the unit (deploy/install.sh), which grants it"
                )
            } else {
                io.to_string()
            }
        }
        other => other.to_string(),
    }
}

/// One part of the real-time set-up and its outcome.
#[derive(Debug)]
pub struct RtPart {
    /// The `rt_flags` bit of this part.
    pub flag: u32,
    pub result: Result<(), RtError>,
}

impl RtPart {
    pub fn name(&self) -> &'static str {
        rt_flags::NAMES
            .iter()
            .find(|(b, _)| *b == self.flag)
            .map(|(_, n)| *n)
            .unwrap_or("unknown")
    }
}

/// The outcome of the whole set-up. `dma_latency` keeps the file open (closing it releases the
/// request).
#[derive(Debug)]
pub struct RtReport {
    pub parts: Vec<RtPart>,
    pub dma_latency: Option<File>,
}

impl RtReport {
    pub fn flags(&self) -> u32 {
        self.parts
            .iter()
            .filter(|p| p.result.is_ok())
            .fold(0, |a, p| a | p.flag)
    }

    pub fn is_realtime(&self) -> bool {
        self.flags() & rt_flags::REQUIRED == rt_flags::REQUIRED
    }

    pub fn failures(&self) -> Vec<String> {
        self.parts
            .iter()
            .filter_map(|p| {
                p.result
                    .as_ref()
                    .err()
                    .map(|e| format!("{}: {e}", p.name()))
            })
            .collect()
    }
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

/// Turns off malloc's trimming and its use of mmap for large blocks, then allocates, touches
/// and frees `bytes` of heap: the pages stay in malloc's arena, resident and (with mlockall)
/// locked, so later allocations outside the loop do not fault.
pub fn prefault_heap(bytes: usize) -> Result<(), RtError> {
    // SAFETY: mallopt only changes malloc's tuning parameters; it returns 1 on success.
    let ok = unsafe {
        libc::mallopt(libc::M_TRIM_THRESHOLD, -1) == 1 && libc::mallopt(libc::M_MMAP_MAX, 0) == 1
    };
    if !ok {
        return Err(RtError::Invalid(
            "mallopt(M_TRIM_THRESHOLD / M_MMAP_MAX) refused".into(),
        ));
    }
    let mut v: Vec<u8> = Vec::with_capacity(bytes);
    let p = v.as_mut_ptr();
    for i in (0..bytes).step_by(4096) {
        // SAFETY: i < bytes = capacity: the pointer is inside the allocation; the volatile write
        // makes the page resident.
        unsafe { std::ptr::write_volatile(p.add(i), 1) };
    }
    drop(v);
    Ok(())
}

/// The outcome of one libc set-up call that returns 0 on success and sets errno otherwise
/// (read here, right after the call).
fn os(flag: u32, r: libc::c_int, what: impl FnOnce() -> String) -> RtPart {
    let result = if r == 0 {
        Ok(())
    } else {
        Err(RtError::Os {
            what: what(),
            source: io::Error::last_os_error(),
        })
    };
    RtPart { flag, result }
}

/// The number of CPUs this process may run on.
pub fn available_cpus() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// Applies every part for the calling thread.
pub fn setup_current_thread(cpu: u32, priority: u8) -> RtReport {
    let mut parts = Vec::new();
    // mlockall: no page faults once the loop runs (MCL_FUTURE also locks later mappings).
    // SAFETY: mlockall has no memory-safety preconditions.
    let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    parts.push(os(rt_flags::MLOCKALL, r, || "mlockall".into()));
    prefault_stack(64 * 1024);
    parts.push(RtPart {
        flag: rt_flags::PREFAULT,
        result: Ok(()),
    });
    parts.push(RtPart {
        flag: rt_flags::HEAP_PREFAULT,
        result: prefault_heap(8 << 20),
    });
    let affinity = if (cpu as usize) < libc::CPU_SETSIZE as usize {
        // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes inside it (cpu is
        // below CPU_SETSIZE); sched_setaffinity reads it through a valid pointer.
        let r = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_ZERO(&mut set);
            libc::CPU_SET(cpu as usize, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        os(rt_flags::AFFINITY, r, || {
            format!(
                "pin to CPU {cpu} (this machine has {} CPUs)",
                available_cpus()
            )
        })
    } else {
        RtPart {
            flag: rt_flags::AFFINITY,
            result: Err(RtError::Invalid(format!("CPU {cpu} is beyond CPU_SETSIZE"))),
        }
    };
    parts.push(affinity);
    let fifo = set_current_thread_fifo(priority);
    parts.push(RtPart {
        flag: rt_flags::SCHED_FIFO,
        result: fifo,
    });
    // Timer slack: 1 ns (SCHED_FIFO has none, but if FIFO failed the default 50 us would
    // stretch every 50 us sleep by half).
    let r = set_timer_slack_ns(1);
    parts.push(os(rt_flags::TIMER_SLACK, r, || "PR_SET_TIMERSLACK".into()));
    let dma = File::options()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .and_then(|mut f| f.write_all(&0i32.to_ne_bytes()).map(|_| f));
    let (dma_latency, result) = match dma {
        Ok(f) => (Some(f), Ok(())),
        Err(source) => (
            None,
            Err(RtError::Os {
                what: "/dev/cpu_dma_latency".into(),
                source,
            }),
        ),
    };
    parts.push(RtPart {
        flag: rt_flags::DMA_LATENCY,
        result,
    });
    RtReport { parts, dma_latency }
}

/// SCHED_FIFO at `priority` for the calling thread.
pub fn set_current_thread_fifo(priority: u8) -> Result<(), RtError> {
    use thread_priority::*;
    ThreadPriorityValue::try_from(priority)
        .map_err(|e| RtError::Invalid(format!("SCHED_FIFO priority {priority}: {e}")))
        .and_then(|p| {
            set_thread_priority_and_policy(
                thread_native_id(),
                ThreadPriority::Crossplatform(p),
                ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
            )
            .map_err(|source| RtError::Scheduler {
                what: format!("SCHED_FIFO priority {priority}"),
                source,
            })
        })
}

/// The calling thread back to SCHED_OTHER on every CPU: for computation spawned from a
/// real-time thread (a spawned thread inherits its policy and its CPU), which would otherwise
/// run at SCHED_FIFO pinned to the control CPU, its workers all on that one CPU, and starve
/// that CPU's other work until the kernel's real-time throttling stops it for 50 ms. A part
/// that fails is returned, said.
pub fn setup_compute_thread() -> Result<(), String> {
    let mut failures = Vec::new();
    // SAFETY: sched_param is plain data; sched_setscheduler reads it through a valid pointer.
    let r = unsafe {
        let p = libc::sched_param { sched_priority: 0 };
        libc::sched_setscheduler(0, libc::SCHED_OTHER, &p)
    };
    if r != 0 {
        failures.push(format!("SCHED_OTHER: {}", std::io::Error::last_os_error()));
    }
    let cpus = available_cpus().min(libc::CPU_SETSIZE as usize);
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes inside it (c is below
    // CPU_SETSIZE); sched_setaffinity reads it through a valid pointer.
    let r = unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        for c in 0..cpus {
            libc::CPU_SET(c, &mut set);
        }
        libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if r != 0 {
        failures.push(format!("every CPU: {}", std::io::Error::last_os_error()));
    }
    if failures.is_empty() {
        Ok(())
    } else {
        Err(failures.join("; "))
    }
}

/// PR_SET_TIMERSLACK for the calling thread; returns prctl's result (0 on success).
pub fn set_timer_slack_ns(ns: u64) -> libc::c_int {
    // SAFETY: PR_SET_TIMERSLACK takes an integer argument and touches no memory of ours.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, ns as libc::c_ulong, 0, 0, 0) }
}

/// The set-up of the IPC thread and of the stop thread (`thread` names it in messages):
/// SCHED_FIFO at `priority` (below the control thread's) and every CPU but `control_cpu` when
/// there is another. Returns the `rt_flags` bits that took (`IPC_FIFO`, `IPC_AFFINITY`); a
/// failure is reported on stderr, loudly, and the thread runs on as SCHED_OTHER (commands or
/// stops then wait longer for it).
pub fn setup_ipc_thread(control_cpu: u32, priority: u8, thread: &str) -> u32 {
    let mut flags = 0;
    match set_current_thread_fifo(priority) {
        Ok(()) => flags |= rt_flags::IPC_FIFO,
        Err(e) => eprintln!(
            "microgripd: real-time ipc-fifo ({thread}): FAILED: {e} (it stays SCHED_OTHER and waits for the scheduler)"
        ),
    }
    let cpus = available_cpus();
    if cpus > 1 {
        // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes inside it (c is below
        // CPU_SETSIZE, as available_cpus is); sched_setaffinity reads it through a valid pointer.
        let r = unsafe {
            let mut set: libc::cpu_set_t = core::mem::zeroed();
            for c in (0..cpus.min(libc::CPU_SETSIZE as usize)).filter(|&c| c as u32 != control_cpu)
            {
                libc::CPU_SET(c, &mut set);
            }
            libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if r == 0 {
            flags |= rt_flags::IPC_AFFINITY;
        } else {
            eprintln!(
                "microgripd: real-time ipc-affinity ({thread}): FAILED: {}",
                std::io::Error::last_os_error()
            );
        }
    }
    if flags & rt_flags::IPC_FIFO != 0 {
        eprintln!("microgripd: real-time ipc-fifo ({thread}): active (priority {priority})");
    }
    flags
}
