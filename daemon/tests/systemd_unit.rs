//! The shipped unit (`config/microgripd.service`) is exactly what `microgripd unit` renders for
//! `config/rig.ron`, carries every setting the deployment relies on (a unit missing any of
//! them fails here), agrees with its config, and is valid for systemd (`systemd-analyze
//! verify`).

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
    ("RuntimeDirectory", "microgrip", "the domain directory"),
    ("RuntimeDirectoryMode", "2770", "the group only"),
    (
        "RuntimeDirectoryPreserve",
        "yes",
        "no fall-back domain during a restart",
    ),
    ("ReadWritePaths", "/dev/shm", "iceoryx2's shared memory"),
    ("UMask", "0007", "nothing for others"),
];

fn value<'a>(unit: &'a str, key: &str) -> Option<&'a str> {
    unit.lines()
        .filter(|l| !l.starts_with('#'))
        .find_map(|l| l.strip_prefix(key)?.strip_prefix('='))
}

/// The settings of REQUIRED that `unit` lacks or gets wrong.
fn missing(unit: &str) -> Vec<String> {
    REQUIRED
        .iter()
        .filter(|(k, v, _)| match value(unit, k) {
            None => true,
            Some(got) => !v.is_empty() && got != *v,
        })
        .map(|(k, v, why)| format!("{k}={v} ({why})"))
        .collect()
}

#[test]
fn the_shipped_unit_is_the_rendered_one() {
    let out = Command::new(env!("CARGO_BIN_EXE_microgripd"))
        .args(["unit", "--config", "config/rig.ron", "--cpus", "0-1"])
        .current_dir(ROOT)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        String::from_utf8(out.stdout).unwrap(),
        shipped(),
        "config/microgripd.service is stale: regenerate it with `cargo run -p microgripd -- unit --config config/rig.ron --cpus 0-1 > config/microgripd.service`"
    );
}

#[test]
fn every_setting_is_there_and_a_unit_without_one_fails() {
    let unit = shipped();
    assert_eq!(missing(&unit), Vec::<String>::new());
    for (k, _, _) in REQUIRED {
        let without: String = unit
            .lines()
            .filter(|l| !l.starts_with(&format!("{k}=")))
            .map(|l| format!("{l}\n"))
            .collect();
        assert!(
            missing(&without).iter().any(|m| m.starts_with(k)),
            "removing {k} went unnoticed"
        );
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
    let out = Command::new(env!("CARGO_BIN_EXE_microgripd"))
        .args(["unit", "--config", "config/rig.ron", "--cpus", "0"])
        .current_dir(ROOT)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(78));
    assert!(String::from_utf8_lossy(&out.stderr).contains("loop.cpu 1"));
    // The simulated plant's config has no deployed domain: no unit either.
    let out = Command::new(env!("CARGO_BIN_EXE_microgripd"))
        .args(["unit", "--config", "config/sim.ron"])
        .current_dir(ROOT)
        .output()
        .unwrap();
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
    let out = Command::new("systemd-analyze")
        .args(["verify", "--man=no", path.to_str().unwrap()])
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
