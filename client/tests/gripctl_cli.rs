//! gripctl's own behaviour without a daemon: usage errors are exit 2 and name the problem, a
//! missing daemon is exit 4 with its name. (With a daemon: the workspace's end-to-end tests,
//! which also rely on this test target making cargo build `gripctl`.)

use std::process::Command;

fn gripctl(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_gripctl"))
        .args(args)
        .output()
        .expect("run gripctl");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn usage_errors_exit_2_before_connecting() {
    for (args, says) in [
        (&[][..], "missing command"),
        (&["frobnicate"], "unknown command"),
        (&["mode", "pid"], "unknown mode"),
        (&["mode"], "mode needs a name"),
        (&["--gripper"], "--gripper needs a name"),
        (&["open", "1", "--speed", "fast"], "--speed"),
    ] {
        let (code, err) = gripctl(args);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        assert!(
            err.contains(says) && err.contains("usage:"),
            "{args:?}: {err}"
        );
    }
}

#[test]
fn no_daemon_is_exit_4_with_the_gripper_name() {
    let name = format!("absent-{}", std::process::id());
    let (code, err) = gripctl(&["--gripper", &name, "status"]);
    assert_eq!(code, Some(4), "{err}");
    assert!(
        err.contains(&name) && err.contains("no microgripd is running"),
        "{err}"
    );
}
