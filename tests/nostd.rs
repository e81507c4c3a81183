//! `istar-core` must keep building without `std`, for a bare-metal target, so that
//! the model and the simulator stay usable from `web` and embedded controllers.
use std::path::PathBuf;
use std::process::Command;

const TARGET: &str = "thumbv7em-none-eabihf";

#[test]
fn core_builds_without_std_for_a_bare_target() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let installed = Command::new("rustup").args(["target", "list", "--installed"]).output();
    let installed = installed.map(|o| String::from_utf8_lossy(&o.stdout).contains(TARGET)).unwrap_or(false);
    assert!(installed, "the {TARGET} target is missing: run `bash scripts/setup.sh` (or `rustup target add {TARGET}`)");
    // A target directory of its own, so this build does not wait on the test build's lock.
    let target_dir = std::env::var("ISTAR_NOSTD_TARGET_DIR").map(PathBuf::from).unwrap_or_else(|_| root.join("target").join("nostd"));
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .current_dir(&root)
        .args(["build", "-p", "istar-core", "--no-default-features", "--target", TARGET])
        .env("CARGO_TARGET_DIR", &target_dir)
        .output()
        .expect("cargo runs");
    assert!(out.status.success(), "no_std build failed:\n{}", String::from_utf8_lossy(&out.stderr));
}
