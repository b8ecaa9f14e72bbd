//! Who else runs real-time here: the SCHED_FIFO and SCHED_RR threads of user processes, from
//! `/proc`, with the CPUs each may run on. A real-time loop on the CPU of another starves it
//! (a second daemon pinned on the loop's CPU, an emulated card left unpinned): the daemon and
//! the emulated card look before they start and name what they find, and a start-up that
//! timed out says whether this, rather than a damaged segment, is the likely cause.

use std::path::Path;

/// One real-time thread of a user process.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RtThread {
    pub pid: u32,
    pub tid: u32,
    /// The thread's name (`comm`).
    pub comm: String,
    /// `"SCHED_FIFO"` or `"SCHED_RR"`.
    pub policy: &'static str,
    pub priority: u32,
    /// The CPUs it may run on.
    pub cpus: Vec<usize>,
}

impl std::fmt::Display for RtThread {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "pid {} thread {} ({}) {} {} on CPU {}",
            self.pid,
            self.tid,
            self.comm,
            self.policy,
            self.priority,
            cpu_list(&self.cpus)
        )
    }
}

/// `[0, 1, 3]` as `0-1,3`.
pub fn cpu_list(cpus: &[usize]) -> String {
    let mut out = Vec::new();
    let mut i = 0;
    while i < cpus.len() {
        let start = cpus[i];
        while i + 1 < cpus.len() && cpus[i + 1] == cpus[i] + 1 {
            i += 1;
        }
        out.push(if cpus[i] == start {
            start.to_string()
        } else {
            format!("{start}-{}", cpus[i])
        });
        i += 1;
    }
    out.join(",")
}

/// `0-1,3` as `[0, 1, 3]` (None if malformed).
pub fn parse_cpu_list(s: &str) -> Option<Vec<usize>> {
    let mut v = Vec::new();
    for part in s.trim().split(',').filter(|p| !p.is_empty()) {
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (usize, usize) = (a.parse().ok()?, b.parse().ok()?);
                if b < a || b - a > 4096 {
                    return None;
                }
                v.extend(a..=b);
            }
            None => v.push(part.parse().ok()?),
        }
    }
    Some(v)
}

/// The kernel's own threads (kthreadd's children) have this flag in `stat`'s field 9.
const PF_KTHREAD: u64 = 0x0020_0000;

/// Parses one `/proc/<pid>/task/<tid>/stat`: (comm, policy, rt priority), None for a kernel
/// thread or a thread that is not real-time.
fn parse_stat(text: &str) -> Option<(String, &'static str, u32)> {
    let open = text.find('(')?;
    let close = text.rfind(')')?;
    let comm = text.get(open + 1..close)?.to_string();
    let fields: Vec<&str> = text.get(close + 1..)?.split_whitespace().collect();
    // fields[0] is stat's field 3 (state): field N is fields[N - 3].
    let flags: u64 = fields.get(6)?.parse().ok()?;
    let priority: u32 = fields.get(37)?.parse().ok()?;
    let policy: u32 = fields.get(38)?.parse().ok()?;
    if flags & PF_KTHREAD != 0 {
        return None;
    }
    let policy = match policy as i32 {
        libc::SCHED_FIFO => "SCHED_FIFO",
        libc::SCHED_RR => "SCHED_RR",
        _ => return None,
    };
    Some((comm, policy, priority))
}

fn allowed_cpus(task: &Path) -> Option<Vec<usize>> {
    let status = std::fs::read_to_string(task.join("status")).ok()?;
    let list = status
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))?;
    parse_cpu_list(list)
}

/// Every real-time thread of every user process but this one, the highest priority first
/// (the one that starves the others); threads that end while they are read are left out.
pub fn realtime_threads() -> Vec<RtThread> {
    let me = std::process::id();
    let mut found = Vec::new();
    let Ok(procs) = std::fs::read_dir("/proc") else {
        return found;
    };
    for p in procs.flatten() {
        let Some(pid) = p.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        if pid == me {
            continue;
        }
        let Ok(tasks) = std::fs::read_dir(p.path().join("task")) else {
            continue;
        };
        for t in tasks.flatten() {
            let Some(tid) = t.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
                continue;
            };
            let Some((comm, policy, priority)) = std::fs::read_to_string(t.path().join("stat"))
                .ok()
                .and_then(|s| parse_stat(&s))
            else {
                continue;
            };
            let Some(cpus) = allowed_cpus(&t.path()) else {
                continue;
            };
            found.push(RtThread {
                pid,
                tid,
                comm,
                policy,
                priority,
                cpus,
            });
        }
    }
    found.sort_by(|a, b| b.priority.cmp(&a.priority).then(a.tid.cmp(&b.tid)));
    found
}

/// The real-time threads of other processes that may run on `cpu`.
pub fn realtime_threads_on(cpu: usize) -> Vec<RtThread> {
    realtime_threads()
        .into_iter()
        .filter(|t| t.cpus.contains(&cpu))
        .collect()
}

/// At most `n` threads, then how many more: for a message.
pub fn describe(threads: &[RtThread], n: usize) -> String {
    let mut s: Vec<String> = threads.iter().take(n).map(|t| t.to_string()).collect();
    if threads.len() > n {
        s.push(format!("and {} more", threads.len() - n));
    }
    s.join("; ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_lists_round_trip() {
        assert_eq!(parse_cpu_list("0-1,3\n"), Some(vec![0, 1, 3]));
        assert_eq!(cpu_list(&[0, 1, 3]), "0-1,3");
        assert_eq!(cpu_list(&[2]), "2");
        assert_eq!(parse_cpu_list("x"), None);
        assert_eq!(parse_cpu_list("3-1"), None);
    }

    #[test]
    fn stat_lines_give_policy_and_priority_and_skip_kernel_threads() {
        // A user thread at SCHED_FIFO 80 whose name has a space and a parenthesis.
        let mut f = vec!["0"; 50];
        f[0] = "R";
        f[6] = "4194304"; // PF_RANDOMIZE-ish, not a kernel thread
        f[37] = "80";
        f[38] = "1";
        let line = format!("1234 (mg loop) x) {}", f.join(" "));
        assert_eq!(
            parse_stat(&line),
            Some(("mg loop) x".to_string(), "SCHED_FIFO", 80))
        );
        f[38] = "0";
        assert_eq!(
            parse_stat(&format!("1 (a) {}", f.join(" "))),
            None,
            "SCHED_OTHER"
        );
        f[38] = "1";
        let kthread = (PF_KTHREAD | 0x40).to_string();
        f[6] = &kthread;
        assert_eq!(
            parse_stat(&format!("2 (migration/0) {}", f.join(" "))),
            None
        );
    }
}
