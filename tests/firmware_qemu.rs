//! microgrip-core on a system-on-chip (issue #18): the firmware (`firmware/`) runs both arms'
//! loops on a Cortex-M7 under QEMU (mps2-an500), replaying a sensor trace recorded on the host,
//! and its commands are compared with the host's for the same trace, bit for bit.
//!
//! The trace: both arms of the embedded default config (sim.ron) in closed loop on the
//! simulated plant (noise included), through HAC/LAC and RST, each with moves plain and shaped.
//! The loops' starting state travels to the target as postcard bytes, and the host replays the
//! same bytes. The firmware also counts the instructions of every two-arm step (QEMU's
//! `-icount shift=0`), checked first on a loop of a known number of instructions; the counts
//! are printed (BENCHMARKS.md, "On a Cortex-M7").

mod common;

use microgrip_config::Config;
use microgrip_core::replay::{OUTPUT_F64S_PER_ARM, Replay, ReplayEvent, output_of, step_both};
use microgrip_core::{ArmLoop, ArmLoopCommand, Mode};
use microgrip_plant_sim::gripper::GripperPlant;
use microgrip_wire::Shaping;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Ticks per part of the scenario (50 ms at 20 kHz).
const PART_TICKS: u32 = 1000;

/// The commands: per mode, a plain move out and back, then a shaped one out and back.
fn scenario() -> (Vec<ReplayEvent>, usize) {
    let mut events = Vec::new();
    let mut t = 0;
    let mut at = |tick: u32, command: ArmLoopCommand| events.push(ReplayEvent { tick, command });
    for mode in [Mode::HacLac, Mode::Rst] {
        at(t, ArmLoopCommand::SetMode(mode));
        for (shaping, um) in [
            (Shaping::Off, 2.0),
            (Shaping::Off, -1.0),
            (Shaping::On, 3.0),
            (Shaping::On, 0.5),
        ] {
            at(
                t,
                ArmLoopCommand::MoveTo {
                    um,
                    speed_um_s: 0.0,
                    shaping,
                },
            );
            t += PART_TICKS;
        }
    }
    (events, t as usize)
}

/// Both arms' loops as the daemon builds them, in mode off at rest.
fn loops() -> [ArmLoop; 2] {
    let spec = Config::embedded_default();
    [0, 1].map(|i| {
        spec.controller
            .arm_loop(i, &spec.gripper, Mode::Off)
            .unwrap()
    })
}

/// The recording: the loops in closed loop on the simulated plant, the card's volts converted
/// as the daemon converts them. Returns the measured deflections per tick and the outputs.
fn record(events: &[ReplayEvent], ticks: usize) -> (Vec<[f64; 2]>, Vec<f64>) {
    let spec = Config::embedded_default();
    let mut plant = GripperPlant::new(*spec.sim_plant().unwrap());
    let arms = spec.gripper.arms;
    let mut loops = loops();
    let mut replay = Replay::new(events);
    let (mut trace, mut out) = (Vec::with_capacity(ticks), Vec::new());
    for k in 0..ticks {
        replay.commands_until(k as u32, &mut loops);
        let r = plant.read();
        let y = [0, 1].map(|i| arms[i].deflection_um(r[i].adc_v));
        let cmds = step_both(&mut loops, y);
        plant.write([0, 1].map(|i| arms[i].dac_v(cmds[i].command_v)));
        trace.push(y);
        out.extend(cmds.iter().flat_map(output_of));
    }
    (trace, out)
}

/// The host's replay of `trace` from the loops' bytes.
fn replay_on_host(loops_bytes: &[u8], events: &[ReplayEvent], trace: &[[f64; 2]]) -> Vec<f64> {
    let mut loops: [ArmLoop; 2] = postcard::from_bytes(loops_bytes).unwrap();
    let mut replay = Replay::new(events);
    let mut out = Vec::new();
    for (k, &y) in trace.iter().enumerate() {
        replay.commands_until(k as u32, &mut loops);
        out.extend(step_both(&mut loops, y).iter().flat_map(output_of));
    }
    out
}

fn repo() -> PathBuf {
    PathBuf::from(env!("MICROGRIP_ROOT"))
}

/// Builds the firmware (its own workspace, for thumbv7em-none-eabihf).
fn build_firmware() -> PathBuf {
    let dir = repo().join("firmware");
    let status = Command::new(env!("CARGO"))
        .args(["build", "--release", "--locked", "--quiet"])
        .current_dir(&dir)
        // The outer cargo's settings are the host's, not the firmware's.
        .env_remove("CARGO_TARGET_DIR")
        .env_remove("RUSTFLAGS")
        .status()
        .expect("cargo runs");
    assert!(status.success(), "the firmware does not build");
    dir.join("target/thumbv7em-none-eabihf/release/microgrip-firmware")
}

/// One line of the firmware's cost table.
#[derive(Debug)]
struct Cost {
    mode: String,
    shaped: bool,
    steps: u64,
    mean: u64,
    max: u64,
}

fn field<'a>(line: &'a str, key: &str) -> &'a str {
    line.split_whitespace()
        .find_map(|w| w.strip_prefix(key).and_then(|w| w.strip_prefix('=')))
        .unwrap_or_else(|| panic!("no {key}= in {line:?}"))
}

fn run_qemu(elf: &Path, dir: &Path) -> String {
    let out = Command::new("qemu-system-arm")
        .args([
            "-machine",
            "mps2-an500",
            "-cpu",
            "cortex-m7",
            "-nographic",
            "-monitor",
            "none",
            "-serial",
            "none",
            "-semihosting-config",
            "enable=on,target=native",
            "-icount",
            "shift=0",
            "-kernel",
        ])
        .arg(elf)
        .current_dir(dir)
        .output()
        .expect("qemu-system-arm runs");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "the firmware failed under QEMU: {}\n{stdout}{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

#[test]
fn the_cortex_m7_replays_the_trace_as_the_host_does_bit_for_bit() {
    if Command::new("qemu-system-arm")
        .arg("--version")
        .output()
        .is_err()
    {
        common::skip(
            "the_cortex_m7_replays_the_trace_as_the_host_does_bit_for_bit",
            "no qemu-system-arm (apt-get install qemu-system-arm)",
        );
        return;
    }
    let (events, ticks) = scenario();
    let (trace, recorded) = record(&events, ticks);
    let loops_bytes = postcard::to_allocvec(&loops()).unwrap();
    eprintln!(
        "both loops: {} bytes of postcard (docs/microcontroller.md)",
        loops_bytes.len()
    );
    // The host's replay is the recording: the loop is deterministic, and the replay open loop
    // on the measurements it saw gives the commands it gave.
    let host = replay_on_host(&loops_bytes, &events, &trace);
    assert_eq!(host.len(), ticks * 2 * OUTPUT_F64S_PER_ARM);
    let differ = host
        .iter()
        .zip(&recorded)
        .filter(|(a, b)| a.to_bits() != b.to_bits())
        .count();
    assert_eq!(
        differ, 0,
        "the host's replay differs from its own recording"
    );

    let dir = std::env::temp_dir().join(common::unique_name("firmware-qemu"));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("loops.bin"), &loops_bytes).unwrap();
    let mut ev = Vec::new();
    for e in &events {
        ev.extend(postcard::to_allocvec(e).unwrap());
    }
    std::fs::write(dir.join("events.bin"), ev).unwrap();
    let t: Vec<u8> = trace
        .iter()
        .flat_map(|y| y.iter().flat_map(|v| v.to_le_bytes()))
        .collect();
    std::fs::write(dir.join("trace.bin"), t).unwrap();

    let elf = build_firmware();
    let stdout = run_qemu(&elf, &dir);
    print!("{stdout}");
    let target: Vec<f64> = std::fs::read(dir.join("outputs.bin"))
        .unwrap()
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
        .collect();
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(target.len(), host.len(), "outputs of every tick and arm");

    // Bit for bit: the same IEEE operations in the same order, and libm's functions on both.
    let names = ["command_v", "reference_um", "feedforward_v", "limited"];
    let mut worst = (0.0f64, 0usize);
    let mut differ = 0;
    for (j, (a, b)) in host.iter().zip(&target).enumerate() {
        if a.to_bits() != b.to_bits() {
            differ += 1;
            let d = (a - b).abs();
            if d > worst.0 || d.is_nan() {
                worst = (d, j);
            }
        }
    }
    let per_tick = 2 * OUTPUT_F64S_PER_ARM;
    assert_eq!(
        differ,
        0,
        "{differ} of {} outputs differ; the largest by {} ({} of the {} arm at tick {})",
        host.len(),
        worst.0,
        names[worst.1 % OUTPUT_F64S_PER_ARM],
        ["left", "right"][(worst.1 % per_tick) / OUTPUT_F64S_PER_ARM],
        worst.1 / per_tick
    );
    // The trace moved the arms (a replay that did nothing would also agree).
    let commands: Vec<f64> = host.iter().step_by(OUTPUT_F64S_PER_ARM).copied().collect();
    let span = commands.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(span > 10.0, "the commands reach {span} V only");

    // The counter counts instructions: the calibration loop's 2 per iteration, to one count.
    let cal = stdout
        .lines()
        .find(|l| l.starts_with("calibration:"))
        .expect("a calibration line");
    let words: Vec<u64> = cal
        .split_whitespace()
        .filter_map(|w| w.parse().ok())
        .collect();
    let (counted, executed) = (words[0], words[1]);
    assert!(
        counted.abs_diff(executed) <= 40,
        "the SysTick conversion is off: {counted} counted for {executed}"
    );
    let costs: Vec<Cost> = stdout
        .lines()
        .filter(|l| l.starts_with("cost:"))
        .map(|l| Cost {
            mode: field(l, "mode").to_string(),
            shaped: field(l, "shaped") == "1",
            steps: field(l, "steps").parse().unwrap(),
            mean: field(l, "mean").parse().unwrap(),
            max: field(l, "max").parse().unwrap(),
        })
        .collect();
    for (mode, shaped) in [
        ("hac-lac", false),
        ("hac-lac", true),
        ("rst", false),
        ("rst", true),
    ] {
        let c = costs
            .iter()
            .find(|c| c.mode == mode && c.shaped == shaped)
            .unwrap_or_else(|| panic!("no steps of {mode} shaped={shaped}: {costs:?}"));
        assert!(c.steps > 500, "{c:?}");
        assert!(c.mean > 0 && c.max >= c.mean, "{c:?}");
        // Issue #18's budget, a deterministic count like the callgrind gate's (not a time):
        // one two-arm step, shaped or not, within 6000 instructions, which leaves 3x headroom
        // at 20 kHz on a 400 MHz Cortex-M7 at up to 1.1 cycles per instruction.
        assert!(
            c.max <= 6000,
            "{mode} shaped={shaped}: a two-arm step took {} instructions (budget 6000)",
            c.max
        );
    }
}
