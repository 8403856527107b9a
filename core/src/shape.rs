//! Geometry of a 2D spherocylinder (MODEL.md section 2): area and second moments.
//!
//! A spherocylinder of diameter D and spine length A = alpha D. Every quantity is written as a
//! D-independent factor times a power of D, so particles of different sizes share `beta` and the
//! host-rotation coefficients, and only the drag factors differ.

use core::f64::consts::PI;

/// Area per D^2: a / D^2 = alpha + pi/4.
pub fn area_factor(alpha: f64) -> f64 {
    alpha + PI / 4.0
}

/// I / D^2 with I = I_u + I_v the polar second moment per unit area about the centre.
pub fn polar_moment_factor(alpha: f64) -> f64 {
    let a = alpha;
    (8.0 * a * a * a + 6.0 * PI * a * a + 24.0 * a + 3.0 * PI) / (24.0 * (4.0 * a + PI))
}

/// dI / D^2 with dI = I_u - I_v.
pub fn moment_difference_factor(alpha: f64) -> f64 {
    let a = alpha;
    (8.0 * a * a * a + 6.0 * PI * a * a + 8.0 * a) / (24.0 * (4.0 * a + PI))
}

/// beta = dI / I, in [0, 1): the strength of the orientation-dependent host torque.
pub fn beta(alpha: f64) -> f64 {
    moment_difference_factor(alpha) / polar_moment_factor(alpha)
}

/// Fraction of the perimeter that is flat: alpha / (alpha + pi/2).
pub fn flat_fraction(alpha: f64) -> f64 {
    alpha / (alpha + PI / 2.0)
}

/// Per-particle constants of the overdamped dynamics, derived from the diameter (not state).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mobility {
    /// 1 / (k_d a_i).
    pub translational: f64,
    /// 1 / (k_d a_i I_i).
    pub rotational: f64,
}

impl Mobility {
    pub fn new(alpha: f64, diameter: f64) -> Self {
        let d2 = diameter * diameter;
        let area = area_factor(alpha) * d2;
        let moment = polar_moment_factor(alpha) * d2;
        Mobility {
            translational: 1.0 / (crate::K_D * area),
            rotational: 1.0 / (crate::K_D * area * moment),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// I_u and I_v from MODEL.md's a I_u, a I_v (integrals over the shape), D = 1.
    fn moments_from_integrals(alpha: f64) -> (f64, f64) {
        let (d, a) = (1.0, alpha);
        let area = a * d + PI * d * d / 4.0;
        let iu = (d * a * a * a / 12.0
            + PI * a * a * d * d / 16.0
            + a * d * d * d / 6.0
            + PI * d * d * d * d / 64.0)
            / area;
        let iv = (a * d * d * d / 12.0 + PI * d * d * d * d / 64.0) / area;
        (iu, iv)
    }

    #[test]
    fn closed_forms_match_the_integrals() {
        for &alpha in &[0.0, 0.001, 0.25, 1.0, 4.0, 10.0] {
            let (iu, iv) = moments_from_integrals(alpha);
            let i = polar_moment_factor(alpha);
            let di = moment_difference_factor(alpha);
            assert!((i - (iu + iv)).abs() < 1e-14 * i, "alpha {alpha}");
            assert!((di - (iu - iv)).abs() < 1e-14 * i, "alpha {alpha}");
            assert!((0.0..1.0).contains(&beta(alpha)));
        }
    }

    #[test]
    fn disk_limit() {
        assert!((polar_moment_factor(0.0) - 0.125).abs() < 1e-16);
        assert_eq!(moment_difference_factor(0.0), 0.0);
        assert_eq!(beta(0.0), 0.0);
        assert!((area_factor(0.0) - PI / 4.0).abs() < 1e-16);
    }
}
