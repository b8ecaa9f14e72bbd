//! The systemd unit of a deployed gripper, rendered from its configuration so that the two
//! cannot disagree: the CPU the control thread pins must be in `CPUAffinity=`, its SCHED_FIFO
//! priority within `LimitRTPRIO=`, the Comedi device the only one `DeviceAllow=` admits, and
//! the domain directory the one its mount unit mounts. `config/microgripd.service` and
//! `config/run-microgrip.mount` are this output for `config/rig.ron`
//! (daemon/tests/systemd_unit.rs checks them and every setting).

use microgrip_config::{BackendSpec, Spec};
use microgrip_wire::domain::Domain;

/// `TimeoutStopSec=`: above `microgrip_config::MAX_STOP_RAMP_MS` plus the shutdown's own bound.
pub const STOP_TIMEOUT_S: u64 = 10;

/// Where the unit puts things.
#[derive(Clone, Debug)]
pub struct UnitParams {
    /// The installed microgripd binary.
    pub bin: String,
    /// The installed configuration file.
    pub config: String,
    pub user: String,
    pub group: String,
    /// `CPUAffinity=` (a cpuset list such as `0-3`).
    pub cpus: String,
}

/// The domain's own tmpfs: what `microgripd unit --mount` renders.
#[derive(Clone, Debug)]
pub struct MountParams {
    /// The service user's and group's numeric ids (tmpfs takes no names).
    pub uid: u32,
    pub gid: u32,
    /// `size=`: the most the group's members can fill (MiB).
    pub size_mib: u32,
    /// `nr_inodes=`: the most files they can make.
    pub inodes: u32,
}

/// The deployed domain's default size: a daemon with the shipped capacities (128 clients, a
/// 256-batch telemetry ring) uses 24 MiB, each client about 90 KiB (docs/deployment.md,
/// measured), so 128 clients fit with room for a restart's overlap.
pub const DEFAULT_DOMAIN_SIZE_MIB: u32 = 64;
/// The deployed domain's default file count: a daemon makes 40, each client about 17.
pub const DEFAULT_DOMAIN_INODES: u32 = 16384;

/// Why no unit can be written for a configuration.
#[derive(Debug, thiserror::Error)]
pub enum UnitError {
    #[error("loop.cpu {cpu} is not in the service's CPUs {cpus:?}")]
    CpuOutsideAffinity { cpu: u32, cpus: String },
    #[error("CPU list {0:?} is not of the form 0-3,5")]
    BadCpuList(String),
    #[error(
        "ipc.domain must be Dir(\"/run/<name>\") for a deployed gripper (a tmpfs of its own is mounted there; <name> of letters, digits and _): {0}"
    )]
    Domain(String),
    #[error("{what} {value:?} contains characters a unit file cannot carry")]
    BadValue { what: &'static str, value: String },
}

/// Parses a cpuset list (`0-3,5`).
pub fn parse_cpu_list(list: &str) -> Result<Vec<u32>, UnitError> {
    let bad = || UnitError::BadCpuList(list.to_string());
    let mut cpus = Vec::new();
    for part in list.split(',') {
        let part = part.trim();
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (u32, u32) =
                    (a.parse().map_err(|_| bad())?, b.parse().map_err(|_| bad())?);
                if a > b || b > 4095 {
                    return Err(bad());
                }
                cpus.extend(a..=b);
            }
            None => cpus.push(part.parse().map_err(|_| bad())?),
        }
    }
    Ok(cpus)
}

fn plain(what: &'static str, v: &str) -> Result<(), UnitError> {
    let ok = !v.is_empty()
        && v.chars()
            .all(|c| c.is_ascii_alphanumeric() || "/-_.".contains(c));
    if ok {
        Ok(())
    } else {
        Err(UnitError::BadValue {
            what,
            value: v.chars().take(80).collect(),
        })
    }
}

/// The deployed domain directory, `/run/<name>`, `<name>` plain enough that its mount unit's
/// name is `run-<name>.mount` with nothing to escape.
pub fn deployed_domain(spec: &Spec) -> Result<String, UnitError> {
    match &spec.ipc.domain {
        Domain::Dir(d) => d
            .strip_prefix("/run/")
            .ok()
            .map(|r| r.display().to_string())
            .filter(|r| !r.is_empty() && r.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'))
            .map(|r| format!("/run/{r}"))
            .ok_or_else(|| UnitError::Domain(d.display().to_string())),
        Domain::Default => Err(UnitError::Domain("Default".into())),
    }
}

/// The name of the mount unit of the domain directory `dir` (`/run/microgrip` →
/// `run-microgrip.mount`, as systemd names it).
pub fn mount_unit_name(dir: &str) -> String {
    format!("{}.mount", dir.trim_start_matches('/').replace('/', "-"))
}

/// The mount unit of the deployed domain: a tmpfs of its own, the group's only, bounded in
/// size and files, so that members can fill no storage but the domain's and nobody else can
/// list, create or read anything in it (docs/deployment.md).
pub fn render_mount(spec: &Spec, m: &MountParams) -> Result<String, UnitError> {
    let dir = deployed_domain(spec)?;
    let mut u = String::new();
    let mut line = |s: &str| {
        u.push_str(s);
        u.push('\n');
    };
    line("# The domain of the microgripd gripper: its shared memory, the service group's only.");
    line(&format!(
        "# Rendered by `microgripd unit --mount --config {}` (deploy/install.sh).",
        spec.origin
    ));
    line("[Unit]");
    line("Description=microgrip domain (the gripper's shared memory, the group's only)");
    line("Documentation=file:///usr/local/share/doc/microgrip/deployment.md");
    line("");
    line("[Mount]");
    line("What=tmpfs");
    line(&format!("Where={dir}"));
    line("Type=tmpfs");
    line(
        "# 2770: the service user and its group only; set-group-ID, so every file is the group's.",
    );
    line("# size= and nr_inodes=: a member can fill this and nothing else (the daemon and its");
    line("# clients report a full domain instead of dying).");
    line(&format!(
        "Options=mode=2770,uid={},gid={},size={}m,nr_inodes={},nosuid,nodev,noexec",
        m.uid, m.gid, m.size_mib, m.inodes
    ));
    line("");
    line("[Install]");
    line("WantedBy=multi-user.target");
    Ok(u)
}

/// The unit text.
pub fn render(spec: &Spec, p: &UnitParams) -> Result<String, UnitError> {
    plain("binary path", &p.bin)?;
    plain("config path", &p.config)?;
    plain("user", &p.user)?;
    plain("group", &p.group)?;
    let cpus = parse_cpu_list(&p.cpus)?;
    if !cpus.contains(&spec.loop_.cpu) {
        return Err(UnitError::CpuOutsideAffinity {
            cpu: spec.loop_.cpu,
            cpus: p.cpus.clone(),
        });
    }
    let domain_dir = deployed_domain(spec)?;
    let device = match &spec.backend {
        BackendSpec::Comedi(c) => {
            plain("device", &c.device)?;
            Some(c.device.clone())
        }
        BackendSpec::Sim(_) => None,
    };
    // The watchdog: heartbeats come every 100 ms while the loop runs; 2 s is generous for a
    // loaded machine and short for a stalled loop holding a voltage.
    let watchdog_s = 2;
    // The longest stop ramp a config may ask for (5 s) plus the second shutdown may take
    // beyond it (tests/shutdown.rs), with room to spare.
    let stop_timeout_s = STOP_TIMEOUT_S;
    let mut u = String::new();
    let mut line = |s: &str| {
        u.push_str(s);
        u.push('\n');
    };
    line("# microgripd: the real-time control daemon of the piezo microgripper.");
    line(&format!(
        "# Rendered by `microgripd unit --config {}` (deploy/install.sh); edit the config, not this file.",
        spec.origin
    ));
    line("[Unit]");
    line("Description=microgrip real-time control daemon (piezo microgripper, 20 kHz)");
    line("Documentation=file:///usr/local/share/doc/microgrip/deployment.md");
    line("After=local-fs.target");
    line(&format!(
        "# The domain's own tmpfs ({}): mounted before the daemon starts and",
        mount_unit_name(&domain_dir)
    ));
    line("# kept across its restarts, so clients never look for the gripper elsewhere.");
    line(&format!("RequiresMountsFor={domain_dir}"));
    line("");
    line("[Service]");
    line("# READY=1 once the real-time set-up, the backend and the services are up.");
    line("Type=notify");
    line("NotifyAccess=main");
    line(&format!("ExecStart={} --config {}", p.bin, p.config));
    line("# After any end (stop, crash, SIGKILL, watchdog): both outputs to 0 V.");
    line(&format!(
        "ExecStopPost={} park --config {}",
        p.bin, p.config
    ));
    line("# Heartbeats only while the control loop advances.");
    line(&format!("WatchdogSec={watchdog_s}"));
    line("# SIGTERM ramps both outputs to 0 V over safety.stop_ramp_ms, then exits 0.");
    line("KillSignal=SIGTERM");
    line(&format!("TimeoutStopSec={stop_timeout_s}"));
    line("Restart=on-failure");
    line("RestartSec=1");
    line("# 78 (EX_CONFIG): a configuration that cannot work; restarting will not help.");
    line("RestartPreventExitStatus=78");
    line(&format!("User={}", p.user));
    line(&format!("Group={}", p.group));
    line("# Real time, and nothing else: SCHED_FIFO and mlockall.");
    line("AmbientCapabilities=CAP_SYS_NICE CAP_IPC_LOCK");
    line("CapabilityBoundingSet=CAP_SYS_NICE CAP_IPC_LOCK");
    line(&format!("LimitRTPRIO={}", spec.loop_.sched_fifo_priority));
    line("LimitMEMLOCK=infinity");
    line(&format!(
        "# The control thread pins CPU {} (loop.cpu); the other threads use the rest.",
        spec.loop_.cpu
    ));
    line(&format!("CPUAffinity={}", p.cpus));
    line("NoNewPrivileges=yes");
    line("ProtectSystem=strict");
    line("ProtectHome=yes");
    line("PrivateTmp=yes");
    line("PrivateDevices=yes");
    match &device {
        Some(d) => {
            line("# The one device it drives, through the private /dev.");
            line(&format!("BindPaths={d}"));
            line(&format!("DeviceAllow={d} rw"));
        }
        None => line("# The simulated plant: no device."),
    }
    line("ProtectKernelTunables=yes");
    line("ProtectKernelModules=yes");
    line("ProtectControlGroups=yes");
    line("LockPersonality=yes");
    line("# The domain (docs/deployment.md): the only place it writes. The daemon makes");
    line("# set-group-ID directories there, so no RestrictSUIDSGID=.");
    line(&format!("ReadWritePaths={domain_dir}"));
    line("UMask=0007");
    line("");
    line("[Install]");
    line("WantedBy=multi-user.target");
    Ok(u)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_lists_parse_and_bad_ones_are_refused() {
        assert_eq!(parse_cpu_list("0-3,5").unwrap(), vec![0, 1, 2, 3, 5]);
        assert_eq!(parse_cpu_list("1").unwrap(), vec![1]);
        for bad in ["", "a", "3-1", "0-99999", "1,,2"] {
            assert!(parse_cpu_list(bad).is_err(), "{bad}");
        }
    }
}
