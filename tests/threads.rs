//! Deterministic threads (DESIGN.md rule 2): the force and velocity loops split over 2, 3 or 4
//! std threads give the same bits as the serial loops, for disks and for rods (forces and
//! torques), through list rebuilds, observed and unobserved steps, in simple and pure shear;
//! their errors are the serial loops'.

use shearsim::engine::{with_engine, Buffers, Start};
use shearsim::scene::Scene;
use shearsim::threads::Threads;
use shearsim_tests::run_quarters;

/// Dense sheared scenes with many contacts and list rebuilds in a few hundred steps.
fn scene(alpha: f64, integrator: &str) -> Scene {
    Scene::from_toml(&format!(
        "[particles]\nn = 1500\nalpha = {alpha}\nphi = 0.86\n[flow]\nkind = \"simple_shear\"\n\
         rate = 5e-3\n[run]\nseed = 11\nsteps = 400\nintegrator = \"{integrator}\"\n"
    ))
    .unwrap()
}

/// The final state hash, list builds and arena after the scene's steps, with some observed.
fn run(s: &Scene, threads: usize) -> (u64, u64, Vec<f64>) {
    let mut bufs = Buffers::for_scene(s).unwrap();
    bufs.set_threads(Threads::new(threads).unwrap());
    run_quarters(s, &mut bufs)
}

#[test]
fn threads_give_the_serial_bits() {
    for (alpha, integrator) in [(0.0, "euler"), (0.0, "heun"), (1.0, "heun"), (0.001, "rk4")] {
        let s = scene(alpha, integrator);
        let (h1, builds, a1) = run(&s, 1);
        assert!(
            builds >= 2,
            "alpha {alpha}: the list was rebuilt ({builds} builds)"
        );
        for threads in [2, 3, 4] {
            let (h, b, a) = run(&s, threads);
            assert_eq!(
                h, h1,
                "alpha {alpha} {integrator}, {threads} threads: state differs"
            );
            assert_eq!(b, builds);
            assert!(a.iter().zip(&a1).all(|(x, y)| x.to_bits() == y.to_bits()));
        }
    }
}

#[test]
fn threads_give_the_serial_bits_in_a_deforming_box() {
    // Pure shear: the list's exact displacement check (split over the threads) measures against
    // the box's stretch, and the cells are laid out afresh at each build.
    let s = Scene::from_toml(
        "[particles]\nn = 1500\nalpha = 0.5\nphi = 0.86\n[flow]\nkind = \"pure_shear\"\n\
         rate = 5e-3\naspect = 2.0\n[run]\nseed = 3\nsteps = 400\nintegrator = \"heun\"\n",
    )
    .unwrap();
    let (h1, builds, _) = run(&s, 1);
    assert!(builds >= 2, "the list was rebuilt ({builds} builds)");
    for threads in [2, 3] {
        assert_eq!(run(&s, threads).0, h1, "{threads} threads: state differs");
    }
}

#[test]
fn threaded_errors_are_the_serial_ones() {
    // An overlap limit the random start violates: the same step and pair are named, for the
    // rods and for the disks (whose workers' loop runs in lanes in the AVX2 copy).
    for alpha in [1.0, 0.0] {
        let mut s = scene(alpha, "euler");
        s.run.max_overlap = Some(0.05);
        let message = |threads: usize| {
            let mut bufs = Buffers::for_scene(&s).unwrap();
            bufs.set_threads(Threads::new(threads).unwrap());
            let r = with_engine(&s, &mut bufs, Start::Fresh, |e| e.steps(50));
            format!("{:?}", r.map(|inner| inner.map(|_| ())))
        };
        let serial = message(1);
        assert!(serial.contains("Overlap"), "alpha {alpha}: {serial}");
        assert_eq!(message(2), serial, "alpha {alpha}");
        assert_eq!(message(4), serial, "alpha {alpha}");
    }
    assert!(Threads::new(0).is_err() && Threads::new(17).is_err());
}
