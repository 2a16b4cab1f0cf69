//! Helpers for the end-to-end tests in `tests/`: finding (and building) the `ofpid` binary
//! and making scratch directories.
//!
//! `env!("CARGO_BIN_EXE_ofpid")` only exists for tests of the package that owns the binary
//! (`ofpid-cli`), so [`ofpid_bin`] builds it with the same cargo and the same target
//! directory as the running test, in the release profile (the simulations are slow in debug).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// Target directory of the running test binary (`<target>/<profile>/deps/<test>` -> `<target>`).
fn target_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("CARGO_TARGET_DIR") {
        return PathBuf::from(dir);
    }
    let exe = std::env::current_exe().expect("path of the test binary");
    exe.ancestors()
        .nth(3)
        .expect("test binary lives in <target>/<profile>/deps")
        .to_path_buf()
}

/// Path of a release build of the `ofpid` binary, built once per test process.
///
/// Panics with cargo's output if the build fails (a test failure, not a skip).
pub fn ofpid_bin() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml");
        let target = target_dir();
        let out = Command::new(cargo)
            .args([
                "build",
                "--quiet",
                "--release",
                "-p",
                "ofpid-cli",
                "--bin",
                "ofpid",
                "--manifest-path",
            ])
            .arg(&manifest)
            .arg("--target-dir")
            .arg(&target)
            .output()
            .expect("run cargo build for the ofpid binary");
        assert!(
            out.status.success(),
            "cargo build -p ofpid-cli failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        target
            .join("release")
            .join(format!("ofpid{}", std::env::consts::EXE_SUFFIX))
    })
}

/// A fresh, empty scratch directory under the target directory, named after the test.
pub fn scratch_dir(name: &str) -> PathBuf {
    let dir = target_dir().join("ofpid-tests-scratch").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch directory");
    dir
}

/// Runs `ofpid args` in `dir` and asserts its exit status `code` (the output is in the
/// failure message).
pub fn run_expecting(args: &[&str], dir: &Path, code: i32) -> std::process::Output {
    let out = Command::new(ofpid_bin())
        .args(args)
        .current_dir(dir)
        .output()
        .expect("run ofpid");
    assert_eq!(
        out.status.code(),
        Some(code),
        "ofpid {args:?}:\nstdout: {}\nstderr: {}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}
