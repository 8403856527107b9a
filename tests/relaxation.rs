//! Relaxation at gdot = 0 of an overlapping random packing with forward Euler at a small time
//! step: gradient descent on the elastic energy.
//!
//! Disks: the energy is continuously differentiable with a Lipschitz gradient, so below the
//! stability limit it never increases. The only slack is the rounding of the energy sum itself:
//! N_contacts * eps relative, doubled for the two sums compared.
//!
//! Spherocylinders: the energy is smooth everywhere except where two overlapping spines are
//! exactly parallel (the closest points jump from one end of the overlap to the other: MODEL.md,
//! hazard 2). There it has a V-shaped kink, and an explicit step that crosses the kink can land
//! higher than it started. So the assertion is: the energy rises only in steps across which some
//! overlapping pair passes through exact parallel alignment (u_i x u_j changes sign). Away from
//! such steps it never increases.

use shearsim_core::contact::{Contact, Disk, PairKernel, Spherocylinder};
use shearsim_core::init;
use shearsim_core::observe::PairObserver;
use shearsim_core::sim::{Euler, Params};
use shearsim_tests::Owned;

/// Collects the energy and the overlapping pairs of the configuration a step starts from.
#[derive(Default)]
struct Pairs {
    energy: f64,
    pairs: Vec<(usize, usize)>,
}

impl PairObserver for Pairs {
    const ACTIVE: bool = true;
    fn contact(&mut self, pair: &shearsim_core::observe::Pair, c: &Contact) {
        let (i, j) = (pair.i, pair.j);
        self.energy += c.energy();
        self.pairs.push((i, j));
    }
}

/// What one step saw: energy and overlapping pairs at its start, orientations before and after.
struct StepRecord {
    energy: f64,
    pairs: Vec<(usize, usize)>,
    before: Vec<(f64, f64)>,
    after: Vec<(f64, f64)>,
}

struct Outcome {
    first: f64,
    last: f64,
    rises: usize,
    rises_at_kinks: usize,
}

fn relax<K: PairKernel>(kernel: K, alpha: f64, phi: f64, dt: f64, steps: usize) -> Outcome {
    let n = 256;
    let mut d = vec![0.0; n];
    init::diameters(init::Composition::Alternating, 1.4, &mut d).unwrap();
    let l = init::box_length(phi, alpha, &d).unwrap();
    let mut o = Owned::new::<Euler>(l, alpha, &d);
    let params = Params {
        dt,
        gdot: 0.0,
        skin: 0.3,
        cell_size: 0.0,
    };
    let mut sim = o.sim::<_, Euler>(kernel, &params);
    sim.place_random(42).unwrap();
    let orientations = |s: &shearsim_core::sim::Sim<K, Euler>| -> Vec<(f64, f64)> {
        let c = s.columns();
        c.ux.iter().zip(c.uy).map(|(&a, &b)| (a, b)).collect()
    };
    let mut prev: Option<StepRecord> = None;
    let (mut first, mut rises, mut at_kinks) = (f64::NAN, 0, 0);
    let mut last = f64::NAN;
    for k in 0..steps {
        let before = orientations(&sim);
        let mut obs = Pairs::default();
        sim.step_with(&mut obs).unwrap();
        let after = orientations(&sim);
        if k == 0 {
            first = obs.energy;
        }
        if let Some(StepRecord {
            energy: e_prev,
            pairs,
            before: u0,
            after: u1,
        }) = &prev
        {
            let slack = 2.0 * pairs.len().max(1) as f64 * f64::EPSILON * e_prev;
            if obs.energy > e_prev + slack {
                rises += 1;
                let cross =
                    |u: &[(f64, f64)], i: usize, j: usize| u[i].0 * u[j].1 - u[i].1 * u[j].0;
                let through_parallel = pairs
                    .iter()
                    .any(|&(i, j)| cross(u0, i, j).signum() != cross(u1, i, j).signum());
                assert!(
                    through_parallel,
                    "alpha {alpha}: energy rose at step {k} ({e_prev:e} -> {:e}) with no pair passing parallel",
                    obs.energy
                );
                at_kinks += 1;
            }
        }
        last = obs.energy;
        prev = Some(StepRecord {
            energy: obs.energy,
            pairs: obs.pairs,
            before,
            after,
        });
    }
    Outcome {
        first,
        last,
        rises,
        rises_at_kinks: at_kinks,
    }
}

#[test]
fn energy_never_increases_for_disks() {
    let r = relax(Disk, 0.0, 0.88, 0.01, 3000);
    assert_eq!(r.rises, 0);
    assert!(
        r.last < 0.5 * r.first,
        "relaxation made progress: {:e} -> {:e}",
        r.first,
        r.last
    );
}

#[test]
fn energy_rises_only_across_the_parallel_kink_for_spherocylinders() {
    for alpha in [0.25, 1.0] {
        let r = relax(Spherocylinder::new(alpha), alpha, 0.88, 0.01, 3000);
        assert_eq!(r.rises, r.rises_at_kinks);
        assert!(
            r.last < 0.7 * r.first,
            "alpha {alpha}: relaxation made progress: {:e} -> {:e}",
            r.first,
            r.last
        );
        eprintln!(
            "alpha {alpha}: {} rises, all across the parallel kink; E {:e} -> {:e}",
            r.rises, r.first, r.last
        );
    }
}
