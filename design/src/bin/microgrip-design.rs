//! `microgrip-design`: the control engineer's tool. `report` prints the paper's analyses
//! computed from this code, `plot` writes the figures as SVG, `identify` runs the paper's
//! identification on the backend a config names (the simulated plant by default, the emulated
//! card, a real card) and writes the fitted design model as a RON fragment.

use clap::{Args, Parser, Subcommand};
use microgrip_config::{Config, Spec};
use microgrip_control::analysis::oscillatory_modes;
use microgrip_control::models::PlantVariant;
use microgrip_design::design::{DesignSetup, LoopReport, Report, report};
use microgrip_design::identify::{Driver, identify_hysteresis, identify_modes, ron_fragment};
use microgrip_plant_sim::coleman::ColemanReading;
use microgripd::backend::{self, Backend};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "microgrip-design",
    version,
    about = "Design report, figures and identification of the piezo microgripper"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// The paper's analyses computed from this code (margins, damping, step responses).
    Report {
        /// One JSON object, units in the keys.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        setup: SetupArgs,
    },
    /// Write the figures (SVG).
    Plot {
        #[arg(long, value_name = "DIR")]
        out: std::path::PathBuf,
        #[command(flatten)]
        setup: SetupArgs,
    },
    /// The automatic design (issue #17) of the setup's model (the paper's, or one arm's of a
    /// config): the PPF, the HAC and the RST's horizon, each with the criterion that chose
    /// it, beside the setup's own design; `--out` writes the arm's section as RON.
    Tune {
        #[command(flatten)]
        setup: SetupArgs,
        /// Write `left: Some((..))` / `right: Some((..))` (the arm of --arm) for the
        /// `controller: (..)` section, with the setup's feedforward.
        #[arg(long, value_name = "FILE")]
        out: Option<std::path::PathBuf>,
    },
    /// Commission a gripper (issue #17) on the backend its config names: per arm, a sanity
    /// check of the wiring, the identification, the automatic design and closed-loop steps
    /// measured against the design; writes the config with each arm's own design, validated.
    Commission {
        #[arg(long, value_name = "FILE")]
        config: String,
        /// The commissioned config.
        #[arg(long, value_name = "FILE")]
        out: std::path::PathBuf,
        /// Also write the report there: report.txt, report.json, and per arm SVG plots of the
        /// measured against the fitted frequency response, the PPF root locus with the chosen
        /// gain, and the predicted against the measured steps.
        #[arg(long, value_name = "DIR")]
        report: Option<std::path::PathBuf>,
        /// Print the report as one JSON object on stdout (the account goes to stderr).
        #[arg(long)]
        json: bool,
        /// The HAC/LAC's and the RST's least gain margin over alpha0 +- alphaE (dB).
        #[arg(long, default_value_t = 10.0, value_parser = in_range(3.0, 40.0))]
        min_gain_margin_db: f64,
        /// Their least phase margin over alpha0 +- alphaE (deg).
        #[arg(long, default_value_t = 60.0, value_parser = in_range(20.0, 89.0))]
        min_phase_margin_deg: f64,
        #[command(flatten)]
        run: MeasureArgs,
    },
    /// Identify the plant on the configured backend (section IV).
    Identify {
        /// The configuration whose backend and gripper to use (default: the embedded sim).
        #[arg(long, value_name = "FILE")]
        config: Option<String>,
        /// The arm to identify.
        #[arg(long, value_parser = ["left", "right"], default_value = "left")]
        arm: String,
        /// Write the fitted parameters as a RON fragment for `controller: (..)`.
        #[arg(long, value_name = "FILE")]
        out: Option<std::path::PathBuf>,
        #[command(flatten)]
        run: MeasureArgs,
    },
}

/// How a measurement on a backend runs (identify, commission).
#[derive(Args)]
struct MeasureArgs {
    /// Coarse frequencies of the swept sine (log-spaced, 600 to 10^4 rad/s).
    #[arg(long, default_value_t = 120, value_parser = clap::value_parser!(u32).range(20..=2000))]
    points: u32,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
    /// Drive the card even though another process holds its lock file (a daemon that owns
    /// it is refused anyway by the driver's subdevice locks).
    #[arg(long)]
    force: bool,
    /// Save every tick the arms were driven through (the voltage applied, the deflection
    /// measured) as MCAP, one channel per arm and phase (`/design/left/hysteresis`, ...):
    /// the raw excitation and response behind every fit (docs/recording.md).
    #[arg(long, value_name = "FILE.mcap")]
    save_raw: Option<std::path::PathBuf>,
}

impl MeasureArgs {
    /// Starts the raw log, if asked for.
    fn start_raw(&self, what: &str) -> Result<(), String> {
        match &self.save_raw {
            Some(p) => microgrip_design::raw_log::start(p, what),
            None => Ok(()),
        }
    }
}

/// Ends the raw log (after the run, whatever its outcome: what was measured is kept).
fn finish_raw(result: Result<(), String>) -> Result<(), String> {
    let finished = microgrip_design::raw_log::finish();
    match finished {
        Ok(Some((path, n))) => eprintln!(
            "microgrip-design: the raw excitation and response: {n} ticks in {}",
            path.display()
        ),
        Ok(None) => {}
        Err(e) => return result.and(Err(e)),
    }
    result
}

#[derive(Args)]
struct SetupArgs {
    /// D(s) variant: modal (default), n-corrected, eq5-printed (the misprint).
    #[arg(long, value_parser = |s: &str| s.parse::<PlantVariant>())]
    plant: Option<PlantVariant>,
    /// Eq (6) reading: default (alpha per amplifier-input volt), as-printed.
    #[arg(long, value_parser = |s: &str| s.parse::<ColemanReading>())]
    coleman: Option<ColemanReading>,
    /// RST control horizon (ms, 0.001 to 10000, as `controller.rst.tc_ms`; default 3.47).
    #[arg(long, value_parser = in_range(1e-3, 1e4))]
    rst_tc_ms: Option<f64>,
    /// RST filtering horizon (ms, 0.001 to 1e7, as `controller.rst.tf_ms`; default 1e6:
    /// filter poles = plant poles).
    #[arg(long, value_parser = in_range(1e-3, 1e7))]
    rst_tf_ms: Option<f64>,
    /// Take the design model and controllers from a microgripd config.
    #[arg(long, value_name = "FILE")]
    config: Option<String>,
    /// With --config: the arm whose design to take (its own section, or the shared one).
    #[arg(long, value_parser = ["left", "right"], default_value = "left", requires = "config")]
    arm: String,
}

/// A parser of a number in `[lo, hi]`: the range a config's field of the same meaning has
/// (`--rst-tc-ms 1e-300` panicked in the margin analysis of a degenerate design).
fn in_range(lo: f64, hi: f64) -> impl Fn(&str) -> Result<f64, String> + Clone {
    move |s: &str| match s.parse::<f64>() {
        Ok(v) if v.is_finite() && (lo..=hi).contains(&v) => Ok(v),
        _ => Err(format!("{s:?} is not a number from {lo} to {hi}")),
    }
}

impl SetupArgs {
    fn setup(&self) -> Result<DesignSetup, String> {
        let mut s = match &self.config {
            Some(path) => microgrip_design::config_setup::from_config_file(
                path,
                usize::from(self.arm == "right"),
            )?,
            None => DesignSetup::default(),
        };
        // Explicit flags override the config file.
        if let Some(v) = self.plant {
            s = s.with_variant(v);
        }
        if let Some(v) = self.coleman {
            s.coleman = v;
        }
        if let Some(v) = self.rst_tc_ms {
            s.rst_tc_s = v * 1e-3;
        }
        if let Some(v) = self.rst_tf_ms {
            s.rst_tf_s = v * 1e-3;
        }
        Ok(s)
    }
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map(|x| format!("{x:.digits$}"))
        .unwrap_or_else(|| "-".into())
}

fn loop_row(name: &str, l: &LoopReport) -> String {
    format!(
        "  {name:<22} GM {:>7} dB at {:>8} rad/s   PM {:>6} deg at {:>7} rad/s   t5% {:>6} ms   {}",
        opt(l.gain_margin_db, 2),
        opt(l.phase_crossover_rad_s, 1),
        opt(l.phase_margin_deg, 2),
        opt(l.gain_crossover_rad_s, 2),
        opt(l.t5_ms, 2),
        if l.stable { "stable" } else { "UNSTABLE" }
    )
}

fn print_table(r: &Report) {
    let p = &r.plant;
    println!(
        "microgrip design report (plant {}, paper values in brackets)\n",
        p.variant
    );
    println!(
        "Plant G = alpha D F   alpha0 = {} um/V, alphaE = {} um/V",
        p.alpha0_um_v, p.alpha_e_um_v
    );
    for (i, m) in p.modes.iter().enumerate() {
        println!(
            "  mode {}: wn {:.1} rad/s, zeta {:.2} %",
            i + 1,
            m.wn_rad_s,
            m.zeta * 100.0
        );
    }
    println!("  antiresonance {:.1} rad/s", p.antiresonance_rad_s);
    println!(
        "  F(s): 2 x (wn {:.1} rad/s, zeta {:.4}); attenuation at 10 kHz {:.1} dB [> 75]",
        p.filter_wn_rad_s, p.filter_zeta, p.filter_attenuation_10khz_db
    );
    let f = &r.ppf;
    println!(
        "\nPPF g = {}, w_f = {} rad/s, xi_f = {}: {}",
        f.gain,
        f.wf_rad_s,
        f.zeta_f,
        if f.stable { "stable" } else { "UNSTABLE" }
    );
    let published = [r.paper.ppf_mode1_zeta, r.paper.ppf_mode2_zeta];
    for (i, m) in f.structural_modes.iter().enumerate() {
        println!(
            "  mode {}: zeta {:.2} % -> {:.2} % [{:.2} %] at {:.1} rad/s",
            i + 1,
            m.open_loop_zeta * 100.0,
            m.zeta * 100.0,
            published.get(i).copied().unwrap_or(f64::NAN) * 100.0,
            m.wn_rad_s
        );
    }
    println!(
        "  stable for alpha up to {:.4} um/V",
        f.stable_up_to_alpha_um_v
    );
    println!("\nTracking loops (continuous, alpha0)");
    println!("{}", loop_row("HAC/LAC", &r.hac_lac.closed_loop));
    println!(
        "  {:<22} [GM {:.2} dB, PM {:.2} deg at {:.2} rad/s, t5% {} ms measured]   open-loop t5% {} ms",
        "  paper",
        r.paper.hac_lac_gain_margin_db,
        r.paper.hac_lac_phase_margin_deg,
        r.paper.hac_lac_gain_crossover_rad_s,
        r.paper.hac_lac_t5_ms,
        opt(r.hac_lac.open_loop_t5_ms, 1)
    );
    println!(
        "{}",
        loop_row(&format!("RST (order {})", r.rst.order), &r.rst.closed_loop)
    );
    println!(
        "  {:<22} [GM {:.2} dB, PM {:.2} deg at {} rad/s, t5% {} ms: not self-consistent]   Tc {} ms, Tf {} ms, Bezout residual {:.1e}",
        "  paper",
        r.paper.rst_gain_margin_db,
        r.paper.rst_phase_margin_deg,
        r.paper.rst_gain_crossover_rad_s,
        r.paper.rst_t5_ms,
        r.rst.tc_ms,
        r.rst.tf_ms,
        r.rst.bezout_residual
    );
    println!("\nHAC/LAC over the static gain range");
    for s in &r.hac_lac_alpha_sweep {
        println!(
            "{}",
            loop_row(&format!("alpha {:.4} um/V", s.alpha_um_v), &s.closed_loop)
        );
    }
    println!(
        "\nDiscretized at {} Hz (ZOH plant, Tustin controllers)",
        r.discrete.rate_hz
    );
    println!("{}", loop_row("HAC/LAC", &r.discrete.hac_lac.closed_loop));
    println!("{}", loop_row("RST", &r.discrete.rst.closed_loop));
    let h = &r.hysteresis;
    println!(
        "\nHysteresis ({} Hz, +-{} V, stationary after {} periods): alpha_M {:.4}, alpha_m {:.4}, alpha0 {:.4} [0.0640], alphaE {:.4} [0.0122] um/V, stroke +-{:.2} um",
        h.frequency_hz,
        h.amplitude_v,
        h.periods,
        h.alpha_max_um_v,
        h.alpha_min_um_v,
        h.alpha0_um_v,
        h.alpha_e_um_v,
        h.stroke_um
    );
    println!(
        "\n5 um opening steps on the nonlinear plant (noise, slew limit, one-tick delay): feedforward against feedback alone [paper: HAC/LAC 11.5 ms model, 13 ms rig; RST ~11 ms]"
    );
    for c in &r.feedforward {
        println!(
            "  {:<8} {:<15} {:<12} t5% {:>6} ms  overshoot {:5.1} %  |u| <= {:5.1} V  slew <= {:6.0} V/s  limited {} ticks",
            c.mode,
            match c.tracking.as_deref() {
                Some("inverse") => "feedforward",
                Some(_) => "reference model",
                None => "feedback only",
            },
            c.case,
            opt(c.t5_ms, 2),
            c.overshoot_pct,
            c.max_abs_v,
            c.max_slew_v_per_s,
            c.limited_ticks
        );
    }
}

/// The config's backend, owned exclusively unless `force`, its conversion clock checked.
fn open_backend(spec: &Spec, force: bool) -> Result<backend::AnyBackend, String> {
    let options = microgripd::backend::comedi::OpenOptions {
        ownership: if force {
            microgripd::backend::comedi::Ownership::Force
        } else {
            microgripd::backend::comedi::Ownership::Exclusive
        },
        check_clock: true,
    };
    backend::open_with(spec, options).map_err(|e| e.to_string())
}

/// A card's converters do not wait: drive it like the daemon does (pinned, SCHED_FIFO), or
/// the excitation jitters with every late wake-up; said loudly when that is not possible.
fn drive_like_the_daemon(spec: &Spec, b: &impl Backend, what: &str) {
    if b.clock() != microgripd::backend::BackendClock::Real {
        return;
    }
    let rt = microgripd::rt::setup_current_thread(spec.loop_.cpu, spec.loop_.sched_fifo_priority);
    if rt.is_realtime() {
        eprintln!(
            "{what}: real-time set-up active (CPU {}, SCHED_FIFO {})",
            spec.loop_.cpu, spec.loop_.sched_fifo_priority
        );
    } else {
        eprintln!(
            "{what}: WARNING: NOT REAL-TIME ({}); late wake-ups add noise to the measurement",
            rt.failures().join("; ")
        );
    }
}

fn identify(
    config: &Option<String>,
    arm: &str,
    out: &Option<std::path::PathBuf>,
    points: u32,
    quiet: bool,
    force: bool,
) -> Result<(), String> {
    let spec: Spec = match config {
        Some(p) => Config::from_file(p).map_err(|e| e.to_string())?,
        None => Config::embedded_default(),
    };
    let arm_i = if arm == "left" { 0 } else { 1 };
    let mut b = open_backend(&spec, force)?;
    let header = format!(
        "// microgrip-design identify on {} (backend {}), {arm} arm.\n",
        spec.origin,
        b.name()
    );
    eprint!("{}", header.trim_start_matches("// "));
    drive_like_the_daemon(&spec, &b, "identify");
    let mut d = Driver::new(&mut b, &spec, arm_i);
    let amp = d
        .max_amplitude_v()
        .min(microgrip_control::paper::PIEZO_VOLTAGE_MAX_V);
    let q = identify_hysteresis(&mut d, amp, 0.5, quiet)?;
    println!(
        "hysteresis, 0.5 Hz +-{amp} V, stationary after {} periods: alpha_M {:.4}  alpha_m {:.4}  alpha0 {:.4} [paper 0.0640]  alphaE {:.4} [paper 0.0122] um/V",
        q.periods, q.alpha_max_um_v, q.alpha_min_um_v, q.alpha0_um_v, q.alpha_e_um_v
    );
    let m = identify_modes(&mut d, 2.0, points as usize, quiet)?;
    let configured = oscillatory_modes(&spec.controller.designs[arm_i].dynamics.tf().poles());
    println!(
        "swept sine, +-2 V, F(s) compensated: small-signal static gain {:.4} um/V, antiresonance {} rad/s",
        m.static_gain_um_v,
        m.antiresonance_rad_s
            .map_or("-".into(), |w| format!("{w:.1}"))
    );
    let joint = m
        .fitted
        .as_ref()
        .map(|(a, b, k2)| [(*a, 1.0 - k2), (*b, *k2)]);
    println!(
        "  {:<6} {:>13} {:>9} {:>13} {:>9} {:>7} {:>13} {:>9}",
        "mode", "wn -3 dB", "zeta", "wn joint fit", "zeta", "gain", "wn config", "zeta"
    );
    for (i, fit) in m.modes.iter().enumerate() {
        let c = configured.get(i);
        let j = joint.and_then(|j| j.get(i).copied());
        println!(
            "  {:<6} {:>7.1} rad/s {:>7.2} % {:>7.1} rad/s {:>7.2} % {:>7.4} {:>7.1} rad/s {:>7.2} %",
            i + 1,
            fit.wn_rad_s,
            fit.zeta * 100.0,
            j.map_or(f64::NAN, |j| j.0.wn_rad_s),
            j.map_or(f64::NAN, |j| j.0.zeta * 100.0),
            j.map_or(f64::NAN, |j| j.1),
            c.map_or(f64::NAN, |c| c.wn_rad_s),
            c.map_or(f64::NAN, |c| c.zeta * 100.0)
        );
    }
    if d.held > 0 {
        eprintln!(
            "identify: {} of {} samples had no new conversion (held the last one)",
            d.held, d.ticks
        );
    }
    let fragment = ron_fragment(&header, &q, &m)?;
    match out {
        Some(path) => {
            std::fs::write(path, &fragment).map_err(|e| format!("{}: {e}", path.display()))?;
            println!("wrote the fitted design model to {}", path.display());
        }
        None => print!("\n{fragment}"),
    }
    // The driver hands its last phase to the raw log before the backend closes.
    drop(d);
    b.close().map_err(|e| e.to_string())?;
    Ok(())
}

/// `commission`: both arms, then the config, then the verification on the backend; the
/// config is written only when the verification agrees with the design, the report always.
fn commission(
    config: &str,
    out: &std::path::Path,
    report_dir: Option<&std::path::Path>,
    json: bool,
    targets: &microgrip_control::autotune::TuneTargets,
    run: &MeasureArgs,
) -> Result<(), String> {
    use microgrip_design::commission::commission_gripper;
    let spec = Config::from_file_for_commissioning(config).map_err(|e| e.to_string())?;
    let b = &mut open_backend(&spec, run.force)?;
    let backend_name = b.name();
    // With --json, stdout is the JSON object alone.
    let say = |line: &str| {
        if json {
            eprintln!("{line}")
        } else {
            println!("{line}")
        }
    };
    say(&format!(
        "commission: {} on backend {backend_name}",
        spec.origin
    ));
    drive_like_the_daemon(&spec, b, "commission");
    let file = out.display().to_string();
    let c = commission_gripper(
        b,
        &spec,
        &microgrip_design::commission::CommissionRun {
            backend_name,
            file: &file,
            points: run.points as usize,
            quiet: run.quiet,
            targets: *targets,
        },
        &mut |line| say(&line),
    )?;
    b.close().map_err(|e| e.to_string())?;
    let disagreements: Vec<String> = c.arms.iter().flat_map(|a| a.disagreements()).collect();
    if let Some(dir) = report_dir {
        microgrip_design::commission_report::write(dir, &spec, backend_name, &c, &disagreements)?;
        say(&format!("wrote the report to {}", dir.display()));
    }
    if json {
        println!(
            "{}",
            microgrip_design::commission_report::json(&spec, backend_name, &c, &disagreements)?
        );
    }
    if !disagreements.is_empty() {
        return Err(format!(
            "the backend does not behave as the design predicts, so no config was written:\n  {}",
            disagreements.join("\n  ")
        ));
    }
    std::fs::write(out, &c.config_text).map_err(|e| format!("{}: {e}", out.display()))?;
    say(&format!("wrote {}", out.display()));
    Ok(())
}

/// `tune`: the automatic design of the setup's model, printed choice by choice with its
/// criterion, the setup's own design measured by the same criteria beside it.
fn tune(setup: &SetupArgs, out: &Option<std::path::PathBuf>) -> Result<(), String> {
    use microgrip_control::autotune::{
        ArmModel, TuneTargets, hac_margins, ppf_worst_damping, tune_arm,
    };
    let s = &setup.setup()?;
    let arm_i = usize::from(setup.arm == "right");
    let model = ArmModel {
        alpha0_um_v: s.alpha0_um_v,
        alpha_e_um_v: s.alpha_e_um_v,
        dynamics: s.dynamics,
    };
    let targets = TuneTargets::default();
    let tick_s = 1.0 / s.rate_hz;
    let t0 = std::time::Instant::now();
    let t = tune_arm(&model, &targets, tick_s).map_err(|e| e.to_string())?;
    let took = t0.elapsed().as_secs_f64();
    println!(
        "model: alpha0 {:.4} +- {:.4} um/V, D(s) {} ({:.1} s to design)",
        s.alpha0_um_v, s.alpha_e_um_v, s.dynamics_name, took
    );
    let p = t.ppf.params;
    println!(
        "PPF  g {:.4}  wf {:.1} rad/s  zeta {:.4}\n     {}",
        p.gain, p.wf_rad_s, p.zeta, t.ppf.why
    );
    let h = t.hac.params;
    println!(
        "HAC  k {:.1} /s  lead {:.3e} s  lag {:.3e} s\n     {}",
        h.gain_per_s, h.lead_s, h.lag_s, t.hac.why
    );
    println!(
        "RST  tc {:.4} ms  tf {:.0} ms (order {})\n     {}",
        t.rst.tc_s * 1e3,
        t.rst.tf_s * 1e3,
        t.rst.design.order(),
        t.rst.why
    );
    // The setup's own design by the same criteria.
    let hand_damping = ppf_worst_damping(&model, &targets, &s.ppf);
    let hand = hac_margins(&model, &s.ppf, &s.hac, tick_s);
    println!(
        "the setup's design by the same criteria: PPF least first-mode damping {} (automatic {:.3}); HAC least GM {} dB, PM {} deg, lowest crossover {} rad/s (automatic {:.1} dB, {:.1} deg, {:.0} rad/s)",
        hand_damping.map_or("none (not stable over the whole set)".into(), |z| format!(
            "{z:.3}"
        )),
        t.ppf.worst_damping,
        hand.map_or("-".into(), |m| format!("{:.1}", m.0)),
        hand.map_or("-".into(), |m| format!("{:.1}", m.1)),
        hand.map_or("-".into(), |m| format!("{:.0}", m.2)),
        t.hac.gain_margin_db,
        t.hac.phase_margin_deg,
        t.hac.crossover_rad_s
    );
    if let Some(path) = out {
        // The feedforward is the config's for that arm (it is designed from the arm's model
        // at validation), none without a config.
        let feedforward = match &setup.config {
            Some(file) => {
                Config::from_file(file)
                    .map_err(|e| e.to_string())?
                    .config
                    .controller
                    .arm_design(arm_i)
                    .0
                    .feedforward
            }
            None => None,
        };
        let design =
            microgrip_design::tune_fragment::arm_design(&model, &s.dynamics_name, &t, feedforward)?;
        let text = microgrip_design::tune_fragment::arm_section(&setup.arm, &design)?;
        std::fs::write(path, text).map_err(|e| format!("{}: {e}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    microgrip_design::identify::stop_on_signals();
    let result = match &cli.command {
        Cmd::Report { json, setup } => setup.setup().and_then(|s| {
            report(&s).map_err(|e| e.to_string()).map(|r| {
                if *json {
                    println!(
                        "{}",
                        serde_json::to_string_pretty(&r).expect("report serializes")
                    );
                } else {
                    print_table(&r);
                }
            })
        }),
        Cmd::Plot { out, setup } => setup
            .setup()
            .and_then(|s| microgrip_design::plots::write_all(&s, out)),
        Cmd::Tune { setup, out } => tune(setup, out),
        Cmd::Commission {
            config,
            out,
            report,
            json,
            min_gain_margin_db,
            min_phase_margin_deg,
            run,
        } => run
            .start_raw(&format!("commission {config}"))
            .and_then(|()| {
                finish_raw(commission(
                    config,
                    out,
                    report.as_deref(),
                    *json,
                    &microgrip_control::autotune::TuneTargets {
                        min_gain_margin_db: *min_gain_margin_db,
                        min_phase_margin_deg: *min_phase_margin_deg,
                        ..Default::default()
                    },
                    run,
                ))
            }),
        Cmd::Identify {
            config,
            arm,
            out,
            run,
        } => {
            run.start_raw(&format!(
                "identify {} {arm}",
                config.as_deref().unwrap_or("<embedded config/sim.ron>")
            ))
            .and_then(|()| finish_raw(identify(config, arm, out, run.points, run.quiet, run.force)))
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("microgrip-design: {e}");
            ExitCode::FAILURE
        }
    }
}
