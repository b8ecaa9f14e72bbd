//! Links the interposer with a version script that exports only its four hooks.
fn main() {
    let map = format!("{}/exports.map", env!("CARGO_MANIFEST_DIR"));
    println!("cargo:rerun-if-changed={map}");
    println!("cargo:rustc-cdylib-link-arg=-Wl,--version-script={map}");
}
