//! Lees-Edwards boundaries: a pair across the sheared boundary gets the same force, torques and
//! energy as the same pair placed inside the box, for image offsets across the whole range
//! [-1/2, 1/2) including the ends where the offset wraps.
//!
//! Tolerance: the two placements differ only in how the separation is formed (one extra
//! subtraction of L and of offset L, exact to rounding of coordinates of size L = 20), so forces
//! agree to a few ulps of L: 1e-12.

use shearsim_core::contact::Spherocylinder;
use shearsim_core::sim::{Euler, Params};
use shearsim_tests::Owned;

const L: f64 = 20.0;

/// Forces, torques and energy of particles 0 and 1 placed at the given points.
fn pair(offset: f64, p0: (f64, f64), p1: (f64, f64), th: (f64, f64)) -> ([f64; 6], f64, u64) {
    let alpha = 1.0;
    let mut o = Owned::new::<Euler>(L, alpha, &[1.0, 1.4]);
    o.header.le_offset = offset;
    o.header.strain = offset;
    let c = o.columns();
    (c.x[0], c.y[0], c.x[1], c.y[1]) = (p0.0, p0.1, p1.0, p1.1);
    (c.ux[0], c.uy[0]) = (th.0.cos(), th.0.sin());
    (c.ux[1], c.uy[1]) = (th.1.cos(), th.1.sin());
    let params = Params {
        dt: 0.01,
        gdot: 1e-3,
        skin: 0.3,
        cell_size: 0.0,
    };
    let mut sim = o.sim::<_, Euler>(Spherocylinder::new(alpha), &params);
    let f = sim.forces().unwrap();
    let (fx, fy, tau, stats) = (f.fx, f.fy, f.tau, f.stats);
    (
        [fx[0], fy[0], tau[0], fx[1], fy[1], tau[1]],
        stats.energy,
        stats.contacts,
    )
}

fn wrap_x(x: f64) -> f64 {
    x - L * ((x + 0.5 * L) / L).floor()
}

#[test]
fn a_pair_across_the_sheared_boundary_feels_what_it_feels_inside() {
    let separations = [(0.7, 0.9), (-1.1, 0.6), (0.2, 1.3), (1.5, 0.35)];
    let angles = [(0.3, 1.9), (2.5, 2.6), (-0.4, 0.9), (1.2, -2.0)];
    let mut overlapping = 0;
    for &offset in &[0.0, 0.1, 0.3, 0.499_999, -0.5, -0.2, -0.45] {
        for (&(dx, dy), &th) in separations.iter().zip(&angles) {
            for &x0 in &[-9.7, 0.4, 9.5] {
                // Particle 1 above particle 0 (first), then particle 0 above particle 1, so that
                // both directions of the boundary crossing are exercised in the pair loop.
                for upper in [1usize, 0] {
                    let below = (x0, -dy / 2.0);
                    let above = (wrap_x(x0 + dx), dy / 2.0);
                    let (q0, q1) = if upper == 1 {
                        (below, above)
                    } else {
                        (above, below)
                    };
                    let (inside, e_in, c_in) = pair(offset, q0, q1, th);
                    // Across: the lower particle just below the top, the upper one as the image
                    // below the bottom. The box above is displaced by +offset L, so the image at
                    // y - L sits at x - offset L.
                    let y0 = 0.5 * L - 0.4 * dy;
                    let lower = (x0, y0);
                    let image = (wrap_x(x0 + dx - offset * L), y0 + dy - L);
                    let (r0, r1) = if upper == 1 {
                        (lower, image)
                    } else {
                        (image, lower)
                    };
                    let (across, e_across, c_across) = pair(offset, r0, r1, th);
                    assert_eq!(
                        c_in, c_across,
                        "offset {offset}, sep ({dx}, {dy}): contact seen on one side only"
                    );
                    overlapping += c_in;
                    for k in 0..6 {
                        assert!(
                            (inside[k] - across[k]).abs() < 1e-12,
                            "offset {offset}, sep ({dx}, {dy}), x0 {x0}, upper {upper}: component {k}: {} vs {}",
                            inside[k],
                            across[k]
                        );
                    }
                    assert!((e_in - e_across).abs() < 1e-12);
                }
            }
        }
    }
    // 7 offsets x 3 positions x 2 orders x 4 pairs; at least three overlapping geometries each time.
    assert!(
        overlapping >= 7 * 3 * 2 * 3,
        "only {overlapping} overlapping placements were compared"
    );
}
