//! Bad input to every tool ends in a clear refusal in bounded time (issue #21): a FIFO given as
//! `--config` hung microgripd, microgrip-card and microgrip-design; /dev/zero and /dev/urandom
//! were read until out of memory; `microgrip-design report --rst-tc-ms 1e-300` panicked;
//! `microgrip-card --seconds inf` or `1e30` exited after a conversion or two.

mod common;

use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Runs `c` to its end within `bound` (killed and failed otherwise).
fn bounded(mut c: Command, bound: Duration) -> Output {
    let mut child = c
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > bound {
            let _ = child.kill();
            panic!("{c:?} did not end within {bound:?}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    child.wait_with_output().unwrap()
}

fn said(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn tool(name: &str, args: &[&str]) -> Command {
    let mut c = Command::new(common::bin(name));
    c.args(args);
    c
}

#[test]
fn a_config_that_is_not_a_regular_file_is_refused_at_once() {
    let fifo = std::env::temp_dir().join(format!("mg-fifo-{}", std::process::id()));
    let _ = std::fs::remove_file(&fifo);
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: mkfifo with a valid C path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let fifo = fifo.to_str().unwrap().to_string();
    for (cmd, want_rc) in [
        (tool("microgripd", &["--config", &fifo]), 78),
        (tool("microgripd", &["check-config", "--config", &fifo]), 78),
        (tool("microgripd", &["--config", "/dev/zero"]), 78),
        (
            tool("microgripd", &["probe", "--config", "/dev/urandom"]),
            78,
        ),
        (tool("microgrip-card", &["--config", &fifo]), 78),
        (tool("microgrip-card", &["--config", "/dev/zero"]), 78),
        (tool("microgrip-design", &["report", "--config", &fifo]), 1),
        (
            tool(
                "microgrip-design",
                &["identify", "--config", "/dev/urandom"],
            ),
            1,
        ),
    ] {
        let what = format!("{cmd:?}");
        let out = bounded(cmd, Duration::from_secs(10));
        assert_eq!(out.status.code(), Some(want_rc), "{what}: {}", said(&out));
        assert!(
            said(&out).contains("not a regular file"),
            "{what}: {}",
            said(&out)
        );
    }
    let _ = std::fs::remove_file(&fifo);
}

#[test]
fn design_options_out_of_their_range_are_refused_with_the_range() {
    for v in ["1e-300", "0", "-3", "inf", "NaN", "1e9"] {
        let out = bounded(
            tool("microgrip-design", &["report", &format!("--rst-tc-ms={v}")]),
            Duration::from_secs(10),
        );
        assert_eq!(out.status.code(), Some(2), "{v}: {}", said(&out));
        assert!(
            said(&out).contains("is not a number from 0.001 to 10000"),
            "{v}: {}",
            said(&out)
        );
    }
}

#[test]
fn the_cards_run_length_is_finite_and_positive_or_refused() {
    for v in ["inf", "NaN", "0", "-1", "x"] {
        let out = bounded(
            tool(
                "microgrip-card",
                &[
                    "--config",
                    concat!(env!("MICROGRIP_ROOT"), "/config/card.ron"),
                    "--seconds",
                    v,
                ],
            ),
            Duration::from_secs(10),
        );
        assert_eq!(out.status.code(), Some(2), "{v}: {}", said(&out));
        assert!(
            said(&out).contains("not a positive, finite number of seconds"),
            "{v}: {}",
            said(&out)
        );
    }
    // A very long run is a run until stopped, not an end computed past the clock's range.
    let device = common::Card::device("long-run");
    let mut card = tool(
        "microgrip-card",
        &[
            "--config",
            concat!(env!("MICROGRIP_ROOT"), "/config/card.ron"),
            "--device",
            &device,
            "--seconds",
            "1e30",
        ],
    )
    .stdout(Stdio::null())
    .stderr(Stdio::null())
    .spawn()
    .unwrap();
    std::thread::sleep(Duration::from_millis(700));
    assert!(card.try_wait().unwrap().is_none(), "it exited at once");
    let m = microgrip_plant_sim::card::shm::CardMapping::open(&device).unwrap();
    let n = m
        .shm()
        .conversions
        .load(std::sync::atomic::Ordering::Relaxed);
    assert!(n > 1000, "{n} conversions");
    // SAFETY: kill takes plain integers; the pid is our own child.
    unsafe { libc::kill(card.id() as i32, libc::SIGTERM) };
    assert_eq!(card.wait().unwrap().code(), Some(0));
    common::remove_card_file(&device);
}
