//! Stopping one thread of another process, the others running on: a SIGSTOP would stop every
//! thread, so a ptrace interrupt of that one thread (as a debugger does). The calling thread
//! is the tracer; dropping the guard resumes the thread.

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
    tid: libc::pid_t,
}

impl ThreadStop {
    /// Stops thread `tid` (seize, interrupt, wait for its stop).
    pub fn new(tid: u32) -> ThreadStop {
        let tid = tid as libc::pid_t;
        // SAFETY: ptrace with PTRACE_SEIZE/PTRACE_INTERRUPT takes plain integers and null
        // pointers for its unused arguments; waitpid writes one int through a valid pointer.
        unsafe {
            let r = libc::ptrace(libc::PTRACE_SEIZE, tid, 0usize, 0usize);
            assert_eq!(
                r,
                0,
                "PTRACE_SEIZE {tid}: {}",
                std::io::Error::last_os_error()
            );
            let r = libc::ptrace(libc::PTRACE_INTERRUPT, tid, 0usize, 0usize);
            assert_eq!(
                r,
                0,
                "PTRACE_INTERRUPT {tid}: {}",
                std::io::Error::last_os_error()
            );
            let mut status = 0;
            let w = libc::waitpid(tid, &mut status, libc::__WALL);
            assert_eq!(w, tid, "waitpid {tid}: {}", std::io::Error::last_os_error());
        }
        ThreadStop { tid }
    }
}

impl Drop for ThreadStop {
    fn drop(&mut self) {
        // SAFETY: as above; PTRACE_DETACH of a thread we trace and hold stopped resumes it.
        unsafe { libc::ptrace(libc::PTRACE_DETACH, self.tid, 0usize, 0usize) };
    }
}
