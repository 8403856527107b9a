//! An isolated particle in simple shear against the exact solution of MODEL.md section 2:
//! half-turn period T = 2 pi / (gdot sqrt(1 - beta^2)), so -<dth/dt>/gdot = sqrt(1 - beta^2)/2,
//! and the stationary ensemble has S2 = (1 - sqrt(1 - beta^2)) / beta with director th2 = 0.
//!
//! Accuracy budget for the 1e-3 relative tolerance: Heun's global error is O((gdot dt)^2) relative,
//! here (1e-3)^2 = 1e-6; crossing times are interpolated linearly within a step (error
//! O((gdot dt)^2) of a step); the S2 window is a whole number of periods up to one step, an error of
//! at most dt / T < 1e-4 of the oscillation amplitude. All far below 1e-3.

use shearsim_core::contact::Spherocylinder;
use shearsim_core::observe::Nematic;
use shearsim_core::shape;
use shearsim_core::sim::{Heun, Params};
use shearsim_tests::Owned;

const GDOT: f64 = 0.05;
const DT: f64 = 0.02;

/// Particles on a square grid, spaced so that no two can ever touch, with orientations evenly
/// spread over [0, pi).
fn isolated(alpha: f64, side: usize) -> Owned {
    let n = side * side;
    let spacing = 2.0 * (1.0 + alpha) * 1.4 + 1.0;
    let l = spacing * side as f64;
    let diameters: Vec<f64> = (0..n).map(|i| if i % 2 == 1 { 1.4 } else { 1.0 }).collect();
    let mut o = Owned::new::<Heun>(l, alpha, &diameters);
    let c = o.columns();
    for i in 0..n {
        c.x[i] = -0.5 * l + spacing * ((i % side) as f64 + 0.5);
        c.y[i] = -0.5 * l + spacing * ((i / side) as f64 + 0.5);
        let th = std::f64::consts::PI * (i as f64 + 0.25) / n as f64;
        c.ux[i] = th.cos();
        c.uy[i] = th.sin();
    }
    o
}

fn params() -> Params {
    Params {
        dt: DT,
        gdot: GDOT,
        skin: 0.3,
        cell_size: 0.0,
    }
}

#[test]
fn rotation_rate_matches_the_exact_period() {
    for alpha in [0.25, 1.0, 4.0] {
        let beta = shape::beta(alpha);
        let exact = 0.5 * (1.0 - beta * beta).sqrt();
        let mut o = isolated(alpha, 2);
        let mut sim = o.sim::<_, Heun>(Spherocylinder::new(alpha), &params());
        // Time at which particle 0's accumulated angle first reaches -3 pi (three half turns).
        let target = -3.0 * std::f64::consts::PI;
        let (mut t_prev, mut a_prev) = (0.0, 0.0);
        let crossing = loop {
            sim.step().unwrap();
            let (t, a) = (sim.header().time, sim.columns().angle[0]);
            if a <= target {
                break t_prev + (t - t_prev) * (a_prev - target) / (a_prev - a);
            }
            (t_prev, a_prev) = (t, a);
        };
        let measured = 3.0 * std::f64::consts::PI / (GDOT * crossing);
        let rel = (measured - exact).abs() / exact;
        eprintln!("alpha {alpha}: rotation {measured} exact {exact} rel {rel:e}");
        assert!(
            rel < 1e-3,
            "alpha {alpha}: -<dth/dt>/gdot = {measured}, exact {exact}, rel {rel:e}"
        );
    }
}

#[test]
fn ensemble_order_matches_the_stationary_distribution() {
    for alpha in [0.25, 1.0, 4.0] {
        let beta = shape::beta(alpha);
        let root = (1.0 - beta * beta).sqrt();
        let exact = (1.0 - root) / beta;
        let period = 2.0 * std::f64::consts::PI / (GDOT * root);
        let steps = (2.0 * period / DT).round() as usize;
        let mut o = isolated(alpha, 8);
        let mut sim = o.sim::<_, Heun>(Spherocylinder::new(alpha), &params());
        let (mut c, mut s) = (0.0, 0.0);
        for _ in 0..steps {
            let q = Nematic::of(&sim.columns());
            c += q.c;
            s += q.s;
            sim.step().unwrap();
        }
        let avg = Nematic {
            c: c / steps as f64,
            s: s / steps as f64,
        };
        let rel = (avg.order() - exact).abs() / exact;
        eprintln!(
            "alpha {alpha}: S2 {} exact {exact} rel {rel:e} th2 {}",
            avg.order(),
            avg.director()
        );
        assert!(
            rel < 1e-3,
            "alpha {alpha}: S2 = {}, exact {exact}, rel {rel:e}",
            avg.order()
        );
        // th2 = 0: the tolerance is the same relative accuracy applied to the angle's scale.
        assert!(
            avg.director().abs() < 1e-3,
            "alpha {alpha}: th2 = {}",
            avg.director()
        );
    }
}
