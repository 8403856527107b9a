//! Initial configurations: compositions, the box for a packing fraction, random draws.
//!
//! Randomness enters only here (DESIGN.md rule 4), from rand_pcg's Pcg64 seeded by the scene.
//! Uniform numbers are built from the top 53 bits of a u64, orientations by rejection from the
//! unit disk: no trigonometry, so every platform draws the same bits.

use rand_core::Rng;

use crate::error::Error;
use crate::shape;

/// Size ratio of the big to the small particles in the paper's bidisperse mixture.
pub const SIZE_RATIO: f64 = 1.4;

/// Which particle is big.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Composition {
    /// Small, big, small, big, ... by index (the paper's 50:50 mixture).
    Alternating,
    /// Every particle small (monodisperse).
    Monodisperse,
}

/// Writes the diameters: small = 1, big = `ratio`.
pub fn diameters(composition: Composition, ratio: f64, out: &mut [f64]) -> Result<(), Error> {
    if !(ratio >= 1.0 && ratio.is_finite()) {
        return Err(Error::InvalidParameter {
            name: "size_ratio",
            value: ratio,
            allowed: "a finite value >= 1",
        });
    }
    for (i, d) in out.iter_mut().enumerate() {
        *d = match composition {
            Composition::Alternating if i % 2 == 1 => ratio,
            _ => 1.0,
        };
    }
    Ok(())
}

/// Side of the square box holding these particles at packing fraction `phi`.
pub fn box_length(phi: f64, alpha: f64, diameters: &[f64]) -> Result<f64, Error> {
    if !(phi > 0.0 && phi < 1.0) {
        return Err(Error::InvalidParameter {
            name: "phi",
            value: phi,
            allowed: "0 < phi < 1",
        });
    }
    if !(alpha >= 0.0 && alpha.is_finite()) {
        return Err(Error::InvalidParameter {
            name: "alpha",
            value: alpha,
            allowed: "a finite value >= 0",
        });
    }
    let mut area = 0.0;
    for &d in diameters {
        area += shape::area_factor(alpha) * d * d;
    }
    Ok(crate::lanes::sqrt(area / phi))
}

/// A uniform number in [0, 1) with 53 random bits.
#[inline]
pub fn uniform<R: Rng>(rng: &mut R) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
}

/// A uniformly distributed unit vector (rejection from the unit disk).
pub fn unit_vector<R: Rng>(rng: &mut R) -> (f64, f64) {
    loop {
        let a = 2.0 * uniform(rng) - 1.0;
        let b = 2.0 * uniform(rng) - 1.0;
        let r2 = a * a + b * b;
        // The lower bound keeps the normalisation accurate; it removes no direction.
        if r2 <= 1.0 && r2 > 1e-4 {
            let r = crate::lanes::sqrt(r2);
            return (a / r, b / r);
        }
    }
}
