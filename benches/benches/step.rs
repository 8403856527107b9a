//! One full step per scene kind and the pair kernels, reported per particle-step.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use glam::DVec2;
use shearsim::engine::{with_engine, Buffers, Start};
use shearsim::scene::Scene;
use shearsim_core::contact::{Disk, PairKernel, Spherocylinder};

fn scene(alpha: f64, integrator: &str) -> Scene {
    Scene::from_toml(&format!(
        "[particles]\nn = 1024\nalpha = {alpha}\nphi = 0.84\n[flow]\nkind = \"simple_shear\"\nrate = 1e-4\n\
         [run]\nseed = 1\nsteps = 1000000\nintegrator = \"{integrator}\"\n"
    ))
    .unwrap()
}

fn steps(c: &mut Criterion) {
    let mut g = c.benchmark_group("step_n1024_phi084");
    g.throughput(Throughput::Elements(1024 * 100));
    for (name, alpha, integrator) in [
        ("disks_euler", 0.0, "euler"),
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
    g.bench_function("disk", |b| {
        b.iter_batched(|| (), |_| run(Disk, &pairs), BatchSize::SmallInput)
    });
    g.bench_function("spherocylinder_alpha1", |b| {
        b.iter_batched(
            || (),
            |_| run(Spherocylinder::new(1.0), &pairs),
            BatchSize::SmallInput,
        )
    });
    g.finish();
}

criterion_group!(benches, steps, kernels);
criterion_main!(benches);
