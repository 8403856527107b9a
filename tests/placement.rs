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
