//! What the MCAP recorder costs per tick, without a daemon: 600 000 synthetic samples (30 s at
//! 20 kHz) through `McapRecorder` into a file, timed.
//! `cargo run --release -p microgrip-client --example mcap_cost [FILE]`

use microgrip_client::TelemetrySample;
use microgrip_client::mcap::{McapRecorder, RecordingInfo};

fn main() {
    let path = std::env::args().nth(1).unwrap_or_else(|| {
        std::env::temp_dir()
            .join("mcap_cost.mcap")
            .display()
            .to_string()
    });
    let n = 600_000u64;
    let file = std::fs::File::create(&path).expect("the output file");
    let mut r = McapRecorder::new(
        std::io::BufWriter::with_capacity(1 << 20, file),
        &RecordingInfo {
            gripper: "synthetic".into(),
            rate_hz: 20_000,
            recorder: "mcap_cost".into(),
        },
    )
    .expect("an MCAP writer");
    let start = std::time::Instant::now();
    let mut s = TelemetrySample::default();
    for k in 0..n {
        s.tick = k;
        s.time_ns = k * 50_000;
        // Slowly moving values, as a settled loop's are.
        s.left.measured_um = (k as f64 * 1e-3).sin();
        s.right.command_v = (k as f64 * 1e-4).cos();
        r.write(&s).expect("write");
    }
    r.finish().expect("finish");
    let dt = start.elapsed().as_secs_f64();
    let size = std::fs::metadata(&path).map_or(0, |m| m.len());
    println!(
        "{dt:.3} s for {n} samples: {:.2} us a sample, {:.1} % of one core at 20 kHz; {path}: {size} bytes",
        dt / n as f64 * 1e6,
        dt / n as f64 * 20_000.0 * 100.0
    );
}
