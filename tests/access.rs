//! Who may use a deployed gripper, and what nobody else can do to it, with real local users
//! (created here; CI runs as root) and a domain as deployed: a tmpfs of its own, 2770, the
//! service user's and the group's (tests/common/domain.rs). The suite an attacker would write
//! (issue #22): a non-member who watches and squats names, one who fills the storage, a
//! member who kills clients in a loop, a member whose resources the daemon cannot open, a
//! member who damages segments; the other member's commands and telemetry never stop (no
//! state gap over 250 ms, 0 lost batches on a recorder) and `stop` always works, or, for
//! damage to the daemon's own segments, the daemon ramps to 0 V and exits for a restart.

mod common;

use common::domain::{TmpfsDomain, files_below, sim_config_in as config};
use common::users::{LocalUsers, as_user, public_bins, root_or_skip};
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The longest the daemon's state may pause while any client misbehaves (it publishes every
/// millisecond; this machine's host steals tens of ms at times).
const STATE_GAP_BOUND_MS: f64 = 250.0;

struct Setup {
    users: LocalUsers,
    service: String,
    member: String,
    /// A second member: the one who misbehaves.
    other: String,
    outsider: String,
    bins: PathBuf,
    domain: TmpfsDomain,
    name: String,
    config: PathBuf,
}

fn setup(tag: &str, max_clients: u32) -> Setup {
    let mut users = LocalUsers::new(tag);
    let service = users.service_user();
    let member = users.user("m", true);
    let other = users.user("n", true);
    let outsider = users.user("x", false);
    let bins = public_bins(&["microgripd", "gripctl", "microgrip-soak-client"]);
    let domain = TmpfsDomain::mount(tag, &service, &users.group, 32);
    let name = format!("{tag}-{}", std::process::id());
    let config = config(&name, &domain.dir, max_clients);
    Setup {
        users,
        service,
        member,
        other,
        outsider,
        bins,
        domain,
        name,
        config,
    }
}

impl Setup {
    fn dir(&self) -> &Path {
        &self.domain.dir
    }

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

    fn client(&self, user: &str, program: &str) -> Command {
        let mut c = as_user(user, &self.bins.join(program));
        c.env("MICROGRIP_DOMAIN", self.dir());
        c
    }

    fn gripctl(&self, user: &str, args: &[&str]) -> Output {
        self.client(user, "gripctl")
            .arg("--gripper")
            .arg(&self.name)
            .args(args)
            .output()
            .unwrap()
    }

    fn status_json(&self, user: &str) -> serde_json::Value {
        let out = self.gripctl(user, &["status", "--json"]);
        assert!(out.status.success(), "{}", text(&out));
        serde_json::from_slice(&out.stdout).unwrap()
    }

    fn prefix(&self) -> String {
        let text =
            std::fs::read_to_string(self.dir().join(format!("{}.domain", self.name))).unwrap();
        text.trim().strip_prefix("prefix=").unwrap().to_string()
    }

    /// A member's recorder (full-rate telemetry, fails on any lost batch) for `seconds`.
    fn recorder(&self, user: &str, seconds: f64) -> Child {
        let out = std::env::temp_dir().join(format!("{}-{user}.csv", self.name));
        self.client(user, "gripctl")
            .args(["--gripper", &self.name, "record", "--seconds"])
            .arg(format!("{seconds}"))
            .arg("--out")
            .arg(&out)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    }

    /// A member following the daemon's state for `seconds`: the longest gap.
    fn heartbeat(&self, user: &str, seconds: f64) -> Child {
        self.client(user, "microgrip-soak-client")
            .args(["--gripper", &self.name, "--heartbeat", "--seconds"])
            .arg(format!("{seconds}"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    }

    /// Files of the domain owned by `user`.
    fn files_of(&self, user: &str) -> Vec<PathBuf> {
        let uid = uid_of(user);
        self.domain
            .files()
            .into_iter()
            .filter(|f| std::fs::symlink_metadata(f).is_ok_and(|m| m.uid() == uid && m.is_file()))
            .collect()
    }
}

fn uid_of(user: &str) -> u32 {
    String::from_utf8_lossy(
        &Command::new("id")
            .args(["-u", user])
            .output()
            .unwrap()
            .stdout,
    )
    .trim()
    .parse()
    .unwrap()
}

impl Drop for Setup {
    fn drop(&mut self) {
        for u in [&self.service, &self.member, &self.other, &self.outsider] {
            let _ = Command::new("pkill").args(["-KILL", "-u", u]).status();
        }
        std::thread::sleep(Duration::from_millis(100));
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

/// The recorder lost nothing; the heartbeat never paused longer than the bound.
fn assert_never_stopped(recorder: Child, heartbeat: Child, what: &str) {
    let rec = recorder.wait_with_output().unwrap();
    assert!(
        rec.status.success(),
        "{what}: the recorder (a lost batch fails it): {}",
        text(&rec)
    );
    let hb = heartbeat.wait_with_output().unwrap();
    assert!(hb.status.success(), "{what}: the heartbeat: {}", text(&hb));
    let v: serde_json::Value = serde_json::from_slice(&hb.stdout).unwrap();
    let gap = v["max_gap_ms"].as_f64().unwrap();
    eprintln!(
        "{what}: the longest state gap {gap:.1} ms over {} states",
        v["states"]
    );
    assert!(
        gap < STATE_GAP_BOUND_MS,
        "{what}: the daemon's state paused {gap} ms"
    );
}

/// `gripctl stop` by `user` gets through in bounded time, and the daemon is off.
fn assert_stop_works(s: &Setup, user: &str, what: &str) {
    let t = Instant::now();
    let out = s.gripctl(user, &["stop"]);
    assert!(out.status.success(), "{what}: stop: {}", text(&out));
    assert!(
        t.elapsed() < Duration::from_secs(5),
        "{what}: stop took {:?}",
        t.elapsed()
    );
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(s.status_json(user)["mode"], "off", "{what}");
}

#[test]
fn a_member_commands_a_non_member_is_refused_and_the_daemon_does_not_notice() {
    if !root_or_skip("access") {
        return;
    }
    let s = setup("mgacc", 128);
    let daemon = s.start_daemon();
    // The member (primary group `users`, the domain's group as a supplementary one).
    let out = s.gripctl(&s.member, &["open", "95", "--wait", "0.05"]);
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("settled: opening 9"), "{}", text(&out));
    let before = s.status_json(&s.member);
    assert!((before["opening_um"].as_f64().unwrap() - 95.0).abs() < 0.05);
    // The outsider: refused, clearly, naming the group to ask for, for state and commands.
    for args in [&["status"][..], &["open", "90"][..], &["stop"][..]] {
        let out = s.gripctl(&s.outsider, args);
        assert_eq!(out.status.code(), Some(8), "{args:?}: {}", text(&out));
        let t = text(&out);
        assert!(
            t.contains("not accessible")
                && t.contains(&format!("only members of its group {}", s.users.group))
                && t.contains(&format!("usermod -aG {}", s.users.group)),
            "{t}"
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
    let s = setup("mgdup", 128);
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
fn a_non_member_can_neither_see_nor_create_nor_reach_anything_of_the_domain() {
    if !root_or_skip("access") {
        return;
    }
    let s = setup("mgperm", 128);
    let daemon = s.start_daemon();
    // A member's client leaves its resources in the domain while it watches.
    let mut watcher = s
        .client(&s.member, "gripctl")
        .args(["--gripper", &s.name, "watch", "--interval-ms", "100"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let prefix = s.prefix();
    // Every resource is a file of the domain: nothing of the prefix in /dev/shm.
    let in_shm: Vec<_> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| e.path())
        .collect();
    assert!(in_shm.is_empty(), "in /dev/shm: {in_shm:?}");
    let files = s.domain.files();
    assert!(files.len() >= 20, "{} files", files.len());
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
    // The outsider: cannot list the names (ls, inotify), create a file, read the prefix, or
    // open any file, the daemon's data segments included.
    let sh = |script: &str, arg: &Path| {
        as_user(&s.outsider, Path::new("/bin/sh"))
            .args(["-c", script, "sh"])
            .arg(arg)
            .output()
            .unwrap()
    };
    let root = s.dir().join("iox2");
    for (what, script, arg) in [
        ("list", "ls \"$1\"", root.clone()),
        ("create", ": > \"$1/x\"", root.clone()),
        (
            "read the prefix",
            "cat \"$1\"",
            s.dir().join(format!("{}.domain", s.name)),
        ),
    ] {
        let out = sh(script, &arg);
        assert!(
            !out.status.success(),
            "the outsider could {what}: {}",
            text(&out)
        );
        assert!(
            text(&out).contains("Permission denied"),
            "{what}: {}",
            text(&out)
        );
    }
    let inotify = sh(
        "python3 -c 'import ctypes,os,sys; l=ctypes.CDLL(None,use_errno=True); fd=l.inotify_init(); \
         r=l.inotify_add_watch(fd, sys.argv[1].encode(), 0x100); print(r, os.strerror(ctypes.get_errno())); \
         sys.exit(0 if r<0 else 1)' \"$1\"",
        &root,
    );
    assert!(
        inotify.status.success(),
        "the outsider watches the domain: {}",
        text(&inotify)
    );
    assert!(
        text(&inotify).contains("Permission denied"),
        "{}",
        text(&inotify)
    );
    for f in files.iter().filter(|f| f.is_file()) {
        let out = sh("head -c 1 \"$1\" >/dev/null || : >> \"$1\"", f);
        assert!(!out.status.success(), "{} is reachable", f.display());
    }
    let _ = watcher.kill();
    let _ = watcher.wait();
    assert!(s.gripctl(&s.member, &["status"]).status.success());
    stop(daemon);
}

#[test]
fn a_non_member_squatting_every_name_it_could_learn_blocks_nothing() {
    if !root_or_skip("access") {
        return;
    }
    let s = setup("mgsq", 128);
    let daemon = s.start_daemon();
    // Even told the prefix and every name of the domain (ls as root), the outsider can only
    // put files where the gripper does not look: /dev/shm (0666, world-writable), and not
    // into the domain. Issue #22: its 0644 squat files in /dev/shm blocked every new client
    // and `gripctl stop` (rc 4), 0666 ones hung it for 20 s.
    let names: Vec<String> = s
        .domain
        .files()
        .iter()
        .filter_map(|f| f.file_name().map(|n| n.to_string_lossy().into_owned()))
        .collect();
    let mut squatted = 0;
    for n in &names {
        let out = as_user(&s.outsider, Path::new("/bin/sh"))
            .args(["-c", "umask 0; : > \"/dev/shm/$1\"", "sh", n])
            .output()
            .unwrap();
        if out.status.success() {
            squatted += 1;
        }
    }
    assert!(squatted >= 20, "{squatted} names squatted");
    let rec = s.recorder(&s.member, 2.0);
    let hb = s.heartbeat(&s.member, 2.0);
    // New clients of both members come and go, a member commands.
    for k in 0..5 {
        let user = if k % 2 == 0 { &s.member } else { &s.other };
        let out = s.gripctl(user, &["open", "96", "--wait", "0.05"]);
        assert!(out.status.success(), "client {k}: {}", text(&out));
    }
    assert_never_stopped(rec, hb, "squatting");
    assert_stop_works(&s, &s.member, "squatting");
    stop(daemon);
    for n in &names {
        let _ = std::fs::remove_file(format!("/dev/shm/{n}"));
    }
}

#[test]
fn dead_and_departed_clients_of_any_member_are_reclaimed() {
    if !root_or_skip("access") {
        return;
    }
    // Four connection slots. Issue #22: four member clients killed (SIGKILL, Ctrl-C) left
    // their slots taken, and every member got "at its capacity" until the daemon restarted.
    let s = setup("mgdead", 4);
    let daemon = s.start_daemon();
    let baseline = s.files_of(&s.other).len();
    for (round, how) in ["SIGKILL", "SIGINT", "clean"]
        .iter()
        .cycle()
        .take(9)
        .enumerate()
    {
        // Fill the slots with the other member's watchers, then end them.
        let mut watchers: Vec<Child> = (0..3)
            .map(|_| {
                let mut c = s.client(&s.other, "gripctl");
                c.args(["--gripper", &s.name, "watch", "--interval-ms", "50"])
                    .args(if *how == "clean" {
                        &["--count", "3"][..]
                    } else {
                        &[][..]
                    })
                    .stdout(Stdio::null())
                    .stderr(Stdio::null());
                // Ctrl-C as a terminal delivers it: SIGINT at its default action. A test run
                // in the background (a non-interactive shell's `&`) inherits SIGINT ignored,
                // and the watcher would never end.
                // SAFETY: signal() is async-signal-safe, as pre_exec requires.
                unsafe {
                    c.pre_exec(|| {
                        libc::signal(libc::SIGINT, libc::SIG_DFL);
                        Ok(())
                    });
                }
                c.spawn().unwrap()
            })
            .collect();
        std::thread::sleep(Duration::from_millis(400));
        for w in &mut watchers {
            match *how {
                "SIGKILL" => {
                    let _ = w.kill();
                }
                // SAFETY: kill takes plain integers; the pid is our child (setpriv execs).
                "SIGINT" => unsafe {
                    libc::kill(w.id() as i32, libc::SIGINT);
                },
                _ => {}
            }
            let t = Instant::now();
            while w.try_wait().unwrap().is_none() {
                if t.elapsed() > Duration::from_secs(5) {
                    let _ = w.kill();
                    panic!("round {round}: a watcher did not end on {how}");
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        // The daemon reclaims within its half-second look, with no other client about:
        // the other member's files go (a departed client removes its own).
        let t = Instant::now();
        while s.files_of(&s.other).len() > baseline {
            assert!(
                t.elapsed() < Duration::from_secs(3),
                "round {round} ({how}): left behind: {:?}",
                s.files_of(&s.other)
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        // A member's next client gets in.
        let t = Instant::now();
        loop {
            let out = s.gripctl(&s.member, &["open", "97", "--wait", "0.05"]);
            if out.status.success() {
                break;
            }
            assert!(
                t.elapsed() < Duration::from_secs(3),
                "round {round} ({how}): {}",
                text(&out)
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
    // Nothing of theirs is left: the daemon removed the files of the other member's dead
    // and departed clients (the domain is not sticky).
    let t = Instant::now();
    while s.files_of(&s.other).len() > baseline {
        assert!(
            t.elapsed() < Duration::from_secs(3),
            "left behind: {:?}",
            s.files_of(&s.other)
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let st = s.status_json(&s.member);
    assert_eq!(st["fault"], serde_json::Value::Null);
    // The six rounds of dead watchers (18 nodes) were reclaimed by the daemon, not by chance.
    let reclaimed = st["clients_reclaimed"].as_u64().unwrap();
    eprintln!("dead clients: {reclaimed} reclaimed by the daemon");
    assert!(reclaimed >= 18, "{st}");
    stop(daemon);
}

#[test]
fn a_thousand_client_runs_leave_nothing_behind() {
    if !root_or_skip("access") {
        return;
    }
    // Issue #22: 80 clean `gripctl status` runs left 212 files (4.2 MB) in /dev/shm, for
    // good. Here 1000, four at a time, by a member who is not the daemon's user.
    let s = setup("mgleak", 128);
    let daemon = s.start_daemon();
    let count = |s: &Setup| s.domain.files().len();
    std::thread::sleep(Duration::from_millis(300));
    let before = count(&s);
    let runs = 1000;
    let t = Instant::now();
    std::thread::scope(|scope| {
        for worker in 0..4 {
            let s = &s;
            scope.spawn(move || {
                for _ in 0..runs / 4 {
                    let out = s.gripctl(&s.member, &["status"]);
                    assert!(out.status.success(), "worker {worker}: {}", text(&out));
                }
            });
        }
    });
    eprintln!("{runs} client runs in {:.1} s", t.elapsed().as_secs_f64());
    let settle = Instant::now();
    while count(&s) > before {
        assert!(
            settle.elapsed() < Duration::from_secs(3),
            "{} files after, {before} before",
            count(&s)
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(
        s.files_of(&s.member).is_empty(),
        "{:?}",
        s.files_of(&s.member)
    );
    // Nor anywhere else a client could have put something (iceoryx2's default places).
    let member = uid_of(&s.member);
    let elsewhere: Vec<PathBuf> = ["/dev/shm", "/tmp/iceoryx2"]
        .iter()
        .flat_map(|d| files_below(Path::new(d)))
        .filter(|f| std::fs::symlink_metadata(f).is_ok_and(|m| m.uid() == member))
        .collect();
    assert!(
        elsewhere.is_empty(),
        "the member's clients left {elsewhere:?}"
    );
    eprintln!(
        "{runs} client runs: {} files in the domain before, {} after",
        before,
        count(&s)
    );
    stop(daemon);
    // After the daemon's clean exit: only its persistent node counter is left.
    let left: Vec<_> = s
        .domain
        .files()
        .into_iter()
        .filter(|f| f.is_file())
        .collect();
    assert!(
        left.iter().all(|f| {
            let n = f.file_name().unwrap().to_string_lossy();
            n.ends_with(".global_mgmt") || n.ends_with(".domain")
        }),
        "{left:?}"
    );
}

#[test]
fn a_client_whose_resources_the_daemon_cannot_open_is_dropped_and_never_waited_for() {
    if !root_or_skip("access") {
        return;
    }
    // Issue #22: a member's client whose segments the daemon could not open (the Python
    // wheel's owner-only ones) froze the IPC thread for 2 s at each attempt: another
    // member's watcher declared the daemon gone, ~22 000 samples were dropped. Here every file
    // the other member's clients create is made owner-only as soon as it appears (root, in a
    // tight loop), and its clients keep coming, so the daemon keeps meeting resources it
    // cannot open.
    let s = setup("mgstall", 128);
    let daemon = s.start_daemon();
    let rec = s.recorder(&s.member, 4.0);
    let hb = s.heartbeat(&s.member, 4.0);
    std::thread::sleep(Duration::from_millis(200));
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let closer = {
        let done = done.clone();
        let uid = uid_of(&s.other);
        let domain = s.dir().to_path_buf();
        std::thread::spawn(move || {
            let mut closed = 0u64;
            while !done.load(std::sync::atomic::Ordering::Relaxed) {
                for f in files_below(&domain) {
                    if let Ok(m) = std::fs::symlink_metadata(&f)
                        && m.uid() == uid
                        && m.is_file()
                        && m.mode() & 0o077 != 0
                        && std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o600))
                            .is_ok()
                    {
                        closed += 1;
                    }
                }
                std::thread::sleep(Duration::from_micros(100));
            }
            closed
        })
    };
    let t = Instant::now();
    let mut attempts = 0;
    while t.elapsed() < Duration::from_millis(3000) {
        attempts += 1;
        let _ = s
            .client(&s.other, "gripctl")
            .args([
                "--gripper",
                &s.name,
                "watch",
                "--interval-ms",
                "20",
                "--count",
                "3",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
        if s.status_json(&s.member)["connections_dropped"]
            .as_u64()
            .unwrap()
            > 2
        {
            break;
        }
    }
    done.store(true, std::sync::atomic::Ordering::Relaxed);
    let closed = closer.join().unwrap();
    eprintln!("unopenable resources: {closed} files made owner-only over {attempts} clients");
    assert_never_stopped(rec, hb, "unopenable resources");
    let st = s.status_json(&s.member);
    assert_eq!(st["samples_dropped"], 0, "{st}");
    assert!(
        st["connections_dropped"].as_u64().unwrap() > 0,
        "the daemon never met the unopenable resources: {st}"
    );
    assert_stop_works(&s, &s.member, "unopenable resources");
    stop(daemon);
}

#[test]
fn full_storage_stops_no_member_and_says_so() {
    if !root_or_skip("access") {
        return;
    }
    let s = setup("mgfull", 128);
    let daemon = s.start_daemon();
    let rec = s.recorder(&s.member, 3.0);
    let hb = s.heartbeat(&s.member, 3.0);
    std::thread::sleep(Duration::from_millis(300));
    // A non-member fills what it can: /dev/shm is not the domain's, and the domain's tmpfs it
    // cannot write at all.
    let out = as_user(&s.outsider, Path::new("/bin/sh"))
        .args(["-c", "fallocate -l 64M /dev/shm/mg-filler-$$ && echo $$"])
        .output()
        .unwrap();
    let filler = format!(
        "/dev/shm/mg-filler-{}",
        String::from_utf8_lossy(&out.stdout).trim()
    );
    let out = as_user(&s.outsider, Path::new("/bin/sh"))
        .args(["-c", "fallocate -l 1M \"$1/x\"", "sh"])
        .arg(s.dir())
        .output()
        .unwrap();
    assert!(!out.status.success(), "the outsider wrote into the domain");
    // A member fills the group's own tmpfs (its size= bound keeps it to the group): what runs
    // goes on; a new client is refused with what happened, never a SIGBUS.
    let big = s.dir().join("filler");
    let out = as_user(&s.other, Path::new("/bin/sh"))
        .args([
            "-c",
            "dd if=/dev/zero of=\"$1\" bs=1M 2>/dev/null; true",
            "sh",
        ])
        .arg(&big)
        .output()
        .unwrap();
    assert!(out.status.success());
    let out = s.gripctl(&s.member, &["status"]);
    assert_eq!(out.status.code(), Some(9), "{}", text(&out));
    assert!(
        text(&out).contains("is full") && text(&out).contains("du -ah"),
        "{}",
        text(&out)
    );
    assert_never_stopped(rec, hb, "full storage");
    // A stop needs no new segment of the member's: it gets through a full domain.
    let out = s.gripctl(&s.member, &["stop"]);
    assert!(
        out.status.success(),
        "stop in a full domain: {}",
        text(&out)
    );
    // A restart into a full domain says so and ends, instead of dying by SIGBUS in a loop.
    let err = stop(daemon);
    assert!(!err.contains("SIGBUS"), "{err}");
    // Its clean exit freed its own segments: the member fills that room too.
    let out = as_user(&s.other, Path::new("/bin/sh"))
        .args([
            "-c",
            "dd if=/dev/zero of=\"$1\" bs=64k oflag=append conv=notrunc 2>/dev/null; true",
            "sh",
        ])
        .arg(&big)
        .output()
        .unwrap();
    assert!(out.status.success());
    let out = s
        .daemon_cmd(&s.service, &["--run-ticks", "100"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    assert!(text(&out).contains("is full"), "{}", text(&out));
    assert!(out.status.signal_none(), "{}", text(&out));
    // Room again: it starts.
    std::fs::remove_file(&big).unwrap();
    let daemon = s.start_daemon();
    stop(daemon);
    let _ = std::fs::remove_file(&filler);
}

trait SignalNone {
    fn signal_none(&self) -> bool;
}

impl SignalNone for std::process::ExitStatus {
    fn signal_none(&self) -> bool {
        use std::os::unix::process::ExitStatusExt;
        self.signal().is_none()
    }
}

#[test]
fn a_damaged_segment_ends_in_the_ramp_and_an_exit_for_a_restart() {
    if !root_or_skip("access") {
        return;
    }
    // Issue #22: truncating a `.data` segment gave the daemon SIGBUS, random bytes in a
    // `.dynamic` segment SIGSEGV: the real-time process died at its last voltage. Now the IPC
    // side is lost, the loop ramps both outputs to 0 V and the daemon exits 1.
    for damage in ["truncate", "scribble"] {
        let s = setup(
            if damage == "truncate" {
                "mgtrunc"
            } else {
                "mgscrib"
            },
            128,
        );
        let mut daemon = s.start_daemon();
        let out = s.gripctl(&s.member, &["open", "95", "--wait", "0.05"]);
        assert!(out.status.success(), "{}", text(&out));
        let service_uid: u32 = String::from_utf8_lossy(
            &Command::new("id")
                .args(["-u", &s.service])
                .output()
                .unwrap()
                .stdout,
        )
        .trim()
        .parse()
        .unwrap();
        let kind = if damage == "truncate" {
            ".data"
        } else {
            ".dynamic"
        };
        let targets: Vec<PathBuf> = s
            .domain
            .files()
            .into_iter()
            .filter(|f| {
                f.to_string_lossy().ends_with(kind)
                    && std::fs::metadata(f).is_ok_and(|m| m.uid() == service_uid)
            })
            .collect();
        assert!(!targets.is_empty(), "no daemon {kind} segment");
        let t = Instant::now();
        for f in &targets {
            let script = if damage == "truncate" {
                "truncate -s 0 \"$1\""
            } else {
                "head -c 65536 /dev/urandom | dd of=\"$1\" conv=notrunc 2>/dev/null"
            };
            let out = as_user(&s.member, Path::new("/bin/sh"))
                .args(["-c", script, "sh"])
                .arg(f)
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "{damage} {}: {}",
                f.display(),
                text(&out)
            );
        }
        // Contained: the daemon says what happened, ramps, and exits 1, bounded.
        let (status, err) = common::wait_child_exit(&mut daemon, Duration::from_secs(15));
        eprintln!("{damage}: exit {status} after {:?}", t.elapsed());
        assert!(
            status.signal_none(),
            "{damage}: killed by a signal: {status}\n{err}"
        );
        assert_eq!(status.code(), Some(1), "{damage}: {err}");
        assert!(
            err.contains("stopped after"),
            "{damage}: the loop did not end by its ramp:\n{err}"
        );
        assert!(
            err.contains("ramping") || err.contains("ramping down"),
            "{damage}: {err}"
        );
    }
}

#[test]
fn a_foreign_or_damaged_resource_is_refused_within_a_bound_never_a_hang() {
    if !root_or_skip("access") {
        return;
    }
    let s = setup("mgdmg", 128);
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
    let global = s
        .domain
        .files()
        .into_iter()
        .find(|p| {
            let n = p.file_name().unwrap().to_string_lossy().into_owned();
            n.starts_with(&prefix) && n.ends_with(".global_mgmt")
        })
        .expect("the node counter persists");
    // 1. Put there under the daemon's new prefix by someone (a member: nobody else can):
    // refused at once, naming it.
    let start = |s: &Setup| {
        s.daemon_cmd(
            &s.service,
            &["--inject-ipc-prefix", &prefix, "--run-ticks", "100"],
        )
        .output()
        .unwrap()
    };
    // (The daemon removes its own earlier run's files; the injected prefix is the same, so
    // it is "new" to it only once its domain file names another.)
    std::fs::write(
        s.dir().join(format!("{}.domain", s.name)),
        "prefix=mgother_\n",
    )
    .unwrap();
    std::fs::remove_file(&global).unwrap();
    let out = as_user(&s.member, Path::new("/bin/sh"))
        .args(["-c", ": > \"$1\"", "sh"])
        .arg(&global)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let t = Instant::now();
    let out = start(&s);
    assert_eq!(out.status.code(), Some(78), "{}", text(&out));
    assert!(text(&out).contains("is not the domain's"), "{}", text(&out));
    assert!(t.elapsed() < Duration::from_secs(5));
    let _ = std::fs::remove_file(&global);
}

#[test]
fn an_untrusted_domain_directory_is_refused() {
    if !root_or_skip("access") {
        return;
    }
    let s = setup("mgdir", 128);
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
    std::fs::set_permissions(s.dir(), std::fs::Permissions::from_mode(0o2777)).unwrap();
    refuse("gives others access");
    // Someone else's.
    std::fs::set_permissions(s.dir(), std::fs::Permissions::from_mode(0o2770)).unwrap();
    let st = Command::new("chown")
        .arg(&s.outsider)
        .arg(s.dir())
        .status()
        .unwrap();
    assert!(st.success());
    refuse("belongs to uid");
    let st = Command::new("chown")
        .arg(&s.service)
        .arg(s.dir())
        .status()
        .unwrap();
    assert!(st.success());
    // On a disk, not a tmpfs: its shared memory would be written out.
    let disk = s.config.with_extension("disk");
    let _ = std::fs::remove_dir_all(&disk);
    std::fs::create_dir(&disk).unwrap();
    std::fs::set_permissions(&disk, std::fs::Permissions::from_mode(0o2770)).unwrap();
    let st = Command::new("chown")
        .arg(format!("{}:{}", s.service, s.users.group))
        .arg(&disk)
        .status()
        .unwrap();
    assert!(st.success());
    let text_cfg = std::fs::read_to_string(&s.config)
        .unwrap()
        .replace(&s.dir().display().to_string(), &disk.display().to_string());
    std::fs::write(&s.config, text_cfg).unwrap();
    refuse("not on a tmpfs");
    let _ = std::fs::remove_dir_all(&disk);
}
