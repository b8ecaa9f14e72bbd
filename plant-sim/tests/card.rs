//! microgrip-card as a process: it converts on its own clock, refuses a second instance for
//! the same device, and exits 0 on SIGTERM; its registers follow the output writes.

use microgrip_plant_sim::card::shm::{CardMapping, MAGIC, now_ns};
use std::process::{Command, Stdio};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

fn card(device: &str) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_microgrip-card"));
    c.args([
        "--config",
        concat!(env!("CARGO_MANIFEST_DIR"), "/../config/card.ron"),
        "--device",
        device,
    ])
    .stdout(Stdio::null())
    .stderr(Stdio::piped());
    c
}

fn wait_for<T>(what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(start.elapsed() < Duration::from_secs(10), "{what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn the_card_converts_on_its_own_clock_and_follows_its_outputs() {
    let device = format!("/dev/comedi-card-test-{}", std::process::id());
    let mut child = card(&device).spawn().unwrap();
    let map = wait_for("the card's registers", || {
        CardMapping::open(&device)
            .ok()
            .filter(|m| m.shm().magic.load(Ordering::Acquire) == MAGIC)
    });
    let shm = map.shm();
    assert!(map.card_alive(), "the card holds its lock");
    let c0 = shm.conversions.load(Ordering::Relaxed);
    std::thread::sleep(Duration::from_millis(200));
    let c1 = shm.conversions.load(Ordering::Relaxed);
    // 20 kHz nominal; the host's wake-ups are late, never early: at least a few thousand.
    assert!(c1 - c0 > 1000, "{} conversions in 0.2 s", c1 - c0);
    let (v0, t0) = shm.read_ai(0).unwrap();
    assert!(now_ns() - t0 < 50_000_000, "a recent conversion");
    assert!(v0.abs() < 0.05, "at rest: {v0} V");
    // 1 V at the amplifier input (50 V on the piezo) moves the left arm inward by ~3 um, seen
    // by the left sensor (0.5 V/um) and not by the right one.
    for _ in 0..2000 {
        shm.write_ao(0, 1.0, 39321, now_ns());
        std::thread::sleep(Duration::from_micros(100));
    }
    let (left, _) = shm.read_ai(0).unwrap();
    let (right, _) = shm.read_ai(1).unwrap();
    assert!(left > 1.0 && left < 2.5, "left {left} V");
    assert!(right.abs() < 0.05, "right {right} V");
    // A second card for the same device is refused.
    let second = card(&device).output().unwrap();
    assert!(!second.status.success());
    assert!(String::from_utf8_lossy(&second.stderr).contains("already emulates"));
    // SIGTERM: exit 0; the lock is free (the host side then reports the device gone).
    // SAFETY: kill takes plain integers; the pid is our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(0));
    assert!(!map.card_alive());
    let _ = std::fs::remove_file(microgrip_plant_sim::card::shm::shm_path(&device));
    let _ = std::fs::remove_file(microgrip_plant_sim::card::shm::alive_path(&device));
}
