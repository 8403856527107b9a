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

use crate::lanes::{LaneMask, Lanes, F2};
use crate::spine_distance::{
    closest_separation, spine_closest_points, spine_closest_points_in_lanes,
};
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

/// A touching pair before its force: the separation w of the closest points (from spine j's
/// point to spine i's), its square, the contact distance and the arms of the closest points.
#[derive(Clone, Copy, Debug, Default)]
pub struct Touch {
    pub w: DVec2,
    pub r2: f64,
    pub d: f64,
    pub arm_i: DVec2,
    pub arm_j: DVec2,
}

impl Touch {
    /// The contact: the second stage of [`Spherocylinder::contact`].
    #[inline(always)]
    pub fn contact(&self) -> Contact {
        let (r, d, arm_i) = (crate::lanes::sqrt(self.r2), self.d, self.arm_i);
        if r <= CROSSING_FRACTION * d {
            return Contact {
                force: DVec2::ZERO,
                torque_i: 0.0,
                torque_j: 0.0,
                r,
                d,
                arm_i,
            };
        }
        let force = self.w * push(r, d);
        // tau_i = (p_i - r_i) x F, tau_j = (p_j - r_j) x (-F).
        let torque_i = arm_i.x * force.y - arm_i.y * force.x;
        let arm_j = self.arm_j;
        let torque_j = arm_j.y * force.x - arm_j.x * force.y;
        Contact {
            force,
            torque_i,
            torque_j,
            r,
            d,
            arm_i,
        }
    }
}

/// Listed pairs, one per lane ([`Lanes::N`] of them; two in [`F2`]): the minimum-image vector
/// from i to j, the orientations and the diameters.
#[derive(Clone, Copy)]
pub struct PairLanes<L: Lanes = F2> {
    pub dx: L,
    pub dy: L,
    pub uix: L,
    pub uiy: L,
    pub ujx: L,
    pub ujy: L,
    pub di: L,
    pub dj: L,
}

/// The contacts of a lane evaluation: force (fx, fy), torques, r (infinity where the pair does
/// not touch), d and the arm of i, one pair per lane.
#[derive(Clone, Copy)]
pub struct LaneContacts<L: Lanes = F2> {
    fx: L,
    fy: L,
    torque_i: L,
    torque_j: L,
    r: L,
    d: L,
    ax: L,
    ay: L,
}

impl<L: Lanes> LaneContacts<L> {
    /// The lanes whose r is below `fraction` of d (the test of [`Contact`]'s r and d, lane by
    /// lane the same comparison).
    #[inline(always)]
    pub fn closer_than(&self, fraction: f64) -> L::Mask {
        self.r.lt(L::splat(fraction) * self.d)
    }

    /// The lanes written out once, to be read pair by pair ([`SpilledContacts::get`]): a
    /// lane read from a register with an index the compiler does not know is a store of the
    /// whole register and a load, and it wrote each register again for every pair.
    #[inline(always)]
    pub fn spill(&self) -> SpilledContacts {
        let mut s = SpilledContacts::default();
        self.fx.store(&mut s.fx);
        self.fy.store(&mut s.fy);
        self.torque_i.store(&mut s.torque_i);
        self.torque_j.store(&mut s.torque_j);
        self.r.store(&mut s.r);
        self.d.store(&mut s.d);
        self.ax.store(&mut s.ax);
        self.ay.store(&mut s.ay);
        s
    }

    /// The contact of lane `k` (below [`Lanes::N`]).
    #[inline(always)]
    pub fn get(&self, k: usize) -> Contact {
        Contact {
            force: DVec2::new(self.fx.lane(k), self.fy.lane(k)),
            torque_i: self.torque_i.lane(k),
            torque_j: self.torque_j.lane(k),
            r: self.r.lane(k),
            d: self.d.lane(k),
            arm_i: DVec2::new(self.ax.lane(k), self.ay.lane(k)),
        }
    }
}

/// [`LaneContacts`] in memory, lane k at index k (up to eight lanes).
#[derive(Clone, Copy, Default)]
pub struct SpilledContacts {
    fx: [f64; 8],
    fy: [f64; 8],
    torque_i: [f64; 8],
    torque_j: [f64; 8],
    r: [f64; 8],
    d: [f64; 8],
    ax: [f64; 8],
    ay: [f64; 8],
}

impl SpilledContacts {
    /// The contact of lane `k`.
    #[inline(always)]
    pub fn get(&self, k: usize) -> Contact {
        Contact {
            force: DVec2::new(self.fx[k], self.fy[k]),
            torque_i: self.torque_i[k],
            torque_j: self.torque_j[k],
            r: self.r[k],
            d: self.d[k],
            arm_i: DVec2::new(self.ax[k], self.ay[k]),
        }
    }
}

/// Listed pairs before their forces, one per lane: the lane form of [`Touch`] (the separation
/// w of the closest points, its square, d and both arms), the first stage of
/// [`PairKernel::listed2`] for a kernel in [`PairKernel::LANES`].
#[derive(Clone, Copy)]
pub struct LaneTouch<L: Lanes = F2> {
    pub wx: L,
    pub wy: L,
    pub r2: L,
    pub d: L,
    pub ax: L,
    pub ay: L,
    pub ajx: L,
    pub ajy: L,
}

impl<L: Lanes> LaneTouch<L> {
    /// Pairs that do not touch (r = infinity, d = 1; also a batch's unused places).
    #[inline(always)]
    pub fn apart() -> LaneTouch<L> {
        let z = L::splat(0.0);
        LaneTouch {
            wx: z,
            wy: z,
            r2: L::splat(f64::INFINITY),
            d: L::splat(1.0),
            ax: z,
            ay: z,
            ajx: z,
            ajy: z,
        }
    }

    /// The contacts: the second stage, with every test a lane mask (zero force and torques,
    /// r = infinity, where the pair does not touch).
    #[inline(always)]
    pub fn contacts(&self) -> LaneContacts<L> {
        let (wx, wy, d) = (self.wx, self.wy, self.d);
        let touching = self.r2.ge(d * d).complement();
        let r = self.r2.sqrt();
        let pushes = touching.and(r.le(L::splat(CROSSING_FRACTION) * d).complement());
        let k = push_in_lanes(r, d);
        let zero = L::splat(0.0);
        let (fx, fy) = (wx * k, wy * k);
        let torque_i = self.ax * fy - self.ay * fx;
        let torque_j = self.ajy * fx - self.ajx * fy;
        let keep = |v: L| L::select(pushes, v, zero);
        LaneContacts {
            fx: keep(fx),
            fy: keep(fy),
            torque_i: keep(torque_i),
            torque_j: keep(torque_j),
            r: L::select(touching, r, L::splat(f64::INFINITY)),
            d,
            ax: self.ax,
            ay: self.ay,
        }
    }
}

/// [`push`] in lanes.
#[inline(always)]
fn push_in_lanes<L: Lanes>(r: L, d: L) -> L {
    L::splat(K_E) * (d - r) / (d * d * r)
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
    /// Whether the force of a listed pair depends on its separation and the two diameters only
    /// (the disks): the step's AVX2 copy then evaluates the listed pairs four consecutive list
    /// entries at a time ([`PairKernel::central_lanes`]). Only a choice of speed.
    const CENTRAL: bool = false;
    /// For a [`PairKernel::CENTRAL`] kernel: [`PairKernel::listed`] of pairs in lanes from their
    /// separations (dx, dy) and diameters, as [k, r, d]: the force is k (dx, dy), r and d are the
    /// contact's (the same bits lane by lane). Other kernels are never evaluated so and get zero
    /// force here.
    #[inline(always)]
    fn central_lanes<L: Lanes>(&self, _dx: L, _dy: L, _di: L, _dj: L) -> [L; 3] {
        [L::splat(0.0); 3]
    }
    /// Whether the loops that only need forces evaluate the listed pairs two at a time with
    /// [`PairKernel::listed2`], every test a lane mask. A choice of speed made per scene (the
    /// kernel type), so a scene without lanes compiles no lane code into its loop.
    const LANES: bool = false;
    /// For a kernel that is both [`PairKernel::LANES`] and [`PairKernel::STAGED`]: whether the
    /// lane loop runs now (else the staged loop). Only a choice of speed, made at run time by
    /// timing both ([`PairKernel::use_lanes`]).
    #[inline(always)]
    fn in_lanes_now(&self) -> bool {
        Self::LANES
    }
    /// Chooses the lane loop (true) or the staged loop for a kernel that has both; a kernel with
    /// one loop keeps it. The same bits either way.
    fn use_lanes(&mut self, _on: bool) {}
    /// Whether the lane loop first leaves out the listed pairs whose centres are beyond
    /// [`PairKernel::reach`] (where [`PairKernel::listed2`] gives zero force), without a branch,
    /// and evaluates only the others in lanes: worth it where the list holds many such pairs.
    /// If it does, the reach per unit diameter sum: a kernel that sifts has a reach of
    /// (di + dj) times this, up to the roundings of its own formula.
    #[inline(always)]
    fn sifts(&self) -> Option<f64> {
        None
    }
    /// Whether the loops that only need forces evaluate the listed pairs in two stages: the
    /// geometry of each pair ([`PairKernel::touch`], with its branches) into a short batch of the
    /// touching pairs, then the square roots, divisions and forces of the batch
    /// ([`Touch::contact`]), which do not wait for one another. Only a choice of speed: the
    /// same numbers as [`PairKernel::contact`], shown in list order.
    const STAGED: bool = false;
    /// The first stage of [`PairKernel::contact`] for a kernel that is [`PairKernel::STAGED`]:
    /// `None` where that gives `None`, else what [`Touch::contact`] turns into its contact.
    #[inline(always)]
    fn touch(&self, _dr: DVec2, _ui: DVec2, _uj: DVec2, _di: f64, _dj: f64) -> Option<Touch> {
        None
    }
    /// The first stage of [`PairKernel::listed2`] for a kernel that is [`PairKernel::LANES`]:
    /// the closest points of listed pairs, one per lane, in lanes of any width
    /// ([`LaneTouch::contacts`] is the second stage). Pairs that do not touch where the kernel
    /// does not evaluate in lanes.
    #[inline(always)]
    fn touch_lanes<L: Lanes>(&self, _p: &PairLanes<L>) -> LaneTouch<L> {
        LaneTouch::apart()
    }
    /// Two listed pairs, one per lane, for a kernel that is [`PairKernel::LANES`]: for each, the
    /// contact of [`PairKernel::contact`] with the same bits where that gives one, and zero
    /// force and torques with r >= d where it does not (both stages of a lane evaluation at
    /// once; the lane loop runs them as two passes over its batch). Other kernels are never
    /// evaluated in lanes and get zero force here.
    #[inline(always)]
    fn listed2(&self, p: &PairLanes) -> [Contact; 2] {
        let c = self.touch_lanes(p).contacts();
        [c.get(0), c.get(1)]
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

    const CENTRAL: bool = true;

    /// [`Disk::listed`] lane by lane, in the same operations.
    #[inline(always)]
    fn central_lanes<L: Lanes>(&self, dx: L, dy: L, di: L, dj: L) -> [L; 3] {
        let d = L::splat(0.5) * (di + dj);
        let r2 = dx * dx + dy * dy;
        let r = r2.sqrt();
        let k = L::splat(K_E) * (d - r) / (d * d * r);
        let touch = r2.lt(d * d).and(r.gt(L::splat(CROSSING_FRACTION) * d));
        [L::select(touch, -k, L::splat(0.0)), r, d]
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
        let r = crate::lanes::sqrt(r2);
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

    /// The same rods with the pair loop in lanes, and the staged loop to switch to
    /// ([`PairKernel::use_lanes`]). The lanes compute every listed pair's contact and choose
    /// away what does not touch, where the branches skip the contact of a pair that is apart:
    /// where the branch predictor learns a step's outcomes (which repeat from step to step in
    /// small systems) the branches are faster, beyond it the lanes, and how far that reaches
    /// depends on the processor, so the shell times both (README, Performance). With `sift`
    /// the pairs whose centres are beyond the reach, (alpha/2 + 1/2) (di + dj), are left out
    /// first ([`PairKernel::sifts`]): for a list by centres, whose skin holds a quarter of its
    /// pairs there at alpha = 0.001, not for a list by spines, where that costs more than it
    /// saves.
    pub fn in_lanes(self, sift: bool) -> SpherocylinderLanes {
        SpherocylinderLanes {
            rods: self,
            sift,
            lanes: true,
        }
    }
}

/// [`Spherocylinder`] whose loops that only add forces evaluate two listed pairs at a time
/// without branches ([`PairKernel::LANES`]) or, chosen at run time ([`PairKernel::use_lanes`]),
/// staged with branches as `Spherocylinder`'s ([`PairKernel::STAGED`]). A type of its own, not
/// a const parameter of `Spherocylinder`: a generic kernel is compiled in the crate that uses
/// it, and that changed how the branchy rods' force loop was compiled (the paper's Heun at
/// N = 1024 took 88 ns per particle-step instead of 76). The run-time flag did not: the staged
/// loop of this type and of `Spherocylinder` took 120.6 and 125.2 ns (alpha = 0.001), 125.7 and
/// 143.5 (alpha = 1), 249.1 and 241.8 (Heun) at N = 1024 on the AMD EPYC 7001 (two alternated
/// bench processes each).
#[derive(Clone, Copy, Debug)]
pub struct SpherocylinderLanes {
    pub rods: Spherocylinder,
    /// [`PairKernel::sifts`].
    pub sift: bool,
    /// [`PairKernel::in_lanes_now`]: the lane loop, or the staged loop of [`Spherocylinder`].
    pub lanes: bool,
}

impl PairKernel for SpherocylinderLanes {
    const TORQUES: bool = true;
    const LANES: bool = true;
    const STAGED: bool = true;

    #[inline(always)]
    fn in_lanes_now(&self) -> bool {
        self.lanes
    }

    fn use_lanes(&mut self, on: bool) {
        self.lanes = on;
    }

    #[inline(always)]
    fn touch(&self, dr: DVec2, ui: DVec2, uj: DVec2, di: f64, dj: f64) -> Option<Touch> {
        self.rods.touch(dr, ui, uj, di, dj)
    }

    #[inline(always)]
    fn sifts(&self) -> Option<f64> {
        self.sift.then_some(self.rods.half_alpha + 0.5)
    }

    #[inline(always)]
    fn reach(&self, di: f64, dj: f64) -> f64 {
        self.rods.reach(di, dj)
    }

    #[inline(always)]
    fn contact(&self, dr: DVec2, ui: DVec2, uj: DVec2, di: f64, dj: f64) -> Option<Contact> {
        self.rods.contact(dr, ui, uj, di, dj)
    }

    /// The first stage of [`Spherocylinder::contact`] of two pairs with every test a lane mask:
    /// the closest points are computed for every listed pair, and [`LaneTouch::contacts`]
    /// chooses away what the branches would skip. The same operations as the scalar kernel,
    /// lane by lane.
    #[inline(always)]
    fn touch_lanes<L: Lanes>(&self, p: &PairLanes<L>) -> LaneTouch<L> {
        let d = L::splat(0.5) * (p.di + p.dj);
        let half_alpha = L::splat(self.rods.half_alpha);
        let (hi, hj) = (half_alpha * p.di, half_alpha * p.dj);
        let (dx, dy) = (p.dx, p.dy);
        let (s, t) = spine_closest_points_in_lanes(dx, dy, p.uix, p.uiy, hi, p.ujx, p.ujy, hj);
        let wx = p.uix * s - dx - p.ujx * t;
        let wy = p.uiy * s - dy - p.ujy * t;
        LaneTouch {
            wx,
            wy,
            r2: wx * wx + wy * wy,
            d,
            ax: p.uix * s,
            ay: p.uiy * s,
            ajx: p.ujx * t,
            ajy: p.ujy * t,
        }
    }
}

impl PairKernel for Spherocylinder {
    const TORQUES: bool = true;
    const STAGED: bool = true;

    #[inline(always)]
    fn reach(&self, di: f64, dj: f64) -> f64 {
        self.half_alpha * (di + dj) + 0.5 * (di + dj)
    }

    #[inline(always)]
    fn contact(&self, dr: DVec2, ui: DVec2, uj: DVec2, di: f64, dj: f64) -> Option<Contact> {
        self.touch(dr, ui, uj, di, dj).map(|t| t.contact())
    }

    /// A pair touches when its computed spine distance is below d; there is no cheaper test
    /// first. A test of the centre distance against the reach and a lower bound of the spine
    /// distance used to skip the closest points of the pairs they reject, but with the list by
    /// spines 87% of the listed pairs at alpha = 1 pass both (counted over 20000 steps from the
    /// random start), and at alpha = 0.001, listed by centres, the quarter of the pairs beyond
    /// the reach is a coin the branch predictor cannot learn: without the two branches the
    /// N = 1024 rows took 9% (alpha = 1) and 3% (alpha = 0.001) less time (README,
    /// Performance). The closest points of any pair are finite; for one apart they are only
    /// compared with d.
    #[inline(always)]
    fn touch(&self, dr: DVec2, ui: DVec2, uj: DVec2, di: f64, dj: f64) -> Option<Touch> {
        let d = 0.5 * (di + dj);
        let (hi, hj) = (self.half_alpha * di, self.half_alpha * dj);
        let c = spine_closest_points(dr, ui, hi, uj, hj);
        let w = closest_separation(dr, ui, uj, c);
        let r2 = w.dot(w);
        if r2 >= d * d {
            return None;
        }
        Some(Touch {
            w,
            r2,
            d,
            arm_i: ui * c.s,
            arm_j: uj * c.t,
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

    /// One listed pair: offset, orientations, diameters.
    type Case = (DVec2, DVec2, DVec2, f64, f64);

    /// Checks the lane evaluation in `L` ([`PairKernel::touch_lanes`], [`LaneTouch::contacts`])
    /// against [`PairKernel::contact`] on every case, each in every lane (beside the next
    /// cases): the same bits where `contact` gives a contact, zero force and torques with
    /// r >= d where it does not, and the same bits again from [`LaneContacts::spill`].
    /// Returns (touching, apart).
    fn lanes_match_contact<L: Lanes, K: PairKernel>(k: K, cases: &[Case]) -> (usize, usize) {
        let (mut touching, mut apart) = (0, 0);
        for m in 0..cases.len() {
            for lane in 0..L::N {
                // Lane `lane` holds case m, the others the cases after it.
                let at = |q: usize| cases[(m + (q + L::N - lane) % L::N) % cases.len()];
                let lanes = PairLanes::<L> {
                    dx: L::gather(|q| at(q).0.x),
                    dy: L::gather(|q| at(q).0.y),
                    uix: L::gather(|q| at(q).1.x),
                    uiy: L::gather(|q| at(q).1.y),
                    ujx: L::gather(|q| at(q).2.x),
                    ujy: L::gather(|q| at(q).2.y),
                    di: L::gather(|q| at(q).3),
                    dj: L::gather(|q| at(q).4),
                };
                let all = k.touch_lanes(&lanes).contacts();
                let got = all.get(lane);
                let (dr, ui, uj, di, dj) = cases[m];
                let bits = |c: &Contact| {
                    [
                        c.force.x, c.force.y, c.torque_i, c.torque_j, c.r, c.d, c.arm_i.x,
                        c.arm_i.y,
                    ]
                    .map(f64::to_bits)
                };
                // Written out, each lane reads back as it was in the registers.
                assert_eq!(
                    bits(&all.spill().get(lane)),
                    bits(&got),
                    "case {m}, lane {lane}"
                );
                match k.contact(dr, ui, uj, di, dj) {
                    Some(c) => {
                        touching += 1;
                        assert_eq!(
                            bits(&got),
                            bits(&c),
                            "case {m}, lane {lane}: {dr} {ui} {uj}"
                        );
                    }
                    None => {
                        apart += 1;
                        assert!(
                            got.force == DVec2::ZERO && got.torque_i == 0.0 && got.torque_j == 0.0,
                            "case {m}, lane {lane}: {dr} {ui} {uj}"
                        );
                        assert!(got.r >= 0.5 * (di + dj), "case {m}: r {}", got.r);
                    }
                }
            }
        }
        (touching, apart)
    }

    #[test]
    fn the_rod_lanes_give_the_contacts_bits_and_zero_force_when_apart() {
        // A grid of offsets (within reach and just past it) and orientations, with parallel,
        // antiparallel and perpendicular pairs, crossing spines and coincident centres.
        const M: usize = 24 * 24 * 40 + 8;
        let mut cases = [(DVec2::ZERO, DVec2::X, DVec2::Y, 1.0, 1.0); M];
        for alpha in [0.001, 0.5, 1.0, 3.0] {
            let k = Spherocylinder::new(alpha).in_lanes(false);
            let (di, dj) = (1.0, 1.4);
            let mut m = 0;
            for a in 0..24 {
                for b in 0..24 {
                    let ui = DVec2::from_angle(a as f64 * 0.2618);
                    let uj = match b {
                        0 => ui,
                        1 => -ui,
                        2 => ui.perp(),
                        _ => DVec2::from_angle(b as f64 * 0.1309 + 0.01),
                    };
                    for step in 0..40 {
                        let dir = DVec2::from_angle(step as f64 * 0.157);
                        let dr = dir * (k.reach(di, dj) * (1.0 + (step % 21) as f64) / 20.0);
                        cases[m] = (dr, ui, uj, di, dj);
                        m += 1;
                    }
                }
            }
            for (dr, ui, uj) in [
                (DVec2::ZERO, DVec2::X, DVec2::X),
                (DVec2::ZERO, DVec2::X, DVec2::Y),
                (DVec2::new(0.1, 0.05), DVec2::X, DVec2::Y),
                (DVec2::new(0.0, 1.2), DVec2::X, DVec2::X),
                (
                    DVec2::new(0.0, 1.2 * (1.0 - f64::EPSILON)),
                    DVec2::X,
                    DVec2::X,
                ),
                (DVec2::new(0.3, 1.1), DVec2::X, -DVec2::X),
                (DVec2::new(2.0, 0.0), DVec2::X, DVec2::X),
                (DVec2::new(1e-9, 0.5), DVec2::Y, DVec2::X),
            ] {
                cases[m] = (dr, ui, uj, di, dj);
                m += 1;
            }
            let (touching, apart) = lanes_match_contact::<F2, _>(k, &cases[..m]);
            assert!(
                touching > 2000 && apart > 2000,
                "alpha {alpha}: {touching} touching, {apart} apart"
            );
            // The same in the four lanes of the step's AVX2 copy, where the processor has them.
            #[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
            if crate::lanes::tests_run_f4() {
                let four = lanes_match_contact::<crate::lanes::F4, _>(k, &cases[..m]);
                assert_eq!(four, (2 * touching, 2 * apart), "alpha {alpha}");
            }
            // And in the eight of its AVX-512 lane loop.
            #[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
            if crate::lanes::tests_run_f8() {
                let eight = lanes_match_contact::<crate::lanes::F8, _>(k, &cases[..m]);
                assert_eq!(eight, (4 * touching, 4 * apart), "alpha {alpha}");
            }
        }
    }

    /// Disks in lanes: every separation (coincident, within the crossing fraction, at d, just
    /// inside, overlapping, apart, NaN) in every lane beside others, against `Disk::listed`.
    fn disk_lanes_of<L: Lanes>() {
        let (di, dj) = (1.0, 1.4);
        let d = 0.5 * (di + dj);
        let drs = [
            (0.0, 0.0),
            (1e-13, 0.0),
            (0.0, -2e-12),
            (d, 0.0),
            (0.0, d * (1.0 - f64::EPSILON)),
            (0.6, 0.7),
            (0.2, -1.1),
            (-0.9, -0.3),
            (3.0, 0.5),
            (f64::NAN, 0.1),
        ];
        let count = drs.len() * drs.len();
        for (a, b) in (0..count).flat_map(|a| (0..count).map(move |b| (a, b))) {
            let at = |m: usize| drs[(a + m * b) % count % drs.len()];
            let size = |m: usize| {
                if (a + m).is_multiple_of(2) {
                    (di, dj)
                } else {
                    (dj, di)
                }
            };
            let (dx, dy) = (L::gather(|m| at(m).0), L::gather(|m| at(m).1));
            let [k, r, dd] =
                Disk.central_lanes(dx, dy, L::gather(|m| size(m).0), L::gather(|m| size(m).1));
            for m in 0..L::N {
                let (x, y) = at(m);
                let c = Disk.listed(DVec2::new(x, y), DVec2::X, DVec2::Y, size(m).0, size(m).1);
                assert_eq!(
                    [
                        dx.lane(m) * k.lane(m),
                        dy.lane(m) * k.lane(m),
                        r.lane(m),
                        dd.lane(m)
                    ]
                    .map(f64::to_bits),
                    [c.force.x, c.force.y, c.r, c.d].map(f64::to_bits),
                    "{x} {y}"
                );
            }
        }
    }

    #[test]
    fn disks_in_lanes_are_listed_lane_by_lane() {
        crate::lanes::in_each_lane_type!(disk_lanes_of);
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
    fn a_pair_touches_exactly_when_its_spines_are_closer_than_d() {
        // Offsets from coincident centres to 1.5 reach on a grid of directions and angles, many
        // of them just touching or just apart. The kernel's contacts are the pairs whose
        // closest points are closer than d, with r the square root of that distance squared;
        // independently of the closest points, the spine distance is at least the centre
        // distance minus both half-lengths, so no pair beyond the reach may touch.
        for alpha in [0.001, 0.5, 1.0, 3.0] {
            let k = Spherocylinder::new(alpha);
            let (di, dj) = (1.0, 1.4);
            let (hi, hj, d) = (k.half_alpha * di, k.half_alpha * dj, 0.5 * (di + dj));
            let reach = k.reach(di, dj);
            let (mut touching, mut apart, mut beyond) = (0, 0, 0);
            for a in 0..48 {
                for b in 0..48 {
                    let ui = DVec2::from_angle(a as f64 * 0.1309);
                    let uj = DVec2::from_angle(b as f64 * 0.0654 + 0.01);
                    for step in 0..400 {
                        let dir = DVec2::from_angle(step as f64 * 0.0157);
                        let dr = dir * (1.5 * reach * (step % 30) as f64 / 29.0);
                        let c = spine_closest_points(dr, ui, hi, uj, hj);
                        let w = closest_separation(dr, ui, uj, c);
                        let got = k.contact(dr, ui, uj, di, dj);
                        if dr.length() > reach * (1.0 + 1e-12) {
                            beyond += 1;
                            assert!(got.is_none(), "{alpha}: a pair beyond reach touches");
                        }
                        if w.dot(w) < d * d {
                            touching += 1;
                            let got = got.expect("a touching pair is a contact");
                            assert_eq!(got.r.to_bits(), libm::sqrt(w.dot(w)).to_bits());
                        } else {
                            apart += 1;
                            assert!(got.is_none());
                        }
                    }
                }
            }
            assert!(
                touching > 1000 && apart > 1000 && beyond > 1000,
                "{touching} {apart} {beyond}"
            );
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
