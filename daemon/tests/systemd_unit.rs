//! The shipped units (`config/microgripd.service`, `config/run-microgrip.mount`) are exactly
//! what `microgripd unit` renders for `config/rig.ron`, carry every setting the deployment
//! relies on (a unit missing any of them fails here), agree with their config, and are valid
//! for systemd (`systemd-analyze verify`).

use std::process::Command;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

fn shipped() -> String {
    std::fs::read_to_string(format!("{ROOT}/config/microgripd.service")).unwrap()
}

/// The settings a deployed gripper needs, each with what it is for. A value of "" means any
/// value; otherwise the line must be exactly `KEY=VALUE`.
const REQUIRED: &[(&str, &str, &str)] = &[
    ("Type", "notify", "READY=1 after the set-up"),
    ("NotifyAccess", "main", "only the daemon notifies"),
    ("WatchdogSec", "", "heartbeats while the loop advances"),
    ("ExecStart", "", "the daemon"),
    ("ExecStopPost", "", "outputs to 0 V after any end"),
    ("KillSignal", "SIGTERM", "the stop ramp"),
    ("TimeoutStopSec", "10", "above the longest stop ramp"),
    ("Restart", "on-failure", "restart what a restart cures"),
    (
        "RestartPreventExitStatus",
        "78",
        "never loop on a bad config",
    ),
    ("User", "microgrip", "a dedicated user"),
    ("Group", "microgrip", "a dedicated group"),
    (
        "AmbientCapabilities",
        "CAP_SYS_NICE CAP_IPC_LOCK",
        "SCHED_FIFO, mlockall",
    ),
    (
        "CapabilityBoundingSet",
        "CAP_SYS_NICE CAP_IPC_LOCK",
        "nothing else",
    ),
    ("LimitRTPRIO", "", "the FIFO priority"),
    ("LimitMEMLOCK", "infinity", "mlockall"),
    ("CPUAffinity", "", "the pinned CPU among them"),
    ("NoNewPrivileges", "yes", "hardening"),
    ("ProtectSystem", "strict", "hardening"),
    ("ProtectHome", "yes", "hardening"),
    ("PrivateTmp", "yes", "hardening"),
    ("PrivateDevices", "yes", "hardening"),
    ("DeviceAllow", "", "the configured Comedi device"),
    ("BindPaths", "", "the device in the private /dev"),
    (
        "RequiresMountsFor",
        "/run/microgrip",
        "the domain's own tmpfs, mounted first",
    ),
    (
        "ReadWritePaths",
        "/run/microgrip",
        "the domain, the only place it writes",
    ),
    ("UMask", "0007", "nothing for others"),
];

/// The domain's mount unit's settings, as REQUIRED.
const REQUIRED_MOUNT: &[(&str, &str, &str)] = &[
    ("What", "tmpfs", "memory, never a disk"),
    ("Type", "tmpfs", "memory, never a disk"),
    ("Where", "/run/microgrip", "the config's domain"),
    (
        "Options",
        "mode=2770,uid=990,gid=990,size=64m,nr_inodes=16384,nosuid,nodev,noexec",
        "the group only, bounded in bytes and files",
    ),
    ("WantedBy", "multi-user.target", "there from boot"),
];

fn shipped_mount() -> String {
    std::fs::read_to_string(format!("{ROOT}/config/run-microgrip.mount")).unwrap()
}

fn value<'a>(unit: &'a str, key: &str) -> Option<&'a str> {
    unit.lines()
        .filter(|l| !l.starts_with('#'))
        .find_map(|l| l.strip_prefix(key)?.strip_prefix('='))
}

/// The settings of `required` that `unit` lacks or gets wrong.
fn missing_of(required: &[(&str, &str, &str)], unit: &str) -> Vec<String> {
    required
        .iter()
        .filter(|(k, v, _)| match value(unit, k) {
            None => true,
            Some(got) => !v.is_empty() && got != *v,
        })
        .map(|(k, v, why)| format!("{k}={v} ({why})"))
        .collect()
}

/// `microgripd ARGS`, run from the repository.
fn microgripd(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_microgripd"))
        .args(args)
        .current_dir(ROOT)
        .output()
        .unwrap()
}

/// What `microgripd ARGS` prints; it must succeed.
fn rendered(args: &[&str]) -> String {
    let out = microgripd(args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn the_shipped_unit_is_the_rendered_one() {
    assert_eq!(
        rendered(&["unit", "--config", "config/rig.ron", "--cpus", "0-1"]),
        shipped(),
        "config/microgripd.service is stale: regenerate it with `cargo run -p microgripd -- unit --config config/rig.ron --cpus 0-1 > config/microgripd.service`"
    );
}

#[test]
fn the_shipped_mount_unit_is_the_rendered_one() {
    assert_eq!(
        rendered(&[
            "unit",
            "--mount",
            "--config",
            "config/rig.ron",
            "--uid",
            "990",
            "--gid",
            "990",
        ]),
        shipped_mount(),
        "config/run-microgrip.mount is stale: regenerate it with `cargo run -p microgripd -- unit --mount --config config/rig.ron --uid 990 --gid 990 > config/run-microgrip.mount`"
    );
    // The service's unit asks for exactly this mount.
    assert_eq!(
        microgripd::unit::mount_unit_name(value(&shipped(), "RequiresMountsFor").unwrap()),
        "run-microgrip.mount"
    );
    // Without the ids there is no mount unit, and the command line says what is missing.
    let out = microgripd(&["unit", "--mount", "--config", "config/rig.ron"]);
    assert_eq!(out.status.code(), Some(64));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--uid and --gid"));
    // A domain name that would need escaping in a unit name gets no units.
    let cfg = std::env::temp_dir().join(format!("mg-unit-dash-{}.ron", std::process::id()));
    std::fs::write(
        &cfg,
        std::fs::read_to_string(format!("{ROOT}/config/rig.ron"))
            .unwrap()
            .replacen("Dir(\"/run/microgrip\")", "Dir(\"/run/micro-grip\")", 1),
    )
    .unwrap();
    for mount in [true, false] {
        let mut c = Command::new(env!("CARGO_BIN_EXE_microgripd"));
        c.args(["unit", "--config"])
            .arg(&cfg)
            .args(["--cpus", "0-1"]);
        if mount {
            c.args(["--mount", "--uid", "1", "--gid", "1"]);
        }
        let out = c.output().unwrap();
        assert_eq!(
            out.status.code(),
            Some(78),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(String::from_utf8_lossy(&out.stderr).contains("/run/micro-grip"));
    }
    let _ = std::fs::remove_file(cfg);
}

#[test]
fn every_setting_is_there_and_a_unit_without_one_fails() {
    for (required, unit) in [(REQUIRED, shipped()), (REQUIRED_MOUNT, shipped_mount())] {
        assert_eq!(missing_of(required, &unit), Vec::<String>::new());
        for (k, _, _) in required {
            let without: String = unit
                .lines()
                .filter(|l| !l.starts_with(&format!("{k}=")))
                .map(|l| format!("{l}\n"))
                .collect();
            assert!(
                missing_of(required, &without)
                    .iter()
                    .any(|m| m.starts_with(k)),
                "removing {k} went unnoticed"
            );
        }
    }
}

#[test]
fn the_unit_agrees_with_its_config() {
    let unit = shipped();
    let spec = microgrip_config::Config::from_file(&format!("{ROOT}/config/rig.ron")).unwrap();
    let cpus = microgripd::unit::parse_cpu_list(value(&unit, "CPUAffinity").unwrap()).unwrap();
    assert!(cpus.contains(&spec.loop_.cpu));
    let rtprio: u8 = value(&unit, "LimitRTPRIO").unwrap().parse().unwrap();
    assert!(rtprio >= spec.loop_.sched_fifo_priority);
    let microgrip_config::BackendSpec::Comedi(c) = &spec.backend else {
        panic!("rig.ron drives a card")
    };
    assert_eq!(
        value(&unit, "DeviceAllow"),
        Some(format!("{} rw", c.device).as_str())
    );
    assert_eq!(value(&unit, "BindPaths"), Some(c.device.as_str()));
    assert!(
        spec.loop_.require_realtime,
        "a real card requires real time"
    );
    let start = value(&unit, "ExecStart").unwrap();
    let post = value(&unit, "ExecStopPost").unwrap();
    let config_of = |cmd: &str| cmd.split("--config ").nth(1).map(str::to_string);
    assert_eq!(
        config_of(start),
        config_of(post),
        "park must use the daemon's config"
    );
    assert!(post.contains(" park "), "{post}");
    // A config whose CPU is outside the unit's CPUs gets no unit.
    let out = microgripd(&["unit", "--config", "config/rig.ron", "--cpus", "0"]);
    assert_eq!(out.status.code(), Some(78));
    assert!(String::from_utf8_lossy(&out.stderr).contains("loop.cpu 1"));
    // The simulated plant's config has no deployed domain: no unit either.
    let out = microgripd(&["unit", "--config", "config/sim.ron"]);
    assert_eq!(out.status.code(), Some(78));
}

#[test]
fn systemd_verifies_the_unit() {
    let unit = shipped();
    let dir = std::env::temp_dir().join(format!("microgripd-unit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // This build and this checkout; root, since the service user need not exist here.
    let local = unit
        .replace(
            "/usr/local/bin/microgripd",
            env!("CARGO_BIN_EXE_microgripd"),
        )
        .replace(
            "/etc/microgrip/microgripd.ron",
            &format!("{ROOT}/config/rig.ron"),
        )
        .replace("User=microgrip", "User=root")
        .replace("Group=microgrip", "Group=root");
    let path = dir.join("microgripd.service");
    std::fs::write(&path, local).unwrap();
    let mount = dir.join("run-microgrip.mount");
    std::fs::write(&mount, shipped_mount()).unwrap();
    let out = Command::new("systemd-analyze")
        .args([
            "verify",
            "--man=no",
            path.to_str().unwrap(),
            mount.to_str().unwrap(),
        ])
        .output()
        .expect("systemd-analyze (package systemd; .ci/setup installs it)");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    // The device node does not exist on a machine without the card; anything else is an error.
    let problems: Vec<&str> = text
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.contains("/dev/comedi0"))
        .collect();
    assert!(
        out.status.success() && problems.is_empty() && !text.contains("Unknown"),
        "systemd-analyze verify: {text}"
    );
    let _ = std::fs::remove_dir_all(dir);
}
