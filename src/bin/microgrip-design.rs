//! `microgrip-design`: the control engineer's tool. `report` prints the paper's analyses
//! computed from this code, `plot` writes the figures as SVG, `identify` runs the paper's
//! identification against the simulated plant.

use microgrip::design::{DesignSetup, LoopReport, Report, report};
use microgrip_control::models::PlantVariant;
use microgrip_plant_sim::coleman::ColemanReading;
use std::process::ExitCode;

const USAGE: &str =
    "usage: microgrip-design <report [--json] | plot --out DIR | identify> [options]
options:
  --plant NAME       D(s) variant: modal (default), n-corrected, eq5-printed (the misprint)
  --coleman NAME     eq (6) reading: default (alpha per amplifier-input volt), as-printed
  --rst-tc-ms X      RST control horizon (default 3.47)
  --rst-tf-ms X      RST filtering horizon (default 1e6: filter poles = plant poles)
  --config FILE      take plant and controller parameters from a microgripd RON config";

struct Args {
    command: String,
    json: bool,
    out: Option<String>,
    setup: DesignSetup,
}

fn parse(mut it: impl Iterator<Item = String>) -> Result<Args, String> {
    let command = it.next().ok_or("missing command")?;
    if !["report", "plot", "identify"].contains(&command.as_str()) {
        return Err(format!("unknown command {command:?}"));
    }
    let mut a = Args {
        command,
        json: false,
        out: None,
        setup: DesignSetup::default(),
    };
    let mut config: Option<String> = None;
    let (mut plant, mut coleman, mut tc, mut tf) = (None, None, None, None);
    while let Some(flag) = it.next() {
        let mut value = |name: &str| it.next().ok_or(format!("{name} needs a value"));
        let num = |name: &str, v: String| {
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite() && *x > 0.0)
                .ok_or(format!("{name}: {v:?} is not a positive number"))
        };
        match flag.as_str() {
            "--json" => a.json = true,
            "--out" => a.out = Some(value("--out")?),
            "--plant" => plant = Some(value("--plant")?.parse::<PlantVariant>()?),
            "--coleman" => coleman = Some(value("--coleman")?.parse::<ColemanReading>()?),
            "--rst-tc-ms" => tc = Some(num("--rst-tc-ms", value("--rst-tc-ms")?)? * 1e-3),
            "--rst-tf-ms" => tf = Some(num("--rst-tf-ms", value("--rst-tf-ms")?)? * 1e-3),
            "--config" => config = Some(value("--config")?),
            "-h" | "--help" => return Err(String::new()),
            other => return Err(format!("unknown option {other:?}")),
        }
    }
    if let Some(path) = config {
        a.setup = microgrip::config_setup::from_config_file(&path)?;
    }
    // Explicit flags override the config file.
    if let Some(v) = plant {
        a.setup.variant = v;
    }
    if let Some(v) = coleman {
        a.setup.coleman = v;
    }
    if let Some(v) = tc {
        a.setup.rst_tc_s = v;
    }
    if let Some(v) = tf {
        a.setup.rst_tf_s = v;
    }
    Ok(a)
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
}

fn main() -> ExitCode {
    let args = match parse(std::env::args().skip(1)) {
        Ok(a) => a,
        Err(e) => {
            if !e.is_empty() {
                eprintln!("microgrip-design: {e}");
            }
            eprintln!("{USAGE}");
            return ExitCode::from(2);
        }
    };
    let result = match args.command.as_str() {
        "report" => report(&args.setup).map_err(|e| e.to_string()).map(|r| {
            if args.json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&r).expect("report serializes")
                );
            } else {
                print_table(&r);
            }
        }),
        "plot" => match &args.out {
            Some(dir) => microgrip::plots::write_all(&args.setup, std::path::Path::new(dir)),
            None => Err("plot needs --out DIR".into()),
        },
        "identify" => microgrip::identify::run(&args.setup),
        _ => unreachable!("checked in parse"),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("microgrip-design: {e}");
            ExitCode::FAILURE
        }
    }
}
