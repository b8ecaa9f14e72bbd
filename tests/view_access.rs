//! Who may use a member's page server (issue #20), with real local users (created here; CI
//! runs as root) and a domain as deployed (tests/common/domain.rs): the server's user and
//! another member get the page and its socket; a non-member on the same machine gets 403 for
//! the page, its socket and Foxglove's, and commands nothing (the daemon's counters do not
//! move); a non-member who starts a page server of their own gets the client's refusal
//! (exit 8) and no port.

mod common;

use common::domain::TmpfsDomain;
use common::users::{LocalUsers, as_user, public_bins, root_or_skip};
use common::view::View;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn config(name: &str, dir: &Path) -> PathBuf {
    let path = std::env::temp_dir().join(format!("{name}.ron"));
    let from = "        name: \"default\",\n";
    assert!(microgrip_config::EMBEDDED_SIM_RON.contains(from));
    let text = microgrip_config::EMBEDDED_SIM_RON.replacen(
        from,
        &format!(
            "        name: \"{name}\",\n        domain: Dir(\"{}\"),\n",
            dir.display()
        ),
        1,
    );
    std::fs::write(&path, text).unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
    path
}

/// The status line of one raw HTTP request from `user` (bash's /dev/tcp: no client library
/// of ours, and any user can run it), and the body's first line.
fn request_as(user: &str, port: u16, head: &str) -> (String, String) {
    let script =
        format!("exec 3<>/dev/tcp/127.0.0.1/{port}; printf '{head}' >&3; timeout 2 cat <&3");
    let out = as_user(user, Path::new("/bin/bash"))
        .args(["-c", &script])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let status = text.lines().next().unwrap_or("").trim().to_string();
    let body = text
        .split_once("\r\n\r\n")
        .map_or("", |(_, b)| b)
        .lines()
        .next()
        .unwrap_or("")
        .to_string();
    (status, body)
}

fn get(port: u16) -> String {
    format!("GET / HTTP/1.1\\r\\nHost: 127.0.0.1:{port}\\r\\nConnection: close\\r\\n\\r\\n")
}

fn upgrade(port: u16, path: &str, protocol: Option<&str>) -> String {
    let proto = protocol.map_or(String::new(), |p| {
        format!("Sec-WebSocket-Protocol: {p}\\r\\n")
    });
    format!(
        "GET {path} HTTP/1.1\\r\\nHost: 127.0.0.1:{port}\\r\\nOrigin: http://127.0.0.1:{port}\\r\\n\
         Upgrade: websocket\\r\\nConnection: Upgrade\\r\\nSec-WebSocket-Version: 13\\r\\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\\r\\n{proto}\\r\\n"
    )
}

fn state_json(bins: &Path, dir: &Path, name: &str, user: &str) -> serde_json::Value {
    let out = as_user(user, &bins.join("gripctl"))
        .env("MICROGRIP_DOMAIN", dir)
        .args(["--gripper", name, "status", "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_members_page_server_admits_members_only() {
    if !root_or_skip("a_members_page_server_admits_members_only") {
        return;
    }
    let mut users = LocalUsers::new("vw");
    let service = users.service_user();
    let member = users.user("m", true);
    let other = users.user("n", true);
    let outsider = users.user("x", false);
    let bins = public_bins(&["microgripd", "gripctl"]);
    let domain = TmpfsDomain::mount("vw", &service, &users.group, 32);
    let name = format!("vw-{}", std::process::id());
    let cfg = config(&name, &domain.dir);
    let mut daemon: Child = as_user(&service, &bins.join("microgripd"))
        .arg("--config")
        .arg(&cfg)
        .args(["--status-interval-s", "60"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while as_user(&member, &bins.join("gripctl"))
        .env("MICROGRIP_DOMAIN", &domain.dir)
        .args(["--gripper", &name, "status"])
        .output()
        .is_ok_and(|o| !o.status.success())
    {
        assert!(daemon.try_wait().unwrap().is_none(), "the daemon exited");
        assert!(start.elapsed() < Duration::from_secs(20), "no daemon");
        std::thread::sleep(Duration::from_millis(100));
    }

    let mut c = as_user(&member, &bins.join("gripctl"));
    c.env("MICROGRIP_DOMAIN", &domain.dir).args([
        "--gripper",
        &name,
        "view",
        "--bind",
        "127.0.0.1:0",
    ]);
    let view = View::spawn(c);
    let port = view.addr.port();
    let before = state_json(&bins, &domain.dir, &name, &member);

    // The server's user and another member: the page and its socket.
    for who in [&member, &other] {
        let (status, _) = request_as(who, port, &get(port));
        assert!(status.contains(" 200 "), "{who}: {status}");
        let (status, _) = request_as(who, port, &upgrade(port, "/ws", None));
        assert!(status.contains(" 101 "), "{who}'s page socket: {status}");
    }
    // The non-member: nothing, and told why.
    let (status, body) = request_as(&outsider, port, &get(port));
    assert!(status.contains(" 403 "), "outsider's page: {status}");
    assert!(body.contains("not a member"), "{body}");
    let (status, _) = request_as(&outsider, port, &upgrade(port, "/ws", None));
    assert!(status.contains(" 403 "), "outsider's page socket: {status}");
    let (status, _) = request_as(
        &outsider,
        port,
        &upgrade(port, "/", Some("foxglove.websocket.v1")),
    );
    assert!(
        status.contains(" 403 "),
        "outsider's Foxglove socket: {status}"
    );
    // A command sent blindly after an upgrade that was refused reaches nothing.
    let blind = format!(
        "{}\\x81\\x8d\\x00\\x00\\x00\\x00{{\"op\":\"stop\"}}",
        upgrade(port, "/ws", None)
    );
    let (status, _) = request_as(&outsider, port, &blind);
    assert!(status.contains(" 403 "), "{status}");

    // A non-member's own page server: the client's refusal, no port.
    let out = as_user(&outsider, &bins.join("gripctl"))
        .env("MICROGRIP_DOMAIN", &domain.dir)
        .args(["--gripper", &name, "view", "--bind", "127.0.0.1:0"])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(8),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!String::from_utf8_lossy(&out.stdout).contains("view: http"));

    let after = state_json(&bins, &domain.dir, &name, &member);
    for k in ["commands_accepted", "commands_rejected", "mode"] {
        assert_eq!(after[k], before[k], "{k} moved");
    }
    drop(view);
    let _ = Command::new("kill").arg(daemon.id().to_string()).status();
    let _ = daemon.wait();
    drop(domain);
    drop(users);
}
