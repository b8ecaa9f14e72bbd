//! `MICROGRIP_ROOT`: the repository's root (this package sits in its `tests/`), where the tests
//! find the configs, the docs, the firmware and the Python package.
fn main() {
    let manifest = std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR");
    let root = std::path::Path::new(&manifest)
        .parent()
        .expect("tests/ has a parent");
    println!("cargo:rustc-env=MICROGRIP_ROOT={}", root.display());
    println!("cargo:rerun-if-changed=build.rs");
}
