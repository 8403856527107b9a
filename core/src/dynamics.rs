//! Overdamped dynamics against an affinely deformed host fluid (MODEL.md section 2).
//!
//! Balancing the area-integrated drag -k_d (v_particle - G r) against the elastic force and torque
//! gives, with M_i = a_i (I_v 1 + dI u u^T) the second-moment tensor of particle i,
//!   dr_i/dt = G r_i + F_i / (k_d a_i)
//!   omega_i = [G_yx M_xx + (G_yy - G_xx) M_xy - G_xy M_yy] / (a_i I_i) + tau_i / (k_d a_i I_i).
//! One formula serves every traceless G: simple shear (only G_xy = gdot) gives
//! -gdot (1/2)(1 - beta cos 2 th), pure shear (G_xx = -G_yy = gdot/2) gives -(gdot/2) beta sin 2 th.

use crate::lanes::Lanes;
use crate::shape;

/// A traceless 2 x 2 velocity gradient G (G_yy = -G_xx), v_host(r) = G r.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HostFlow {
    pub gxx: f64,
    pub gxy: f64,
    pub gyx: f64,
}

impl HostFlow {
    /// Simple shear v = gdot y x (gdot = 0: no flow, relaxation).
    pub fn simple_shear(gdot: f64) -> Self {
        HostFlow {
            gxx: 0.0,
            gxy: gdot,
            gyx: 0.0,
        }
    }

    /// Pure shear at strain rate gdot: G_xx = -G_yy = gdot/2, so the box stretches as
    /// L_x = L_x(0) e^(g/2), L_y = L_y(0) e^(-g/2) with g = gdot t (MODEL.md section 3).
    pub fn pure_shear(gdot: f64) -> Self {
        HostFlow {
            gxx: 0.5 * gdot,
            gxy: 0.0,
            gyx: 0.0,
        }
    }

    /// The rate of strain that drives the Lees-Edwards offset.
    pub fn shear_rate(&self) -> f64 {
        self.gxy
    }

    /// The rate at which the box stretches along x (and shrinks along y): G_xx.
    pub fn stretch_rate(&self) -> f64 {
        self.gxx
    }

    /// The strain rate gdot: sqrt(2 E:E) with E the symmetric part of G, which is G_xy for
    /// simple shear (returned as given) and 2 G_xx for pure shear.
    pub fn strain_rate(&self) -> f64 {
        if self.gxx == 0.0 && self.gyx == 0.0 {
            self.gxy
        } else {
            let e = self.gxy + self.gyx;
            crate::lanes::sqrt(4.0 * self.gxx * self.gxx + e * e)
        }
    }

    /// Whether periodic boundaries exist for this G here: simple shear (G_xy only, Lees-Edwards)
    /// or pure shear (G_xx only, a deforming rectangle).
    pub fn has_boundaries(&self) -> bool {
        self.gyx == 0.0 && (self.gxx == 0.0 || self.gxy == 0.0)
    }

    #[inline(always)]
    pub fn velocity(&self, x: f64, y: f64) -> (f64, f64) {
        (self.gxx * x + self.gxy * y, self.gyx * x - self.gxx * y)
    }

    /// [`HostFlow::velocity`] at [`Lanes::N`] points, one per lane (the same operations).
    #[inline(always)]
    pub fn velocity_lanes<L: Lanes>(&self, x: L, y: L) -> (L, L) {
        let (gxx, gxy, gyx) = (L::splat(self.gxx), L::splat(self.gxy), L::splat(self.gyx));
        (gxx * x + gxy * y, gyx * x - gxx * y)
    }
}

/// Orientation-dependent host rotation, precomputed for one asphericity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HostRotation {
    /// I_v / I.
    iv_frac: f64,
    /// beta = dI / I.
    beta: f64,
}

impl HostRotation {
    pub fn new(alpha: f64) -> Self {
        let beta = shape::beta(alpha);
        HostRotation {
            iv_frac: 0.5 * (1.0 - beta),
            beta,
        }
    }

    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// Host angular velocity of a particle with orientation (ux, uy): the first term of omega.
    #[inline(always)]
    pub fn omega(&self, g: &HostFlow, ux: f64, uy: f64) -> f64 {
        let mxx = self.iv_frac + self.beta * ux * ux;
        let myy = self.iv_frac + self.beta * uy * uy;
        let mxy = self.beta * ux * uy;
        g.gyx * mxx - 2.0 * g.gxx * mxy - g.gxy * myy
    }

    /// [`HostRotation::omega`] of [`Lanes::N`] orientations, one per lane (the same
    /// operations).
    #[inline(always)]
    pub fn omega_lanes<L: Lanes>(&self, g: &HostFlow, ux: L, uy: L) -> L {
        let (iv_frac, beta) = (L::splat(self.iv_frac), L::splat(self.beta));
        let mxx = iv_frac + beta * ux * ux;
        let myy = iv_frac + beta * uy * uy;
        let mxy = beta * ux * uy;
        let two_gxx = L::splat(2.0 * g.gxx);
        L::splat(g.gyx) * mxx - two_gxx * mxy - L::splat(g.gxy) * myy
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn general_formula_reproduces_simple_and_pure_shear() {
        for &alpha in &[0.0, 0.25, 1.0, 4.0] {
            let h = HostRotation::new(alpha);
            let b = shape::beta(alpha);
            for k in 0..16 {
                let th = k as f64 * 0.4;
                let (ux, uy) = (libm::cos(th), libm::sin(th));
                let simple = h.omega(&HostFlow::simple_shear(1.0), ux, uy);
                assert!((simple + 0.5 * (1.0 - b * libm::cos(2.0 * th))).abs() < 1e-14);
                let pure = HostFlow {
                    gxx: 0.5,
                    gxy: 0.0,
                    gyx: 0.0,
                };
                assert!((h.omega(&pure, ux, uy) + 0.5 * b * libm::sin(2.0 * th)).abs() < 1e-14);
            }
        }
    }

    /// Simple, pure and a general traceless gradient; points and orientations of all signs,
    /// lane m holding the m-th of four (x, y) and (ux, uy) made from one number.
    fn lanes_have_the_scalar_bits_in<L: Lanes>() {
        let flows = [
            HostFlow::simple_shear(4e-7),
            HostFlow::pure_shear(1e-3),
            HostFlow {
                gxx: 0.3,
                gxy: -1.7,
                gyx: 0.45,
            },
        ];
        for g in flows {
            for &alpha in &[0.0, 0.001, 1.0, 4.0] {
                let h = HostRotation::new(alpha);
                for k in 0..40 {
                    let (a, b) = (k as f64 * 0.37 - 7.0, 5.0 - k as f64 * 0.29);
                    let (ux, uy) = (libm::cos(a), libm::sin(a));
                    let points = [(a, b), (b, -a), (-a, 0.5 * b), (1e-9 * b, -0.0)];
                    let turns = [(ux, uy), (uy, -ux), (-ux, uy), (-uy, -ux)];
                    let at = |m: usize| points[m % 4];
                    let (vx, vy) = g.velocity_lanes(L::gather(|m| at(m).0), L::gather(|m| at(m).1));
                    let (tx, ty) = (L::gather(|m| turns[m % 4].0), L::gather(|m| turns[m % 4].1));
                    let w = h.omega_lanes(&g, tx, ty);
                    for m in 0..L::N {
                        let (sx, sy) = g.velocity(at(m).0, at(m).1);
                        let sw = h.omega(&g, turns[m % 4].0, turns[m % 4].1);
                        assert_eq!(
                            [vx.lane(m), vy.lane(m), w.lane(m)].map(f64::to_bits),
                            [sx, sy, sw].map(f64::to_bits)
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn lanes_have_the_scalar_bits() {
        crate::lanes::in_each_lane_type!(lanes_have_the_scalar_bits_in);
    }
}
