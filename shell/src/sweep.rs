//! `shearsim sweep SWEEP.toml`: a base scene, lists of values, every combination run (in parallel
//! child processes, each deterministic and restartable from its checkpoints), then one table of
//! every run average with error bars and the standard plots.
//!
//! A point's directory holds its effective scene (scene.toml), its trace, checkpoint and
//! summary.json. Starting a sweep again skips every point whose summary says "complete", resumes
//! every point that left a checkpoint, and starts the rest afresh; since runs and resumes are bit
//! for bit the same, the table of a sweep interrupted and started again is the table of one that
//! never stopped.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::Ordering;
use std::time::Duration;

use serde::Deserialize;

use crate::run::{interrupt_flag, write_atomic, CHECKPOINT_FILE};
use crate::scene::{to_toml, FlowKind, Integrator, Scene};
use crate::svg::{linear, ErrorSeries};

/// The knobs a sweep can turn, in the order they name a point.
pub const KNOBS: [&str; 8] = [
    "flow",
    "alpha",
    "phi",
    "gdot",
    "n",
    "dt",
    "seed",
    "integrator",
];
/// What `[set]` may also fix (lengths and cadences of every point).
const SET_ONLY: [&str; 6] = [
    "strain",
    "steps",
    "transient",
    "transient_steps",
    "every_strain",
    "every",
];

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    #[serde(default)]
    description: String,
    /// The base scene, relative to the sweep file.
    base: PathBuf,
    /// Lists of values; every combination is a point.
    vary: BTreeMap<String, Vec<toml::Value>>,
    /// Values fixed for every point.
    #[serde(default)]
    set: BTreeMap<String, toml::Value>,
    #[serde(default)]
    plot: PlotSpec,
    /// Distributions every point records (the scene's [observe]).
    observe: Option<crate::scene::Observe>,
}

#[derive(Deserialize, Default, Clone)]
#[serde(deny_unknown_fields)]
struct PlotSpec {
    /// The abscissa of the plots (default: phi if it varies, else the first varied knob).
    x: Option<String>,
}

/// A parsed sweep: its points, each a scene and a name.
pub struct Sweep {
    pub description: String,
    pub points: Vec<Point>,
    /// The varied knobs, in `KNOBS` order.
    pub varied: Vec<String>,
    pub x: String,
}

/// One combination of values.
#[derive(Clone)]
pub struct Point {
    /// Directory name, e.g. "alpha0.001_phi0.84".
    pub name: String,
    /// (knob, value as text) in `KNOBS` order.
    pub values: Vec<(String, String)>,
    pub scene: Scene,
}

fn as_f64(key: &str, v: &toml::Value) -> Result<f64, String> {
    match v {
        toml::Value::Float(f) => Ok(*f),
        toml::Value::Integer(i) => Ok(*i as f64),
        other => Err(format!("sweep: {key} = {other}: give a number")),
    }
}

fn as_u64(key: &str, v: &toml::Value) -> Result<u64, String> {
    match v {
        toml::Value::Integer(i) if *i >= 0 => Ok(*i as u64),
        other => Err(format!("sweep: {key} = {other}: give a whole number >= 0")),
    }
}

/// Applies one knob to a scene.
fn apply(scene: &mut Scene, key: &str, v: &toml::Value) -> Result<(), String> {
    match key {
        "alpha" => scene.particles.alpha = as_f64(key, v)?,
        "phi" => scene.particles.phi = as_f64(key, v)?,
        "gdot" => scene.flow.rate = as_f64(key, v)?,
        "n" => scene.particles.n = as_u64(key, v)? as usize,
        "dt" => scene.run.dt = as_f64(key, v)?,
        "seed" => scene.run.seed = as_u64(key, v)?,
        "flow" => {
            // The aspect ratio belongs to pure shear only.
            scene.flow.aspect = None;
            scene.flow.kind = match v.as_str() {
                Some("simple_shear") => FlowKind::SimpleShear,
                Some("pure_shear") => FlowKind::PureShear,
                Some("none") => FlowKind::None,
                _ => {
                    return Err(format!(
                        "sweep: flow = {v}: allowed \"simple_shear\", \"pure_shear\", \"none\""
                    ))
                }
            }
        }
        "integrator" => {
            scene.run.integrator = match v.as_str() {
                Some("euler") => Integrator::Euler,
                Some("heun") => Integrator::Heun,
                Some("rk4") => Integrator::Rk4,
                Some("bs23") => Integrator::Bs23,
                Some("implicit") => Integrator::Implicit,
                _ => {
                    return Err(format!(
                        "sweep: integrator = {v}: allowed euler, heun, rk4, bs23, implicit"
                    ))
                }
            }
        }
        "strain" => {
            scene.run.strain = Some(as_f64(key, v)?);
            scene.run.steps = None;
        }
        "steps" => {
            scene.run.steps = Some(as_u64(key, v)?);
            scene.run.strain = None;
        }
        "transient" => {
            scene.run.transient = Some(as_f64(key, v)?);
            scene.run.transient_steps = None;
        }
        "transient_steps" => {
            scene.run.transient_steps = Some(as_u64(key, v)?);
            scene.run.transient = None;
        }
        "every_strain" => {
            scene.output.every_strain = Some(as_f64(key, v)?);
            scene.output.every = None;
        }
        "every" => {
            scene.output.every = Some(as_u64(key, v)?);
            scene.output.every_strain = None;
        }
        other => {
            return Err(format!(
                "sweep: unknown knob {other:?}; allowed: {}, and in [set] also {}",
                KNOBS.join(", "),
                SET_ONLY.join(", ")
            ))
        }
    }
    Ok(())
}

fn text_of(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        toml::Value::Float(f) => format!("{f}"),
        other => other.to_string(),
    }
}

impl Sweep {
    pub fn load(path: &Path) -> Result<Sweep, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read sweep {}: {e}", path.display()))?;
        let file: SweepFile =
            toml::from_str(&text).map_err(|e| format!("sweep {}: {e}", path.display()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let base_path = dir.join(&file.base);
        let base_text = std::fs::read_to_string(&base_path)
            .map_err(|e| format!("sweep: cannot read base scene {}: {e}", base_path.display()))?;
        let base = Scene::from_toml(&base_text)
            .map_err(|e| format!("sweep: base scene {}: {e}", base_path.display()))?;
        Sweep::build(file, base)
    }

    fn build(file: SweepFile, base: Scene) -> Result<Sweep, String> {
        for key in file.vary.keys() {
            if !KNOBS.contains(&key.as_str()) {
                return Err(format!(
                    "sweep: [vary] {key:?} is not a knob; allowed: {}",
                    KNOBS.join(", ")
                ));
            }
        }
        for (key, values) in &file.vary {
            if values.is_empty() {
                return Err(format!("sweep: [vary] {key} is an empty list"));
            }
        }
        let mut fixed = base;
        if let Some(o) = &file.observe {
            fixed.observe = o.clone();
        }
        for (key, v) in &file.set {
            if file.vary.contains_key(key) {
                return Err(format!("sweep: {key} is both varied and set"));
            }
            apply(&mut fixed, key, v)?;
        }
        let varied: Vec<String> = KNOBS
            .iter()
            .filter(|k| file.vary.contains_key(**k))
            .map(|k| k.to_string())
            .collect();
        if varied.is_empty() {
            return Err("sweep: [vary] names no knob".into());
        }
        // Every combination, the last knob fastest.
        let mut points = Vec::new();
        let sizes: Vec<usize> = varied.iter().map(|k| file.vary[k].len()).collect();
        let total: usize = sizes.iter().product();
        for index in 0..total {
            let mut rest = index;
            let mut picks = vec![0; varied.len()];
            for (k, &size) in sizes.iter().enumerate().rev() {
                picks[k] = rest % size;
                rest /= size;
            }
            let mut scene = fixed.clone();
            let mut values = Vec::new();
            for (k, key) in varied.iter().enumerate() {
                let v = &file.vary[key][picks[k]];
                apply(&mut scene, key, v)?;
                values.push((key.clone(), text_of(v)));
            }
            let name = values
                .iter()
                .map(|(k, v)| format!("{k}{v}"))
                .collect::<Vec<_>>()
                .join("_");
            scene.description = format!("{} [{name}]", file.description);
            let scene = Scene::from_toml(&to_toml(&scene))
                .map_err(|e| format!("sweep: point {name}: {e}"))?;
            points.push(Point {
                name,
                values,
                scene,
            });
        }
        let x = match file.plot.x {
            Some(x) if varied.contains(&x) => x,
            Some(x) => return Err(format!("sweep: plot.x = {x:?} is not a varied knob")),
            None if varied.iter().any(|k| k == "phi") => "phi".into(),
            None => varied[0].clone(),
        };
        Ok(Sweep {
            description: file.description,
            points,
            varied,
            x,
        })
    }
}

/// What became of a point in this invocation.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    AlreadyComplete,
    Ran,
    Resumed,
    Failed(String),
}

fn summary_of(dir: &Path) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(dir.join("summary.json")).ok()?;
    serde_json::from_str(&text).ok()
}

fn complete(dir: &Path) -> bool {
    summary_of(dir).is_some_and(|s| s["status"] == "complete")
}

/// Writes the point's scene (unless the same text is there) and starts its child process.
fn start(bin: &Path, dir: &Path, p: &Point) -> Result<(Child, bool), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let scene_path = dir.join("scene.toml");
    let text = to_toml(&p.scene);
    if std::fs::read_to_string(&scene_path).ok().as_deref() != Some(text.as_str()) {
        write_atomic(&scene_path, text.as_bytes())
            .map_err(|e| format!("cannot write {}: {e}", scene_path.display()))?;
    }
    let checkpoint = dir.join(CHECKPOINT_FILE);
    let mut cmd = Command::new(bin);
    let resumed = checkpoint.exists();
    if resumed {
        cmd.arg("resume").arg(&checkpoint).arg("--quiet");
    } else {
        cmd.arg("run")
            .arg(&scene_path)
            .arg("--out")
            .arg(dir)
            .args(["--force", "--quiet"]);
    }
    let log = std::fs::File::create(dir.join("log.txt"))
        .map_err(|e| format!("cannot write {}: {e}", dir.join("log.txt").display()))?;
    let err = log.try_clone().map_err(|e| e.to_string())?;
    let child = cmd
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(err)
        .spawn()
        .map_err(|e| format!("cannot start {}: {e}", bin.display()))?;
    Ok((child, resumed))
}

/// Runs every point not yet complete, `jobs` at a time, with `bin` (the shearsim executable).
/// On SIGINT or SIGTERM the children are asked to stop (each checkpoints) and the sweep returns
/// Err after they have.
pub fn run_points(
    sweep: &Sweep,
    out: &Path,
    bin: &Path,
    jobs: usize,
    mut report: impl FnMut(&Point, &Outcome),
) -> Result<Vec<Outcome>, String> {
    let flag = interrupt_flag();
    let mut outcomes = vec![Outcome::AlreadyComplete; sweep.points.len()];
    let mut queue: Vec<usize> = (0..sweep.points.len()).rev().collect();
    let mut running: Vec<(usize, Child, bool)> = Vec::new();
    let mut interrupted = false;
    loop {
        if flag.load(Ordering::Relaxed) && !interrupted {
            interrupted = true;
            queue.clear();
            for (_, child, _) in &running {
                ask_to_stop(child);
            }
        }
        while running.len() < jobs.max(1) && !interrupted {
            let Some(i) = queue.pop() else { break };
            let p = &sweep.points[i];
            let dir = out.join(&p.name);
            if complete(&dir) {
                report(p, &Outcome::AlreadyComplete);
                continue;
            }
            let (child, resumed) = start(bin, &dir, p)?;
            running.push((i, child, resumed));
        }
        if running.is_empty() {
            break;
        }
        let mut k = 0;
        while k < running.len() {
            match running[k].1.try_wait() {
                Ok(Some(status)) => {
                    let (i, _, resumed) = running.remove(k);
                    let dir = out.join(&sweep.points[i].name);
                    let o = if status.success() && complete(&dir) {
                        if resumed {
                            Outcome::Resumed
                        } else {
                            Outcome::Ran
                        }
                    } else {
                        let log = std::fs::read_to_string(dir.join("log.txt")).unwrap_or_default();
                        Outcome::Failed(format!(
                            "{status}: {}",
                            log.lines().last().unwrap_or("no output")
                        ))
                    };
                    report(&sweep.points[i], &o);
                    outcomes[i] = o;
                }
                Ok(None) => k += 1,
                Err(e) => return Err(format!("waiting for a run: {e}")),
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    if interrupted {
        return Err(
            "interrupted: every running point checkpointed; run the same sweep again to continue"
                .into(),
        );
    }
    Ok(outcomes)
}

/// Asks a child to stop as Ctrl-C would (it checkpoints and exits 130).
fn ask_to_stop(child: &Child) {
    let pid = child.id() as libc::pid_t;
    // SAFETY: kill(2) takes plain integers; the pid is a child we spawned and have not reaped,
    // so it names that process and no other.
    unsafe {
        libc::kill(pid, libc::SIGTERM);
    }
}

/// The run averages of the table, with their column names and plot labels.
pub const COLUMNS: [(&str, &str); 10] = [
    ("S2_tensor", "S2 (ordering tensor)"),
    ("S2_mean", "<S2(g)>"),
    ("th2_tensor", "th2 (rad)"),
    ("rotation", "-<dtheta/dt>/gdot"),
    ("omega", "-<omega>/gdot"),
    ("pressure", "p"),
    ("eta_p", "p/gdot"),
    ("mu", "mu = sigma/p"),
    ("Z", "Z"),
    ("energy", "energy per particle"),
];

/// One row of the table: the point's values and its averages (mean, error).
pub struct TableRow {
    pub values: Vec<(String, String)>,
    pub averages: BTreeMap<String, (f64, f64)>,
}

/// Reads every complete point's summary (points not complete are left out).
pub fn collect(sweep: &Sweep, out: &Path) -> Vec<TableRow> {
    let mut rows = Vec::new();
    for p in &sweep.points {
        let dir = out.join(&p.name);
        let Some(s) = summary_of(&dir).filter(|s| s["status"] == "complete") else {
            continue;
        };
        let mut averages = BTreeMap::new();
        for (key, _) in COLUMNS {
            let v = &s["averages"][key];
            let num = |x: &serde_json::Value| x.as_f64().unwrap_or(f64::NAN);
            averages.insert(key.to_string(), (num(&v[0]), num(&v[1])));
        }
        rows.push(TableRow {
            values: p.values.clone(),
            averages,
        });
    }
    rows
}

/// table.csv: one row per complete point.
pub fn table_csv(sweep: &Sweep, rows: &[TableRow]) -> String {
    let mut s = sweep.varied.join(",");
    for (key, _) in COLUMNS {
        let _ = write!(s, ",{key},{key}_error");
    }
    s.push('\n');
    for r in rows {
        let vals: Vec<&str> = r.values.iter().map(|(_, v)| v.as_str()).collect();
        s.push_str(&vals.join(","));
        for (key, _) in COLUMNS {
            let (m, e) = r.averages[key];
            let _ = write!(s, ",{m:e},{e:e}");
        }
        s.push('\n');
    }
    s
}

/// One plot per average against `sweep.x`, one curve per combination of the other knobs.
pub fn plots(sweep: &Sweep, rows: &[TableRow]) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for (key, label) in COLUMNS {
        let mut curves: BTreeMap<String, Vec<(f64, f64, f64)>> = BTreeMap::new();
        for r in rows {
            let mut x = f64::NAN;
            let mut others = Vec::new();
            for (k, v) in &r.values {
                if *k == sweep.x {
                    x = v.parse().unwrap_or(f64::NAN);
                } else {
                    others.push(format!("{k} = {v}"));
                }
            }
            let (m, e) = r.averages[key];
            curves
                .entry(if others.is_empty() {
                    key.to_string()
                } else {
                    others.join(", ")
                })
                .or_default()
                .push((x, m, e));
        }
        let series: Vec<ErrorSeries> = curves
            .into_iter()
            .map(|(name, mut points)| {
                points.sort_by(|a, b| a.0.total_cmp(&b.0));
                ErrorSeries { name, points }
            })
            .collect();
        let title = format!("{label} against {}", sweep.x);
        out.push((
            format!("{key}.svg"),
            linear(&title, &sweep.x, label, &series),
        ));
    }
    out
}

/// P(vartheta) and C(y) of every complete point that recorded them, one curve per point
/// (`distributions_contact_angles.svg`, `distributions_correlation.svg`).
pub fn overlays(sweep: &Sweep, out: &Path) -> Vec<(String, String)> {
    let mut plots = Vec::new();
    for (key, file, title, x, y, skip_first) in [
        (
            "contact_angles",
            "distributions_contact_angles.svg",
            "contact location P(vartheta)",
            "vartheta (rad)",
            "P(vartheta)",
            false,
        ),
        (
            "correlation",
            "distributions_correlation.svg",
            "transverse density correlation C(y)",
            "y (D_s)",
            "C(y)",
            true,
        ),
    ] {
        let mut series = Vec::new();
        for p in &sweep.points {
            let dir = out.join(&p.name);
            let Some(s) = summary_of(&dir).filter(|s| s["status"] == "complete") else {
                continue;
            };
            let Some(bins) = s["distributions"][key]["bins"].as_array() else {
                continue;
            };
            let points: Vec<(f64, f64, f64)> = bins
                .iter()
                .skip(usize::from(skip_first))
                .map(|b| {
                    let f = |k: usize| b[k].as_f64().unwrap_or(f64::NAN);
                    (f(0), f(1), f(2))
                })
                .collect();
            series.push(ErrorSeries {
                name: p.name.clone(),
                points,
            });
        }
        if !series.is_empty() {
            plots.push((file.to_string(), linear(title, x, y, &series)));
        }
    }
    plots
}

/// Collects the table and draws the plots into `out`; returns the files written.
pub fn write_results(sweep: &Sweep, out: &Path) -> Result<(Vec<PathBuf>, usize), String> {
    let rows = collect(sweep, out);
    let mut files = Vec::new();
    let mut put = |name: &str, text: &str| -> Result<(), String> {
        let p = out.join(name);
        write_atomic(&p, text.as_bytes())
            .map_err(|e| format!("cannot write {}: {e}", p.display()))?;
        files.push(p);
        Ok(())
    };
    put("table.csv", &table_csv(sweep, &rows))?;
    for (name, svg) in plots(sweep, &rows) {
        put(&name, &svg)?;
    }
    for (name, svg) in overlays(sweep, out) {
        put(&name, &svg)?;
    }
    Ok((files, rows.len()))
}
