//! Run averages with block-averaged error bars, in fixed memory (heapless), no allocation.
//!
//! Samples are grouped into consecutive blocks; when all `B` blocks are full, neighbouring blocks
//! are merged and the block length doubles, so any run length fits in B blocks of equal length.
//! The error of a mean is the standard error of the block means; the error of a function of
//! several means (the tensor S2, th2, mu) is the delete-one-block jackknife. Only complete blocks
//! enter the errors; every sample enters the means.

use heapless::Vec as FixedVec;

use crate::observe::Sample;

/// A mean with its error bar (NaN when fewer than two complete blocks exist).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    pub mean: f64,
    pub error: f64,
}

/// Joint block sums of `Q` quantities.
#[derive(Clone, Debug)]
pub struct Blocks<const Q: usize, const B: usize> {
    sums: FixedVec<[f64; Q], B>,
    block_len: u64,
    current: [f64; Q],
    current_len: u64,
    total: [f64; Q],
    count: u64,
}

impl<const Q: usize, const B: usize> Default for Blocks<Q, B> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const Q: usize, const B: usize> Blocks<Q, B> {
    /// Number of u64 words of [`Blocks::save`].
    pub const WORDS: usize = 4 + B * Q + 2 * Q;

    /// Writes the accumulator as u64 words (f64 as bits) into `out` (exactly `WORDS` long).
    pub fn save(&self, out: &mut [u64]) {
        let mut w = Words::new(out);
        w.put(self.sums.len() as u64);
        w.put(self.block_len);
        w.put(self.current_len);
        w.put(self.count);
        for k in 0..B {
            for q in 0..Q {
                w.put(self.sums.get(k).map_or(0.0, |b| b[q]).to_bits());
            }
        }
        for q in 0..Q {
            w.put(self.current[q].to_bits());
            w.put(self.total[q].to_bits());
        }
    }

    /// Reads an accumulator written by [`Blocks::save`]; `None` if the words cannot be one.
    pub fn load(words: &[u64]) -> Option<Self> {
        if words.len() != Self::WORDS {
            return None;
        }
        let mut r = words.iter().copied();
        let mut next = || r.next().unwrap_or(0);
        let nb = next() as usize;
        let (block_len, current_len, count) = (next(), next(), next());
        if nb >= B || block_len == 0 || !block_len.is_power_of_two() || current_len >= block_len {
            return None;
        }
        let mut b = Self::new();
        for k in 0..B {
            let mut m = [0.0; Q];
            for v in m.iter_mut() {
                *v = f64::from_bits(next());
            }
            if k < nb {
                let _ = b.sums.push(m);
            }
        }
        for q in 0..Q {
            b.current[q] = f64::from_bits(next());
            b.total[q] = f64::from_bits(next());
        }
        (b.block_len, b.current_len, b.count) = (block_len, current_len, count);
        if count != nb as u64 * block_len + current_len {
            return None;
        }
        Some(b)
    }

    pub fn new() -> Self {
        assert!(
            B >= 4 && B.is_multiple_of(2),
            "block count must be even and at least 4"
        );
        Blocks {
            sums: FixedVec::new(),
            block_len: 1,
            current: [0.0; Q],
            current_len: 0,
            total: [0.0; Q],
            count: 0,
        }
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    pub fn complete_blocks(&self) -> usize {
        self.sums.len()
    }

    pub fn push(&mut self, x: [f64; Q]) {
        for q in 0..Q {
            self.total[q] += x[q];
            self.current[q] += x[q];
        }
        self.count += 1;
        self.current_len += 1;
        if self.current_len == self.block_len {
            // Never full here: a full set is merged right after it fills.
            let _ = self.sums.push(self.current);
            self.current = [0.0; Q];
            self.current_len = 0;
            if self.sums.is_full() {
                for k in 0..B / 2 {
                    let (a, b) = (self.sums[2 * k], self.sums[2 * k + 1]);
                    let mut m = [0.0; Q];
                    for q in 0..Q {
                        m[q] = a[q] + b[q];
                    }
                    self.sums[k] = m;
                }
                self.sums.truncate(B / 2);
                self.block_len *= 2;
            }
        }
    }

    /// Means over all samples.
    pub fn means(&self) -> [f64; Q] {
        let mut m = [f64::NAN; Q];
        if self.count > 0 {
            for q in 0..Q {
                m[q] = self.total[q] / self.count as f64;
            }
        }
        m
    }

    /// Samples per complete block.
    pub fn block_len(&self) -> u64 {
        self.block_len
    }

    /// Lag-1 autocorrelation of the block means of quantity `q` (NaN with fewer than 3 blocks).
    /// Near 0 when blocks are longer than the correlation time; clearly positive (above about
    /// 2 / sqrt(blocks)) when the error bars underestimate.
    pub fn lag1_autocorrelation(&self, q: usize) -> f64 {
        let nb = self.sums.len();
        if nb < 3 {
            return f64::NAN;
        }
        let len = self.block_len as f64;
        let mut mean = 0.0;
        for b in self.sums.iter() {
            mean += b[q] / len;
        }
        mean /= nb as f64;
        let (mut c0, mut c1) = (0.0, 0.0);
        for k in 0..nb {
            let a = self.sums[k][q] / len - mean;
            c0 += a * a;
            if k + 1 < nb {
                c1 += a * (self.sums[k + 1][q] / len - mean);
            }
        }
        if c0 > 0.0 {
            c1 / c0
        } else {
            0.0
        }
    }

    /// Mean of quantity `q` and the standard error of its block means.
    pub fn mean(&self, q: usize) -> Estimate {
        self.jackknife(|m| m[q])
    }

    /// A function of the means with its jackknife error over complete blocks. For a plain mean
    /// the jackknife equals the standard error of the block means.
    pub fn jackknife<F: Fn(&[f64; Q]) -> f64>(&self, f: F) -> Estimate {
        let mean = f(&self.means());
        let nb = self.sums.len();
        if nb < 2 {
            return Estimate {
                mean,
                error: f64::NAN,
            };
        }
        let mut all = [0.0; Q];
        for b in self.sums.iter() {
            for q in 0..Q {
                all[q] += b[q];
            }
        }
        let len = ((nb - 1) as u64 * self.block_len) as f64;
        let mut values: FixedVec<f64, B> = FixedVec::new();
        let mut avg = 0.0;
        for b in self.sums.iter() {
            let mut m = [0.0; Q];
            for q in 0..Q {
                m[q] = (all[q] - b[q]) / len;
            }
            let v = f(&m);
            avg += v;
            let _ = values.push(v);
        }
        avg /= nb as f64;
        let mut ss = 0.0;
        for v in values.iter() {
            ss += (v - avg) * (v - avg);
        }
        Estimate {
            mean,
            error: crate::lanes::sqrt(ss * (nb - 1) as f64 / nb as f64),
        }
    }
}

/// A cursor writing u64 words.
struct Words<'a> {
    out: &'a mut [u64],
    at: usize,
}

impl<'a> Words<'a> {
    fn new(out: &'a mut [u64]) -> Self {
        Words { out, at: 0 }
    }
    fn put(&mut self, v: u64) {
        if let Some(slot) = self.out.get_mut(self.at) {
            *slot = v;
        }
        self.at += 1;
    }
}

/// Index of each quantity in the run's block sums.
pub mod q {
    pub const C: usize = 0;
    pub const S: usize = 1;
    pub const S2: usize = 2;
    pub const S2_SQ: usize = 3;
    pub const OMEGA: usize = 4;
    pub const ROTATION: usize = 5;
    pub const PRESSURE: usize = 6;
    pub const SHEAR: usize = 7;
    pub const ENERGY: usize = 8;
    pub const Z: usize = 9;
    pub const COUNT: usize = 10;
}

/// Number of blocks kept for the run averages.
pub const BLOCKS: usize = 64;

/// The run averages of MODEL.md section 5, taken from the samples after the transient.
#[derive(Clone, Debug)]
pub struct RunAverages {
    blocks: Blocks<{ q::COUNT }, BLOCKS>,
    gdot: f64,
    start_step: u64,
    previous: Option<(f64, f64)>,
    max_overlap: f64,
    crossings_max: u64,
}

/// The summary of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Summary {
    pub samples: u64,
    pub blocks: usize,
    /// Samples per block.
    pub block_len: u64,
    /// The largest lag-1 autocorrelation of the block means of S2, p and sigma: above about
    /// 2 / sqrt(blocks) the blocks are shorter than the correlation time and errors underestimate.
    pub block_correlation: f64,
    /// Largest eigenvalue of the run-averaged ordering tensor, `|(<c>, <s>)|`.
    pub s2_tensor: Estimate,
    /// Director of the run-averaged ordering tensor, `atan2(<s>, <c>)/2`.
    pub th2_tensor: Estimate,
    /// Average of the instantaneous S2(gamma), and its standard deviation over samples.
    pub s2_mean: Estimate,
    pub s2_std: f64,
    /// `-<omega>/gdot` from instantaneous angular velocities.
    pub omega: Estimate,
    /// -<dtheta/dt>/gdot from the accumulated angles: the exact time average between samples.
    pub rotation: Estimate,
    pub pressure: Estimate,
    pub shear_stress: Estimate,
    pub mu: Estimate,
    /// p / gdot.
    pub eta_p: Estimate,
    pub energy: Estimate,
    pub z: Estimate,
    pub max_overlap: f64,
    pub max_crossings: u64,
}

impl RunAverages {
    /// Number of u64 words of [`RunAverages::save`].
    pub const WORDS: usize = Blocks::<{ q::COUNT }, BLOCKS>::WORDS + 7;

    /// Writes the complete accumulator state (for checkpoints) into `out`, `WORDS` long.
    pub fn save(&self, out: &mut [u64]) {
        let (head, tail) = out.split_at_mut(Blocks::<{ q::COUNT }, BLOCKS>::WORDS);
        self.blocks.save(head);
        let mut w = Words::new(tail);
        w.put(self.gdot.to_bits());
        w.put(self.start_step);
        w.put(self.previous.is_some() as u64);
        let (a, t) = self.previous.unwrap_or((0.0, 0.0));
        w.put(a.to_bits());
        w.put(t.to_bits());
        w.put(self.max_overlap.to_bits());
        w.put(self.crossings_max);
    }

    /// Reads a state written by [`RunAverages::save`]; `None` if the words cannot be one.
    pub fn load(words: &[u64]) -> Option<Self> {
        if words.len() != Self::WORDS {
            return None;
        }
        let (head, tail) = words.split_at(Blocks::<{ q::COUNT }, BLOCKS>::WORDS);
        let blocks = Blocks::load(head)?;
        let has_previous = match tail[2] {
            0 => false,
            1 => true,
            _ => return None,
        };
        Some(RunAverages {
            blocks,
            gdot: f64::from_bits(tail[0]),
            start_step: tail[1],
            previous: has_previous.then(|| (f64::from_bits(tail[3]), f64::from_bits(tail[4]))),
            max_overlap: f64::from_bits(tail[5]),
            crossings_max: tail[6],
        })
    }

    /// Averages samples from `start_step` on (the end of the transient).
    pub fn new(gdot: f64, start_step: u64) -> Self {
        RunAverages {
            blocks: Blocks::new(),
            gdot,
            start_step,
            previous: None,
            max_overlap: 0.0,
            crossings_max: 0,
        }
    }

    /// Adds a sample (ignored for the averages before the end of the transient) and returns its
    /// rotation rate -<dtheta/dt>/gdot averaged exactly over the interval since the previous sample
    /// (the instantaneous value for the first sample).
    pub fn push(&mut self, s: &Sample) -> f64 {
        let rotation = match self.previous {
            Some((angle, time)) if s.time > time && self.gdot > 0.0 => {
                -(s.angle_sum - angle) / (s.n as f64 * self.gdot * (s.time - time))
            }
            _ => s.omega,
        };
        self.previous = Some((s.angle_sum, s.time));
        if s.step < self.start_step {
            return rotation;
        }
        let s2 = s.s2();
        let mut x = [0.0; q::COUNT];
        x[q::C] = s.nematic.c;
        x[q::S] = s.nematic.s;
        x[q::S2] = s2;
        x[q::S2_SQ] = s2 * s2;
        x[q::OMEGA] = s.omega;
        x[q::ROTATION] = rotation;
        x[q::PRESSURE] = s.pressure();
        x[q::SHEAR] = s.shear_stress();
        x[q::ENERGY] = s.energy_per_particle();
        x[q::Z] = s.z();
        self.blocks.push(x);
        if s.stats.max_overlap > self.max_overlap {
            self.max_overlap = s.stats.max_overlap;
        }
        if s.stats.crossings > self.crossings_max {
            self.crossings_max = s.stats.crossings;
        }
        rotation
    }

    pub fn summary(&self) -> Summary {
        let b = &self.blocks;
        let m = b.means();
        let s2_var = m[q::S2_SQ] - m[q::S2] * m[q::S2];
        let gdot = self.gdot;
        let block_correlation = [q::S2, q::PRESSURE, q::SHEAR]
            .iter()
            .map(|&k| b.lag1_autocorrelation(k))
            .fold(f64::NAN, |a, x| if x > a || a.is_nan() { x } else { a });
        Summary {
            samples: b.count(),
            blocks: b.complete_blocks(),
            block_len: b.block_len(),
            block_correlation,
            s2_tensor: b.jackknife(|m| crate::lanes::sqrt(m[q::C] * m[q::C] + m[q::S] * m[q::S])),
            th2_tensor: b.jackknife(|m| 0.5 * libm::atan2(m[q::S], m[q::C])),
            s2_mean: b.mean(q::S2),
            s2_std: crate::lanes::sqrt(if s2_var > 0.0 { s2_var } else { 0.0 }),
            omega: b.mean(q::OMEGA),
            rotation: b.mean(q::ROTATION),
            pressure: b.mean(q::PRESSURE),
            shear_stress: b.mean(q::SHEAR),
            mu: b.jackknife(|m| m[q::SHEAR] / m[q::PRESSURE]),
            eta_p: if gdot > 0.0 {
                b.jackknife(|m| m[q::PRESSURE] / gdot)
            } else {
                Estimate {
                    mean: f64::NAN,
                    error: f64::NAN,
                }
            },
            energy: b.mean(q::ENERGY),
            z: b.mean(q::Z),
            max_overlap: self.max_overlap,
            max_crossings: self.crossings_max,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_error_of_independent_samples_matches_the_standard_error() {
        // A deterministic sequence with known mean 0.5 and variance 1/12 (equidistributed).
        let mut b: Blocks<1, 64> = Blocks::new();
        let golden = 0.618_033_988_749_894_9;
        let n = 1 << 14;
        for k in 0..n {
            b.push([(k as f64 * golden) % 1.0]);
        }
        let e = b.mean(0);
        assert!((e.mean - 0.5).abs() < 1e-3);
        assert_eq!(b.complete_blocks(), 32);
        assert!(e.error > 0.0 && e.error < 5.0 * libm::sqrt(1.0 / 12.0 / n as f64) + 1e-3);
    }

    #[test]
    fn lag1_autocorrelation_sees_correlated_blocks() {
        // A slow sine: neighbouring blocks of 4 samples are strongly correlated.
        let mut b: Blocks<1, 64> = Blocks::new();
        for k in 0..256 {
            b.push([libm::sin(k as f64 * 0.01)]);
        }
        // Above the 2 / sqrt(blocks) threshold at which the run summary warns.
        let threshold = 2.0 / crate::lanes::sqrt(b.complete_blocks() as f64);
        assert!(
            b.lag1_autocorrelation(0) > threshold,
            "{}",
            b.lag1_autocorrelation(0)
        );
        // Alternating single-sample blocks (62 of them, before any merge): anti-correlated.
        let mut b: Blocks<1, 64> = Blocks::new();
        for k in 0..62 {
            b.push([if k % 2 == 0 { 1.0 } else { -1.0 }]);
        }
        assert!(b.lag1_autocorrelation(0) < -0.9);
    }

    #[test]
    fn save_and_load_continue_exactly() {
        let mut a: Blocks<2, 8> = Blocks::new();
        for k in 0..37 {
            a.push([k as f64 * 0.1, 1.0 / (k + 1) as f64]);
        }
        let mut words = [0u64; Blocks::<2, 8>::WORDS];
        a.save(&mut words);
        let mut b = Blocks::<2, 8>::load(&words).unwrap();
        for k in 37..100 {
            a.push([k as f64 * 0.1, 1.0 / (k + 1) as f64]);
            b.push([k as f64 * 0.1, 1.0 / (k + 1) as f64]);
        }
        assert_eq!(a.means(), b.means());
        assert_eq!(a.jackknife(|m| m[0] * m[1]), b.jackknife(|m| m[0] * m[1]));
        words[1] = 3; // a block length that is not a power of two
        assert!(Blocks::<2, 8>::load(&words).is_none());
    }

    #[test]
    fn constant_samples_have_zero_error_and_exact_mean() {
        let mut b: Blocks<2, 8> = Blocks::new();
        for _ in 0..100 {
            b.push([2.0, -1.0]);
        }
        assert_eq!(
            b.mean(0),
            Estimate {
                mean: 2.0,
                error: 0.0
            }
        );
        let j = b.jackknife(|m| m[0] * m[1]);
        assert_eq!(j.mean, -2.0);
        assert_eq!(j.error, 0.0);
    }
}
