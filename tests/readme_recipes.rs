//! The README's recipes, run as they are written (issue #23): the command lines are read out
//! of README.md's `sh` blocks, not copied here, so that a recipe that stops working fails
//! this test. What is changed, and only that: a trailing `# comment` is dropped; a line that
//! the README runs in the background (`&`) or in its own shell (the daemon) is a child process
//! here; `record --out run.mcap` writes into a scratch directory instead of the checkout;
//! `cargo run --release -p PKG [--bin BIN] -- ARGS` runs the binary this test run built,
//! `target/release/BIN ARGS`, once `cargo metadata` confirms that the package has that binary
//! (building it again under the README's own feature set took minutes of CI), and `cargo build`
//! is not run again for the same reason (`cargo run --release --bin BIN` likewise); the
//! design tool's `plot --out plots` and the commissioning's `my-rig*` files go to a scratch
//! directory, and `my-rig.ron`, the reader's own rig, is the simulated one (`config/sim.ron`).
//! The daemon runs under the README's name, `default`: the recipes run in turn in one test.

mod common;

use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const ROOT: &str = env!("MICROGRIP_ROOT");

/// The lines of the first `sh` block after `marker`, comments dropped.
fn block_after(marker: &str) -> Vec<String> {
    let readme = std::fs::read_to_string(format!("{ROOT}/README.md")).unwrap();
    let at = readme
        .find(marker)
        .unwrap_or_else(|| panic!("README.md has no {marker:?}"));
    let rest = &readme[at..];
    let start = rest.find("```sh\n").expect("an sh block") + 6;
    let end = start + rest[start..].find("```").unwrap();
    rest[start..end]
        .lines()
        .map(|l| match l.find("  #") {
            Some(i) => l[..i].trim_end().to_string(),
            None => l.trim_end().to_string(),
        })
        .filter(|l| !l.is_empty())
        .collect()
}

/// The binary targets of each workspace package (`cargo metadata`, no build).
fn binaries() -> Vec<(String, String)> {
    let out = Command::new(env!("CARGO"))
        .args(["metadata", "--no-deps", "--format-version", "1"])
        .current_dir(ROOT)
        .output()
        .unwrap();
    assert!(out.status.success(), "cargo metadata");
    let m: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let mut v = Vec::new();
    for p in m["packages"].as_array().unwrap() {
        for t in p["targets"].as_array().unwrap() {
            if t["kind"].as_array().unwrap().iter().any(|k| k == "bin") {
                v.push((
                    p["name"].as_str().unwrap().to_string(),
                    t["name"].as_str().unwrap().to_string(),
                ));
            }
        }
    }
    v
}

/// `cargo run --release -p PKG [--bin BIN] [-- ARGS]` as the built binary with ARGS, after
/// checking that PKG has BIN (or exactly one binary); any other line unchanged.
fn built(line: &str) -> String {
    if let Some(rest) = line.strip_prefix("cargo run --release --bin ") {
        let (bin, args) = rest.split_once(" -- ").unwrap_or((rest, ""));
        assert!(
            binaries().iter().any(|(_, b)| b == bin),
            "`{line}`: no workspace package has a binary {bin}"
        );
        return format!("target/release/{bin} {args}")
            .trim_end()
            .to_string();
    }
    let Some(rest) = line.strip_prefix("cargo run --release -p ") else {
        return line.to_string();
    };
    let (head, args) = rest.split_once(" -- ").unwrap_or((rest, ""));
    let mut words = head.split_whitespace();
    let pkg = words.next().expect("a package");
    let bins: Vec<String> = binaries()
        .into_iter()
        .filter(|(p, _)| p == pkg)
        .map(|(_, b)| b)
        .collect();
    let bin = match (words.next(), words.next()) {
        (Some("--bin"), Some(b)) => {
            assert!(
                bins.iter().any(|x| x == b),
                "`{line}`: {pkg} has no binary {b}: {bins:?}"
            );
            b.to_string()
        }
        (None, _) => {
            assert_eq!(bins.len(), 1, "`{line}`: {pkg} has binaries {bins:?}");
            bins[0].clone()
        }
        other => panic!("`{line}`: {other:?}"),
    };
    format!("target/release/{bin} {args}")
        .trim_end()
        .to_string()
}

fn shell(line: &str) -> Command {
    let mut c = Command::new("bash");
    c.args(["-c", &built(line)]).current_dir(ROOT);
    c
}

fn run(line: &str) -> Output {
    let out = shell(line).output().unwrap();
    assert!(
        out.status.success(),
        "`{line}` failed ({}):\n{}{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A line of its own shell: a child in its own process group (Ctrl-C goes to the group, as
/// a terminal's does).
fn spawn(line: &str) -> Child {
    shell(line)
        .process_group(0)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn ctrl_c(child: &mut Child) -> (std::process::ExitStatus, String) {
    // SAFETY: kill with a negative pid signals the child's own process group.
    unsafe { libc::kill(-(child.id() as i32), libc::SIGINT) };
    common::wait_child_exit(child, Duration::from_secs(15))
}

/// Waits until a gripper named `default` answers (the daemon's set-up and the card's).
fn wait_for_default(daemon: &mut Child) {
    let start = Instant::now();
    while microgrip_client::Gripper::connect("default").is_err() {
        if let Some(s) = daemon.try_wait().unwrap() {
            let (_, err) = common::wait_child_exit(daemon, Duration::from_secs(1));
            panic!("the daemon exited with {s} before serving:\n{err}");
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "no daemon came up"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// The "With the daemon running, in another shell" block, against the running daemon.
fn client_recipe(scratch: &std::path::Path) {
    let lines = block_after("With the daemon running, in another shell:");
    assert!(lines.len() >= 5, "{lines:?}");
    let recording = scratch.join("run.mcap");
    let mut said = Vec::new();
    for l in &lines {
        let l = l.replace("--out run.mcap", &format!("--out {}", recording.display()));
        let out = run(&l);
        said.push(format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    let all = said.join("\n");
    assert!(all.contains("mode hac-lac"), "status: {all}");
    assert!(all.contains("settled: opening 95."), "open --wait: {all}");
    // tests/recording.rs reads recordings back field by field; here, that this one is MCAP
    // and holds two seconds' ticks.
    let samples = common::recorded_samples(&all);
    assert!(
        samples > 2 * 15_000,
        "record --seconds 2: {samples} samples"
    );
    assert!(all.contains("(MCAP)"), "record: {all}");
    let magic = std::fs::read(&recording).unwrap();
    assert!(magic.starts_with(b"\x89MCAP0\r\n"), "not an MCAP file");
}

/// The "See it move" block: the page server as written, its page fetched from where the README
/// says to open it, then Ctrl-C.
fn view_recipe() {
    let lines = block_after("## See it move");
    assert_eq!(lines.len(), 1, "{lines:?}");
    let mut view = spawn(&lines[0]);
    let addr: std::net::SocketAddr = "127.0.0.1:8787".parse().unwrap();
    let start = Instant::now();
    let page = loop {
        if let Ok(mut s) = std::net::TcpStream::connect(addr) {
            use std::io::{Read, Write};
            s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
            write!(
                s,
                "GET / HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
            )
            .unwrap();
            let mut text = String::new();
            let _ = s.read_to_string(&mut text);
            break text;
        }
        assert!(view.try_wait().unwrap().is_none(), "gripctl view exited");
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "no page on {addr}"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(page.starts_with("HTTP/1.1 200"), "{page}");
    assert!(page.contains("<title>microgrip view</title>"), "{page}");
    // Ctrl-C ends it, cleanly (whether or not SIGINT came ignored from the parent).
    let (status, err) = ctrl_c(&mut view);
    assert!(status.success(), "Ctrl-C: {status}\n{err}");
    assert!(err.contains("view: stopped"), "{err}");
}

#[test]
fn the_readmes_sim_and_hil_recipes_work_as_written() {
    if microgrip_client::Gripper::connect("default").is_ok() {
        panic!(
            "a gripper named `default` already runs on this machine: the README's recipes use that name; stop it first"
        );
    }
    let scratch = std::env::temp_dir().join(format!("mg-readme-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).unwrap();

    // The main job: the daemon on the simulated plant with the embedded config; Ctrl-C ramps
    // to 0 V and exits 0.
    let two = block_after("## Two commands");
    let main_job = two
        .iter()
        .find(|l| l.contains("cargo run --release -p microgripd"))
        .expect("the main job's command")
        .split("&& ")
        .last()
        .unwrap()
        .to_string();
    let mut daemon = spawn(&main_job);
    wait_for_default(&mut daemon);
    client_recipe(&scratch);
    view_recipe();
    let (status, log) = ctrl_c(&mut daemon);
    assert!(status.success(), "Ctrl-C: {status}\n{log}");
    assert!(log.contains("microgripd: stopped after"), "{log}");

    // Hardware in the loop: the card, comedi_board_info through the interposer, the daemon
    // on the card; then the same client recipe.
    let hil = block_after("## Hardware in the loop, without hardware");
    // The build this test run made already (see the module's comment).
    assert_eq!(hil[0], "cargo build --release --workspace");
    let card_line = hil
        .iter()
        .find(|l| l.contains("microgrip-card"))
        .expect("the card's line");
    let card_line = card_line
        .strip_suffix('&')
        .expect("the card runs in the background")
        .trim_end();
    common::remove_card_file("/dev/comedi0");
    let mut card = spawn(card_line);
    let info = hil
        .iter()
        .find(|l| l.contains("comedi_board_info"))
        .expect("comedi_board_info's line");
    // The card needs a moment to publish its registers.
    let start = Instant::now();
    let board = loop {
        let out = shell(info).output().unwrap();
        if out.status.success() {
            break String::from_utf8_lossy(&out.stdout).into_owned();
        }
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "`{info}`: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(
        board.contains("ni_pcimio") || board.contains("pxi-6259"),
        "{board}"
    );
    let daemon_line = hil
        .iter()
        .find(|l| l.contains("microgripd --config config/hil.ron"))
        .expect("the daemon's line");
    let mut daemon = spawn(daemon_line);
    wait_for_default(&mut daemon);
    client_recipe(&scratch);
    let (status, log) = ctrl_c(&mut daemon);
    assert!(status.success(), "Ctrl-C: {status}\n{log}");
    // Stable with the card's default real time: no fault, and the loop kept its periods.
    assert!(log.contains("fault none"), "{log}");
    let (_, card_log) = ctrl_c(&mut card);
    assert!(
        !card_log.contains("WARNING"),
        "the card warned with its defaults:\n{card_log}"
    );
    common::remove_card_file("/dev/comedi0");

    // The design tool: the report, its JSON, the figures, the identification.
    for l in block_after("## The design tool") {
        let l = l.replace(
            "--out plots",
            &format!("--out {}", scratch.join("plots").display()),
        );
        let out = run(&l);
        if l.contains("--json") {
            serde_json::from_slice::<serde_json::Value>(&out.stdout)
                .unwrap_or_else(|e| panic!("`{l}`: {e}"));
        }
    }
    assert!(scratch.join("plots/bode.svg").exists());

    // Commissioning a new gripper, on a rig that is the simulated one: probe, commission,
    // then the daemon on what it wrote.
    std::fs::copy(format!("{ROOT}/config/sim.ron"), scratch.join("my-rig.ron")).unwrap();
    let rig = scratch.join("my-rig").display().to_string();
    let lines = block_after("## Commissioning a new gripper");
    assert_eq!(lines.len(), 3, "{lines:?}");
    for l in &lines[..2] {
        run(&l.replace("my-rig", &rig));
    }
    let tuned = std::fs::read_to_string(scratch.join("my-rig-tuned.ron")).unwrap();
    assert!(tuned.contains("microgrip-design commission"), "the header");
    assert!(scratch.join("my-rig-report/report.json").exists());
    let mut daemon = spawn(&lines[2].replace("my-rig", &rig));
    wait_for_default(&mut daemon);
    let (status, log) = ctrl_c(&mut daemon);
    assert!(status.success(), "Ctrl-C: {status}\n{log}");
    let _ = std::fs::remove_dir_all(&scratch);
}
