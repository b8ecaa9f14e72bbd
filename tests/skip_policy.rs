//! A test that cannot run where it is run says so loudly, and where skips must count as
//! failures (`MICROGRIP_NO_SKIPS=1`, as `.ci/run` sets), it fails instead: CI can never pass
//! with the access or deploy tests skipped (issue #21).

mod common;

/// Skips when its parent asks it to (`MICROGRIP_SKIP_PROBE=1`); otherwise does nothing.
#[test]
fn probe() {
    if std::env::var("MICROGRIP_SKIP_PROBE").is_ok() {
        common::skip("probe", "asked to");
    }
}

fn run_probe(no_skips: bool) -> std::process::Output {
    let mut c = std::process::Command::new(std::env::current_exe().unwrap());
    c.args(["--exact", "probe", "--nocapture"])
        .env("MICROGRIP_SKIP_PROBE", "1")
        .env_remove(common::NO_SKIPS);
    if no_skips {
        c.env(common::NO_SKIPS, "1");
    }
    c.output().unwrap()
}

#[test]
fn a_skip_is_loud_and_a_failure_where_skips_are_failures() {
    let quiet = run_probe(false);
    assert!(quiet.status.success());
    assert!(String::from_utf8_lossy(&quiet.stderr).contains("SKIPPED probe: asked to"));
    let strict = run_probe(true);
    assert!(
        !strict.status.success(),
        "a skip passed with MICROGRIP_NO_SKIPS=1"
    );
    let said = String::from_utf8_lossy(&strict.stdout).into_owned()
        + &String::from_utf8_lossy(&strict.stderr);
    assert!(said.contains("would be SKIPPED"), "{said}");
}
