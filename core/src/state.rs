//! The state: one Pod header plus one `f64` arena holding every structure-of-arrays column.
//!
//! Everything that determines the future of a run lives here and nowhere else (DESIGN.md rule 3):
//! positions, orientations (unit vectors), the accumulated rotation angle of each particle, the
//! particle diameters, the clock, the strain and the Lees-Edwards image offset. A checkpoint is
//! these bytes; the state hash is computed over them.

use bytemuck::{Pod, Zeroable};

use crate::error::Error;
use crate::hash::Fnv1a64;

/// Eight bytes that open every state header: "SHRSIM" + layout major version.
pub const MAGIC: u64 = u64::from_le_bytes(*b"SHRSIM\0\x01");
/// Version of the header and arena layout. Bump when either changes.
pub const LAYOUT_VERSION: u32 = 2;

/// Columns of the 2D arena, each `n` long, in this order.
pub const COLUMNS_2D: [&str; 6] = ["x", "y", "ux", "uy", "angle", "diameter"];

/// The fixed-size part of the state. `#[repr(C)]`, no padding, every field 8-byte aligned.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct Header {
    pub magic: u64,
    pub layout_version: u32,
    /// Spatial dimension (2).
    pub dim: u32,
    /// Number of particles.
    pub n: u64,
    /// Completed steps.
    pub step: u64,
    /// Simulated time in units of t0.
    pub time: f64,
    /// Total accumulated strain gamma (never wrapped).
    pub strain: f64,
    /// Lees-Edwards image offset as a fraction of the box length, kept in [-1/2, 1/2).
    pub le_offset: f64,
    /// Box lengths.
    pub lx: f64,
    pub ly: f64,
    /// Asphericity alpha = A / D, the same for all particles.
    pub alpha: f64,
    /// The seed the initial configuration was drawn from (recorded, never used again).
    pub seed: u64,
    /// The time step: the scene's for fixed-step schemes, the next proposed one for adaptive
    /// schemes (0 in a new header: the scene's dt is taken).
    pub dt: f64,
    /// Steps rejected by an adaptive scheme's error control or stability guard.
    pub rejected: u64,
}

impl Header {
    /// A header for `n` particles in 2D in an `l` x `l` box, at step 0.
    pub fn new_2d(n: usize, l: f64, alpha: f64, seed: u64) -> Self {
        Header {
            magic: MAGIC,
            layout_version: LAYOUT_VERSION,
            dim: 2,
            n: n as u64,
            step: 0,
            time: 0.0,
            strain: 0.0,
            le_offset: 0.0,
            lx: l,
            ly: l,
            alpha,
            seed,
            dt: 0.0,
            rejected: 0,
        }
    }

    /// Number of `f64` words the arena of this header needs.
    pub fn arena_len(&self) -> usize {
        COLUMNS_2D.len() * self.n as usize
    }

    /// Checks that the header describes a state this build understands.
    pub fn validate(&self) -> Result<(), Error> {
        if self.magic != MAGIC {
            return Err(Error::BadHeader {
                what: "magic bytes are not a shearsim state",
            });
        }
        if self.layout_version != LAYOUT_VERSION {
            return Err(Error::BadHeader {
                what: "state layout version differs from this build's",
            });
        }
        if self.dim != 2 {
            return Err(Error::BadHeader {
                what: "dimension is not 2",
            });
        }
        if self.n < 2 {
            return Err(Error::BadHeader {
                what: "fewer than 2 particles",
            });
        }
        Ok(())
    }
}

/// Read-only views of the 2D columns.
#[derive(Clone, Copy)]
pub struct Columns<'a> {
    pub x: &'a [f64],
    pub y: &'a [f64],
    pub ux: &'a [f64],
    pub uy: &'a [f64],
    pub angle: &'a [f64],
    pub diameter: &'a [f64],
}

/// Mutable views of the 2D columns.
pub struct ColumnsMut<'a> {
    pub x: &'a mut [f64],
    pub y: &'a mut [f64],
    pub ux: &'a mut [f64],
    pub uy: &'a mut [f64],
    pub angle: &'a mut [f64],
    pub diameter: &'a mut [f64],
}

impl<'a> ColumnsMut<'a> {
    /// Splits an arena of exactly `6 n` words into its columns.
    pub fn split(arena: &'a mut [f64], n: usize) -> Result<Self, Error> {
        let need = COLUMNS_2D.len() * n;
        if arena.len() != need {
            return Err(Error::BufferLength {
                which: "state arena",
                have: arena.len(),
                need,
            });
        }
        let (x, rest) = arena.split_at_mut(n);
        let (y, rest) = rest.split_at_mut(n);
        let (ux, rest) = rest.split_at_mut(n);
        let (uy, rest) = rest.split_at_mut(n);
        let (angle, diameter) = rest.split_at_mut(n);
        Ok(ColumnsMut {
            x,
            y,
            ux,
            uy,
            angle,
            diameter,
        })
    }

    pub fn view(&self) -> Columns<'_> {
        Columns {
            x: self.x,
            y: self.y,
            ux: self.ux,
            uy: self.uy,
            angle: self.angle,
            diameter: self.diameter,
        }
    }
}

impl<'a> Columns<'a> {
    pub fn split(arena: &'a [f64], n: usize) -> Result<Self, Error> {
        let need = COLUMNS_2D.len() * n;
        if arena.len() != need {
            return Err(Error::BufferLength {
                which: "state arena",
                have: arena.len(),
                need,
            });
        }
        let (x, rest) = arena.split_at(n);
        let (y, rest) = rest.split_at(n);
        let (ux, rest) = rest.split_at(n);
        let (uy, rest) = rest.split_at(n);
        let (angle, diameter) = rest.split_at(n);
        Ok(Columns {
            x,
            y,
            ux,
            uy,
            angle,
            diameter,
        })
    }

    /// The columns in arena order, for hashing and writing.
    pub fn in_order(&self) -> [&'a [f64]; 6] {
        [self.x, self.y, self.ux, self.uy, self.angle, self.diameter]
    }
}

/// The 64-bit state hash: FNV-1a over the header bytes followed by the arena bytes.
pub fn state_hash(header: &Header, columns: Columns<'_>) -> u64 {
    let mut h = Fnv1a64::default();
    h.write(bytemuck::bytes_of(header));
    for col in columns.in_order() {
        h.write(bytemuck::cast_slice(col));
    }
    h.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_has_no_padding() {
        assert_eq!(core::mem::size_of::<Header>(), 13 * 8);
    }

    #[test]
    fn hash_sees_every_column_and_the_header() {
        let n = 3;
        let mut arena = [0.0f64; 18];
        let header = Header::new_2d(n, 10.0, 1.0, 7);
        let base = state_hash(&header, Columns::split(&arena, n).unwrap());
        for k in 0..arena.len() {
            let old = arena[k];
            arena[k] = f64::from_bits(old.to_bits() ^ 1);
            assert_ne!(
                state_hash(&header, Columns::split(&arena, n).unwrap()),
                base,
                "word {k}"
            );
            arena[k] = old;
        }
        let mut h2 = header;
        h2.step = 1;
        assert_ne!(state_hash(&h2, Columns::split(&arena, n).unwrap()), base);
    }
}
