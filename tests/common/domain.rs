//! A deployed gripper's domain for tests: a tmpfs of its own (mode 2770, the service user's
//! and the group's, with a size bound), as deploy/install.sh mounts `/run/microgrip`. Needs
//! root; unmounted and removed on drop.

use std::path::PathBuf;
use std::process::Command;

pub struct TmpfsDomain {
    pub dir: PathBuf,
}

fn id(args: &[&str]) -> String {
    let out = Command::new("id").args(args).output().unwrap();
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

impl TmpfsDomain {
    /// Mounts a tmpfs of `size_mib` at a new directory, owned by `owner` and group `group`.
    pub fn mount(tag: &str, owner: &str, group: &str, size_mib: u32) -> TmpfsDomain {
        let dir = std::env::temp_dir().join(format!("mg-domain-{tag}-{}", std::process::id()));
        if dir.exists() {
            let _ = Command::new("umount")
                .arg("-l")
                .arg(&dir)
                .stderr(std::process::Stdio::null())
                .status();
            let _ = std::fs::remove_dir_all(&dir);
        }
        std::fs::create_dir(&dir).unwrap();
        let gid = super::users::gid_of(group);
        let uid = id(&["-u", owner]);
        let st = Command::new("mount")
            .args(["-t", "tmpfs", "-o"])
            .arg(format!(
                "size={size_mib}m,mode=2770,uid={uid},gid={gid},nosuid,nodev,noexec"
            ))
            .arg("tmpfs")
            .arg(&dir)
            .status()
            .unwrap();
        assert!(st.success(), "mount a tmpfs at {}", dir.display());
        TmpfsDomain { dir }
    }

    /// Every file below the domain (paths), depth first.
    pub fn files(&self) -> Vec<PathBuf> {
        files_below(&self.dir)
    }
}

/// Every file and directory below `dir` (paths), depth first.
pub fn files_below(dir: &std::path::Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                stack.push(e.path());
            }
            out.push(e.path());
        }
    }
    out
}

impl Drop for TmpfsDomain {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.dir).status();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// `config/sim.ron` serving `name` in the domain `dir`, with `max_clients`, readable by all.
pub fn sim_config_in(name: &str, dir: &std::path::Path, max_clients: u32) -> PathBuf {
    let path = std::env::temp_dir().join(format!("{name}.ron"));
    let from = "        name: \"default\",\n";
    assert!(microgrip_config::EMBEDDED_SIM_RON.contains(from));
    let text = microgrip_config::EMBEDDED_SIM_RON
        .replacen(
            from,
            &format!(
                "        name: \"{name}\",\n        domain: Dir(\"{}\"),\n",
                dir.display()
            ),
            1,
        )
        .replacen(
            "max_clients: 128,",
            &format!("max_clients: {max_clients},"),
            1,
        );
    std::fs::write(&path, text).unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
    path
}
