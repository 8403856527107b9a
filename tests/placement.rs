//! Initial configurations (MODEL.md, hazard 1): random centres and orientations from the seed,
//! no spine crossing another, deterministic; and the compression protocol for targets too dense
//! to draw directly.

use shearsim_core::contact::Spherocylinder;
use shearsim_core::init;
use shearsim_core::sim::{Euler, Params};
use shearsim_tests::Owned;

fn buffers(n: usize, alpha: f64, phi: f64) -> (Owned, f64) {
    let mut d = vec![0.0; n];
    init::diameters(init::Composition::Alternating, 1.4, &mut d).unwrap();
    let l = init::box_length(phi, alpha, &d).unwrap();
    (Owned::new::<Euler>(l, alpha, &d), l)
}

const PARAMS: Params = Params {
    dt: 0.02,
    gdot: 0.0,
    skin: 0.3,
    cell_size: 0.0,
};

#[test]
fn random_placement_has_no_crossed_spines_and_is_reproducible() {
    let alpha = 4.0;
    let mut hashes = Vec::new();
    for seed in [7, 7, 8] {
        let (mut o, l) = buffers(256, alpha, 0.9);
        let mut sim = o.sim::<_, Euler>(Spherocylinder::new(alpha), &PARAMS);
        let p = sim.place_random(seed).unwrap();
        assert_eq!(p.drawn_at_fraction, None);
        assert!(
            p.rounds > 0,
            "at alpha = 4, phi = 0.9 some spines cross at the first draw"
        );
        let s = sim.observe().unwrap();
        assert_eq!(s.stats.crossings, 0);
        assert!(
            s.stats.contacts > 0,
            "overlaps are allowed, as in the paper"
        );
        let c = sim.columns();
        for i in 0..256 {
            assert!(c.x[i].abs() <= 0.5 * l && c.y[i].abs() <= 0.5 * l);
            assert!((c.ux[i] * c.ux[i] + c.uy[i] * c.uy[i] - 1.0).abs() < 1e-15);
        }
        hashes.push(sim.state_hash());
    }
    assert_eq!(hashes[0], hashes[1], "same seed, same state");
    assert_ne!(hashes[0], hashes[2], "another seed, another state");
}

#[test]
fn compression_reaches_the_target_box_without_crossings() {
    let alpha = 2.0;
    let (mut o, l) = buffers(128, alpha, 0.85);
    let mut sim = o.sim::<_, Euler>(Spherocylinder::new(alpha), &PARAMS);
    let p = sim.place_compressed(3, 0.5).unwrap();
    assert_eq!(p.drawn_at_fraction, Some(0.5));
    assert!(p.relaxation_steps > 0);
    let h = *sim.header();
    assert_eq!((h.lx, h.ly), (l, l), "the box is exactly the target's");
    assert_eq!(
        (h.step, h.time, h.strain, h.le_offset),
        (0, 0.0, 0.0, 0.0),
        "the clock starts at zero"
    );
    assert!(sim.columns().angle.iter().all(|&a| a == 0.0));
    let s = sim.observe().unwrap();
    assert_eq!(s.stats.crossings, 0);
    assert!(
        sim.place_compressed(3, 1.5).is_err(),
        "a fraction above 1 is refused"
    );
}

/// The placements end in spatial order (row by row on the fixed 2 D_s grid), keeping the
/// 50:50 mixture, so that neighbours are close in memory.
#[test]
fn placements_are_numbered_in_spatial_order() {
    let (mut o, l) = buffers(2048, 0.001, 0.84);
    let mut sim = o.sim::<_, Euler>(Spherocylinder::new(0.001), &PARAMS);
    sim.place_random(3).unwrap();
    let cols = sim.columns();
    let cells = (l / shearsim_core::sim::SORT_CELL) as u64;
    let cell = |i: usize| {
        let ix = (((cols.x[i] + 0.5 * l) / l * cells as f64) as u64).min(cells - 1);
        let iy = (((cols.y[i] + 0.5 * l) / l * cells as f64) as u64).min(cells - 1);
        iy * cells + ix
    };
    assert!(
        (1..2048).all(|i| cell(i - 1) <= cell(i)),
        "not in grid order"
    );
    let big = cols.diameter.iter().filter(|&&d| d > 1.0).count();
    assert_eq!(big, 1024, "the mixture is kept");
}
