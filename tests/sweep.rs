//! `shearsim sweep`: every combination runs, the table and plots are written, bad sweep files are
//! refused with the knob named, and a sweep interrupted half-way and started again finishes with
//! the same table, byte for byte, as one that never stopped.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use shearsim_tests::{shearsim_bin, temp_dir};

const BASE: &str = r#"
[particles]
n = 256
alpha = 0.5
phi = 0.8
[flow]
kind = "simple_shear"
rate = 1e-2
[run]
seed = 3
steps = 30000
[checkpoint]
every = 1000
"#;

const SWEEP: &str = r#"
description = "test sweep"
base = "base.toml"
[vary]
phi = [0.80, 0.86]
seed = [3, 4]
[set]
every = 100
[observe]
contact_angles = 8
"#;

fn write_files(dir: &Path, sweep: &str) -> std::path::PathBuf {
    std::fs::write(dir.join("base.toml"), BASE).unwrap();
    let p = dir.join("sweep.toml");
    std::fs::write(&p, sweep).unwrap();
    p
}

fn sweep_cmd(file: &Path, out: &Path) -> Command {
    let mut c = Command::new(shearsim_bin("release"));
    c.arg("sweep")
        .arg(file)
        .arg("--out")
        .arg(out)
        .args(["--jobs", "2"]);
    c
}

#[test]
fn an_interrupted_sweep_finishes_with_the_same_table() {
    let dir = temp_dir("sweep");
    let file = write_files(&dir, SWEEP);
    let whole = dir.join("whole");
    let o = sweep_cmd(&file, &whole).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("4 of 4 points complete"), "{stdout}");
    let table = std::fs::read_to_string(whole.join("table.csv")).unwrap();
    assert_eq!(table.lines().count(), 5, "{table}");
    assert!(
        table.starts_with("phi,seed,S2_tensor,S2_tensor_error,"),
        "{table}"
    );
    for name in [
        "S2_tensor.svg",
        "rotation.svg",
        "eta_p.svg",
        "Z.svg",
        "th2_tensor.svg",
    ] {
        let svg = std::fs::read_to_string(whole.join(name)).unwrap();
        // Two curves (seed 3 and seed 4) of two points each.
        assert_eq!(svg.matches("<polyline").count(), 2, "{name}");
    }
    // Each point's P(vartheta) in one overlay.
    let svg = std::fs::read_to_string(whole.join("distributions_contact_angles.svg")).unwrap();
    assert_eq!(svg.matches("<polyline").count(), 4);
    // Again: everything is skipped and the table is unchanged.
    let o = sweep_cmd(&file, &whole).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(stdout.matches("already complete").count(), 4, "{stdout}");
    assert_eq!(
        std::fs::read_to_string(whole.join("table.csv")).unwrap(),
        table
    );

    // Interrupted once the first checkpoints are on disk, before the end.
    let parts = dir.join("parts");
    let child = sweep_cmd(&file, &parts)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t = Instant::now();
    let first = parts.join("phi0.8_seed3");
    while !first.join("checkpoint.ckpt").exists() {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "no checkpoint appeared"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    let o = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "an interrupted sweep fails");
    assert!(stderr.contains("run the same sweep again"), "{stderr}");
    let done_before = [
        "phi0.8_seed3",
        "phi0.8_seed4",
        "phi0.86_seed3",
        "phi0.86_seed4",
    ]
    .iter()
    .filter(|p| {
        std::fs::read_to_string(parts.join(p).join("summary.json"))
            .is_ok_and(|s| s.contains("\"status\": \"complete\""))
    })
    .count();
    assert!(
        done_before < 4,
        "the interruption came too late to test anything"
    );
    let o = sweep_cmd(&file, &parts).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stdout}");
    assert!(stdout.contains("resumed from its checkpoint"), "{stdout}");
    assert_eq!(
        std::fs::read_to_string(parts.join("table.csv")).unwrap(),
        table,
        "the table of the interrupted sweep differs"
    );
}

#[test]
fn bad_sweep_files_name_the_problem() {
    let dir = temp_dir("sweep-bad");
    for (sweep, expect) in [
        (
            "base = \"base.toml\"\n[vary]\nspeed = [1]\n",
            "\"speed\" is not a knob; allowed: flow, alpha, phi",
        ),
        (
            "base = \"base.toml\"\n[vary]\nphi = []\n",
            "phi is an empty list",
        ),
        (
            "base = \"base.toml\"\n[vary]\nphi = [1.5]\n",
            "particles.phi",
        ),
        (
            "base = \"missing.toml\"\n[vary]\nphi = [0.8]\n",
            "cannot read base scene",
        ),
        (
            "base = \"base.toml\"\n[vary]\nphi = [0.8]\n[set]\nphi = 0.7\n",
            "both varied and set",
        ),
    ] {
        let file = write_files(&dir, sweep);
        let out = dir.join("out");
        let o = sweep_cmd(&file, &out).output().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{sweep}");
        assert!(stderr.contains(expect), "{sweep}: {stderr}");
    }
}

/// Every sweep in fixtures/sweeps/ parses, and every one of its points is a valid scene.
#[test]
fn every_fixture_sweep_loads() {
    let dir = shearsim_tests::workspace().join("fixtures/sweeps");
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let s = shearsim::sweep::Sweep::load(&path)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(s.points.len() >= 2, "{}", path.display());
            count += 1;
        }
    }
    assert!(count >= 4);
}
