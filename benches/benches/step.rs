//! One full step per scene kind and per fixture scene, the pair kernels, the neighbour-list
//! rebuild, the observers and the threaded pair loop, reported per particle-step (or per pair).

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use glam::DVec2;
use shearsim::engine::{with_engine, Buffers, Start};
use shearsim::scene::Scene;
use shearsim::threads::Threads;
use shearsim_core::contact::{Disk, PairKernel, PairLanes, Spherocylinder};
use shearsim_core::distributions::{count_words, ContactAngles};
use shearsim_core::lanes::F2;
use shearsim_core::lees_edwards::LeesEdwards;
use shearsim_core::neighbours::{ListSettings, NeighbourList};
use shearsim_core::state::Columns;

fn scene(alpha: f64, integrator: &str) -> Scene {
    scene_n(1024, alpha, integrator)
}

fn scene_n(n: usize, alpha: f64, integrator: &str) -> Scene {
    Scene::from_toml(&format!(
        "[particles]\nn = {n}\nalpha = {alpha}\nphi = 0.84\n[flow]\nkind = \"simple_shear\"\nrate = 1e-4\n\
         [run]\nseed = 1\nsteps = 1000000\nintegrator = \"{integrator}\"\n"
    ))
    .unwrap()
}

/// The neighbour-list build (cells and the sorted half list) of a sheared disk packing.
fn rebuild(c: &mut Criterion) {
    let mut g = c.benchmark_group("neighbour_rebuild");
    for n in [1024usize, 16384] {
        let s = scene_n(n, 0.0, "euler");
        let mut bufs = Buffers::for_scene(&s).unwrap();
        let (l, strain) = with_engine(&s, &mut bufs, Start::Fresh, |e| {
            e.steps(500).unwrap();
            (e.header().lx, e.header().strain)
        })
        .unwrap();
        let cols = Columns::split(&bufs.arena, n).unwrap();
        let cells = bufs.layout.max_cells;
        let (mut x0, mut y0) = (vec![0.0; n], vec![0.0; n]);
        let (mut starts, mut members, mut rows) = (vec![0; cells + 1], vec![0; n], vec![0; n + 1]);
        let mut nbrs = vec![0; bufs.layout.neighbour_capacity];
        let mut advance = vec![0; bufs.layout.neighbour_capacity];
        let settings = ListSettings {
            skin: s.neighbours.skin,
            min_cell: 0.0,
            shear_factor: 1.5,
            deforming: false,
        };
        let mut list = NeighbourList::new(
            &mut x0,
            &mut y0,
            &mut starts,
            &mut members,
            &mut rows,
            &mut nbrs,
            &mut advance,
            settings,
            1.4,
        )
        .unwrap();
        let bx = LeesEdwards::new(l, bufs.header.le_offset);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(format!("disks_n{n}"), |b| {
            b.iter(|| {
                list.build(&cols, &bx, strain, |a, b| Disk.reach(a, b), None)
                    .unwrap()
            })
        });
    }
    g.finish();
}

/// An observed step (the sample's contact statistics, with and without contact angles) against
/// an unobserved one: the observers' cost is the difference.
fn observers(c: &mut Criterion) {
    let mut g = c.benchmark_group("observers_n1024_rods0.001");
    g.throughput(Throughput::Elements(1024));
    let s = scene(0.001, "heun");
    let mut bufs = Buffers::for_scene(&s).unwrap();
    let mut angles = ContactAngles::new(vec![0u64; count_words(36)], 36).unwrap();
    let mut omega = vec![0.0; 1024];
    with_engine(&s, &mut bufs, Start::Fresh, |e| {
        e.steps(2000).unwrap();
        g.bench_function("step_unobserved", |b| b.iter(|| e.step().unwrap()));
        g.bench_function("step_observed_sample", |b| {
            b.iter(|| e.step_observed().unwrap())
        });
        g.bench_function("step_observed_contact_angles_omega", |b| {
            b.iter(|| {
                e.step_observed_with(Some(&mut angles), Some(&mut omega))
                    .unwrap()
            })
        });
    })
    .unwrap();
    g.finish();
}

/// The threaded pair loop at large N (the same bits on any thread count).
fn threads(c: &mut Criterion) {
    let mut g = c.benchmark_group("step_disks_euler_n65536");
    g.sample_size(10);
    g.throughput(Throughput::Elements(65536 * 10));
    for t in [1usize, 2] {
        let s = scene_n(65536, 0.0, "euler");
        let mut bufs = Buffers::for_scene(&s).unwrap();
        bufs.set_threads(Threads(t));
        with_engine(&s, &mut bufs, Start::Fresh, |e| {
            e.steps(200).unwrap();
            g.bench_function(format!("threads_{t}"), |b| b.iter(|| e.steps(10).unwrap()));
        })
        .unwrap();
    }
    g.finish();
}

fn steps(c: &mut Criterion) {
    let mut g = c.benchmark_group("step_n1024_phi084");
    g.throughput(Throughput::Elements(1024 * 100));
    for (name, alpha, integrator) in [
        ("disks_euler", 0.0, "euler"),
        ("rods0.001_euler", 0.001, "euler"),
        ("rods1_euler", 1.0, "euler"),
        ("rods0.001_heun", 0.001, "heun"),
        ("rods1_heun", 1.0, "heun"),
    ] {
        let s = scene(alpha, integrator);
        let mut bufs = Buffers::for_scene(&s).unwrap();
        with_engine(&s, &mut bufs, Start::Fresh, |e| {
            // Leave the random start: the benchmark measures a sheared steady state.
            e.steps(2000).unwrap();
            g.bench_function(name, |b| b.iter(|| e.steps(100).unwrap()));
        })
        .unwrap();
    }
    g.finish();
}

fn kernels(c: &mut Criterion) {
    let mut g = c.benchmark_group("pair_kernel");
    let pairs: Vec<(DVec2, DVec2, DVec2)> = (0..1024)
        .map(|k| {
            let t = k as f64 * 0.37;
            (
                DVec2::new(0.9 * t.cos(), 0.9 * (1.3 * t).sin()),
                DVec2::new(t.cos(), t.sin()),
                DVec2::new((2.0 * t).cos(), (2.0 * t).sin()),
            )
        })
        .collect();
    g.throughput(Throughput::Elements(pairs.len() as u64));
    fn run<K: PairKernel>(k: K, pairs: &[(DVec2, DVec2, DVec2)]) -> f64 {
        let mut acc = 0.0;
        for &(dr, ui, uj) in pairs {
            if let Some(c) = k.contact(dr, ui, uj, 1.0, 1.4) {
                acc += c.force.x + c.torque_i;
            }
        }
        acc
    }
    // The form the unobserved disk loop uses: every listed pair, the force chosen, no branch.
    fn run_listed<K: PairKernel>(k: K, pairs: &[(DVec2, DVec2, DVec2)]) -> f64 {
        let mut acc = 0.0;
        for &(dr, ui, uj) in pairs {
            let c = k.listed(dr, ui, uj, 1.0, 1.4);
            acc += c.force.x + c.torque_i;
        }
        acc
    }
    // The form the unobserved rod loops use from N = 4096 (SpherocylinderLanes): two listed
    // pairs per evaluation, the forces chosen, no branch.
    fn run_lanes<K: PairKernel>(k: K, pairs: &[(DVec2, DVec2, DVec2)]) -> f64 {
        let mut acc = 0.0;
        for two in pairs.chunks_exact(2) {
            let ((a, ui_a, uj_a), (b, ui_b, uj_b)) = (two[0], two[1]);
            let lanes = PairLanes {
                dx: F2::new(a.x, b.x),
                dy: F2::new(a.y, b.y),
                uix: F2::new(ui_a.x, ui_b.x),
                uiy: F2::new(ui_a.y, ui_b.y),
                ujx: F2::new(uj_a.x, uj_b.x),
                ujy: F2::new(uj_a.y, uj_b.y),
                di: F2::splat(1.0),
                dj: F2::splat(1.4),
            };
            for c in k.listed2(&lanes) {
                acc += c.force.x + c.torque_i;
            }
        }
        acc
    }
    g.bench_function("disk", |b| {
        b.iter_batched(|| (), |_| run(Disk, &pairs), BatchSize::SmallInput)
    });
    g.bench_function("disk_branch_free", |b| {
        b.iter_batched(|| (), |_| run_listed(Disk, &pairs), BatchSize::SmallInput)
    });
    g.bench_function("spherocylinder_alpha1", |b| {
        b.iter_batched(
            || (),
            |_| run(Spherocylinder::new(1.0), &pairs),
            BatchSize::SmallInput,
        )
    });
    g.bench_function("spherocylinder_alpha1_lanes", |b| {
        b.iter_batched(
            || (),
            |_| run_lanes(Spherocylinder::new(1.0).in_lanes(false), &pairs),
            BatchSize::SmallInput,
        )
    });
    g.finish();
}

/// The floor under a disk contact: its square root and its division, k = (d - r) / (d^2 r) with
/// r = sqrt(r2), over 1024 independent pairs in the first-level cache, packed four to an AVX2
/// register where the processor has it (the step's own width), otherwise as the compiler packs
/// them for the baseline. No loop design removes these two instructions from an IEEE-exact
/// step (DESIGN.md rule 1); their time per pair times the listed pairs per particle is what a
/// particle-step cannot go below.
fn divider(c: &mut Criterion) {
    let r2: Vec<f64> = (0..1024).map(|k| 0.81 + 1e-4 * k as f64).collect();
    let mut k = vec![0.0; r2.len()];
    let mut g = c.benchmark_group("divider_floor");
    g.throughput(Throughput::Elements(r2.len() as u64));
    g.bench_function("sqrt_and_division_per_pair", |b| {
        b.iter(|| contact_arithmetic(std::hint::black_box(&r2), &mut k))
    });
    g.finish();
}

/// k[p] = (d - r) / (d^2 r), r = sqrt(r2[p]), d = 1.2: in AVX2 where the processor runs it.
fn contact_arithmetic(r2: &[f64], k: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the processor runs AVX2 (checked above).
        unsafe { contact_arithmetic_avx2(r2, k) };
        return;
    }
    contact_arithmetic_in(r2, k)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn contact_arithmetic_avx2(r2: &[f64], k: &mut [f64]) {
    contact_arithmetic_in(r2, k)
}

#[inline(always)]
fn contact_arithmetic_in(r2: &[f64], k: &mut [f64]) {
    let d = 1.2;
    for (k, &q) in k.iter_mut().zip(r2) {
        let r = q.sqrt();
        *k = (d - r) / (d * d * r);
    }
}

/// One unobserved step of every scene in fixtures/scenes (each integrator, flow and shape the
/// fixtures use), after 500 steps from its start: particle-steps per second.
fn scenes(c: &mut Criterion) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/scenes");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    let mut g = c.benchmark_group("scene_step");
    for path in files {
        let s = Scene::from_file(&path).unwrap();
        let n = s.particles.n;
        // About 1e5 particle-steps per iteration.
        let k = (100_000 / n as u64).max(1);
        g.throughput(Throughput::Elements(n as u64 * k));
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        let mut bufs = Buffers::for_scene(&s).unwrap();
        with_engine(&s, &mut bufs, Start::Fresh, |e| {
            e.steps(500).unwrap();
            g.bench_function(name, |b| b.iter(|| e.steps(k).unwrap()));
        })
        .unwrap();
    }
    g.finish();
}

criterion_group!(benches, steps, scenes, kernels, divider, rebuild, observers, threads);
criterion_main!(benches);
