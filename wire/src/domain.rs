//! Where a gripper's iceoryx2 resources live, and who may reach them (docs/deployment.md).
//!
//! - [`Domain::Default`]: iceoryx2's own defaults (`/tmp/iceoryx2`, prefix `iox2_`). For a
//!   development machine where the daemon and its clients are one user.
//! - [`Domain::Dir`]: a deployed gripper. Every resource of the domain is a file under one
//!   directory (`/run/microgrip` when deployed: a tmpfs of its own, with a size bound) that
//!   belongs to the gripper's group, has the set-group-ID bit and no access for others: only
//!   members can list its names, create files in it or fill it. iceoryx2's root is
//!   `<dir>/iox2/`, and its services are of the file-backed type
//!   [`crate::domain_service::DomainService`]: nothing lives in the world-listable,
//!   world-writable `/dev/shm`. The files are owner+group (the patched iceoryx2-cal,
//!   vendor/README.md), and the directory is not sticky, so the daemon removes what dead or
//!   departed clients of any member leave. Each daemon start draws a new random prefix and
//!   publishes it in `<dir>/<gripper>.domain` (readable by members only).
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
            DomainError::NotPermitted { dir, group, why } => {
                let name = group_name(*group).unwrap_or_else(|| format!("gid {group}"));
                write!(
                    f,
                    "the gripper domain {} is not accessible ({why}): only members of its group {name} (gid {group}) may use it; ask an administrator to add you (sudo usermod -aG {name} $USER, then log in again)",
                    dir.display()
                )
            }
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

/// The name of group `gid` (None when it has none).
pub fn group_name(gid: u32) -> Option<String> {
    let mut buf = vec![0u8; 4096];
    // SAFETY: a zeroed group is a valid out-buffer; getgrgid_r writes into it and into `buf`
    // (of the length given) and sets `out` to it, or to NULL when there is no such group.
    let mut grp: libc::group = unsafe { core::mem::zeroed() };
    let mut out: *mut libc::group = core::ptr::null_mut();
    // SAFETY: as above: every pointer is to a live local of the right type and length.
    let r =
        unsafe { libc::getgrgid_r(gid, &mut grp, buf.as_mut_ptr().cast(), buf.len(), &mut out) };
    if r != 0 || out.is_null() || grp.gr_name.is_null() {
        return None;
    }
    // SAFETY: gr_name points into `buf`, NUL-terminated by getgrgid_r.
    Some(
        unsafe { std::ffi::CStr::from_ptr(grp.gr_name) }
            .to_string_lossy()
            .into_owned(),
    )
}

/// Calls `f` with the password database's entry of `uid` (None when there is none).
fn with_passwd<T>(uid: u32, f: impl FnOnce(&libc::passwd) -> T) -> Option<T> {
    let mut buf = vec![0u8; 4096];
    // SAFETY: a zeroed passwd is a valid out-buffer; getpwuid_r writes into it and into `buf`
    // (of the length given) and sets `out` to it, or to NULL when there is no such user.
    let mut pw: libc::passwd = unsafe { core::mem::zeroed() };
    let mut out: *mut libc::passwd = core::ptr::null_mut();
    // SAFETY: as above: every pointer is to a live local of the right type and length.
    let r = unsafe { libc::getpwuid_r(uid, &mut pw, buf.as_mut_ptr().cast(), buf.len(), &mut out) };
    if r != 0 || out.is_null() || pw.pw_name.is_null() {
        return None;
    }
    // The entry's strings point into `buf`, alive for the call.
    Some(f(&pw))
}

/// The name of user `uid` (None when it has none).
pub fn user_name(uid: u32) -> Option<String> {
    with_passwd(uid, |pw| {
        // SAFETY: pw_name is non-null (checked) and NUL-terminated in the buffer of
        // getpwuid_r, alive during this call.
        unsafe { std::ffi::CStr::from_ptr(pw.pw_name) }
            .to_string_lossy()
            .into_owned()
    })
}

/// The groups of user `uid` (its primary group and every supplementary one, from the group
/// database as `getgrouplist` reads it), None when there is no such user. What a process of
/// that user may get after its next login: the live view admits a local peer by this.
pub fn user_groups(uid: u32) -> Option<Vec<u32>> {
    with_passwd(uid, |pw| {
        let mut groups = vec![0 as libc::gid_t; 64];
        loop {
            let mut n = groups.len() as libc::c_int;
            // SAFETY: pw_name is NUL-terminated in the buffer of getpwuid_r (alive during this call);
            // `groups` holds `n` entries, and
            // getgrouplist writes at most that many and sets `n` to the count it needs.
            let r =
                unsafe { libc::getgrouplist(pw.pw_name, pw.pw_gid, groups.as_mut_ptr(), &mut n) };
            if r >= 0 {
                groups.truncate(n.max(0) as usize);
                return groups;
            }
            // Too small: `n` is the size needed.
            groups.resize((n as usize).max(groups.len() * 2), 0);
        }
    })
}

/// Why iceoryx2 may have failed to create a node under `config`: the first of its
/// directories (the root, its `nodes/` and `services/`) that this user cannot create files
/// in, with its owner, group and mode, and what to do. iceoryx2 itself says only
/// `UnableToGenerateUniqueNodeId` or "error code 1". None when every directory that exists is
/// writable (the failure is something else).
#[cfg(feature = "ipc")]
pub fn unwritable_iceoryx2_dir(config: &Config) -> Option<String> {
    use std::os::unix::ffi::OsStrExt;
    let root = PathBuf::from(std::ffi::OsStr::from_bytes(
        config.global.root_path().as_bytes(),
    ));
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    let me_name = user_name(me).unwrap_or_else(|| format!("uid {me}"));
    for dir in [root.clone(), root.join("nodes"), root.join("services")] {
        let Ok(meta) = std::fs::metadata(&dir) else {
            continue;
        };
        let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
        // SAFETY: `c` is a NUL-terminated path; access reads it only.
        if unsafe { libc::access(c.as_ptr(), libc::W_OK | libc::X_OK) } == 0 {
            continue;
        }
        let owner = user_name(meta.uid()).unwrap_or_else(|| format!("uid {}", meta.uid()));
        let group = group_name(meta.gid()).unwrap_or_else(|| format!("gid {}", meta.gid()));
        return Some(format!(
            "iceoryx2's directory {} belongs to {owner}, group {group}, mode {:04o}: this user ({me_name}) cannot create its files there. \
             Another user's iceoryx2 program made it (often a run under sudo). Either run as {owner}, \
             or, with no iceoryx2 program running, remove it (sudo rm -rf {}) and start again as one user, \
             or share a gripper between users the supported way: a deployed domain (ipc.domain, deploy/install.sh, docs/deployment.md)",
            dir.display(),
            meta.mode() & 0o7777,
            root.display()
        ));
    }
    None
}

/// Below this many free bytes a domain's tmpfs counts as full: too little for a client's
/// segments (a few hundred KiB), let alone a daemon's.
pub const FULL_BELOW_BYTES: u64 = 4 << 20;

/// When `dir`'s file system is full (less than [`FULL_BELOW_BYTES`] free), what to say:
/// how much is free of how much, and what to do. None while there is room, or when it cannot
/// be told.
pub fn full_message(dir: &Path) -> Option<String> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    // SAFETY: a zeroed statvfs is a valid out-buffer; statvfs writes it through a valid
    // pointer for a NUL-terminated path.
    let mut st: libc::statvfs = unsafe { core::mem::zeroed() };
    // SAFETY: `c` is NUL-terminated and `st` a live statvfs.
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return None;
    }
    let free = st.f_bavail as u64 * st.f_frsize as u64;
    let total = st.f_blocks as u64 * st.f_frsize as u64;
    (free < FULL_BELOW_BYTES).then(|| {
        format!(
            "the gripper domain {} is full ({} KiB free of {} KiB): no room for the shared memory of a connection; find what fills it (du -ah {}) and remove it",
            dir.display(),
            free / 1024,
            total / 1024,
            dir.display()
        )
    })
}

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
    ) -> Result<DaemonDomain, DomainError> {
        let dir = match self {
            Domain::Default => {
                return Ok(DaemonDomain {
                    config: default_config(),
                    notes: Vec::new(),
                });
            }
            Domain::Dir(d) => d,
        };
        let notes = check_daemon_dir(dir)?;
        let root = dir.join("iox2");
        let file = domain_file(dir, gripper);
        if let Ok(old) = std::fs::read_to_string(&file)
            && let Some(prefix) = parse_domain_file(&old)
        {
            remove_earlier_run(&root, &prefix);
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
        refuse_foreign_files(dir, &root, &prefix)?;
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
        let mut config = config_for(dir, &prefix)?;
        // Never wait for a resource a client is (or claims to be) still initializing: a
        // client's broken or foreign segment held the daemon's IPC thread for the whole 2 s of
        // the default timeout at every attempt (issue #22). A connection that cannot be made
        // at once is dropped and counted (`ipc::server`), and made at the client's next change.
        config.global.creation_timeout = DAEMON_CREATION_TIMEOUT;
        Ok(DaemonDomain { config, notes })
    }
}

/// The daemon's domain: its iceoryx2 configuration, and what the checks of the directory
/// have to say that is not a refusal (for its log).
#[cfg(feature = "ipc")]
pub struct DaemonDomain {
    pub config: Config,
    pub notes: Vec<String>,
}

/// How long the daemon waits for a resource another process is still initializing: not at
/// all in a deployed domain (a client's resources are its own business; the daemon's own
/// are created, not opened).
pub const DAEMON_CREATION_TIMEOUT: std::time::Duration = std::time::Duration::ZERO;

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
/// root, in a group the daemon is in, with no access for others, on a tmpfs (its files are
/// shared memory: on a disk they would be written out). The daemon sets the set-group-ID bit
/// itself when it owns the directory. A directory that shares its tmpfs with the rest of the
/// system (not a mount of its own) is used, with a note: whoever fills that tmpfs starves the
/// gripper, and a member can fill it for everyone.
#[cfg(feature = "ipc")]
fn check_daemon_dir(dir: &Path) -> Result<Vec<String>, DomainError> {
    let unsafe_ = |why: String| DomainError::Unsafe {
        dir: dir.to_path_buf(),
        why,
    };
    let meta = std::fs::symlink_metadata(dir).map_err(|e| {
        unsafe_(format!(
            "it cannot be examined ({e}){}",
            if e.kind() == std::io::ErrorKind::NotFound {
                ": on a lab PC, deploy/install.sh creates it (a tmpfs for the gripper's group); on a development machine, drop `ipc.domain` (the default domain) or create the directory (mode 2770, on a tmpfs)"
            } else {
                ""
            }
        ))
    })?;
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
    let fs = filesystem_type(dir)
        .map_err(|e| unsafe_(format!("its file system cannot be examined ({e})")))?;
    if fs != TMPFS_MAGIC {
        return Err(unsafe_(format!(
            "it is not on a tmpfs (file system type {fs:#x}): its files are the gripper's shared memory and would be written to disk; mount a tmpfs there (deploy/install.sh does: mode 2770, the group's, with a size bound)"
        )));
    }
    let mut notes = Vec::new();
    let parent = dir.parent().and_then(|p| std::fs::metadata(p).ok());
    if parent.is_some_and(|p| p.dev() == meta.dev()) {
        notes.push(format!(
            "the gripper domain {} shares its tmpfs with its parent directory: whoever fills that tmpfs starves the gripper; a tmpfs of its own with a size= bound keeps the group's memory apart (deploy/install.sh mounts one)",
            dir.display()
        ));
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
    Ok(notes)
}

/// statfs's `f_type` of a tmpfs.
#[cfg(feature = "ipc")]
const TMPFS_MAGIC: i64 = 0x0102_1994;

/// The file system type (`statfs`'s `f_type`) of `dir`.
#[cfg(feature = "ipc")]
fn filesystem_type(dir: &Path) -> std::io::Result<i64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes())?;
    // SAFETY: a zeroed statfs is a valid out-buffer; statfs writes it through a valid pointer
    // for a NUL-terminated path.
    let mut st: libc::statfs = unsafe { core::mem::zeroed() };
    // SAFETY: `c` is NUL-terminated and `st` a live statfs.
    if unsafe { libc::statfs(c.as_ptr(), &mut st) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(st.f_type as i64)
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

/// Files under the domain's new prefix that someone else put there would be opened as the
/// daemon's own: refuse to start instead, naming them. In a 2770 directory only members can
/// create files, and the prefix is new, so this is a member's damage (or a test's).
#[cfg(feature = "ipc")]
fn refuse_foreign_files(dir: &Path, root: &Path, prefix: &str) -> Result<(), DomainError> {
    let mut found = None;
    walk(root, &mut |path, name| {
        if found.is_none() && name.starts_with(prefix) {
            found = Some(path.to_path_buf());
        }
    });
    match found {
        None => Ok(()),
        Some(f) => {
            let m = std::fs::symlink_metadata(&f).ok();
            Err(DomainError::Unsafe {
                dir: dir.to_path_buf(),
                why: format!(
                    "{} (uid {}, mode {:04o}) is not the domain's: someone put it there under the daemon's new prefix; remove it",
                    f.display(),
                    m.as_ref().map_or(0, |m| m.uid()),
                    m.as_ref().map_or(0, |m| m.mode() & 0o7777)
                ),
            })
        }
    }
}

/// Every file below `root` (depth first), with its name; directories are entered.
#[cfg(feature = "ipc")]
fn walk(root: &Path, f: &mut dyn FnMut(&Path, &str)) {
    let Ok(entries) = std::fs::read_dir(root) else {
        return;
    };
    for e in entries.flatten() {
        let path = e.path();
        if e.file_type().is_ok_and(|t| t.is_dir()) {
            walk(&path, f);
        } else {
            f(&path, &e.file_name().to_string_lossy());
        }
    }
}

/// Removes what an earlier run of this gripper (its prefix) left under the iceoryx2 root: a
/// SIGKILLed daemon's resources and its clients' (any member's: the directory is not sticky),
/// which nothing would clean up under a new prefix, then the node directories they emptied.
#[cfg(feature = "ipc")]
fn remove_earlier_run(root: &Path, prefix: &str) {
    walk(root, &mut |path, name| {
        if name.starts_with(prefix) {
            let _ = std::fs::remove_file(path);
        }
    });
    if let Ok(entries) = std::fs::read_dir(root.join("nodes")) {
        for e in entries.flatten() {
            // Fails (and is left alone) unless it is empty.
            let _ = std::fs::remove_dir(e.path());
        }
    }
}
