//! Forces and torques are the exact negative gradients of the pair energy, checked by central
//! finite differences over random pairs of every contact kind, and Newton's third law holds
//! exactly in the engine.
//!
//! Tolerance: with step h the central difference has truncation error h^2 |U'''| / 6 and rounding
//! error about eps |U| / h. With h = 1e-6, |U| <= 1/2 and |U'''| = O(1) for d ~ 1, that is at most
//! about 1e-12 + 1e-10; the test allows 1e-8 (relative to max(1, |F|)), two orders above the
//! estimate and many orders below any real error (a wrong sign, lever arm or factor is O(|F|)).

use glam::DVec2;
use rand_core::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use shearsim_core::contact::{Disk, PairKernel, Spherocylinder};
use shearsim_core::sim::{Euler, Params};
use shearsim_tests::Owned;

const H: f64 = 1e-6;
const TOL: f64 = 1e-8;

fn uniform(rng: &mut Pcg64) -> f64 {
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

fn unit(th: f64) -> DVec2 {
    DVec2::new(th.cos(), th.sin())
}

/// Energy of the pair with i at the origin (orientation thi) and j at dr (orientation thj).
fn energy<K: PairKernel>(k: &K, dr: DVec2, thi: f64, thj: f64, di: f64, dj: f64) -> f64 {
    k.contact(dr, unit(thi), unit(thj), di, dj)
        .map_or(0.0, |c| c.energy())
}

#[derive(Clone, Copy, Debug)]
struct Pair {
    dr: DVec2,
    thi: f64,
    thj: f64,
    di: f64,
    dj: f64,
}

/// Checks force on i and j, torque on i and j against finite differences of the energy.
fn check<K: PairKernel>(k: &K, p: Pair, kind: &str) {
    let Pair {
        dr,
        thi,
        thj,
        di,
        dj,
    } = p;
    let c = k
        .contact(dr, unit(thi), unit(thj), di, dj)
        .unwrap_or_else(|| panic!("{kind}: {p:?} must overlap"));
    let u = |dr: DVec2, a: f64, b: f64| energy(k, dr, a, b, di, dj);
    // Moving i by +h along x changes dr by -h along x: F_i = -dU/dr_i = +dU/d(dr).
    let fx = (u(dr + DVec2::X * H, thi, thj) - u(dr - DVec2::X * H, thi, thj)) / (2.0 * H);
    let fy = (u(dr + DVec2::Y * H, thi, thj) - u(dr - DVec2::Y * H, thi, thj)) / (2.0 * H);
    let ti = -(u(dr, thi + H, thj) - u(dr, thi - H, thj)) / (2.0 * H);
    let tj = -(u(dr, thi, thj + H) - u(dr, thi, thj - H)) / (2.0 * H);
    let scale = c.force.length().max(1.0);
    for (name, fd, an) in [
        ("F_x", fx, c.force.x),
        ("F_y", fy, c.force.y),
        ("tau_i", ti, c.torque_i),
        ("tau_j", tj, c.torque_j),
    ] {
        assert!(
            (fd - an).abs() < TOL * scale,
            "{kind} {p:?}: {name} analytic {an} vs finite difference {fd}"
        );
    }
    // The same pair seen from j: the opposite force, the same torques, the same energy.
    let r = k.contact(-dr, unit(thj), unit(thi), dj, di).unwrap();
    assert!(
        (r.force + c.force).length() < 1e-12 * scale,
        "{kind}: swapped force"
    );
    assert!(
        (r.torque_i - c.torque_j).abs() < 1e-12 * scale
            && (r.torque_j - c.torque_i).abs() < 1e-12 * scale
    );
    assert!((r.energy() - c.energy()).abs() < 1e-15);
}

/// Random pairs of one kind, built from the geometry of two spines of half-lengths hi, hj.
fn pairs(kind: &str, alpha: f64, count: usize, seed: u64) -> Vec<Pair> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut out = Vec::new();
    while out.len() < count {
        let (di, dj) = if uniform(&mut rng) < 0.5 {
            (1.0, 1.4)
        } else {
            (1.4, 1.0)
        };
        let (hi, hj) = (0.5 * alpha * di, 0.5 * alpha * dj);
        let d = 0.5 * (di + dj);
        let thi = std::f64::consts::PI * (2.0 * uniform(&mut rng) - 1.0);
        let ui = unit(thi);
        let ni = DVec2::new(-ui.y, ui.x);
        // Target closest distance: shallow to deep overlaps (r/d from 0.1 to 0.98).
        let r = d * (0.1 + 0.88 * uniform(&mut rng));
        let (dr, thj) = match kind {
            "cap-cap" => {
                // End to end, j roughly continuing i's line with a random tilt.
                let thj = thi + 0.6 * (2.0 * uniform(&mut rng) - 1.0);
                let uj = unit(thj);
                (ui * (hi + r) + uj * hj, thj)
            }
            "cap-side" => {
                // j's end against the middle part of i's side, roughly perpendicular.
                let thj = thi + std::f64::consts::FRAC_PI_2 + 0.5 * (2.0 * uniform(&mut rng) - 1.0);
                let uj = unit(thj);
                let s = hi * 0.8 * (2.0 * uniform(&mut rng) - 1.0);
                (ui * s + ni * r + uj * hj, thj)
            }
            "side-side" => {
                let thj = thi + 0.5 * (2.0 * uniform(&mut rng) - 1.0);
                let s = hi * 0.5 * (2.0 * uniform(&mut rng) - 1.0);
                (ui * s + ni * (r + 0.2 * hi * uniform(&mut rng)), thj)
            }
            "near-parallel" => {
                // 1e-3 to 1e-2 rad from parallel: far from the kink at exact alignment on the
                // scale of H.
                let sign = if uniform(&mut rng) < 0.5 { -1.0 } else { 1.0 };
                let thj = thi + sign * (1e-3 + 9e-3 * uniform(&mut rng));
                let s = hi * 0.5 * (2.0 * uniform(&mut rng) - 1.0);
                (ui * s + ni * r, thj)
            }
            "deep" => {
                let thj = std::f64::consts::PI * (2.0 * uniform(&mut rng) - 1.0);
                let dr =
                    DVec2::new(uniform(&mut rng) - 0.5, uniform(&mut rng) - 0.5) * (hi + hj + d);
                (dr, thj)
            }
            _ => unreachable!(),
        };
        let k = Spherocylinder::new(alpha);
        if let Some(c) = k.contact(dr, ui, unit(thj), di, dj) {
            // Keep clear of r = 0 (crossed spines: flat energy, no force by definition).
            if c.r > 0.05 * c.d {
                out.push(Pair {
                    dr,
                    thi,
                    thj,
                    di,
                    dj,
                });
            }
        }
    }
    out
}

#[test]
fn spherocylinder_forces_and_torques_are_energy_gradients() {
    for alpha in [0.001, 0.25, 1.0, 4.0] {
        let k = Spherocylinder::new(alpha);
        for (n, kind) in ["cap-cap", "cap-side", "side-side", "near-parallel", "deep"]
            .iter()
            .enumerate()
        {
            for p in pairs(kind, alpha, 200, 17 + n as u64) {
                check(&k, p, kind);
            }
        }
    }
}

#[test]
fn disk_forces_are_energy_gradients_and_torque_free() {
    let mut rng = Pcg64::seed_from_u64(5);
    for _ in 0..500 {
        let (di, dj) = (1.0 + 0.4 * uniform(&mut rng), 1.0 + 0.4 * uniform(&mut rng));
        let d = 0.5 * (di + dj);
        let dr = unit(7.0 * uniform(&mut rng)) * d * (0.05 + 0.94 * uniform(&mut rng));
        let p = Pair {
            dr,
            thi: uniform(&mut rng),
            thj: uniform(&mut rng),
            di,
            dj,
        };
        check(&Disk, p, "disk");
        let c = Disk.contact(dr, unit(p.thi), unit(p.thj), di, dj).unwrap();
        assert_eq!((c.torque_i, c.torque_j), (0.0, 0.0));
    }
}

/// In the engine every pair adds +F to one particle and exactly -F to the other, so in a
/// two-particle system the forces are exact negatives and the total torque about the origin,
/// tau_1 + tau_2 + r_1 x F_1 + r_2 x F_2, vanishes up to rounding.
#[test]
fn newtons_third_law_is_exact_in_the_engine() {
    let mut rng = Pcg64::seed_from_u64(11);
    let alpha = 1.0;
    let mut checked = 0;
    for _ in 0..200 {
        let mut o = Owned::new::<Euler>(20.0, alpha, &[1.0, 1.4]);
        let c = o.columns();
        let (x0, y0) = (uniform(&mut rng) - 0.5, uniform(&mut rng) - 0.5);
        let (th0, th1) = (7.0 * uniform(&mut rng), 7.0 * uniform(&mut rng));
        c.x[0] = x0;
        c.y[0] = y0;
        c.x[1] = x0 + 2.4 * (uniform(&mut rng) - 0.5);
        c.y[1] = y0 + 2.4 * (uniform(&mut rng) - 0.5);
        (c.ux[0], c.uy[0]) = (th0.cos(), th0.sin());
        (c.ux[1], c.uy[1]) = (th1.cos(), th1.sin());
        let (px, py) = ([c.x[0], c.x[1]], [c.y[0], c.y[1]]);
        let params = Params {
            dt: 0.01,
            gdot: 0.0,
            skin: 0.3,
            cell_size: 0.0,
        };
        let mut sim = o.sim::<_, Euler>(Spherocylinder::new(alpha), &params);
        let f = sim.forces().unwrap();
        let (fx, fy, tau, stats) = (f.fx, f.fy, f.tau, f.stats);
        if stats.contacts == 0 {
            continue;
        }
        checked += 1;
        assert_eq!(fx[0], -fx[1]);
        assert_eq!(fy[0], -fy[1]);
        let total =
            tau[0] + tau[1] + (px[0] * fy[0] - py[0] * fx[0]) + (px[1] * fy[1] - py[1] * fx[1]);
        let scale = (fx[0].abs() + fy[0].abs()) * 4.0;
        assert!(
            total.abs() < 1e-12 * scale.max(1.0),
            "angular momentum balance: {total:e}"
        );
    }
    assert!(checked > 50, "too few overlapping pairs drawn: {checked}");
}
