//! Contact kernels: one per shape pair, each a pure function of the pair's geometry.
//!
//! The harmonic contact law of MODEL.md section 2: with r the closest distance between the spines
//! and d = (D_i + D_j)/2, U = (k_e/2)(1 - r/d)^2 for r < d and the force on i is
//! (k_e/d)(1 - r/d) n, n = (p_i - p_j)/r. The kernel is chosen per scene and monomorphised, so a
//! disk scene never computes a torque.
//!
//! A pair at r = 0 (coincident disk centres, crossed spines) has a flat energy U = k_e/2: its true
//! gradient is zero, so it gets no force. Such a pair is a deep-overlap event that the observers
//! count (`crossings`); no push-apart rule is applied (it would not be the paper's model).

use glam::DVec2;

use crate::spine_distance::{closest_separation, spine_closest_points};
use crate::K_E;

/// Spine distances at or below this fraction of d count as crossed spines (or coincident centres):
/// there the computed distance is rounding noise around the flat r = 0 region, so the force is zero.
pub const CROSSING_FRACTION: f64 = 1e-12;

/// One overlapping pair, as seen from particle i (the lower index).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    /// Force on i; j receives its negative.
    pub force: DVec2,
    /// Torque (z component) on i and on j.
    pub torque_i: f64,
    pub torque_j: f64,
    /// Closest distance between the spines (centres, for disks) and the contact distance d.
    pub r: f64,
    pub d: f64,
    /// The closest point on spine i relative to centre i (the contact point lies on the line
    /// from here towards spine j, see MODEL.md).
    pub arm_i: DVec2,
}

impl Contact {
    /// A pair that does not touch: no force, no torques, r = infinity.
    pub const APART: Contact = Contact {
        force: DVec2::ZERO,
        torque_i: 0.0,
        torque_j: 0.0,
        r: f64::INFINITY,
        d: 1.0,
        arm_i: DVec2::ZERO,
    };

    /// Elastic energy of the pair, (k_e/2)(1 - r/d)^2.
    #[inline(always)]
    pub fn energy(&self) -> f64 {
        let x = 1.0 - self.r / self.d;
        0.5 * K_E * x * x
    }

    /// The force magnitude k_e (d - r) / d^2, in the form the kernels' force uses (`push`).
    #[inline(always)]
    pub fn magnitude(&self) -> f64 {
        K_E * (self.d - self.r) / (self.d * self.d)
    }

    /// Overlap 1 - r/d, in (0, 1].
    #[inline(always)]
    pub fn overlap(&self) -> f64 {
        1.0 - self.r / self.d
    }
}

/// A pair interaction of the 2D engine. `dr` is the minimum-image vector from i to j.
pub trait PairKernel: Copy + Sync {
    /// Whether contacts exert torques: false lets the dynamics skip the torque columns' use.
    const TORQUES: bool;
    /// Largest centre distance at which two particles of diameters `di`, `dj` can touch.
    fn reach(&self, di: f64, dj: f64) -> f64;
    /// The contact, or `None` when the pair does not overlap.
    fn contact(&self, dr: DVec2, ui: DVec2, uj: DVec2, di: f64, dj: f64) -> Option<Contact>;
    /// Whether the loops that only need forces evaluate every listed pair with
    /// [`PairKernel::listed`], a kernel without a branch on the overlap, instead of skipping the
    /// pairs [`PairKernel::contact`] rejects. Only a choice of speed: both give the same forces.
    const BRANCH_FREE: bool = false;
    /// The contact of a listed pair, or [`Contact::APART`]-like zero force and torques with
    /// r >= d when it does not overlap: where [`PairKernel::contact`] gives a contact, the same
    /// numbers. Loops add its force whether or not the pair touches (adding a zero leaves the
    /// sums' bits unchanged).
    #[inline(always)]
    fn listed(&self, dr: DVec2, ui: DVec2, uj: DVec2, di: f64, dj: f64) -> Contact {
        self.contact(dr, ui, uj, di, dj).unwrap_or(Contact::APART)
    }
}

/// Disks (alpha = 0): orientation-blind, no torque.
#[derive(Clone, Copy, Debug, Default)]
pub struct Disk;

impl PairKernel for Disk {
    const TORQUES: bool = false;
    /// Most listed disk pairs touch, and whether one does is a coin the branch predictor cannot
    /// learn once N is past a few thousand: a square root and a division for the others cost
    /// less than the mispredicted jumps (disks at N = 16384 took 26 ns per particle-step with
    /// the branch, 20 without).
    const BRANCH_FREE: bool = true;

    #[inline(always)]
    fn reach(&self, di: f64, dj: f64) -> f64 {
        0.5 * (di + dj)
    }

    /// The pairs that touch, with [`Disk::listed`]'s numbers (so the two agree by construction).
    #[inline(always)]
    fn contact(&self, dr: DVec2, ui: DVec2, uj: DVec2, di: f64, dj: f64) -> Option<Contact> {
        let d = 0.5 * (di + dj);
        if dr.dot(dr) >= d * d {
            return None;
        }
        Some(self.listed(dr, ui, uj, di, dj))
    }

    /// Every listed pair, the force chosen rather than jumped to: n = (r_i - r_j)/r = -dr/r
    /// times |F|, and +-0 for a pair that does not touch (then r = sqrt(r2) >= d: a correctly
    /// rounded square root of d * d rounded is d) or sits at the flat r = 0 (crossing fraction).
    #[inline(always)]
    fn listed(&self, dr: DVec2, _ui: DVec2, _uj: DVec2, di: f64, dj: f64) -> Contact {
        let d = 0.5 * (di + dj);
        let r2 = dr.dot(dr);
        let r = libm::sqrt(r2);
        let k = push(r, d);
        let k = if r2 < d * d && r > CROSSING_FRACTION * d {
            -k
        } else {
            0.0
        };
        Contact {
            force: dr * k,
            torque_i: 0.0,
            torque_j: 0.0,
            r,
            d,
            arm_i: DVec2::ZERO,
        }
    }
}

/// The force per unit separation of a contact at distance r < d: |F| / r with
/// |F| = (k_e / d)(1 - r/d) (MODEL.md), written as k_e (d - r) / (d^2 r). That costs one
/// division where the literal form costs three, and d - r is exact for r >= d/2 (Sterbenz),
/// while 1 - r/d first rounds r/d and then cancels: small overlaps keep more digits.
#[inline(always)]
fn push(r: f64, d: f64) -> f64 {
    K_E * (d - r) / (d * d * r)
}

/// Pairs whose lower bound of the spine distance exceeds d by this factor cannot touch.
const SEPARATION_MARGIN: f64 = 1.0 + 1e-9;

/// Spherocylinders of asphericity alpha: spine length A = alpha D.
#[derive(Clone, Copy, Debug)]
pub struct Spherocylinder {
    /// alpha / 2: the half spine length per unit diameter.
    pub half_alpha: f64,
}

impl Spherocylinder {
    pub fn new(alpha: f64) -> Self {
        Spherocylinder {
            half_alpha: 0.5 * alpha,
        }
    }
}

impl PairKernel for Spherocylinder {
    const TORQUES: bool = true;

    #[inline(always)]
    fn reach(&self, di: f64, dj: f64) -> f64 {
        self.half_alpha * (di + dj) + 0.5 * (di + dj)
    }

    #[inline(always)]
    fn contact(&self, dr: DVec2, ui: DVec2, uj: DVec2, di: f64, dj: f64) -> Option<Contact> {
        let d = 0.5 * (di + dj);
        let (hi, hj) = (self.half_alpha * di, self.half_alpha * dj);
        let reach = hi + hj + d;
        if dr.dot(dr) >= reach * reach {
            return None;
        }
        // A cheap lower bound of the spine distance rejects most listed pairs before the closest
        // points: spine i lies on its own line, spine j's points are |dr x u_i| -+ h_j |u_i x u_j|
        // from that line (and the same with i and j swapped). The margin keeps every pair whose
        // computed distance could be below d, so no contact is ever dropped by rounding.
        let sin = ui.perp_dot(uj).abs();
        let off_i = ui.perp_dot(dr).abs() - hj * sin;
        let off_j = uj.perp_dot(dr).abs() - hi * sin;
        let bound = if off_i > off_j { off_i } else { off_j };
        if bound >= d * SEPARATION_MARGIN {
            return None;
        }
        let c = spine_closest_points(dr, ui, hi, uj, hj);
        let w = closest_separation(dr, ui, uj, c);
        let r2 = w.dot(w);
        if r2 >= d * d {
            return None;
        }
        let r = libm::sqrt(r2);
        let arm_i = ui * c.s;
        if r <= CROSSING_FRACTION * d {
            return Some(Contact {
                force: DVec2::ZERO,
                torque_i: 0.0,
                torque_j: 0.0,
                r,
                d,
                arm_i,
            });
        }
        let force = w * push(r, d);
        // tau_i = (p_i - r_i) x F, tau_j = (p_j - r_j) x (-F).
        let torque_i = arm_i.x * force.y - arm_i.y * force.x;
        let arm_j = uj * c.t;
        let torque_j = arm_j.y * force.x - arm_j.x * force.y;
        Some(Contact {
            force,
            torque_i,
            torque_j,
            r,
            d,
            arm_i,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_length_spines_reduce_to_disks() {
        let k = Spherocylinder::new(0.0);
        let dr = DVec2::new(0.3, -0.7);
        let (ui, uj) = (DVec2::new(0.6, 0.8), DVec2::new(-0.8, 0.6));
        let a = k.contact(dr, ui, uj, 1.0, 1.4).unwrap();
        let b = Disk.contact(dr, ui, uj, 1.0, 1.4).unwrap();
        assert!((a.force - b.force).length() < 1e-15);
        assert_eq!(a.torque_i, 0.0);
        assert_eq!(a.torque_j, 0.0);
        assert!((a.energy() - b.energy()).abs() < 1e-16);
    }

    #[test]
    fn the_force_stays_linear_in_the_overlap_down_to_tiny_overlaps() {
        // |F| = k_e (d - r) / d^2: with d - r exact (Sterbenz, r >= d/2) the kernel keeps
        // that ratio to a few ulp at any overlap. The form (k_e / d)(1 - r/d) would lose
        // ulp(1) / (overlap fraction) of it: 1e-4 at an overlap of 1e-12 d.
        let k = Spherocylinder::new(0.001);
        for (di, dj) in [(1.0, 1.0), (1.0, 1.4), (1.4, 1.4)] {
            let d: f64 = 0.5 * (di + dj);
            for fraction in [1e-2, 1e-5, 1e-8, 1e-10, 1e-12, 1e-14] {
                let r = d * (1.0 - fraction);
                let dr = DVec2::new(0.0, r);
                let (u, v) = (DVec2::X, DVec2::X);
                for c in [Disk.contact(dr, u, v, di, dj), k.contact(dr, u, v, di, dj)] {
                    let c = c.expect("an overlapping pair");
                    let ratio = c.force.length() / (d - c.r) * d * d / K_E;
                    assert!((ratio - 1.0).abs() < 1e-14, "{fraction}: {ratio}");
                }
            }
        }
    }

    #[test]
    fn the_branch_free_disk_kernel_gives_the_contact_force_and_zero_force_when_apart() {
        // Offsets around the contact distance of each type pair (just inside, exactly at it,
        // just outside, far), coincident centres and a crossing-fraction pair.
        for (di, dj) in [(1.0, 1.0), (1.0, 1.4), (1.4, 1.4)] {
            let d: f64 = 0.5 * (di + dj);
            let ring = (0..200).map(|k| {
                let (th, r) = (0.1 * k as f64, d * (0.5 + 0.004 * k as f64));
                DVec2::new(r * libm::cos(th), r * libm::sin(th))
            });
            let edges = [
                d,
                d * (1.0 - f64::EPSILON),
                d * (1.0 + f64::EPSILON),
                3.0 * d,
            ]
            .into_iter()
            .flat_map(|r| [DVec2::new(r, 0.0), DVec2::new(0.0, -r)]);
            let offsets = [DVec2::ZERO, DVec2::new(0.0, 1e-13 * d)]
                .into_iter()
                .chain(ring)
                .chain(edges);
            let (mut touching, mut apart) = (0, 0);
            for dr in offsets {
                let listed = Disk.listed(dr, DVec2::X, DVec2::Y, di, dj);
                match Disk.contact(dr, DVec2::X, DVec2::Y, di, dj) {
                    Some(c) => {
                        touching += 1;
                        assert_eq!((listed.r, listed.d), (c.r, c.d));
                        if c.r <= CROSSING_FRACTION * d {
                            assert!(listed.force.x == 0.0 && listed.force.y == 0.0, "{dr}");
                        } else {
                            // |F| = k_e (d - r) / d^2 along -dr (MODEL.md), to a few ulp.
                            let f = listed.force;
                            let ratio = f.length() * d * d / (K_E * (d - c.r));
                            assert!((ratio - 1.0).abs() < 1e-15, "{dr}: {ratio}");
                            assert!(
                                f.dot(dr) < 0.0 && f.perp_dot(dr).abs() < 1e-15 * f.length() * c.r
                            );
                        }
                    }
                    None => {
                        apart += 1;
                        assert!(listed.force.x == 0.0 && listed.force.y == 0.0, "{dr}");
                        assert!(listed.r >= listed.d, "{dr}: r {} d {}", listed.r, d);
                    }
                }
            }
            assert!(
                touching > 50 && apart > 50,
                "{touching} touching, {apart} apart"
            );
        }
    }

    #[test]
    fn coincident_and_crossed_pairs_get_no_force_and_no_nan() {
        let c = Disk
            .contact(DVec2::ZERO, DVec2::X, DVec2::X, 1.0, 1.0)
            .unwrap();
        assert_eq!(c.force, DVec2::ZERO);
        assert_eq!(c.energy(), 0.5);
        let k = Spherocylinder::new(1.0);
        let c = k
            .contact(DVec2::new(0.1, 0.05), DVec2::X, DVec2::Y, 1.0, 1.0)
            .unwrap();
        assert_eq!(c.r, 0.0);
        assert_eq!(c.force, DVec2::ZERO);
        assert!(c.torque_i == 0.0 && c.torque_j == 0.0);
    }

    #[test]
    fn the_cheap_distance_bound_drops_no_touching_pair() {
        // Pairs within reach on a grid of offsets and angles, many of them just touching or
        // just apart: the kernel with its bound finds every contact the full spine distance
        // finds, with the same bits.
        for alpha in [0.001, 0.5, 1.0, 3.0] {
            let k = Spherocylinder::new(alpha);
            let (di, dj) = (1.0, 1.4);
            let (hi, hj, d) = (k.half_alpha * di, k.half_alpha * dj, 0.5 * (di + dj));
            let (mut touching, mut apart) = (0, 0);
            for a in 0..48 {
                for b in 0..48 {
                    let ui = DVec2::from_angle(a as f64 * 0.1309);
                    let uj = DVec2::from_angle(b as f64 * 0.0654 + 0.01);
                    for step in 0..400 {
                        let dir = DVec2::from_angle(step as f64 * 0.0157);
                        let dr = dir * (k.reach(di, dj) * (step % 20) as f64 / 19.0);
                        let c = spine_closest_points(dr, ui, hi, uj, hj);
                        let w = closest_separation(dr, ui, uj, c);
                        let full = k.contact(dr, ui, uj, di, dj);
                        if w.dot(w) < d * d && dr.dot(dr) < k.reach(di, dj) * k.reach(di, dj) {
                            touching += 1;
                            let got = full.expect("a touching pair is kept");
                            assert_eq!(got.r.to_bits(), libm::sqrt(w.dot(w)).to_bits());
                        } else {
                            apart += 1;
                            assert!(full.is_none());
                        }
                    }
                }
            }
            assert!(touching > 1000 && apart > 1000, "{touching} {apart}");
        }
    }

    #[test]
    fn separated_pairs_do_not_touch() {
        let k = Spherocylinder::new(1.0);
        assert!(k
            .contact(DVec2::new(0.0, 1.01), DVec2::X, DVec2::X, 1.0, 1.0)
            .is_none());
        assert!(k
            .contact(DVec2::new(2.01, 0.0), DVec2::X, DVec2::X, 1.0, 1.0)
            .is_none());
        assert!(k
            .contact(DVec2::new(1.99, 0.0), DVec2::X, DVec2::X, 1.0, 1.0)
            .is_some());
    }
}
