//! What a new user meets in the first hour (issue #23), with real processes: every error says
//! its cause and what to do, the help says what the tools take, and the status says what it
//! measured. Each test asserts the text that names the cause; before #23 each said something
//! vaguer (`UnableToGenerateUniqueNodeId`, "the operating system returned error code 1", the
//! active real-time parts listed as if they were the missing ones, a bare usage line).

mod common;

use common::users::{LocalUsers, root_or_skip};
use common::{Daemon, bin, daemon_command, gripctl, unique_name};
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

fn said(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// The binaries, copied where another user can run them (a checkout under a home directory
/// may not be readable to others).
fn public_bin(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("mg-first-hour-bin-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let to = dir.join(name);
    if !to.exists() {
        std::fs::copy(bin(name), &to).unwrap();
        std::fs::set_permissions(&to, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    to
}

/// Another user, with iceoryx2's default directory made by root (as any run under sudo
/// leaves it): gripctl and the daemon name the directory, its owner and mode, and the fixes,
/// and gripctl exits 8 (not permitted).
#[test]
fn another_users_iceoryx2_directory_is_named_with_its_owner_mode_and_the_fix() {
    if !root_or_skip("first_hour") {
        return;
    }
    // A daemon as root makes /tmp/iceoryx2 (root's, no access for others).
    let d = Daemon::start("fhroot");
    let root = std::path::Path::new("/tmp/iceoryx2");
    let m = std::fs::metadata(root).expect("iceoryx2's directory exists once a daemon runs");
    if m.uid() != 0 || m.mode() & 0o002 != 0 {
        common::skip(
            "first_hour",
            &format!(
                "/tmp/iceoryx2 is uid {} mode {:o} here: it does not shut others out",
                m.uid(),
                m.mode() & 0o7777
            ),
        );
        return;
    }
    let mut users = LocalUsers::new("mgfh");
    let user = users.user("x", false);
    let run_as = |tool: &str, args: &[&str]| {
        Command::new("runuser")
            .args(["-u", &user, "--"])
            .arg(public_bin(tool))
            .args(args)
            .env_remove("MICROGRIP_DOMAIN")
            .current_dir("/")
            .output()
            .unwrap()
    };
    let out = run_as("gripctl", &["--gripper", &d.name, "status"]);
    let text = said(&out);
    assert_eq!(out.status.code(), Some(8), "{text}");
    for part in [
        "iceoryx2's directory /tmp/iceoryx2",
        "belongs to root",
        "mode 2770",
        &format!("this user ({user}) cannot create its files there"),
        "sudo rm -rf /tmp/iceoryx2",
        "deployed domain",
    ] {
        assert!(
            text.contains(part),
            "gripctl does not say {part:?}:\n{text}"
        );
    }
    assert!(!text.contains("UnableToGenerateUniqueNodeId"), "{text}");
    let out = run_as(
        "microgripd",
        &["--name", "fhother", "--allow-non-rt", "--run-ticks", "10"],
    );
    let text = said(&out);
    assert!(!out.status.success(), "{text}");
    assert!(
        text.contains("iceoryx2's directory /tmp/iceoryx2") && text.contains("belongs to root"),
        "{text}"
    );
    // The same user is also told why SCHED_FIFO failed, and what grants it.
    assert!(
        text.contains("this user may not use SCHED_FIFO") && text.contains("CAP_SYS_NICE"),
        "{text}"
    );
    assert!(!text.contains("returned error code 1"), "{text}");
}

/// Without the permission for SCHED_FIFO (root with CAP_SYS_NICE dropped from its bounding
/// set), the daemon says what grants it, and the status lists what is missing, not what holds.
#[test]
fn without_sched_fifo_the_daemon_says_what_grants_it_and_status_lists_what_is_missing() {
    if !root_or_skip("first_hour") {
        return;
    }
    let name = unique_name("fhnofifo");
    let cmd = daemon_command(&name, None);
    let daemon = cmd.get_program().to_owned();
    let args: Vec<_> = cmd.get_args().map(|a| a.to_owned()).collect();
    let mut c = Command::new("setpriv");
    c.args(["--bounding-set", "-sys_nice", "--"])
        .arg(daemon)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut d = Daemon::spawn(&name, c);
    let out = gripctl(&name, &["status"]);
    let line = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{}", said(&out));
    assert!(line.contains("rt NO (missing "), "{line}");
    let missing = line
        .split("rt NO (missing ")
        .nth(1)
        .and_then(|r| r.split(')').next())
        .unwrap();
    assert!(missing.split(',').any(|p| p == "sched-fifo"), "{line}");
    // mlockall held (CAP_IPC_LOCK was kept): it is not listed as missing.
    assert!(!missing.split(',').any(|p| p == "mlockall"), "{line}");
    let out = gripctl(&name, &["status", "--json"]);
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let listed: Vec<&str> = json["rt_missing"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert!(listed.contains(&"sched-fifo"), "{json}");
    d.signal(libc::SIGTERM);
    let (_, log) = d.wait_exit(Duration::from_secs(5));
    assert!(
        log.contains(
            "real-time sched-fifo: FAILED: SCHED_FIFO priority 80: Operation not permitted"
        ) && log.contains("this user may not use SCHED_FIFO"),
        "{log}"
    );
}

/// A real-time thread of another process on the loop's CPU (here a `sleep` at SCHED_FIFO 95
/// pinned to CPU 1, the sim config's loop.cpu) is named when the daemon starts, on the
/// emulated card's CPU when the card starts, and as the likely cause of a set-up timeout; a
/// card without real time is warned.
#[test]
fn another_processs_real_time_thread_on_the_loops_cpu_is_named_at_start() {
    if !root_or_skip("first_hour") {
        return;
    }
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    if cpus < 2 {
        common::skip("first_hour", "needs two CPUs (the loop runs on CPU 1)");
        return;
    }
    let mut rival = Command::new("chrt")
        .args(["-f", "95", "taskset", "-c", "1", "sleep", "30"])
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(200));
    let pid = rival.id();
    let mut d = Daemon::start("fhrival");
    d.signal(libc::SIGTERM);
    let (_, log) = d.wait_exit(Duration::from_secs(5));
    let warning = format!("pid {pid} thread {pid} (sleep) SCHED_FIFO 95 on CPU 1");
    assert!(
        log.contains("the control loop's CPU 1 also runs real-time threads of other processes")
            && log.contains(&warning),
        "{log}"
    );
    // The card, on CPU 1 beside the same rival.
    let device = common::Card::device("fhcard");
    let card = |args: &[&str]| {
        let mut c = Command::new(bin("microgrip-card"));
        c.args([
            "--config",
            concat!(env!("MICROGRIP_ROOT"), "/config/card.ron"),
            "--device",
            &device,
            "--seconds",
            "0.2",
        ])
        .args(args);
        let out = c.output().unwrap();
        common::remove_card_file(&device);
        out
    };
    let out = card(&["--cpu", "1"]);
    let text = said(&out);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("CPU 1 already runs real-time threads of other processes")
            && text.contains(&warning),
        "{text}"
    );
    // A start-up that timed out beside it names it as the likely cause (the 10 s timeout
    // once blamed "a damaged or foreign shared-memory segment" when the IPC thread was
    // starved): the IPC thread runs off the loop's CPU, so with the loop on CPU 0 it is CPU 1.
    let cause = microgripd::ipc::set_up_timeout_cause(0);
    assert!(
        cause.contains("likely starved by real-time threads of other processes")
            && cause.contains(&warning),
        "{cause}"
    );
    let _ = rival.kill();
    let _ = rival.wait();
    let out = card(&["--no-realtime"]);
    let text = said(&out);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("WARNING: running without real time (--no-realtime)"),
        "{text}"
    );
}

/// The help says what the tools take: the card's `--help` is a help (it was a bare usage line
/// and exit 2), gripctl's lists its exit codes, `mode --help` its modes; the daemon and
/// gripctl accept the same word for the gripper's name; `gripctl list` finds the daemon.
#[test]
fn the_help_lists_modes_and_exit_codes_and_both_tools_take_the_same_name_option() {
    let out = Command::new(bin("microgrip-card"))
        .arg("--help")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", said(&out));
    let text = said(&out);
    for part in ["--config FILE", "--no-realtime", "default 70", "Exit codes"] {
        assert!(text.contains(part), "{part:?}:\n{text}");
    }
    let out = Command::new(bin("microgrip-card")).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        said(&out).contains("--config FILE is required"),
        "{}",
        said(&out)
    );
    let help = |args: &[&str]| {
        let out = Command::new(bin("gripctl")).args(args).output().unwrap();
        assert!(out.status.success(), "{}", said(&out));
        said(&out)
    };
    let top = help(&["--help"]);
    assert!(
        top.contains("Exit codes: 0 ok") && top.contains("3 rejected") && top.contains("list"),
        "{top}"
    );
    let mode = help(&["mode", "--help"]);
    assert!(
        mode.contains("[possible values: off, open-loop, ppf, hac-lac, rst]"),
        "{mode}"
    );
    for sub in ["deflect", "record"] {
        let h = help(&[sub, "--help"]);
        assert!(
            !h.lines()
                .any(|l| l.trim_start().starts_with('<') && l.trim().ends_with('>')),
            "an argument without help in `gripctl {sub} --help`:\n{h}"
        );
    }
    // The daemon takes --gripper, gripctl --name: the same gripper.
    let name = unique_name("fhalias");
    let mut c = daemon_command(&name, None);
    let args: Vec<String> = c
        .get_args()
        .map(|a| a.to_string_lossy().into_owned())
        .map(|a| if a == "--name" { "--gripper".into() } else { a })
        .collect();
    let mut c2 = Command::new(c.get_program());
    c2.args(&args).stdout(Stdio::null()).stderr(Stdio::piped());
    c = c2;
    let _d = Daemon::spawn(&name, c);
    let out = Command::new(bin("gripctl"))
        .args(["--name", &name, "status"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", said(&out));
    let out = Command::new(bin("gripctl")).arg("list").output().unwrap();
    let text = said(&out);
    assert!(out.status.success(), "{text}");
    let row = text
        .lines()
        .find(|l| l.starts_with(&name))
        .unwrap_or_else(|| panic!("{name} not listed:\n{text}"));
    assert!(
        row.contains("running") && row.contains("mode hac-lac"),
        "{row}"
    );
}

/// The status line: wall time beside the ticks' own time, and no lateness figures before
/// any were measured (the first line showed `max 0.0 us` next to missed periods). `open
/// --wait` gives the settling time, not only a tick.
#[test]
fn the_status_line_gives_wall_time_and_open_wait_gives_the_settling_time() {
    let name = unique_name("fhstatus");
    let mut c = daemon_command(&name, None);
    let args: Vec<String> = c
        .get_args()
        .map(|a| a.to_string_lossy().into_owned())
        .map(|a| if a == "60" { "0.3".into() } else { a })
        .collect();
    let mut c2 = Command::new(c.get_program());
    c2.args(&args).stdout(Stdio::null()).stderr(Stdio::piped());
    c = c2;
    let mut d = Daemon::spawn(&name, c);
    let out = gripctl(&name, &["open", "97", "--wait", "0.05"]);
    let text = said(&out);
    assert!(out.status.success(), "{text}");
    let settled = text
        .lines()
        .find(|l| l.starts_with("settled:"))
        .unwrap_or_else(|| panic!("{text}"));
    let ms: f64 = settled
        .split(" after ")
        .nth(1)
        .and_then(|r| r.split(" ms").next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no settling time in {settled:?}"));
    // A 2 um move at the default speed takes milliseconds, not nothing and not seconds.
    assert!(ms > 0.5 && ms < 1000.0, "{settled}");
    std::thread::sleep(Duration::from_millis(1500));
    d.signal(libc::SIGTERM);
    let (_, log) = d.wait_exit(Duration::from_secs(5));
    let lines: Vec<&str> = log
        .lines()
        .filter(|l| l.starts_with("microgripd: ticks "))
        .collect();
    assert!(lines.len() >= 3, "{log}");
    assert!(
        lines[0].contains("lateness not measured yet") && !lines[0].contains("max 0.0 us"),
        "{}",
        lines[0]
    );
    let last = lines.last().unwrap();
    assert!(
        last.contains("s of wall time (") && last.contains("lateness over "),
        "{last}"
    );
}

/// `config/rig.ron` on a development machine, where the deployed domain does not exist: the
/// refusal says how it comes to exist (deploy/install.sh) and what to do instead (the default
/// domain), not only "No such file or directory".
#[test]
fn a_missing_deployed_domain_says_how_to_make_it_or_what_to_use() {
    let rig = std::fs::read_to_string(concat!(env!("MICROGRIP_ROOT"), "/config/rig.ron")).unwrap();
    let missing = format!("/run/microgrip-missing-{}", std::process::id());
    let edited = rig.replacen("Dir(\"/run/microgrip\")", &format!("Dir(\"{missing}\")"), 1);
    assert_ne!(edited, rig, "rig.ron names its domain");
    let path = std::env::temp_dir().join(format!("rig-{}.ron", std::process::id()));
    std::fs::write(&path, edited).unwrap();
    let out = Command::new(bin("microgripd"))
        .arg("--config")
        .arg(&path)
        .args(["--name", &unique_name("fhrig")])
        .output()
        .unwrap();
    let text = said(&out);
    let _ = std::fs::remove_file(&path);
    assert!(!out.status.success(), "{text}");
    for part in [
        &format!("refusing the gripper domain {missing}"),
        "deploy/install.sh creates it",
        "drop `ipc.domain` (the default domain)",
    ] {
        assert!(text.contains(part), "{part:?}:\n{text}");
    }
}
