//! The linearly implicit Euler integrator: exact implicit Euler where its linearisation is exact,
//! and stable on stiff overlaps far past the explicit limit, where the explicit methods stop.

use shearsim::engine::{with_engine, Buffers, Engine, Start};
use shearsim::scene::Scene;
use shearsim::stability::lambda_max;
use shearsim_core::contact::Disk;
use shearsim_core::shape::Mobility;
use shearsim_core::sim::{Implicit, Params};
use shearsim_core::Error;
use shearsim_tests::Owned;

/// Two unit disks overlapping head on, without flow. The gap delta = d - r obeys
/// delta' = -lambda delta with lambda = 2 mu k_e / d^2 (the force is linear in r), and the contact
/// Hessian is exact on the line of centres, so the implicit step must be implicit Euler exactly:
/// delta_{n+1} = delta_n / (1 + lambda dt), monotone for any dt, where explicit Euler's factor
/// 1 - lambda dt flips the sign past dt = 2/lambda.
#[test]
fn a_head_on_disk_pair_follows_implicit_euler_exactly() {
    let mu = Mobility::new(0.0, 1.0).translational;
    let lambda = 2.0 * mu;
    for factor in [0.5, 10.0, 1000.0] {
        let dt = factor * 2.0 / lambda;
        let mut o = Owned::new::<Implicit>(20.0, 0.0, &[1.0, 1.0]);
        let c = o.columns();
        (c.x[0], c.x[1]) = (-0.4, 0.4);
        let params = Params {
            dt,
            gdot: 0.0,
            skin: 0.3,
            cell_size: 0.0,
        };
        let mut sim = o.sim::<_, Implicit>(Disk, &params);
        let mut gap = 1.0 - 0.8;
        for step in 0..30 {
            sim.step().unwrap();
            let before = gap;
            gap /= 1.0 + lambda * dt;
            let c = sim.columns();
            let r = c.x[1] - c.x[0];
            let measured = 1.0 - r;
            // The solve stops at a relative residual of 1e-10: the step's displacement is that
            // accurate. Rounding of r near 1 is 1e-16.
            assert!(
                (measured - gap).abs() <= 1e-10 * (before - gap) + 4e-16,
                "dt = {factor} x 2/lambda, step {step}: gap {measured:e}, implicit Euler {gap:e}"
            );
            assert_eq!(c.y[0], 0.0);
            assert_eq!(c.y[1], 0.0);
        }
    }
}

fn scene(alpha: f64, phi: f64, rate: f64, integrator: &str, dt: f64) -> Scene {
    let flow = if rate > 0.0 {
        format!("kind = \"simple_shear\"\nrate = {rate}")
    } else {
        "kind = \"none\"".to_string()
    };
    Scene::from_toml(&format!(
        "[particles]\nn = 256\nalpha = {alpha}\nphi = {phi}\n[flow]\n{flow}\n\
         [run]\nseed = 5\ndt = {dt}\nintegrator = \"{integrator}\"\nsteps = 100000\n"
    ))
    .unwrap()
}

/// A state relaxed from the random start of `s` by `steps` implicit steps at the scene's dt.
fn relaxed(s: &Scene, steps: u64) -> Buffers {
    let mut bufs = Buffers::for_scene(s).unwrap();
    with_engine(s, &mut bufs, Start::Fresh, |e| e.steps(steps))
        .unwrap()
        .unwrap();
    bufs
}

/// Explicit Euler's linear stability limit 2 / lambda_max at the state in `bufs`.
fn euler_limit(s: &Scene, bufs: &mut Buffers) -> f64 {
    let alpha = s.particles.alpha;
    with_engine(s, bufs, Start::AsIs, |e| {
        2.0 / lambda_max(e, alpha).unwrap()
    })
    .unwrap()
}

/// Continues the state in `held` with `s` for `steps` steps: the energies before and after and
/// the largest overlap after (and the state is left in `held`), or the error that stopped it.
fn continue_with(s: &Scene, held: &mut Buffers, steps: u64) -> Result<(f64, f64, f64), Error> {
    let mut bufs = Buffers::holding(s, held.header, &held.arena).unwrap();
    let r = with_engine(s, &mut bufs, Start::AsIs, |e: &mut dyn Engine| {
        let first = e.observe()?.stats.energy;
        e.steps(steps)?;
        let last = e.observe()?;
        Ok((first, last.stats.energy, last.stats.max_overlap))
    })
    .unwrap();
    if r.is_ok() {
        held.header = bufs.header;
        held.arena.copy_from_slice(&bufs.arena);
    }
    r
}

/// phi = 0.95 from a random start, relaxed by 100 implicit steps at dt = 0.02 (the huge initial
/// overlaps move particles by more than the skin at larger steps, and the guard stops that with
/// its reason, tested below). From there, at 10 and then 100 times explicit Euler's linear limit,
/// explicit Euler is stopped by the stability guard while the implicit step runs on with finite,
/// bounded energy and overlaps, in slow shear (disks and rods) and without it (disks).
#[test]
fn dense_packings_run_stably_far_past_the_explicit_limit() {
    // Rods of alpha = 1 at phi = 0.95 keep rotating at 0.15 rad per unit time long after the
    // start (a soft collective motion, not a stiff mode): a step of 10 times the explicit limit
    // turns them by a radian, so their steps move by more than the skin whatever the method. The
    // paper's near-disk rods (alpha = 0.001) carry the torque terms without that motion.
    for (alpha, rates) in [
        (0.0, [0.0, 1e-5].as_slice()),
        (0.001, [0.0, 1e-5].as_slice()),
    ] {
        for &rate in rates {
            let what = format!("alpha = {alpha}, gdot = {rate}");
            let start = scene(alpha, 0.95, rate, "implicit", 0.02);
            let mut held = relaxed(&start, 100);
            let limit = euler_limit(&start, &mut held);
            for factor in [1.0, 10.0, 100.0] {
                let dt = factor * limit;
                let mut copy = Buffers::holding(&start, held.header, &held.arena).unwrap();
                let explicit =
                    continue_with(&scene(alpha, 0.95, rate, "euler", dt), &mut copy, 200);
                assert!(
                    factor == 1.0 || matches!(explicit, Err(Error::Unstable { .. })),
                    "{what}: explicit Euler at {factor} x its limit {limit:.4} gave {explicit:?}"
                );
                let (e0, e1, overlap) =
                    continue_with(&scene(alpha, 0.95, rate, "implicit", dt), &mut held, 200)
                        .unwrap_or_else(|e| panic!("{what}: implicit at dt = {dt:.3}: {e}"));
                eprintln!(
                    "{what}: dt {dt:.3} ({factor} x limit): energy {e0:.4e} -> {e1:.4e}, \
                     max overlap {overlap:.3}"
                );
                assert!(e1.is_finite(), "{what}: energy {e0} -> {e1}");
                if rate == 0.0 {
                    // Relaxation: the energy can only go down.
                    assert!(e1 <= e0, "{what}: energy {e0} -> {e1}");
                }
                assert!(overlap < 0.5, "{what}: overlap {overlap}");
            }
        }
    }
}

/// The huge overlaps of a random dense start at a large step: the implicit step would move
/// particles by more than the skin, and the guard stops it with the particle and the distance.
#[test]
fn a_random_dense_start_at_a_large_step_is_stopped_by_the_guard() {
    let s = scene(1.0, 0.95, 1e-3, "implicit", 2.0);
    let mut bufs = Buffers::for_scene(&s).unwrap();
    let r = with_engine(&s, &mut bufs, Start::Fresh, |e| e.steps(10)).unwrap();
    match r {
        Err(
            e @ Error::Unstable {
                displacement,
                limit,
                ..
            },
        ) => {
            assert!(displacement > limit && limit == 0.3, "{e}");
            assert!(e.to_string().contains("lower run.dt"), "{e}");
        }
        other => panic!("expected the guard to stop the step, got {other:?}"),
    }
}

/// Without flow, the implicit step's fixed points are force balance, the same as every method's:
/// a jammed packing relaxed implicitly at ten times the explicit limit reaches it.
#[test]
fn implicit_relaxation_reaches_force_balance() {
    let start = scene(0.0, 0.90, 0.0, "implicit", 0.02);
    let mut held = relaxed(&start, 100);
    let limit = euler_limit(&start, &mut held);
    continue_with(&scene(0.0, 0.90, 0.0, "implicit", limit), &mut held, 300).unwrap();
    let s = scene(0.0, 0.90, 0.0, "implicit", 10.0 * limit);
    continue_with(&s, &mut held, 3000).unwrap();
    let mut bufs = Buffers::holding(&s, held.header, &held.arena).unwrap();
    let force = with_engine(&s, &mut bufs, Start::AsIs, |e: &mut dyn Engine| {
        let n = e.header().n as usize;
        let (mut fx, mut fy, mut tau) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        e.forces_into(&mut fx, &mut fy, &mut tau).unwrap();
        fx.iter().chain(&fy).fold(0.0f64, |m, f| m.max(f.abs()))
    })
    .unwrap();
    // Typical contact forces at this density are 1e-2 (overlaps of order 1e-2 at k_e = 1).
    assert!(force < 1e-9, "largest residual force {force:e}");
}
