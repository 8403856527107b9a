//! Helpers shared by the end-to-end and physics tests: owned buffers for a core simulation, and
//! the `shearsim` binary built in a chosen profile.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

use shearsim_core::contact::PairKernel;
use shearsim_core::sim::{Layout, Params, Scheme, Sim};
use shearsim_core::state::{ColumnsMut, Header};

/// Buffers of a test simulation of `n` particles in an `l` x `l` box.
pub struct Owned {
    pub header: Header,
    pub arena: Vec<f64>,
    pub scratch: Vec<f64>,
    pub lists: Vec<u32>,
    pub layout: Layout,
}

impl Owned {
    /// Diameters from `diameters`; positions and orientations zero (set them through `columns`).
    pub fn new<S: Scheme>(l: f64, alpha: f64, diameters: &[f64]) -> Owned {
        let n = diameters.len();
        let layout = Layout::new::<S>(n, 4096, 64 * n + 64);
        let mut arena = vec![0.0; layout.arena];
        {
            let c = ColumnsMut::split(&mut arena, n).unwrap();
            c.diameter.copy_from_slice(diameters);
            c.ux.fill(1.0);
        }
        Owned {
            header: Header::new_2d(n, l, alpha, 0),
            arena,
            scratch: vec![0.0; layout.scratch],
            lists: vec![0; layout.lists],
            layout,
        }
    }

    /// `n` particles of diameters 1 and 1.4 by turns at packing fraction `phi`, in the layout
    /// `layout` makes of the scheme's (a list by spines, force pairs: fresh scratch to match).
    pub fn bidisperse<S: Scheme>(
        n: usize,
        alpha: f64,
        phi: f64,
        layout: impl FnOnce(Layout) -> Layout,
    ) -> Owned {
        let d: Vec<f64> = (0..n).map(|i| if i % 2 == 0 { 1.0 } else { 1.4 }).collect();
        let l = shearsim_core::init::box_length(phi, alpha, &d).unwrap();
        let mut o = Owned::new::<S>(l, alpha, &d);
        o.layout = layout(o.layout);
        o.scratch = vec![0.0; o.layout.scratch];
        o
    }

    pub fn columns(&mut self) -> ColumnsMut<'_> {
        let n = self.header.n as usize;
        ColumnsMut::split(&mut self.arena, n).unwrap()
    }

    pub fn sim<K: PairKernel, S: Scheme>(&mut self, kernel: K, params: &Params) -> Sim<'_, K, S> {
        Sim::new(
            &mut self.header,
            &mut self.arena,
            &mut self.scratch,
            &mut self.lists,
            &self.layout,
            kernel,
            params,
        )
        .expect("test simulation builds")
    }
}

/// Whether this processor runs the step's AVX2 copy (x86_64 with AVX2).
pub fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::is_x86_feature_detected!("avx2");
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// Runs `sim`'s steps in the AVX2 copy when `on`; panics where the processor lacks it (ask
/// [`has_avx2`] first).
pub fn use_avx2<K: PairKernel, S: Scheme>(sim: &mut Sim<'_, K, S>, on: bool) {
    if !on {
        return;
    }
    assert!(
        has_avx2(),
        "the AVX2 copy asked for on a processor without AVX2"
    );
    // SAFETY: the processor has AVX2 (checked above).
    #[cfg(target_arch = "x86_64")]
    #[allow(unsafe_code)]
    unsafe {
        sim.use_avx2(true)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = sim;
}

/// Simple shear at gdot = 1e-3 in steps of dt = 0.02, the list with skin `skin`.
pub fn sheared(skin: f64) -> Params {
    Params {
        dt: 0.02,
        gdot: 1e-3,
        skin,
        cell_size: 0.0,
    }
}

/// `side` x `side` bidisperse rods on a square grid spaced so that no two can ever touch, with
/// orientations 0.3 + 0.33 i: the smooth problem of the integrator tests (each rod on its own
/// Jeffery orbit in shear).
pub fn isolated_rods<S: Scheme>(alpha: f64, side: usize) -> Owned {
    let spacing = 2.0 * (1.0 + alpha) * 1.4 + 1.0;
    let l = spacing * side as f64;
    let d: Vec<f64> = (0..side * side)
        .map(|i| if i % 2 == 1 { 1.4 } else { 1.0 })
        .collect();
    let mut o = Owned::new::<S>(l, alpha, &d);
    let c = o.columns();
    for i in 0..side * side {
        c.x[i] = -0.5 * l + spacing * ((i % side) as f64 + 0.5);
        c.y[i] = -0.5 * l + spacing * ((i / side) as f64 + 0.5);
        let th = 0.3 + 0.33 * i as f64;
        (c.ux[i], c.uy[i]) = (th.cos(), th.sin());
    }
    o
}

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

static BUILD: Mutex<()> = Mutex::new(());

/// Builds the `shearsim` binary in `profile` ("dev" or "release") and returns its path.
pub fn shearsim_bin(profile: &str) -> PathBuf {
    let _guard = BUILD.lock().unwrap_or_else(|e| e.into_inner());
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = Command::new(cargo)
        .current_dir(workspace())
        .args([
            "build",
            "--quiet",
            "-p",
            "shearsim",
            "--bin",
            "shearsim",
            "--profile",
            profile,
        ])
        .status()
        .expect("cargo runs");
    assert!(status.success(), "building shearsim ({profile}) failed");
    let dir = if profile == "dev" { "debug" } else { profile };
    let target = std::env::var("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|_| workspace().join("target"));
    target.join(dir).join("shearsim")
}

/// A test's temporary directory: removed when the test passes, kept (and named in the
/// failure output) when it fails, for a look at what the run wrote.
pub struct TempDir(PathBuf);

impl std::ops::Deref for TempDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for TempDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<std::ffi::OsStr> for TempDir {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.0.as_os_str()
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("kept the failed test's files in {}", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A fresh empty temporary directory for one test.
pub fn temp_dir(name: &str) -> TempDir {
    let d = std::env::temp_dir().join(format!("shearsim-test-{}-{}", name, std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    TempDir(d)
}

/// Runs `s` from its fresh start in `bufs`, observing every quarter's last step: the final state
/// hash, the list builds and the arena (for runs that must agree bit for bit).
pub fn run_quarters(
    s: &shearsim::scene::Scene,
    bufs: &mut shearsim::engine::Buffers,
) -> (u64, u64, Vec<f64>) {
    use shearsim::engine::{with_engine, Start};
    let (hash, builds) = with_engine(s, bufs, Start::Fresh, |e| {
        for _ in 0..4 {
            e.steps(s.total_steps() / 4 - 1).unwrap();
            e.step_observed().unwrap();
        }
        (e.state_hash(), e.list_builds())
    })
    .unwrap();
    (hash, builds, bufs.arena.clone())
}
