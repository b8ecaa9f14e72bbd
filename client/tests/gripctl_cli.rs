//! gripctl's own behaviour without a daemon: every misuse is a usage error (exit 2) that names
//! the problem, decided before anything is sent; `--gripper` works anywhere; a missing daemon
//! is exit 4 with its name. (With a daemon: the workspace's end-to-end tests, which also rely
//! on this test target making cargo build `gripctl`.)

use std::process::Command;

fn gripctl(args: &[&str]) -> (Option<i32>, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_gripctl"))
        .args(args)
        .output()
        .expect("run gripctl");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn misuse_is_a_usage_error_before_connecting() {
    // A daemon name nobody serves: reaching the daemon would be exit 4, not 2.
    let g = format!("absent-{}", std::process::id());
    for (args, says) in [
        (vec![], "Usage"),
        (vec!["frobnicate"], "frobnicate"),
        (
            vec!["mode", "pid"],
            "[possible values: off, open-loop, ppf, hac-lac, rst]",
        ),
        (vec!["mode"], "<MODE>"),
        (vec!["--gripper"], "--gripper"),
        (vec!["open", "1", "--speed", "fast"], "--speed"),
        (vec!["open", "95", "--sped", "10"], "--sped"),
        (vec!["open", "nan"], "not a finite number"),
        (vec!["open", "90", "--wait", "abc"], "--wait"),
        (vec!["open", "90", "--wait", "-1"], "--wait"),
        (vec!["watch", "--interval-ms", "-5"], "--interval-ms"),
        (vec!["watch", "--count", "0"], "--count"),
        (
            vec!["record", "--seconds", "nan", "--out", "/tmp/x.csv"],
            "--seconds",
        ),
        (vec!["record", "--seconds", "1"], "--out"),
        (vec!["deflect", "1"], "<RIGHT_UM>"),
        (vec!["status", "extra"], "extra"),
        (vec!["status", "--gripper", "has space"], "[A-Za-z0-9_-]"),
    ] {
        let mut a = args.clone();
        if !args.contains(&"--gripper") {
            a.extend(["--gripper", &g]);
        }
        let (code, _, err) = gripctl(&a);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?} should say {says:?}: {err}");
    }
}

#[test]
fn the_gripper_flag_works_anywhere() {
    let name = format!("absent-{}", std::process::id());
    for args in [
        vec!["--gripper", &name, "open", "95"],
        vec!["open", "95", "--gripper", &name],
        vec!["open", "--gripper", &name, "95"],
    ] {
        let (code, _, err) = gripctl(&args);
        assert_eq!(code, Some(4), "{args:?}: {err}");
        assert!(
            err.contains(&name) && err.contains("no microgripd is running"),
            "{args:?} must address {name}: {err}"
        );
    }
}

#[test]
fn completions_and_help_print_and_exit_0() {
    let (code, out, _) = gripctl(&["completions", "bash"]);
    assert_eq!(code, Some(0));
    assert!(
        out.contains("gripctl") && out.contains("clear-fault"),
        "{out}"
    );
    for sub in [
        "status",
        "open",
        "deflect",
        "mode",
        "stop",
        "clear-fault",
        "watch",
        "record",
    ] {
        let (code, out, _) = gripctl(&[sub, "--help"]);
        assert_eq!(code, Some(0), "{sub} --help");
        assert!(out.contains("Usage"), "{sub}: {out}");
    }
}
