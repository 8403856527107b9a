//! `shearsim run`: drive a scene to its end, sampling observables into the trace and the run
//! averages, and report the averages and the speed.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;
use shearsim_core::averages::{Estimate, RunAverages, Summary};

use std::sync::atomic::AtomicBool;
use std::sync::{Arc, OnceLock};

use crate::checkpoint::Checkpoint;
use crate::distributions::Distributions;
use crate::driver::{Drive, Stop, TimeSpent};
use crate::engine::{explain, with_engine, Buffers, Engine, Start};
use crate::isa::Isa;
use crate::pairloop::{LoopUse, PairLoop};
use crate::scene::Scene;
use crate::threads::Threads;
use crate::trace::{distributions_message, Sink, TraceWriter};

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
    /// Threads of the pair loop (changes speed, never results).
    pub threads: Threads,
    /// The instruction set of the step (changes speed, never results).
    pub isa: Isa,
    /// The rods' force loop (changes speed, never results).
    pub pair_loop: PairLoop,
    /// Steps between checkpoint files instead of the scene's checkpoint.every (resume
    /// --checkpoint-every; the trace's embedded checkpoints keep the scene's cadence).
    pub checkpoint_every: Option<u64>,
}

/// What a finished run reports.
#[derive(Clone, Debug, Serialize)]
pub struct RunReport {
    pub n: usize,
    /// Steps done by this process.
    pub steps: u64,
    /// The step and strain the run ended at.
    pub step: u64,
    pub strain: f64,
    /// complete, interrupted or stopped, with the reason.
    pub status: String,
    pub wall_seconds: f64,
    /// Where the run loop's wall time went.
    pub time: TimeSpent,
    pub steps_per_second: f64,
    pub ns_per_particle_step: f64,
    pub particle_steps_per_second: f64,
    pub list_builds: u64,
    /// What the neighbour list holds: pairs by "centres" or by "spines" (neighbours.list_by).
    pub list_by: String,
    pub bytes_per_particle: f64,
    /// Threads of the pair loop.
    pub threads: usize,
    /// The instruction set the step ran in.
    pub isa: String,
    /// How the unobserved steps used the rods' two force loops (none for disks and the
    /// implicit scheme).
    pub pair_loop: Option<LoopUse>,
    /// How the initial configuration was made.
    pub placement: String,
    /// Final state hash, 16 hex digits.
    pub final_hash: String,
    #[serde(skip)]
    pub summary: Option<Summary>,
    pub averages: BTreeMap<String, (f64, f64)>,
    pub trace: Option<PathBuf>,
    pub checkpoint: Option<PathBuf>,
    /// Checkpoint files this process wrote, and the steps between them.
    pub checkpoints_written: u64,
    pub checkpoint_every: u64,
    /// The distributions the scene asked for, normalised, with error bars.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distributions: Option<serde_json::Value>,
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

/// Files a run writes into its output directory.
pub const CHECKPOINT_FILE: &str = "checkpoint.ckpt";

/// Fewer blocks of samples than this make the summary warn that its error bars are unreliable.
const MIN_BLOCKS: usize = 16;

/// Checks the output directory before anything runs, so that a run never dies at its end for a
/// reason known at its start and never replaces existing results unasked.
fn prepare_output(out: &Path, names: &[&str], force: bool) -> Result<(), RunError> {
    std::fs::create_dir_all(out).map_err(|e| {
        RunError(format!(
            "cannot create output directory {}: {e}",
            out.display()
        ))
    })?;
    for name in names {
        let p = out.join(name);
        if p.exists() && !force {
            return Err(RunError(format!(
                "{} exists; choose another --out or pass --force to replace it",
                p.display()
            )));
        }
    }
    let probe = out.join(".shearsim-write-test");
    std::fs::write(&probe, b"ok").map_err(|e| {
        RunError(format!(
            "output directory {} is not writable: {e}",
            out.display()
        ))
    })?;
    let _ = std::fs::remove_file(probe);
    Ok(())
}

/// Free bytes for an unprivileged writer on the file system holding `dir` (None where the
/// platform cannot say).
fn free_bytes(dir: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let path = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `path` is a valid NUL-terminated string and `st` a valid out-parameter.
    if unsafe { libc::statvfs(path.as_ptr(), &mut st) } != 0 {
        return None;
    }
    Some(st.f_bavail as u64 * st.f_frsize as u64)
}

/// A generous estimate of what a run from `from_step` writes: trace messages (about 22 bytes
/// each compressed, counted as 64), embedded checkpoints, and the checkpoint file with its
/// temporary copy.
fn estimated_output_bytes(scene: &Scene, from_step: u64, trace: bool) -> u64 {
    let checkpoint = 48 * scene.particles.n as u64 + 8 * 1024;
    let steps = scene.total_steps().saturating_sub(from_step);
    let samples = steps / scene.sample_every() + 2;
    let embedded = scene
        .checkpoint_every()
        .saturating_mul(scene.checkpoint.in_trace.max(1));
    let trace_bytes = if trace {
        samples * 16 * 64 + (steps / embedded + 2) * checkpoint
    } else {
        0
    };
    trace_bytes + 2 * checkpoint + 64 * 1024
}

/// Refuses a run that the output file system cannot hold, before it starts.
fn check_space(out: &Path, scene: &Scene, from_step: u64, trace: bool) -> Result<(), RunError> {
    let need = estimated_output_bytes(scene, from_step, trace);
    match free_bytes(out) {
        Some(free) if free < need => Err(RunError(format!(
            "not enough space in {}: {:.1} MB free, the run writes about {:.1} MB (trace and checkpoints); \
             free some space, choose another --out, or pass --no-trace",
            out.display(),
            free as f64 / 1e6,
            need as f64 / 1e6
        ))),
        _ => Ok(()),
    }
}

/// Writes `bytes` to `path` through a temporary file, fsync and a rename, so that a reader (or a
/// crash) never sees a half-written file under the final name.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = path.with_extension("partial");
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(tmp, path)?;
    // Make the rename itself durable where the platform allows syncing a directory.
    if let Some(dir) = path.parent() {
        if let Ok(d) = std::fs::File::open(if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        }) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

/// SIGINT and SIGTERM set this flag: the run stops at the next step boundary with a checkpoint.
/// A second SIGINT while it is set ends the process at once.
pub fn interrupt_flag() -> Arc<AtomicBool> {
    static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            let _ = signal_hook::flag::register_conditional_shutdown(sig, 130, Arc::clone(&flag));
            let _ = signal_hook::flag::register(sig, Arc::clone(&flag));
        }
        flag
    })
    .clone()
}

/// Runs a scene from a fresh random start.
pub fn run_scene(scene: &Scene, opts: &RunOptions) -> Result<RunReport, RunError> {
    let scene = scene.resolved();
    prepare_output(
        &opts.out,
        &["trace.mcap", "summary.json", CHECKPOINT_FILE],
        opts.force,
    )?;
    check_space(&opts.out, &scene, 0, opts.trace)?;
    let mut bufs = Buffers::for_scene(&scene)
        .map_err(|e| RunError(format!("scene: {}", explain(&e, &scene))))?;
    bufs.set_threads(opts.threads);
    bufs.set_isa(opts.isa);
    bufs.set_pair_loop(opts.pair_loop);
    let averages = RunAverages::new(scene.gdot(), scene.transient_steps());
    let distributions = Distributions::for_scene(&scene, &bufs.header)
        .map_err(|e| RunError(format!("scene: {}", explain(&e, &scene))))?;
    execute(
        &scene,
        bufs,
        Start::Fresh,
        (averages, distributions),
        0,
        &opts.out.join("trace.mcap"),
        opts,
    )
}

/// How far a resumed run goes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Until {
    Strain(f64),
    Steps(u64),
}

/// Continues the run of a checkpoint, bit for bit, to the scene's end or to `until`.
pub fn resume(
    checkpoint: &Path,
    until: Option<Until>,
    opts: &RunOptions,
) -> Result<RunReport, RunError> {
    let ck = Checkpoint::read(checkpoint).map_err(|e| RunError(e.0))?;
    let mut scene = ck.scene().map_err(|e| RunError(e.0))?;
    match until {
        Some(Until::Strain(g)) => {
            scene.run.strain = Some(g);
            scene.run.steps = None;
        }
        Some(Until::Steps(k)) => {
            scene.run.steps = Some(k);
            scene.run.strain = None;
        }
        None => {}
    }
    scene
        .validate()
        .map_err(|e| RunError(format!("resume --until: {e}")))?;
    let scene = scene.resolved();
    let step = ck.header.step;
    if step > scene.total_steps() {
        return Err(RunError(format!(
            "the checkpoint is at step {step}, beyond the requested end (step {})",
            scene.total_steps()
        )));
    }
    let trace_name = format!("trace.from-{step}.mcap");
    prepare_output(&opts.out, &[&trace_name], opts.force)?;
    check_space(&opts.out, &scene, step, opts.trace)?;
    let mut bufs = Buffers::holding(&scene, ck.header, &ck.arena)
        .map_err(|e| RunError(format!("checkpoint: {e}")))?;
    bufs.set_threads(opts.threads);
    bufs.set_isa(opts.isa);
    bufs.set_pair_loop(opts.pair_loop);
    let distributions = Distributions::resumed(&scene, &ck.header, &ck.driver.observers)
        .map_err(|e| RunError(format!("checkpoint: {e}")))?;
    let trace = opts.out.join(trace_name);
    execute(
        &scene,
        bufs,
        Start::AsIs,
        (ck.driver.averages, distributions),
        ck.driver.sequence,
        &trace,
        opts,
    )
}

fn execute(
    scene: &Scene,
    mut bufs: Buffers,
    start: Start,
    (averages, distributions): (RunAverages, Option<Distributions>),
    sequence: u32,
    trace_path: &Path,
    opts: &RunOptions,
) -> Result<RunReport, RunError> {
    let scene_toml = crate::scene::to_toml(scene);
    let bytes_per_particle = bufs.layout.bytes_per_particle();
    let list_by = if bufs.layout.spine_list {
        "spines"
    } else {
        "centres"
    };
    let mut trace = if opts.trace {
        Some(TraceWriter::create(trace_path, &scene_toml, sequence).map_err(|e| RunError(e.0))?)
    } else {
        None
    };
    let total = scene.total_steps();
    let n = scene.particles.n;
    let bar = opts.progress.then(|| {
        let pb = indicatif::ProgressBar::new(total);
        pb.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} {pos}/{len} steps  {per_sec}  strain {msg}  eta {eta}",
            )
            .expect("a valid template"),
        );
        pb.set_position(bufs.header.step);
        pb
    });
    let flag = interrupt_flag();
    let checkpoint_file = opts.out.join(CHECKPOINT_FILE);
    let mut drive = Drive {
        scene,
        scene_toml: &scene_toml,
        until: total,
        averages,
        distributions,
        sink: trace.as_mut().map(|t| t as &mut dyn Sink),
        checkpoint_file: Some(checkpoint_file.clone()),
        checkpoint_every: opts.checkpoint_every,
        interrupt: Some(&flag),
        progress: bar.as_ref(),
        hash_at_end: true,
    };
    let outcome = with_engine(scene, &mut bufs, start, |e: &mut dyn Engine| {
        let driven = drive.run(e);
        (
            driven,
            e.state_hash(),
            (e.list_builds(), e.pair_loop()),
            e.placement(),
            e.header().step,
            e.header().strain,
        )
    })
    .map_err(|e| RunError(format!("scene: {}", explain(&e, scene))));
    let averages = drive.averages;
    let distributions = drive.distributions;
    if let Some(pb) = &bar {
        pb.finish_and_clear();
    }
    let (driven, hash, (builds, pair_loop), placement, step, strain) = match outcome {
        Ok(o) => o,
        Err(e) => {
            // The run could not be set up (bad capacity, impossible placement): no trace of it.
            if let Some(t) = trace {
                t.abandon();
            }
            return Err(e);
        }
    };
    let summary = averages.summary();
    let est = estimates(&summary);
    let status = match &driven.stop {
        Stop::Completed => "complete".to_string(),
        Stop::Interrupted(k) => format!(
            "interrupted at step {k}; resume with: shearsim resume {}",
            checkpoint_file.display()
        ),
        Stop::Failed(m) => format!("stopped: {m}"),
    };
    let mut meta: BTreeMap<String, String> = est
        .iter()
        .map(|(k, (m, e))| (k.clone(), format!("{m:e} +- {e:e}")))
        .collect();
    meta.insert("samples".into(), summary.samples.to_string());
    let distributions_json = distributions.as_ref().map(|d| d.to_json());
    if let Some(d) = &distributions {
        d.write_files(&opts.out).map_err(RunError)?;
        if let (Some(t), Some(v)) = (trace.as_mut(), &distributions_json) {
            let m = distributions_message(bufs.header.time, v);
            t.put(m).map_err(RunError)?;
        }
    }
    let trace_path = match trace {
        Some(t) => Some(t.finish(&status, meta).map_err(|e| RunError(e.0))?),
        None => None,
    };
    let steps = driven.steps;
    let report = RunReport {
        n,
        steps,
        step,
        strain,
        status: status.clone(),
        wall_seconds: driven.wall_seconds,
        time: driven.time,
        steps_per_second: steps as f64 / driven.wall_seconds,
        ns_per_particle_step: driven.wall_seconds * 1e9 / (steps as f64 * n as f64),
        particle_steps_per_second: steps as f64 * n as f64 / driven.wall_seconds,
        list_builds: builds,
        list_by: list_by.into(),
        bytes_per_particle,
        threads: opts.threads.0,
        isa: opts.isa.to_string(),
        pair_loop,
        placement: match placement {
            Some(p) => {
                let drawn = match p.drawn_at_fraction {
                    None => format!("drawn at the target phi, {} re-draw rounds for crossing spines", p.rounds),
                    Some(fraction) => format!(
                        "drawn at phi = {:.4} ({} re-draw rounds), compressed to the target in {} relaxation steps",
                        fraction * scene.particles.phi,
                        p.rounds,
                        p.relaxation_steps
                    ),
                };
                let pt = &scene.particles;
                if pt.relax_steps > 0 {
                    format!(
                        "{drawn}, then relaxed without flow for {} steps of dt = {}",
                        pt.relax_steps, pt.relax_dt
                    )
                } else {
                    drawn
                }
            }
            None => "resumed from a checkpoint".into(),
        },
        final_hash: format!("{hash:016x}"),
        summary: Some(summary),
        averages: est,
        trace: trace_path,
        checkpoint: Some(checkpoint_file),
        checkpoints_written: driven.checkpoints_written,
        checkpoint_every: driven.checkpoint_every,
        distributions: distributions_json,
    };
    let json = serde_json::to_string_pretty(&report).expect("report serialises");
    let summary_path = opts.out.join("summary.json");
    write_atomic(&summary_path, json.as_bytes())
        .map_err(|e| RunError(format!("cannot write {}: {e}", summary_path.display())))?;
    match driven.stop {
        Stop::Completed => Ok(report),
        Stop::Interrupted(_) | Stop::Failed(_) => Err(RunError(status)),
    }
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

/// The summary's warning when its error bars are unreliable: fewer than [`MIN_BLOCKS`] blocks
/// of samples, or block means whose lag-1 autocorrelation exceeds 2 / sqrt(blocks) (the blocks
/// are then shorter than the correlation time). It names the reasons that hold, with the
/// numbers, and `None` when neither does.
fn error_bar_warning(blocks: usize, block_len: u64, correlation: f64) -> Option<String> {
    let threshold = 2.0 / (blocks as f64).sqrt();
    let few = blocks < MIN_BLOCKS;
    let correlated = correlation > threshold;
    let what = match (few, correlated) {
        (false, false) => return None,
        (true, true) => "too short and too few",
        (true, false) => "too few",
        (false, true) => "too short",
    };
    let mut why = Vec::new();
    if few {
        why.push(format!("{blocks} blocks < {MIN_BLOCKS}"));
    }
    if correlated {
        why.push(format!(
            "lag-1 autocorrelation of block means {correlation:.2} > {threshold:.2}"
        ));
    }
    Some(format!(
        "warning: blocks of {block_len} samples are {what} for reliable error bars ({}): run longer",
        why.join(", ")
    ))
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
    if let Some(w) = error_bar_warning(s.blocks, s.block_len, s.block_correlation) {
        let _ = writeln!(out, "  {w}");
    }
    let _ = writeln!(out, "performance: {} steps in {:.3} s: {:.1} steps/s, {:.2} ns per particle-step, {:.3e} particle-steps/s ({} thread{}, {})",
        r.steps, r.wall_seconds, r.steps_per_second, r.ns_per_particle_step, r.particle_steps_per_second,
        r.threads, if r.threads == 1 { "" } else { "s" }, r.isa);
    let _ = writeln!(out, "time: {}", r.time.describe(r.wall_seconds));
    if let Some(u) = &r.pair_loop {
        let _ = writeln!(out, "rods' pair loop: {}", u.describe());
    }
    let _ = writeln!(out, "initial configuration: {}", r.placement);
    let _ = writeln!(
        out,
        "neighbour list (by {}) builds: {}, memory {:.0} bytes per particle",
        r.list_by, r.list_builds, r.bytes_per_particle
    );
    let _ = writeln!(
        out,
        "final state hash: {} (step {}, strain {:.6})",
        r.final_hash, r.step, r.strain
    );
    if let Some(c) = &r.checkpoint {
        let _ = writeln!(
            out,
            "checkpoint: {} ({} written, every {} steps and at the end)",
            c.display(),
            r.checkpoints_written,
            r.checkpoint_every
        );
    }
    if let Some(t) = &r.trace {
        let _ = writeln!(out, "trace: {}", t.display());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The warning names only the reasons that hold: 10 blocks with block means correlated
    /// 0.56 (below 2 / sqrt(10) = 0.63) are too few, not correlated; 62 blocks correlated 0.94
    /// (above 2 / sqrt(62) = 0.25) are too short; 64 blocks correlated 0.1 get no warning.
    #[test]
    fn the_error_bar_warning_gives_the_reasons_that_hold() {
        assert_eq!(
            error_bar_warning(10, 1, 0.56).unwrap(),
            "warning: blocks of 1 samples are too few for reliable error bars (10 blocks < 16): run longer"
        );
        assert_eq!(
            error_bar_warning(62, 32, 0.94).unwrap(),
            "warning: blocks of 32 samples are too short for reliable error bars (lag-1 autocorrelation of block means 0.94 > 0.25): run longer"
        );
        assert_eq!(
            error_bar_warning(8, 4, 0.9).unwrap(),
            "warning: blocks of 4 samples are too short and too few for reliable error bars (8 blocks < 16, lag-1 autocorrelation of block means 0.90 > 0.71): run longer"
        );
        assert_eq!(error_bar_warning(64, 32, 0.1), None);
        assert_eq!(
            error_bar_warning(16, 32, 0.5),
            None,
            "0.5 = 2 / sqrt(16) is not above"
        );
    }
}
