//! Every fuzz seed and every saved crash, replayed through the fuzz targets' own checks on
//! stable in the main test run: a crash the fuzzer found once is a test from then on
//! (fuzz/README.md). The RON files of the repository are config inputs too.

#[path = "../fuzz/src/checks.rs"]
mod checks;

use std::path::Path;

fn inputs(dirs: &[&str]) -> Vec<(String, Vec<u8>)> {
    let root = Path::new(env!("MICROGRIP_ROOT"));
    let mut out = Vec::new();
    for d in dirs {
        let Ok(entries) = std::fs::read_dir(root.join(d)) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_file() && p.file_name().is_none_or(|n| n != ".keep") {
                out.push((p.display().to_string(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out
}

fn replay(target: &str, extra: &[&str], check: fn(&[u8])) -> usize {
    let seeds = format!("fuzz/seeds/{target}");
    let regressions = format!("fuzz/regressions/{target}");
    let mut dirs = vec![seeds.as_str(), regressions.as_str()];
    dirs.extend_from_slice(extra);
    let all = inputs(&dirs);
    for (name, data) in &all {
        if std::panic::catch_unwind(|| check(data)).is_err() {
            panic!("{target}: {name} fails its check");
        }
    }
    all.len()
}

#[test]
fn command_inputs_hold() {
    assert!(replay("command", &[], checks::command) >= 7);
}

#[test]
fn config_inputs_hold() {
    assert!(replay("config", &["config", "config/tests"], checks::config) >= 5);
}

#[test]
fn wire_inputs_hold() {
    assert!(replay("wire", &[], checks::wire) >= 3);
}
