//! The neighbour list's default capacity (shell/src/engine.rs, `pair_capacity`): twice the mean
//! count of listed pairs of a uniform configuration, E = sum_ab n_a n_b pi (reach_ab + skin)^2
//! / (2 area), plus 64. The random start is uniform, so its list holds E pairs up to counting
//! noise; the sheared dense states stay close to E (the contact peak of g(r) is a small part of
//! the list range), so the factor of two is room to spare, not a guess that happens to fit.

use shearsim::engine::{with_engine, Buffers, Start};
use shearsim::scene::Scene;

/// The list's entries at the random start and the most over `steps` steps, and its capacity.
fn counts(toml: &str, steps: u64) -> (usize, usize, usize) {
    let scene = Scene::from_toml(toml).unwrap();
    let mut bufs = Buffers::for_scene(&scene).unwrap();
    let capacity = bufs.layout.neighbour_capacity;
    let (start, most) = with_engine(&scene, &mut bufs, Start::Fresh, |e| {
        e.step().unwrap();
        let start = e.listed_pairs();
        let mut most = start;
        for _ in 0..steps {
            e.step().unwrap();
            most = most.max(e.listed_pairs());
        }
        (start, most)
    })
    .unwrap();
    (start, most, capacity)
}

fn scene(n: usize, alpha: f64, phi: f64, extra: &str, flow: &str) -> String {
    format!(
        "[particles]\nn = {n}\nalpha = {alpha}\nphi = {phi}\n{extra}\n[flow]\n{flow}\n\
         [run]\ndt = 0.02\nintegrator = \"euler\"\nseed = 3\nsteps = 100\n"
    )
}

#[test]
fn the_default_pair_capacity_is_twice_the_mean_count_and_holds_the_sheared_lists() {
    let shear = "kind = \"simple_shear\"\nrate = 1e-2";
    let cases = [
        ("disks", scene(1024, 0.0, 0.84, "", shear)),
        ("alpha 0.001", scene(1024, 0.001, 0.84, "", shear)),
        ("alpha 1", scene(1024, 1.0, 0.84, "", shear)),
        (
            "alpha 4, size ratio 2",
            scene(512, 4.0, 0.8, "size_ratio = 2.0", shear),
        ),
        (
            "monodisperse alpha 0.5, phi 0.9",
            scene(512, 0.5, 0.9, "composition = \"monodisperse\"", shear),
        ),
        (
            "pure shear",
            scene(
                512,
                0.001,
                0.84,
                "",
                "kind = \"pure_shear\"\nrate = 1e-2\naspect = 4.0",
            ),
        ),
    ];
    for (name, toml) in cases {
        // Strain 0.6: several list builds in the sheared state.
        let (start, most, capacity) = counts(&toml, 3000);
        // capacity = ceil(2 E) + 64.
        let mean = (capacity - 64) as f64 / 2.0;
        // Pair counts of a uniform configuration: a few percent of noise at these N (the pairs
        // of a particle are nearly Poisson, sqrt(E) of E ~ 1000 to 3000).
        let start_error = start as f64 / mean - 1.0;
        assert!(
            start_error.abs() < 0.1,
            "{name}: {start} pairs at the start, mean {mean}"
        );
        // The sheared states: within a quarter of the mean, so the list keeps room to spare.
        assert!(
            (most as f64) < 1.25 * mean,
            "{name}: up to {most} pairs, mean {mean}, capacity {capacity}"
        );
        println!("{name}: start {start}, most {most}, mean {mean:.0}, capacity {capacity}");
    }
}

#[test]
fn a_few_particles_fit_in_a_list_of_all_their_pairs() {
    for n in [2, 3, 5, 8] {
        // Dilute enough for the box to hold twice the list range.
        let toml = scene(n, 0.0, 0.1, "", "kind = \"simple_shear\"\nrate = 1e-2");
        let (_, most, capacity) = counts(&toml, 2000);
        assert!(capacity <= n * (n - 1) / 2 && most <= capacity, "N = {n}");
    }
}
