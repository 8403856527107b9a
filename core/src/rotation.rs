//! Rotating a unit vector by a small angle without trigonometry (DESIGN.md rule 1).
//!
//! e^{i phi} is replaced by its [3/3] Pade approximant P(i phi) / P(-i phi) with
//! P(z) = 1 + z/2 + z^2/10 + z^3/120. For real phi the denominator is the conjugate of the
//! numerator, so the factor has modulus one exactly and its angle is phi + O(phi^7): far below
//! the error of any integrator for the per-step angles of a run (|phi| << 1). Only + - * / sqrt
//! are used, so the result is bit-reproducible. The vector is renormalised after the rotation so
//! that rounding cannot make |u| drift over 10^10 steps.

/// Rotates (ux, uy) counter-clockwise by `phi` radians.
#[inline(always)]
pub fn rotate(ux: f64, uy: f64, phi: f64) -> (f64, f64) {
    let (c, s) = rotation_factors(phi);
    apply_rotation(ux, uy, c, s)
}

/// The cosine and sine of the Pade rotation by `phi` (what [`rotate`] uses).
#[inline(always)]
pub fn rotation_factors(phi: f64) -> (f64, f64) {
    let phi2 = phi * phi;
    let pr = 1.0 - phi2 * (1.0 / 10.0);
    let pi = phi * (0.5 - phi2 * (1.0 / 120.0));
    let m = pr * pr + pi * pi;
    ((pr * pr - pi * pi) / m, (2.0 * pr * pi) / m)
}

/// Rotates (ux, uy) by the factors of [`rotation_factors`] and renormalises: [`rotate`] when
/// many vectors turn by the same angle (the same bits, the factors computed once).
#[inline(always)]
pub fn apply_rotation(ux: f64, uy: f64, c: f64, s: f64) -> (f64, f64) {
    let rx = c * ux - s * uy;
    let ry = s * ux + c * uy;
    let norm = libm::sqrt(rx * rx + ry * ry);
    (rx / norm, ry / norm)
}

#[cfg(test)]
mod tests {
    use super::*;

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
