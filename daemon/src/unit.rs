//! The systemd unit of a deployed gripper, rendered from its configuration so that the two
//! cannot disagree: the CPU the control thread pins must be in `CPUAffinity=`, its SCHED_FIFO
//! priority within `LimitRTPRIO=`, the Comedi device the only one `DeviceAllow=` admits, and
//! the domain directory the one the unit creates. `config/microgripd.service` is this output
//! for `config/rig.ron` (daemon/tests/systemd_unit.rs checks it and every setting).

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

/// Why no unit can be written for a configuration.
#[derive(Debug, thiserror::Error)]
pub enum UnitError {
    #[error("loop.cpu {cpu} is not in the service's CPUs {cpus:?}")]
    CpuOutsideAffinity { cpu: u32, cpus: String },
    #[error("CPU list {0:?} is not of the form 0-3,5")]
    BadCpuList(String),
    #[error(
        "ipc.domain must be Dir(\"/run/<name>\") for a deployed gripper (the unit creates it as RuntimeDirectory): {0}"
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
    let runtime_dir = match &spec.ipc.domain {
        Domain::Dir(d) => d
            .strip_prefix("/run/")
            .ok()
            .map(|r| r.display().to_string())
            .filter(|r| !r.is_empty() && !r.contains('/'))
            .ok_or_else(|| UnitError::Domain(d.display().to_string()))?,
        Domain::Default => return Err(UnitError::Domain("Default".into())),
    };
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
    line(
        "# The domain: only the group reaches it (docs/deployment.md; the daemon makes set-group-ID",
    );
    line("# directories there, so no RestrictSUIDSGID=). Kept across restarts, so");
    line("# clients never fall back to another domain while the daemon restarts.");
    line(&format!("RuntimeDirectory={runtime_dir}"));
    line("RuntimeDirectoryMode=2770");
    line("RuntimeDirectoryPreserve=yes");
    line("# iceoryx2's shared memory.");
    line("ReadWritePaths=/dev/shm");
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
