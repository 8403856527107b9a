//! The neighbour list by spine distance (core/src/neighbours.rs, `NeighbourList::with_spines`)
//! changes speed, never results: every scheme, flow and thread count gives the bits of the list
//! by centres. A pair the list by spines left out while its spines came within d would change
//! the forces, and the hashes below would differ. The skin is small (0.05, but for the implicit
//! scheme's long steps) and the runs start
//! from the random placement, where rods spin fast: the rebuild rule's rotation bound is tested
//! where it matters, through many builds and exact checks.

use shearsim::engine::{with_engine, Buffers, Start};
use shearsim::scene::Scene;
use shearsim::threads::Threads;

fn scene(alpha: f64, phi: f64, flow: &str, run: &str, list_by: &str) -> Scene {
    // The implicit scheme's steps move the random start by more than 0.05: its step guard
    // (the skin) needs the default.
    let skin = if run.contains("implicit") { 0.3 } else { 0.05 };
    Scene::from_toml(&format!(
        "[particles]\nn = 400\nalpha = {alpha}\nphi = {phi}\n[flow]\n{flow}\n[run]\nseed = 5\nsteps = 1300\n{run}\n\
         [neighbours]\nskin = {skin}\nlist_by = \"{list_by}\"\n"
    ))
    .unwrap()
}

/// State hashes after every quarter of `steps`, the list builds and the mean listed pairs.
fn run(s: &Scene, steps: u64, threads: usize) -> (Vec<u64>, u64, f64) {
    let mut bufs = Buffers::for_scene(s).unwrap();
    bufs.set_threads(Threads::new(threads).unwrap());
    with_engine(s, &mut bufs, Start::Fresh, |e| {
        let (mut hashes, mut listed) = (Vec::new(), 0.0);
        for _ in 0..4 {
            for _ in 0..steps / 4 {
                e.step().unwrap();
                listed += e.listed_pairs() as f64;
                // The quick check's bound of the deviation since the build holds it (that
                // bound is where the rotations since the build are accounted for).
                let (quick, exact) = e.list_deviation().expect("a built list");
                assert!(
                    quick >= exact,
                    "{}: bound {quick} below the deviation {exact}",
                    e.header().step
                );
            }
            e.step_observed().unwrap();
            hashes.push(e.state_hash());
        }
        (hashes, e.list_builds(), listed / steps as f64)
    })
    .unwrap()
}

#[test]
fn the_list_by_spines_gives_the_bits_of_the_list_by_centres() {
    let shear = "kind = \"simple_shear\"\nrate = 1e-2";
    let pure = "kind = \"pure_shear\"\nrate = 1e-2\naspect = 2.0";
    let cases = [
        (
            "alpha 1, Euler",
            1.0,
            0.84,
            shear,
            "dt = 0.02\nintegrator = \"euler\"",
            1,
        ),
        (
            "alpha 1, Heun",
            1.0,
            0.84,
            shear,
            "dt = 0.02\nintegrator = \"heun\"",
            1,
        ),
        (
            "alpha 3, RK4",
            3.0,
            0.8,
            shear,
            "dt = 0.02\nintegrator = \"rk4\"",
            1,
        ),
        (
            "alpha 1, BS23",
            1.0,
            0.84,
            shear,
            "dt = 0.02\nintegrator = \"bs23\"\ntolerance = 1e-5",
            1,
        ),
        (
            "alpha 1, implicit",
            1.0,
            0.9,
            shear,
            "dt = 0.2\nintegrator = \"implicit\"",
            1,
        ),
        (
            "alpha 1, pure shear",
            1.0,
            0.84,
            pure,
            "dt = 0.02\nintegrator = \"heun\"",
            1,
        ),
        (
            "alpha 0.5, 2 threads",
            0.5,
            0.86,
            shear,
            "dt = 0.02\nintegrator = \"heun\"",
            2,
        ),
    ];
    for (name, alpha, phi, flow, integrate, threads) in cases {
        let steps = 1200;
        let centres = scene(alpha, phi, flow, integrate, "centres");
        let spines = scene(alpha, phi, flow, integrate, "spines");
        let (h_c, builds_c, listed_c) = run(&centres, steps, threads);
        let (h_s, builds_s, listed_s) = run(&spines, steps, threads);
        assert_eq!(h_c, h_s, "{name}: state hashes by centres and by spines");
        // The list by spines is the shorter one and is rebuilt many times here (the rotations
        // use up its skin as well).
        assert!(
            listed_s < 0.9 * listed_c,
            "{name}: {listed_s} against {listed_c} pairs"
        );
        assert!(builds_s >= 10, "{name}: {builds_s} builds");
        println!(
            "{name}: {listed_s:.0} against {listed_c:.0} pairs, {builds_s} against {builds_c} builds"
        );
    }
}
