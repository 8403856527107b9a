//! `shearsim bench`: the standard workloads, timed in this process: ns per particle-step,
//! particle-steps per second, memory per particle and the speed-up on several threads, the medians of several timed stretches
//! after a warm-up from the random start. Speed is measured here and in the criterion benches,
//! never asserted in a test.

use std::fmt::Write as _;
use std::time::Instant;

use crate::engine::{explain, with_engine, Buffers, Start};
use crate::scene::Scene;
use crate::threads::Threads;

/// One workload of the table.
#[derive(Clone, Debug)]
pub struct Workload {
    pub name: String,
    pub scene: Scene,
    pub threads: Threads,
}

/// One measured row.
#[derive(Clone, Debug)]
pub struct BenchRow {
    pub name: String,
    pub n: usize,
    pub threads: usize,
    pub steps: u64,
    pub ns_per_particle_step: f64,
    pub particle_steps_per_second: f64,
    /// The fastest and slowest of the timed stretches (ns per particle-step).
    pub spread: (f64, f64),
    pub bytes_per_particle: f64,
    /// Neighbour list builds per 1000 timed steps.
    pub builds_per_kstep: f64,
}

/// A standard workload's scene; an N from the command line that no scene allows is an error
/// naming it (and the scene's own message gives the allowed values).
fn scene(n: usize, alpha: f64, integrator: &str, rate: f64) -> Result<Scene, String> {
    Scene::from_toml(&format!(
        "[particles]\nn = {n}\nalpha = {alpha}\nphi = 0.84\n[flow]\nkind = \"simple_shear\"\n\
         rate = {rate}\n[run]\ndt = 0.02\nintegrator = \"{integrator}\"\nseed = 1\nsteps = 1000000000\n"
    ))
    .map_err(|e| format!("bench workload with N = {n}: {e}"))
}

/// The standard set: the three particle shapes at N = 1024 with Euler (one force evaluation per
/// step, so the rows compare the pair kernels), the paper's rods with its Heun integrator, then
/// disks over N (the scaling check), each size with every thread count of `threads`, and the
/// rods over `rod_sizes` (alpha 0.001 and 1, Euler, one thread).
pub fn standard(
    sizes: &[usize],
    threads: &[usize],
    rod_sizes: &[usize],
) -> Result<Vec<Workload>, String> {
    let one = |name: &str, alpha: f64, integrator: &str| Workload {
        name: name.into(),
        scene: scene(1024, alpha, integrator, 1e-4).expect("N = 1024 is a valid scene"),
        threads: Threads(1),
    };
    let mut w = vec![
        one("disks, Euler", 0.0, "euler"),
        one("alpha 0.001, Euler", 0.001, "euler"),
        one("alpha 1, Euler", 1.0, "euler"),
        one("alpha 0.001, Heun (the paper's)", 0.001, "heun"),
    ];
    for &n in sizes {
        for &t in threads {
            w.push(Workload {
                name: format!("disks, Euler, N = {n}"),
                scene: scene(n, 0.0, "euler", 1e-4)?,
                threads: Threads::new(t)?,
            });
        }
    }
    for &n in rod_sizes {
        for alpha in [0.001, 1.0] {
            w.push(Workload {
                name: format!("alpha {alpha}, Euler, N = {n}"),
                scene: scene(n, alpha, "euler", 1e-4)?,
                threads: Threads(1),
            });
        }
    }
    Ok(w)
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
    bufs.set_threads(w.threads);
    let bytes = bufs.layout.bytes_per_particle();
    let (mut times, steps, builds) = with_engine(s, &mut bufs, Start::Fresh, |e| {
        let err = |x| explain(&x, s);
        e.steps(warmup).map_err(err)?;
        // Steps per stretch: from a short probe, enough for `seconds`.
        let t = Instant::now();
        let probe = 200;
        e.steps(probe).map_err(err)?;
        let per_step = t.elapsed().as_secs_f64() / probe as f64;
        let steps = ((seconds / per_step).ceil() as u64).max(100);
        let mut times = Vec::new();
        let builds = e.list_builds();
        for _ in 0..repeats.max(1) {
            let t = Instant::now();
            e.steps(steps).map_err(err)?;
            times.push(t.elapsed().as_secs_f64() * 1e9 / (steps as f64 * n as f64));
        }
        let builds =
            (e.list_builds() - builds) as f64 * 1000.0 / (steps * times.len() as u64) as f64;
        Ok::<_, String>((times, steps, builds))
    })
    .map_err(|e| explain(&e, s))??;
    times.sort_by(f64::total_cmp);
    let ns = times[times.len() / 2];
    Ok(BenchRow {
        name: w.name.clone(),
        n,
        threads: w.threads.0,
        steps,
        ns_per_particle_step: ns,
        particle_steps_per_second: 1e9 / ns,
        spread: (times[0], times[times.len() - 1]),
        bytes_per_particle: bytes,
        builds_per_kstep: builds,
    })
}

/// The Markdown table of the rows: each row's cost relative to the first (disks, Euler, one
/// thread) and, for rows on several threads, the speed-up over the same workload on one.
pub fn table(rows: &[BenchRow], repeats: usize) -> String {
    let mut s = format!(
        "| workload | N | threads | ns per particle-step (median of {repeats}) | range | particle-steps/s | vs disks N = 1024 | thread speed-up | bytes per particle | list builds per 1000 steps |\n|---|---|---|---|---|---|---|---|---|---|\n"
    );
    let base = rows.first().map(|r| r.ns_per_particle_step);
    for r in rows {
        let relative = base.map_or("".into(), |b| format!("{:.2}x", r.ns_per_particle_step / b));
        let speedup = rows
            .iter()
            .find(|o| o.name == r.name && o.n == r.n && o.threads == 1)
            .filter(|_| r.threads > 1)
            .map_or("".into(), |o| {
                format!("{:.2}", o.ns_per_particle_step / r.ns_per_particle_step)
            });
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1} | {:.1} - {:.1} | {:.3e} | {} | {} | {:.0} | {:.2} |",
            r.name,
            r.n,
            r.threads,
            r.ns_per_particle_step,
            r.spread.0,
            r.spread.1,
            r.particle_steps_per_second,
            relative,
            speedup,
            r.bytes_per_particle,
            r.builds_per_kstep
        );
    }
    s
}
