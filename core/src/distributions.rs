//! Distributions accumulated over a run (MODEL.md section 5), only when a scene asks for them:
//! the contact-location density P(vartheta), the transverse density correlation C(y), the
//! distribution of particle angular velocities, and the waiting time of a particle to rotate by pi.
//!
//! Every one accumulates integer counts into storage lent by the caller, grouped into blocks of
//! equal numbers of samples (as [`crate::averages`] does for means), so that the shell can put
//! block error bars on every bin. Integer sums are exact: the accumulators are the same bits
//! whatever the order, and they checkpoint and resume exactly.

use glam::DVec2;

use crate::contact::{Contact, CROSSING_FRACTION};
use crate::error::Error;
use crate::observe::{Pair, PairObserver};

/// Complete blocks kept; when all are full, neighbours merge and the block length doubles.
pub const BLOCKS: usize = 16;
/// Words of a [`BlockedCounts`] header in its saved form.
const HEADER_WORDS: usize = 5;

/// Storage of counts: a lent slice in the core, a vector in the shell.
pub trait Words: AsRef<[u64]> + AsMut<[u64]> {}
impl<T: AsRef<[u64]> + AsMut<[u64]>> Words for T {}
/// Storage of per-particle values.
pub trait Column: AsRef<[f64]> + AsMut<[f64]> {}
impl<T: AsRef<[f64]> + AsMut<[f64]>> Column for T {}
/// Storage of layer counts.
pub trait Counts: AsRef<[u32]> + AsMut<[u32]> {}
impl<T: AsRef<[u32]> + AsMut<[u32]>> Counts for T {}

/// Integer counts per bin, in blocks of equal numbers of samples.
pub struct BlockedCounts<R> {
    /// (BLOCKS + 1) rows of `bins`: the complete blocks, then the current one.
    rows: R,
    bins: usize,
    filled: usize,
    block_len: u64,
    current_len: u64,
    samples: u64,
}

/// Words of storage of a [`BlockedCounts`] with `bins` bins.
pub const fn count_words(bins: usize) -> usize {
    (BLOCKS + 1) * bins
}

/// Words of the saved form of a [`BlockedCounts`] (header and rows).
pub const fn saved_words(bins: usize) -> usize {
    HEADER_WORDS + count_words(bins)
}

impl<R: Words> BlockedCounts<R> {
    pub fn new(mut rows: R, bins: usize) -> Result<Self, Error> {
        let len = rows.as_ref().len();
        if bins == 0 || len != count_words(bins) {
            return Err(Error::BufferLength {
                which: "distribution counts",
                have: len,
                need: count_words(bins.max(1)),
            });
        }
        rows.as_mut().fill(0);
        Ok(BlockedCounts {
            rows,
            bins,
            filled: 0,
            block_len: 1,
            current_len: 0,
            samples: 0,
        })
    }

    pub fn bins(&self) -> usize {
        self.bins
    }

    /// Adds `count` to `bin` of the current sample (bins past the end are ignored).
    #[inline]
    pub fn add(&mut self, bin: usize, count: u64) {
        if bin < self.bins {
            self.rows.as_mut()[BLOCKS * self.bins + bin] += count;
        }
    }

    /// Closes the current sample.
    pub fn end_sample(&mut self) {
        self.samples += 1;
        self.current_len += 1;
        if self.current_len < self.block_len {
            return;
        }
        let b = self.bins;
        let (blocks, current) = self.rows.as_mut().split_at_mut(BLOCKS * b);
        blocks[self.filled * b..(self.filled + 1) * b].copy_from_slice(current);
        current.fill(0);
        self.current_len = 0;
        self.filled += 1;
        if self.filled == BLOCKS {
            for k in 0..BLOCKS / 2 {
                for m in 0..b {
                    blocks[k * b + m] = blocks[2 * k * b + m] + blocks[(2 * k + 1) * b + m];
                }
            }
            blocks[(BLOCKS / 2) * b..].fill(0);
            self.filled = BLOCKS / 2;
            self.block_len *= 2;
        }
    }

    /// Samples closed so far.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// Complete blocks and the samples in each.
    pub fn filled(&self) -> (usize, u64) {
        (self.filled, self.block_len)
    }

    /// The counts of complete block `k`.
    pub fn block(&self, k: usize) -> &[u64] {
        &self.rows.as_ref()[k * self.bins..(k + 1) * self.bins]
    }

    /// Counts of every closed and open sample in `bin`.
    pub fn total(&self, bin: usize) -> u64 {
        let rows = self.rows.as_ref();
        (0..=BLOCKS).map(|k| rows[k * self.bins + bin]).sum()
    }

    /// Writes the accumulator into `out` (exactly [`saved_words`] long).
    pub fn save(&self, out: &mut [u64]) {
        out[0] = self.bins as u64;
        out[1] = self.filled as u64;
        out[2] = self.block_len;
        out[3] = self.current_len;
        out[4] = self.samples;
        out[HEADER_WORDS..].copy_from_slice(self.rows.as_ref());
    }

    /// Restores an accumulator saved by [`BlockedCounts::save`] with the same number of bins.
    pub fn load(&mut self, words: &[u64]) -> Result<(), Error> {
        let bad = Error::BadHeader {
            what: "saved distribution counts do not fit this scene's distribution",
        };
        if words.len() != saved_words(self.bins) || words[0] != self.bins as u64 {
            return Err(bad);
        }
        let (filled, block_len, current_len) = (words[1] as usize, words[2], words[3]);
        if filled >= BLOCKS
            || block_len == 0
            || !block_len.is_power_of_two()
            || current_len >= block_len
        {
            return Err(bad);
        }
        self.filled = filled;
        self.block_len = block_len;
        self.current_len = current_len;
        self.samples = words[4];
        self.rows.as_mut().copy_from_slice(&words[HEADER_WORDS..]);
        Ok(())
    }
}

/// The fraction of a spherocylinder's surface (half perimeter, by symmetry) whose polar angle,
/// seen from the centre and measured from the spine, is below `theta` (0..pi). Shape: spine
/// A = alpha D, caps of radius D/2; alpha = 0 is a circle (the fraction is theta/pi).
pub fn surface_fraction_below(alpha: f64, theta: f64) -> f64 {
    let (a, r) = (0.5 * alpha, 0.5);
    let half = core::f64::consts::PI * r + 2.0 * a;
    let pi = core::f64::consts::PI;
    let theta = theta.clamp(0.0, pi);
    // Arc length from the tip (theta = 0) to the surface point at polar angle t <= pi/2.
    let upto = |t: f64| -> f64 {
        let corner = libm::atan2(r, a);
        if t <= corner {
            // On the cap: the ray at angle t meets the circle of radius r about (a, 0) at
            // distance s = a cos t + sqrt(r^2 - a^2 sin^2 t); the cap angle is phi.
            let (st, ct) = (libm::sin(t), libm::cos(t));
            let s = a * ct + crate::lanes::sqrt(r * r - a * a * st * st);
            r * libm::atan2(s * st, s * ct - a)
        } else {
            // On the flat side at height r: x = r cot t.
            r * 0.5 * pi + (a - r * libm::cos(t) / libm::sin(t))
        }
    };
    let length = if theta <= 0.5 * pi {
        upto(theta)
    } else {
        half - upto(pi - theta)
    };
    (length / half).clamp(0.0, 1.0)
}

/// Polar angle (0..pi) of the surface point `c` (relative to the centre) from the axis `u`.
#[inline]
fn polar_angle(c: DVec2, u: DVec2) -> f64 {
    libm::atan2((c.x * u.y - c.y * u.x).abs(), c.x * u.x + c.y * u.y)
}

/// P(vartheta): where on their surfaces particles touch. Every contact adds the polar angle of
/// its surface point on each of the two particles (the point of each surface on the line between
/// the closest spine points), in `bins` equal bins over 0..pi. One sample is one observed
/// configuration. Crossed spines (r = 0) have no direction and are left out.
pub struct ContactAngles<R> {
    pub counts: BlockedCounts<R>,
}

impl<R: Words> ContactAngles<R> {
    pub fn new(rows: R, bins: usize) -> Result<Self, Error> {
        Ok(ContactAngles {
            counts: BlockedCounts::new(rows, bins)?,
        })
    }

    fn bin_of(&self, theta: f64) -> usize {
        let b = self.counts.bins();
        let k = (theta / core::f64::consts::PI * b as f64) as usize;
        k.min(b - 1)
    }
}

impl<R: Words> PairObserver for ContactAngles<R> {
    const ACTIVE: bool = true;

    fn contact(&mut self, p: &Pair, c: &Contact) {
        if c.r <= CROSSING_FRACTION * c.d {
            return;
        }
        let n = c.force / c.force.length();
        // Closest spine points: p_i = r_i + arm_i, p_j = r_i + arm_i - w (w = r n), so
        // arm_j = arm_i - w - dr.
        let arm_j = c.arm_i - n * c.r - p.dr;
        let ci = c.arm_i - n * (0.5 * p.di);
        let cj = arm_j + n * (0.5 * p.dj);
        let (bi, bj) = (
            self.bin_of(polar_angle(ci, p.ui)),
            self.bin_of(polar_angle(cj, p.uj)),
        );
        self.counts.add(bi, 1);
        self.counts.add(bj, 1);
    }
}

/// Layer width of C(y) (MODEL.md section 5): 0.01 for alpha <= 0.01, else 0.025 (units of D_s).
pub fn layer_width(alpha: f64) -> f64 {
    if alpha <= 0.01 {
        0.01
    } else {
        0.025
    }
}

/// The number of layers of width close to `width` that tile a box of height `ly` exactly.
pub fn layers(ly: f64, width: f64) -> usize {
    let m = libm::round(ly / width);
    if m < 2.0 {
        2
    } else {
        m as usize
    }
}

/// C(y): counts of particle centres in M layers spanning the box, and per sample the sums
/// sum_k c_k c_(k+m) (periodic in k) for lags m = 0..=M/2. With n = N/(L_x L_y) and Dy = L_y/M,
/// C(m Dy) = (<sum_k c_k c_(k+m)> - N^2/M) / (N Dy), which is MODEL.md's
/// `(L_x/(n L_y)) Integral dy' [<n(y + y') n(y')> - <n>^2]` on the layers.
pub struct LayerCorrelation<L, R> {
    layer: L,
    pub sums: BlockedCounts<R>,
    /// Height of the box the layers were made for.
    pub ly: f64,
}

/// Lags of C(y) for M layers.
pub const fn lags(layers: usize) -> usize {
    layers / 2 + 1
}

impl<L: Counts, R: Words> LayerCorrelation<L, R> {
    pub fn new(layer: L, rows: R, ly: f64) -> Result<Self, Error> {
        let m = layer.as_ref().len();
        if m < 2 {
            return Err(Error::BufferLength {
                which: "correlation layers",
                have: m,
                need: 2,
            });
        }
        Ok(LayerCorrelation {
            layer,
            sums: BlockedCounts::new(rows, lags(m))?,
            ly,
        })
    }

    pub fn layers(&self) -> usize {
        self.layer.as_ref().len()
    }

    /// Adds one configuration: centre heights `y` (in -L_y/2..L_y/2) in a box of height `ly`.
    pub fn observe(&mut self, y: &[f64], ly: f64) -> Result<(), Error> {
        if ly != self.ly {
            return Err(Error::InvalidParameter {
                name: "box height for C(y)",
                value: ly,
                allowed: "the box height the layers were made for (C(y) needs a fixed box)",
            });
        }
        let layer = self.layer.as_mut();
        let m = layer.len();
        layer.fill(0);
        for &yi in y {
            let k = ((yi / ly + 0.5) * m as f64) as isize;
            layer[k.clamp(0, m as isize - 1) as usize] += 1;
        }
        for lag in 0..lags(m) {
            let mut s: u64 = 0;
            for k in 0..m {
                let k2 = if k + lag >= m { k + lag - m } else { k + lag };
                s += layer[k] as u64 * layer[k2] as u64;
            }
            self.sums.add(lag, s);
        }
        self.sums.end_sample();
        Ok(())
    }
}

/// Histogram of values over an interval in equal bins, with one underflow and one overflow bin
/// (bins 0 and bins + 1).
pub struct ValueHistogram<R> {
    pub counts: BlockedCounts<R>,
    pub lo: f64,
    pub hi: f64,
}

impl<R: Words> ValueHistogram<R> {
    pub fn new(rows: R, bins: usize, lo: f64, hi: f64) -> Result<Self, Error> {
        if !(lo < hi && lo.is_finite() && hi.is_finite()) {
            return Err(Error::InvalidParameter {
                name: "histogram range",
                value: hi - lo,
                allowed: "finite lo < hi",
            });
        }
        Ok(ValueHistogram {
            counts: BlockedCounts::new(rows, bins + 2)?,
            lo,
            hi,
        })
    }

    #[inline]
    pub fn add(&mut self, v: f64) {
        let bins = self.counts.bins() - 2;
        let bin = if v < self.lo {
            0
        } else if v >= self.hi {
            bins + 1
        } else {
            let k = ((v - self.lo) / (self.hi - self.lo) * bins as f64) as usize;
            1 + k.min(bins - 1)
        };
        self.counts.add(bin, 1);
    }
}

/// The strain a particle takes to rotate by pi: each particle's accumulated angle is watched at
/// every sample; each time it passes a new multiple of pi (in either direction) the strain since
/// the last passage enters a histogram of log10(strain) (resolution: the sample interval).
pub struct FlipTimes<C, R> {
    /// Per particle: the multiple of pi last passed (as f64) and the strain then (NaN: none yet).
    last_index: C,
    last_strain: C,
    pub histogram: ValueHistogram<R>,
}

impl<C: Column, R: Words> FlipTimes<C, R> {
    pub fn new(
        mut last_index: C,
        mut last_strain: C,
        histogram: ValueHistogram<R>,
    ) -> Result<Self, Error> {
        if last_index.as_ref().len() != last_strain.as_ref().len() {
            return Err(Error::BufferLength {
                which: "flip-time particle columns",
                have: last_strain.as_ref().len(),
                need: last_index.as_ref().len(),
            });
        }
        last_index.as_mut().fill(f64::NAN);
        last_strain.as_mut().fill(f64::NAN);
        Ok(FlipTimes {
            last_index,
            last_strain,
            histogram,
        })
    }

    /// Adds one configuration: accumulated angles and the strain.
    pub fn observe(&mut self, angles: &[f64], strain: f64) {
        let (index, since) = (self.last_index.as_mut(), self.last_strain.as_mut());
        for (i, &a) in angles.iter().enumerate() {
            let k = libm::floor(a / core::f64::consts::PI);
            let last = index[i];
            if last.is_nan() {
                // The first sample: start the clock at the first passage seen from here on.
                index[i] = k;
            } else if k != last {
                if !since[i].is_nan() {
                    self.histogram.add(libm::log10(strain - since[i]));
                }
                index[i] = k;
                since[i] = strain;
            }
        }
        self.histogram.counts.end_sample();
    }

    /// The per-particle state as words (for checkpoints): indices, then strains, as f64 bits.
    pub fn save_particles(&self, out: &mut [u64]) {
        let (index, since) = (self.last_index.as_ref(), self.last_strain.as_ref());
        let n = index.len();
        for i in 0..n {
            out[i] = index[i].to_bits();
            out[n + i] = since[i].to_bits();
        }
    }

    pub fn load_particles(&mut self, words: &[u64]) -> Result<(), Error> {
        let (index, since) = (self.last_index.as_mut(), self.last_strain.as_mut());
        let n = index.len();
        if words.len() != 2 * n {
            return Err(Error::BadHeader {
                what: "saved flip-time columns do not fit this scene",
            });
        }
        for i in 0..n {
            index[i] = f64::from_bits(words[i]);
            since[i] = f64::from_bits(words[n + i]);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_merge_and_keep_every_count() {
        let mut rows = [0u64; count_words(3)];
        let mut c = BlockedCounts::new(&mut rows[..], 3).unwrap();
        for s in 0..100u64 {
            c.add((s % 3) as usize, s);
            c.end_sample();
        }
        let total: u64 = (0..3).map(|b| c.total(b)).sum();
        assert_eq!(total, (0..100).sum::<u64>());
        let (filled, len) = c.filled();
        // 16 blocks of 1, merged to 8 of 2 at 16 samples, to 8 of 4 at 32, to 8 of 8 at 64;
        // then 4 more blocks of 8 and 4 samples in the current block.
        assert_eq!((filled, len, c.current_len), (12, 8, 4));
        // Block 0 holds samples 0..8, block 11 samples 88..96.
        assert_eq!(c.block(0).iter().sum::<u64>(), (0..8).sum::<u64>());
        assert_eq!(c.block(11).iter().sum::<u64>(), (88..96).sum::<u64>());
        let mut saved = [0u64; saved_words(3)];
        c.save(&mut saved);
        let mut rows2 = [0u64; count_words(3)];
        let mut d = BlockedCounts::new(&mut rows2[..], 3).unwrap();
        d.load(&saved).unwrap();
        assert_eq!(d.filled(), c.filled());
        assert_eq!((0..3).map(|b| d.total(b)).sum::<u64>(), total);
        saved[2] = 3; // not a power of two
        assert!(d.load(&saved).is_err());
    }

    #[test]
    fn surface_fraction_of_a_disk_is_the_angle_over_pi_and_of_a_rod_is_continuous() {
        for k in 0..=10 {
            let t = k as f64 * 0.1 * core::f64::consts::PI;
            assert!((surface_fraction_below(0.0, t) - k as f64 * 0.1).abs() < 1e-14);
        }
        // alpha = 1: half perimeter pi/2 + 1; the caps are pi/4 each, the flat side 1.
        let a = 1.0;
        let corner = libm::atan2(0.5, 0.5);
        let half = core::f64::consts::PI * 0.5 + a;
        let at = surface_fraction_below(a, corner);
        assert!(
            (at - core::f64::consts::PI * 0.25 / half).abs() < 1e-12,
            "{at}"
        );
        let mut last = 0.0;
        for k in 0..=1000 {
            let f = surface_fraction_below(a, k as f64 * core::f64::consts::PI / 1000.0);
            assert!(
                f >= last && f - last < 0.01,
                "monotone and continuous at {k}"
            );
            last = f;
        }
        assert!((surface_fraction_below(a, core::f64::consts::PI) - 1.0).abs() < 1e-15);
        assert!((surface_fraction_below(a, 0.5 * core::f64::consts::PI) - 0.5).abs() < 1e-12);
    }
}
