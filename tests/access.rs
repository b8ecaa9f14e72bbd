//! Who may use a deployed gripper, with real local users (created here; CI runs as root): a
//! member of the domain's group commands and reads back; a non-member is refused clearly and
//! the daemon does not notice; a non-member cannot start a daemon of the same name; nothing of
//! the domain is reachable by others; a squatter of an earlier run's names, a foreign or
//! damaged segment, an untrusted domain directory each end in a clear refusal within a
//! bounded time, never a hang (docs/deployment.md).

mod common;

use common::users::{LocalUsers, as_user, public_bins, root_or_skip};
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// A domain directory owned by `owner`:`group`, mode 2770.
fn domain_dir(tag: &str, owner: &str, group: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mg-domain-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir(&dir).unwrap();
    let st = Command::new("chown")
        .arg(format!("{owner}:{group}"))
        .arg(&dir)
        .status()
        .unwrap();
    assert!(st.success());
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o2770)).unwrap();
    dir
}

/// `config/sim.ron` serving `name` in the domain `dir`, readable by everyone.
fn config(name: &str, dir: &Path) -> PathBuf {
    let path = std::env::temp_dir().join(format!("{name}.ron"));
    let from = "        name: \"default\",\n";
    assert!(microgrip_config::EMBEDDED_SIM_RON.contains(from));
    let text = microgrip_config::EMBEDDED_SIM_RON.replacen(
        from,
        &format!(
            "        name: \"{name}\",\n        domain: Dir(\"{}\"),\n",
            dir.display()
        ),
        1,
    );
    std::fs::write(&path, text).unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
    path
}

struct Setup {
    users: LocalUsers,
    service: String,
    member: String,
    outsider: String,
    bins: PathBuf,
    dir: PathBuf,
    name: String,
    config: PathBuf,
}

fn setup(tag: &str) -> Setup {
    let mut users = LocalUsers::new(tag);
    let service = users.service_user();
    let member = users.user("m", true);
    let outsider = users.user("x", false);
    let bins = public_bins(&["microgripd", "gripctl"]);
    let dir = domain_dir(tag, &service, &users.group);
    let name = format!("{tag}-{}", std::process::id());
    let config = config(&name, &dir);
    Setup {
        users,
        service,
        member,
        outsider,
        bins,
        dir,
        name,
        config,
    }
}

impl Setup {
    fn daemon_cmd(&self, user: &str, extra: &[&str]) -> Command {
        let mut c = as_user(user, &self.bins.join("microgripd"));
        c.arg("--config")
            .arg(&self.config)
            .args(["--status-interval-s", "60"])
            .args(extra)
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        c
    }

    /// The real daemon, as the service user; waits until a member can see it.
    fn start_daemon(&self) -> Child {
        let mut child = self.daemon_cmd(&self.service, &[]).spawn().unwrap();
        let start = Instant::now();
        loop {
            if self.gripctl(&self.member, &["status"]).status.success() {
                return child;
            }
            if let Some(st) = child.try_wait().unwrap() {
                let out = child.wait_with_output().unwrap();
                panic!(
                    "daemon exited {st}: {}",
                    String::from_utf8_lossy(&out.stderr)
                );
            }
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "the daemon did not come up"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    fn gripctl(&self, user: &str, args: &[&str]) -> Output {
        as_user(user, &self.bins.join("gripctl"))
            .env("MICROGRIP_DOMAIN", &self.dir)
            .arg("--gripper")
            .arg(&self.name)
            .args(args)
            .output()
            .unwrap()
    }

    fn status_json(&self, user: &str) -> serde_json::Value {
        let out = self.gripctl(user, &["status", "--json"]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).unwrap()
    }

    fn prefix(&self) -> String {
        let text = std::fs::read_to_string(self.dir.join(format!("{}.domain", self.name))).unwrap();
        text.trim().strip_prefix("prefix=").unwrap().to_string()
    }
}

impl Drop for Setup {
    fn drop(&mut self) {
        let _ = Command::new("pkill")
            .args(["-KILL", "-u", &self.service])
            .status();
        std::thread::sleep(Duration::from_millis(100));
        let _ = std::fs::remove_dir_all(&self.dir);
        let _ = std::fs::remove_file(&self.config);
        let _ = &self.users;
    }
}

fn stop(child: Child) -> String {
    // SAFETY: kill takes plain integers; the pid is our child (setpriv execs the daemon).
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let out = child.wait_with_output().unwrap();
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[test]
fn a_member_commands_a_non_member_is_refused_and_the_daemon_does_not_notice() {
    if !root_or_skip("access") {
        return;
    }
    let s = setup("mgacc");
    let daemon = s.start_daemon();
    // The member (primary group `users`, the domain's group as a supplementary one).
    let out = s.gripctl(&s.member, &["open", "95", "--wait", "0.05"]);
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("settled: opening 9"), "{}", text(&out));
    let before = s.status_json(&s.member);
    assert!((before["opening_um"].as_f64().unwrap() - 95.0).abs() < 0.05);
    // The outsider: refused, clearly, for state and for commands.
    for args in [&["status"][..], &["open", "90"][..], &["stop"][..]] {
        let out = s.gripctl(&s.outsider, args);
        assert_eq!(out.status.code(), Some(8), "{args:?}: {}", text(&out));
        assert!(
            text(&out).contains("not accessible") && text(&out).contains("only members"),
            "{}",
            text(&out)
        );
    }
    // Unnoticed: same opening, no fault, no rejection counted, still the same daemon.
    let after = s.status_json(&s.member);
    assert_eq!(after["fault"], serde_json::Value::Null);
    assert_eq!(after["commands_rejected"], before["commands_rejected"]);
    assert_eq!(after["daemon_pid"], before["daemon_pid"]);
    assert!((after["opening_um"].as_f64().unwrap() - 95.0).abs() < 0.05);
    let err = stop(daemon);
    assert!(
        !err.contains("ipc:"),
        "the daemon reported something: {err}"
    );
}

#[test]
fn a_non_member_cannot_start_a_daemon_of_the_same_name() {
    if !root_or_skip("access") {
        return;
    }
    let s = setup("mgdup");
    let daemon = s.start_daemon();
    let pid = s.status_json(&s.member)["daemon_pid"].clone();
    let t = Instant::now();
    let out = s
        .daemon_cmd(&s.outsider, &["--run-ticks", "1000"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(78), "{}", text(&out));
    assert!(
        text(&out).contains("refusing the gripper domain"),
        "{}",
        text(&out)
    );
    assert!(t.elapsed() < Duration::from_secs(5));
    // The real one keeps serving.
    let out = s.gripctl(&s.member, &["open", "96", "--wait", "0.05"]);
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.status_json(&s.member)["daemon_pid"], pid);
    stop(daemon);
}

#[test]
fn nothing_of_the_domain_is_reachable_by_others() {
    if !root_or_skip("access") {
        return;
    }
    let s = setup("mgperm");
    let daemon = s.start_daemon();
    // A member's client leaves its resources in the domain while it watches.
    let mut watcher = as_user(&s.member, &s.bins.join("gripctl"))
        .env("MICROGRIP_DOMAIN", &s.dir)
        .args(["--gripper", &s.name, "watch", "--interval-ms", "100"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let prefix = s.prefix();
    let mut files: Vec<PathBuf> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| e.path())
        .collect();
    let shm_count = files.len();
    let mut stack = vec![s.dir.clone()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            if e.file_type().unwrap().is_dir() {
                stack.push(e.path());
            }
            files.push(e.path());
        }
    }
    assert!(shm_count >= 10, "{shm_count} segments");
    let owners: std::collections::BTreeSet<u32> = files
        .iter()
        .map(|f| std::fs::symlink_metadata(f).unwrap().uid())
        .collect();
    assert!(owners.len() >= 2, "the member's resources are there too");
    for f in &files {
        let m = std::fs::symlink_metadata(f).unwrap();
        assert_eq!(m.mode() & 0o007, 0, "{} is {:o}", f.display(), m.mode());
        assert_eq!(m.gid(), s.users.gid, "{} has gid {}", f.display(), m.gid());
    }
    // The outsider can neither read nor write (nor truncate) any of it, the node counter
    // segment included.
    let global = files
        .iter()
        .find(|f| f.to_string_lossy().ends_with(".global_mgmt"))
        .expect("the domain's node counter segment");
    let size = std::fs::metadata(global).unwrap().len();
    for f in files.iter().filter(|f| f.starts_with("/dev/shm")) {
        let out = as_user(&s.outsider, Path::new("/bin/sh"))
            .args(["-c", "head -c 1 \"$1\" >/dev/null && : >> \"$1\"", "sh"])
            .arg(f)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{} is reachable", f.display());
    }
    let out = as_user(&s.outsider, Path::new("/bin/sh"))
        .args(["-c", ": > \"$1\"", "sh"])
        .arg(global)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert_eq!(std::fs::metadata(global).unwrap().len(), size, "truncated");
    let _ = watcher.kill();
    let _ = watcher.wait();
    // Still serving.
    assert!(s.gripctl(&s.member, &["status"]).status.success());
    stop(daemon);
}

#[test]
fn squatting_an_earlier_runs_names_does_not_block_a_restart() {
    if !root_or_skip("access") {
        return;
    }
    let s = setup("mgsq");
    let daemon = s.start_daemon();
    let old = s.prefix();
    let names: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&old))
        .collect();
    stop(daemon);
    // The outsider saw the names (`ls /dev/shm` shows them) and takes every one the clean
    // exit freed, world-writable.
    let mut squatted = 0;
    for n in names
        .iter()
        .filter(|n| !Path::new("/dev/shm").join(n).exists())
    {
        let out = as_user(&s.outsider, Path::new("/bin/sh"))
            .args(["-c", "umask 0; : > \"/dev/shm/$1\"", "sh", n])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", text(&out));
        squatted += 1;
    }
    assert!(squatted >= 5, "{squatted} names squatted");
    let daemon = s.start_daemon();
    assert_ne!(s.prefix(), old, "a new prefix each start");
    let out = s.gripctl(&s.member, &["open", "95", "--wait", "0.05"]);
    assert!(out.status.success(), "{}", text(&out));
    stop(daemon);
    for n in &names {
        let _ = std::fs::remove_file(format!("/dev/shm/{n}"));
    }
}

#[test]
fn a_foreign_or_damaged_segment_is_refused_within_a_bound_never_a_hang() {
    if !root_or_skip("access") {
        return;
    }
    let s = setup("mgdmg");
    // A prefix the test knows (fault injection), and the domain's node counter at its name.
    let prefix = format!("mg{}t_", std::process::id());
    let first = s
        .daemon_cmd(
            &s.service,
            &["--inject-ipc-prefix", &prefix, "--run-ticks", "100"],
        )
        .output()
        .unwrap();
    assert!(first.status.success(), "{}", text(&first));
    let global = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| {
            let n = p.file_name().unwrap().to_string_lossy().into_owned();
            n.starts_with(&prefix) && n.ends_with(".global_mgmt")
        })
        .expect("the node counter persists");
    // 1. Put there by someone else: refused at once, naming it.
    std::fs::remove_file(&global).unwrap();
    let out = as_user(&s.outsider, Path::new("/bin/sh"))
        .args(["-c", "umask 0; : > \"$1\"", "sh"])
        .arg(&global)
        .output()
        .unwrap();
    assert!(out.status.success());
    let t = Instant::now();
    let out = s
        .daemon_cmd(
            &s.service,
            &["--inject-ipc-prefix", &prefix, "--run-ticks", "100"],
        )
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(78), "{}", text(&out));
    assert!(text(&out).contains("is not the domain's"), "{}", text(&out));
    assert!(t.elapsed() < Duration::from_secs(5));
    // 2. Damaged by a member (empty, the domain's group): iceoryx2 would wait for it forever;
    // the set-up bound ends the start with a message.
    std::fs::remove_file(&global).unwrap();
    let out = as_user(&s.member, Path::new("/bin/sh"))
        .args(["-c", "umask 007; : > \"$1\" && chgrp \"$2\" \"$1\"", "sh"])
        .arg(&global)
        .arg(&s.users.group)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let t = Instant::now();
    let mut c = s.daemon_cmd(
        &s.service,
        &["--inject-ipc-prefix", &prefix, "--run-ticks", "100"],
    );
    let mut child = c.spawn().unwrap();
    // Bounded, never a hang: 30 s covers the 10 s set-up bound with room.
    let (status, err) = common::wait_child_exit(&mut child, Duration::from_secs(30));
    eprintln!("damaged segment: exit {status} after {:?}", t.elapsed());
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(err.contains("did not finish within"), "{err}");
    let _ = std::fs::remove_file(&global);
    for e in std::fs::read_dir("/dev/shm").unwrap().flatten() {
        if e.file_name().to_string_lossy().starts_with(&prefix) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

#[test]
fn an_untrusted_domain_directory_is_refused() {
    if !root_or_skip("access") {
        return;
    }
    let s = setup("mgdir");
    let refuse = |why: &str| {
        let t = Instant::now();
        let out = s
            .daemon_cmd(&s.service, &["--run-ticks", "100"])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(78), "{why}: {}", text(&out));
        assert!(text(&out).contains(why), "{}", text(&out));
        assert!(t.elapsed() < Duration::from_secs(5));
    };
    // Others may enter it.
    std::fs::set_permissions(&s.dir, std::fs::Permissions::from_mode(0o2777)).unwrap();
    refuse("gives others access");
    // Someone else's.
    std::fs::set_permissions(&s.dir, std::fs::Permissions::from_mode(0o2770)).unwrap();
    let st = Command::new("chown")
        .arg(&s.outsider)
        .arg(&s.dir)
        .status()
        .unwrap();
    assert!(st.success());
    refuse("belongs to uid");
    // A symlink to the real one.
    let st = Command::new("chown")
        .arg(&s.service)
        .arg(&s.dir)
        .status()
        .unwrap();
    assert!(st.success());
    let real = s.dir.with_extension("real");
    std::fs::rename(&s.dir, &real).unwrap();
    std::os::unix::fs::symlink(&real, &s.dir).unwrap();
    refuse("not a directory");
    std::fs::remove_file(&s.dir).unwrap();
    std::fs::rename(&real, &s.dir).unwrap();
}
