//! The distributions a scene asks for (`[observe]`): accumulated by the core's counters at every
//! sample, saved in checkpoints, normalised with block error bars at the end of a run, written as
//! distributions.json, one CSV each and SVG plots, and published once on the trace's
//! `/distributions` channel.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde_json::{json, Value};
use shearsim_core::distributions::{
    count_words, lags, layer_width, layers, saved_words, surface_fraction_below, BlockedCounts,
    ContactAngles, Counts, FlipTimes, LayerCorrelation, ValueHistogram, Words,
};
use shearsim_core::observe::Sample;
use shearsim_core::state::Header;
use shearsim_core::Error;

use crate::engine::Engine;
use crate::scene::Scene;
use crate::svg::{linear, ErrorSeries};

/// Log10 of the flip strain: bins of 0.1 from 1e-3 to 1e3.
const FLIP_RANGE: (f64, f64, usize) = (-3.0, 3.0, 60);

/// The accumulators of one run.
pub struct Distributions {
    gdot: f64,
    alpha: f64,
    n: usize,
    correlation_every: u64,
    /// Steps between samples (the index of a sample along the run is step / this).
    sample_every: u64,
    /// Samples before this step are the transient: left out, as from the run averages.
    transient_steps: u64,
    angles: Option<ContactAngles<Vec<u64>>>,
    omega: Option<(ValueHistogram<Vec<u64>>, Vec<f64>)>,
    correlation: Option<LayerCorrelation<Vec<u32>, Vec<u64>>>,
    flips: Option<FlipTimes<Vec<f64>, Vec<u64>>>,
}

/// A per-bin estimate: the mean over the run and the standard error of the block values.
#[derive(Clone, Copy, Debug)]
pub struct Bin {
    pub x: f64,
    pub value: f64,
    pub error: f64,
}

fn histogram(bins: usize, lo: f64, hi: f64) -> Result<ValueHistogram<Vec<u64>>, Error> {
    ValueHistogram::new(vec![0; count_words(bins + 2)], bins, lo, hi)
}

impl Distributions {
    /// The accumulators `scene` asks for, for a box like `header`'s; None when it asks for none.
    pub fn for_scene(scene: &Scene, header: &Header) -> Result<Option<Distributions>, Error> {
        let o = &scene.observe;
        if o.is_off() {
            return Ok(None);
        }
        let n = scene.particles.n;
        let alpha = scene.particles.alpha;
        let angles = match o.contact_angles {
            Some(b) => Some(ContactAngles::new(vec![0; count_words(b)], b)?),
            None => None,
        };
        let omega = match o.angular_velocity {
            Some(b) => {
                let [lo, hi] = o.angular_velocity_range();
                Some((histogram(b, lo, hi)?, vec![0.0; n]))
            }
            None => None,
        };
        let correlation = if o.correlation {
            let m = layers(header.ly, layer_width(alpha));
            Some(LayerCorrelation::new(
                vec![0u32; m],
                vec![0; count_words(lags(m))],
                header.ly,
            )?)
        } else {
            None
        };
        let flips = if o.flips {
            let (lo, hi, bins) = FLIP_RANGE;
            Some(FlipTimes::new(
                vec![0.0; n],
                vec![0.0; n],
                histogram(bins, lo, hi)?,
            )?)
        } else {
            None
        };
        Ok(Some(Distributions {
            gdot: scene.gdot(),
            alpha,
            n,
            correlation_every: o.correlation_every(),
            sample_every: scene.sample_every().max(1),
            transient_steps: scene.transient_steps(),
            angles,
            omega,
            correlation,
            flips,
        }))
    }

    /// The accumulators of a run resumed from a checkpoint whose driver words held `words`.
    pub fn resumed(
        scene: &Scene,
        header: &Header,
        words: &[u64],
    ) -> Result<Option<Distributions>, String> {
        match Distributions::for_scene(scene, header).map_err(|e| e.to_string())? {
            Some(mut d) => {
                d.load(words)?;
                Ok(Some(d))
            }
            None if words.is_empty() => Ok(None),
            None => Err("the checkpoint holds distributions its scene does not ask for".into()),
        }
    }

    /// One sampled step: the configuration at its start feeds every distribution.
    pub fn sample(&mut self, e: &mut dyn Engine) -> Result<Sample, Error> {
        let h = *e.header();
        if h.step < self.transient_steps {
            return e.step_observed();
        }
        if let Some(f) = self.flips.as_mut() {
            f.observe(e.columns().angle, h.strain);
        }
        if let Some(c) = self.correlation.as_mut() {
            // The sample's index along the run decides, so that a resumed run picks the same ones.
            if (h.step / self.sample_every).is_multiple_of(self.correlation_every) {
                c.observe(e.columns().y, h.ly)?;
            }
        }
        let omega = self.omega.as_mut().map(|(_, w)| w.as_mut_slice());
        let sample = e.step_observed_with(self.angles.as_mut(), omega)?;
        if let Some(a) = self.angles.as_mut() {
            a.counts.end_sample();
        }
        if let Some((hist, w)) = self.omega.as_mut() {
            for &x in w.iter() {
                hist.add(x / self.gdot);
            }
            hist.counts.end_sample();
        }
        Ok(sample)
    }

    fn parts(&self) -> Vec<&dyn Saved> {
        let mut v: Vec<&dyn Saved> = Vec::new();
        if let Some(a) = &self.angles {
            v.push(&a.counts);
        }
        if let Some((h, _)) = &self.omega {
            v.push(&h.counts);
        }
        if let Some(c) = &self.correlation {
            v.push(&c.sums);
        }
        if let Some(f) = &self.flips {
            v.push(&f.histogram.counts);
        }
        v
    }

    /// Every accumulator as words, for checkpoints.
    pub fn save(&self) -> Vec<u64> {
        let mut out = Vec::new();
        for p in self.parts() {
            let mut w = vec![0u64; saved_words(p.bins())];
            p.save_into(&mut w);
            out.extend_from_slice(&w);
        }
        if let Some(f) = &self.flips {
            let mut w = vec![0u64; 2 * self.n];
            f.save_particles(&mut w);
            out.extend_from_slice(&w);
        }
        out
    }

    /// Restores what [`Distributions::save`] wrote (for the same scene).
    pub fn load(&mut self, words: &[u64]) -> Result<(), String> {
        let bad = || "the checkpoint's distributions do not fit the scene's [observe]".to_string();
        let mut at = 0;
        let mut take = |len: usize| -> Result<&[u64], String> {
            let w = words.get(at..at + len).ok_or_else(bad)?;
            at += len;
            Ok(w)
        };
        if let Some(a) = self.angles.as_mut() {
            let w = take(saved_words(a.counts.bins()))?;
            a.counts.load(w).map_err(|e| e.to_string())?;
        }
        if let Some((h, _)) = self.omega.as_mut() {
            let w = take(saved_words(h.counts.bins()))?;
            h.counts.load(w).map_err(|e| e.to_string())?;
        }
        if let Some(c) = self.correlation.as_mut() {
            let w = take(saved_words(c.sums.bins()))?;
            c.sums.load(w).map_err(|e| e.to_string())?;
        }
        if let Some(f) = self.flips.as_mut() {
            let w = take(saved_words(f.histogram.counts.bins()))?;
            f.histogram.counts.load(w).map_err(|e| e.to_string())?;
            let w = take(2 * self.n)?;
            f.load_particles(w).map_err(|e| e.to_string())?;
        }
        if at != words.len() {
            return Err(bad());
        }
        Ok(())
    }

    /// P(vartheta) per bin (see [`contact_angle_bins`]).
    pub fn contact_angles(&self) -> Option<Vec<Bin>> {
        Some(contact_angle_bins(self.angles.as_ref()?, self.alpha))
    }

    /// C(y) at y = m Dy for lags m = 0..=M/2, and Dy (see [`correlation_bins`]).
    pub fn correlation(&self) -> Option<(f64, Vec<Bin>)> {
        Some(correlation_bins(self.correlation.as_ref()?, self.n))
    }

    /// Densities of a value histogram (interior bins) with the fractions below and above.
    fn value_density(h: &ValueHistogram<Vec<u64>>) -> (Vec<Bin>, f64, f64) {
        let bins = h.counts.bins() - 2;
        let width = (h.hi - h.lo) / bins as f64;
        let density = |counts: &dyn Fn(usize) -> f64| -> Vec<f64> {
            let total: f64 = (0..bins + 2).map(counts).sum();
            (1..=bins).map(|k| counts(k) / total / width).collect()
        };
        let mean = density(&|k| h.counts.total(k) as f64);
        let blocks = block_values(&h.counts, |blk| density(&|k| blk[k] as f64));
        let all: f64 = (0..bins + 2).map(|k| h.counts.total(k) as f64).sum();
        (
            bins_with_errors(
                (0..bins).map(|k| h.lo + (k as f64 + 0.5) * width),
                &mean,
                &blocks,
            ),
            h.counts.total(0) as f64 / all,
            h.counts.total(bins + 1) as f64 / all,
        )
    }

    pub fn angular_velocity(&self) -> Option<(Vec<Bin>, f64, f64)> {
        self.omega.as_ref().map(|(h, _)| Self::value_density(h))
    }

    pub fn flips(&self) -> Option<(Vec<Bin>, f64, f64)> {
        self.flips
            .as_ref()
            .map(|f| Self::value_density(&f.histogram))
    }

    /// Everything, normalised, as JSON.
    pub fn to_json(&self) -> Value {
        let bins = |v: &[Bin]| -> Value {
            v.iter()
                .map(|b| json!([b.x, b.value, b.error]))
                .collect::<Vec<_>>()
                .into()
        };
        let mut out = serde_json::Map::new();
        if let Some(p) = self.contact_angles() {
            out.insert(
                "contact_angles".into(),
                json!({"columns": ["vartheta", "P", "error"], "samples": self.angles.as_ref().map(|a| a.counts.samples()), "bins": bins(&p)}),
            );
        }
        if let Some((dy, c)) = self.correlation() {
            out.insert(
                "correlation".into(),
                json!({"columns": ["y", "C", "error"], "layer_width": dy,
                       "samples": self.correlation.as_ref().map(|c| c.sums.samples()), "bins": bins(&c)}),
            );
        }
        if let Some((w, below, above)) = self.angular_velocity() {
            out.insert(
                "angular_velocity".into(),
                json!({"columns": ["omega/gdot", "density", "error"], "fraction_below": below,
                       "fraction_above": above, "bins": bins(&w)}),
            );
        }
        if let Some((f, below, above)) = self.flips() {
            out.insert(
                "flip_strain".into(),
                json!({"columns": ["log10 strain to rotate by pi", "density", "error"],
                       "fraction_below": below, "fraction_above": above, "bins": bins(&f)}),
            );
        }
        Value::Object(out)
    }

    /// distributions.json, one CSV and one SVG per distribution, into `dir`.
    pub fn write_files(&self, dir: &Path) -> Result<Vec<PathBuf>, String> {
        let mut files = Vec::new();
        let mut put = |name: &str, text: &str| -> Result<(), String> {
            let p = dir.join(name);
            crate::run::write_atomic(&p, text.as_bytes())
                .map_err(|e| format!("cannot write {}: {e}", p.display()))?;
            files.push(p);
            Ok(())
        };
        put(
            "distributions.json",
            &serde_json::to_string_pretty(&self.to_json()).expect("serialises"),
        )?;
        let csv = |head: &str, v: &[Bin]| {
            let mut s = format!("{head}\n");
            for b in v {
                let _ = writeln!(s, "{:e},{:e},{:e}", b.x, b.value, b.error);
            }
            s
        };
        let plot = |title: &str, x: &str, y: &str, v: &[Bin]| {
            linear(
                title,
                x,
                y,
                &[ErrorSeries {
                    name: y.into(),
                    points: v.iter().map(|b| (b.x, b.value, b.error)).collect(),
                }],
            )
        };
        if let Some(p) = self.contact_angles() {
            put("contact_angles.csv", &csv("vartheta,P,error", &p))?;
            put(
                "contact_angles.svg",
                &plot("contact location", "vartheta (rad)", "P(vartheta)", &p),
            )?;
        }
        if let Some((_, c)) = self.correlation() {
            put("correlation.csv", &csv("y,C,error", &c))?;
            // y = 0 holds the self term (1/Dy); the plot starts at the first lag.
            put(
                "correlation.svg",
                &plot("transverse density correlation", "y (D_s)", "C(y)", &c[1..]),
            )?;
        }
        if let Some((w, _, _)) = self.angular_velocity() {
            put(
                "angular_velocity.csv",
                &csv("omega_over_gdot,density,error", &w),
            )?;
            put(
                "angular_velocity.svg",
                &plot("angular velocity", "omega / gdot", "density", &w),
            )?;
        }
        if let Some((f, _, _)) = self.flips() {
            put("flip_strain.csv", &csv("log10_strain,density,error", &f))?;
            put(
                "flip_strain.svg",
                &plot("strain to rotate by pi", "log10 strain", "density", &f),
            )?;
        }
        Ok(files)
    }
}

/// P(vartheta) per bin (centre of the bin in radians), normalised so that contacts spread
/// uniformly over the surface give 1 everywhere: sum over bins of P times the bin's surface
/// fraction is 1.
pub fn contact_angle_bins<R: Words>(a: &ContactAngles<R>, alpha: f64) -> Vec<Bin> {
    let b = a.counts.bins();
    let pi = std::f64::consts::PI;
    let frac = surface_fractions(alpha, b);
    let density = |counts: &dyn Fn(usize) -> f64| -> Vec<f64> {
        let total: f64 = (0..b).map(counts).sum();
        (0..b).map(|k| counts(k) / total / frac[k]).collect()
    };
    let mean = density(&|k| a.counts.total(k) as f64);
    let blocks = block_values(&a.counts, |blk| density(&|k| blk[k] as f64));
    bins_with_errors(
        (0..b).map(|k| (k as f64 + 0.5) * pi / b as f64),
        &mean,
        &blocks,
    )
}

/// The surface fraction of each of `bins` equal bins of vartheta over 0..pi.
pub fn surface_fractions(alpha: f64, bins: usize) -> Vec<f64> {
    let pi = std::f64::consts::PI;
    (0..bins)
        .map(|k| {
            surface_fraction_below(alpha, (k + 1) as f64 * pi / bins as f64)
                - surface_fraction_below(alpha, k as f64 * pi / bins as f64)
        })
        .collect()
}

/// C(y) of `n` particles at y = m Dy, m = 0..=M/2, with Dy: (<sum_k c_k c_(k+m)> - N^2/M)/(N Dy).
/// The y = 0 bin holds the self term, about 1/Dy.
pub fn correlation_bins<L: Counts, R: Words>(
    c: &LayerCorrelation<L, R>,
    n: usize,
) -> (f64, Vec<Bin>) {
    let m = c.layers();
    let dy = c.ly / m as f64;
    let n = n as f64;
    let value = |sum: f64, samples: f64| (sum / samples - n * n / m as f64) / (n * dy);
    let samples = c.sums.samples() as f64;
    let lagsn = c.sums.bins();
    let mean: Vec<f64> = (0..lagsn)
        .map(|k| value(c.sums.total(k) as f64, samples))
        .collect();
    let (_, len) = c.sums.filled();
    let blocks = block_values(&c.sums, |blk| {
        (0..lagsn)
            .map(|k| value(blk[k] as f64, len as f64))
            .collect()
    });
    (
        dy,
        bins_with_errors((0..lagsn).map(|k| k as f64 * dy), &mean, &blocks),
    )
}

/// What [`Distributions::save`] needs of each accumulator.
trait Saved {
    fn bins(&self) -> usize;
    fn save_into(&self, out: &mut [u64]);
}

impl<R: Words> Saved for BlockedCounts<R> {
    fn bins(&self) -> usize {
        BlockedCounts::bins(self)
    }
    fn save_into(&self, out: &mut [u64]) {
        self.save(out)
    }
}

/// The per-bin values of each complete block.
fn block_values<R: Words>(c: &BlockedCounts<R>, f: impl Fn(&[u64]) -> Vec<f64>) -> Vec<Vec<f64>> {
    let (filled, _) = c.filled();
    (0..filled).map(|k| f(c.block(k))).collect()
}

fn bins_with_errors(xs: impl Iterator<Item = f64>, mean: &[f64], blocks: &[Vec<f64>]) -> Vec<Bin> {
    xs.enumerate()
        .map(|(k, x)| {
            let nb = blocks.len();
            let error = if nb >= 2 {
                let m = blocks.iter().map(|b| b[k]).sum::<f64>() / nb as f64;
                let var = blocks.iter().map(|b| (b[k] - m).powi(2)).sum::<f64>() / (nb - 1) as f64;
                (var / nb as f64).sqrt()
            } else {
                f64::NAN
            };
            Bin {
                x,
                value: mean[k],
                error,
            }
        })
        .collect()
}
