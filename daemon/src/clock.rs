//! Monotonic time and absolute-deadline waiting (clock_nanosleep TIMER_ABSTIME, then an
//! optional spin on the clock for the last margin).

pub const NS_PER_S: i64 = 1_000_000_000;

#[inline(always)]
pub fn now_ns() -> i64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer; CLOCK_MONOTONIC always
    // exists on Linux, so it cannot fail (and it is served by the vDSO: no system call).
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec * NS_PER_S + ts.tv_nsec
}

/// Sleeps until `deadline_ns - spin_ns` (absolute), then spins until `deadline_ns`.
/// Returns the wake-up time.
#[inline]
pub fn wait_until(deadline_ns: i64, spin_ns: i64) -> i64 {
    let sleep_to = deadline_ns - spin_ns;
    if now_ns() < sleep_to {
        let ts = libc::timespec {
            tv_sec: sleep_to / NS_PER_S,
            tv_nsec: sleep_to % NS_PER_S,
        };
        // SAFETY: a valid timespec by reference; no remainder is requested (NULL) with
        // TIMER_ABSTIME. Its result needs no check: EINTR (a signal) only ends the sleep early,
        // and the spin below waits out the rest; EINVAL cannot occur for a normalized timespec.
        unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
    }
    loop {
        let t = now_ns();
        if t >= deadline_ns {
            return t;
        }
        std::hint::spin_loop();
    }
}
