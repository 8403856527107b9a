//! Golden state hashes: for every fixture scene, the hash of the full state after fixed step
//! counts from its seed. `shearsim golden check` recomputes them (on any platform, in any build)
//! and says which agree; `shearsim golden write` records them anew after an intended change.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::engine::{explain, with_engine, Buffers, Start};
use crate::isa::Isa;
use crate::pairloop::PairLoop;
use crate::scene::Scene;

/// The golden file: a list of scenes with the steps at which hashes are recorded.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GoldenFile {
    #[serde(rename = "scene")]
    pub scenes: Vec<GoldenScene>,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GoldenScene {
    /// The scene file, relative to the golden file.
    pub file: String,
    /// Step counts at which the state hash is recorded (increasing).
    pub at: Vec<u64>,
    /// The hashes, 16 hex digits each, one per entry of `at`.
    pub hashes: Vec<String>,
}

/// One recomputed hash against its recording.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    pub scene: String,
    pub step: u64,
    pub expected: String,
    pub got: String,
}

impl Row {
    pub fn identical(&self) -> bool {
        self.expected == self.got
    }
}

impl GoldenFile {
    pub fn read(path: &Path) -> Result<GoldenFile, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        let g: GoldenFile =
            toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        for s in &g.scenes {
            if s.at.len() != s.hashes.len() || s.at.windows(2).any(|w| w[0] >= w[1]) {
                return Err(format!(
                    "{}: scene {}: `at` must increase and have one hash per entry",
                    path.display(),
                    s.file
                ));
            }
        }
        Ok(g)
    }
}

/// The state hashes of `scene` from a fresh start after each step count in `at`, the step
/// compiled for `isa`; with `perturb`, x of particle `perturb` is changed by one ulp right after
/// the initial configuration is made. The rods' force loop is `pair_loop`.
pub fn hashes(
    scene: &Scene,
    at: &[u64],
    perturb: Option<usize>,
    (isa, pair_loop): (Isa, PairLoop),
) -> Result<Vec<u64>, String> {
    let mut scene = scene.resolved();
    let last = at.last().copied().unwrap_or(0);
    if scene.total_steps() < last {
        scene.run.steps = Some(last);
        scene.run.strain = None;
    }
    let mut bufs = Buffers::for_scene(&scene).map_err(|e| explain(&e, &scene))?;
    bufs.set_isa(isa);
    bufs.set_pair_loop(pair_loop);
    with_engine(
        &scene,
        &mut bufs,
        Start::Fresh,
        |e| -> Result<Vec<u64>, String> {
            if let Some(i) = perturb {
                e.perturb_x_ulp(i);
            }
            let mut out = Vec::with_capacity(at.len());
            let mut k = 0;
            for &target in at {
                e.steps(target - k).map_err(|x| explain(&x, &scene))?;
                k = target;
                out.push(e.state_hash());
            }
            Ok(out)
        },
    )
    .map_err(|e| explain(&e, &scene))?
}

fn scene_path(golden: &Path, file: &str) -> PathBuf {
    golden.parent().unwrap_or(Path::new(".")).join(file)
}

/// Recomputes every hash of a golden file, the step compiled for `isa`, the rods' force loop
/// `pair_loop`.
pub fn check(
    golden: &Path,
    perturb: Option<usize>,
    speed: (Isa, PairLoop),
) -> Result<Vec<Row>, String> {
    let g = GoldenFile::read(golden)?;
    let mut rows = Vec::new();
    for s in &g.scenes {
        let scene = Scene::from_file(&scene_path(golden, &s.file)).map_err(|e| e.to_string())?;
        let got = hashes(&scene, &s.at, perturb, speed)?;
        for ((step, expected), got) in s.at.iter().zip(&s.hashes).zip(got) {
            rows.push(Row {
                scene: s.file.clone(),
                step: *step,
                expected: expected.clone(),
                got: format!("{got:016x}"),
            });
        }
    }
    Ok(rows)
}

/// Recomputes and rewrites every hash of a golden file (after a change that alters results on
/// purpose: say why in the commit).
pub fn write(golden: &Path) -> Result<(), String> {
    let mut g = GoldenFile::read(golden)?;
    for s in &mut g.scenes {
        let scene = Scene::from_file(&scene_path(golden, &s.file)).map_err(|e| e.to_string())?;
        s.hashes = hashes(&scene, &s.at, None, (Isa::best(), PairLoop::default()))?
            .iter()
            .map(|h| format!("{h:016x}"))
            .collect();
    }
    let body = toml::to_string(&g).map_err(|e| e.to_string())?;
    let text = format!(
        "# Golden state hashes: FNV-1a 64 of the full state after `at` steps from each scene's seed.\n\
         # Check: shearsim golden check {0}. Rewrite (only for an intended change of results, and\n\
         # say why in the commit): shearsim golden write {0}\n\n{body}",
        golden.display()
    );
    crate::run::write_atomic(golden, text.as_bytes())
        .map_err(|e| format!("cannot write {}: {e}", golden.display()))
}

/// The table `golden check` prints.
pub fn format_rows(rows: &[Row], platform: &str) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<20} {:<34} {:>6}  {:<16}  result",
        "platform", "scene", "step", "hash"
    );
    for r in rows {
        let verdict = if r.identical() {
            "identical".to_string()
        } else {
            format!("DIFFERS (golden {})", r.expected)
        };
        let _ = writeln!(
            out,
            "{platform:<20} {:<34} {:>6}  {}  {verdict}",
            r.scene, r.step, r.got
        );
    }
    out
}
