//! The `shearsim` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use shearsim::isa::{Isa, IsaChoice};
use shearsim::pairloop::PairLoop;
use shearsim::run::{format_report, resume, run_scene, RunOptions, Until};
use shearsim::scene::Scene;
use shearsim::threads::Threads;

/// Simulations of athermal, frictionless, bidisperse spherocylinders (and disks) under steady
/// shear, overdamped against an affinely deformed host fluid (Marschall, Keta, Olsson and Teitel,
/// PRL 122, 188002 (2019)). Runs are bit-for-bit reproducible.
#[derive(Parser)]
#[command(name = "shearsim", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene file to its end: progress bar, MCAP trace, summary table, summary.json and
    /// checkpoints (also written on SIGINT/SIGTERM and when a step fails).
    Run(RunArgs),
    /// Continue a run from a checkpoint, bit for bit, to its end or to --until.
    Resume(ResumeArgs),
    /// Re-run a stretch of a trace from its nearest embedded checkpoint and check every recorded
    /// observable, hash and checkpoint: prints "identical" or the first step and field that differ
    /// (exit status 1).
    Replay(ReplayArgs),
    /// Show a trace's scene, channels, message counts, step and strain range, status and averages.
    Inspect {
        /// The trace (.mcap).
        trace: PathBuf,
    },
    /// Write each observable channel of a trace as CSV, one file per channel.
    Export {
        /// The trace (.mcap).
        trace: PathBuf,
        /// Directory for the CSV files.
        #[arg(long, value_name = "DIR")]
        csv: PathBuf,
    },
    /// Compare two traces or two checkpoints: "identical" or the first difference (exit status 1).
    Diff { a: PathBuf, b: PathBuf },
    /// Error against run time: every integrator over a ladder of dt from one warmed-up start,
    /// against an RK4 reference at a small dt; writes converge.csv, converge.md, converge.svg.
    Converge(ConvergeArgs),
    /// The largest stable dt of each explicit integrator against phi and alpha, measured, beside
    /// the linear estimate from the largest eigenvalue of the contact stiffness.
    StabilityMap(StabilityArgs),
    /// Spectra of S2(gamma) and th2(gamma) against omega/gdot with fitted tail exponents, and
    /// block-averaged means, from a trace after its transient; writes analysis.md/.json,
    /// spectrum.csv and spectrum.svg.
    Analyze(AnalyzeArgs),
    /// Time the standard workloads (disks, alpha = 0.001 and alpha = 1 at N = 1024 with Euler,
    /// the paper's Heun rods, then disks over N and thread counts) and print ns per
    /// particle-step, particle-steps/s, memory per particle and the thread speed-up.
    Bench(BenchArgs),
    /// Run every combination of a sweep file's values (in parallel, restartable: finished points
    /// are skipped, interrupted ones resumed), then write table.csv and the standard plots.
    Sweep(SweepArgs),
    /// Golden state hashes of the fixture scenes: check them on this machine and build, or
    /// record them anew after an intended change of results.
    #[command(subcommand)]
    Golden(GoldenCommand),
}

#[derive(clap::Args)]
struct ConvergeArgs {
    /// The scene (its start, after its transient, is the common start of every run).
    scene: PathBuf,
    /// The dt ladder, comma separated; the interval must be a whole number of each.
    #[arg(long, value_delimiter = ',', default_value = "0.005,0.01,0.02,0.04")]
    dt: Vec<f64>,
    /// Integrators to compare, comma separated: euler, heun, rk4, bs23, implicit.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "euler,heun,rk4,bs23,implicit"
    )]
    integrators: Vec<String>,
    /// The tolerance ladder of the adaptive integrator (bs23), comma separated.
    #[arg(long, value_delimiter = ',', default_value = "1e-5,1e-6,1e-7,1e-8")]
    tolerances: Vec<f64>,
    /// Trajectory interval in t0 (short: before chaos dominates).
    #[arg(long, value_name = "T", default_value_t = 1.0)]
    time: f64,
    /// Strain interval for the run-average comparison (0: skip).
    #[arg(long, value_name = "G", default_value_t = 0.0)]
    averages_strain: f64,
    /// Warm-up steps with the scene's integrator before the comparison [default: its transient].
    #[arg(long, value_name = "N")]
    warmup_steps: Option<u64>,
    /// Timed repetitions of each trajectory run (the table shows the median wall time).
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// dt of the RK4 reference [default: the smallest dt / 8].
    #[arg(long, value_name = "DT")]
    reference_dt: Option<f64>,
    /// Output directory [default: runs/<scene name>-converge].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
}

#[derive(clap::Args)]
struct BenchArgs {
    /// Particle numbers of the disk scaling rows, comma separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "256,4096,16384,65536,262144"
    )]
    sizes: Vec<usize>,
    /// Seconds per timed stretch.
    #[arg(long, default_value_t = 1.0)]
    seconds: f64,
    /// Rounds, each timing one stretch of every workload in turn (the table shows the median).
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    /// Steps from the random start before timing.
    #[arg(long, default_value_t = 2000)]
    warmup: u64,
    /// Thread counts of the disk scaling rows, comma separated (1 to 16 each).
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    threads: Vec<usize>,
    /// Particle numbers of rod scaling rows (alpha 0.001 and alpha 1, Euler, one thread),
    /// comma separated [default: none].
    #[arg(long, value_delimiter = ',', value_name = "SIZES")]
    rod_sizes: Vec<usize>,
    /// Instruction set of the step: auto (avx512, else avx2, where the processor has it),
    /// avx512 (avx2 with its lane loops in AVX-512), avx2, baseline.
    #[arg(long, value_name = "ISA", default_value = "auto", value_parser = parse_isa)]
    isa: Isa,
    /// The rods' force loop: auto (times both on the run and runs the faster), lanes,
    /// branches. The same results either way.
    #[arg(long, value_name = "LOOP", default_value = "auto", value_parser = PairLoop::parse)]
    pair_loop: PairLoop,
}

#[derive(clap::Args)]
struct AnalyzeArgs {
    /// The trace (trace.mcap of a run).
    trace: PathBuf,
    /// Strain of the transient to leave out [default: the scene's].
    #[arg(long, value_name = "G")]
    transient: Option<f64>,
    /// Welch segment length in samples, a power of two [default: the largest <= samples/4].
    #[arg(long, value_name = "N")]
    segment: Option<usize>,
    /// Fitted range of omega/gdot, "lo,hi" [default: 10 x the lowest frequency to half the
    /// Nyquist frequency].
    #[arg(long, value_name = "LO,HI", value_delimiter = ',', num_args = 2)]
    fit: Option<Vec<f64>>,
    /// Blocks for the error bars of the means.
    #[arg(long, default_value_t = 32)]
    blocks: usize,
    /// Output directory [default: <trace directory>/analysis].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
}

#[derive(clap::Args)]
struct SweepArgs {
    /// The sweep file (TOML; see fixtures/sweeps/).
    sweep: PathBuf,
    /// Runs at a time [default: the number of cores].
    #[arg(long, value_name = "J")]
    jobs: Option<usize>,
    /// Output directory [default: runs/sweeps/<sweep file name>].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Only collect the table and plots from the points already complete.
    #[arg(long)]
    collect_only: bool,
}

#[derive(clap::Args)]
struct StabilityArgs {
    /// Particles per trial system.
    #[arg(long, default_value_t = 256)]
    n: usize,
    /// Shear rate of the trials.
    #[arg(long, default_value_t = 1e-3)]
    gdot: f64,
    #[arg(long, value_delimiter = ',', default_value = "0,0.001,1,4")]
    alphas: Vec<f64>,
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.80,0.83,0.86,0.89,0.92,0.95"
    )]
    phis: Vec<f64>,
    /// Integrators, comma separated: euler, heun, rk4, implicit.
    #[arg(long, value_delimiter = ',', default_value = "euler,heun,rk4,implicit")]
    integrators: Vec<String>,
    /// Steps of each trial.
    #[arg(long, default_value_t = 1500)]
    steps: u64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output directory [default: runs/stability-map].
    #[arg(long, value_name = "DIR", default_value = "runs/stability-map")]
    out: PathBuf,
}

#[derive(Subcommand)]
enum GoldenCommand {
    /// Recompute every hash of a golden file: a table of platform, scene, step, hash and
    /// "identical" or "DIFFERS" (exit status 1 if any differs).
    Check {
        /// The golden file (fixtures/golden/hashes.toml).
        file: PathBuf,
        /// Label of the platform column [default: this build's target triple].
        #[arg(long, value_name = "NAME")]
        platform: Option<String>,
        /// Change x of this particle by one ulp after the initial configuration (to show that
        /// the check notices the smallest change there is).
        #[arg(long, value_name = "PARTICLE")]
        perturb_ulp: Option<usize>,
        /// Instruction set of the step: auto (avx512, else avx2, where the processor has it),
        /// avx512 (avx2 with its lane loops in AVX-512), avx2, baseline.
        #[arg(long, value_name = "ISA", default_value = "auto", value_parser = parse_isa)]
        isa: Isa,
        /// The rods' force loop: auto (times both and runs the faster), lanes, branches.
        #[arg(long, value_name = "LOOP", default_value = "auto", value_parser = PairLoop::parse)]
        pair_loop: PairLoop,
    },
    /// Recompute and rewrite every hash of a golden file.
    Write {
        /// The golden file.
        file: PathBuf,
    },
}

#[derive(clap::Args)]
struct ReplayArgs {
    /// The trace (.mcap) to replay.
    trace: PathBuf,
    /// Start at the last embedded checkpoint at or before this step.
    #[arg(long, value_name = "STEP", default_value_t = 0)]
    from: u64,
    /// Stop at this step [default: the last recorded step].
    #[arg(long, value_name = "STEP")]
    to: Option<u64>,
    /// Also write the full state at this step as dump-STEP.ckpt and dump-STEP.csv (one row a
    /// particle) and stop there.
    #[arg(long, value_name = "STEP")]
    dump: Option<u64>,
    /// Directory for --dump files [default: the trace's directory].
    #[arg(long, value_name = "DIR")]
    dump_dir: Option<PathBuf>,
}

#[derive(clap::Args)]
struct ResumeArgs {
    /// The checkpoint file (checkpoint.ckpt in a run's output directory, or one dumped by replay).
    checkpoint: PathBuf,
    /// Run to this total strain instead of the scene's end.
    #[arg(long, value_name = "G", conflicts_with = "until_steps")]
    until: Option<f64>,
    /// Run to this total step count instead of the scene's end.
    #[arg(long, value_name = "N")]
    until_steps: Option<u64>,
    /// Steps between checkpoint files in this resume [default: the run's checkpoint.every, in
    /// the checkpoint's scene]. The trace's embedded checkpoints keep the run's cadence.
    #[arg(long, value_name = "N", value_parser = parse_checkpoint_every)]
    checkpoint_every: Option<u64>,
    /// Output directory [default: the checkpoint's directory]. The trace of the resumed stretch
    /// is trace.from-<step>.mcap there; summary.json and checkpoint.ckpt are updated.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    #[command(flatten)]
    output: OutputFlags,
}

/// What a run or a resume writes and prints.
#[derive(clap::Args)]
struct OutputFlags {
    /// Replace earlier results in the output directory (run: trace.mcap, summary.json,
    /// checkpoint.ckpt; resume: trace.from-<step>.mcap).
    #[arg(long)]
    force: bool,
    /// Do not write the MCAP trace (summary.json and checkpoints are still written).
    #[arg(long)]
    no_trace: bool,
    /// No progress bar and no table: print only the final state hash.
    #[arg(long)]
    quiet: bool,
    /// Threads of the pair loop, 1 to 16 (for large N; changes speed, never results).
    #[arg(long, value_name = "T", default_value = "1", value_parser = parse_threads)]
    threads: Threads,
    /// Instruction set of the step: auto (avx512, else avx2, where the processor has it),
    /// avx512 (avx2 with its lane loops in AVX-512), avx2, baseline
    /// (changes speed, never results).
    #[arg(long, value_name = "ISA", default_value = "auto", value_parser = parse_isa)]
    isa: Isa,
    /// The rods' force loop: auto (times both on the run, again every 5 minutes, and runs the
    /// faster), lanes, branches (changes speed, never results).
    #[arg(long, value_name = "LOOP", default_value = "auto", value_parser = PairLoop::parse)]
    pair_loop: PairLoop,
}

fn parse_isa(s: &str) -> Result<Isa, String> {
    Isa::choose(IsaChoice::parse(s)?)
}

fn parse_threads(s: &str) -> Result<Threads, String> {
    let n: usize = s.parse().map_err(|_| {
        format!(
            "{s:?} is not a thread count: the allowed values are {}",
            Threads::ALLOWED
        )
    })?;
    Threads::new(n)
}

impl OutputFlags {
    fn options(&self, out: PathBuf) -> RunOptions {
        RunOptions {
            out,
            force: self.force,
            trace: !self.no_trace,
            progress: !self.quiet && std::io::IsTerminal::is_terminal(&std::io::stderr()),
            threads: self.threads,
            isa: self.isa,
            pair_loop: self.pair_loop,
            checkpoint_every: None,
        }
    }
}

fn parse_checkpoint_every(s: &str) -> Result<u64, String> {
    match s.parse::<u64>() {
        Ok(k) if k >= 1 => Ok(k),
        _ => Err(format!(
            "{s:?} is not a checkpoint cadence: the allowed values are integers >= 1 (steps)"
        )),
    }
}

#[derive(clap::Args)]
struct RunArgs {
    /// The scene file (TOML; see fixtures/scenes/ and the README for every field).
    scene: PathBuf,
    /// Output directory for trace.mcap and summary.json [default: runs/<scene name>, or
    /// runs/<scene name>.2, .3, ... if that holds earlier results].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Run this many steps instead of the scene's length (replaces run.strain / run.steps).
    #[arg(long, value_name = "N", conflicts_with = "strain")]
    steps: Option<u64>,
    /// Run to this total strain instead of the scene's length (simple shear only).
    #[arg(long, value_name = "G")]
    strain: Option<f64>,
    /// Strain of the initial transient left out of the averages (replaces run.transient).
    #[arg(long, value_name = "G", conflicts_with = "transient_steps")]
    transient: Option<f64>,
    /// Steps of the initial transient left out of the averages (replaces run.transient_steps).
    #[arg(long, value_name = "N")]
    transient_steps: Option<u64>,
    /// Seed of the initial configuration instead of the scene's run.seed.
    #[arg(long, value_name = "S")]
    seed: Option<u64>,
    /// Steps between checkpoint files (replaces checkpoint.every).
    #[arg(long, value_name = "N")]
    checkpoint_every: Option<u64>,
    #[command(flatten)]
    output: OutputFlags,
}

fn apply_overrides(scene: &mut Scene, a: &RunArgs) {
    if let Some(s) = a.steps {
        scene.run.steps = Some(s);
        scene.run.strain = None;
    }
    if let Some(g) = a.strain {
        scene.run.strain = Some(g);
        scene.run.steps = None;
    }
    if let Some(g) = a.transient {
        scene.run.transient = Some(g);
        scene.run.transient_steps = None;
    }
    if let Some(k) = a.transient_steps {
        scene.run.transient_steps = Some(k);
        scene.run.transient = None;
    }
    if let Some(s) = a.seed {
        scene.run.seed = s;
    }
    if let Some(k) = a.checkpoint_every {
        scene.checkpoint.every = Some(k);
        scene.checkpoint.every_strain = None;
    }
}

/// runs/<scene name>, or runs/<scene name>.2, .3, ... when earlier results are there: the default
/// never stops a run and never touches earlier results.
fn default_out(scene: &std::path::Path) -> PathBuf {
    let stem = scene
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "run".into());
    let base = PathBuf::from("runs").join(&stem);
    let taken = |p: &PathBuf| p.join("trace.mcap").exists() || p.join("summary.json").exists();
    if !taken(&base) {
        return base;
    }
    (2..)
        .map(|k| PathBuf::from("runs").join(format!("{stem}.{k}")))
        .find(|p| !taken(p))
        .expect("an unused name")
}

fn run(a: RunArgs) -> Result<(), String> {
    let mut scene = Scene::from_file(&a.scene).map_err(|e| e.to_string())?;
    apply_overrides(&mut scene, &a);
    scene
        .validate()
        .map_err(|e| format!("{} with the command-line overrides: {e}", a.scene.display()))?;
    let out = a.out.clone().unwrap_or_else(|| default_out(&a.scene));
    let opts = a.output.options(out);
    let report = run_scene(&scene, &opts).map_err(|e| e.to_string())?;
    if a.output.quiet {
        println!("{}", report.final_hash);
    } else {
        print!("{}", format_report(&scene, &report));
    }
    Ok(())
}

/// The directory a file is in ("." for a bare file name).
fn directory_of(file: &std::path::Path) -> PathBuf {
    match file.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

fn run_resume(a: ResumeArgs) -> Result<(), String> {
    let until = match (a.until, a.until_steps) {
        (Some(g), _) => Some(Until::Strain(g)),
        (None, Some(k)) => Some(Until::Steps(k)),
        (None, None) => None,
    };
    let out = a.out.clone().unwrap_or_else(|| directory_of(&a.checkpoint));
    let opts = RunOptions {
        checkpoint_every: a.checkpoint_every,
        ..a.output.options(out)
    };
    let report = resume(&a.checkpoint, until, &opts).map_err(|e| e.to_string())?;
    let scene = shearsim::checkpoint::Checkpoint::read(&a.checkpoint)
        .and_then(|c| c.scene())
        .map_err(|e| e.to_string())?;
    if a.output.quiet {
        println!("{}", report.final_hash);
    } else {
        print!("{}", format_report(&scene, &report));
    }
    Ok(())
}

fn run_replay(a: ReplayArgs) -> Result<ExitCode, String> {
    let dir = a.dump_dir.clone().unwrap_or_else(|| directory_of(&a.trace));
    let r = shearsim::replay::replay(&a.trace, a.from, a.to, a.dump, &dir)?;
    for f in &r.dumped {
        println!("wrote {}", f.display());
    }
    match r.difference {
        None => {
            println!(
                "identical: steps {} to {} replayed from the embedded checkpoint at step {}, {} recorded messages checked",
                r.start_step, r.end_step, r.start_step, r.messages_checked
            );
            Ok(ExitCode::SUCCESS)
        }
        Some(d) => {
            println!("{d}");
            Ok(ExitCode::from(1))
        }
    }
}

fn parse_integrators(names: &[String]) -> Result<Vec<shearsim::scene::Integrator>, String> {
    use shearsim::scene::Integrator;
    names
        .iter()
        .map(|s| match s.as_str() {
            "euler" => Ok(Integrator::Euler),
            "heun" => Ok(Integrator::Heun),
            "rk4" => Ok(Integrator::Rk4),
            "bs23" => Ok(Integrator::Bs23),
            "implicit" => Ok(Integrator::Implicit),
            other => Err(format!(
                "--integrators: unknown integrator {other:?}; allowed: euler, heun, rk4, bs23, implicit"
            )),
        })
        .collect()
}

fn run_bench(a: BenchArgs) -> Result<ExitCode, String> {
    use shearsim::bench::{measure_all, over_n, standard, table};
    if !(a.seconds > 0.0 && a.seconds.is_finite()) || a.repeats == 0 {
        return Err("--seconds must be > 0 and --repeats >= 1".into());
    }
    let workloads = standard(&a.sizes, &a.threads, &a.rod_sizes)?;
    println!(
        "shearsim {} ({}), release build: {}, instruction set: {}, rods' pair loop: {}, transparent huge pages: {}",
        env!("CARGO_PKG_VERSION"),
        env!("SHEARSIM_TARGET"),
        !cfg!(debug_assertions),
        a.isa,
        a.pair_loop,
        shearsim::engine::huge_page_mode().unwrap_or_else(|| "unknown".into())
    );
    let rows = measure_all(
        &workloads,
        (a.isa, a.pair_loop),
        a.warmup,
        a.seconds,
        a.repeats,
        &mut |m| eprintln!("{m}"),
    )?;
    print!("{}", table(&rows, a.repeats));
    print!("{}", over_n(&rows));
    Ok(ExitCode::SUCCESS)
}

fn run_analyze(a: AnalyzeArgs) -> Result<ExitCode, String> {
    let fit = match a.fit.as_deref() {
        None => None,
        Some([lo, hi]) if lo > &0.0 && lo < hi => Some((*lo, *hi)),
        Some(v) => return Err(format!("--fit {v:?}: allowed lo,hi with 0 < lo < hi")),
    };
    if a.blocks < 2 {
        return Err(format!("--blocks {}: allowed 2 or more", a.blocks));
    }
    let out = a.out.unwrap_or_else(|| {
        a.trace
            .parent()
            .unwrap_or(std::path::Path::new("."))
            .join("analysis")
    });
    let opts = shearsim::analyze::AnalyzeOptions {
        transient: a.transient,
        segment: a.segment,
        fit,
        blocks: a.blocks,
        out,
    };
    let r = shearsim::analyze::analyze(&a.trace, &opts)?;
    print!(
        "{}",
        std::fs::read_to_string(&r.files[1]).map_err(|e| e.to_string())?
    );
    for f in &r.files {
        println!("wrote {}", f.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn run_sweep(a: SweepArgs) -> Result<ExitCode, String> {
    use shearsim::sweep::{run_points, write_results, Outcome, Sweep};
    let sweep = Sweep::load(&a.sweep)?;
    let out = a.out.unwrap_or_else(|| {
        let stem = a.sweep.file_stem().map_or("sweep".into(), |s| s.to_owned());
        PathBuf::from("runs/sweeps").join(stem)
    });
    std::fs::create_dir_all(&out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
    let total = sweep.points.len();
    println!("{total} points into {}", out.display());
    let mut failed = 0;
    if !a.collect_only {
        let jobs = a
            .jobs
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        if jobs == 0 {
            return Err("--jobs 0: allowed at least 1".into());
        }
        let bin = std::env::current_exe().map_err(|e| format!("cannot find own binary: {e}"))?;
        let outcomes = run_points(&sweep, &out, &bin, jobs, |p, o| {
            let what = match o {
                Outcome::AlreadyComplete => "already complete".to_string(),
                Outcome::Ran => "done".to_string(),
                Outcome::Resumed => "done (resumed from its checkpoint)".to_string(),
                Outcome::Failed(m) => format!("FAILED: {m}"),
            };
            println!("{}: {what}", p.name);
        })?;
        failed = outcomes
            .iter()
            .filter(|o| matches!(o, Outcome::Failed(_)))
            .count();
    }
    let (files, rows) = write_results(&sweep, &out)?;
    println!("{rows} of {total} points complete");
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(if failed > 0 {
        eprintln!("{failed} points failed: see their log.txt");
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

fn run_stability(a: StabilityArgs) -> Result<ExitCode, String> {
    let opts = shearsim::stability::MapOptions {
        integrators: parse_integrators(&a.integrators)?,
        alphas: a.alphas,
        phis: a.phis,
        n: a.n,
        gdot: a.gdot,
        steps: a.steps,
        seed: a.seed,
        out: a.out,
    };
    let (_, files) = shearsim::stability::stability_map(&opts)?;
    print!(
        "{}",
        std::fs::read_to_string(&files[1]).map_err(|e| e.to_string())?
    );
    for f in &files {
        println!("wrote {}", f.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn run_converge(a: ConvergeArgs) -> Result<ExitCode, String> {
    let scene = Scene::from_file(&a.scene).map_err(|e| e.to_string())?;
    let integrators = parse_integrators(&a.integrators)?;
    if let Some(bad) = a.dt.iter().find(|d| !(**d > 0.0 && d.is_finite())) {
        return Err(format!("--dt: {bad} is not a finite time step > 0"));
    }
    let out = a.out.clone().unwrap_or_else(|| {
        let stem = a
            .scene
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "scene".into());
        PathBuf::from("runs").join(format!("{stem}-converge"))
    });
    let opts = shearsim::converge::ConvergeOptions {
        integrators,
        dts: a.dt.clone(),
        time: a.time,
        averages_strain: a.averages_strain,
        warmup_steps: a.warmup_steps,
        reference_dt: a.reference_dt,
        tolerances: a.tolerances.clone(),
        repeats: a.repeats,
        out,
    };
    let c = shearsim::converge::converge(&scene, &opts)?;
    print!(
        "{}",
        std::fs::read_to_string(&c.files[1]).map_err(|e| e.to_string())?
    );
    for f in &c.files {
        println!("wrote {}", f.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn run_tool(c: Command) -> Result<ExitCode, String> {
    match c {
        Command::Run(a) => run(a).map(|()| ExitCode::SUCCESS),
        Command::Resume(a) => run_resume(a).map(|()| ExitCode::SUCCESS),
        Command::Replay(a) => run_replay(a),
        Command::Converge(a) => run_converge(a),
        Command::StabilityMap(a) => run_stability(a),
        Command::Sweep(a) => run_sweep(a),
        Command::Analyze(a) => run_analyze(a),
        Command::Bench(a) => run_bench(a),
        Command::Inspect { trace } => {
            print!("{}", shearsim::inspect::inspect(&trace)?);
            Ok(ExitCode::SUCCESS)
        }
        Command::Export { trace, csv } => {
            for f in shearsim::inspect::export_csv(&trace, &csv)? {
                println!("{}", f.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Golden(GoldenCommand::Check {
            file,
            platform,
            perturb_ulp,
            isa,
            pair_loop,
        }) => {
            let rows = shearsim::golden::check(&file, perturb_ulp, (isa, pair_loop))?;
            let platform = platform.unwrap_or_else(|| env!("SHEARSIM_TARGET").to_string());
            print!("{}", shearsim::golden::format_rows(&rows, &platform));
            Ok(if rows.iter().all(|r| r.identical()) {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            })
        }
        Command::Golden(GoldenCommand::Write { file }) => {
            shearsim::golden::write(&file)?;
            println!("wrote {}", file.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Diff { a, b } => match shearsim::inspect::diff(&a, &b)? {
            None => {
                println!("identical");
                Ok(ExitCode::SUCCESS)
            }
            Some(d) => {
                println!("{d}");
                Ok(ExitCode::from(1))
            }
        },
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run_tool(cli.command) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            // 130 = stopped by SIGINT/SIGTERM with a checkpoint, as shells report an interrupt.
            if e.starts_with("interrupted") {
                ExitCode::from(130)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
