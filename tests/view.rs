//! `gripctl view` (issue #20) as users meet it: real daemon, real `gripctl view`, a real
//! headless Chromium on the page (driven through the DevTools protocol), and an independent
//! Foxglove WebSocket client in Python (the `websockets` library and mcap_ros2's CDR decoder).
//! Who may not use the page: tests/view_access.rs.

mod common;

use common::view::{Chromium, View, chromium_binary, http_get, http_raw, ws_connect};
use common::{Daemon, bin, collect};
use microgrip_client::{Mode, TelemetrySample};
use std::collections::HashMap;
use std::process::Command;
use std::time::{Duration, Instant};

/// `gripctl view` of `d` on a free loopback port, unless `extra` has a `--bind`.
fn view(d: &Daemon, extra: &[&str]) -> View {
    let mut c = Command::new(bin("gripctl"));
    c.args(["--gripper", &d.name, "view"]).args(extra);
    if !extra.contains(&"--bind") {
        c.args(["--bind", "127.0.0.1:0"]);
    }
    View::spawn(c)
}

/// Every message the Foxglove client decoded on the `/gripper` channel equals the sample the
/// Rust client received for the same tick, field by field, both arms included.
#[test]
fn a_foxglove_client_receives_every_field_of_both_arms_as_the_rust_client_saw_it() {
    let d = Daemon::start("view-fox");
    let mut g = d.client();
    g.set_mode(Mode::HacLac).unwrap();
    let v = view(&d, &[]);
    let sub = g.telemetry().unwrap();
    let py = Command::new("python3")
        .arg(concat!(
            env!("MICROGRIP_ROOT"),
            "/tests/view/foxglove_client.py"
        ))
        .arg(format!("ws://{}", v.addr))
        .arg("3")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Its output is read meanwhile (a full pipe would stop it receiving).
    let py = std::thread::spawn(move || py.wait_with_output().unwrap());
    // Motion while it listens, so the fields change.
    std::thread::sleep(Duration::from_millis(800));
    let rest = g.state().unwrap().rest_gap_um;
    g.set_opening_um(rest - 6.0).unwrap();
    let seen: Vec<TelemetrySample> = collect(&sub, Duration::from_secs(4), |_| false);
    let out = py.join().unwrap();
    assert!(
        out.status.success(),
        "the Foxglove client failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let by_tick: HashMap<u64, TelemetrySample> = seen.iter().map(|s| (s.tick, *s)).collect();
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let summary = &lines.last().unwrap()["summary"];
    // 1 kHz for about 3 s.
    let n = summary["counts"]["/gripper"].as_u64().unwrap();
    assert!(n > 1000, "{n} messages in 3 s ({summary})");
    let mut compared = 0;
    let mut moved = false;
    for m in &lines[..lines.len() - 1] {
        assert_eq!(m["topic"], "/gripper");
        let tick = m["tick"].as_u64().unwrap();
        assert_eq!(tick % 20, 0, "the default decimation keeps every 20th tick");
        let Some(s) = by_tick.get(&tick) else {
            continue;
        };
        assert_eq!(
            m["log_time"].as_u64().unwrap(),
            s.time_ns,
            "log time of tick {tick}"
        );
        let f = |k: &str| m[k].as_f64().unwrap();
        assert_eq!(m["time_ns"].as_u64().unwrap(), s.time_ns);
        assert_eq!(f("opening_um"), s.opening_um, "tick {tick}");
        assert_eq!(f("opening_setpoint_um"), s.opening_setpoint_um);
        assert_eq!(m["mode"], "hac-lac");
        assert_eq!(m["fault"], "");
        moved |= s.opening_setpoint_um == rest - 6.0;
        for (name, a) in [("left", &s.left), ("right", &s.right)] {
            let m = &m[name];
            let f = |k: &str| m[k].as_f64().unwrap();
            assert_eq!(f("measured_um"), a.measured_um, "{name} tick {tick}");
            assert_eq!(f("setpoint_um"), a.setpoint_um);
            assert_eq!(f("reference_um"), a.reference_um);
            assert_eq!(f("command_v"), a.command_v);
            assert_eq!(f("feedforward_v"), a.feedforward_v);
            assert_eq!(f("dac_v"), a.dac_v);
            assert_eq!(m["flags"].as_u64().unwrap(), a.flags as u64);
        }
        compared += 1;
    }
    assert!(
        compared > 1000,
        "only {compared} Foxglove messages fell in the Rust client's window"
    );
    assert!(moved, "no message showed the commanded opening");
}

/// The page in a real browser: data arrives over its socket, the plots redraw and advance,
/// the buttons set the mode and move the arms as telemetry shows, and a screenshot is taken
/// (README's picture: MICROGRIP_SCREENSHOT=docs/view.png).
#[test]
fn the_page_in_headless_chromium_plots_live_data_and_its_buttons_move_the_arm() {
    let Some(chromium) = chromium_binary() else {
        common::skip(
            "the_page_in_headless_chromium_plots_live_data_and_its_buttons_move_the_arm",
            "no chromium (apt-get install --no-install-recommends chromium)",
        );
        return;
    };
    let d = Daemon::start("view-page");
    let mut g = d.client();
    let v = view(&d, &[]);
    let mut page = Chromium::open(chromium, &v.url, "page");
    page.wait_for(
        "window.view && window.view.frames > 10 && window.view.hello !== null",
        Duration::from_secs(30),
    );
    assert_eq!(page.eval("window.view.hello.can_command"), true);
    let (f0, d0, t0) = (
        page.eval("window.view.frames").as_u64().unwrap(),
        page.eval("window.view.draws").as_u64().unwrap(),
        page.eval("window.view.lastTick").as_u64().unwrap(),
    );
    std::thread::sleep(Duration::from_secs(1));
    let (f1, d1, t1) = (
        page.eval("window.view.frames").as_u64().unwrap(),
        page.eval("window.view.draws").as_u64().unwrap(),
        page.eval("window.view.lastTick").as_u64().unwrap(),
    );
    // 30 frames a second asked for; a loaded machine may deliver fewer, never none.
    assert!(f1 > f0 + 10, "frames {f0} -> {f1} in 1 s");
    assert!(d1 > d0 + 10, "draws {d0} -> {d1} in 1 s");
    assert!(
        t1 > t0 + 10_000,
        "the plotted tick went {t0} -> {t1} in 1 s"
    );
    // The page's numbers advance with the plots (the state's tick, as shown).
    let shown: u64 = page
        .eval("document.querySelector('#n-tick').textContent")
        .as_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!(shown > t0, "the state's tick on the page did not advance");

    // The mode selector offers the daemon's vocabulary, every mode in it.
    let offered =
        page.eval("Array.from(document.querySelectorAll('#mode-select option')).map(o => o.value)");
    let want: Vec<&str> = microgrip_client::Mode::ALL
        .iter()
        .map(|m| m.name())
        .collect();
    assert_eq!(offered, serde_json::json!(want), "the page's modes");

    // The buttons: set the mode, then open to a value; telemetry must show it.
    let sub = g.telemetry().unwrap();
    let rest = g.state().unwrap().rest_gap_um;
    let target = rest - 7.0;
    page.eval("document.querySelector('#mode-select').value = 'hac-lac'; document.querySelector('#set-mode').click(); true");
    page.wait_for(
        "window.view.replies.length >= 1 && window.view.replies[0].ok",
        Duration::from_secs(10),
    );
    page.eval(&format!(
        "document.querySelector('#open-um').value = '{target}'; document.querySelector('#open').click(); true"
    ));
    page.wait_for("window.view.replies.length >= 2", Duration::from_secs(10));
    let reply = page.eval("window.view.replies[1]");
    assert_eq!(reply["ok"], true, "{reply}");
    let effective = reply["effective_tick"].as_u64().unwrap();
    let at_target = |s: &TelemetrySample| {
        s.tick >= effective
            && s.opening_setpoint_um == target
            && (s.opening_um - target).abs() < 0.1
    };
    let seen = collect(&sub, Duration::from_secs(5), |v| {
        v.last().is_some_and(at_target)
    });
    let s = *seen
        .last()
        .filter(|s| at_target(s))
        .expect("the page's Open did not bring the opening to its value within 5 s");
    assert_eq!(s.mode, Mode::HacLac.code());
    // And the page shows it.
    page.wait_for(
        &format!("Math.abs(window.view.state.opening_um - {target}) < 0.1"),
        Duration::from_secs(5),
    );
    // Close, to the page's default close value (the rest gap minus 10 um).
    page.eval("document.querySelector('#close').click(); true");
    page.wait_for(
        "window.view.replies.length >= 3 && window.view.replies[2].ok",
        Duration::from_secs(10),
    );
    page.wait_for(
        &format!(
            "Math.abs(window.view.state.opening_um - {}) < 0.1",
            rest - 10.0
        ),
        Duration::from_secs(5),
    );
    std::thread::sleep(Duration::from_millis(1500));
    let png = page.screenshot();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(
        png.len() > 20_000,
        "a {} byte screenshot is blank",
        png.len()
    );
    // Stop from the page: the daemon ramps to 0 V and goes off.
    page.eval("document.querySelector('#stop').click(); true");
    page.wait_for(
        "window.view.replies.length >= 4 && window.view.replies[3].ok",
        Duration::from_secs(10),
    );
    page.wait_for("window.view.state.mode === 'off'", Duration::from_secs(10));
    let to = std::env::var("MICROGRIP_SCREENSHOT").unwrap_or_else(|_| {
        std::env::temp_dir()
            .join("microgrip-view.png")
            .display()
            .to_string()
    });
    std::fs::write(&to, &png).unwrap();
    eprintln!("screenshot: {to}");
}

/// What the page server refuses even to a user it admits: a socket opened by another site's
/// page (its Origin), a Host it does not answer to, and, when read-only, every command; the
/// daemon's counters do not move. Its files are all its own (no CDN).
#[test]
fn a_read_only_server_and_foreign_origins_command_nothing() {
    let d = Daemon::start("view-ro");
    let mut g = d.client();
    let v = view(&d, &["--read-only"]);
    let before = g.state().unwrap();
    // Another site's page in the member's browser.
    let url = format!("ws://{}/ws", v.addr);
    let evil = ws_connect(&url, &[("Origin", "http://evil.example")]);
    assert!(evil.is_err(), "a foreign Origin got the page socket");
    assert!(
        ws_connect(&url, &[]).is_err(),
        "a socket without Origin was admitted"
    );
    // DNS rebinding: another name pointed at 127.0.0.1.
    let rebound = ws_connect(
        &url,
        &[("Host", "evil.example"), ("Origin", "http://evil.example")],
    );
    assert!(rebound.is_err(), "a foreign Host got the page socket");

    let origin = format!("http://{}", v.addr);
    let mut ws = ws_connect(&url, &[("Origin", &origin)]).expect("the page's own origin");
    let hello: serde_json::Value = loop {
        if let tungstenite::Message::Text(t) = ws.read().unwrap() {
            break serde_json::from_str(t.as_str()).unwrap();
        }
    };
    assert_eq!(hello["op"], "hello");
    assert_eq!(hello["can_command"], false);
    for cmd in [
        r#"{"id":1,"op":"stop"}"#,
        r#"{"id":2,"op":"mode","mode":"hac-lac"}"#,
        r#"{"id":3,"op":"open","opening_um":90.0}"#,
    ] {
        ws.send(tungstenite::Message::text(cmd)).unwrap();
    }
    let mut replies = 0;
    let start = Instant::now();
    while replies < 3 && start.elapsed() < Duration::from_secs(10) {
        if let tungstenite::Message::Text(t) = ws.read().unwrap() {
            let m: serde_json::Value = serde_json::from_str(t.as_str()).unwrap();
            if m["op"] == "reply" {
                assert_eq!(m["ok"], false, "{m}");
                assert!(m["error"].as_str().unwrap().contains("read-only"), "{m}");
                replies += 1;
            }
        }
    }
    assert_eq!(replies, 3);
    let after = g.state().unwrap();
    assert_eq!(after.commands_accepted, before.commands_accepted);
    assert_eq!(after.commands_rejected, before.commands_rejected);

    // Its files: the page and its script, nothing from elsewhere.
    let (code, html) = http_get(v.addr, "/");
    assert_eq!(code, 200);
    let (code, js) = http_get(v.addr, "/view.js");
    assert_eq!(code, 200);
    for (name, text) in [("index.html", &html), ("view.js", &js)] {
        for needle in ["src=\"http", "href=\"http", "https://", "import("] {
            assert!(
                !text.contains(needle),
                "{name} loads from elsewhere: {needle}"
            );
        }
    }
    assert_eq!(http_get(v.addr, "/nothing").0, 404);

    // The daemon gone: the page is told, and the server ends with the client's exit code 4
    // (within the liveness bound and a frame).
    let mut d = d;
    let mut v = v;
    d.signal(libc::SIGKILL);
    let _ = d.child.wait();
    let start = Instant::now();
    let mut ended = None;
    // What came instead, for the failure's message: the last text and the error that ended it.
    let (mut last_text, mut read_error) = (String::new(), None);
    while start.elapsed() < Duration::from_secs(10) {
        match ws.read() {
            Ok(tungstenite::Message::Text(t)) if t.as_str().contains("\"op\":\"ended\"") => {
                ended = Some(t.to_string());
                break;
            }
            Ok(tungstenite::Message::Text(t)) => last_text = t.chars().take(200).collect(),
            Ok(_) => {}
            Err(e) => {
                read_error = Some(e.to_string());
                break;
            }
        }
    }
    let ended = ended.unwrap_or_else(|| {
        panic!(
            "the page was not told that the daemon is gone after {:?}: last text {last_text:?}, read error {read_error:?}",
            start.elapsed()
        )
    });
    assert!(
        ended.contains("gone") || ended.contains("no new state"),
        "{ended}"
    );
    let (status, _) = common::wait_child_exit(&mut v.child, Duration::from_secs(10));
    assert_eq!(
        status.code(),
        Some(4),
        "gripctl view's exit once the daemon is gone"
    );
}

/// Bound beyond loopback, the peer's user is unknowable: the server will not start without a
/// token, and then every request needs it (once in the URL, then as the cookie it set).
#[test]
fn beyond_loopback_every_request_needs_the_token() {
    let d = Daemon::start("view-token");
    let out = Command::new(bin("gripctl"))
        .args(["--gripper", &d.name, "view", "--bind", "0.0.0.0:0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("needs a token"), "{err}");

    let token = "0123456789abcdef-view";
    let file = std::env::temp_dir().join(format!("{}.token", d.name));
    std::fs::write(&file, format!("{token}\n")).unwrap();
    // A token on loopback would be ignored: refused, with why.
    let out = Command::new(bin("gripctl"))
        .args([
            "--gripper",
            &d.name,
            "view",
            "--bind",
            "127.0.0.1:0",
            "--token-file",
        ])
        .arg(&file)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("each connection's user is checked"), "{err}");
    let v = view(
        &d,
        &[
            "--bind",
            "0.0.0.0:0",
            "--token-file",
            file.to_str().unwrap(),
        ],
    );
    assert!(v.url.ends_with(&format!("?token={token}")), "{}", v.url);
    let addr: std::net::SocketAddr = format!("127.0.0.1:{}", v.addr.port()).parse().unwrap();
    assert_eq!(http_get(addr, "/").0, 403);
    assert_eq!(http_get(addr, "/?token=0123456789abcdef-vie").0, 403);
    let ok = http_raw(addr, &format!("/?token={token}"), &[]);
    assert!(ok.starts_with("HTTP/1.1 200"), "{ok}");
    let cookie = format!("microgrip_token={token}");
    assert!(
        ok.contains(&format!("Set-Cookie: {cookie}; HttpOnly; SameSite=Strict")),
        "{ok}"
    );
    let with_cookie = http_raw(addr, "/view.js", &[("Cookie", &cookie)]);
    assert!(with_cookie.starts_with("HTTP/1.1 200"));
    let url = format!("ws://{addr}/ws");
    let origin = format!("http://{addr}");
    assert!(
        ws_connect(&url, &[("Origin", &origin)]).is_err(),
        "a socket without the token"
    );
    assert!(ws_connect(&url, &[("Origin", &origin), ("Cookie", &cookie)]).is_ok());
    let _ = std::fs::remove_file(&file);
}
