//! The `shearsim` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use shearsim::run::{format_report, resume, run_scene, RunOptions, Until};
use shearsim::scene::Scene;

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
    /// Output directory [default: the checkpoint's directory]. The trace of the resumed stretch
    /// is trace.from-<step>.mcap there; summary.json and checkpoint.ckpt are updated.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Replace trace.from-<step>.mcap if it exists.
    #[arg(long)]
    force: bool,
    /// Do not write a trace.
    #[arg(long)]
    no_trace: bool,
    /// No progress bar and no table: print only the final state hash.
    #[arg(long)]
    quiet: bool,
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
    /// Replace trace.mcap, summary.json and checkpoint.ckpt if they exist in the output directory.
    #[arg(long)]
    force: bool,
    /// Do not write the MCAP trace (summary.json is still written).
    #[arg(long)]
    no_trace: bool,
    /// No progress bar and no table: print only the final state hash.
    #[arg(long)]
    quiet: bool,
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
    let opts = RunOptions {
        out,
        force: a.force,
        trace: !a.no_trace,
        progress: !a.quiet && std::io::IsTerminal::is_terminal(&std::io::stderr()),
    };
    let report = run_scene(&scene, &opts).map_err(|e| e.to_string())?;
    if a.quiet {
        println!("{}", report.final_hash);
    } else {
        print!("{}", format_report(&scene, &report));
    }
    Ok(())
}

fn run_resume(a: ResumeArgs) -> Result<(), String> {
    let until = match (a.until, a.until_steps) {
        (Some(g), _) => Some(Until::Strain(g)),
        (None, Some(k)) => Some(Until::Steps(k)),
        (None, None) => None,
    };
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| match a.checkpoint.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        });
    let opts = RunOptions {
        out,
        force: a.force,
        trace: !a.no_trace,
        progress: !a.quiet && std::io::IsTerminal::is_terminal(&std::io::stderr()),
    };
    let report = resume(&a.checkpoint, until, &opts).map_err(|e| e.to_string())?;
    let scene = shearsim::checkpoint::Checkpoint::read(&a.checkpoint)
        .and_then(|c| c.scene())
        .map_err(|e| e.to_string())?;
    if a.quiet {
        println!("{}", report.final_hash);
    } else {
        print!("{}", format_report(&scene, &report));
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(a) => run(a),
        Command::Resume(a) => run_resume(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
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
