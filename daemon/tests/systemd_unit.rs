//! The shipped systemd unit is valid for systemd (`systemd-analyze verify`), with its binary
//! and config paths pointed at this build, and it stops the daemon with SIGTERM (the ramp).

use std::process::Command;

#[test]
fn unit_file_verifies_and_stops_with_sigterm() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let unit = std::fs::read_to_string(format!("{root}/config/microgripd.service")).unwrap();
    assert!(
        unit.contains("KillSignal=SIGTERM"),
        "the stop ramp needs SIGTERM"
    );
    assert!(
        unit.contains("ExecStart=/usr/local/bin/microgripd --config /etc/microgrip/microgripd.ron")
    );
    let dir = std::env::temp_dir().join(format!("microgripd-unit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let local = unit
        .replace(
            "/usr/local/bin/microgripd",
            env!("CARGO_BIN_EXE_microgripd"),
        )
        .replace(
            "/etc/microgrip/microgripd.ron",
            &format!("{root}/config/sim.ron"),
        );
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
    assert!(
        out.status.success() && !text.contains("Unknown"),
        "systemd-analyze verify: {text}"
    );
    let _ = std::fs::remove_dir_all(dir);
}
