//! `microgrip-design identify --save-raw` (issue #20): the raw excitation and response of an
//! identification as MCAP, read back by an independent reader (the Python `mcap` library and
//! mcap_ros2's CDR decoder): one channel per phase, every tick of it, the excitation the
//! identification says it applied, and a response from which its fit comes back.

mod common;

use std::process::Command;

/// The number that follows `marker` in `line`.
fn number_after(line: &str, marker: &str) -> f64 {
    let rest = line
        .split(marker)
        .nth(1)
        .unwrap_or_else(|| panic!("no {marker:?} in {line}"));
    rest.split(' ').next().unwrap().parse().unwrap()
}

#[test]
fn an_identifications_raw_ticks_are_saved_and_give_back_its_fit() {
    let out_path = std::env::temp_dir().join(format!("design-raw-{}.mcap", std::process::id()));
    let run = Command::new(common::bin("microgrip-design"))
        .args(["identify", "--quiet", "--points", "20", "--save-raw"])
        .arg(&out_path)
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&run.stdout);
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{said}\n{err}");
    assert!(err.contains("the raw excitation and response"), "{err}");
    // "hysteresis, 0.5 Hz +-100 V, stationary after N periods: ... alpha0 0.0637 [paper ...".
    let line = said.lines().find(|l| l.starts_with("hysteresis,")).unwrap();
    let amp_v = number_after(line, "+-");
    let alpha0 = number_after(line, "alpha0 ");
    let script = r#"
import json, math, sys
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
r = make_reader(open(sys.argv[1], 'rb'), decoder_factories=[DecoderFactory()])
summary = r.get_summary()
counts = {c.topic: summary.statistics.channel_message_counts[c.id] for c in summary.channels.values()}
amp, n, worst, ticks = float(sys.argv[2]), 0, 0.0, []
us, ys = [], []
for schema, channel, message, m in r.iter_decoded_messages(topics=["/design/left/hysteresis"]):
    n += 1
    ticks.append(m.tick)
    worst = max(worst, abs(m.command_v - amp * math.sin(2 * math.pi * 0.5 * m.time_s)))
    us.append(m.command_v); ys.append(m.measured_um)
# The least-squares slope of the last whole period (2 s at 20 kHz): the loop's mean slope.
us, ys = us[-40000:], ys[-40000:]
mu, my = sum(us) / len(us), sum(ys) / len(ys)
slope = sum((u - mu) * (y - my) for u, y in zip(us, ys)) / sum((u - mu) ** 2 for u in us)
print(json.dumps({"counts": counts, "n": n, "worst_excitation_error_v": worst,
                  "consecutive": all(b == a + 1 for a, b in zip(ticks, ticks[1:])), "slope_um_v": slope,
                  "schema": schema.name}))
"#;
    let py = Command::new("python3")
        .args(["-c", script])
        .arg(&out_path)
        .arg(amp_v.to_string())
        .output()
        .unwrap();
    assert!(
        py.status.success(),
        "{}",
        String::from_utf8_lossy(&py.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    let counts = &v["counts"];
    assert!(
        counts["/design/left/hysteresis"].as_u64().unwrap() >= 5 * 40_000,
        "{v}"
    );
    assert!(
        counts["/design/left/swept_sine"].as_u64().unwrap() > 100_000,
        "{v}"
    );
    assert_eq!(v["schema"], "microgrip_msgs/msg/DesignSample");
    assert_eq!(
        v["consecutive"], true,
        "ticks missing from the hysteresis phase"
    );
    // The sine the identification says it drove, tick by tick.
    assert!(
        v["worst_excitation_error_v"].as_f64().unwrap() < 1e-6,
        "{v}"
    );
    // And the response its fit came from.
    let slope = v["slope_um_v"].as_f64().unwrap();
    assert!(
        (slope / alpha0 - 1.0).abs() < 0.05,
        "the saved loop's slope {slope} against the fit's alpha0 {alpha0}"
    );
    let _ = std::fs::remove_file(&out_path);
}
