//! The end-to-end tests and the benches are packages whose targets are listed by hand
//! (`tests/Cargo.toml`, `benches/Cargo.toml`: this directory is no package's `tests/`, so cargo
//! discovers nothing here). A file left out of the list would never build nor run; this test
//! fails on one.

use std::path::Path;

/// The `.rs` files directly in `dir`, but the build script.
fn sources(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".rs") && n != "build.rs")
        .collect();
    names.sort();
    names
}

fn assert_each_is_a_target(dir: &str, kind: &str) {
    let dir = Path::new(env!("MICROGRIP_ROOT")).join(dir);
    let manifest = std::fs::read_to_string(dir.join("Cargo.toml")).unwrap();
    let files = sources(&dir);
    assert!(!files.is_empty(), "no sources in {}", dir.display());
    for f in files {
        let stem = f.trim_end_matches(".rs");
        let entry = format!("[[{kind}]]\nname = \"{stem}\"\npath = \"{f}\"\n");
        assert!(
            manifest.contains(&entry),
            "{}/{f} is not a target of {}/Cargo.toml: add\n{entry}",
            dir.display(),
            dir.display()
        );
    }
}

#[test]
fn every_test_file_is_a_target() {
    assert_each_is_a_target("tests", "test");
}

#[test]
fn every_bench_file_is_a_target() {
    assert_each_is_a_target("benches", "bench");
}
