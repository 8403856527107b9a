//! Scene files: the plain-data description of one run, read from TOML.
//!
//! Unknown keys are errors (a typo must never silently fall back to a default), and every value
//! is range-checked with a message naming the field and its allowed values.

use std::fmt;
use std::path::Path;

use serde::{Deserialize, Serialize};

/// A scene as written in its TOML file.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Free text shown in traces and summaries.
    #[serde(default)]
    pub description: String,
    pub particles: Particles,
    pub flow: Flow,
    pub run: Run,
    #[serde(default)]
    pub neighbours: Neighbours,
    #[serde(default)]
    pub output: Output,
    #[serde(default)]
    pub checkpoint: CheckpointCadence,
    /// Distributions accumulated over the run (each only when asked for).
    #[serde(default, skip_serializing_if = "Observe::is_off")]
    pub observe: Observe,
}

/// The distributions of MODEL.md section 5 a scene asks for (all off by default).
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Observe {
    /// Bins of the contact-location density P(vartheta) over 0..pi (absent: off).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub contact_angles: Option<usize>,
    /// The transverse density correlation C(y), with MODEL.md's layer width.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub correlation: bool,
    /// Samples between the configurations C(y) uses (default 10: it costs O(M^2) per use).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub correlation_every: Option<u64>,
    /// Bins of the distribution of omega / gdot over `angular_velocity_range` (absent: off).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub angular_velocity: Option<usize>,
    /// The range of omega / gdot (default [-3, 2]; values outside are counted apart).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub angular_velocity_range: Option<[f64; 2]>,
    /// The distribution of the strain a particle takes to rotate by pi (log10 bins).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub flips: bool,
}

impl Observe {
    pub fn is_off(&self) -> bool {
        *self == Observe::default()
    }

    pub fn correlation_every(&self) -> u64 {
        self.correlation_every.unwrap_or(10)
    }

    pub fn angular_velocity_range(&self) -> [f64; 2] {
        self.angular_velocity_range.unwrap_or([-3.0, 2.0])
    }
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CheckpointCadence {
    /// Steps between checkpoint files; exclusive with `every_strain` (default: 5% of the run).
    pub every: Option<u64>,
    /// Strain between checkpoint files.
    pub every_strain: Option<f64>,
    /// Every this many checkpoints is also embedded in the trace, for replay (0: none).
    #[serde(default = "default_in_trace")]
    pub in_trace: u64,
}

fn default_in_trace() -> u64 {
    2
}

impl Default for CheckpointCadence {
    fn default() -> Self {
        CheckpointCadence {
            every: None,
            every_strain: None,
            in_trace: default_in_trace(),
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Particles {
    /// Number of particles, >= 2.
    pub n: usize,
    /// Asphericity alpha = A / D >= 0 (0: disks).
    pub alpha: f64,
    /// Packing fraction, 0 < phi < 1.
    pub phi: f64,
    #[serde(default)]
    pub shape: Shape,
    #[serde(default)]
    pub composition: Composition,
    /// Big/small size ratio (1.4 in the paper).
    #[serde(default = "default_size_ratio")]
    pub size_ratio: f64,
    /// Steps of relaxation without flow after the random placement, before step 0 (default 0:
    /// the paper shears the random start directly). Lets a run use a time step larger than the
    /// random start's deep overlaps allow.
    #[serde(default)]
    pub relax_steps: u64,
    /// Time step of that relaxation (default 0.02, the paper's).
    #[serde(default = "default_relax_dt")]
    pub relax_dt: f64,
}

fn default_relax_dt() -> f64 {
    0.02
}

fn default_size_ratio() -> f64 {
    shearsim_core::init::SIZE_RATIO
}

#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Shape {
    /// 2D spherocylinders; alpha = 0 runs the disk kernel.
    #[default]
    Spherocylinder,
}

#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Composition {
    /// Small and big alternating by index (the paper's 50:50 mixture).
    #[default]
    Alternating,
    /// All small.
    Monodisperse,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Flow {
    pub kind: FlowKind,
    /// Strain rate gdot (simple and pure shear), > 0. Ignored for `none` and `general`.
    #[serde(default)]
    pub rate: f64,
    /// Pure shear: the box's initial aspect ratio L_y / L_x (default 8, as in the paper; the
    /// default run ends at its inverse, strain 2 ln(aspect)). Other deforming flows start square.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub aspect: Option<f64>,
    /// General: the velocity gradient G = [[G_xx, G_xy], [G_yx, G_yy]], traceless.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gradient: Option<[[f64; 2]; 2]>,
}

impl Flow {
    /// The box's initial L_y / L_x: for pure shear the scene's (default 8), else 1.
    pub fn aspect(&self) -> f64 {
        match self.kind {
            FlowKind::PureShear => self.aspect.unwrap_or(8.0),
            _ => 1.0,
        }
    }
}

#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum FlowKind {
    /// Lees-Edwards simple shear, v = gdot y x.
    SimpleShear,
    /// Pure shear, v = (gdot/2)(x, -y), in a box that deforms with the flow (area constant).
    PureShear,
    /// A traceless velocity gradient `flow.gradient`; simple and pure shear are its special
    /// cases (G_xy only, or G_xx = -G_yy only), the ones with boundaries here.
    General,
    /// No flow: relaxation of a packing in a fixed periodic box.
    None,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Run {
    /// Time step in units of t0.
    #[serde(default = "default_dt")]
    pub dt: f64,
    #[serde(default)]
    pub integrator: Integrator,
    /// Seed of the initial configuration.
    pub seed: u64,
    /// Total strain to run (simple shear); exclusive with `steps`.
    pub strain: Option<f64>,
    /// Total number of steps; exclusive with `strain`.
    pub steps: Option<u64>,
    /// Strain of the initial transient left out of the averages; exclusive with `transient_steps`.
    pub transient: Option<f64>,
    /// Steps of the initial transient left out of the averages.
    pub transient_steps: Option<u64>,
    /// Adaptive integrators: local error tolerance per step (positions in D_s, angles in radians).
    pub tolerance: Option<f64>,
    /// Adaptive integrators: the largest step (default 10 run.dt; run.dt is the first step).
    pub dt_max: Option<f64>,
    /// Stability guard: stop (with a checkpoint of the last good state) when a pair overlaps by
    /// more than this (1 - r/d, 0 < x <= 1). Default: no limit.
    pub max_overlap: Option<f64>,
}

fn default_dt() -> f64 {
    0.02
}

#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Integrator {
    Euler,
    /// The paper's integrator.
    #[default]
    Heun,
    /// Classical fourth-order Runge-Kutta.
    Rk4,
    /// Adaptive Bogacki-Shampine 3(2) with error control (run.tolerance, run.dt_max).
    Bs23,
    /// Linearly implicit Euler with the contact Hessian: first order, stable on stiff overlaps.
    Implicit,
}

impl Integrator {
    pub fn adaptive(self) -> bool {
        matches!(self, Integrator::Bs23)
    }

    /// The name used in scene files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Integrator::Euler => "euler",
            Integrator::Heun => "heun",
            Integrator::Rk4 => "rk4",
            Integrator::Bs23 => "bs23",
            Integrator::Implicit => "implicit",
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Neighbours {
    /// Skin of the neighbour list, in units of D_s. Changes speed, never results.
    #[serde(default = "default_skin")]
    pub skin: f64,
    /// Smallest cell size (0: the list range). Changes speed, never results.
    #[serde(default)]
    pub cell_size: f64,
    /// Capacity of the half neighbour list, pairs per particle (default: estimated from density).
    pub pairs_per_particle: Option<f64>,
    /// Capacity of the implicit integrator's contact list, contacts per particle (default 4).
    pub contacts_per_particle: Option<f64>,
    /// Which pairs the list holds: by centre distance, by spine distance (long rods: fewer
    /// pairs), or the one expected to hold fewer. Changes speed, never results.
    #[serde(default)]
    pub list_by: ListBy,
}

#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ListBy {
    /// Spines when that lists at least 10% fewer pairs (alpha above about 0.1), else centres.
    #[default]
    Auto,
    /// Centres closer than the pair reach (1 + alpha) d plus the skin.
    Centres,
    /// Spines closer than d plus the skin.
    Spines,
}

fn default_skin() -> f64 {
    0.3
}

impl Default for Neighbours {
    fn default() -> Self {
        Neighbours {
            skin: default_skin(),
            cell_size: 0.0,
            pairs_per_particle: None,
            contacts_per_particle: None,
            list_by: ListBy::Auto,
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Output {
    /// Steps between samples of the observables; exclusive with `every_strain`.
    pub every: Option<u64>,
    /// Strain between samples (rounded to whole steps).
    pub every_strain: Option<f64>,
    /// Samples between records of the full state hash.
    #[serde(default = "default_hash_every")]
    pub hash_every: u64,
}

fn default_hash_every() -> u64 {
    10
}

impl Default for Output {
    fn default() -> Self {
        Output {
            every: None,
            every_strain: None,
            hash_every: default_hash_every(),
        }
    }
}

/// The scene as TOML text, as runs store it in traces and checkpoints.
pub fn to_toml(scene: &Scene) -> String {
    toml::to_string(scene).expect("a scene serialises")
}

/// A scene that cannot be used, with what is wrong and what is allowed.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneError(pub String);

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for SceneError {}

fn bad(field: &str, value: impl fmt::Display, allowed: &str) -> SceneError {
    SceneError(format!(
        "scene field {field} = {value} is not allowed: {allowed}"
    ))
}

/// Default number of samples in a run when the scene gives no cadence.
const DEFAULT_SAMPLES: u64 = 2000;

impl Scene {
    /// Parses and validates a scene from TOML text.
    pub fn from_toml(text: &str) -> Result<Scene, SceneError> {
        let scene: Scene =
            toml::from_str(text).map_err(|e| SceneError(format!("scene file: {e}")))?;
        scene.validate()?;
        Ok(scene)
    }

    /// Reads, parses and validates a scene file.
    pub fn from_file(path: &Path) -> Result<Scene, SceneError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| SceneError(format!("cannot read scene file {}: {e}", path.display())))?;
        Scene::from_toml(&text).map_err(|e| SceneError(format!("{}: {}", path.display(), e.0)))
    }

    /// The shear rate driving the box (0 without flow).
    pub fn gdot(&self) -> f64 {
        match self.flow.kind {
            FlowKind::SimpleShear | FlowKind::PureShear => self.flow.rate,
            FlowKind::General => self.host_flow().strain_rate(),
            FlowKind::None => 0.0,
        }
    }

    /// The host velocity gradient of the scene's flow.
    pub fn host_flow(&self) -> shearsim_core::dynamics::HostFlow {
        use shearsim_core::dynamics::HostFlow;
        match self.flow.kind {
            FlowKind::SimpleShear => HostFlow::simple_shear(self.flow.rate),
            FlowKind::PureShear => HostFlow::pure_shear(self.flow.rate),
            FlowKind::General => {
                let g = self.flow.gradient.unwrap_or([[0.0; 2]; 2]);
                HostFlow {
                    gxx: g[0][0],
                    gxy: g[0][1],
                    gyx: g[1][0],
                }
            }
            FlowKind::None => HostFlow::simple_shear(0.0),
        }
    }

    /// Whether the box deforms with the flow (pure shear).
    pub fn deforming(&self) -> bool {
        self.gdot() > 0.0 && self.host_flow().gxx != 0.0
    }

    fn strain_per_step(&self) -> f64 {
        self.gdot() * self.run.dt
    }

    /// Whole steps covering a strain (rounded up).
    fn steps_for_strain(&self, strain: f64) -> u64 {
        let k = strain / self.strain_per_step();
        // A strain that is a whole number of steps up to rounding is that number, not one more.
        let r = k.round();
        if (k - r).abs() <= 1e-9 * r.max(1.0) {
            r as u64
        } else {
            k.ceil() as u64
        }
    }

    /// Total steps of the run.
    pub fn total_steps(&self) -> u64 {
        match (self.run.steps, self.run.strain) {
            (Some(s), _) => s,
            (None, Some(g)) => self.steps_for_strain(g),
            (None, None) if self.flow.kind == FlowKind::PureShear => {
                self.steps_for_strain(self.pure_shear_strain())
            }
            (None, None) => 0,
        }
    }

    /// Pure shear's default run: from L_y/L_x = aspect to its inverse, strain 2 ln(aspect).
    pub fn pure_shear_strain(&self) -> f64 {
        2.0 * self.flow.aspect().ln()
    }

    /// The first step whose sample enters the run averages.
    pub fn transient_steps(&self) -> u64 {
        match (self.run.transient_steps, self.run.transient) {
            (Some(s), _) => s,
            (None, Some(g)) if g > 0.0 => self.steps_for_strain(g),
            _ => 0,
        }
    }

    /// Steps between samples.
    pub fn sample_every(&self) -> u64 {
        match (self.output.every, self.output.every_strain) {
            (Some(k), _) => k,
            (None, Some(g)) => self.steps_for_strain(g).max(1),
            (None, None) => (self.total_steps() / DEFAULT_SAMPLES).max(1),
        }
    }

    /// Steps between checkpoint files.
    pub fn checkpoint_every(&self) -> u64 {
        match (self.checkpoint.every, self.checkpoint.every_strain) {
            (Some(k), _) => k,
            (None, Some(g)) => self.steps_for_strain(g).max(1),
            (None, None) => (self.total_steps() / 20).max(1),
        }
    }

    /// The same scene with every cadence that defaults to a fraction of the run written out in
    /// steps, so that changing the run's length (resume --until) changes no cadence.
    pub fn resolved(&self) -> Scene {
        let mut s = self.clone();
        s.output.every = Some(self.sample_every());
        s.output.every_strain = None;
        s.checkpoint.every = Some(self.checkpoint_every());
        s.checkpoint.every_strain = None;
        s.run.transient_steps = Some(self.transient_steps());
        s.run.transient = None;
        s
    }

    /// Checks every value; the error names the field and what is allowed.
    pub fn validate(&self) -> Result<(), SceneError> {
        let p = &self.particles;
        if p.n < 2 {
            return Err(bad("particles.n", p.n, "an integer >= 2"));
        }
        if p.n > u32::MAX as usize / 2 {
            return Err(bad("particles.n", p.n, "at most 2147483647"));
        }
        if !(p.alpha >= 0.0 && p.alpha.is_finite()) {
            return Err(bad(
                "particles.alpha",
                p.alpha,
                "a finite value >= 0 (0: disks)",
            ));
        }
        if !(p.phi > 0.0 && p.phi < 1.0) {
            return Err(bad("particles.phi", p.phi, "0 < phi < 1"));
        }
        if !(p.size_ratio >= 1.0 && p.size_ratio.is_finite()) {
            return Err(bad(
                "particles.size_ratio",
                p.size_ratio,
                "a finite value >= 1",
            ));
        }
        match self.flow.kind {
            FlowKind::SimpleShear => {
                if !(self.flow.rate > 0.0 && self.flow.rate.is_finite()) {
                    return Err(bad(
                        "flow.rate",
                        self.flow.rate,
                        "a finite value > 0 for simple_shear (use kind = \"none\" for no flow)",
                    ));
                }
            }
            FlowKind::PureShear => {
                if !(self.flow.rate > 0.0 && self.flow.rate.is_finite()) {
                    return Err(bad(
                        "flow.rate",
                        self.flow.rate,
                        "a finite value > 0 for pure_shear",
                    ));
                }
                let a = self.flow.aspect();
                if !(a > 0.0 && a.is_finite()) {
                    return Err(bad("flow.aspect", a, "a finite L_y / L_x > 0 (default 8)"));
                }
            }
            FlowKind::General => {
                let Some(g) = self.flow.gradient else {
                    return Err(SceneError(
                        "scene field flow.gradient is required for kind = \"general\": \
                         [[G_xx, G_xy], [G_yx, G_yy]]"
                            .into(),
                    ));
                };
                let scale = g.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
                if !g.iter().flatten().all(|v| v.is_finite()) || scale == 0.0 {
                    return Err(SceneError(
                        "scene field flow.gradient must be finite and not all zero (use kind = \"none\" for no flow)".into(),
                    ));
                }
                if (g[0][0] + g[1][1]).abs() > 1e-12 * scale {
                    return Err(SceneError(format!(
                        "scene field flow.gradient has trace {}: the host flow must be \
                         incompressible (G_yy = -G_xx)",
                        g[0][0] + g[1][1]
                    )));
                }
                if !self.host_flow().has_boundaries() {
                    return Err(SceneError(
                        "scene field flow.gradient: periodic boundaries exist here for simple \
                         shear (only G_xy) and pure shear (only G_xx = -G_yy); allowed \
                         [[0, gdot], [0, 0]] or [[gdot/2, 0], [0, -gdot/2]]"
                            .into(),
                    ));
                }
            }
            FlowKind::None => {}
        }
        if self.flow.kind != FlowKind::PureShear && self.flow.aspect.is_some() {
            return Err(SceneError(
                "scene field flow.aspect is only for kind = \"pure_shear\"".into(),
            ));
        }
        if self.flow.kind != FlowKind::General && self.flow.gradient.is_some() {
            return Err(SceneError(
                "scene field flow.gradient is only for kind = \"general\"".into(),
            ));
        }
        if self.observe.correlation && self.deforming() {
            return Err(SceneError(
                "scene field observe.correlation needs a fixed box height: not with pure shear"
                    .into(),
            ));
        }
        let r = &self.run;
        if !(r.dt > 0.0 && r.dt.is_finite()) {
            return Err(bad("run.dt", r.dt, "a finite value > 0"));
        }
        for (name, v) in [("run.tolerance", r.tolerance), ("run.dt_max", r.dt_max)] {
            if let Some(v) = v {
                if !(v > 0.0 && v.is_finite()) {
                    return Err(bad(name, v, "a finite value > 0"));
                }
                if !r.integrator.adaptive() {
                    return Err(bad(
                        name,
                        v,
                        "only with an adaptive integrator (run.integrator = \"bs23\")",
                    ));
                }
            }
        }
        if r.integrator.adaptive() {
            // Adaptive steps have no fixed length: every length and cadence must be in steps.
            for (name, given) in [
                ("run.strain", r.strain.is_some()),
                ("run.transient", r.transient.is_some()),
                ("output.every_strain", self.output.every_strain.is_some()),
                (
                    "checkpoint.every_strain",
                    self.checkpoint.every_strain.is_some(),
                ),
            ] {
                if given {
                    return Err(SceneError(format!(
                        "scene field {name} cannot be used with an adaptive integrator, whose steps have no \
                         fixed length: give the run length and cadences in steps (run.steps, \
                         run.transient_steps, output.every, checkpoint.every)"
                    )));
                }
            }
        }
        let relax_dt = self.particles.relax_dt;
        if !(relax_dt > 0.0 && relax_dt.is_finite()) {
            return Err(bad(
                "particles.relax_dt",
                relax_dt,
                "a finite time step > 0 (the relaxation of the random start)",
            ));
        }
        if let Some(m) = r.max_overlap {
            if !(m > 0.0 && m <= 1.0) {
                return Err(bad(
                    "run.max_overlap",
                    m,
                    "0 < max_overlap <= 1 (an overlap 1 - r/d)",
                ));
            }
        }
        let sheared = self.gdot() > 0.0;
        match (r.strain, r.steps) {
            (Some(_), Some(_)) => {
                return Err(SceneError(
                    "scene fields run.strain and run.steps exclude each other: give one".into(),
                ))
            }
            (None, None) if self.flow.kind == FlowKind::PureShear && self.flow.aspect() > 1.0 => {}
            (None, None) => {
                return Err(SceneError(
                    "scene needs the run length: run.strain (sheared) or run.steps (pure shear \
                     with flow.aspect > 1 defaults to strain 2 ln(aspect))"
                        .into(),
                ))
            }
            (Some(g), None) => {
                if !sheared {
                    return Err(bad(
                        "run.strain",
                        g,
                        "only with flow.kind = \"simple_shear\"; use run.steps",
                    ));
                }
                if !(g > 0.0 && g.is_finite()) {
                    return Err(bad("run.strain", g, "a finite value > 0"));
                }
            }
            (None, Some(s)) => {
                if s == 0 {
                    return Err(bad("run.steps", s, "an integer >= 1"));
                }
            }
        }
        match (r.transient, r.transient_steps) {
            (Some(_), Some(_)) => return Err(SceneError(
                "scene fields run.transient and run.transient_steps exclude each other: give one"
                    .into(),
            )),
            (Some(g), None) => {
                if !sheared {
                    return Err(bad(
                        "run.transient",
                        g,
                        "only with simple shear; use run.transient_steps",
                    ));
                }
                if !(g >= 0.0 && g.is_finite()) {
                    return Err(bad("run.transient", g, "a finite value >= 0"));
                }
            }
            _ => {}
        }
        if self.transient_steps() >= self.total_steps() {
            return Err(SceneError(format!(
                "scene transient ({} steps) is not shorter than the run ({} steps): nothing would be averaged",
                self.transient_steps(),
                self.total_steps()
            )));
        }
        let nb = &self.neighbours;
        if !(nb.skin > 0.0 && nb.skin.is_finite()) {
            return Err(bad("neighbours.skin", nb.skin, "a finite value > 0"));
        }
        if !(nb.cell_size >= 0.0 && nb.cell_size.is_finite()) {
            return Err(bad(
                "neighbours.cell_size",
                nb.cell_size,
                "a finite value >= 0 (0: the list range)",
            ));
        }
        for (name, value) in [
            ("neighbours.pairs_per_particle", nb.pairs_per_particle),
            ("neighbours.contacts_per_particle", nb.contacts_per_particle),
        ] {
            if let Some(c) = value {
                if !(c > 0.0 && c.is_finite()) {
                    return Err(bad(name, c, "a finite value > 0"));
                }
            }
        }
        let ob = &self.observe;
        for (name, bins) in [
            ("observe.contact_angles", ob.contact_angles),
            ("observe.angular_velocity", ob.angular_velocity),
        ] {
            if let Some(b) = bins {
                if !(2..=100_000).contains(&b) {
                    return Err(bad(name, b as f64, "a number of bins from 2 to 100000"));
                }
            }
        }
        if ob.correlation_every == Some(0) {
            return Err(bad(
                "observe.correlation_every",
                0.0,
                "a whole number of samples >= 1",
            ));
        }
        let [lo, hi] = ob.angular_velocity_range();
        if !(lo < hi && lo.is_finite() && hi.is_finite()) {
            return Err(SceneError(format!(
                "scene field observe.angular_velocity_range = [{lo}, {hi}] is not allowed: give [lo, hi] with lo < hi, finite"
            )));
        }
        if (ob.angular_velocity.is_some() || ob.flips) && self.gdot() == 0.0 {
            return Err(SceneError(
                "scene fields observe.angular_velocity and observe.flips need a shear rate (omega is given in units of gdot, flips in strain)".into(),
            ));
        }
        let o = &self.output;
        match (o.every, o.every_strain) {
            (Some(_), Some(_)) => return Err(SceneError(
                "scene fields output.every and output.every_strain exclude each other: give one"
                    .into(),
            )),
            (Some(0), None) => return Err(bad("output.every", 0, "an integer >= 1")),
            (None, Some(g)) => {
                if !sheared {
                    return Err(bad(
                        "output.every_strain",
                        g,
                        "only with simple shear; use output.every",
                    ));
                }
                if !(g > 0.0 && g.is_finite()) {
                    return Err(bad("output.every_strain", g, "a finite value > 0"));
                }
            }
            _ => {}
        }
        let c = &self.checkpoint;
        match (c.every, c.every_strain) {
            (Some(_), Some(_)) => {
                return Err(SceneError(
                    "scene fields checkpoint.every and checkpoint.every_strain exclude each other: give one".into(),
                ))
            }
            (Some(0), None) => return Err(bad("checkpoint.every", 0, "an integer >= 1 (steps)")),
            (None, Some(g)) => {
                if !sheared {
                    return Err(bad("checkpoint.every_strain", g, "only with simple shear; use checkpoint.every"));
                }
                if !(g > 0.0 && g.is_finite()) {
                    return Err(bad("checkpoint.every_strain", g, "a finite value > 0"));
                }
            }
            _ => {}
        }
        if o.hash_every == 0 {
            return Err(bad(
                "output.hash_every",
                0,
                "an integer >= 1 (samples between state hashes)",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
[particles]
n = 64
alpha = 1.0
phi = 0.8
[flow]
kind = "simple_shear"
rate = 1e-3
[run]
seed = 3
strain = 1.0
transient = 0.5
"#;

    #[test]
    fn a_good_scene_parses_with_defaults() {
        let s = Scene::from_toml(GOOD).unwrap();
        assert_eq!(s.run.dt, 0.02);
        assert_eq!(s.run.integrator, Integrator::Heun);
        assert_eq!(s.total_steps(), 50_000);
        assert_eq!(s.transient_steps(), 25_000);
        assert_eq!(s.sample_every(), 25);
    }
}
