//! Golden hashes (fixtures/golden/hashes.toml) match on the host in debug (opt-level 0) and
//! release builds and in this test's own build (with the step's baseline and AVX2 copies, and the
//! rods' force loop chosen by time or fixed to either loop); and
//! the check is not vacuous: a one-ulp change of one coordinate of the initial state makes every
//! recorded hash differ, and the check says so.

use std::process::Command;

use shearsim::isa::Isa;
use shearsim::pairloop::PairLoop;
use shearsim_tests::{shearsim_bin, workspace};

fn golden() -> std::path::PathBuf {
    workspace().join("fixtures/golden/hashes.toml")
}

#[test]
fn golden_hashes_match_in_this_build() {
    // The step's baseline copy and, where the processor has it, its AVX2 copy (shearsim::isa).
    let best = Isa::best();
    if !best.avx2() {
        eprintln!("SKIPPED: the AVX2 copy of the step: this processor does not run AVX2");
    }
    let mut rows = Vec::new();
    // Under auto, and with each of the rods' force loops fixed (shearsim::pairloop).
    let speeds = [
        (Isa::Baseline, PairLoop::default()),
        (best, PairLoop::default()),
        (best, PairLoop::Lanes),
        (best, PairLoop::Branches),
    ];
    for (isa, pair_loop) in speeds {
        rows = shearsim::golden::check(&golden(), None, (isa, pair_loop)).unwrap();
        assert!(rows.len() >= 7 * 4, "every fixture scene at four steps");
        for r in &rows {
            assert!(
                r.identical(),
                "{isa}, {pair_loop}: {} at step {}: {} (golden {})",
                r.scene,
                r.step,
                r.got,
                r.expected
            );
        }
    }
    // Every fixture scene has golden hashes.
    let scenes: std::collections::BTreeSet<String> = rows.iter().map(|r| r.scene.clone()).collect();
    for entry in std::fs::read_dir(workspace().join("fixtures/scenes")).unwrap() {
        let name = entry.unwrap().file_name().to_string_lossy().into_owned();
        assert!(
            scenes.contains(&format!("../scenes/{name}")),
            "{name} has no golden hashes"
        );
    }
}

#[test]
fn golden_hashes_match_in_debug_and_release_binaries() {
    for profile in ["dev", "release"] {
        let out = Command::new(shearsim_bin(profile))
            .args(["golden", "check"])
            .arg(golden())
            .output()
            .unwrap();
        let table = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{profile}:\n{table}{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            !table.contains("DIFFERS") && table.matches("identical").count() >= 28,
            "{profile}:\n{table}"
        );
    }
}

#[test]
fn a_one_ulp_perturbation_is_reported() {
    let rows =
        shearsim::golden::check(&golden(), Some(0), (Isa::best(), PairLoop::default())).unwrap();
    assert!(
        rows.iter().all(|r| !r.identical()),
        "every hash changes with one ulp of x[0]"
    );
    let out = Command::new(shearsim_bin("release"))
        .args(["golden", "check", "--perturb-ulp", "0"])
        .arg(golden())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let table = String::from_utf8_lossy(&out.stdout);
    assert_eq!(table.matches("DIFFERS").count(), rows.len(), "{table}");
}
