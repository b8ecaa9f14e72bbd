//! Real local users and groups for the access tests (created with useradd/groupadd, removed
//! on drop). Needs root: CI runs as root; elsewhere [`root_or_skip`] says loudly that the
//! test did not run.

use std::path::{Path, PathBuf};
use std::process::Command;

/// False (after saying so on stderr) when not root: the caller returns early. Where a skip
/// must count as a failure (CI sets `MICROGRIP_NO_SKIPS=1`), it panics instead.
pub fn root_or_skip(test: &str) -> bool {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } == 0 {
        return true;
    }
    super::skip(test, "creating local users needs root (CI runs as root)");
    false
}

fn run(cmd: &mut Command) {
    let out = cmd.output().expect("run a user-management command");
    assert!(
        out.status.success(),
        "{cmd:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A group and users created for one test, removed on drop.
pub struct LocalUsers {
    pub group: String,
    pub gid: u32,
    users: Vec<String>,
}

impl LocalUsers {
    /// A new group named `<tag><n>` (names stay within useradd's 32 characters).
    pub fn new(tag: &str) -> LocalUsers {
        let n = std::process::id() % 100_000;
        let group = format!("{tag}{n}g");
        // What a crashed earlier run with the same names left behind.
        let base = group.trim_end_matches('g').to_string();
        for role in ["d", "m", "x"] {
            let _ = Command::new("userdel")
                .arg(format!("{base}{role}"))
                .output();
        }
        let _ = Command::new("groupdel").arg(&group).output();
        run(Command::new("groupadd").arg(&group));
        let gid = gid_of(&group);
        LocalUsers {
            group,
            gid,
            users: Vec::new(),
        }
    }

    /// A user `<group><role>` whose primary group is `users`, in the test's group when
    /// `member` (a supplementary group, as an operator's would be).
    pub fn user(&mut self, role: &str, member: bool) -> String {
        let name = format!("{}{role}", self.group.trim_end_matches('g'));
        let mut c = Command::new("useradd");
        c.args(["-M", "-N", "-s", "/usr/sbin/nologin"]);
        if member {
            c.args(["-G", &self.group]);
        }
        run(c.arg(&name));
        self.users.push(name.clone());
        name
    }

    /// The service user: the test's group as its primary group.
    pub fn service_user(&mut self) -> String {
        let name = format!("{}d", self.group.trim_end_matches('g'));
        run(Command::new("useradd").args([
            "-M",
            "-N",
            "-s",
            "/usr/sbin/nologin",
            "-g",
            &self.group,
            &name,
        ]));
        self.users.push(name.clone());
        name
    }
}

impl Drop for LocalUsers {
    fn drop(&mut self) {
        for u in &self.users {
            let _ = Command::new("pkill").args(["-KILL", "-u", u]).status();
            let _ = Command::new("userdel").arg(u).output();
        }
        let _ = Command::new("groupdel").arg(&self.group).output();
    }
}

pub fn gid_of(group: &str) -> u32 {
    let out = Command::new("getent")
        .args(["group", group])
        .output()
        .unwrap();
    String::from_utf8_lossy(&out.stdout)
        .split(':')
        .nth(2)
        .and_then(|g| g.trim().parse().ok())
        .unwrap_or_else(|| panic!("no gid for {group}"))
}

/// `cmd` as `user` with their own groups (setpriv, as root).
pub fn as_user(user: &str, program: &Path) -> Command {
    let mut c = Command::new("setpriv");
    c.args([
        "--reuid",
        user,
        "--regid",
        &primary_group(user),
        "--init-groups",
        "--",
    ]);
    c.arg(program);
    c
}

fn primary_group(user: &str) -> String {
    let out = Command::new("id").args(["-gn", user]).output().unwrap();
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

/// Copies of the workspace binaries where every user may run them (a checkout under /root is
/// not traversable by others).
pub fn public_bins(names: &[&str]) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mg-bins-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    // Tests run in parallel: one copies at a time, and the copy is written by `cp` (so no
    // process of ours forked meanwhile inherits its write descriptor, which would make an
    // exec of the file fail with ETXTBSY) and renamed into place only once complete.
    static COPYING: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _one = COPYING.lock().unwrap_or_else(|e| e.into_inner());
    for n in names {
        let to = dir.join(n);
        if !to.exists() {
            let partial = dir.join(format!(".{n}.partial"));
            let ok = Command::new("cp")
                .arg(super::bin(n))
                .arg(&partial)
                .status()
                .unwrap()
                .success();
            assert!(ok, "cp {n}");
            std::fs::rename(&partial, &to).unwrap();
        }
    }
    dir
}
