//! The Python module (python/) for the tests that run it: built and installed once per test
//! binary as a user would, `pip install ./python` (maturin as pip's build backend).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

pub const PYTHON_DIR: &str = concat!(env!("MICROGRIP_ROOT"), "/python");

/// The module, built and installed once for this test binary by `pip install ./python`
/// (without build isolation: maturin is installed; without dependencies: numpy is), into a
/// directory every local user may read.
pub fn module_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("mg-python-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let out = Command::new("python3")
            .args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "--disable-pip-version-check",
            ])
            .args([
                "--root-user-action=ignore",
                "--no-build-isolation",
                "--no-deps",
            ])
            .arg("--target")
            .arg(&dir)
            .arg(PYTHON_DIR)
            .output()
            .expect("python3 -m pip (.ci/setup installs maturin)");
        assert!(
            out.status.success(),
            "pip install ./python failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let st = Command::new("chmod")
            .args(["-R", "a+rX"])
            .arg(&dir)
            .status()
            .unwrap();
        assert!(st.success());
        dir
    })
}
