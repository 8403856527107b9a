//! The rods' pair loop in lanes (`SpherocylinderLanes`, which `shearsim` uses from N = 2048 on)
//! gives the bits of the branchy loop of `Spherocylinder`: over a dense sheared run from the
//! random start (deep overlaps, crossing-free placement, parallel and crossing-close pairs), with
//! Euler and Heun, listed by centres and by spines, on one and two threads, with and without
//! sifting out the pairs beyond the reach first (`in_lanes(sift)`; `shearsim` sifts a list by
//! centres). The lane kernel's own test (core/src/contact.rs) compares single pair evaluations
//! bit for bit.

use shearsim::threads::{Pool, Threads};
use shearsim_core::contact::{PairKernel, Spherocylinder};
use shearsim_core::sim::{Euler, Heun, Params, Scheme};
use shearsim_tests::Owned;

/// The state hash every 100 steps of 600 from the random start.
fn hashes<K: PairKernel, S: Scheme>(
    kernel: K,
    alpha: f64,
    spines: bool,
    threads: usize,
) -> Vec<u64> {
    let n = 1200;
    let diameters: Vec<f64> = (0..n).map(|i| if i % 2 == 0 { 1.0 } else { 1.4 }).collect();
    // phi = 0.84.
    let area: f64 = diameters
        .iter()
        .map(|d| (0.25 * std::f64::consts::PI + alpha) * d * d)
        .sum();
    let mut o = Owned::new::<S>((area / 0.84).sqrt(), alpha, &diameters);
    if spines {
        o.layout = o.layout.with_spine_list();
        o.scratch = vec![0.0; o.layout.scratch];
    }
    let params = Params {
        dt: 0.02,
        gdot: 1e-3,
        skin: 0.2,
        cell_size: 0.0,
    };
    let pool = Pool::new(Threads::new(threads).unwrap());
    let mut sim = o.sim::<K, S>(kernel, &params);
    if threads > 1 {
        sim.set_parallel(&pool).unwrap();
    }
    sim.place_random(9).unwrap();
    (0..6)
        .map(|_| {
            for _ in 0..100 {
                sim.step().unwrap();
            }
            sim.state_hash()
        })
        .collect()
}

#[test]
fn the_lane_loop_gives_the_bits_of_the_branchy_loop() {
    for alpha in [0.001, 1.0] {
        let rods = Spherocylinder::new(alpha);
        for spines in [false, true] {
            for threads in [1, 2] {
                let euler = hashes::<_, Euler>(rods, alpha, spines, threads);
                let heun = hashes::<_, Heun>(rods, alpha, spines, threads);
                for sift in [false, true] {
                    let case = format!(
                        "alpha {alpha}, by spines {spines}, {threads} threads, sift {sift}"
                    );
                    let lanes = rods.in_lanes(sift);
                    assert_eq!(
                        euler,
                        hashes::<_, Euler>(lanes, alpha, spines, threads),
                        "Euler, {case}"
                    );
                    assert_eq!(
                        heun,
                        hashes::<_, Heun>(lanes, alpha, spines, threads),
                        "Heun, {case}"
                    );
                }
            }
        }
    }
}
