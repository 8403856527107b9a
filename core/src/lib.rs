//! shearsim-core: the whole physics of shearsim, `#![no_std]`, without allocation and without I/O.
//!
//! The caller (the `shearsim` shell, a test, a benchmark) owns all memory: it asks this crate how
//! many `f64` and `u32` words a scene needs ([`sim::Layout`]), allocates them once, and lends them
//! to a [`sim::Sim`]. Every number that feeds the state is computed with IEEE-exact operations
//! (`+ - * / sqrt`) in a canonical order, so a run is bit-for-bit reproducible across platforms,
//! optimisation levels, neighbour-list settings and resumes (see DESIGN.md, determinism rules).
#![no_std]
// Only `lanes` (packed IEEE arithmetic through intrinsics) and the calls of the step's AVX2 copy
// (`#[target_feature]` functions in `sim` and `parallel`) may use `unsafe`.
#![deny(unsafe_code)]
// Structure-of-arrays loops index several parallel columns by particle: an index reads best.
#![allow(clippy::needless_range_loop)]

#[cfg(target_endian = "big")]
compile_error!("shearsim-core hashes and checkpoints native little-endian bytes; big-endian targets are not supported");

pub mod averages;
pub mod contact;
pub mod distributions;
pub mod dynamics;
pub mod error;
pub mod hash;
pub mod implicit;
pub mod init;
pub mod lanes;
pub mod lees_edwards;
pub mod neighbours;
pub mod observe;
pub mod parallel;
pub mod rotation;
pub mod shape;
pub mod sim;
pub mod spine_distance;
pub mod state;

pub use error::Error;

/// Elastic stiffness k_e (MODEL.md section 1): the unit of energy.
pub const K_E: f64 = 1.0;
/// Drag coefficient k_d (MODEL.md section 1): with k_e and D_s it sets the time unit t0 = 1.
pub const K_D: f64 = 1.0;

/// Helpers of the unit tests.
#[cfg(test)]
pub(crate) mod testing {
    /// A generator of uniform numbers in [0, 1) (a 64-bit linear congruential generator).
    pub fn uniform(seed: u64) -> impl FnMut() -> f64 {
        let mut state = seed;
        move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        }
    }
}
