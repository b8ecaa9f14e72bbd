//! The unit under a real systemd: systemd 252 as PID 1 in systemd-nspawn over this machine's
//! root (tests/common/nspawn.rs), the unit installed by `deploy/install.sh` with its rendered
//! hardening unchanged, the daemon on the emulated card (a drop-in adds the interposer's
//! environment and the card's own unit). Shown for real, with a timeline: READY=1 only after
//! the set-up, STATUS= in `systemctl status`, SCHED_FIFO and mlockall through the service
//! user's capabilities, a member commanding while a non-member is refused, `systemctl stop`
//! ramping both outputs to 0 V within the unit's timeout, SIGKILL parked by ExecStopPost, a
//! stalled control thread killed by the watchdog, parked and restarted, and a bad config
//! exiting 78 without a restart. Needs root (CI runs as root).

mod common;

use common::nspawn::Container;
use common::ptrace::ThreadStop;
use common::users::root_or_skip;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const ROOT: &str = env!("MICROGRIP_ROOT");

/// What the container needs, read-only at /opt/payload: the binaries, the deploy scripts
/// with what they install, and the configs.
fn payload(dir: &Path) -> PathBuf {
    let _ = std::fs::remove_dir_all(dir);
    for sub in ["bin", "deploy", "docs", "config"] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
    }
    for b in ["microgripd", "gripctl", "microgrip-card"] {
        std::fs::copy(common::bin(b), dir.join("bin").join(b)).unwrap();
    }
    std::fs::copy(
        common::preload_library(),
        dir.join("bin/libmicrogrip_comedi_preload.so"),
    )
    .unwrap();
    for f in [
        "deploy/install.sh",
        "deploy/uninstall.sh",
        "docs/deployment.md",
        "README.md",
        "config/card.ron",
    ] {
        std::fs::copy(format!("{ROOT}/{f}"), dir.join(f)).unwrap();
    }
    // The emulated card's config, deployed: the domain of a deployed gripper, real time
    // required (the service user gets it through its capabilities).
    let hil = std::fs::read_to_string(format!("{ROOT}/config/hil.ron")).unwrap();
    let ci = hil
        .replacen("require_realtime: false,", "require_realtime: true,", 1)
        .replacen(
            "        name: \"default\",\n",
            "        name: \"ci\",\n        domain: Dir(\"/run/microgrip\"),\n",
            1,
        );
    assert!(ci.contains("name: \"ci\"") && ci.contains("require_realtime: true"));
    std::fs::write(dir.join("config/ci.ron"), ci).unwrap();
    std::fs::write(
        dir.join("config/broken.ron"),
        hil.replacen("rate_hz: 20000,", "rate_hz: 7,", 1),
    )
    .unwrap();
    dir.to_path_buf()
}

/// The container's /etc/systemd/system before the install: the emulated card's unit, and a
/// drop-in that gives the daemon the interposer (the installed unit itself is untouched).
fn units(dir: &Path) -> PathBuf {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir.join("microgripd.service.d")).unwrap();
    std::fs::write(
        dir.join("microgrip-card.service"),
        "[Unit]\nDescription=the emulated DAQ card\n\n[Service]\n\
         # Its registers belong to the service's group, as a card's device node would.\n\
         Group=microgrip\nUMask=0007\n\
         # The unit binds the device node into its private /dev: a placeholder for it.\n\
         ExecStartPre=/bin/touch /dev/comedi0\n\
         ExecStart=/opt/payload/bin/microgrip-card --config /opt/payload/config/card.ron --cpu 0 --priority 70\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("microgripd.service.d/emulated-card.conf"),
        "[Unit]\nRequires=microgrip-card.service\nAfter=microgrip-card.service\n\n[Service]\n\
         Environment=LD_PRELOAD=/opt/payload/bin/libmicrogrip_comedi_preload.so MICROGRIP_CARD_DEVICE=/dev/comedi0\n",
    )
    .unwrap();
    dir.to_path_buf()
}

/// The emulated card's last output voltages (V at its terminals), read from the host through
/// the container's /dev/shm.
fn outputs(c: &Container) -> [f64; 2] {
    let regs = c.path("/dev/shm/microgrip-card_dev_comedi0");
    let alive = c.path("/dev/shm/microgrip-card_dev_comedi0.card");
    let m = microgrip_plant_sim::card::shm::CardMapping::open_paths(
        regs.to_str().unwrap(),
        alive.to_str().unwrap(),
    )
    .expect("the card's registers");
    let shm = m.shm();
    [0u32, 1].map(|ch| {
        let head = shm.ao[ch as usize]
            .head
            .load(std::sync::atomic::Ordering::Acquire);
        let mut last = f64::NAN;
        shm.ao_writes_since(ch, head.saturating_sub(1), |_, _, v| last = v);
        last
    })
}

fn parked(v: [f64; 2]) -> bool {
    v.iter().all(|x| x.abs() < 1e-3)
}

/// Waits until `f` holds, at most `bound`.
fn wait_for(what: &str, bound: Duration, mut f: impl FnMut() -> bool) -> Duration {
    let start = Instant::now();
    while !f() {
        assert!(start.elapsed() < bound, "{what}: not within {bound:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
    start.elapsed()
}

struct Timeline {
    start: Instant,
    events: Vec<(Duration, String)>,
}

impl Timeline {
    fn mark(&mut self, what: impl Into<String>) {
        let e = (self.start.elapsed(), what.into());
        eprintln!("systemd timeline {:>7.2} s  {}", e.0.as_secs_f64(), e.1);
        self.events.push(e);
    }
}

#[test]
fn the_installed_unit_under_a_real_systemd() {
    if !root_or_skip("systemd") {
        return;
    }
    if !Path::new("/usr/bin/systemd-nspawn").exists() {
        common::skip(
            "systemd",
            "systemd-nspawn is missing (.ci/setup installs systemd-container)",
        );
        return;
    }
    let tmp = std::env::temp_dir();
    let pid = std::process::id();
    let payload = Removed(payload(&tmp.join(format!("mg-payload-{pid}"))));
    let units = Removed(units(&tmp.join(format!("mg-units-{pid}"))));
    let mut t = Timeline {
        start: Instant::now(),
        events: Vec::new(),
    };
    let c = Container::boot("unit", &units.0, &payload.0, Duration::from_secs(60));
    t.mark("booted: systemd 252 is PID 1 in the container");
    let gripctl = |user: &str, args: &[&str]| {
        let mut a = vec![
            "runuser",
            "-u",
            user,
            "--",
            "/usr/local/bin/gripctl",
            "--gripper",
            "ci",
        ];
        a.extend_from_slice(args);
        c.exec(&a)
    };

    // The lab admin's install, inside.
    let out = c.ok(&[
        "env",
        "BIN_DIR=/opt/payload/bin",
        "bash",
        "/opt/payload/deploy/install.sh",
        "/opt/payload/config/ci.ron",
    ]);
    assert!(out.contains("installed"), "{out}");
    c.ok(&["useradd", "-M", "-N", "-G", "microgrip", "member"]);
    c.ok(&["useradd", "-M", "-N", "outsider"]);
    t.mark("installed by deploy/install.sh; a member and an outsider created");
    // The domain is a tmpfs of its own from the install on (enabled, so from boot), the
    // service's and the group's, bounded.
    assert_eq!(c.property("run-microgrip.mount", "ActiveState"), "active");
    assert_eq!(
        c.property("run-microgrip.mount", "UnitFileState"),
        "enabled"
    );
    let mnt = c.ok(&["findmnt", "-n", "-o", "FSTYPE,OPTIONS", "/run/microgrip"]);
    let ids = |what: &str| c.ok(&["id", what, "microgrip"]);
    for part in [
        "tmpfs ".to_string(),
        "nosuid".into(),
        "nodev".into(),
        "noexec".into(),
        "size=65536k".into(),
        "nr_inodes=16384".into(),
        "mode=2770".into(),
        format!("uid={}", ids("-u")),
        format!("gid={}", ids("-g")),
    ] {
        assert!(
            mnt.contains(&part),
            "{part} not in the domain's mount: {mnt}"
        );
    }

    // READY=1 only after the set-up: `systemctl start` of a Type=notify unit returns then, and
    // a member reaches the gripper at once.
    let started = Instant::now();
    c.ok(&["systemctl", "start", "microgripd"]);
    t.mark(format!(
        "started (READY=1) after {:.2} s",
        started.elapsed().as_secs_f64()
    ));
    assert_eq!(c.property("microgripd", "ActiveState"), "active");
    let out = gripctl("member", &["status", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let state: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let journal = c.ok(&["journalctl", "-u", "microgripd", "-o", "cat", "--no-pager"]);
    let pos = |what: &str| {
        journal
            .find(what)
            .unwrap_or_else(|| panic!("{what:?} not in the journal:\n{journal}"))
    };
    assert!(
        pos("real-time sched-fifo: active") < pos("Started microgripd.service"),
        "{journal}"
    );
    assert!(
        pos("backend comedi open") < pos("Started microgripd.service"),
        "{journal}"
    );

    // SCHED_FIFO and mlockall through the service user's capabilities, in the state.
    assert_eq!(state["realtime"], serde_json::Value::Bool(true), "{state}");
    let flags = state["rt_flags"].to_string();
    for part in ["mlockall", "sched-fifo", "affinity"] {
        assert!(flags.contains(part), "{part} missing: {flags}");
    }
    let main_pid: u32 = c.property("microgripd", "MainPID").parse().unwrap();
    let host_pid = c.host_pid(main_pid).expect("the daemon's host pid");
    let sched = std::fs::read_to_string(format!("/proc/{host_pid}/sched")).unwrap();
    assert!(
        sched
            .lines()
            .any(|l| l.starts_with("policy") && l.trim_end().ends_with('1')),
        "{sched}"
    );
    let user = c.ok(&["ps", "-o", "user=", "-p", &main_pid.to_string()]);
    assert_eq!(user, "microgrip");
    // Its shared memory lives in the domain, none in /dev/shm.
    let files = c.ok(&["find", "/run/microgrip", "-type", "f"]);
    assert!(files.lines().count() > 5, "{files}");
    let shm = c.ok(&["ls", "-a", "/dev/shm"]);
    assert!(
        !shm.contains("iox2"),
        "iceoryx2 resources in /dev/shm: {shm}"
    );
    t.mark("real time: sched-fifo and mlockall active as user microgrip");

    // systemctl status shows the daemon's STATUS= line.
    wait_for("STATUS=", Duration::from_secs(5), || {
        c.property("microgripd", "StatusText")
            .contains("mode hac-lac")
    });
    let status = c.exec(&["systemctl", "status", "--no-pager", "microgripd"]);
    let status = String::from_utf8_lossy(&status.stdout).into_owned();
    assert!(
        status.contains("Status: \"mode hac-lac, fault none"),
        "{status}"
    );
    t.mark("systemctl status shows STATUS=");

    // A member commands; an outsider is refused and changes nothing.
    let out = gripctl("member", &["open", "90", "--wait", "0.05"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = gripctl("outsider", &["open", "100"]);
    assert_eq!(
        out.status.code(),
        Some(8),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = outputs(&c);
    assert!(
        v.iter().all(|x| *x > 1.0),
        "the member's command at the card: {v:?}"
    );
    t.mark(format!("a member closed the gripper to 90 um ({:.2} V at the card); the outsider was refused (exit 8)", v[0]));

    // systemctl stop: the ramp to 0 V, within the unit's timeout.
    let stopping = Instant::now();
    c.ok(&["systemctl", "stop", "microgripd"]);
    let took = stopping.elapsed();
    assert!(parked(outputs(&c)), "{:?}", outputs(&c));
    let timeout: f64 = c
        .property("microgripd", "TimeoutStopUSec")
        .trim_end_matches('s')
        .parse()
        .unwrap_or(10.0);
    assert!(took.as_secs_f64() < timeout, "{took:?} >= {timeout} s");
    assert!(took >= Duration::from_millis(200), "no ramp: {took:?}");
    t.mark(format!(
        "systemctl stop: ramped to 0 V and exited in {:.2} s (TimeoutStopSec {timeout} s)",
        took.as_secs_f64()
    ));

    // SIGKILL: ExecStopPost parks both outputs; then systemd restarts the daemon.
    c.ok(&["systemctl", "start", "microgripd"]);
    assert!(
        gripctl("member", &["open", "90", "--wait", "0.05"])
            .status
            .success()
    );
    assert!(outputs(&c).iter().all(|x| *x > 1.0));
    let restarts: u32 = c.property("microgripd", "NRestarts").parse().unwrap();
    let killed = Instant::now();
    c.ok(&["systemctl", "kill", "-s", "SIGKILL", "microgripd"]);
    let park = wait_for("park after SIGKILL", Duration::from_secs(5), || {
        parked(outputs(&c))
    });
    t.mark(format!(
        "SIGKILL: ExecStopPost parked both outputs at 0 V after {:.2} s",
        park.as_secs_f64()
    ));
    wait_for("a restart after SIGKILL", Duration::from_secs(10), || {
        c.property("microgripd", "NRestarts")
            .parse::<u32>()
            .unwrap()
            > restarts
            && c.property("microgripd", "ActiveState") == "active"
    });
    t.mark(format!(
        "restarted {:.2} s after the SIGKILL",
        killed.elapsed().as_secs_f64()
    ));
    let journal = c.ok(&["journalctl", "-u", "microgripd", "-o", "cat", "--no-pager"]);
    assert!(journal.contains("both outputs at 0 V"), "{journal}");

    // A stalled control thread: no heartbeat, so systemd's watchdog kills the daemon, parks
    // and restarts it. A ptrace stop of that one thread (SIGSTOP would stop them all).
    assert!(
        gripctl("member", &["open", "90", "--wait", "0.05"])
            .status
            .success()
    );
    let main_pid: u32 = c.property("microgripd", "MainPID").parse().unwrap();
    let host_pid = c.host_pid(main_pid).expect("the daemon's host pid");
    let restarts: u32 = c.property("microgripd", "NRestarts").parse().unwrap();
    let stalled_at = Instant::now();
    let stall = ThreadStop::new(host_pid);
    t.mark("the control thread stopped (ptrace)");
    let journal = || c.ok(&["journalctl", "-u", "microgripd", "--no-pager", "-o", "cat"]);
    let fired = wait_for("the watchdog's timeout", Duration::from_secs(10), || {
        journal().contains("Watchdog timeout")
    });
    t.mark(format!(
        "systemd's watchdog fired {:.2} s after the stall and sent SIGABRT",
        fired.as_secs_f64()
    ));
    assert!(
        fired >= Duration::from_secs(2),
        "before the 2 s watchdog: {fired:?}"
    );
    // The ptrace stop holds the thread (a real stall would not hold off the signal): let it
    // go, and the pending SIGABRT ends the process.
    drop(stall);
    let park = wait_for("park after the watchdog", Duration::from_secs(10), || {
        parked(outputs(&c))
    });
    t.mark(format!(
        "killed by SIGABRT; ExecStopPost parked both outputs {:.2} s after the stall",
        (fired + park).as_secs_f64()
    ));
    wait_for("the watchdog's restart", Duration::from_secs(15), || {
        c.property("microgripd", "NRestarts")
            .parse::<u32>()
            .unwrap()
            > restarts
    });
    let after = stalled_at.elapsed();
    t.mark(format!(
        "restarted {:.2} s after the stall",
        after.as_secs_f64()
    ));
    wait_for("active again", Duration::from_secs(10), || {
        c.property("microgripd", "ActiveState") == "active"
    });
    let j = journal();
    assert!(
        j.contains("Main process exited, code=dumped, status=6/ABRT")
            || j.contains("status=6/ABRT"),
        "{j}"
    );

    // A configuration that cannot work: exit 78, no restart.
    c.ok(&[
        "install",
        "-m",
        "640",
        "-g",
        "microgrip",
        "/opt/payload/config/broken.ron",
        "/etc/microgrip/microgripd.ron",
    ]);
    let _ = c.exec(&["systemctl", "restart", "microgripd"]);
    wait_for("the failed state", Duration::from_secs(10), || {
        c.property("microgripd", "ActiveState") == "failed"
    });
    assert_eq!(c.property("microgripd", "ExecMainStatus"), "78");
    // (A manual restart resets the counter.)
    let restarts: u32 = c.property("microgripd", "NRestarts").parse().unwrap();
    std::thread::sleep(Duration::from_secs(3));
    assert_eq!(c.property("microgripd", "ActiveState"), "failed");
    assert_eq!(
        c.property("microgripd", "NRestarts")
            .parse::<u32>()
            .unwrap(),
        restarts,
        "a bad config was restarted"
    );
    t.mark("a bad config: exit 78, failed, not restarted");
    drop(c);
    t.mark("powered off and cleaned up");
}

/// A directory removed on drop (a failed test leaves nothing either).
struct Removed(PathBuf);

impl Drop for Removed {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
