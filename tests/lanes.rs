//! The rods' loops that only add forces give the bits of the plain branchy loop: the two-stage
//! loop of `Spherocylinder` (geometry of the listed pairs into a batch of touching pairs, then
//! their square roots and divisions) and the lane loop of `SpherocylinderLanes` (which `shearsim`
//! uses from N = 2048 on), with and without sifting out the pairs beyond the reach first
//! (`in_lanes(sift)`; `shearsim` sifts a list by centres). Over a dense sheared run from the
//! random start (deep overlaps, crossing-free placement, parallel and crossing-close pairs), with
//! Euler and Heun, listed by centres and by spines, on one and two threads. And the lane loop,
//! in both copies, stops at the plain loop's pair when one overlaps beyond the limit. The lane
//! kernel's own test (core/src/contact.rs) compares single pair evaluations bit for bit.

use glam::DVec2;
use shearsim::threads::{Pool, Threads};
use shearsim_core::contact::{Contact, PairKernel, Spherocylinder};
use shearsim_core::sim::{Euler, Heun, Scheme};
use shearsim_tests::{has_avx2, sheared, use_avx2, Owned};

/// The rods with the plain loop: one pair at a time, its contact at once (not staged).
#[derive(Clone, Copy)]
struct OneStage(Spherocylinder);

impl PairKernel for OneStage {
    const TORQUES: bool = true;
    fn reach(&self, di: f64, dj: f64) -> f64 {
        self.0.reach(di, dj)
    }
    fn contact(&self, dr: DVec2, ui: DVec2, uj: DVec2, di: f64, dj: f64) -> Option<Contact> {
        self.0.contact(dr, ui, uj, di, dj)
    }
}

/// The state hash every 100 steps of 600 from the random start.
fn hashes<K: PairKernel, S: Scheme>(
    kernel: K,
    alpha: f64,
    spines: bool,
    threads: usize,
) -> Vec<u64> {
    let mut o = Owned::bidisperse::<S>(1200, alpha, 0.84, |l| {
        if spines {
            l.with_spine_list()
        } else {
            l
        }
    });
    let pool = Pool::new(Threads::new(threads).unwrap());
    let mut sim = o.sim::<K, S>(kernel, &sheared(0.2));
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

/// Euler's and Heun's hashes with `kernel` against the plain loop's (`plain`), named `what`.
fn same_as<K: PairKernel>(
    plain: &[Vec<u64>; 2],
    kernel: K,
    alpha: f64,
    spines: bool,
    threads: usize,
    what: &str,
) {
    let case = format!("alpha {alpha}, by spines {spines}, {threads} threads, {what}");
    assert_eq!(
        plain[0],
        hashes::<_, Euler>(kernel, alpha, spines, threads),
        "Euler, {case}"
    );
    assert_eq!(
        plain[1],
        hashes::<_, Heun>(kernel, alpha, spines, threads),
        "Heun, {case}"
    );
}

#[test]
fn the_staged_and_lane_loops_give_the_bits_of_the_plain_loop() {
    for alpha in [0.001, 1.0] {
        let rods = Spherocylinder::new(alpha);
        for spines in [false, true] {
            for threads in [1, 2] {
                let plain = [
                    hashes::<_, Euler>(OneStage(rods), alpha, spines, threads),
                    hashes::<_, Heun>(OneStage(rods), alpha, spines, threads),
                ];
                same_as(&plain, rods, alpha, spines, threads, "two stages");
                for sift in [false, true] {
                    let what = format!("lanes, sift {sift}");
                    same_as(&plain, rods.in_lanes(sift), alpha, spines, threads, &what);
                }
            }
        }
    }
}

/// The error of the first step that violates the overlap limit `limit` (the random start does)
/// with `kernel`, in the AVX2 copy where `avx2`, the limit set after `free` steps without.
fn first_stop<K: PairKernel>(
    kernel: K,
    alpha: f64,
    (free, limit): (usize, f64),
    avx2: bool,
) -> String {
    let mut o = Owned::bidisperse::<Euler>(1200, alpha, 0.84, |l| l);
    let mut sim = o.sim::<K, Euler>(kernel, &sheared(0.2));
    use_avx2(&mut sim, avx2);
    sim.place_random(9).unwrap();
    for _ in 0..free {
        sim.step().unwrap();
    }
    sim.set_overlap_limit(limit).unwrap();
    let stop = (0..50).find_map(|_| sim.step().err());
    format!("{stop:?}")
}

#[test]
fn the_lane_loop_stops_where_the_plain_loop_stops() {
    let avx2 = has_avx2();
    if !avx2 {
        eprintln!("SKIPPED (the AVX2 cases only): this processor does not run AVX2");
    }
    // Limits (set after some free steps) that stop at the list's first pair (0, 1), and at
    // pairs further into a batch: (6, 8) for alpha = 0.001, (22, 25) and (412, 459) for 1.
    for (alpha, limit) in [
        (0.001, (0, 0.05)),
        (0.001, (0, 0.6)),
        (0.001, (20, 0.3)),
        (1.0, (0, 0.05)),
        (1.0, (20, 0.8)),
        (1.0, (0, 0.995)),
    ] {
        let rods = Spherocylinder::new(alpha);
        let plain = first_stop(OneStage(rods), alpha, limit, false);
        assert!(plain.contains("Overlap"), "alpha {alpha}: {plain}");
        for sift in [false, true] {
            for copy in [false, true] {
                if copy && !avx2 {
                    continue;
                }
                let lanes = first_stop(rods.in_lanes(sift), alpha, limit, copy);
                let what = format!("alpha {alpha}, limit {limit:?}, sift {sift}, AVX2 {copy}");
                assert_eq!(lanes, plain, "{what}");
            }
        }
    }
}
