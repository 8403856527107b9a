//! The adaptive Bogacki-Shampine 3(2) integrator: its global error is proportional to the
//! tolerance on a smooth problem; a far too large first step is rejected and shrunk instead of
//! stopping the run; accepted and rejected steps are reproducible bit for bit.
//!
//! Proportionality: the step is chosen so that the second-order error estimate, ~ h^3, equals
//! the tolerance; the third-order solution that is kept then errs by ~ h^4 ~ tol^(4/3) per step
//! over ~ tol^(-1/3) steps, so the global error goes as tol^1. The test asks for a slope within
//! 0.3 of 1.

use shearsim::engine::{with_engine, Buffers, Start};
use shearsim::scene::Scene;
use shearsim_core::contact::Spherocylinder;
use shearsim_core::sim::{Bs23, Params, Rk4};
use shearsim_tests::{isolated_rods, Owned};

fn isolated(alpha: f64) -> Owned {
    isolated_rods::<Bs23>(alpha, 3)
}

/// Accumulated angles at time `t`, with the adaptive scheme at `tol` (and the step count).
fn adaptive_angles(tol: f64, t: f64) -> (Vec<f64>, u64, u64) {
    let alpha = 4.0;
    let mut o = isolated(alpha);
    let params = Params {
        dt: 0.1,
        gdot: 0.2,
        skin: 0.3,
        cell_size: 0.0,
    };
    let mut sim = o.sim::<_, Bs23>(Spherocylinder::new(alpha), &params);
    sim.set_adaptive(tol, 5.0).unwrap();
    sim.set_time_limit(t);
    while sim.header().time < t {
        sim.step().unwrap();
    }
    assert_eq!(sim.header().time, t, "the time limit is met exactly");
    (
        sim.columns().angle.to_vec(),
        sim.header().step,
        sim.header().rejected,
    )
}

fn reference_angles(t: f64) -> Vec<f64> {
    let alpha = 4.0;
    let src = isolated(alpha);
    let mut o = Owned::new::<Rk4>(src.header.lx, alpha, &src.arena[5 * 9..]);
    o.header = src.header;
    o.arena.copy_from_slice(&src.arena);
    let dt = 0.005;
    let mut sim = o.sim::<_, Rk4>(
        Spherocylinder::new(alpha),
        &Params {
            dt,
            gdot: 0.2,
            skin: 0.3,
            cell_size: 0.0,
        },
    );
    for _ in 0..(t / dt).round() as usize {
        sim.step().unwrap();
    }
    sim.columns().angle.to_vec()
}

#[test]
fn global_error_is_proportional_to_the_tolerance() {
    let t = 20.0;
    let reference = reference_angles(t);
    let tols = [1e-5, 1e-6, 1e-7, 1e-8];
    let mut errors = Vec::new();
    for &tol in &tols {
        let (angles, steps, _) = adaptive_angles(tol, t);
        let err = angles
            .iter()
            .zip(&reference)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        eprintln!("tol {tol:e}: {steps} steps, error {err:e}");
        errors.push(err);
    }
    let xs: Vec<f64> = tols.iter().map(|t| t.ln()).collect();
    let ys: Vec<f64> = errors.iter().map(|e| e.ln()).collect();
    let (mx, my) = (xs.iter().sum::<f64>() / 4.0, ys.iter().sum::<f64>() / 4.0);
    let slope = xs
        .iter()
        .zip(&ys)
        .map(|(x, y)| (x - mx) * (y - my))
        .sum::<f64>()
        / xs.iter().map(|x| (x - mx) * (x - mx)).sum::<f64>();
    assert!(
        (slope - 1.0).abs() <= 0.3,
        "error against tolerance slope {slope:.3}"
    );
}

fn dense(dt: f64) -> Scene {
    Scene::from_toml(&format!(
        "[particles]\nn = 256\nalpha = 1.0\nphi = 0.9\n[flow]\nkind = \"simple_shear\"\nrate = 1e-3\n\
         [run]\nseed = 4\ndt = {dt}\nintegrator = \"bs23\"\ntolerance = 1e-4\nsteps = 300\n"
    ))
    .unwrap()
}

/// (final hash, accepted steps, rejected steps, time reached).
fn run(s: &Scene) -> (u64, u64, u64, f64) {
    let mut bufs = Buffers::for_scene(s).unwrap();
    with_engine(s, &mut bufs, Start::Fresh, |e| {
        e.steps(s.total_steps()).unwrap();
        let h = *e.header();
        (e.state_hash(), h.step, h.rejected, h.time)
    })
    .unwrap()
}

#[test]
fn a_far_too_large_step_is_rejected_and_shrunk_and_runs_reproduce() {
    // dt = 5 trips the stability guard at once: the adaptive scheme shrinks instead of stopping.
    let (hash, steps, rejected, time) = run(&dense(5.0));
    assert_eq!(steps, 300);
    assert!(rejected > 0, "the first attempts were rejected");
    assert!(time > 0.0 && time.is_finite());
    let again = run(&dense(5.0));
    assert_eq!(
        again,
        (hash, steps, rejected, time),
        "accepted and rejected steps reproduce"
    );
}
