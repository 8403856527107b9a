//! `shearsim bench`: the standard workloads, timed in this process: ns per particle-step,
//! particle-steps per second and memory per particle, the medians of several timed stretches
//! after a warm-up from the random start. Speed is measured here and in the criterion benches,
//! never asserted in a test.

use std::fmt::Write as _;
use std::time::Instant;

use crate::engine::{explain, with_engine, Buffers, Start};
use crate::scene::Scene;

/// One workload of the table.
#[derive(Clone, Debug)]
pub struct Workload {
    pub name: String,
    pub scene: Scene,
}

/// One measured row.
#[derive(Clone, Debug)]
pub struct BenchRow {
    pub name: String,
    pub n: usize,
    pub steps: u64,
    pub ns_per_particle_step: f64,
    pub particle_steps_per_second: f64,
    /// The fastest and slowest of the timed stretches (ns per particle-step).
    pub spread: (f64, f64),
    pub bytes_per_particle: f64,
}

fn scene(n: usize, alpha: f64, integrator: &str, rate: f64) -> Scene {
    Scene::from_toml(&format!(
        "[particles]\nn = {n}\nalpha = {alpha}\nphi = 0.84\n[flow]\nkind = \"simple_shear\"\n\
         rate = {rate}\n[run]\ndt = 0.02\nintegrator = \"{integrator}\"\nseed = 1\nsteps = 1000000000\n"
    ))
    .expect("the standard workloads are valid scenes")
}

/// The standard set: the three particle shapes at N = 1024 (disks with Euler, the paper's rods
/// and alpha = 1 with Heun), then disks over N (the scaling check).
pub fn standard(sizes: &[usize]) -> Vec<Workload> {
    let mut w = vec![
        Workload {
            name: "disks, Euler".into(),
            scene: scene(1024, 0.0, "euler", 1e-4),
        },
        Workload {
            name: "alpha 0.001, Heun".into(),
            scene: scene(1024, 0.001, "heun", 1e-4),
        },
        Workload {
            name: "alpha 1, Heun".into(),
            scene: scene(1024, 1.0, "heun", 1e-4),
        },
    ];
    for &n in sizes {
        w.push(Workload {
            name: format!("disks, Euler, N = {n}"),
            scene: scene(n, 0.0, "euler", 1e-4),
        });
    }
    w
}

/// Times `repeats` stretches of at least `seconds` each after `warmup` steps.
pub fn measure(
    w: &Workload,
    warmup: u64,
    seconds: f64,
    repeats: usize,
) -> Result<BenchRow, String> {
    let s = &w.scene;
    let n = s.particles.n;
    let mut bufs = Buffers::for_scene(s).map_err(|e| explain(&e, s))?;
    let bytes = bufs.layout.bytes_per_particle();
    let (mut times, steps) = with_engine(s, &mut bufs, Start::Fresh, |e| {
        let err = |x| explain(&x, s);
        e.steps(warmup).map_err(err)?;
        // Steps per stretch: from a short probe, enough for `seconds`.
        let t = Instant::now();
        let probe = 200;
        e.steps(probe).map_err(err)?;
        let per_step = t.elapsed().as_secs_f64() / probe as f64;
        let steps = ((seconds / per_step).ceil() as u64).max(100);
        let mut times = Vec::new();
        for _ in 0..repeats.max(1) {
            let t = Instant::now();
            e.steps(steps).map_err(err)?;
            times.push(t.elapsed().as_secs_f64() * 1e9 / (steps as f64 * n as f64));
        }
        Ok::<_, String>((times, steps))
    })
    .map_err(|e| explain(&e, s))??;
    times.sort_by(f64::total_cmp);
    let ns = times[times.len() / 2];
    Ok(BenchRow {
        name: w.name.clone(),
        n,
        steps,
        ns_per_particle_step: ns,
        particle_steps_per_second: 1e9 / ns,
        spread: (times[0], times[times.len() - 1]),
        bytes_per_particle: bytes,
    })
}

/// The Markdown table of the rows.
pub fn table(rows: &[BenchRow], repeats: usize) -> String {
    let mut s = format!(
        "| workload | N | ns per particle-step (median of {repeats}) | range | particle-steps/s | bytes per particle |\n|---|---|---|---|---|---|\n"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {:.1} | {:.1} - {:.1} | {:.3e} | {:.0} |",
            r.name,
            r.n,
            r.ns_per_particle_step,
            r.spread.0,
            r.spread.1,
            r.particle_steps_per_second,
            r.bytes_per_particle
        );
    }
    s
}
