//! Where a gripper's iceoryx2 resources live, and who may reach them (docs/deployment.md).
//!
//! - [`Domain::Default`]: iceoryx2's own defaults (`/tmp/iceoryx2`, prefix `iox2_`). For a
//!   development machine where the daemon and its clients are one user.
//! - [`Domain::Dir`]: a deployed gripper. Every file of the domain lives under one directory
//!   (`/run/microgrip` when deployed by the unit) that belongs to the gripper's group, has the
//!   set-group-ID bit and no access for others: only members reach it. iceoryx2's root is
//!   `<dir>/iox2/`; its POSIX shared memory (which must live in `/dev/shm`) takes the
//!   directory's group and mode 0660 (the patched iceoryx2-cal, vendor/README.md). Each daemon
//!   start draws a new random prefix and publishes it in `<dir>/<gripper>.domain` (readable
//!   by members only): nobody else can predict, squat or tamper with its names.
//!
//! Clients find the domain in `MICROGRIP_DOMAIN` (a directory), else in
//! [`DEPLOYED_DOMAIN_DIR`] if it exists, else use the default.

#[cfg(feature = "ipc")]
use iceoryx2::config::Config;
#[cfg(feature = "ipc")]
use iceoryx2::prelude::SemanticString;
#[cfg(feature = "ipc")]
use iceoryx2_bb_system_types::file_name::FileName;
#[cfg(feature = "ipc")]
use iceoryx2_bb_system_types::path::Path as IoxPath;
#[cfg(feature = "ipc")]
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// The directory the systemd unit creates for a deployed gripper (`RuntimeDirectory=microgrip`).
pub const DEPLOYED_DOMAIN_DIR: &str = "/run/microgrip";
/// The environment variable that names a client's domain directory.
pub const DOMAIN_ENV: &str = "MICROGRIP_DOMAIN";
/// How long iceoryx2 may take to open or create a shared resource before it gives up.
pub const CREATION_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(2);

/// A gripper's iceoryx2 domain.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Domain {
    Default,
    Dir(PathBuf),
}

/// Why a domain cannot be used.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DomainError {
    /// The directory cannot be reached: most often, this user is not in its group.
    NotPermitted {
        dir: PathBuf,
        group: u32,
        why: String,
    },
    /// The directory is not one a deployed gripper may trust (owner, mode, type).
    Unsafe {
        dir: PathBuf,
        why: String,
    },
    /// No daemon has published this gripper in the domain.
    NotServed {
        dir: PathBuf,
        gripper: String,
    },
    Io {
        what: String,
        why: String,
    },
}

impl std::fmt::Display for DomainError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DomainError::NotPermitted { dir, group, why } => write!(
                f,
                "the gripper domain {} is not accessible ({why}): only members of its group (gid {group}) may use it; ask an administrator to add you (usermod -aG <group> $USER, then log in again)",
                dir.display()
            ),
            DomainError::Unsafe { dir, why } => {
                write!(f, "refusing the gripper domain {}: {why}", dir.display())
            }
            DomainError::NotServed { dir, gripper } => write!(
                f,
                "no microgripd serves gripper {gripper:?} in the domain {}",
                dir.display()
            ),
            DomainError::Io { what, why } => write!(f, "{what}: {why}"),
        }
    }
}

impl std::error::Error for DomainError {}

#[cfg(feature = "ipc")]
fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> DomainError {
    let what = what.into();
    move |e| DomainError::Io {
        what,
        why: e.to_string(),
    }
}

/// The file in which a daemon publishes its prefix.
pub fn domain_file(dir: &Path, gripper: &str) -> PathBuf {
    dir.join(format!("{gripper}.domain"))
}

#[cfg(feature = "ipc")]
fn config_for(root: &Path, prefix: &str) -> Result<Config, DomainError> {
    let mut c = Config::default();
    let mut root_s = root.join("iox2").display().to_string();
    root_s.push('/');
    let p = IoxPath::new(root_s.as_bytes()).map_err(|e| DomainError::Io {
        what: format!("iceoryx2 root path {root_s}"),
        why: format!("{e:?}"),
    })?;
    c.global.set_root_path(&p);
    c.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| DomainError::Io {
        what: format!("iceoryx2 prefix {prefix}"),
        why: format!("{e:?}"),
    })?;
    c.global.creation_timeout = CREATION_TIMEOUT;
    Ok(c)
}

#[cfg(feature = "ipc")]
fn default_config() -> Config {
    let mut c = Config::default();
    c.global.creation_timeout = CREATION_TIMEOUT;
    c
}

impl Domain {
    /// The domain a client uses: `MICROGRIP_DOMAIN`, else the deployed directory if it exists,
    /// else the default.
    pub fn for_client() -> Domain {
        if let Some(d) = std::env::var_os(DOMAIN_ENV).filter(|d| !d.is_empty()) {
            return Domain::Dir(PathBuf::from(d));
        }
        // lstat: a dangling or foreign symlink is not a deployment (the client checks it).
        if std::fs::symlink_metadata(DEPLOYED_DOMAIN_DIR).is_ok() {
            return Domain::Dir(PathBuf::from(DEPLOYED_DOMAIN_DIR));
        }
        Domain::Default
    }

    pub fn describe(&self) -> String {
        match self {
            Domain::Default => "the default iceoryx2 domain (/tmp/iceoryx2)".into(),
            Domain::Dir(d) => d.display().to_string(),
        }
    }

    /// A client's iceoryx2 configuration for `gripper`: the daemon's published prefix.
    #[cfg(feature = "ipc")]
    pub fn client_config(&self, gripper: &str) -> Result<Config, DomainError> {
        let dir = match self {
            Domain::Default => return Ok(default_config()),
            Domain::Dir(d) => d,
        };
        let meta = std::fs::metadata(dir).map_err(|e| DomainError::NotPermitted {
            dir: dir.clone(),
            group: 0,
            why: e.to_string(),
        })?;
        let file = domain_file(dir, gripper);
        let text = match std::fs::read_to_string(&file) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                // Not found also when the directory cannot be searched; tell them apart.
                if let Err(e) = std::fs::read_dir(dir) {
                    return Err(DomainError::NotPermitted {
                        dir: dir.clone(),
                        group: meta.gid(),
                        why: e.to_string(),
                    });
                }
                return Err(DomainError::NotServed {
                    dir: dir.clone(),
                    gripper: gripper.to_string(),
                });
            }
            Err(e) => {
                return Err(DomainError::NotPermitted {
                    dir: dir.clone(),
                    group: meta.gid(),
                    why: e.to_string(),
                });
            }
        };
        let prefix = parse_domain_file(&text).ok_or_else(|| DomainError::Unsafe {
            dir: dir.clone(),
            why: format!("{} is malformed", file.display()),
        })?;
        config_for(dir, &prefix)
    }

    /// The daemon's iceoryx2 configuration for `gripper`: checks that the directory can be
    /// trusted, draws a new prefix, removes what an earlier run of this gripper left behind and
    /// publishes the prefix. Call before any iceoryx2 node of the daemon exists.
    ///
    /// `fixed_prefix` replaces the random one (fault injection for the set-up bound's test:
    /// a damaged segment must be reachable at a known name; never for deployments).
    #[cfg(feature = "ipc")]
    pub fn daemon_config(
        &self,
        gripper: &str,
        fixed_prefix: Option<&str>,
    ) -> Result<Config, DomainError> {
        let dir = match self {
            Domain::Default => return Ok(default_config()),
            Domain::Dir(d) => d,
        };
        check_daemon_dir(dir)?;
        let file = domain_file(dir, gripper);
        if let Ok(old) = std::fs::read_to_string(&file)
            && let Some(prefix) = parse_domain_file(&old)
        {
            remove_own_segments(&prefix);
        }
        let prefix = match fixed_prefix {
            None => format!("mg{}_", random_hex(8)?),
            Some(p) => {
                parse_domain_file(&format!("prefix={p}")).ok_or_else(|| DomainError::Io {
                    what: "the injected prefix".into(),
                    why: format!("{p:?} is not of the form mg<alphanumerics>_"),
                })?
            }
        };
        refuse_foreign_segments(dir, &prefix)?;
        let root = dir.join("iox2");
        std::fs::create_dir_all(&root).map_err(io("create the iceoryx2 root"))?;
        // Members create their nodes' files and listener sockets in it.
        std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o2770))
            .map_err(io("set the iceoryx2 root's mode to 2770"))?;
        // Publish atomically: members never read half a file.
        let tmp = dir.join(format!(".{gripper}.domain.tmp"));
        std::fs::write(&tmp, format!("prefix={prefix}\n"))
            .map_err(io(format!("write {}", tmp.display())))?;
        std::fs::set_permissions(&tmp, std::fs::Permissions::from_mode(0o640))
            .map_err(io("set the domain file's mode"))?;
        std::fs::rename(&tmp, &file).map_err(io(format!("publish {}", file.display())))?;
        config_for(dir, &prefix)
    }
}

#[cfg(feature = "ipc")]
fn parse_domain_file(text: &str) -> Option<String> {
    let prefix = text.lines().find_map(|l| l.strip_prefix("prefix="))?.trim();
    let ok = prefix.len() <= 32
        && prefix.starts_with("mg")
        && prefix.ends_with('_')
        && prefix[..prefix.len() - 1]
            .chars()
            .all(|c| c.is_ascii_alphanumeric());
    ok.then(|| prefix.to_string())
}

/// A daemon's domain directory: a directory (not a symlink) owned by the daemon's user or by
/// root, in a group the daemon is in, with no access for others. The daemon sets the
/// set-group-ID bit itself when it owns the directory.
#[cfg(feature = "ipc")]
fn check_daemon_dir(dir: &Path) -> Result<(), DomainError> {
    let unsafe_ = |why: String| DomainError::Unsafe {
        dir: dir.to_path_buf(),
        why,
    };
    let meta = std::fs::symlink_metadata(dir)
        .map_err(|e| unsafe_(format!("it cannot be examined ({e})")))?;
    if !meta.file_type().is_dir() {
        return Err(unsafe_("it is not a directory (a symlink?)".into()));
    }
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    if meta.uid() != me && meta.uid() != 0 {
        return Err(unsafe_(format!(
            "it belongs to uid {}, not to this daemon's user (uid {me}) or root",
            meta.uid()
        )));
    }
    let mode = meta.mode();
    if mode & 0o007 != 0 {
        return Err(unsafe_(format!(
            "its mode {:04o} gives others access (want 2770)",
            mode & 0o7777
        )));
    }
    if !in_group(meta.gid()) {
        return Err(unsafe_(format!(
            "its group (gid {}) is not one of this daemon's groups",
            meta.gid()
        )));
    }
    if mode & 0o2000 == 0 {
        if meta.uid() != me {
            return Err(unsafe_(format!(
                "its mode {:04o} lacks the set-group-ID bit (want 2770)",
                mode & 0o7777
            )));
        }
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o2770))
            .map_err(io("set the domain directory's mode to 2770"))?;
    }
    Ok(())
}

#[cfg(feature = "ipc")]
fn in_group(gid: u32) -> bool {
    // SAFETY: getegid has no preconditions; getgroups writes at most `size` entries.
    unsafe {
        if libc::getegid() == gid {
            return true;
        }
        let mut groups = [0u32; 256];
        let n = libc::getgroups(groups.len() as i32, groups.as_mut_ptr());
        n > 0 && groups[..n as usize].contains(&gid)
    }
}

#[cfg(feature = "ipc")]
fn random_hex(bytes: usize) -> Result<String, DomainError> {
    use std::io::Read;
    let mut b = vec![0u8; bytes];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut b))
        .map_err(io("read /dev/urandom"))?;
    Ok(b.iter().map(|x| format!("{x:02x}")).collect())
}

/// Shared memory under the domain's prefix that someone else put there (a squatter who
/// learnt the prefix) would be opened as the domain's own: refuse to start instead, naming it.
#[cfg(feature = "ipc")]
fn refuse_foreign_segments(dir: &Path, prefix: &str) -> Result<(), DomainError> {
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    let group = std::fs::metadata(dir).map(|m| m.gid()).ok();
    let Ok(entries) = std::fs::read_dir("/dev/shm") else {
        return Ok(());
    };
    for e in entries.flatten() {
        if !e.file_name().to_string_lossy().starts_with(prefix) {
            continue;
        }
        let Ok(m) = e.metadata() else { continue };
        let ours = (m.uid() == me || Some(m.gid()) == group) && m.mode() & 0o007 == 0;
        if !ours {
            return Err(DomainError::Unsafe {
                dir: dir.to_path_buf(),
                why: format!(
                    "{} (uid {}, gid {}, mode {:04o}) is not the domain's: someone else created it under the domain's prefix; remove it as root",
                    e.path().display(),
                    m.uid(),
                    m.gid(),
                    m.mode() & 0o7777
                ),
            });
        }
    }
    Ok(())
}

/// Removes this user's shared-memory segments of an earlier prefix (a SIGKILLed daemon leaves
/// them; with a new prefix nothing would clean them up).
#[cfg(feature = "ipc")]
fn remove_own_segments(prefix: &str) {
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    let Ok(entries) = std::fs::read_dir("/dev/shm") else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name();
        let owned = e.metadata().is_ok_and(|m| m.uid() == me);
        if owned && name.to_string_lossy().starts_with(prefix) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}
