//! The step's AVX2 copy (shearsim::isa) gives the bits of its baseline copy: for disks, scalar
//! rods and rods in lanes, every integrator, simple and pure shear, one and two threads,
//! observed and unobserved steps, through list rebuilds; and its errors are the baseline's.

use shearsim::engine::{with_engine, Buffers, Start};
use shearsim::isa::Isa;
use shearsim::pairloop::PairLoop;
use shearsim::scene::Scene;
use shearsim::threads::Threads;
use shearsim_tests::run_quarters;

fn scene(n: usize, alpha: f64, flow: &str, integrator: &str) -> Scene {
    Scene::from_toml(&format!(
        "[particles]\nn = {n}\nalpha = {alpha}\nphi = 0.86\n[flow]\nkind = \"{flow}\"\n\
         rate = 5e-3\n[run]\nseed = 5\nsteps = 200\nintegrator = \"{integrator}\"\n"
    ))
    .unwrap()
}

/// The final state hash, list builds and arena, with some steps observed.
fn run(s: &Scene, isa: Isa, threads: usize) -> (u64, u64, Vec<f64>) {
    let mut bufs = Buffers::for_scene(s).unwrap();
    bufs.set_isa(isa);
    // Rods: the staged loop below N = 2000, the lane loop above (not auto, which picks by time).
    bufs.set_pair_loop(if s.particles.n < 2000 {
        PairLoop::Branches
    } else {
        PairLoop::Lanes
    });
    bufs.set_threads(Threads::new(threads).unwrap());
    let runs_avx2 = with_engine(s, &mut bufs, Start::Fresh, |e| e.runs_avx2()).unwrap();
    assert_eq!(runs_avx2, isa.avx2(), "the step runs the copy asked for");
    run_quarters(s, &mut bufs)
}

/// The AVX2 instruction set where the processor has it (otherwise the tests say SKIPPED).
fn avx2_here() -> Option<Isa> {
    let best = Isa::best();
    if !best.avx2() {
        eprintln!("SKIPPED: this processor does not run AVX2: only the baseline copy exists here");
    }
    best.avx2().then_some(best)
}

#[test]
fn the_avx2_step_gives_the_baseline_bits() {
    let Some(avx2) = avx2_here() else {
        return;
    };
    let cases = [
        (1500, 0.0, "simple_shear", "euler"),
        (1500, 0.0, "simple_shear", "heun"),
        (1500, 1.0, "simple_shear", "euler"),
        (1500, 0.001, "simple_shear", "heun"),
        (1500, 0.5, "simple_shear", "rk4"),
        (1500, 0.5, "simple_shear", "bs23"),
        (600, 1.0, "simple_shear", "implicit"),
        (1500, 0.5, "pure_shear", "heun"),
        // Rods in lanes.
        (2500, 1.0, "simple_shear", "euler"),
        (2500, 0.001, "simple_shear", "heun"),
    ];
    for (n, alpha, flow, integrator) in cases {
        let s = scene(n, alpha, flow, integrator);
        for threads in [1, 2] {
            let (h0, b0, a0) = run(&s, Isa::Baseline, threads);
            let (h1, b1, a1) = run(&s, avx2, threads);
            let what = format!("n {n}, alpha {alpha}, {flow}, {integrator}, {threads} thread(s)");
            assert!(b0 >= 2, "{what}: the list was rebuilt ({b0} builds)");
            assert_eq!(h1, h0, "{what}: the state differs");
            assert_eq!(b1, b0, "{what}: list builds differ");
            assert!(
                a1.iter().zip(&a0).all(|(x, y)| x.to_bits() == y.to_bits()),
                "{what}: the arena differs"
            );
        }
    }
}

#[test]
fn the_avx2_step_stops_where_the_baseline_stops() {
    let Some(avx2) = avx2_here() else {
        return;
    };
    // An overlap limit the random start violates: the same step and pair are named.
    let mut s = scene(1500, 1.0, "simple_shear", "euler");
    s.run.max_overlap = Some(0.05);
    let message = |isa: Isa| {
        let mut bufs = Buffers::for_scene(&s).unwrap();
        bufs.set_isa(isa);
        let r = with_engine(&s, &mut bufs, Start::Fresh, |e| e.steps(50));
        format!("{:?}", r.map(|inner| inner.map(|_| ())))
    };
    let base = message(Isa::Baseline);
    assert!(base.contains("Overlap"), "{base}");
    assert_eq!(message(avx2), base);
}
