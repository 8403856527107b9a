//! The core builds for a target without std (x86_64-unknown-none), where that target is
//! installed. Where it is not, the test says SKIPPED and why on stderr (run with --nocapture to
//! see it; .ci/run prints the same when it cannot install the target).

use std::process::Command;

const TARGET: &str = "x86_64-unknown-none";

fn installed() -> Result<bool, String> {
    let out = Command::new("rustup")
        .args(["target", "list", "--installed"])
        .output()
        .map_err(|e| format!("rustup not available: {e}"))?;
    Ok(String::from_utf8_lossy(&out.stdout)
        .lines()
        .any(|l| l.trim() == TARGET))
}

#[test]
fn core_builds_without_std() {
    match installed() {
        Ok(true) => {}
        Ok(false) => {
            eprintln!("SKIPPED: target {TARGET} is not installed (rustup target add {TARGET})");
            return;
        }
        Err(e) => {
            eprintln!("SKIPPED: {e}");
            return;
        }
    }
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let target_dir = shearsim_tests::workspace().join("target").join("no_std");
    let out = Command::new(cargo)
        .current_dir(shearsim_tests::workspace())
        .args([
            "build",
            "-p",
            "shearsim-core",
            "--target",
            TARGET,
            "--target-dir",
        ])
        .arg(&target_dir)
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "no_std build failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
