//! The step's AVX2 copy (shearsim::isa) gives the bits of its baseline copy: for disks, scalar
//! rods and rods in lanes, every integrator, simple and pure shear, one and two threads,
//! observed and unobserved steps, through list rebuilds; and its errors are the baseline's. So
//! does the AVX2 copy with its lane loops in AVX-512 (`--isa avx512`). The
//! disks' AVX2 loop into force pairs (`Layout::with_pair_forces`) gives the bits of the general
//! loop that runs without them.

use shearsim::engine::{with_engine, Buffers, Start};
use shearsim::isa::Isa;
use shearsim::pairloop::PairLoop;
use shearsim::scene::Scene;
use shearsim::threads::Threads;
use shearsim_core::contact::Disk;
use shearsim_core::sim::{Euler, Heun, Layout, Scheme};
use shearsim_tests::{run_quarters, sheared, use_avx2, Owned};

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
    let runs = with_engine(s, &mut bufs, Start::Fresh, |e| {
        (e.runs_avx2(), e.runs_avx512())
    });
    assert_eq!(
        runs.unwrap(),
        (isa.avx2(), isa.avx512()),
        "the step runs the copy asked for"
    );
    run_quarters(s, &mut bufs)
}

/// The best instruction set where it has `what` (otherwise the tests say SKIPPED, `lacks`).
fn here(what: fn(Isa) -> bool, lacks: &str) -> Option<Isa> {
    let best = Isa::best();
    if !what(best) {
        eprintln!("SKIPPED: this processor does not run {lacks}");
    }
    what(best).then_some(best)
}

/// The AVX2 instruction set where the processor has it.
fn avx2_here() -> Option<Isa> {
    here(Isa::avx2, "AVX2: only the baseline copy exists here")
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
    same_bits_as_the_baseline(&cases, avx2);
}

/// Each case (n, alpha, flow, integrator) on one and two threads: the same final state, list
/// builds and arena with `isa` as with the baseline copy.
fn same_bits_as_the_baseline(cases: &[(usize, f64, &str, &str)], isa: Isa) {
    for &(n, alpha, flow, integrator) in cases {
        let s = scene(n, alpha, flow, integrator);
        for threads in [1, 2] {
            let (h0, b0, a0) = run(&s, Isa::Baseline, threads);
            let (h1, b1, a1) = run(&s, isa, threads);
            let what =
                format!("{isa}: n {n}, alpha {alpha}, {flow}, {integrator}, {threads} thread(s)");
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

/// The AVX2 copy with its lane loops in AVX-512, where the processor has it.
fn avx512_here() -> Option<Isa> {
    here(Isa::avx512, "AVX-512F and DQ: no eight-lane loops here")
}

/// The error of 50 steps from the random start of N particles at `alpha` whose overlap limit
/// it violates, with `isa` and (for rods) the lane loop or the tuner's choice: the same step
/// and pair as the baseline copy names.
fn stops_as_the_baseline(isa: Isa, n: usize, lanes: bool) {
    for alpha in [1.0, 0.0] {
        let mut s = scene(n, alpha, "simple_shear", "euler");
        s.run.max_overlap = Some(0.05);
        let message = |isa: Isa| {
            let mut bufs = Buffers::for_scene(&s).unwrap();
            bufs.set_isa(isa);
            if lanes {
                bufs.set_pair_loop(PairLoop::Lanes);
            }
            let r = with_engine(&s, &mut bufs, Start::Fresh, |e| e.steps(50));
            format!("{:?}", r.map(|inner| inner.map(|_| ())))
        };
        let base = message(Isa::Baseline);
        assert!(base.contains("Overlap"), "alpha {alpha}: {base}");
        assert_eq!(message(isa), base, "{isa}, alpha {alpha}");
    }
}

#[test]
fn the_avx512_step_gives_the_baseline_bits() {
    let Some(avx512) = avx512_here() else {
        return;
    };
    // Rods in lanes, the disks' loop and the particle updates eight at a time; and scalar
    // rods, whose loop is the AVX2 copy's.
    let cases = [
        (2500, 1.0, "simple_shear", "euler"),
        (2500, 0.001, "simple_shear", "heun"),
        (2500, 0.5, "pure_shear", "rk4"),
        (2500, 3.0, "simple_shear", "bs23"),
        (1500, 1.0, "simple_shear", "euler"),
        (1500, 0.0, "simple_shear", "euler"),
        (1500, 0.0, "simple_shear", "heun"),
        (1500, 0.0, "pure_shear", "euler"),
        (600, 1.0, "simple_shear", "implicit"),
    ];
    same_bits_as_the_baseline(&cases, avx512);
}

#[test]
fn the_avx512_step_stops_where_the_baseline_stops() {
    let Some(avx512) = avx512_here() else {
        return;
    };
    // In the rods' lane loop and the disks' loop.
    stops_as_the_baseline(avx512, 2500, true);
}

#[test]
fn the_avx2_step_stops_where_the_baseline_stops() {
    let Some(avx2) = avx2_here() else {
        return;
    };
    // For rods and for the disks (whose AVX2 loop adds into force pairs).
    stops_as_the_baseline(avx2, 1500, false);
}

/// The state hash every 100 steps of 500 of 1000 disks from the random start, with or without
/// room for the force pairs, in the AVX2 copy or not; and whether the pairs were used. They
/// start as ones, not zeros (the caller's scratch may hold anything): the loop must clear them
/// before its first sums, and leaves them zero after each step, as the velocities read them.
fn disk_hashes<S: Scheme>(pairs: bool, avx2: bool) -> (Vec<u64>, bool) {
    let n = 1000;
    let mut o = Owned::bidisperse::<S>(
        n,
        0.0,
        0.86,
        |l| {
            if pairs {
                l.with_pair_forces()
            } else {
                l
            }
        },
    );
    // The pairs are the first 2 n words of the scratch's last (padded) columns: no implicit
    // contacts follow them here.
    let plain = Layout::new::<S>(n, o.layout.max_cells, o.layout.neighbour_capacity);
    let padded = plain.with_pair_forces().scratch - plain.scratch;
    let tail = o.scratch.len() - padded;
    if pairs {
        o.scratch[tail..].fill(1.0);
    }
    let mut sim = o.sim::<Disk, S>(Disk, &sheared(0.2));
    use_avx2(&mut sim, avx2);
    sim.place_random(4).unwrap();
    let hashes = (0..5)
        .map(|_| {
            for _ in 0..100 {
                sim.step().unwrap();
            }
            sim.state_hash()
        })
        .collect();
    drop(sim);
    let tail = &o.scratch[tail..tail + 2 * n];
    let ones = tail.iter().all(|&f| f == 1.0);
    let zeros = tail.iter().all(|&f| f.to_bits() == 0);
    assert!(
        !pairs || ones || zeros,
        "the pairs are left as ones or as zeros"
    );
    (hashes, pairs && zeros)
}

#[test]
fn the_disks_force_pairs_give_the_general_loops_bits() {
    let Some(_) = avx2_here() else {
        return;
    };
    fn check<S: Scheme>(what: &str) {
        let (general, _) = disk_hashes::<S>(false, true);
        let (paired, written) = disk_hashes::<S>(true, true);
        assert!(written, "{what}: the AVX2 loop added into the force pairs");
        assert_eq!(
            paired, general,
            "{what}: force pairs against the general loop"
        );
        let (baseline, written) = disk_hashes::<S>(true, false);
        assert!(!written, "{what}: the baseline copy leaves the pairs alone");
        assert_eq!(baseline, general, "{what}: the baseline copy");
    }
    check::<Euler>("Euler");
    check::<Heun>("Heun");
}
