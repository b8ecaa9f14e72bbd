//! The one-command install a lab admin runs (deploy/install.sh) and its reverse
//! (deploy/uninstall.sh), into temporary directories with a user and group of their own: the
//! user and group exist, every file has its owner and mode, the installed unit and the domain's
//! mount unit are the ones rendered for the installed config and systemd accepts them;
//! uninstall removes all of it, from the install's manifest and nothing else. `--help` and
//! `--dry-run` change nothing, unknown arguments are refused, and a user or group that existed
//! before the install (as `nobody` does) survives the uninstall.

mod common;

use common::users::root_or_skip;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::process::Command;

const ROOT: &str = env!("MICROGRIP_ROOT");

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

/// `deploy/<name>` for the service `user`:`group`, installing under `tmp`.
fn script(name: &str, user: &str, group: &str, tmp: &std::path::Path) -> Command {
    let mut c = Command::new("bash");
    c.arg(format!("{ROOT}/deploy/{name}"))
        .env("SVC_USER", user)
        .env("SVC_GROUP", group)
        .env("BIN_DIR", common::bin("microgripd").parent().unwrap())
        .env("CPUS", "0-1")
        .env("PREFIX", tmp.join("usr"))
        .env("SYSCONFDIR", tmp.join("etc"))
        .env("UNITDIR", tmp.join("units"));
    c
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
    let script = |name: &str| script(name, &user, &group, &tmp);
    let everything = || {
        dirs.iter()
            .map(|(_, d)| d.exists() && std::fs::read_dir(d).unwrap().next().is_some())
            .collect::<Vec<_>>()
    };
    // --help, --dry-run and a bad argument change nothing (the old uninstall.sh ignored its
    // arguments and uninstalled on --help).
    for (name, args, code) in [
        ("install.sh", vec!["--help"], 0),
        ("uninstall.sh", vec!["--help"], 0),
        ("install.sh", vec!["--frobnicate"], 2),
        ("uninstall.sh", vec!["--frobnicate"], 2),
        ("uninstall.sh", vec!["extra"], 2),
    ] {
        let out = script(name).args(&args).output().unwrap();
        assert_eq!(out.status.code(), Some(code), "{name} {args:?}: {out:?}");
        if code == 0 {
            assert!(String::from_utf8_lossy(&out.stdout).contains("usage:"));
        } else {
            assert!(String::from_utf8_lossy(&out.stderr).contains("see --help"));
        }
    }
    let out = script("install.sh")
        .args(["--dry-run", &format!("{ROOT}/config/rig.ron")])
        .output()
        .unwrap();
    let dry = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "{dry}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for planned in [
        format!("would create the system group {group}"),
        format!("would create the system user {user}"),
        "would install the docs".to_string(),
        format!("created-user {user} "),
    ] {
        assert!(
            dry.contains(&planned),
            "the dry run does not say {planned:?}:\n{dry}"
        );
    }
    assert_eq!(id("passwd", &user), None, "the dry run created the user");
    assert_eq!(id("group", &group), None, "the dry run created the group");
    assert_eq!(everything(), vec![false; 3], "the dry run installed files");
    // Without a manifest, uninstall removes nothing and says so.
    let out = script("uninstall.sh").output().unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("no install manifest"),
        "{out:?}"
    );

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
    let manifest = p("PREFIX", "share/microgrip/install.manifest");
    let recorded = std::fs::read_to_string(&manifest).unwrap();
    assert!(
        recorded.contains(&format!("created-user {user} {uid}\n"))
            && recorded.contains(&format!("created-group {group} {gid}\n")),
        "{recorded}"
    );
    // --help and --dry-run of the uninstall change nothing, with an install in place.
    let before = everything();
    for args in [vec!["--help"], vec!["--dry-run"]] {
        let out = script("uninstall.sh").args(&args).output().unwrap();
        assert!(out.status.success(), "{args:?}: {out:?}");
        assert_eq!(everything(), before, "uninstall {args:?} removed files");
        assert_eq!(
            id("passwd", &user),
            Some(uid),
            "uninstall {args:?} removed the user"
        );
        assert!(manifest.exists());
    }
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
        manifest,
    ] {
        assert!(!gone.exists(), "{} is left", gone.display());
    }
    let _ = std::fs::remove_dir_all(&tmp);
}

/// A user and group that existed before the install (as `nobody` does, or a site's own
/// account) are used by it and survive the uninstall: only what the install created goes.
#[test]
fn a_user_and_group_that_existed_before_the_install_survive_the_uninstall() {
    if !root_or_skip("deploy") {
        return;
    }
    let tmp = std::env::temp_dir().join(format!("mg-deploy-pre-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).unwrap();
    let n = std::process::id() % 100_000;
    let (user, group) = (format!("mgp{n}d"), format!("mgp{n}g"));
    let ok = |args: &[&str]| {
        let out = Command::new(args[0]).args(&args[1..]).output().unwrap();
        assert!(out.status.success(), "{args:?}: {out:?}");
    };
    ok(&["groupadd", "--system", &group]);
    ok(&[
        "useradd",
        "--system",
        "-M",
        "-g",
        &group,
        "-s",
        "/usr/sbin/nologin",
        &user,
    ]);
    let (uid, gid) = (id("passwd", &user).unwrap(), id("group", &group).unwrap());
    let script = |name: &str| script(name, &user, &group, &tmp);
    let out = script("install.sh")
        .arg(format!("{ROOT}/config/rig.ron"))
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{out:?}");
    assert!(
        said.contains(&format!("user {user} exists already")),
        "{said}"
    );
    let out = script("uninstall.sh").output().unwrap();
    let said = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{out:?}");
    assert!(
        said.contains("was not created by the install: kept"),
        "{said}"
    );
    let (uid_after, gid_after) = (id("passwd", &user), id("group", &group));
    let _ = Command::new("userdel").arg(&user).status();
    let _ = Command::new("groupdel").arg(&group).status();
    assert_eq!(
        uid_after,
        Some(uid),
        "the uninstall removed a user it did not create"
    );
    assert_eq!(
        gid_after,
        Some(gid),
        "the uninstall removed a group it did not create"
    );
    assert!(!tmp.join("usr/bin/microgripd").exists());
    let _ = std::fs::remove_dir_all(&tmp);
}
