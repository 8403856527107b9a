//! The measured order of each integrator: the slope of the trajectory error against dt, on
//! stretches where the dynamics is smooth, is within 0.3 of the theoretical order (Euler 1,
//! Heun 2, RK4 4, linearly implicit Euler 1). On the isolated rods there are no contacts and the
//! implicit step is the explicit one; on the overlapping pair its contact linearisation is used.
//!
//! Two smooth stretches: (a) isolated rods (alpha = 4) in simple shear, where the orientation
//! follows Jeffery's smooth periodic orbit; (b) a pair of overlapping rods relaxing without flow
//! from a cap-side contact, whose overlap decays smoothly and never opens within the interval
//! (the contact force is linear in the overlap, so it decays exponentially). The reference is
//! RK4 at a step 16 times below the smallest of the ladder, whose own error is below the
//! smallest measured one by a factor 16^4 for RK4 and more for the others.

use shearsim_core::contact::Spherocylinder;
use shearsim_core::sim::{Euler, Heun, Implicit, Params, Rk4, Scheme};
use shearsim_tests::{isolated_rods, Owned};

/// Final (x, y, angle) of every particle after time `t` with step `dt`.
fn trajectory<S: Scheme>(
    setup: &dyn Fn() -> Owned,
    alpha: f64,
    gdot: f64,
    dt: f64,
    t: f64,
) -> Vec<f64> {
    let mut o = setup();
    let mut moved = Owned::new::<S>(o.header.lx, alpha, o.columns().diameter);
    moved.header = o.header;
    moved.arena.copy_from_slice(&o.arena);
    let params = Params {
        dt,
        gdot,
        skin: 0.3,
        cell_size: 0.0,
    };
    let mut sim = moved.sim::<_, S>(Spherocylinder::new(alpha), &params);
    let steps = (t / dt).round() as usize;
    for _ in 0..steps {
        sim.step().unwrap();
    }
    let c = sim.columns();
    c.x.iter()
        .chain(c.y.iter())
        .chain(c.angle.iter())
        .copied()
        .collect()
}

fn max_error(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Least-squares slope of log(error) against log(dt).
fn slope(dts: &[f64], errors: &[f64]) -> f64 {
    let xs: Vec<f64> = dts.iter().map(|d| d.ln()).collect();
    let ys: Vec<f64> = errors.iter().map(|e| e.ln()).collect();
    let n = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let sxy: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = xs.iter().map(|x| (x - mx) * (x - mx)).sum();
    sxy / sxx
}

fn measured_orders(
    setup: &dyn Fn() -> Owned,
    alpha: f64,
    gdot: f64,
    t: f64,
    dts: &[f64],
) -> [f64; 4] {
    let finest = dts.iter().copied().fold(f64::INFINITY, f64::min) / 16.0;
    let reference = trajectory::<Rk4>(setup, alpha, gdot, finest, t);
    let errs = |f: &dyn Fn(f64) -> Vec<f64>| -> Vec<f64> {
        dts.iter()
            .map(|&dt| max_error(&f(dt), &reference))
            .collect()
    };
    let e1 = errs(&|dt| trajectory::<Euler>(setup, alpha, gdot, dt, t));
    let e2 = errs(&|dt| trajectory::<Heun>(setup, alpha, gdot, dt, t));
    let e4 = errs(&|dt| trajectory::<Rk4>(setup, alpha, gdot, dt, t));
    let ei = errs(&|dt| trajectory::<Implicit>(setup, alpha, gdot, dt, t));
    eprintln!(
        "errors: euler {e1:?}\n        heun  {e2:?}\n        rk4   {e4:?}\n        implicit {ei:?}"
    );
    [
        slope(dts, &e1),
        slope(dts, &e2),
        slope(dts, &e4),
        slope(dts, &ei),
    ]
}

fn assert_orders(orders: [f64; 4], what: &str) {
    for (measured, theory, name) in [
        (orders[0], 1.0, "Euler"),
        (orders[1], 2.0, "Heun"),
        (orders[2], 4.0, "RK4"),
        (orders[3], 1.0, "linearly implicit Euler"),
    ] {
        assert!(
            (measured - theory).abs() <= 0.3,
            "{what}: {name} order {measured:.3}, theory {theory}"
        );
    }
}

#[test]
fn orders_on_isolated_rods_in_shear() {
    let alpha = 4.0;
    let setup = || isolated_rods::<Euler>(alpha, 3);
    // gdot dt from 0.02 to 0.16: errors well above rounding, well inside the asymptotic range.
    let orders = measured_orders(&setup, alpha, 0.2, 20.0, &[0.1, 0.2, 0.4, 0.8]);
    assert_orders(orders, "isolated rods");
}

#[test]
fn orders_on_a_relaxing_overlapping_pair() {
    let alpha = 1.0;
    let setup = || {
        let mut o = Owned::new::<Euler>(20.0, alpha, &[1.0, 1.4]);
        let c = o.columns();
        // Rod 1 (D = 1.4, spine 1.4) with its end pressed into the side of rod 0: overlap 0.3.
        (c.x[0], c.y[0]) = (0.0, 0.0);
        (c.ux[0], c.uy[0]) = (1.0, 0.0);
        let th: f64 = 1.2;
        (c.ux[1], c.uy[1]) = (th.cos(), th.sin());
        let end = 0.84; // r = 0.7 d, d = 1.2
        (c.x[1], c.y[1]) = (0.15 + 0.7 * th.cos(), end + 0.7 * th.sin());
        o
    };
    let orders = measured_orders(&setup, alpha, 0.0, 2.0, &[0.0125, 0.025, 0.05, 0.1]);
    assert_orders(orders, "relaxing pair");
}
