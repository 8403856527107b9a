//! The neighbour list's default capacity (shell/src/engine.rs, `mean_pairs`, `pair_capacity`):
//! twice the mean count of listed pairs of a uniform configuration with isotropic orientations,
//! plus 64. By centres the mean is sum_ab n_a n_b pi (reach_ab + skin)^2 / (2 area); by spines
//! (long rods) the area is that of the Minkowski sum of the two spines and a disk of radius
//! d_ab + skin, pi rho^2 + 4 rho (h_a + h_b) + (8/pi) h_a h_b on average. The random start is
//! uniform, except that it re-draws rods whose spines cross: its count lies between the mean
//! less the crossed configurations ((8/pi) h_a h_b of the area) and the mean. The sheared dense
//! states stay below the mean (the contact peak of g(r) is a small part of the list range), so
//! the factor of two is room to spare, not a guess that happens to fit.

use std::f64::consts::PI;

use shearsim::engine::{with_engine, Buffers, Start};
use shearsim::scene::Scene;

struct Counts {
    start: usize,
    most: usize,
    capacity: usize,
    area: f64,
    spine_list: bool,
}

/// The list's entries at the random start and the most over `steps` steps, and its capacity.
fn counts(toml: &str, steps: u64) -> Counts {
    let scene = Scene::from_toml(toml).unwrap();
    let mut bufs = Buffers::for_scene(&scene).unwrap();
    let (capacity, spine_list) = (bufs.layout.neighbour_capacity, bufs.layout.spine_list);
    let area = bufs.header.lx * bufs.header.ly;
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
    Counts {
        start,
        most,
        capacity,
        area,
        spine_list,
    }
}

fn scene(n: usize, alpha: f64, phi: f64, extra: &str, flow: &str) -> String {
    format!(
        "[particles]\nn = {n}\nalpha = {alpha}\nphi = {phi}\n{extra}\n[flow]\n{flow}\n\
         [run]\ndt = 0.02\nintegrator = \"euler\"\nseed = 3\nsteps = 100\n"
    )
}

/// Mean pair counts (by centres, by spines, the crossed part of by spines) of `n` particles, half
/// of diameter 1 and half `big` (or all 1), in `area`, skin 0.3.
fn means(n: usize, alpha: f64, big: Option<f64>, area: f64) -> (f64, f64, f64) {
    let kinds: Vec<(f64, f64)> = match big {
        Some(b) => vec![(1.0, n as f64 / 2.0), (b, n as f64 / 2.0)],
        None => vec![(1.0, n as f64)],
    };
    let skin = 0.3;
    let (mut centres, mut spines, mut crossed) = (0.0, 0.0, 0.0);
    for &(da, na) in &kinds {
        for &(db, nb) in &kinds {
            let w = na * nb / (2.0 * area);
            let d = 0.5 * (da + db);
            let rho = d + skin;
            let (ha, hb) = (0.5 * alpha * da, 0.5 * alpha * db);
            let reach = (1.0 + alpha) * d + skin;
            centres += w * PI * reach * reach;
            spines += w * (PI * rho * rho + 4.0 * rho * (ha + hb) + 8.0 / PI * ha * hb);
            crossed += w * 8.0 / PI * ha * hb;
        }
    }
    (centres, spines, crossed)
}

#[test]
fn the_default_pair_capacity_is_twice_the_mean_count_and_holds_the_sheared_lists() {
    let shear = "kind = \"simple_shear\"\nrate = 1e-2";
    let pure = "kind = \"pure_shear\"\nrate = 1e-2\naspect = 4.0";
    // Name, N, alpha, phi, size ratio (None: monodisperse), flow.
    let cases = [
        ("disks", 1024, 0.0, 0.84, Some(1.4), shear),
        ("alpha 0.001", 1024, 0.001, 0.84, Some(1.4), shear),
        ("alpha 1", 1024, 1.0, 0.84, Some(1.4), shear),
        ("alpha 4, size ratio 2", 512, 4.0, 0.8, Some(2.0), shear),
        (
            "monodisperse alpha 0.5, phi 0.9",
            512,
            0.5,
            0.9,
            None,
            shear,
        ),
        ("pure shear", 512, 0.001, 0.84, Some(1.4), pure),
        ("pure shear, alpha 1", 512, 1.0, 0.84, Some(1.4), pure),
    ];
    for (name, n, alpha, phi, big, flow) in cases {
        let particles = match big {
            Some(ratio) => format!("size_ratio = {ratio}"),
            None => "composition = \"monodisperse\"".into(),
        };
        let toml = scene(n, alpha, phi, &particles, flow);
        // Strain 0.6: several list builds in the sheared state.
        let c = counts(&toml, 3000);
        let (centres, spines, crossed) = means(n, alpha, big, c.area);
        // `auto` lists by spines where that holds at least 10% fewer pairs on average.
        assert_eq!(
            c.spine_list,
            alpha > 0.0 && spines < 0.9 * centres,
            "{name}"
        );
        let (mean, crossed) = if c.spine_list {
            (spines, crossed)
        } else {
            (centres, 0.0)
        };
        assert_eq!(c.capacity, (2.0 * mean).ceil() as usize + 64, "{name}");
        // Counting noise of a uniform configuration: a few percent at these N (the pairs of a
        // particle are nearly Poisson, sqrt(E) of E ~ 1000 to 3000).
        let start = c.start as f64;
        assert!(
            start < 1.1 * mean && start > 0.9 * (mean - crossed),
            "{name}: {start} pairs at the start, mean {mean:.0}, {crossed:.0} of it crossed"
        );
        assert!(
            (c.most as f64) < 1.1 * mean,
            "{name}: up to {} pairs, mean {mean:.0}, capacity {}",
            c.most,
            c.capacity
        );
        println!(
            "{name}: start {start}, most {}, mean {mean:.0} ({crossed:.0} crossed), by spines {}",
            c.most, c.spine_list
        );
    }
}

#[test]
fn a_few_particles_fit_in_a_list_of_all_their_pairs() {
    for n in [2, 3, 5, 8] {
        // Dilute enough for the box to hold twice the list range.
        let toml = scene(n, 0.0, 0.1, "", "kind = \"simple_shear\"\nrate = 1e-2");
        let c = counts(&toml, 2000);
        assert!(
            c.capacity <= n * (n - 1) / 2 && c.most <= c.capacity,
            "N = {n}"
        );
    }
}
