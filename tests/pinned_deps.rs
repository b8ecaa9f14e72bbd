//! The patched iceoryx2-cal is what the build uses, and nothing can silently replace it
//! (vendor/README.md). Without root: the lock pins every iceoryx2 crate at the patch's
//! version, and a daemon's own files and segments carry the patch's modes.

mod common;

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// (name, version, source) of every package in Cargo.lock.
fn locked() -> Vec<(String, String, Option<String>)> {
    let lock = std::fs::read_to_string(concat!(env!("MICROGRIP_ROOT"), "/Cargo.lock")).unwrap();
    let mut out = Vec::new();
    for block in lock.split("[[package]]").skip(1) {
        let field = |k: &str| {
            block
                .lines()
                .find_map(|l| l.strip_prefix(&format!("{k} = \"")))
                .map(|v| v.trim_end_matches('"').to_string())
        };
        out.push((
            field("name").unwrap(),
            field("version").unwrap(),
            field("source"),
        ));
    }
    out
}

#[test]
fn every_iceoryx2_crate_is_locked_at_the_patched_version_and_the_patch_is_used() {
    let pkgs = locked();
    let iox: Vec<_> = pkgs
        .iter()
        .filter(|(n, _, _)| n.starts_with("iceoryx2"))
        .collect();
    assert!(iox.len() >= 20, "{iox:?}");
    for (name, version, _) in &iox {
        assert_eq!(version, "0.10.0", "{name} is locked at {version}");
    }
    // A path dependency has no source in the lock: the vendored, patched crate.
    let cal: Vec<_> = iox.iter().filter(|(n, _, _)| n == "iceoryx2-cal").collect();
    assert_eq!(cal.len(), 1, "one iceoryx2-cal: {cal:?}");
    assert_eq!(
        cal[0].2, None,
        "iceoryx2-cal comes from {:?}, not vendor/",
        cal[0].2
    );
    // And the manifest pins them exactly.
    let manifest = std::fs::read_to_string(concat!(env!("MICROGRIP_ROOT"), "/Cargo.toml")).unwrap();
    for (name, _, _) in &iox {
        if *name != "iceoryx2-cal" {
            assert!(
                manifest.contains(&format!("{name} = \"=0.10.0\"")),
                "{name} is not pinned with =0.10.0 in Cargo.toml"
            );
        }
    }
}

#[test]
fn the_daemons_resources_have_the_patched_modes() {
    // A domain of this user's own (no root needed) on a tmpfs (/dev/shm's, in a directory of
    // its own): the daemon's files there get owner+group modes, never owner-only (the
    // unpatched iceoryx2) or anything for others, and none is left in /dev/shm itself.
    let name = common::unique_name("patched");
    let dir = PathBuf::from(format!("/dev/shm/mg-domain-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir(&dir).unwrap();
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o2770)).unwrap();
    let cfg = common::sim_config(
        &name,
        &[(
            "        name: \"default\",\n",
            &format!(
                "        name: \"default\",\n        domain: Dir(\"{}\"),\n",
                dir.display()
            ),
        )],
    );
    let mut c = common::daemon_command(&name, Some(&cfg));
    c.env("MICROGRIP_DOMAIN", &dir);
    let child = c.spawn().unwrap();
    let mut d = common::Daemon {
        child,
        name: name.clone(),
    };
    let start = Instant::now();
    let prefix = loop {
        if let Ok(t) = std::fs::read_to_string(dir.join(format!("{name}.domain"))) {
            break t.trim().trim_start_matches("prefix=").to_string();
        }
        assert!(start.elapsed() < Duration::from_secs(20), "no domain file");
        std::thread::sleep(Duration::from_millis(50));
    };
    // Let it create every service.
    std::thread::sleep(Duration::from_millis(500));
    let mut files = Vec::new();
    let mut stack = vec![dir.clone()];
    while let Some(p) = stack.pop() {
        for e in std::fs::read_dir(&p).unwrap().flatten() {
            if e.file_type().unwrap().is_dir() {
                stack.push(e.path());
            }
            files.push(e.path());
        }
    }
    let in_dev_shm: Vec<_> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| e.path())
        .collect();
    assert!(
        in_dev_shm.is_empty(),
        "the domain's resources belong under {}, not in /dev/shm: {in_dev_shm:?}",
        dir.display()
    );
    let modes: Vec<(String, u32)> = files
        .iter()
        .map(|f| {
            let m = std::fs::symlink_metadata(f).unwrap();
            (f.display().to_string(), m.mode() & 0o7777)
        })
        .collect();
    let segment = modes
        .iter()
        .find(|(f, _)| f.ends_with(".data") || f.ends_with(".dynamic"))
        .unwrap_or_else(|| panic!("no data segment: {modes:#?}"));
    assert_eq!(
        segment.1 & 0o770,
        0o660,
        "{segment:?}: the unpatched iceoryx2 makes 0600"
    );
    let service = modes
        .iter()
        .find(|(f, _)| f.ends_with(".service"))
        .unwrap_or_else(|| panic!("no service description: {modes:#?}"));
    assert_eq!(
        service.1, 0o440,
        "{service:?}: the unpatched iceoryx2 makes 0400"
    );
    for (f, m) in &modes {
        assert_eq!(m & 0o007, 0, "{f} is {m:o}");
    }
    d.signal(libc::SIGTERM);
    let _ = d.wait_exit(Duration::from_secs(10));
    let _ = std::fs::remove_dir_all(&dir);
}
