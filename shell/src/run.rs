//! `shearsim run`: drive a scene to its end, sampling observables into the trace and the run
//! averages, and report the averages and the speed.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Serialize;
use shearsim_core::averages::{Estimate, RunAverages, Summary};

use crate::engine::{explain, with_engine, Buffers, Engine, Start};
use crate::scene::Scene;
use crate::trace::TraceWriter;

/// How a run writes its results.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Output directory (created if missing).
    pub out: PathBuf,
    /// Replace an existing trace in `out`.
    pub force: bool,
    /// Write the MCAP trace.
    pub trace: bool,
    /// Show a progress bar on the terminal.
    pub progress: bool,
}

/// What a finished run reports.
#[derive(Clone, Debug, Serialize)]
pub struct RunReport {
    pub n: usize,
    pub steps: u64,
    pub strain: f64,
    pub wall_seconds: f64,
    pub steps_per_second: f64,
    pub ns_per_particle_step: f64,
    pub particle_steps_per_second: f64,
    pub list_builds: u64,
    pub bytes_per_particle: f64,
    /// How the initial configuration was made.
    pub placement: String,
    /// Final state hash, 16 hex digits.
    pub final_hash: String,
    #[serde(skip)]
    pub summary: Option<Summary>,
    pub averages: BTreeMap<String, (f64, f64)>,
    pub trace: Option<PathBuf>,
}

/// A run that could not start or could not finish.
#[derive(Debug)]
pub struct RunError(pub String);

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for RunError {}

fn estimates(s: &Summary) -> BTreeMap<String, (f64, f64)> {
    let e = |x: Estimate| (x.mean, x.error);
    BTreeMap::from([
        ("S2_tensor".to_string(), e(s.s2_tensor)),
        ("th2_tensor".to_string(), e(s.th2_tensor)),
        ("S2_mean".to_string(), e(s.s2_mean)),
        ("S2_std".to_string(), (s.s2_std, f64::NAN)),
        ("omega".to_string(), e(s.omega)),
        ("rotation".to_string(), e(s.rotation)),
        ("pressure".to_string(), e(s.pressure)),
        ("shear_stress".to_string(), e(s.shear_stress)),
        ("mu".to_string(), e(s.mu)),
        ("eta_p".to_string(), e(s.eta_p)),
        ("energy".to_string(), e(s.energy)),
        ("Z".to_string(), e(s.z)),
        ("max_overlap".to_string(), (s.max_overlap, f64::NAN)),
        (
            "max_crossings".to_string(),
            (s.max_crossings as f64, f64::NAN),
        ),
    ])
}

/// Checks the output directory before anything runs, so that a run never dies at its end for a
/// reason known at its start and never replaces existing results unasked.
fn prepare_output(opts: &RunOptions) -> Result<(), RunError> {
    std::fs::create_dir_all(&opts.out).map_err(|e| {
        RunError(format!(
            "cannot create output directory {}: {e}",
            opts.out.display()
        ))
    })?;
    for name in ["trace.mcap", "summary.json"] {
        let p = opts.out.join(name);
        if p.exists() && !opts.force {
            return Err(RunError(format!(
                "{} exists; choose another --out or pass --force to replace it",
                p.display()
            )));
        }
    }
    let probe = opts.out.join(".shearsim-write-test");
    std::fs::write(&probe, b"ok").map_err(|e| {
        RunError(format!(
            "output directory {} is not writable: {e}",
            opts.out.display()
        ))
    })?;
    let _ = std::fs::remove_file(probe);
    Ok(())
}

/// Writes `bytes` to `path` through a temporary file and a rename, so a reader never sees half.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = path.with_extension("partial");
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(tmp, path)
}

/// Runs a scene to its end.
pub fn run_scene(scene: &Scene, opts: &RunOptions) -> Result<RunReport, RunError> {
    prepare_output(opts)?;
    let scene_toml = toml::to_string(scene).map_err(|e| RunError(format!("scene: {e}")))?;
    let mut bufs = Buffers::for_scene(scene)
        .map_err(|e| RunError(format!("scene: {}", explain(&e, scene))))?;
    let bytes_per_particle = bufs.layout.bytes_per_particle();
    let mut trace = if opts.trace {
        Some(
            TraceWriter::create(&opts.out.join("trace.mcap"), &scene_toml)
                .map_err(|e| RunError(e.0))?,
        )
    } else {
        None
    };
    let total = scene.total_steps();
    let every = scene.sample_every();
    let hash_every = every.saturating_mul(scene.output.hash_every);
    let n = scene.particles.n;
    let mut averages = RunAverages::new(scene.gdot(), scene.transient_steps());
    let bar = if opts.progress {
        let pb = indicatif::ProgressBar::new(total);
        pb.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} {pos}/{len} steps  {per_sec}  strain {msg}  eta {eta}",
            )
            .expect("a valid template"),
        );
        Some(pb)
    } else {
        None
    };

    let outcome = with_engine(
        scene,
        &mut bufs,
        Start::Fresh,
        |e: &mut dyn Engine| -> Result<(f64, u64, u64, Option<shearsim_core::sim::Placement>), String> {
            let start = Instant::now();
            let mut last_draw = start;
            let mut k = 0u64;
            let record_hash =
                |e: &dyn Engine, trace: &mut Option<TraceWriter>| -> Result<(), String> {
                    if let Some(t) = trace.as_mut() {
                        let h = e.header();
                        t.hash(h.step, h.strain, h.time, e.state_hash())
                            .map_err(|x| x.0)?;
                    }
                    Ok(())
                };
            record_hash(e, &mut trace)?;
            while k < total {
                if k % every == 0 {
                    let s = e.step_observed().map_err(|x| explain(&x, scene))?;
                    let rotation = averages.push(&s);
                    if let Some(t) = trace.as_mut() {
                        t.sample(&s, rotation).map_err(|x| x.0)?;
                    }
                    k += 1;
                } else {
                    let batch = (every - k % every).min(total - k).min(4096);
                    e.steps(batch).map_err(|x| explain(&x, scene))?;
                    k += batch;
                }
                if k % hash_every == 0 || k == total {
                    record_hash(e, &mut trace)?;
                }
                if let Some(pb) = &bar {
                    let now = Instant::now();
                    if now - last_draw > Duration::from_millis(200) {
                        pb.set_position(k);
                        pb.set_message(format!("{:.4}", e.header().strain));
                        last_draw = now;
                    }
                }
            }
            Ok((
                start.elapsed().as_secs_f64(),
                e.state_hash(),
                e.list_builds(),
                e.placement(),
            ))
        },
    )
    .map_err(|e| RunError(format!("scene: {}", explain(&e, scene))));
    if let Some(pb) = &bar {
        pb.finish_and_clear();
    }
    let summary = averages.summary();
    let est = estimates(&summary);
    let status = match &outcome {
        Ok(Ok(_)) => "complete".to_string(),
        Ok(Err(e)) | Err(RunError(e)) => format!("stopped: {e}"),
    };
    let mut meta: BTreeMap<String, String> = est
        .iter()
        .map(|(k, (m, e))| (k.clone(), format!("{m:e} +- {e:e}")))
        .collect();
    meta.insert("samples".into(), summary.samples.to_string());
    let trace_path = match (trace, &outcome) {
        // The run could not be set up (bad capacity, impossible placement): no trace of it.
        (Some(t), Err(_)) => {
            t.abandon();
            None
        }
        // Finished, or stopped by an error during the run: a complete trace saying which.
        (Some(t), Ok(_)) => Some(t.finish(&status, meta).map_err(|e| RunError(e.0))?),
        (None, _) => None,
    };
    let (wall, hash, builds, placement) = outcome?.map_err(RunError)?;
    let steps = total;
    let report = RunReport {
        n,
        steps,
        strain: steps as f64 * scene.gdot() * scene.run.dt,
        wall_seconds: wall,
        steps_per_second: steps as f64 / wall,
        ns_per_particle_step: wall * 1e9 / (steps as f64 * n as f64),
        particle_steps_per_second: steps as f64 * n as f64 / wall,
        list_builds: builds,
        bytes_per_particle,
        placement: match placement {
            Some(p) => match p.drawn_at_fraction {
                None => format!("drawn at the target phi, {} re-draw rounds for crossing spines", p.rounds),
                Some(fraction) => format!(
                    "drawn at phi = {:.4} ({} re-draw rounds), compressed to the target in {} relaxation steps",
                    fraction * scene.particles.phi,
                    p.rounds,
                    p.relaxation_steps
                ),
            },
            None => "given".into(),
        },
        final_hash: format!("{hash:016x}"),
        summary: Some(summary),
        averages: est,
        trace: trace_path,
    };
    let json = serde_json::to_string_pretty(&report).expect("report serialises");
    write_atomic(&opts.out.join("summary.json"), json.as_bytes()).map_err(|e| {
        RunError(format!(
            "cannot write {}: {e}",
            opts.out.join("summary.json").display()
        ))
    })?;
    Ok(report)
}

fn pm(e: Estimate) -> String {
    if e.mean.is_nan() {
        format!("{:>12}", "n/a")
    } else if e.error.is_nan() {
        format!("{:>12.6}", e.mean)
    } else {
        format!("{:>12.6} +- {:.2e}", e.mean, e.error)
    }
}

/// The summary table printed at the end of a run.
pub fn format_report(scene: &Scene, r: &RunReport) -> String {
    let mut out = String::new();
    let s = r.summary.expect("a finished run has a summary");
    let _ = writeln!(
        out,
        "shearsim {}: N = {}, alpha = {}, phi = {}, gdot = {:e}, dt = {}, {:?}",
        env!("CARGO_PKG_VERSION"),
        r.n,
        scene.particles.alpha,
        scene.particles.phi,
        scene.gdot(),
        scene.run.dt,
        scene.run.integrator
    );
    let _ = writeln!(
        out,
        "averages over {} samples after {} transient steps (errors from {} blocks of {} samples):",
        s.samples,
        scene.transient_steps(),
        s.blocks,
        s.block_len
    );
    let rows: [(&str, String); 14] = [
        ("S2 (ordering tensor)", pm(s.s2_tensor)),
        ("th2 (ordering tensor)", pm(s.th2_tensor)),
        ("<S2(gamma)>", pm(s.s2_mean)),
        ("std S2(gamma)", format!("{:>12.6}", s.s2_std)),
        ("-<omega>/gdot", pm(s.omega)),
        ("-<dtheta/dt>/gdot", pm(s.rotation)),
        ("pressure p", pm(s.pressure)),
        ("shear stress sigma", pm(s.shear_stress)),
        ("mu = sigma/p", pm(s.mu)),
        ("eta_p = p/gdot", pm(s.eta_p)),
        ("energy per particle", pm(s.energy)),
        ("Z", pm(s.z)),
        ("largest overlap", format!("{:>12.6}", s.max_overlap)),
        ("most crossed pairs", format!("{:>12}", s.max_crossings)),
    ];
    for (name, value) in rows {
        let _ = writeln!(out, "  {name:<24}{value}");
    }
    let threshold = 2.0 / (s.blocks as f64).sqrt();
    if s.blocks < 16 || s.block_correlation > threshold {
        let _ = writeln!(
            out,
            "  warning: blocks of {} samples are too short or too few for reliable error bars \
             ({} blocks, lag-1 autocorrelation of block means {:.2} > {:.2}): run longer",
            s.block_len, s.blocks, s.block_correlation, threshold
        );
    }
    let _ = writeln!(out, "performance: {} steps in {:.3} s: {:.1} steps/s, {:.2} ns per particle-step, {:.3e} particle-steps/s",
        r.steps, r.wall_seconds, r.steps_per_second, r.ns_per_particle_step, r.particle_steps_per_second);
    let _ = writeln!(out, "initial configuration: {}", r.placement);
    let _ = writeln!(
        out,
        "neighbour list builds: {}, memory {:.0} bytes per particle",
        r.list_builds, r.bytes_per_particle
    );
    let _ = writeln!(
        out,
        "final state hash: {} (step {}, strain {:.6})",
        r.final_hash, r.steps, r.strain
    );
    if let Some(t) = &r.trace {
        let _ = writeln!(out, "trace: {}", t.display());
    }
    out
}
