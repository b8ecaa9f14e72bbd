//! The one-command install a lab admin runs (deploy/install.sh) and its reverse
//! (deploy/uninstall.sh), into temporary directories with a user and group of their own: the
//! user and group exist, every file has its owner and mode, the installed unit and the domain's
//! mount unit are the ones rendered for the installed config and systemd accepts them;
//! uninstall removes all of it.

mod common;

use common::users::root_or_skip;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::process::Command;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn mode_owner(p: &Path) -> (u32, u32, u32) {
    let m = std::fs::metadata(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    (m.mode() & 0o7777, m.uid(), m.gid())
}

fn id(kind: &str, name: &str) -> Option<u32> {
    let out = Command::new("getent").args([kind, name]).output().unwrap();
    String::from_utf8_lossy(&out.stdout)
        .split(':')
        .nth(2)
        .and_then(|v| v.trim().parse().ok())
}

#[test]
fn install_then_uninstall() {
    if !root_or_skip("deploy") {
        return;
    }
    let tmp = std::env::temp_dir().join(format!("mg-deploy-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).unwrap();
    let n = std::process::id() % 100_000;
    let (user, group) = (format!("mgi{n}d"), format!("mgi{n}g"));
    let dirs: Vec<(&str, PathBuf)> = vec![
        ("PREFIX", tmp.join("usr")),
        ("SYSCONFDIR", tmp.join("etc")),
        ("UNITDIR", tmp.join("units")),
    ];
    let bin_dir = common::bin("microgripd").parent().unwrap().to_path_buf();
    let script = |name: &str| {
        let mut c = Command::new("bash");
        c.arg(format!("{ROOT}/deploy/{name}"))
            .env("SVC_USER", &user)
            .env("SVC_GROUP", &group)
            .env("BIN_DIR", &bin_dir)
            .env("CPUS", "0-1");
        for (k, v) in &dirs {
            c.env(k, v);
        }
        c
    };
    let out = script("install.sh")
        .arg(format!("{ROOT}/config/rig.ron"))
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "install: {text}");
    let gid = id("group", &group).expect("the group exists");
    let uid = id("passwd", &user).expect("the user exists");
    let shell = String::from_utf8_lossy(
        &Command::new("getent")
            .args(["passwd", &user])
            .output()
            .unwrap()
            .stdout,
    )
    .trim()
    .rsplit(':')
    .next()
    .unwrap()
    .to_string();
    assert!(shell.ends_with("nologin"), "{shell}");
    let p = |k: &str, rest: &str| dirs.iter().find(|(n, _)| *n == k).unwrap().1.join(rest);
    assert_eq!(mode_owner(&p("PREFIX", "bin/microgripd")).0, 0o755);
    assert_eq!(mode_owner(&p("PREFIX", "bin/gripctl")).0, 0o755);
    assert_eq!(mode_owner(&p("SYSCONFDIR", "microgrip")), (0o750, 0, gid));
    let conf = p("SYSCONFDIR", "microgrip/microgripd.ron");
    assert_eq!(mode_owner(&conf), (0o640, 0, gid));
    let unit_path = p("UNITDIR", "microgripd.service");
    assert_eq!(mode_owner(&unit_path).0, 0o644);
    let unit = std::fs::read_to_string(&unit_path).unwrap();
    let bin = p("PREFIX", "bin/microgripd");
    assert!(unit.contains(&format!("User={user}\n")) && unit.contains(&format!("Group={group}\n")));
    assert!(unit.contains(&format!(
        "ExecStart={} --config {}\n",
        bin.display(),
        conf.display()
    )));
    assert!(unit.contains(&format!(
        "ExecStopPost={} park --config {}\n",
        bin.display(),
        conf.display()
    )));
    // The domain's own tmpfs: the service's, the group's, bounded; the service needs it.
    let mount_path = p("UNITDIR", "run-microgrip.mount");
    assert_eq!(mode_owner(&mount_path).0, 0o644);
    let mount = std::fs::read_to_string(&mount_path).unwrap();
    assert!(
        mount.contains("Where=/run/microgrip\n") && mount.contains("Type=tmpfs\n"),
        "{mount}"
    );
    assert!(
        mount.contains(&format!(
            "Options=mode=2770,uid={uid},gid={gid},size=64m,nr_inodes=16384,nosuid,nodev,noexec\n"
        )),
        "{mount}"
    );
    assert!(
        unit.contains("RequiresMountsFor=/run/microgrip\n"),
        "{unit}"
    );
    assert!(unit.contains("ReadWritePaths=/run/microgrip\n"), "{unit}");
    assert!(p("PREFIX", "share/doc/microgrip/deployment.md").exists());
    // systemd accepts the installed unit as it stands (its user exists now).
    let out = Command::new("systemd-analyze")
        .args(["verify", "--man=no"])
        .arg(&unit_path)
        .arg(&mount_path)
        .output()
        .unwrap();
    let verify = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let problems: Vec<&str> = verify
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.contains("/dev/comedi0"))
        .collect();
    assert!(out.status.success() && problems.is_empty(), "{verify}");
    // Installing twice is fine (an edited config is re-rendered).
    let out = script("install.sh")
        .arg(format!("{ROOT}/config/rig.ron"))
        .output()
        .unwrap();
    assert!(out.status.success());
    assert_eq!(id("passwd", &user), Some(uid));
    // A config that does not validate installs nothing more and says why.
    let bad = tmp.join("bad.ron");
    std::fs::write(&bad, "(loop: ())").unwrap();
    let installed = std::fs::read_to_string(&conf).unwrap();
    let out = script("install.sh").arg(&bad).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("fix "));
    assert_eq!(
        std::fs::read_to_string(&conf).unwrap(),
        installed,
        "the bad config replaced the good one"
    );
    // Uninstall: all gone.
    let out = script("uninstall.sh").output().unwrap();
    assert!(
        out.status.success(),
        "uninstall: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(id("passwd", &user), None);
    assert_eq!(id("group", &group), None);
    for gone in [
        bin.clone(),
        p("PREFIX", "bin/gripctl"),
        unit_path,
        mount_path,
        p("SYSCONFDIR", "microgrip"),
        p("PREFIX", "share/doc/microgrip"),
    ] {
        assert!(!gone.exists(), "{} is left", gone.display());
    }
    let _ = std::fs::remove_dir_all(&tmp);
}
