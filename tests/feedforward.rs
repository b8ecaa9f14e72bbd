//! The two-degree-of-freedom grip through the daemon (issue #11): a 5 um opening step with
//! `shaping: on`, measured from recorded telemetry, on the simulated nonlinear plant with its
//! noise, nominal and with its gain or modal frequencies off the controller's model.
//! `cargo test --release --test feedforward -- --nocapture` prints every case (BENCHMARKS.md).
//!
//! What is asserted is what holds; the cases that miss issue #11's targets are printed and
//! listed in BENCHMARKS.md, and the feedforward stays off by default until they hold.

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
}

fn daemon(tag: &str, gain_scale: f64, frequency_scale: f64) -> Daemon {
    let name = unique_name(tag);
    let cfg = sim_config(
        tag,
        &[
            ("gain_scale: 1.0,", &format!("gain_scale: {gain_scale},")),
            (
                "frequency_scale: 1.0,",
                &format!("frequency_scale: {frequency_scale},"),
            ),
        ],
    );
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
    g.wait_settled(0.02, Duration::from_secs(5)).unwrap();
    std::thread::sleep(Duration::from_millis(30));
    let sub = g.telemetry().unwrap();
    std::thread::sleep(Duration::from_millis(10));
    let ack = g.move_opening_shaped_um(95.0, 0.0, shaping).unwrap();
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
    }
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
    let d = daemon("ff-nominal", 1.0, 1.0);
    for mode in [Mode::HacLac, Mode::Rst] {
        let fb = step(&d, mode, Shaping::Off, None);
        print("nominal, feedback alone", mode, &fb);
        assert!(
            fb.t5_ms > 8.0,
            "{}: feedback alone {:.2} ms",
            mode.name(),
            fb.t5_ms
        );
        assert_eq!(fb.max_feedforward_v, 0.0);
        let ff = step(&d, mode, Shaping::On, None);
        print("nominal", mode, &ff);
        assert!(
            ff.all_shaped,
            "every tick of the step went through the feedforward"
        );
        assert!(ff.max_feedforward_v > 10.0, "{}", ff.max_feedforward_v);
        assert!(ff.t5_ms <= 3.0, "{}: t5 {:.2} ms", mode.name(), ff.t5_ms);
        assert!(
            ff.overshoot_pct <= 5.0,
            "{}: {:.1} %",
            mode.name(),
            ff.overshoot_pct
        );
        assert_eq!(ff.limited_ticks, 0, "no voltage or slew limit reached");
        // From another point of the loop: after an excursion in the step's direction.
        let ff = step(&d, mode, Shaping::On, Some(106.0));
        print("after 106 um", mode, &ff);
        assert!(ff.t5_ms <= 3.0, "{}: t5 {:.2} ms", mode.name(), ff.t5_ms);
        assert!(
            ff.overshoot_pct <= 5.0,
            "{}: {:.1} %",
            mode.name(),
            ff.overshoot_pct
        );
    }
}

#[test]
fn perturbed_plants_stay_faster_than_feedback_alone() {
    // (gain, modes, RST target t5 ms, RST target overshoot %): issue #11's targets, which the
    // RST with the feedforward meets. HAC/LAC misses some (its feedback corrects a gain
    // error slowly); for it the test asserts the paper's 11.5 ms and prints the figure.
    let cases = [
        ("gain +5 %", 1.05, 1.0, 5.0, 6.0),
        ("gain -5 %", 0.95, 1.0, 5.0, 6.0),
        ("modes +5 %", 1.0, 1.05, 5.0, 6.0),
        ("modes -5 %", 1.0, 0.95, 5.0, 6.0),
        ("gain +10 %", 1.10, 1.0, 8.0, 10.0),
        ("gain -10 %", 0.90, 1.0, 8.0, 10.0),
    ];
    for (case, gain, modes, t5_max_ms, overshoot_max_pct) in cases {
        let d = daemon("ff-perturbed", gain, modes);
        let rst = step(&d, Mode::Rst, Shaping::On, None);
        print(case, Mode::Rst, &rst);
        assert!(rst.t5_ms <= t5_max_ms, "RST {case}: t5 {:.2} ms", rst.t5_ms);
        assert!(
            rst.overshoot_pct <= overshoot_max_pct,
            "RST {case}: {:.1} %",
            rst.overshoot_pct
        );
        assert_eq!(rst.limited_ticks, 0, "RST {case}");
        let hac = step(&d, Mode::HacLac, Shaping::On, None);
        print(case, Mode::HacLac, &hac);
        assert!(hac.t5_ms < 11.5, "HAC/LAC {case}: t5 {:.2} ms", hac.t5_ms);
        assert_eq!(hac.limited_ticks, 0, "HAC/LAC {case}");
    }
}

#[test]
fn shaping_on_is_the_default_only_where_configured_and_refused_without_a_feedforward() {
    // The shipped default: feedforward designed, off by default in both modes.
    let d = daemon("ff-default", 1.0, 1.0);
    let s = step(&d, Mode::HacLac, Shaping::Default, None);
    assert!(
        !s.all_shaped && s.max_feedforward_v == 0.0,
        "off by default"
    );
    drop(d);
    // Default on in RST only.
    let name = unique_name("ff-on");
    let cfg = sim_config("ff-on", &[("rst: false,", "rst: true,")]);
    let d = Daemon::spawn(&name, daemon_command(&name, Some(&cfg)));
    let s = step(&d, Mode::Rst, Shaping::Default, None);
    assert!(s.all_shaped, "RST shapes by default");
    let s = step(&d, Mode::HacLac, Shaping::Default, None);
    assert!(!s.all_shaped, "HAC/LAC does not");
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
        Err(microgrip_client::ClientError::Rejected { reason }) => {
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
