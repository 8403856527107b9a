//! `shearsim analyze TRACE`: the time series of a trace after its transient, with block error
//! bars, and the spectra of S2(gamma) and th2(gamma) against omega/gdot with a fitted power-law
//! tail (MODEL.md section 5).
//!
//! Spectra are Welch estimates: the series (evenly spaced in strain) is cut into segments of a
//! power-of-two length overlapping by half, each detrended (least-squares line), Hann-windowed and
//! transformed; the periodograms are averaged. The power is one-sided and normalised so that
//! its integral over omega/gdot from 0 to the Nyquist frequency is the variance of the series.
//! The tail exponent a of P ~ (omega/gdot)^-a is the least-squares slope of log P against
//! log(omega/gdot) over the fitted range (by default from 10 times the lowest frequency to half
//! the Nyquist frequency, away from the window's leakage and from aliasing).

use std::f64::consts::PI;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde_json::json;

use crate::scene::Scene;
use crate::svg::{loglog, Series};
use crate::tracefile::RecordedTrace;

/// One scalar series of a trace: (strain, value) after the transient.
#[derive(Clone, Debug)]
pub struct TimeSeries {
    pub name: &'static str,
    pub strain: Vec<f64>,
    pub value: Vec<f64>,
}

/// A mean with the standard error of its block means.
#[derive(Clone, Copy, Debug)]
pub struct Mean {
    pub mean: f64,
    pub error: f64,
    pub blocks: usize,
}

/// The mean of `v` and the standard error of the means of `blocks` equal blocks (the last
/// samples that do not fill a block enter the mean only).
pub fn block_mean(v: &[f64], blocks: usize) -> Mean {
    let n = v.len();
    let mean = v.iter().sum::<f64>() / n as f64;
    let len = n / blocks.max(1);
    if len == 0 || blocks < 2 {
        return Mean {
            mean,
            error: f64::NAN,
            blocks: 0,
        };
    }
    let means: Vec<f64> = (0..blocks)
        .map(|b| v[b * len..(b + 1) * len].iter().sum::<f64>() / len as f64)
        .collect();
    let m = means.iter().sum::<f64>() / blocks as f64;
    let var = means.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (blocks - 1) as f64;
    Mean {
        mean,
        error: (var / blocks as f64).sqrt(),
        blocks,
    }
}

/// In-place radix-2 FFT of (re, im); the length must be a power of two.
fn fft(re: &mut [f64], im: &mut [f64]) {
    let n = re.len();
    let mut j = 0;
    for i in 1..n {
        let mut bit = n >> 1;
        while j & bit != 0 {
            j ^= bit;
            bit >>= 1;
        }
        j |= bit;
        if i < j {
            re.swap(i, j);
            im.swap(i, j);
        }
    }
    let mut len = 2;
    while len <= n {
        let ang = -2.0 * PI / len as f64;
        for start in (0..n).step_by(len) {
            for k in 0..len / 2 {
                let (s, c) = (ang * k as f64).sin_cos();
                let (a, b) = (start + k, start + k + len / 2);
                let tr = re[b] * c - im[b] * s;
                let ti = re[b] * s + im[b] * c;
                re[b] = re[a] - tr;
                im[b] = im[a] - ti;
                re[a] += tr;
                im[a] += ti;
            }
        }
        len <<= 1;
    }
}

/// A one-sided power spectrum: (omega/gdot, power) for each frequency above zero.
#[derive(Clone, Debug)]
pub struct Spectrum {
    pub frequency: Vec<f64>,
    pub power: Vec<f64>,
    pub segments: usize,
    pub segment_length: usize,
}

/// Welch's estimate of the spectrum of `v`, sampled every `dg` of strain, with segments of
/// `segment` samples (a power of two). None when the series is shorter than one segment.
pub fn welch(v: &[f64], dg: f64, segment: usize) -> Option<Spectrum> {
    if !segment.is_power_of_two() || segment < 8 || v.len() < segment {
        return None;
    }
    let hop = segment / 2;
    let window: Vec<f64> = (0..segment)
        .map(|k| 0.5 - 0.5 * (2.0 * PI * k as f64 / segment as f64).cos())
        .collect();
    let wsum2: f64 = window.iter().map(|w| w * w).sum();
    let half = segment / 2;
    let mut power = vec![0.0; half];
    let mut segments = 0;
    let mut start = 0;
    while start + segment <= v.len() {
        let seg = &v[start..start + segment];
        // Linear detrend (least squares), so that a drift does not leak into every frequency.
        let nseg = segment as f64;
        let tm = (nseg - 1.0) / 2.0;
        let mean = seg.iter().sum::<f64>() / nseg;
        let stt: f64 = (0..segment).map(|k| (k as f64 - tm).powi(2)).sum();
        let sty: f64 = seg
            .iter()
            .enumerate()
            .map(|(k, x)| (k as f64 - tm) * (x - mean))
            .sum();
        let slope = sty / stt;
        let mut re: Vec<f64> = seg
            .iter()
            .zip(&window)
            .enumerate()
            .map(|(k, (x, w))| (x - mean - slope * (k as f64 - tm)) * w)
            .collect();
        let mut im = vec![0.0; segment];
        fft(&mut re, &mut im);
        for k in 1..=half {
            let p = re[k % segment].powi(2) + im[k % segment].powi(2);
            // One-sided (k < N/2 counts twice), per unit omega/gdot: the frequency step is
            // 2 pi / (segment dg).
            let two = if k == half { 1.0 } else { 2.0 };
            power[k - 1] += two * p * dg / (wsum2 * 2.0 * PI);
        }
        segments += 1;
        start += hop;
    }
    for p in power.iter_mut() {
        *p /= segments as f64;
    }
    let frequency = (1..=half)
        .map(|k| 2.0 * PI * k as f64 / (segment as f64 * dg))
        .collect();
    Some(Spectrum {
        frequency,
        power,
        segments,
        segment_length: segment,
    })
}

/// A fitted power-law tail P = prefactor f^-exponent.
#[derive(Clone, Copy, Debug)]
pub struct Tail {
    pub exponent: f64,
    /// Standard error of the exponent (least squares).
    pub error: f64,
    pub prefactor: f64,
    /// Frequencies in the fit.
    pub points: usize,
}

/// A power law fitted in log-log over frequencies in [lo, hi].
pub fn tail_exponent(s: &Spectrum, lo: f64, hi: f64) -> Option<Tail> {
    let pts: Vec<(f64, f64)> = s
        .frequency
        .iter()
        .zip(&s.power)
        .filter(|(f, p)| **f >= lo && **f <= hi && **p > 0.0)
        .map(|(f, p)| (f.ln(), p.ln()))
        .collect();
    let n = pts.len();
    if n < 3 {
        return None;
    }
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n as f64;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n as f64;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let slope = sxy / sxx;
    let resid: f64 = pts
        .iter()
        .map(|p| (p.1 - my - slope * (p.0 - mx)).powi(2))
        .sum();
    let se = (resid / (n - 2) as f64 / sxx).sqrt();
    Some(Tail {
        exponent: -slope,
        error: se,
        prefactor: (my - slope * mx).exp(),
        points: n,
    })
}

/// What to analyse.
#[derive(Clone, Debug)]
pub struct AnalyzeOptions {
    /// Strain of the transient to cut (default: the scene's).
    pub transient: Option<f64>,
    /// Welch segment length in samples (default: the largest power of two <= samples / 4).
    pub segment: Option<usize>,
    /// Fitted range of omega/gdot (default: 10 x the lowest frequency to half the Nyquist).
    pub fit: Option<(f64, f64)>,
    pub blocks: usize,
    pub out: PathBuf,
}

/// The analysis of one trace.
pub struct Analysis {
    pub samples: usize,
    pub transient: f64,
    pub sample_strain: f64,
    pub means: Vec<(&'static str, Mean)>,
    /// Per series: its spectrum and its fitted tail.
    pub spectra: Vec<(&'static str, Spectrum, Option<Tail>)>,
    pub fit: (f64, f64),
    pub files: Vec<PathBuf>,
}

/// Where the analysed part begins: a step (the scene's transient) or a strain (the user's).
#[derive(Clone, Copy)]
enum Cut {
    Step(u64),
    Strain(f64),
}

fn series(t: &RecordedTrace, topic: &str, name: &'static str, cut: Cut) -> TimeSeries {
    let mut s = TimeSeries {
        name,
        strain: Vec::new(),
        value: Vec::new(),
    };
    for m in t.messages.iter().filter(|m| m.topic == topic) {
        if let Some(v) = m.json() {
            let (g, x) = (v["strain"].as_f64(), v["value"].as_f64());
            if let (Some(g), Some(x), Some(k)) = (g, x, v["step"].as_u64()) {
                let after = match cut {
                    Cut::Step(first) => k >= first,
                    Cut::Strain(first) => g >= first,
                };
                if after {
                    s.strain.push(g);
                    s.value.push(x);
                }
            }
        }
    }
    s
}

/// Analyses a trace and writes analysis.json, analysis.md, spectrum.csv and spectrum.svg.
pub fn analyze(path: &Path, o: &AnalyzeOptions) -> Result<Analysis, String> {
    let t = RecordedTrace::read(path)?;
    if let Some(why) = &t.truncated {
        eprintln!("note: the trace is incomplete ({why}); analysing what is intact");
    }
    let scene = t
        .scene_toml
        .as_deref()
        .map(Scene::from_toml)
        .transpose()
        .map_err(|e| format!("the trace's scene: {e}"))?;
    let gdot = scene.as_ref().map_or(0.0, |s| s.gdot());
    if gdot <= 0.0 {
        return Err("analyze needs a sheared run (spectra are against omega/gdot)".into());
    }
    // The scene's transient is cut by step, exactly as the run averages cut it.
    let (cut, transient) = match (o.transient, &scene) {
        (Some(g), _) => (Cut::Strain(g), g),
        (None, Some(s)) => {
            let k = s.resolved().transient_steps();
            (Cut::Step(k), k as f64 * s.run.dt * gdot)
        }
        (None, None) => (Cut::Step(0), 0.0),
    };
    let s2 = series(&t, "/nematic/S2", "S2", cut);
    let th2 = series(&t, "/nematic/th2", "th2", cut);
    let n = s2.value.len();
    if n < 16 {
        return Err(format!(
            "only {n} samples after the transient (strain {transient}): too few to analyse"
        ));
    }
    let dg = (s2.strain[n - 1] - s2.strain[0]) / (n - 1) as f64;
    let uneven = s2
        .strain
        .windows(2)
        .any(|w| ((w[1] - w[0]) - dg).abs() > 1e-6 * dg.abs().max(1e-300));
    if uneven {
        return Err(
            "the samples are not evenly spaced in strain; spectra need even spacing".into(),
        );
    }
    let segment = match o.segment {
        Some(s) if s.is_power_of_two() && s >= 8 && s <= n => s,
        Some(s) => {
            return Err(format!(
                "--segment {s}: allowed a power of two from 8 to the number of samples ({n})"
            ))
        }
        None => {
            let mut s = 8;
            while s * 2 <= n / 4 {
                s *= 2;
            }
            s
        }
    };
    let mut means = vec![
        ("S2(gamma)", block_mean(&s2.value, o.blocks)),
        ("th2(gamma)", block_mean(&th2.value, o.blocks)),
    ];
    for (topic, name) in [
        ("/rotation/omega", "-<omega>/gdot"),
        ("/rotation/rate", "-<dtheta/dt>/gdot"),
        ("/stress/pressure", "p"),
        ("/contacts/Z", "Z"),
    ] {
        let s = series(&t, topic, "", cut);
        if s.value.len() >= 2 {
            means.push((name, block_mean(&s.value, o.blocks)));
        }
    }
    let lowest = 2.0 * PI / (segment as f64 * dg);
    let nyquist = PI / dg;
    let fit = o.fit.unwrap_or((10.0 * lowest, 0.5 * nyquist));
    let mut spectra = Vec::new();
    for s in [&s2, &th2] {
        let sp = welch(&s.value, dg, segment).expect("segment fits the series");
        let tail = tail_exponent(&sp, fit.0, fit.1);
        spectra.push((s.name, sp, tail));
    }
    let mut a = Analysis {
        samples: n,
        transient,
        sample_strain: dg,
        means,
        spectra,
        fit,
        files: Vec::new(),
    };
    a.files = write(&a, &o.out)?;
    Ok(a)
}

fn write(a: &Analysis, out: &Path) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
    let mut files = Vec::new();
    let mut put = |name: &str, text: &str| -> Result<(), String> {
        let p = out.join(name);
        crate::run::write_atomic(&p, text.as_bytes())
            .map_err(|e| format!("cannot write {}: {e}", p.display()))?;
        files.push(p);
        Ok(())
    };
    let mut csv = String::from("omega_over_gdot");
    for (name, _, _) in &a.spectra {
        let _ = write!(csv, ",{name}_power");
    }
    csv.push('\n');
    let f = &a.spectra[0].1.frequency;
    for (k, fk) in f.iter().enumerate() {
        let _ = write!(csv, "{fk:e}");
        for (_, s, _) in &a.spectra {
            let _ = write!(csv, ",{:e}", s.power[k]);
        }
        csv.push('\n');
    }
    put("spectrum.csv", &csv)?;
    let mut md = format!(
        "# Analysis\n\n{} samples after the transient (strain {}), one every strain {:.4e}.\n\n\
         | quantity | mean | error (block) | blocks |\n|---|---|---|---|\n",
        a.samples, a.transient, a.sample_strain
    );
    for (name, m) in &a.means {
        let _ = writeln!(
            md,
            "| {name} | {:.6} | {:.2e} | {} |",
            m.mean, m.error, m.blocks
        );
    }
    let _ = writeln!(
        md,
        "\nSpectra (Welch, Hann window, segments of {} samples overlapping by half): tail P ~ (omega/gdot)^-a fitted over omega/gdot in [{:.3}, {:.3}].\n",
        a.spectra[0].1.segment_length, a.fit.0, a.fit.1
    );
    let mut tails = serde_json::Map::new();
    for (name, s, tail) in &a.spectra {
        match tail {
            Some(Tail {
                exponent: e,
                error: se,
                points: pts,
                ..
            }) => {
                let _ = writeln!(
                    md,
                    "- {name}: a = {e:.3} +- {se:.3} ({pts} frequencies, {} segments)",
                    s.segments
                );
                tails.insert(
                    (*name).into(),
                    json!({"exponent": e, "error": se, "points": pts}),
                );
            }
            None => {
                let _ = writeln!(md, "- {name}: too few frequencies in the fitted range");
            }
        }
    }
    put("analysis.md", &md)?;
    let means: serde_json::Map<String, serde_json::Value> = a
        .means
        .iter()
        .map(|(k, m)| ((*k).into(), json!([m.mean, m.error])))
        .collect();
    let j = json!({"samples": a.samples, "transient": a.transient, "sample_strain": a.sample_strain,
                   "means": means, "tail_exponents": tails, "fit_range": [a.fit.0, a.fit.1]});
    put(
        "analysis.json",
        &serde_json::to_string_pretty(&j).expect("serialises"),
    )?;
    let mut series = Vec::new();
    for (name, s, tail) in &a.spectra {
        series.push(Series {
            name: format!("{name}(gamma)"),
            points: s
                .frequency
                .iter()
                .copied()
                .zip(s.power.iter().copied())
                .collect(),
        });
        if let Some(t) = tail {
            series.push(Series {
                name: format!("fit: a = {:.2}", t.exponent),
                points: [a.fit.0, a.fit.1]
                    .iter()
                    .map(|&f| (f, t.prefactor * f.powf(-t.exponent)))
                    .collect(),
            });
        }
    }
    put(
        "spectrum.svg",
        &loglog(
            "spectra of S2(gamma) and th2(gamma)",
            "omega / gdot",
            "power per unit omega/gdot",
            &series,
        ),
    )?;
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_core::SeedableRng;

    fn noise(n: usize, seed: u64) -> Vec<f64> {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        (0..n)
            .map(|_| shearsim_core::init::uniform(&mut rng) - 0.5)
            .collect()
    }

    #[test]
    fn a_sinusoid_peaks_at_its_frequency_and_the_power_integrates_to_the_variance() {
        let dg = 0.01;
        let w = 2.0 * PI * 5.0; // five periods per unit strain
        let v: Vec<f64> = (0..8192).map(|k| (w * k as f64 * dg).sin()).collect();
        let s = welch(&v, dg, 1024).unwrap();
        let (k, _) = s
            .power
            .iter()
            .enumerate()
            .fold((0, 0.0), |b, (k, &p)| if p > b.1 { (k, p) } else { b });
        let df = s.frequency[0];
        assert!(
            (s.frequency[k] - w).abs() <= df,
            "peak at {}",
            s.frequency[k]
        );
        let integral: f64 = s.power.iter().sum::<f64>() * df;
        // Variance of a unit sinusoid: 1/2.
        assert!((integral - 0.5).abs() < 0.02, "integral {integral}");
    }

    #[test]
    fn white_noise_is_flat_and_a_random_walk_falls_as_the_inverse_square() {
        let dg = 0.01;
        let white = noise(1 << 15, 1);
        let s = welch(&white, dg, 1024).unwrap();
        let t = tail_exponent(&s, 10.0 * s.frequency[0], 0.5 * PI / dg).unwrap();
        let (a, se) = (t.exponent, t.error);
        assert!(
            a.abs() < 0.05 && se < 0.02,
            "white noise exponent {a} +- {se}"
        );
        // Variance 1/12 spread evenly up to the Nyquist frequency pi/dg.
        let level = s.power[100];
        assert!(
            (level / (1.0 / 12.0 / (PI / dg)) - 1.0).abs() < 0.2,
            "level {level}"
        );
        // A random walk long enough that the slope's statistical error (about 0.02 here) is
        // well inside the tolerance.
        let steps = noise(1 << 18, 2);
        let mut walk = Vec::with_capacity(steps.len());
        let mut x = 0.0;
        for d in &steps {
            x += d;
            walk.push(x);
        }
        let s = welch(&walk, dg, 1024).unwrap();
        // Below the Nyquist frequency, where the sampled walk is still a walk.
        let t = tail_exponent(&s, 10.0 * s.frequency[0], 0.1 * PI / dg).unwrap();
        let (a, se) = (t.exponent, t.error);
        eprintln!("random walk exponent {a} +- {se}");
        assert!((a - 2.0).abs() < 0.1, "random walk exponent {a} +- {se}");
    }

    #[test]
    fn block_errors_of_independent_samples_are_the_standard_error() {
        let v = noise(64000, 3);
        let m = block_mean(&v, 32);
        let expected = (1.0 / 12.0f64 / 64000.0).sqrt();
        assert!(
            (m.error / expected - 1.0).abs() < 0.5,
            "{} vs {expected}",
            m.error
        );
        assert!(m.mean.abs() < 4.0 * expected);
    }
}
