//! Rotating a unit vector by a small angle without trigonometry (DESIGN.md rule 1).
//!
//! e^{i phi} is replaced by its [3/3] Pade approximant P(i phi) / P(-i phi) with
//! P(z) = 1 + z/2 + z^2/10 + z^3/120. For real phi the denominator is the conjugate of the
//! numerator, so the factor has modulus one exactly and its angle is phi + O(phi^7): far below
//! the error of any integrator for the per-step angles of a run (|phi| << 1). The factor equals
//! P(i phi)^2 / |P(i phi)|^2, and the vector is renormalised after the rotation (so that rounding
//! cannot make |u| drift over 10^10 steps), so the code turns it by P(i phi)^2 and lets the
//! renormalisation remove the positive |P|^2: the same direction, three divisions fewer. Only
//! + - * / sqrt are used, so the result is bit-reproducible.
//!
//! When every vector of a stage turns by the same angle (no torques: disks turn with the host),
//! the factors are scaled to modulus one once ([`shared_turn`]) and each vector is brought back
//! to |u| = 1 by one Newton step of 1/sqrt about 1 ([`apply_shared_turn`]): no square root or
//! division per particle, and still no drift of |u| (the step squares the deviation).

use crate::lanes::Lanes;

/// Rotates (ux, uy) counter-clockwise by `phi` radians.
#[inline(always)]
pub fn rotate(ux: f64, uy: f64, phi: f64) -> (f64, f64) {
    let (c, s) = rotation_factors(phi);
    apply_rotation(ux, uy, c, s)
}

/// The cosine and sine of the Pade rotation by `phi` times |P(i phi)|^2 (what [`rotate`] uses;
/// [`apply_rotation`] renormalises).
#[inline(always)]
pub fn rotation_factors(phi: f64) -> (f64, f64) {
    let phi2 = phi * phi;
    let pr = 1.0 - phi2 * (1.0 / 10.0);
    let pi = phi * (0.5 - phi2 * (1.0 / 120.0));
    (pr * pr - pi * pi, 2.0 * pr * pi)
}

/// Rotates (ux, uy) by the factors of [`rotation_factors`] and renormalises: [`rotate`] when
/// many vectors turn by the same angle (the same bits, the factors computed once).
#[inline(always)]
pub fn apply_rotation(ux: f64, uy: f64, c: f64, s: f64) -> (f64, f64) {
    let rx = c * ux - s * uy;
    let ry = s * ux + c * uy;
    let inv = 1.0 / crate::lanes::sqrt(rx * rx + ry * ry);
    (rx * inv, ry * inv)
}

/// The factors of a turn by `phi` that every vector of a stage shares: [`rotation_factors`]
/// scaled to modulus one, once per stage, for [`apply_shared_turn`].
#[inline]
pub fn shared_turn(phi: f64) -> (f64, f64) {
    let (c, s) = rotation_factors(phi);
    let inv = 1.0 / crate::lanes::sqrt(c * c + s * s);
    (c * inv, s * inv)
}

/// Rotates (ux, uy) by the modulus-one factors of [`shared_turn`] and renormalises it without
/// a square root or a division: the Newton step of 1/sqrt(q) about q = 1, u (3 - |u|^2)/2,
/// leaves |u|^2 = 1 - (3/4) e^2 + O(e^3) from |u|^2 = 1 + e. With |e| a few ulp from one
/// step's rounding, that is rounding again: |u| cannot drift over any number of steps.
#[inline(always)]
pub fn apply_shared_turn(ux: f64, uy: f64, c: f64, s: f64) -> (f64, f64) {
    let rx = c * ux - s * uy;
    let ry = s * ux + c * uy;
    let f = 1.5 - 0.5 * (rx * rx + ry * ry);
    (rx * f, ry * f)
}

/// [`apply_shared_turn`] of [`Lanes::N`] vectors at once.
#[inline(always)]
fn apply_shared_turn_lanes<L: Lanes>(ux: L, uy: L, c: L, s: L) -> (L, L) {
    let rx = c * ux - s * uy;
    let ry = s * ux + c * uy;
    let f = L::splat(1.5) - L::splat(0.5) * (rx * rx + ry * ry);
    (rx * f, ry * f)
}

/// [`rotation_factors`] of [`Lanes::N`] angles at once (the same bits in each lane).
#[inline(always)]
fn rotation_factors_lanes<L: Lanes>(phi: L) -> (L, L) {
    let phi2 = phi * phi;
    let pr = L::splat(1.0) - phi2 * L::splat(1.0 / 10.0);
    let pi = phi * (L::splat(0.5) - phi2 * L::splat(1.0 / 120.0));
    (pr * pr - pi * pi, L::splat(2.0) * pr * pi)
}

/// [`apply_rotation`] of [`Lanes::N`] vectors at once.
#[inline(always)]
fn apply_rotation_lanes<L: Lanes>(ux: L, uy: L, c: L, s: L) -> (L, L) {
    let rx = c * ux - s * uy;
    let ry = s * ux + c * uy;
    let inv = L::splat(1.0) / (rx * rx + ry * ry).sqrt();
    (rx * inv, ry * inv)
}

/// The angles a stage turns its vectors by, particle by particle.
pub trait Angles {
    /// Particle k's angle.
    fn at(&self, k: usize) -> f64;
    /// The angles of particles k .. k + [`Lanes::N`] (lane by lane the bits of [`Angles::at`]).
    #[inline(always)]
    fn lanes<L: Lanes>(&self, k: usize) -> L {
        L::gather(|m| self.at(k + m))
    }
}

impl<F: Fn(usize) -> f64> Angles for F {
    #[inline(always)]
    fn at(&self, k: usize) -> f64 {
        self(k)
    }
}

/// The angles `dt w[k]` of a rate column `w` over a time `dt`, read in lanes as one load of
/// the column (not a gather of [`Lanes::N`] checked reads: 3 instructions per disk fewer in
/// the Euler step, cachegrind).
pub struct RateTimes<'a> {
    pub dt: f64,
    pub w: &'a [f64],
}

impl Angles for RateTimes<'_> {
    #[inline(always)]
    fn at(&self, k: usize) -> f64 {
        self.dt * self.w[k]
    }
    #[inline(always)]
    fn lanes<L: Lanes>(&self, k: usize) -> L {
        L::splat(self.dt) * L::load(&self.w[k..])
    }
}

/// The angles `h (w0[k] + w[k])` of two rate columns over a time `h` (Heun's corrector), read
/// in lanes as [`RateTimes`] is.
pub struct MeanRateTimes<'a> {
    pub h: f64,
    pub w0: &'a [f64],
    pub w: &'a [f64],
}

impl Angles for MeanRateTimes<'_> {
    #[inline(always)]
    fn at(&self, k: usize) -> f64 {
        self.h * (self.w0[k] + self.w[k])
    }
    #[inline(always)]
    fn lanes<L: Lanes>(&self, k: usize) -> L {
        L::splat(self.h) * (L::load(&self.w0[k..]) + L::load(&self.w[k..]))
    }
}

/// Turns every vector in place: `(ux[i], uy[i]) = rotate(ux[i], uy[i], phi(i))`,
/// `angle[i] += phi(i)`, [`Lanes::N`] particles at a time (packed square roots and divisions;
/// the same bits as [`rotate`]), the last ones alone. `shared` gives the factors of [`shared_turn`] when every
/// vector turns by the same angle (computed once): then each vector is [`apply_shared_turn`].
#[inline(always)]
pub fn rotate_columns<L: Lanes, P: Angles>(
    ux: &mut [f64],
    uy: &mut [f64],
    angle: &mut [f64],
    phi: P,
    shared: Option<(f64, f64)>,
) {
    turn::<L, true, P>(ux, uy, angle, phi, shared)
}

/// [`rotate_columns`] without the angles: for a stage that turns the orientations only (the
/// predictor of Heun's method).
#[inline(always)]
pub fn turn_columns<L: Lanes, P: Angles>(
    ux: &mut [f64],
    uy: &mut [f64],
    phi: P,
    shared: Option<(f64, f64)>,
) {
    turn::<L, false, P>(ux, uy, &mut [], phi, shared)
}

/// [`rotate_columns`], the angles only `WITH_ANGLE`.
#[inline(always)]
fn turn<L: Lanes, const WITH_ANGLE: bool, P: Angles>(
    ux: &mut [f64],
    uy: &mut [f64],
    angle: &mut [f64],
    phi: P,
    shared: Option<(f64, f64)>,
) {
    let n = ux.len();
    let uy = &mut uy[..n];
    let angle = if WITH_ANGLE { &mut angle[..n] } else { angle };
    let mut k = 0;
    while k + L::N <= n {
        let p = phi.lanes::<L>(k);
        let (ux0, uy0) = (L::load(&ux[k..]), L::load(&uy[k..]));
        let (rx, ry) = match shared {
            Some((c, s)) => apply_shared_turn_lanes(ux0, uy0, L::splat(c), L::splat(s)),
            None => {
                let (c, s) = rotation_factors_lanes(p);
                apply_rotation_lanes(ux0, uy0, c, s)
            }
        };
        rx.store(&mut ux[k..]);
        ry.store(&mut uy[k..]);
        if WITH_ANGLE {
            (L::load(&angle[k..]) + p).store(&mut angle[k..]);
        }
        k += L::N;
    }
    for k in k..n {
        let p = phi.at(k);
        (ux[k], uy[k]) = match shared {
            Some((c, s)) => apply_shared_turn(ux[k], uy[k], c, s),
            None => rotate(ux[k], uy[k], p),
        };
        if WITH_ANGLE {
            angle[k] += p;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Seven vectors (and fewer, for every length of the tail left to the scalar code) turned
    /// in lanes of type `L`: the bits of turning each alone.
    fn columns_turn_like_single_vectors_in<L: Lanes>() {
        let n = 7;
        let ux0: [f64; 7] = [1.0, 0.6, -0.8, 0.0, 0.28, -0.96, 0.6];
        let uy0: [f64; 7] = [0.0, 0.8, 0.6, 1.0, 0.96, 0.28, -0.8];
        let phis = [0.01, -0.02, 3e-4, 0.1, -1e-6, 0.05, 0.2];
        let (mut ux, mut uy, mut angle) = (ux0, uy0, [0.5; 7]);
        rotate_columns::<L, _>(&mut ux, &mut uy, &mut angle, |i| phis[i], None);
        for i in 0..n {
            let (x, y) = rotate(ux0[i], uy0[i], phis[i]);
            assert_eq!(
                (ux[i].to_bits(), uy[i].to_bits()),
                (x.to_bits(), y.to_bits())
            );
            assert_eq!(angle[i], 0.5 + phis[i]);
        }
        // One shared turn: each vector's bits are those of turning it alone.
        let f = shared_turn(0.03);
        let (mut ux, mut uy) = (ux0, uy0);
        rotate_columns::<L, _>(&mut ux, &mut uy, &mut angle, |_| 0.03, Some(f));
        for i in 0..n {
            let (x, y) = apply_shared_turn(ux0[i], uy0[i], f.0, f.1);
            assert_eq!(
                (ux[i].to_bits(), uy[i].to_bits()),
                (x.to_bits(), y.to_bits())
            );
        }
        // Without the angles: the same vectors, for each count from n - 3 to n.
        for m in n - 3..=n {
            let (mut ux, mut uy) = (ux0, uy0);
            turn_columns::<L, _>(&mut ux[..m], &mut uy[..m], |i| phis[i], None);
            for i in 0..n {
                let (x, y) = if i < m {
                    rotate(ux0[i], uy0[i], phis[i])
                } else {
                    (ux0[i], uy0[i])
                };
                assert_eq!(
                    (ux[i].to_bits(), uy[i].to_bits()),
                    (x.to_bits(), y.to_bits())
                );
            }
        }
    }

    #[test]
    fn columns_turn_like_single_vectors() {
        crate::lanes::in_each_lane_type!(columns_turn_like_single_vectors_in);
    }

    /// The rate columns' angles read in lanes: lane by lane the bits of the products and sums
    /// written out, at every start, and turning by them the bits of turning by those.
    fn rate_angles_in_lanes_are_their_scalar_angles_in<L: Lanes>() {
        let w0 = [0.3, -1.7e-3, 2.5, 0.0, -0.0, 7.0e-9, -4.0, 1.0 / 3.0];
        let w = [-0.2, 1.1, 5e-7, -0.0, 3.0, -2.0, 0.125, 0.7];
        let (dt, h) = (0.02, 0.01);
        let one = RateTimes { dt, w: &w };
        let two = MeanRateTimes { h, w0: &w0, w: &w };
        for k in 0..=w.len() - L::N {
            let (a, b) = (one.lanes::<L>(k), two.lanes::<L>(k));
            for m in 0..L::N {
                let i = k + m;
                assert_eq!(a.lane(m).to_bits(), (dt * w[i]).to_bits(), "{k} {m}");
                assert_eq!(
                    b.lane(m).to_bits(),
                    (h * (w0[i] + w[i])).to_bits(),
                    "{k} {m}"
                );
                assert_eq!(one.at(i).to_bits(), (dt * w[i]).to_bits());
                assert_eq!(two.at(i).to_bits(), (h * (w0[i] + w[i])).to_bits());
            }
        }
        // Seven vectors, so that the last ones take the scalar path.
        let (ux0, uy0) = ([0.6; 7], [0.8; 7]);
        let (mut ux, mut uy, mut angle) = (ux0, uy0, [0.0; 7]);
        let w = &w[..7];
        rotate_columns::<L, _>(&mut ux, &mut uy, &mut angle, RateTimes { dt, w }, None);
        for i in 0..7 {
            let (x, y) = rotate(ux0[i], uy0[i], dt * w[i]);
            assert_eq!(
                [ux[i], uy[i], angle[i]].map(f64::to_bits),
                [x, y, 0.0 + dt * w[i]].map(f64::to_bits)
            );
        }
    }

    #[test]
    fn rate_angles_in_lanes_are_their_scalar_angles() {
        crate::lanes::in_each_lane_type!(rate_angles_in_lanes_are_their_scalar_angles_in);
    }
    /// The shared turn keeps |u| = 1 to rounding however many steps it takes, turns by the
    /// angle of its factors, and its Newton step squares a deviation of |u|^2 from one.
    #[test]
    fn a_shared_turn_keeps_unit_length_and_its_angle_over_a_million_steps() {
        // A step rounds about eight times (the turn, |u|^2, the factor, the products): |u|^2
        // stays within 8 ulp of one, at the first steps as at the last.
        let bound = 8.0 * f64::EPSILON;
        let norm_error = |x: f64, y: f64| (x * x + y * y - 1.0).abs();
        // Disks at gdot = 1e-3, dt = 0.02 turn by -dt gdot / 2 per step.
        let phi = -1e-5;
        let (c, s) = shared_turn(phi);
        assert!(norm_error(c, s) <= 2.0 * f64::EPSILON);
        let per_step = libm::atan2(s, c);
        assert!((per_step - phi).abs() <= 2.0 * f64::EPSILON * phi.abs());
        let (mut x, mut y) = (0.6, 0.8);
        let start = libm::atan2(y, x);
        let steps = 1_000_000;
        for k in 0..steps {
            (x, y) = apply_shared_turn(x, y, c, s);
            assert!(
                norm_error(x, y) <= bound,
                "step {k}: |u|^2 - 1 = {}",
                x * x + y * y - 1.0
            );
        }
        // The angle: steps times the factors' angle, each step's rounding (below 2 ulp of one
        // in angle) adding up at worst.
        let two_pi = 2.0 * core::f64::consts::PI;
        let miss = libm::remainder(libm::atan2(y, x) - start - steps as f64 * per_step, two_pi);
        assert!(
            miss.abs() <= steps as f64 * 2.0 * f64::EPSILON,
            "angle off by {miss}"
        );
        // From |u|^2 = 1 + e the Newton step leaves -(3/4) e^2 (to 1%), then rounding.
        let e = 1e-6;
        let grow = libm::sqrt(1.0 + e);
        let (x1, y1) = apply_shared_turn(0.6 * grow, 0.8 * grow, c, s);
        let left = x1 * x1 + y1 * y1 - 1.0;
        assert!((left / (-0.75 * e * e) - 1.0).abs() < 0.01, "left {left}");
        let (x2, y2) = apply_shared_turn(x1, y1, c, s);
        assert!(norm_error(x2, y2) <= bound);
    }

    #[test]
    fn matches_trigonometry_to_seventh_order() {
        for &phi in &[1e-6, 1e-3, 0.02, 0.1, -0.05] {
            let (x, y) = rotate(1.0, 0.0, phi);
            let err = libm::atan2(y, x) - phi;
            // Leading error of the [3/3] Pade approximant: phi^7 / 100800.
            let bound =
                2.0 * libm::fabs(phi * phi * phi * phi * phi * phi * phi) / 100800.0 + 1e-16;
            assert!(err.abs() <= bound, "phi {phi}: err {err}");
            assert!(((x * x + y * y) - 1.0).abs() < 4e-16);
        }
    }
}
