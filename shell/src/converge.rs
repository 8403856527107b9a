//! `shearsim converge`: accuracy against cost for every integrator and a ladder of time steps,
//! from one common start.
//!
//! (a) Trajectory error: from a warmed-up state, every (integrator, dt) runs the same short time
//! interval; the final positions (minimum image) and accumulated angles are compared with a
//! reference run (RK4 at a much smaller dt). Short means before chaos dominates: dense rod
//! packings also chatter across the parallel kink, so trajectories are comparable only briefly.
//! (b) Error of run averages: each (integrator, dt) runs a longer strain interval sampling at the
//! same times, and its S2 (ordering tensor) and pressure are compared with the reference's, with
//! the block/jackknife error bars of both.
//! Output: a table (CSV and Markdown), a log-log plot of error against wall time (SVG), and the
//! empirical order of each method (slope of log error against log dt).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use shearsim_core::averages::{Estimate, RunAverages};
use shearsim_core::lees_edwards::LeesEdwards;
use shearsim_core::state::Header;

use crate::engine::{explain, with_engine, Buffers, Start};
use crate::scene::{Integrator, Scene};
use crate::svg::{loglog, Series};

/// What to compare.
#[derive(Clone, Debug)]
pub struct ConvergeOptions {
    pub integrators: Vec<Integrator>,
    /// The dt ladder.
    pub dts: Vec<f64>,
    /// Time interval of the trajectory comparison, in t0 (a whole number of every dt).
    pub time: f64,
    /// Strain interval of the run-average comparison (0: skip it).
    pub averages_strain: f64,
    /// Steps of the scene's own integrator and dt before the comparison starts (default: the
    /// scene's transient).
    pub warmup_steps: Option<u64>,
    /// dt of the RK4 reference (default: the smallest dt of the ladder / 8).
    pub reference_dt: Option<f64>,
    /// The tolerance ladder of adaptive integrators (their first step is the scene's dt).
    pub tolerances: Vec<f64>,
    /// Timed repetitions of each trajectory run: the table shows the median wall time (every
    /// repetition must end in the same bits).
    pub repeats: usize,
    pub out: PathBuf,
}

/// Runs `f` `repeats` times (at least once): its result and the median wall time. Every
/// repetition must end in the same state, bit for bit.
fn median_of<T>(
    repeats: usize,
    mut f: impl FnMut() -> Result<(State, f64, T), String>,
) -> Result<(State, f64, T), String> {
    let (first, wall, extra) = f()?;
    let mut walls = vec![wall];
    for _ in 1..repeats {
        let (again, w, _) = f()?;
        if again
            .arena
            .iter()
            .zip(&first.arena)
            .any(|(a, b)| a.to_bits() != b.to_bits())
            || again.header != first.header
        {
            return Err("a repeated run ended in a different state: determinism is broken".into());
        }
        walls.push(w);
    }
    walls.sort_by(f64::total_cmp);
    Ok((first, walls[walls.len() / 2], extra))
}

/// One (integrator, dt) of the table.
#[derive(Clone, Debug)]
pub struct Row {
    pub integrator: Integrator,
    /// The step (for adaptive schemes: the mean accepted step over the interval).
    pub dt: f64,
    /// The tolerance of an adaptive scheme.
    pub tolerance: Option<f64>,
    pub wall_seconds: f64,
    pub ns_per_particle_step: f64,
    pub max_position_error: f64,
    pub rms_position_error: f64,
    pub max_angle_error: f64,
    pub rms_angle_error: f64,
    pub s2: Option<Estimate>,
    pub pressure: Option<Estimate>,
    /// Samples in the run averages (the same times in every run).
    pub samples: u64,
}

impl Row {
    /// The larger of the max position error (D_s) and the max angle error (radians).
    pub fn trajectory_error(&self) -> f64 {
        self.max_position_error.max(self.max_angle_error)
    }
}

/// The whole comparison.
#[derive(Clone, Debug)]
pub struct Converge {
    pub rows: Vec<Row>,
    pub reference_dt: f64,
    pub reference_s2: Option<Estimate>,
    pub reference_pressure: Option<Estimate>,
    pub reference_samples: u64,
    /// Empirical order of each integrator: slope of log(trajectory error) against log(dt), the
    /// trajectory error being the larger of the max position error (in D_s) and the max angle
    /// error (in radians).
    pub orders: Vec<(Integrator, f64)>,
    pub files: Vec<PathBuf>,
}

struct State {
    header: Header,
    arena: Vec<f64>,
}

fn with_integrator(scene: &Scene, integrator: Integrator, dt: f64) -> Scene {
    let mut s = scene.clone();
    s.run.integrator = integrator;
    s.run.dt = dt;
    // Long enough for any interval the comparison runs; cadences are in steps and unused here.
    s.run.strain = None;
    s.run.steps = Some(u64::MAX / 4);
    s.run.transient_steps = Some(0);
    s.run.transient = None;
    s
}

fn warm_start(scene: &Scene, steps: u64) -> Result<State, String> {
    let mut bufs = Buffers::for_scene(scene).map_err(|e| explain(&e, scene))?;
    with_engine(scene, &mut bufs, Start::Fresh, |e| {
        e.steps(steps).map_err(|x| explain(&x, scene))
    })
    .map_err(|e| explain(&e, scene))??;
    Ok(State {
        header: bufs.header,
        arena: bufs.arena,
    })
}

/// Buffers for `scene` holding the state `start`.
fn buffers_at(scene: &Scene, start: &State) -> Result<Buffers, String> {
    Buffers::holding(scene, start.header, &start.arena)
}

/// Runs from `start` for `steps` steps; with `sample_every`, also accumulates run averages.
fn run_from(
    scene: &Scene,
    start: &State,
    steps: u64,
    sample_every: Option<u64>,
) -> Result<(State, f64, Option<RunAverages>), String> {
    let mut bufs = buffers_at(scene, start)?;
    let mut averages = sample_every.map(|_| RunAverages::new(scene.gdot(), 0));
    let wall = with_engine(scene, &mut bufs, Start::AsIs, |e| -> Result<f64, String> {
        let t = Instant::now();
        match sample_every {
            None => e.steps(steps).map_err(|x| explain(&x, scene))?,
            Some(k) => {
                let avg = averages.as_mut().expect("averages with samples");
                let mut done = 0;
                while done < steps {
                    avg.push(&e.step_observed().map_err(|x| explain(&x, scene))?);
                    let batch = (k - 1).min(steps - done - 1);
                    e.steps(batch).map_err(|x| explain(&x, scene))?;
                    done += 1 + batch;
                }
            }
        }
        Ok(t.elapsed().as_secs_f64())
    })
    .map_err(|e| explain(&e, scene))??;
    Ok((
        State {
            header: bufs.header,
            arena: bufs.arena,
        },
        wall,
        averages,
    ))
}

/// Runs an adaptive scheme from `start` for `time` (ending exactly there), sampling every
/// `sample_time` when asked. Returns the state, the wall time, the averages and the steps taken.
fn run_adaptive(
    scene: &Scene,
    start: &State,
    time: f64,
    sample_time: Option<f64>,
) -> Result<(State, f64, Option<RunAverages>, u64), String> {
    let mut bufs = buffers_at(scene, start)?;
    let mut averages = sample_time.map(|_| RunAverages::new(scene.gdot(), 0));
    let wall = with_engine(scene, &mut bufs, Start::AsIs, |e| -> Result<f64, String> {
        let t = Instant::now();
        let target = e.header().time + time;
        let err = |x: shearsim_core::Error| explain(&x, scene);
        match (sample_time, averages.as_mut()) {
            (Some(every), Some(avg)) => {
                // Sample times from the start, not accumulated: the same times as a fixed-step run.
                let t0 = e.header().time;
                let samples = (time / every).round().max(1.0) as u64;
                for j in 0..samples {
                    let next = if j + 1 == samples {
                        target
                    } else {
                        t0 + (j + 1) as f64 * every
                    };
                    e.set_time_limit(next);
                    avg.push(&e.step_observed().map_err(err)?);
                    while e.header().time < next {
                        e.step().map_err(err)?;
                    }
                }
            }
            _ => {
                e.set_time_limit(target);
                while e.header().time < target {
                    e.step().map_err(err)?;
                }
            }
        }
        Ok(t.elapsed().as_secs_f64())
    })
    .map_err(|e| explain(&e, scene))??;
    let steps = bufs.header.step - start.header.step;
    Ok((
        State {
            header: bufs.header,
            arena: bufs.arena,
        },
        wall,
        averages,
        steps,
    ))
}

fn whole_steps(interval: f64, dt: f64) -> Result<u64, String> {
    let k = interval / dt;
    let r = k.round();
    if r < 1.0 || (k - r).abs() > 1e-6 * r {
        return Err(format!(
            "the interval {interval} is not a whole number of steps of dt = {dt}"
        ));
    }
    Ok(r as u64)
}

/// (max, rms) of position and angle differences.
fn errors(a: &State, reference: &State) -> (f64, f64, f64, f64) {
    let n = reference.header.n as usize;
    let bx = LeesEdwards::new(reference.header.lx, reference.header.le_offset);
    let (x, y, ang) = (&a.arena[..n], &a.arena[n..2 * n], &a.arena[4 * n..5 * n]);
    let (xr, yr, angr) = (
        &reference.arena[..n],
        &reference.arena[n..2 * n],
        &reference.arena[4 * n..5 * n],
    );
    let (mut pmax, mut psum, mut amax, mut asum) = (0.0f64, 0.0, 0.0f64, 0.0);
    for i in 0..n {
        let (dx, dy) = bx.separation(xr[i], yr[i], x[i], y[i]);
        let d2 = dx * dx + dy * dy;
        pmax = pmax.max(d2.sqrt());
        psum += d2;
        let da = ang[i] - angr[i];
        amax = amax.max(da.abs());
        asum += da * da;
    }
    (
        pmax,
        (psum / n as f64).sqrt(),
        amax,
        (asum / n as f64).sqrt(),
    )
}

fn name(i: Integrator) -> &'static str {
    i.name()
}

fn slope(points: &[(f64, f64)]) -> f64 {
    let pts: Vec<(f64, f64)> = points
        .iter()
        .filter(|p| p.0 > 0.0 && p.1 > 0.0)
        .map(|p| (p.0.ln(), p.1.ln()))
        .collect();
    let n = pts.len() as f64;
    if pts.len() < 2 {
        return f64::NAN;
    }
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx) * (p.0 - mx)).sum();
    sxy / sxx
}

/// Runs the comparison and writes converge.csv, converge.md and converge.svg into `opts.out`.
pub fn converge(scene: &Scene, opts: &ConvergeOptions) -> Result<Converge, String> {
    if opts.dts.is_empty() || opts.integrators.is_empty() {
        return Err("give at least one dt and one integrator".into());
    }
    if opts.integrators.iter().any(|i| i.adaptive()) && opts.tolerances.is_empty() {
        return Err("an adaptive integrator needs a tolerance ladder (--tolerances)".into());
    }
    std::fs::create_dir_all(&opts.out)
        .map_err(|e| format!("cannot create {}: {e}", opts.out.display()))?;
    let base = scene.resolved();
    let warm = warm_start(&base, opts.warmup_steps.unwrap_or(base.transient_steps()))?;
    let smallest = opts.dts.iter().copied().fold(f64::INFINITY, f64::min);
    let largest = opts.dts.iter().copied().fold(0.0, f64::max);
    let reference_dt = opts.reference_dt.unwrap_or(smallest / 8.0);
    let gdot = base.gdot();
    let averages_time = if gdot > 0.0 {
        opts.averages_strain / gdot
    } else {
        opts.averages_strain
    };
    // Samples for the averages every largest step: the same times for every run.
    let sample_time = largest;
    if opts.averages_strain > 0.0 && averages_time / sample_time < 32.0 {
        return Err(format!(
            "--averages-strain {} gives only {:.0} samples at one per largest dt ({largest}); \
             give at least 32 samples' worth",
            opts.averages_strain,
            averages_time / sample_time
        ));
    }

    let reference_scene = with_integrator(&base, Integrator::Rk4, reference_dt);
    let (reference, _, _) = run_from(
        &reference_scene,
        &warm,
        whole_steps(opts.time, reference_dt)?,
        None,
    )?;
    let reference_avg = if opts.averages_strain > 0.0 {
        let k = whole_steps(sample_time, reference_dt)?;
        run_from(
            &reference_scene,
            &warm,
            whole_steps(averages_time, reference_dt)?,
            Some(k),
        )?
        .2
    } else {
        None
    };
    let summary = |a: &Option<RunAverages>| a.as_ref().map(|a| a.summary());
    let ref_summary = summary(&reference_avg);

    let mut rows = Vec::new();
    for &integrator in opts.integrators.iter().filter(|i| i.adaptive()) {
        for &tol in &opts.tolerances {
            let mut s = with_integrator(&base, integrator, base.run.dt);
            s.run.tolerance = Some(tol);
            // Let the tolerance, not a step cap, choose the steps.
            s.run.dt_max = Some(10.0 * largest);
            let (end, wall, steps) = median_of(opts.repeats, || {
                run_adaptive(&s, &warm, opts.time, None).map(|(e, w, _, k)| (e, w, k))
            })?;
            let (pmax, prms, amax, arms) = errors(&end, &reference);
            let avg = if opts.averages_strain > 0.0 {
                run_adaptive(&s, &warm, averages_time, Some(sample_time))?.2
            } else {
                None
            };
            let sum = summary(&avg);
            rows.push(Row {
                integrator,
                dt: opts.time / steps.max(1) as f64,
                tolerance: Some(tol),
                wall_seconds: wall,
                ns_per_particle_step: wall * 1e9 / (steps.max(1) as f64 * base.particles.n as f64),
                max_position_error: pmax,
                rms_position_error: prms,
                max_angle_error: amax,
                rms_angle_error: arms,
                s2: sum.map(|x| x.s2_tensor),
                pressure: sum.map(|x| x.pressure),
                samples: sum.map_or(0, |x| x.samples),
            });
        }
    }
    for &integrator in opts.integrators.iter().filter(|i| !i.adaptive()) {
        for &dt in &opts.dts {
            let s = with_integrator(&base, integrator, dt);
            let steps = whole_steps(opts.time, dt)?;
            let (end, wall, _) = median_of(opts.repeats, || run_from(&s, &warm, steps, None))?;
            let (pmax, prms, amax, arms) = errors(&end, &reference);
            let avg = if opts.averages_strain > 0.0 {
                let k = whole_steps(sample_time, dt)?;
                run_from(&s, &warm, whole_steps(averages_time, dt)?, Some(k))?.2
            } else {
                None
            };
            let sum = summary(&avg);
            rows.push(Row {
                integrator,
                dt,
                tolerance: None,
                wall_seconds: wall,
                ns_per_particle_step: wall * 1e9 / (steps as f64 * base.particles.n as f64),
                max_position_error: pmax,
                rms_position_error: prms,
                max_angle_error: amax,
                rms_angle_error: arms,
                s2: sum.map(|x| x.s2_tensor),
                pressure: sum.map(|x| x.pressure),
                samples: sum.map_or(0, |x| x.samples),
            });
        }
    }
    let orders: Vec<(Integrator, f64)> = opts
        .integrators
        .iter()
        .map(|&i| {
            let pts: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| r.integrator == i)
                .map(|r| (r.dt, r.trajectory_error()))
                .collect();
            (i, slope(&pts))
        })
        .collect();
    let mut c = Converge {
        rows,
        reference_dt,
        reference_s2: ref_summary.map(|x| x.s2_tensor),
        reference_pressure: ref_summary.map(|x| x.pressure),
        reference_samples: ref_summary.map_or(0, |x| x.samples),
        orders,
        files: Vec::new(),
    };
    c.files = write_outputs(&c, scene, opts)?;
    Ok(c)
}

/// Which run reaches the trajectory accuracy of Heun at `dt` in the least wall time, and by what
/// factor it beats Heun there (None when Heun at that dt is not in the table).
pub fn fastest_to_heun(c: &Converge, dt: f64) -> Option<String> {
    let heun = c
        .rows
        .iter()
        .find(|r| r.integrator == Integrator::Heun && r.dt == dt)?;
    let target = heun.trajectory_error();
    let best = c
        .rows
        .iter()
        .filter(|r| r.trajectory_error() <= target)
        .min_by(|a, b| a.wall_seconds.total_cmp(&b.wall_seconds))?;
    let how = match best.tolerance {
        Some(t) => format!("tolerance {t:e} (mean dt {:.4})", best.dt),
        None => format!("dt = {}", best.dt),
    };
    Some(format!(
        "Fastest to Heun dt = {dt}'s accuracy ({target:.2e}): {} at {how}, error {:.2e}, median wall \
         {:.4} s against Heun's {:.4} s: {:.2}x faster.",
        name(best.integrator),
        best.trajectory_error(),
        best.wall_seconds,
        heun.wall_seconds,
        heun.wall_seconds / best.wall_seconds
    ))
}

fn fmt_est(e: Option<Estimate>) -> String {
    e.map_or(String::new(), |e| {
        format!("{:.6} ± {:.1e}", e.mean, e.error)
    })
}

fn write_outputs(
    c: &Converge,
    scene: &Scene,
    opts: &ConvergeOptions,
) -> Result<Vec<PathBuf>, String> {
    let mut csv = String::from(
        "integrator,tolerance,dt,wall_seconds,ns_per_particle_step,max_position_error,rms_position_error,max_angle_error,rms_angle_error,s2,s2_error,s2_minus_reference,pressure,pressure_error,pressure_minus_reference\n",
    );
    let diff = |e: Option<Estimate>, r: Option<Estimate>| match (e, r) {
        (Some(e), Some(r)) => format!("{:.3e}", e.mean - r.mean),
        _ => String::new(),
    };
    let (rs, rp) = (c.reference_s2, c.reference_pressure);
    for r in &c.rows {
        let _ = writeln!(
            csv,
            "{},{},{},{:e},{:.3},{:e},{:e},{:e},{:e},{},{},{},{},{},{}",
            name(r.integrator),
            r.tolerance.map_or(String::new(), |t| format!("{t:e}")),
            r.dt,
            r.wall_seconds,
            r.ns_per_particle_step,
            r.max_position_error,
            r.rms_position_error,
            r.max_angle_error,
            r.rms_angle_error,
            r.s2.map_or(String::new(), |e| format!("{:e}", e.mean)),
            r.s2.map_or(String::new(), |e| format!("{:e}", e.error)),
            diff(r.s2, rs),
            r.pressure
                .map_or(String::new(), |e| format!("{:e}", e.mean)),
            r.pressure
                .map_or(String::new(), |e| format!("{:e}", e.error)),
            diff(r.pressure, rp),
        );
    }
    let mut md = String::new();
    let p = &scene.particles;
    let _ = writeln!(md, "# Error against run time\n");
    let _ = writeln!(md, "Scene: N = {}, alpha = {}, phi = {}, gdot = {:e}. Trajectory interval {} t0 from a common warmed-up state; reference RK4 at dt = {}; averages over strain {}. Wall times: the median of {} timed repetitions (bit-identical ends).\n",
        p.n, p.alpha, p.phi, scene.gdot(), opts.time, c.reference_dt, opts.averages_strain, opts.repeats.max(1));
    let _ = writeln!(md, "| integrator | tolerance | dt (mean for adaptive) | wall s | ns/particle-step | max pos. error | rms pos. error | max angle error | S2 | S2 - ref | p | p - ref |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in &c.rows {
        let _ = writeln!(
            md,
            "| {} | {} | {:.4} | {:.3} | {:.1} | {:.2e} | {:.2e} | {:.2e} | {} | {} | {} | {} |",
            name(r.integrator),
            r.tolerance.map_or("-".to_string(), |t| format!("{t:e}")),
            r.dt,
            r.wall_seconds,
            r.ns_per_particle_step,
            r.max_position_error,
            r.rms_position_error,
            r.max_angle_error,
            fmt_est(r.s2),
            diff(r.s2, rs),
            fmt_est(r.pressure),
            diff(r.pressure, rp)
        );
    }
    let _ = writeln!(
        md,
        "\nReference: S2 = {}, p = {}\n",
        fmt_est(rs),
        fmt_est(rp)
    );
    if let Some(f) = fastest_to_heun(c, 0.02) {
        let _ = writeln!(md, "{f}\n");
    }
    let _ = writeln!(
        md,
        "Empirical orders (slope of log trajectory error, the larger of max position and max angle error, against log dt):\n"
    );
    for (i, o) in &c.orders {
        let _ = writeln!(md, "- {}: {:.2}", name(*i), o);
    }
    let series: Vec<Series> = opts
        .integrators
        .iter()
        .map(|&i| Series {
            name: name(i).into(),
            points: c
                .rows
                .iter()
                .filter(|r| r.integrator == i)
                .map(|r| (r.wall_seconds, r.trajectory_error()))
                .collect(),
        })
        .collect();
    let svg = loglog(
        "trajectory error against wall time",
        "wall time of the interval (s)",
        "max(position error / D_s, angle error / rad)",
        &series,
    );
    let write = |name: &str, text: &str| -> Result<PathBuf, String> {
        let p: PathBuf = Path::new(&opts.out).join(name);
        crate::run::write_atomic(&p, text.as_bytes())
            .map_err(|e| format!("cannot write {}: {e}", p.display()))?;
        Ok(p)
    };
    Ok(vec![
        write("converge.csv", &csv)?,
        write("converge.md", &md)?,
        write("converge.svg", &svg)?,
    ])
}
