//! A real systemd as PID 1, booted in `systemd-nspawn` over this machine's own root (read-only
//! lower layer, every write to a tmpfs), for tests of the units as they are installed
//! (docs/systemd-in-nspawn.md has the recipe and its limits). Needs root. The container has
//! its own network (none), PID namespace and `/run`; the host's files are untouched.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// A booted container; powered off and cleaned up on drop.
pub struct Container {
    /// The test's directory: the root mount point, the units, the payload, the console log.
    pub work: PathBuf,
    nspawn: Child,
    /// The container's PID 1 (systemd), as this host sees it.
    pub leader: u32,
    cgroup: String,
}

fn cgroup_dirs(name: &str) -> [PathBuf; 2] {
    [
        PathBuf::from(format!("/sys/fs/cgroup/systemd/{name}")),
        PathBuf::from(format!("/sys/fs/cgroup/unified/{name}")),
    ]
}

impl Container {
    /// Boots a container whose `/etc/systemd/system` is `units` (a `ci.target` as default is
    /// added) and with `payload` read-only at `/opt/payload`. Waits until systemd reports
    /// the system running (or degraded), at most `bound`.
    pub fn boot(tag: &str, units: &Path, payload: &Path, bound: Duration) -> Container {
        let work = std::env::temp_dir().join(format!("mg-nspawn-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&work);
        std::fs::create_dir_all(work.join("root")).unwrap();
        std::fs::write(
            units.join("ci.target"),
            "[Unit]\nDescription=CI target\nRequires=sysinit.target\nAfter=sysinit.target\nAllowIsolate=yes\n",
        )
        .unwrap();
        let _ = std::fs::remove_file(units.join("default.target"));
        std::os::unix::fs::symlink("ci.target", units.join("default.target")).unwrap();
        let cgroup = format!("mg-nspawn-{tag}-{}", std::process::id());
        for d in cgroup_dirs(&cgroup) {
            std::fs::create_dir_all(&d).unwrap();
        }
        // Its own cgroup and mount namespace; the host's root bound (not recursively) as the
        // lower layer; a tmpfs on /run first, so nspawn's /run/systemd/nspawn stays off the
        // host. CAP_IPC_LOCK is not in nspawn's default set (mlockall needs it).
        let script = format!(
            "set -e\n\
             for d in /sys/fs/cgroup/systemd/{cg} /sys/fs/cgroup/unified/{cg}; do echo $$ > $d/cgroup.procs; done\n\
             exec unshare -m -- bash -c 'set -e; mount --make-rprivate /; mount -t tmpfs tmpfs /run; \
             mount --bind / {root}; exec systemd-nspawn -q -D {root} --volatile=overlay --register=no \
             --keep-unit --private-network --console=read-only -b --capability=CAP_IPC_LOCK \
             --bind={units}:/etc/systemd/system --bind-ro={payload}:/opt/payload'",
            cg = cgroup,
            root = work.join("root").display(),
            units = units.display(),
            payload = payload.display(),
        );
        let console = std::fs::File::create(work.join("console.log")).unwrap();
        let nspawn = Command::new("bash")
            .args(["-c", &script])
            .stdin(Stdio::null())
            .stdout(console.try_clone().unwrap())
            .stderr(console)
            .spawn()
            .expect("bash");
        let mut c = Container {
            work,
            nspawn,
            leader: 0,
            cgroup,
        };
        let start = Instant::now();
        loop {
            if c.leader == 0 {
                c.leader = find_leader(c.nspawn.id()).unwrap_or(0);
            }
            if c.leader != 0 {
                let out = c.exec(&["systemctl", "is-system-running"]);
                let state = String::from_utf8_lossy(&out.stdout).trim().to_string();
                if state == "running" || state == "degraded" {
                    break;
                }
            }
            if let Some(st) = c.nspawn.try_wait().unwrap() {
                panic!("systemd-nspawn exited {st}: {}", c.console());
            }
            assert!(
                start.elapsed() < bound,
                "the container did not boot within {bound:?}: {}",
                c.console()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        c
    }

    /// The container's console (systemd's boot and shutdown messages).
    pub fn console(&self) -> String {
        std::fs::read_to_string(self.work.join("console.log")).unwrap_or_default()
    }

    /// Runs a command inside the container (every namespace of its PID 1).
    pub fn exec(&self, args: &[&str]) -> Output {
        Command::new("nsenter")
            .args(["-t", &self.leader.to_string(), "-a", "--"])
            .args(args)
            .output()
            .expect("nsenter")
    }

    /// A command's stdout, trimmed; panics with its output when it fails.
    pub fn ok(&self, args: &[&str]) -> String {
        let out = self.exec(args);
        assert!(
            out.status.success(),
            "{args:?}: {}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).trim().to_string()
    }

    /// A unit's property (`systemctl show -p NAME --value`).
    pub fn property(&self, unit: &str, name: &str) -> String {
        self.ok(&["systemctl", "show", "-p", name, "--value", unit])
    }

    /// The host's pid of the container's process `pid` (as the container numbers it).
    pub fn host_pid(&self, pid: u32) -> Option<u32> {
        for e in std::fs::read_dir("/proc").ok()?.flatten() {
            let Ok(host) = e.file_name().to_string_lossy().parse::<u32>() else {
                continue;
            };
            let Ok(status) = std::fs::read_to_string(e.path().join("status")) else {
                continue;
            };
            let ns: Vec<u32> = status
                .lines()
                .find_map(|l| l.strip_prefix("NSpid:"))
                .map(|v| {
                    v.split_whitespace()
                        .filter_map(|x| x.parse().ok())
                        .collect()
                })
                .unwrap_or_default();
            // In the container's namespace (one level below the host's), numbered `pid`.
            if ns.len() == 2 && ns[1] == pid && in_namespace_of(host, self.leader) {
                return Some(host);
            }
        }
        None
    }

    /// Every process in the container's cgroups (nspawn and all below it).
    fn cgroup_pids(&self) -> Vec<u32> {
        let mut out = Vec::new();
        for d in cgroup_dirs(&self.cgroup) {
            let list = Command::new("find")
                .arg(&d)
                .args(["-name", "cgroup.procs"])
                .output()
                .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
                .unwrap_or_default();
            for f in list.lines() {
                for p in std::fs::read_to_string(f)
                    .unwrap_or_default()
                    .split_whitespace()
                {
                    if let Ok(p) = p.parse() {
                        out.push(p);
                    }
                }
            }
        }
        out.sort();
        out.dedup();
        out
    }

    /// A path inside the container, as this host reaches it (through its PID 1's root).
    pub fn path(&self, inside: &str) -> PathBuf {
        PathBuf::from(format!("/proc/{}/root{inside}", self.leader))
    }
}

/// True when `pid` is in the PID namespace of `leader`.
fn in_namespace_of(pid: u32, leader: u32) -> bool {
    let ns = |p: u32| std::fs::read_link(format!("/proc/{p}/ns/pid")).ok();
    ns(pid).is_some() && ns(pid) == ns(leader)
}

/// The `systemd` process below `nspawn_shell` (bash -> unshare/bash -> systemd-nspawn ->
/// systemd).
fn find_leader(root: u32) -> Option<u32> {
    let children = |p: u32| -> Vec<u32> {
        std::fs::read_to_string(format!("/proc/{p}/task/{p}/children"))
            .unwrap_or_default()
            .split_whitespace()
            .filter_map(|c| c.parse().ok())
            .collect()
    };
    let comm = |p: u32| {
        std::fs::read_to_string(format!("/proc/{p}/comm"))
            .unwrap_or_default()
            .trim()
            .to_string()
    };
    let mut stack = vec![root];
    while let Some(p) = stack.pop() {
        for c in children(p) {
            if comm(c) == "systemd" && comm(p) == "systemd-nspawn" {
                return Some(c);
            }
            stack.push(c);
        }
    }
    None
}

impl Drop for Container {
    fn drop(&mut self) {
        if std::thread::panicking() && self.leader != 0 {
            let j = self.exec(&["journalctl", "--no-pager", "-n", "150"]);
            eprintln!(
                "the container's journal (last 150 lines):\n{}",
                String::from_utf8_lossy(&j.stdout)
            );
        }
        if self.leader != 0 {
            // SIGRTMIN+4 to systemd: power off (systemctl poweroff wants a bus).
            let _ = self.exec(&["kill", "-s", "SIGRTMIN+4", "1"]);
        }
        let start = Instant::now();
        while self.nspawn.try_wait().ok().flatten().is_none() {
            if start.elapsed() > Duration::from_secs(20) {
                // Whatever still runs in the container's cgroups (nspawn, its systemd, the
                // services) is killed, until none is left.
                for _ in 0..100 {
                    let pids = self.cgroup_pids();
                    if pids.is_empty() {
                        break;
                    }
                    for p in pids {
                        // SAFETY: kill takes plain integers; these pids are in our cgroup.
                        unsafe { libc::kill(p as libc::pid_t, libc::SIGKILL) };
                    }
                    std::thread::sleep(Duration::from_millis(50));
                }
                let _ = self.nspawn.kill();
                let _ = self.nspawn.wait();
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        for d in cgroup_dirs(&self.cgroup) {
            let _ = Command::new("find")
                .arg(&d)
                .args(["-depth", "-type", "d", "-exec", "rmdir", "{}", "+"])
                .status();
        }
        let _ = std::fs::remove_dir_all(&self.work);
    }
}
