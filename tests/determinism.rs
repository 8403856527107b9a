//! Determinism (DESIGN.md rules 1 and 2): two runs of one scene give bit-identical states;
//! the neighbour-list skin and cell size change how often and how the list is built but no bit of
//! the state; debug (opt-level 0) and release builds give bit-identical states.

use shearsim::engine::{with_engine, Buffers, Start};
use shearsim::scene::Scene;
use shearsim_tests::{shearsim_bin, temp_dir, workspace};

/// A short sheared run of rods dense enough for many contacts and list rebuilds.
const SCENE: &str = r#"
[particles]
n = 200
alpha = 1.0
phi = 0.86
[flow]
kind = "simple_shear"
rate = 5e-3
[run]
seed = 4
steps = 3000
"#;

/// Runs a scene and returns the final state bytes, their hash and the number of list builds.
fn run(scene: &Scene) -> (Vec<f64>, u64, u64) {
    let mut bufs = Buffers::for_scene(scene).unwrap();
    let (hash, builds) = with_engine(scene, &mut bufs, Start::Fresh, |e| {
        e.steps(scene.total_steps()).unwrap();
        (e.state_hash(), e.list_builds())
    })
    .unwrap();
    (bufs.arena.clone(), hash, builds)
}

#[test]
fn two_runs_are_bit_identical() {
    let scene = Scene::from_toml(SCENE).unwrap();
    let (a, ha, _) = run(&scene);
    let (b, hb, _) = run(&scene);
    assert_eq!(ha, hb);
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
}

#[test]
fn skin_and_cell_size_change_no_bit() {
    let base = Scene::from_toml(SCENE).unwrap();
    let (_, reference, builds_ref) = run(&base);
    let mut builds = vec![builds_ref];
    for (skin, cell) in [(0.1, 0.0), (0.6, 0.0), (1.5, 0.0), (0.3, 4.0), (0.3, 7.5)] {
        let mut s = base.clone();
        s.neighbours.skin = skin;
        s.neighbours.cell_size = cell;
        let (_, h, b) = run(&s);
        assert_eq!(h, reference, "skin {skin}, cell size {cell}: state differs");
        builds.push(b);
    }
    // Not vacuous: the lists really were built differently often.
    builds.sort();
    builds.dedup();
    assert!(builds.len() >= 3, "list build counts {builds:?}");
}

/// The same for every integrator: the implicit scheme's contact linearisation and solve and the
/// adaptive scheme's step-size decisions see pairs in the canonical order whatever the list.
#[test]
fn skin_changes_no_bit_for_any_integrator() {
    use shearsim::scene::Integrator;
    for integrator in [
        Integrator::Euler,
        Integrator::Rk4,
        Integrator::Bs23,
        Integrator::Implicit,
    ] {
        let mut base = Scene::from_toml(SCENE).unwrap();
        base.run.integrator = integrator;
        base.run.steps = Some(600);
        let (_, reference, _) = run(&base);
        for (skin, cell) in [(0.1, 0.0), (1.5, 4.0)] {
            let mut s = base.clone();
            s.neighbours.skin = skin;
            s.neighbours.cell_size = cell;
            let (_, h, _) = run(&s);
            assert_eq!(
                h,
                reference,
                "{}: skin {skin}, cell size {cell}",
                integrator.name()
            );
        }
    }
}

#[test]
fn debug_and_release_builds_are_bit_identical() {
    let scene = workspace().join("fixtures/scenes/quick.toml");
    let mut hashes = Vec::new();
    for profile in ["dev", "release"] {
        let bin = shearsim_bin(profile);
        let out_dir = temp_dir(&format!("profile-{profile}"));
        let out = std::process::Command::new(bin)
            .arg("run")
            .arg(&scene)
            .args([
                "--steps",
                "3000",
                "--transient-steps",
                "0",
                "--no-trace",
                "--quiet",
                "--out",
            ])
            .arg(&out_dir)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{profile}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        hashes.push(String::from_utf8(out.stdout).unwrap().trim().to_string());
    }
    assert_eq!(hashes[0].len(), 16, "a 64-bit hash in hex: {:?}", hashes[0]);
    assert_eq!(hashes[0], hashes[1], "debug and release final state hashes");
}
