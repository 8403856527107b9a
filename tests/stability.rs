//! Extreme cases (issue 5): every one runs without NaN or infinity, with finite energy, and the
//! stability guard either passes or stops with its clear error; never a silent blow-up. Disks
//! give exactly zero torque and -<omega>/gdot = 1/2.

use shearsim::engine::{with_engine, Buffers, Engine, Start};
use shearsim::scene::Scene;
use shearsim_core::contact::{Disk, PairKernel, Spherocylinder};
use shearsim_core::sim::{Heun, Params};
use shearsim_core::Error;
use shearsim_tests::Owned;

fn scene(n: usize, alpha: f64, phi: f64, rate: f64, dt: f64, steps: u64) -> Scene {
    Scene::from_toml(&format!(
        "[particles]\nn = {n}\nalpha = {alpha}\nphi = {phi}\n[flow]\nkind = \"simple_shear\"\nrate = {rate}\n\
         [run]\nseed = 3\ndt = {dt}\nsteps = {steps}\n"
    ))
    .unwrap()
}

/// Everything in the state is finite.
fn finite(e: &dyn Engine) -> bool {
    e.columns()
        .in_order()
        .iter()
        .all(|c| c.iter().all(|v| v.is_finite()))
}

/// Runs a scene with a sample every 10 steps; a guard error is an acceptable, named outcome.
fn survives(s: &Scene, what: &str) -> Option<Error> {
    let mut bufs = Buffers::for_scene(s).unwrap_or_else(|e| panic!("{what}: {e}"));
    with_engine(s, &mut bufs, Start::Fresh, |e| {
        for k in 0..s.total_steps() {
            let r = if k % 10 == 0 {
                e.step_observed().map(Some)
            } else {
                e.step().map(|()| None)
            };
            match r {
                Ok(Some(sample)) => {
                    assert!(
                        sample.stats.energy.is_finite(),
                        "{what}: energy at step {k}"
                    );
                    assert!(
                        sample.pressure().is_finite() && sample.s2().is_finite(),
                        "{what}: step {k}"
                    );
                }
                Ok(None) => {}
                Err(
                    err
                    @ (Error::Unstable { .. } | Error::Overlap { .. } | Error::NonFinite { .. }),
                ) => {
                    assert!(
                        finite(e),
                        "{what}: the state after a guard stop is the last good one"
                    );
                    assert!(!err.to_string().is_empty());
                    return Some(err);
                }
                Err(other) => panic!("{what}: unexpected error {other}"),
            }
            assert!(finite(e), "{what}: non-finite state after step {k}");
        }
        None
    })
    .unwrap_or_else(|e| panic!("{what}: {e}"))
}

#[test]
fn asphericity_extremes() {
    for (alpha, what) in [
        (0.0, "alpha = 0"),
        (1e-6, "alpha = 1e-6"),
        (10.0, "alpha = 10"),
    ] {
        let r = survives(&scene(256, alpha, 0.85, 1e-3, 0.02, 400), what);
        assert!(r.is_none(), "{what}: {r:?}");
    }
}

#[test]
fn dense_random_start_with_huge_overlaps() {
    for alpha in [0.0, 1.0, 4.0] {
        let what = format!("phi = 0.95, alpha = {alpha}");
        let r = survives(&scene(256, alpha, 0.95, 1e-3, 0.02, 400), &what);
        assert!(r.is_none(), "{what}: {r:?}");
    }
}

#[test]
fn shear_rate_extremes() {
    assert!(survives(&scene(256, 1.0, 0.85, 1e-2, 0.02, 400), "gdot = 1e-2").is_none());
    assert!(survives(&scene(256, 1.0, 0.85, 1e-8, 0.02, 400), "gdot = 1e-8").is_none());
}

#[test]
fn two_particles_and_many() {
    // N = 2 needs a box at least twice the interaction range: a dilute pair.
    assert!(survives(&scene(2, 0.5, 0.1, 1e-3, 0.02, 2000), "N = 2").is_none());
    assert!(survives(&scene(16384, 0.001, 0.84, 1e-4, 0.02, 20), "N = 16384").is_none());
}

#[test]
fn a_time_step_far_too_large_is_stopped_by_the_guard_with_its_reason() {
    let r = survives(&scene(256, 1.0, 0.9, 1e-3, 5.0, 100), "dt = 5").expect("the guard stops it");
    assert!(matches!(r, Error::Unstable { .. }), "{r}");
    assert!(r.to_string().contains("lower run.dt"), "{r}");
}

/// The guard's first error of a fresh start, stepping unobserved or observed.
fn first_error(s: &Scene, observed: bool) -> Error {
    let mut bufs = Buffers::for_scene(s).unwrap();
    with_engine(s, &mut bufs, Start::Fresh, |e| {
        for _ in 0..s.total_steps() {
            let r = if observed {
                e.step_observed().map(|_| ())
            } else {
                e.step()
            };
            if let Err(err) = r {
                return err;
            }
        }
        panic!("the guard stops a step of dt = 5")
    })
    .unwrap()
}

#[test]
fn the_guard_names_the_same_fastest_particle_whether_a_step_is_observed_or_not() {
    // An unobserved step computes the velocities block by block of rows as their forces become
    // final, an observed one in one pass after all forces: the fastest particle (the first in
    // index order among equals) and its displacement must come out the same, also when it lies
    // beyond the first block.
    for alpha in [0.0, 1.0] {
        let s = scene(3000, alpha, 0.9, 1e-3, 5.0, 20);
        let (plain, observed) = (first_error(&s, false), first_error(&s, true));
        match (&plain, &observed) {
            (
                Error::Unstable {
                    step,
                    particle,
                    displacement,
                    ..
                },
                Error::Unstable {
                    step: step2,
                    particle: particle2,
                    displacement: d2,
                    ..
                },
            ) => {
                assert_eq!((step, particle), (step2, particle2), "alpha {alpha}");
                assert_eq!(displacement.to_bits(), d2.to_bits(), "alpha {alpha}");
                assert!(
                    *particle >= shearsim_core::parallel::VELOCITY_BLOCK,
                    "alpha {alpha}: the scene's fastest particle ({particle}) should lie past the \
                     first block of rows"
                );
            }
            _ => panic!("alpha {alpha}: {plain} / {observed}"),
        }
    }
}

#[test]
fn the_overlap_limit_stops_a_run_with_the_pair_named() {
    let mut s = scene(256, 1.0, 0.9, 1e-3, 0.02, 100);
    s.run.max_overlap = Some(0.3);
    let r = survives(&s, "max_overlap = 0.3").expect("a random start overlaps more than 0.3");
    match r {
        Error::Overlap { overlap, limit, .. } => assert!(overlap > limit && limit == 0.3),
        other => panic!("{other}"),
    }
}

/// Hand-made configurations: all parallel, coincident centres, a particle on the boundary.
fn special<K: PairKernel>(
    kernel: K,
    alpha: f64,
    place: impl Fn(&mut shearsim_core::state::ColumnsMut<'_>, f64),
) {
    let n = 64;
    let d: Vec<f64> = (0..n).map(|i| if i % 2 == 1 { 1.4 } else { 1.0 }).collect();
    let l = shearsim_core::init::box_length(0.8, alpha, &d).unwrap();
    let mut o = Owned::new::<Heun>(l, alpha, &d);
    let params = Params {
        dt: 0.02,
        gdot: 1e-3,
        skin: 0.3,
        cell_size: 0.0,
    };
    let mut sim = o.sim::<_, Heun>(kernel, &params);
    sim.place_random(5).unwrap();
    place(sim.columns_mut(), l);
    for _ in 0..500 {
        let s = sim.step_observed().unwrap();
        assert!(s.stats.energy.is_finite());
    }
    assert!(sim
        .columns()
        .in_order()
        .iter()
        .all(|c| c.iter().all(|v| v.is_finite())));
}

#[test]
fn all_parallel_coincident_and_on_the_boundary() {
    for alpha in [0.001, 1.0] {
        let k = Spherocylinder::new(alpha);
        special(k, alpha, |c, _| {
            c.ux.fill(1.0);
            c.uy.fill(0.0);
        });
        special(k, alpha, |c, _| {
            (c.x[1], c.y[1], c.ux[1], c.uy[1]) = (c.x[0], c.y[0], c.ux[0], c.uy[0]);
            (c.x[3], c.y[3]) = (c.x[2], c.y[2]);
        });
        special(k, alpha, |c, l| {
            c.y[0] = -0.5 * l;
            c.y[1] = -0.5 * l;
            c.x[1] = c.x[0] + 0.3;
        });
    }
    special(Disk, 0.0, |c, _| (c.x[1], c.y[1]) = (c.x[0], c.y[0]));
}

#[test]
fn disks_have_exactly_zero_torque_and_rotate_at_half_the_shear_rate() {
    let s = scene(256, 0.0, 0.88, 1e-3, 0.02, 10);
    let mut bufs = Buffers::for_scene(&s).unwrap();
    with_engine(&s, &mut bufs, Start::Fresh, |e| {
        for _ in 0..50 {
            let sample = e.step_observed().unwrap();
            assert!(sample.stats.contacts > 0);
            // The sum of N equal host rates, divided by N and gdot: 1/2 up to N rounding steps.
            assert!(
                (sample.omega - 0.5).abs() <= 256.0 * f64::EPSILON,
                "{}",
                sample.omega
            );
        }
    })
    .unwrap();
    let d: Vec<f64> = (0..64)
        .map(|i| if i % 2 == 1 { 1.4 } else { 1.0 })
        .collect();
    let l = shearsim_core::init::box_length(0.9, 0.0, &d).unwrap();
    let mut o = Owned::new::<Heun>(l, 0.0, &d);
    let mut sim = o.sim::<_, Heun>(
        Disk,
        &Params {
            dt: 0.02,
            gdot: 1e-3,
            skin: 0.3,
            cell_size: 0.0,
        },
    );
    sim.place_random(2).unwrap();
    let f = sim.forces().unwrap();
    assert!(f.stats.contacts > 0);
    assert!(
        f.tau.iter().all(|&t| t == 0.0),
        "disks feel no torque at all"
    );
}
