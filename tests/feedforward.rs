//! The two-degree-of-freedom grip through the daemon (issue #11): a 5 um opening step with
//! `shaping: on`, measured from recorded telemetry, on the simulated nonlinear plant with its
//! noise, nominal and with its gain or modal frequencies off the controller's model.
//! `cargo test --release --test feedforward -- --nocapture` prints every case (BENCHMARKS.md).
//!
//! Issue #11's targets are asserted in both modes (both shape by default in `sim.ron`), and the
//! RST's alternative, its reference model, is measured beside them.

mod common;

use common::{Daemon, collect, daemon_command, sim_config, unique_name};
use microgrip_client::wire::{TelemetrySample, arm_flags};
use microgrip_client::{Mode, Reason, Shaping};
use std::time::Duration;

const RATE_HZ: f64 = 20_000.0;

/// What a step did: t5 around the setpoint (ms), overshoot (% of the step), and whether the
/// command ever touched a limit, every tick shaped, the feedforward's largest voltage.
struct Step {
    t5_ms: f64,
    overshoot_pct: f64,
    limited_ticks: usize,
    all_shaped: bool,
    max_feedforward_v: f64,
    /// The loop's tick the step took effect at, and the periods it had missed by then: a
    /// failure says where in the run the step met the plant (every tick of the simulated plant
    /// is the same in tick time, however late the loop ran).
    effective_tick: u64,
    missed_periods: u64,
}

fn daemon(tag: &str, gain_scale: f64, frequency_scale: f64) -> Daemon {
    daemon_with(tag, gain_scale, frequency_scale, &[])
}

/// The RST's feedforward replaced by its reference model (`sim.ron`'s `rst` block).
const RST_REFERENCE_MODEL: (&str, &str) = (
    "tracking: Inverse,\n                t5_ms: 2.5,\n                min_zero_damping: 0.035,",
    "tracking: ReferenceModel,\n                t5_ms: 4.0,\n                min_zero_damping: 0.035,",
);

fn daemon_with(tag: &str, gain_scale: f64, frequency_scale: f64, more: &[(&str, &str)]) -> Daemon {
    let name = unique_name(tag);
    let gain = format!("gain_scale: {gain_scale},");
    let modes = format!("frequency_scale: {frequency_scale},");
    let mut edits = vec![
        ("gain_scale: 1.0,", gain.as_str()),
        ("frequency_scale: 1.0,", modes.as_str()),
    ];
    edits.extend_from_slice(more);
    if gain_scale < 1.0 {
        // Validation refuses a plant that cannot hold the +-5 um stroke inside +-100 V after
        // any history (gain_scale 0.9 holds 4.65 um): a narrower stroke for it, both arms.
        for _ in 0..2 {
            edits.push(("min_deflection_um: -5.0,", "min_deflection_um: -4.5,"));
            edits.push(("max_deflection_um: 5.0,", "max_deflection_um: 4.5,"));
        }
    }
    let cfg = sim_config(tag, &edits);
    Daemon::spawn(&name, daemon_command(&name, Some(&cfg)))
}

/// 100 -> 95 um (2.5 um per arm) in `mode` with `shaping`, after a settled excursion to
/// `before_um` when given (another starting point on the hysteresis loop).
fn step(d: &Daemon, mode: Mode, shaping: Shaping, before_um: Option<f64>) -> Step {
    let mut g = d.client();
    g.set_mode(mode).unwrap();
    if let Some(o) = before_um {
        g.set_opening_um(o).unwrap();
        g.wait_settled(0.02, Duration::from_secs(5)).unwrap();
    }
    g.set_opening_um(100.0).unwrap();
    let settled = g.wait_settled(0.02, Duration::from_secs(5)).unwrap();
    // 30 ms at rest in the loop's own time, however late its ticks run on a loaded machine
    // (a wall-clock pause left a fresh daemon's start-up transient to the load).
    while g.state().unwrap().sample.tick < settled.sample.tick + 600 {
        std::thread::sleep(Duration::from_millis(5));
    }
    let sub = g.telemetry().unwrap();
    std::thread::sleep(Duration::from_millis(10));
    let ack = g.move_opening_shaped_um(95.0, 0.0, shaping).unwrap();
    let missed_periods = g.state().unwrap().missed_periods;
    let end = ack.effective_tick + 1200; // 60 ms
    let samples = collect(&sub, Duration::from_secs(5), |s| {
        s.last().is_some_and(|l| l.tick >= end)
    });
    let after: Vec<&TelemetrySample> = samples
        .iter()
        .filter(|s| s.tick >= ack.effective_tick && s.tick <= end)
        .collect();
    assert_eq!(
        after.len() as u64,
        end - ack.effective_tick + 1,
        "telemetry gap"
    );
    assert_eq!(
        after[0].left.setpoint_um, 2.5,
        "the step took effect at its tick"
    );
    let (start, target) = (100.0, 95.0);
    let band = 0.05 * (start - target);
    let last_out = after
        .iter()
        .rposition(|s| (s.opening_um - target).abs() > band)
        .expect("the step moved");
    assert!(last_out + 1 < after.len(), "not settled in 60 ms");
    let lowest = after.iter().map(|s| s.opening_um).fold(f64::MAX, f64::min);
    let flags = |s: &&TelemetrySample| s.left.flags | s.right.flags;
    Step {
        t5_ms: (after[last_out + 1].tick - ack.effective_tick) as f64 / RATE_HZ * 1e3,
        overshoot_pct: ((target - lowest) / (start - target) * 100.0).max(0.0),
        limited_ticks: after
            .iter()
            .filter(|s| flags(s) & (arm_flags::LIMITED_HIGH | arm_flags::LIMITED_LOW) != 0)
            .count(),
        all_shaped: after
            .iter()
            .all(|s| s.shaping == 1 && flags(s) & arm_flags::SHAPED != 0),
        max_feedforward_v: after
            .iter()
            .map(|s| s.left.feedforward_v.abs().max(s.right.feedforward_v.abs()))
            .fold(0.0, f64::max),
        effective_tick: ack.effective_tick,
        missed_periods,
    }
}

fn meets(mode: Mode, case: &str, s: &Step, t5_max_ms: f64, overshoot_max_pct: f64) {
    let m = mode.name();
    let at = format!(
        "step at tick {}, {} periods missed by then",
        s.effective_tick, s.missed_periods
    );
    assert!(
        s.t5_ms <= t5_max_ms,
        "{m} {case}: t5 {:.2} ms ({at})",
        s.t5_ms
    );
    assert!(
        s.overshoot_pct <= overshoot_max_pct,
        "{m} {case}: overshoot {:.1} % ({at})",
        s.overshoot_pct
    );
}

fn print(case: &str, mode: Mode, s: &Step) {
    eprintln!(
        "feedforward {} {case}: t5 {:.2} ms, overshoot {:.1} %, limited {} ticks, feedforward up to {:.1} V",
        mode.name(),
        s.t5_ms,
        s.overshoot_pct,
        s.limited_ticks,
        s.max_feedforward_v
    );
}

#[test]
fn the_nominal_step_settles_in_under_3_ms_and_feedback_alone_does_not() {
    for mode in [Mode::HacLac, Mode::Rst] {
        // A fresh daemon: the plant starts at rest, as the design report's step does.
        let d = daemon("ff-nominal", 1.0, 1.0);
        let ff = step(&d, mode, Shaping::On, None);
        print("nominal (from rest)", mode, &ff);
        assert!(
            ff.all_shaped,
            "every tick of the step went through the feedforward"
        );
        assert!(ff.max_feedforward_v > 10.0, "{}", ff.max_feedforward_v);
        meets(mode, "nominal", &ff, 3.0, 5.0);
        assert_eq!(ff.limited_ticks, 0, "no voltage or slew limit reached");
        // From other points of the hysteresis loop, with the history a user makes (this
        // step, out to 106 um and back to 100, which the step continues; then out to 94 um and
        // back, which it reverses): the feedforward's hysteresis model has the piezo's
        // return-point memory and follows the branch.
        let ff = step(&d, mode, Shaping::On, Some(106.0));
        print("after 106 um", mode, &ff);
        meets(mode, "after 106 um", &ff, 3.0, 5.0);
        // The same start, feedback alone: the paper's ~10 ms.
        let fb = step(&d, mode, Shaping::Off, Some(106.0));
        print("after 106 um, feedback alone", mode, &fb);
        assert!(
            fb.t5_ms > 8.0,
            "{}: feedback alone {:.2} ms",
            mode.name(),
            fb.t5_ms
        );
        assert_eq!(fb.max_feedforward_v, 0.0);
        let rev = step(&d, mode, Shaping::On, Some(94.0));
        print("after 94 um (reversal)", mode, &rev);
        meets(mode, "after 94 um", &rev, 3.0, 5.0);
        assert_eq!(rev.limited_ticks, 0);
    }
}

/// A fresh daemon's first move out and back (to 96 um and back to 100), then the step: the
/// loop's dither at rest, before the first move, must not be remembered by the feedforward's
/// hysteresis model as a reversal that later branches close onto (they did: one arm's model
/// then sat 0.23 um off the plant at 100 um, and the step took 3.1-6.6 ms).
#[test]
fn a_first_excursion_from_rest_leaves_the_feedforward_on_the_plant_s_branch() {
    for mode in [Mode::HacLac, Mode::Rst] {
        for before_um in [96.0, 104.0] {
            let d = daemon("ff-first", 1.0, 1.0);
            let s = step(&d, mode, Shaping::On, Some(before_um));
            let case = format!("first excursion to {before_um} um");
            print(&case, mode, &s);
            meets(mode, &case, &s, 3.0, 5.0);
            assert_eq!(s.limited_ticks, 0);
        }
    }
}

#[test]
fn perturbed_plants_meet_the_targets_in_both_modes() {
    // (case, gain, modes, t5 ms, overshoot %): issue #11's targets. It sets no overshoot for
    // +-10 %: a static gain 10 % above the model's makes the inverse's voltage 10 % too large,
    // so the shaped step overshoots by about the gain error (11.2 % in BENCHMARKS.md, 12.2 %
    // in one CI run under load, where the step meets the noise and the hysteresis at another
    // phase); 15 % here, which a feedforward off by more than the plant fails. Each step on a
    // fresh daemon, from rest.
    let cases = [
        ("gain +5 %", 1.05, 1.0, 5.0, 6.0),
        ("gain -5 %", 0.95, 1.0, 5.0, 6.0),
        ("modes +5 %", 1.0, 1.05, 5.0, 6.0),
        ("modes -5 %", 1.0, 0.95, 5.0, 6.0),
        ("gain +10 %", 1.10, 1.0, 8.0, 15.0),
        ("gain -10 %", 0.90, 1.0, 8.0, 15.0),
    ];
    // One step's overshoot depends on where it meets the sensor noise and the dither of the
    // loop at rest (hac-lac, gain +5 %: 5.6 % on an idle machine every time, 6.4 % once under
    // CI load, where the step's tick after start-up is another): the figure is the median of
    // three steps, each on a fresh daemon, and every step's own figures are printed.
    for (case, gain, modes, t5_max_ms, overshoot_max_pct) in cases {
        for mode in [Mode::Rst, Mode::HacLac] {
            let mut steps: Vec<Step> = (0..3)
                .map(|_| {
                    step(
                        &daemon("ff-perturbed", gain, modes),
                        mode,
                        Shaping::On,
                        None,
                    )
                })
                .collect();
            for s in &steps {
                print(case, mode, s);
                assert_eq!(s.limited_ticks, 0, "{mode} {case}");
            }
            steps.sort_by(|a, b| a.t5_ms.total_cmp(&b.t5_ms));
            meets(
                mode,
                &format!("{case} (median t5)"),
                &steps[1],
                t5_max_ms,
                f64::INFINITY,
            );
            steps.sort_by(|a, b| a.overshoot_pct.total_cmp(&b.overshoot_pct));
            meets(
                mode,
                &format!("{case} (median overshoot)"),
                &steps[1],
                f64::INFINITY,
                overshoot_max_pct,
            );
        }
    }
}

/// The RST's alternative (issue #11): its reference model, the tracking of the
/// two-degree-of-freedom RST (T = A_c A_o / B(0) behind a reference model), which never
/// inverts the plant's zeros. Slower than the inverse (its trajectory carries the
/// antiresonance, so a 2.5 ms one would overshoot by 12 %: `microgrip-design report`), and as
/// robust without damping floors.
#[test]
fn the_rst_reference_model_tracks_without_inverting_the_zeros() {
    for (case, gain, modes) in [
        ("nominal", 1.0, 1.0),
        ("gain +10 %", 1.10, 1.0),
        ("modes +5 %", 1.0, 1.05),
    ] {
        let d = daemon_with("ff-refmodel", gain, modes, &[RST_REFERENCE_MODEL]);
        let s = step(&d, Mode::Rst, Shaping::On, None);
        print(&format!("reference model, {case}"), Mode::Rst, &s);
        assert!(s.all_shaped && s.max_feedforward_v > 10.0);
        // Its own trajectory settles in 4 ms; the paper's loop alone takes ~10 ms.
        meets(Mode::Rst, case, &s, 5.0, 5.0);
        assert_eq!(s.limited_ticks, 0);
    }
}

#[test]
fn shaping_on_is_the_default_only_where_configured_and_refused_without_a_feedforward() {
    // The shipped default: on in both modes.
    let d = daemon("ff-default", 1.0, 1.0);
    for mode in [Mode::Rst, Mode::HacLac] {
        let s = step(&d, mode, Shaping::Default, None);
        assert!(s.all_shaped, "{mode} shapes by default");
        // A command's own shaping overrides the default.
        let s = step(&d, mode, Shaping::Off, None);
        assert!(
            !s.all_shaped && s.max_feedforward_v == 0.0,
            "{mode}: off when asked"
        );
    }
    drop(d);
    // Per mode in the config: off in RST only.
    let name = unique_name("ff-rst-off");
    let cfg = sim_config(
        "ff-rst-off",
        &[(
            "min_mode_damping: 0.03,\n                by_default: true,",
            "min_mode_damping: 0.03,\n                by_default: false,",
        )],
    );
    let d = Daemon::spawn(&name, daemon_command(&name, Some(&cfg)));
    let s = step(&d, Mode::HacLac, Shaping::Default, None);
    assert!(s.all_shaped, "HAC/LAC shapes by default");
    let s = step(&d, Mode::Rst, Shaping::Default, None);
    assert!(!s.all_shaped && s.max_feedforward_v == 0.0, "RST does not");
    let s = step(&d, Mode::Rst, Shaping::On, None);
    assert!(s.all_shaped, "RST shapes when asked");
    drop(d);
    // No feedforward in the config: `on` is refused with its reason, the loop goes on.
    let name = unique_name("ff-none");
    let text = microgrip_config::EMBEDDED_SIM_RON;
    let start = text.find("        feedforward: Some((").unwrap();
    let end = start + text[start..].find(")),\n").unwrap() + 4;
    let stripped = format!("{}{}", &text[..start], &text[end..]);
    let path = std::env::temp_dir().join(format!("{name}.ron"));
    std::fs::write(&path, stripped).unwrap();
    let d = Daemon::spawn(&name, daemon_command(&name, Some(&path)));
    let mut g = d.client();
    g.set_mode(Mode::HacLac).unwrap();
    match g.move_opening_shaped_um(95.0, 0.0, Shaping::On) {
        Err(microgrip_client::ClientError::Rejected { reason, .. }) => {
            assert_eq!(reason, Reason::BadShaping)
        }
        other => panic!("expected BadShaping, got {other:?}"),
    }
    g.set_opening_um(96.0).unwrap();
    assert!(
        g.wait_settled(0.05, Duration::from_secs(2)).is_ok(),
        "the loop goes on"
    );
    let _ = std::fs::remove_file(path);
}
