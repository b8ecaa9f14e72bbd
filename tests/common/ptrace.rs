//! Stopping one thread of another process, the others running on: a SIGSTOP would stop every
//! thread, so a ptrace interrupt of that one thread (as a debugger does). A tracer thread of
//! its own holds it; dropping the guard ends that thread, and the kernel lets the tracee go
//! when its tracer exits, whatever state a signal left it in (a PTRACE_DETACH alone can fail
//! once a fatal signal is pending, and leave the thread held).

use std::sync::mpsc;

/// The thread of `pid` whose name (`comm`) is `name`.
pub fn thread_named(pid: u32, name: &str) -> u32 {
    for t in std::fs::read_dir(format!("/proc/{pid}/task"))
        .unwrap()
        .flatten()
    {
        if std::fs::read_to_string(t.path().join("comm")).is_ok_and(|c| c.trim() == name) {
            return t.file_name().to_string_lossy().parse().unwrap();
        }
    }
    panic!("no thread {name} in process {pid}");
}

/// One thread held stopped until drop.
pub struct ThreadStop {
    release: Option<mpsc::Sender<()>>,
    tracer: Option<std::thread::JoinHandle<()>>,
}

impl ThreadStop {
    /// Stops thread `tid` (seize, interrupt, wait for its stop) and returns once it is
    /// stopped.
    pub fn new(tid: u32) -> ThreadStop {
        let (release, released) = mpsc::channel::<()>();
        let (stopped_tx, stopped) = mpsc::channel::<Result<(), String>>();
        let tracer = std::thread::spawn(move || {
            let tid = tid as libc::pid_t;
            // SAFETY: ptrace with PTRACE_SEIZE/PTRACE_INTERRUPT/PTRACE_DETACH takes plain
            // integers and zero for its unused arguments; waitpid writes one int through a
            // valid pointer.
            let r: Result<(), String> = unsafe {
                if libc::ptrace(libc::PTRACE_SEIZE, tid, 0usize, 0usize) != 0 {
                    Err(format!(
                        "PTRACE_SEIZE {tid}: {}",
                        std::io::Error::last_os_error()
                    ))
                } else if libc::ptrace(libc::PTRACE_INTERRUPT, tid, 0usize, 0usize) != 0 {
                    Err(format!(
                        "PTRACE_INTERRUPT {tid}: {}",
                        std::io::Error::last_os_error()
                    ))
                } else {
                    let mut status = 0;
                    if libc::waitpid(tid, &mut status, libc::__WALL) == tid {
                        Ok(())
                    } else {
                        Err(format!(
                            "waitpid {tid}: {}",
                            std::io::Error::last_os_error()
                        ))
                    }
                }
            };
            let ok = r.is_ok();
            let _ = stopped_tx.send(r);
            if ok {
                let _ = released.recv();
                // SAFETY: as above; a failure is harmless: this thread's exit detaches it.
                unsafe { libc::ptrace(libc::PTRACE_DETACH, tid, 0usize, 0usize) };
            }
        });
        if let Err(e) = stopped.recv().unwrap() {
            panic!("{e}");
        }
        ThreadStop {
            release: Some(release),
            tracer: Some(tracer),
        }
    }
}

impl Drop for ThreadStop {
    fn drop(&mut self) {
        drop(self.release.take());
        if let Some(t) = self.tracer.take() {
            let _ = t.join();
        }
    }
}
