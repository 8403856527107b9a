//! The rods' two force loops (shearsim::pairloop) give the same bits: lanes, branches, and auto
//! switching between them every few steps, for both asphericities, every explicit integrator,
//! simple and pure shear, one and two threads, observed and unobserved steps, through list
//! rebuilds; the run reports how its steps used the loops; a bad `--pair-loop` is refused before
//! anything is written.

use std::time::Duration;

use shearsim::engine::{with_engine, Buffers, Start};
use shearsim::pairloop::{LoopUse, PairLoop, Tuning};
use shearsim::scene::Scene;
use shearsim::threads::Threads;
use shearsim_tests::{shearsim_bin, workspace};

fn scene(n: usize, alpha: f64, flow: &str, integrator: &str) -> Scene {
    Scene::from_toml(&format!(
        "[particles]\nn = {n}\nalpha = {alpha}\nphi = 0.86\n[flow]\nkind = \"{flow}\"\n\
         rate = 5e-3\n[run]\nseed = 3\nsteps = 200\nintegrator = \"{integrator}\"\n"
    ))
    .unwrap()
}

/// Auto timing stretches of 3 steps and timing again at once: the loops alternate all run long.
fn switching() -> PairLoop {
    PairLoop::Auto(Tuning {
        probe_steps: Some(3),
        rounds: 1,
        retune: Duration::ZERO,
    })
}

/// The final state hash, list builds, arena and loop use, with some steps observed.
fn run(s: &Scene, pair_loop: PairLoop, threads: usize) -> (u64, u64, Vec<f64>, LoopUse) {
    let mut bufs = Buffers::for_scene(s).unwrap();
    bufs.set_pair_loop(pair_loop);
    bufs.set_threads(Threads::new(threads).unwrap());
    let (hash, builds, usage) = with_engine(s, &mut bufs, Start::Fresh, |e| {
        for _ in 0..4 {
            e.steps(s.total_steps() / 4 - 1).unwrap();
            e.step_observed().unwrap();
        }
        (e.state_hash(), e.list_builds(), e.pair_loop())
    })
    .unwrap();
    (
        hash,
        builds,
        bufs.arena.clone(),
        usage.expect("rods have two loops"),
    )
}

#[test]
fn both_loops_and_the_switching_between_them_give_the_same_bits() {
    let cases = [
        (1200, 1.0, "simple_shear", "euler"),
        (1200, 0.001, "simple_shear", "euler"),
        (1200, 0.001, "simple_shear", "heun"),
        (1200, 0.5, "simple_shear", "rk4"),
        (1200, 0.5, "simple_shear", "bs23"),
        (1200, 0.5, "pure_shear", "heun"),
    ];
    for (n, alpha, flow, integrator) in cases {
        let s = scene(n, alpha, flow, integrator);
        for threads in [1, 2] {
            let what = format!("n {n}, alpha {alpha}, {flow}, {integrator}, {threads} thread(s)");
            let (h0, b0, a0, u0) = run(&s, PairLoop::Branches, threads);
            assert!(b0 >= 2, "{what}: the list was rebuilt ({b0} builds)");
            assert_eq!(
                (u0.lanes_steps, u0.running.as_str()),
                (0, "branches"),
                "{what}"
            );
            let mut switched = None;
            for pair_loop in [PairLoop::Lanes, switching()] {
                let (h1, b1, a1, u1) = run(&s, pair_loop, threads);
                assert_eq!(h1, h0, "{what}, {pair_loop}: the state differs");
                assert_eq!(b1, b0, "{what}, {pair_loop}: list builds differ");
                assert!(
                    a1.iter().zip(&a0).all(|(x, y)| x.to_bits() == y.to_bits()),
                    "{what}, {pair_loop}: the arena differs"
                );
                assert!(u1.lanes_steps > 0, "{what}, {pair_loop}: {u1:?}");
                assert_eq!(u1.lanes_steps + u1.branches_steps, u0.branches_steps);
                switched = Some(u1);
            }
            // The switching run (the last): 196 unobserved steps in stretches of 3, each timing
            // one stretch of each loop; a step that rebuilt the list is not timed (at most b0
            // of them), and the last timing may be unfinished.
            let u = switched.expect("the loop ran");
            let timings = (196u64.saturating_sub(b0) / 6).saturating_sub(1);
            assert!(u.timings >= timings, "{what}: {b0} builds, {u:?}");
            assert!(
                u.branches_steps >= 3 * timings && u.lanes_steps >= 3 * timings,
                "{what}: {u:?}"
            );
        }
    }
}

#[test]
fn disks_and_the_implicit_scheme_have_one_loop() {
    for s in [
        scene(300, 0.0, "simple_shear", "euler"),
        scene(300, 1.0, "simple_shear", "implicit"),
    ] {
        let mut bufs = Buffers::for_scene(&s).unwrap();
        let usage = with_engine(&s, &mut bufs, Start::Fresh, |e| e.pair_loop()).unwrap();
        assert_eq!(usage, None);
    }
}

#[test]
fn the_run_reports_the_loops_and_a_bad_choice_is_refused() {
    let dir = std::env::temp_dir().join(format!("shearsim-pair-loop-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let scene = workspace().join("fixtures/scenes/rods-1024.toml");
    let run = |out: &std::path::Path, choice: &str| {
        std::process::Command::new(shearsim_bin("release"))
            .args(["run", scene.to_str().unwrap(), "--steps", "1500"])
            .args([
                "--transient-steps",
                "0",
                "--no-trace",
                "--pair-loop",
                choice,
            ])
            .arg("--out")
            .arg(out)
            .output()
            .unwrap()
    };
    let bad = run(&dir.join("bad"), "simd");
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("\"simd\"") && err.contains(PairLoop::ALLOWED),
        "{err}"
    );
    assert!(
        !dir.join("bad").exists(),
        "nothing written for a refused run"
    );
    let mut hashes = Vec::new();
    for choice in ["lanes", "branches", "auto"] {
        let out = dir.join(choice);
        let o = run(&out, choice);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let stdout = String::from_utf8_lossy(&o.stdout);
        let line = stdout
            .lines()
            .find(|l| l.starts_with("rods' pair loop: "))
            .unwrap_or_else(|| panic!("no pair loop line in {stdout}"));
        assert!(line.contains(&format!("({choice}")), "{line}");
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        let u = &summary["pair_loop"];
        assert_eq!(u["asked"], choice, "{summary}");
        let (l, b) = (u["lanes_steps"].as_u64(), u["branches_steps"].as_u64());
        match choice {
            "lanes" => assert_eq!(b, Some(0), "{u}"),
            "branches" => assert_eq!(l, Some(0), "{u}"),
            _ => assert!(u["timings"].as_u64() >= Some(1), "{u}"),
        }
        hashes.push(summary["final_hash"].clone());
    }
    assert!(hashes.windows(2).all(|w| w[0] == w[1]), "{hashes:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
