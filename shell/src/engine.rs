//! From a scene to a running core simulation: the buffers (allocated once, here), the choice of
//! contact kernel and integrator (monomorphised), and an object-safe handle for the drivers.

use shearsim_core::contact::{Disk, PairKernel, Spherocylinder, SpherocylinderLanes};
use shearsim_core::distributions::ContactAngles;
use shearsim_core::dynamics::HostFlow;
use shearsim_core::init;
use shearsim_core::observe::{NoObserver, Sample};
use shearsim_core::sim::{
    Bs23, Euler, Heun, Implicit, Layout, Params, Placement, Rk4, Scheme, Sim,
};
use shearsim_core::state::{Columns, ColumnsMut, Header};
use shearsim_core::Error;

use crate::isa::Isa;
use crate::pairloop::{LoopUse, PairLoop, Tuner};
use crate::scene::{Composition, Integrator, ListBy, Scene};
use crate::threads::{Pool, Threads};

/// What the drivers need of a simulation, whatever its kernel and scheme.
pub trait Engine {
    fn step(&mut self) -> Result<(), Error>;
    /// `k` steps in the specialised loop.
    fn steps(&mut self, k: u64) -> Result<(), Error>;
    fn step_observed(&mut self) -> Result<Sample, Error>;
    /// [`Engine::step_observed`], with the sampled configuration's contacts also shown to
    /// `angles` and, with `omega`, every particle's angular velocity copied there.
    fn step_observed_with(
        &mut self,
        angles: Option<&mut ContactAngles<Vec<u64>>>,
        omega: Option<&mut [f64]>,
    ) -> Result<Sample, Error>;
    fn observe(&mut self) -> Result<Sample, Error>;
    fn header(&self) -> &Header;
    fn columns(&self) -> Columns<'_>;
    fn state_hash(&self) -> u64;
    fn list_builds(&self) -> u64;
    /// Whether the step runs its AVX2 copy ([`Buffers::set_isa`]).
    fn runs_avx2(&self) -> bool;
    /// Whether the step's lane loops run in AVX-512 (`Sim::use_avx512`).
    fn runs_avx512(&self) -> bool;
    /// Entries of the neighbour list as last built.
    fn listed_pairs(&self) -> usize;
    /// The neighbour list's bound and exact value of the particles' deviation since its build
    /// (a diagnostic, [`Sim::list_deviation`]).
    fn list_deviation(&self) -> Option<(f64, f64)>;
    /// How the initial configuration was made (fresh starts only).
    fn placement(&self) -> Option<Placement>;
    /// Changes x of one particle by one ulp (reproducibility checks must notice).
    fn perturb_x_ulp(&mut self, particle: usize);
    /// Changes the state columns (analysis tools; the neighbour list is rebuilt afterwards).
    fn edit_columns(&mut self, f: &mut dyn FnMut(&mut ColumnsMut<'_>));
    /// Elastic forces and torques of the current state into the three slices (length N each).
    fn forces_into(&mut self, fx: &mut [f64], fy: &mut [f64], tau: &mut [f64])
        -> Result<(), Error>;
    /// Adaptive schemes do not step past this time.
    fn set_time_limit(&mut self, time: f64);
    /// How the steps used the rods' two force loops ([`crate::pairloop`]); `None` for a kernel
    /// with one.
    fn pair_loop(&self) -> Option<LoopUse>;
    /// Under `--pair-loop auto`, times the rods' two loops again from the next step
    /// ([`Tuner::retime`]); nothing for a kernel with one loop or a fixed choice.
    fn retime_pair_loop(&mut self) {}
    /// Whether that timing is still running.
    fn timing_pair_loop(&self) -> bool {
        false
    }
}

impl<K: PairKernel, S: Scheme> Engine for Sim<'_, K, S> {
    fn step(&mut self) -> Result<(), Error> {
        Sim::step(self)
    }
    fn steps(&mut self, k: u64) -> Result<(), Error> {
        for _ in 0..k {
            Sim::step(self)?;
        }
        Ok(())
    }
    fn step_observed(&mut self) -> Result<Sample, Error> {
        Sim::step_observed(self)
    }
    fn step_observed_with(
        &mut self,
        angles: Option<&mut ContactAngles<Vec<u64>>>,
        omega: Option<&mut [f64]>,
    ) -> Result<Sample, Error> {
        match angles {
            Some(a) => Sim::step_observed_with(self, a, omega),
            None => Sim::step_observed_with(self, &mut NoObserver, omega),
        }
    }
    fn observe(&mut self) -> Result<Sample, Error> {
        Sim::observe(self)
    }
    fn header(&self) -> &Header {
        Sim::header(self)
    }
    fn columns(&self) -> Columns<'_> {
        Sim::columns(self)
    }
    fn state_hash(&self) -> u64 {
        Sim::state_hash(self)
    }
    fn list_builds(&self) -> u64 {
        Sim::list_builds(self)
    }
    fn runs_avx2(&self) -> bool {
        Sim::runs_avx2(self)
    }
    fn runs_avx512(&self) -> bool {
        Sim::runs_avx512(self)
    }
    fn listed_pairs(&self) -> usize {
        Sim::listed_pairs(self)
    }
    fn list_deviation(&self) -> Option<(f64, f64)> {
        Sim::list_deviation(self)
    }
    fn placement(&self) -> Option<Placement> {
        Sim::placement(self)
    }
    fn perturb_x_ulp(&mut self, particle: usize) {
        Sim::perturb_x_ulp(self, particle)
    }
    fn edit_columns(&mut self, f: &mut dyn FnMut(&mut ColumnsMut<'_>)) {
        f(Sim::columns_mut(self))
    }
    fn forces_into(
        &mut self,
        fx: &mut [f64],
        fy: &mut [f64],
        tau: &mut [f64],
    ) -> Result<(), Error> {
        let f = Sim::forces(self)?;
        fx.copy_from_slice(f.fx);
        fy.copy_from_slice(f.fy);
        tau.copy_from_slice(f.tau);
        Ok(())
    }
    fn set_time_limit(&mut self, time: f64) {
        Sim::set_time_limit(self, time)
    }
    fn pair_loop(&self) -> Option<LoopUse> {
        None
    }
}

/// A simulation whose kernel has two force loops, run in the one [`Tuner`] says.
struct Tuned<'a, K: PairKernel, S: Scheme> {
    sim: Sim<'a, K, S>,
    tuner: Tuner,
}

impl<K: PairKernel, S: Scheme> Engine for Tuned<'_, K, S> {
    fn step(&mut self) -> Result<(), Error> {
        self.steps(1)
    }
    fn steps(&mut self, k: u64) -> Result<(), Error> {
        let sim = &mut self.sim;
        self.tuner.steps(k, &mut |lanes, m| {
            sim.use_lanes(lanes);
            let builds = sim.list_builds();
            Engine::steps(sim, m)?;
            Ok(sim.list_builds() - builds)
        })
    }
    fn step_observed(&mut self) -> Result<Sample, Error> {
        self.sim.step_observed()
    }
    fn step_observed_with(
        &mut self,
        angles: Option<&mut ContactAngles<Vec<u64>>>,
        omega: Option<&mut [f64]>,
    ) -> Result<Sample, Error> {
        Engine::step_observed_with(&mut self.sim, angles, omega)
    }
    fn observe(&mut self) -> Result<Sample, Error> {
        self.sim.observe()
    }
    fn header(&self) -> &Header {
        self.sim.header()
    }
    fn columns(&self) -> Columns<'_> {
        self.sim.columns()
    }
    fn state_hash(&self) -> u64 {
        self.sim.state_hash()
    }
    fn list_builds(&self) -> u64 {
        self.sim.list_builds()
    }
    fn runs_avx2(&self) -> bool {
        self.sim.runs_avx2()
    }
    fn runs_avx512(&self) -> bool {
        self.sim.runs_avx512()
    }
    fn listed_pairs(&self) -> usize {
        self.sim.listed_pairs()
    }
    fn list_deviation(&self) -> Option<(f64, f64)> {
        self.sim.list_deviation()
    }
    fn placement(&self) -> Option<Placement> {
        self.sim.placement()
    }
    fn perturb_x_ulp(&mut self, particle: usize) {
        self.sim.perturb_x_ulp(particle)
    }
    fn edit_columns(&mut self, f: &mut dyn FnMut(&mut ColumnsMut<'_>)) {
        Engine::edit_columns(&mut self.sim, f)
    }
    fn forces_into(
        &mut self,
        fx: &mut [f64],
        fy: &mut [f64],
        tau: &mut [f64],
    ) -> Result<(), Error> {
        Engine::forces_into(&mut self.sim, fx, fy, tau)
    }
    fn set_time_limit(&mut self, time: f64) {
        self.sim.set_time_limit(time)
    }
    fn pair_loop(&self) -> Option<LoopUse> {
        Some(self.tuner.usage())
    }
    fn retime_pair_loop(&mut self) {
        self.tuner.retime()
    }
    fn timing_pair_loop(&self) -> bool {
        self.tuner.timing_now()
    }
}

/// All memory of one run, allocated once.
pub struct Buffers {
    pub header: Header,
    pub arena: Vec<f64>,
    pub scratch: Vec<f64>,
    pub lists: Vec<u32>,
    pub layout: Layout,
    /// Threads of the force and velocity loops.
    pub threads: Pool,
    /// The instruction set of the step (the best the processor has unless set).
    pub isa: Isa,
    /// The rods' force loop ([`crate::pairloop`]; auto unless set).
    pub pair_loop: PairLoop,
}

/// Size of the processor's large pages that [`advise_huge_pages`] asks for (x86_64 and aarch64
/// Linux with 4 KiB base pages).
const HUGE_PAGE: usize = 2 << 20;

/// Asks the kernel to back the whole 2 MiB pages inside `v` with transparent huge pages
/// (`madvise(MADV_HUGEPAGE)`), before anything is written to them. Only a matter of speed: a
/// large system's step reads tens of megabytes of columns and lists, and with 4 KiB pages the
/// processor's page-table caches miss (N = 262144 disks: 9% faster with them, README,
/// Performance). Advice only, so nothing changes where the kernel declines it (transparent huge
/// pages `never`, or another system); buffers under 2 MiB hold no whole page and are left alone.
fn advise_huge_pages<T>(v: &mut [T]) {
    #[cfg(target_os = "linux")]
    {
        let start = v.as_mut_ptr() as usize;
        let end = start + std::mem::size_of_val(v);
        let (first, last) = (
            start.div_ceil(HUGE_PAGE) * HUGE_PAGE,
            end / HUGE_PAGE * HUGE_PAGE,
        );
        if last > first {
            // SAFETY: [first, last) lies inside `v`'s allocation and is page-aligned; the advice
            // changes how its pages are backed, never their contents.
            unsafe {
                libc::madvise(
                    first as *mut libc::c_void,
                    last - first,
                    libc::MADV_HUGEPAGE,
                );
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = v;
}

/// The kernel's transparent huge page mode (`always`, `madvise` or `never`), where it says.
pub fn huge_page_mode() -> Option<String> {
    let s = std::fs::read_to_string("/sys/kernel/mm/transparent_hugepage/enabled").ok()?;
    chosen(&s).map(str::to_string)
}

/// The bracketed word of a kernel setting's list, as in `always [madvise] never`.
fn chosen(setting: &str) -> Option<&str> {
    let word = setting.split_whitespace().find(|w| w.starts_with('['))?;
    word.strip_prefix('[')?.strip_suffix(']')
}

/// A zeroed buffer of `len` words whose whole 2 MiB pages are advised as huge pages.
fn buffer<T: Clone + Default>(len: usize) -> Vec<T> {
    let mut v = vec![T::default(); len];
    advise_huge_pages(&mut v);
    v
}

/// The reach of the kernel a scene uses, for sizing the lists.
fn max_reach(scene: &Scene) -> f64 {
    let p = &scene.particles;
    let dmax = match p.composition {
        Composition::Alternating => p.size_ratio,
        Composition::Monodisperse => 1.0,
    };
    (1.0 + p.alpha) * dmax
}

/// The mean number of listed pairs of a uniform configuration with isotropic orientations, by
/// centres and by spines.
///
/// A particle of diameter d_a sees on average n_b / area particles of diameter d_b per unit area,
/// each pair listed once. By centres the list holds those within the pair reach
/// (1 + alpha)(d_a + d_b)/2 plus the skin, a disk of area pi (reach_ab + skin)^2. By spines it
/// holds those whose spines (half-lengths h = alpha d / 2) come closer than rho = d_ab + skin:
/// the centre of j then lies in the Minkowski sum of the two spines and a disk of radius rho,
/// of area pi rho^2 + 4 rho (h_a + h_b) + 4 h_a h_b |sin theta|, and |sin theta| averages 2/pi
/// over isotropic orientations (aligned rods list fewer). Either mean is
/// sum_ab n_a n_b area_ab / (2 area).
fn mean_pairs(diameters: &[f64], alpha: f64, skin: f64, area: f64) -> (f64, f64) {
    use std::f64::consts::PI;
    // The distinct diameters and how many particles have each (a scene has one or two).
    let mut kinds: Vec<(f64, f64)> = Vec::new();
    for &d in diameters {
        match kinds.iter_mut().find(|k| k.0 == d) {
            Some(k) => k.1 += 1.0,
            None => kinds.push((d, 1.0)),
        }
    }
    let (mut centres, mut spines) = (0.0, 0.0);
    for &(da, na) in &kinds {
        for &(db, nb) in &kinds {
            let d = 0.5 * (da + db);
            let range = (1.0 + alpha) * d + skin;
            let (rho, ha, hb) = (d + skin, 0.5 * alpha * da, 0.5 * alpha * db);
            let swept = PI * rho * rho + 4.0 * rho * (ha + hb) + 8.0 / PI * ha * hb;
            centres += na * nb * PI * range * range / (2.0 * area);
            spines += na * nb * swept / (2.0 * area);
        }
    }
    (centres, spines)
}

/// The neighbour list's default capacity: twice the mean number of listed pairs
/// ([`mean_pairs`]), plus 64.
///
/// The mean is the count of the random start and close to that of the dense sheared states
/// (2.58 per particle for the bidisperse disks at phi = 0.84, measured 2.58; the contact peak of
/// g(r) adds little at the list range). Twice that holds a region twice as dense as the mean, or
/// every pair at the largest reach; the 64 cover the fluctuations of a small system, where they
/// are large, and no list holds more than the N (N - 1) / 2 pairs there are. A list that still
/// overflows is an error naming the scene field to raise (the count is not a result: any
/// capacity that holds the list gives the same bits).
fn pair_capacity(mean: f64, n: usize) -> usize {
    ((2.0 * mean).ceil() as usize + 64).min(n * (n - 1) / 2)
}

/// Whether the scene's list is by spines: as asked, or, for `auto`, when that lists at least
/// 10% fewer pairs on average.
fn list_by_spines(scene: &Scene, centres: f64, spines: f64) -> bool {
    match scene.neighbours.list_by {
        ListBy::Centres => false,
        ListBy::Spines => true,
        ListBy::Auto => scene.particles.alpha > 0.0 && spines < 0.9 * centres,
    }
}

impl Buffers {
    /// Allocates the buffers of a scene and fills the diameters and the header (no positions yet).
    pub fn for_scene(scene: &Scene) -> Result<Buffers, Error> {
        let p = &scene.particles;
        let n = p.n;
        let mut diameters = vec![0.0; n];
        let composition = match p.composition {
            Composition::Alternating => init::Composition::Alternating,
            Composition::Monodisperse => init::Composition::Monodisperse,
        };
        init::diameters(composition, p.size_ratio, &mut diameters)?;
        let l = init::box_length(p.phi, p.alpha, &diameters)?;
        let range = max_reach(scene) + scene.neighbours.skin;
        // Cells: at most (L / range)^2 (height range, width 1.5 range under shear, range without).
        let per_side = (l / range).floor().max(1.0) as usize;
        let mut max_cells = per_side * per_side;
        let mut header = Header::new_2d(n, l, p.alpha, scene.run.seed);
        if scene.deforming() {
            // Pure shear: an L_x x L_y box of the same area, L_y / L_x = aspect at the start; at
            // most area / range^2 cells whatever its shape. Both sides must hold twice the list
            // range from the start to the end of the run.
            let area = l * l;
            header.lx = (area / scene.flow.aspect()).sqrt();
            header.ly = area / header.lx;
            max_cells = ((area / (range * range)).floor() as usize).max(1);
            let end = scene.total_steps() as f64 * scene.run.dt * scene.gdot();
            let lx_end = header.lx * (0.5 * end).exp();
            for (side, length) in [
                ("L_x at the start", header.lx),
                ("L_y at the start", header.ly),
                ("L_x at the end", lx_end),
                ("L_y at the end", area / lx_end),
            ] {
                if length < 2.0 * range {
                    let _ = side;
                    return Err(Error::BoxTooSmall {
                        length,
                        need: 2.0 * range,
                    });
                }
            }
        }
        let (centres, spines) = mean_pairs(&diameters, p.alpha, scene.neighbours.skin, l * l);
        let by_spines = list_by_spines(scene, centres, spines);
        let capacity = match scene.neighbours.pairs_per_particle {
            Some(c) => (c * n as f64).ceil() as usize,
            None => pair_capacity(if by_spines { spines } else { centres }, n),
        };
        let layout = match scene.run.integrator {
            Integrator::Euler => Layout::new::<Euler>(n, max_cells, capacity),
            Integrator::Heun => Layout::new::<Heun>(n, max_cells, capacity),
            Integrator::Rk4 => Layout::new::<Rk4>(n, max_cells, capacity),
            Integrator::Bs23 => Layout::new::<Bs23>(n, max_cells, capacity),
            Integrator::Implicit => {
                let layout = Layout::new::<Implicit>(n, max_cells, capacity);
                match scene.neighbours.contacts_per_particle {
                    Some(c) => layout.with_contacts((c * n as f64).ceil() as usize),
                    None => layout,
                }
            }
        };
        let layout = if by_spines {
            layout.with_spine_list()
        } else {
            layout
        };
        // The disks (alpha = 0, see `run_with`) add their forces in pairs.
        let layout = if p.alpha == 0.0 {
            layout.with_pair_forces()
        } else {
            layout
        };
        let mut arena = buffer::<f64>(layout.arena);
        {
            let cols = ColumnsMut::split(&mut arena, n)?;
            cols.diameter.copy_from_slice(&diameters);
        }
        Ok(Buffers {
            header,
            arena,
            scratch: buffer(layout.scratch),
            lists: buffer(layout.lists),
            layout,
            threads: Pool::new(Threads(1)),
            isa: Isa::best(),
            pair_loop: PairLoop::default(),
        })
    }

    /// Splits the force and velocity loops over `threads` threads, started here and kept
    /// until the buffers are dropped (results are the same bits; no particle memory is added).
    pub fn set_threads(&mut self, threads: Threads) {
        if self.threads.threads() != threads {
            self.threads = Pool::new(threads);
        }
    }

    /// Runs the step compiled for `isa` (the same bits, see [`crate::isa`]).
    pub fn set_isa(&mut self, isa: Isa) {
        self.isa = isa;
    }

    /// Runs the rods' force loop `pair_loop` asks for (the same bits, see [`crate::pairloop`]).
    pub fn set_pair_loop(&mut self, pair_loop: PairLoop) {
        self.pair_loop = pair_loop;
    }
}

impl Buffers {
    /// The buffers of `scene` holding a given state (from a checkpoint, a trace, an earlier run).
    pub fn holding(scene: &Scene, header: Header, arena: &[f64]) -> Result<Buffers, String> {
        let mut bufs = Buffers::for_scene(scene).map_err(|e| explain(&e, scene))?;
        if bufs.arena.len() != arena.len() {
            return Err(format!(
                "the state ({} words) does not fit the scene's layout ({} words)",
                arena.len(),
                bufs.arena.len()
            ));
        }
        bufs.header = header;
        bufs.arena.copy_from_slice(arena);
        Ok(bufs)
    }
}

/// How the positions of a run begin.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Start {
    /// Random placement from the scene's seed.
    Fresh,
    /// The buffers already hold a state (a checkpoint, a test's configuration).
    AsIs,
}

/// Builds the simulation of `scene` over `bufs` and hands it to `f`.
pub fn with_engine<R>(
    scene: &Scene,
    bufs: &mut Buffers,
    start: Start,
    f: impl FnOnce(&mut dyn Engine) -> R,
) -> Result<R, Error> {
    let host = scene.host_flow();
    let lees_edwards = host.gxx == 0.0;
    let params = Params {
        dt: scene.run.dt,
        // Lees-Edwards shear rate (0 in pure shear, whose flow is set below).
        gdot: if lees_edwards { scene.gdot() } else { 0.0 },
        skin: scene.neighbours.skin,
        cell_size: scene.neighbours.cell_size,
    };
    let alpha = scene.particles.alpha;
    let max_overlap = scene.run.max_overlap;
    let adaptive = (
        scene.run.tolerance.unwrap_or(1e-6),
        scene.run.dt_max.unwrap_or(10.0 * scene.run.dt),
    );
    fn go<K: PairKernel, S: Scheme, R>(
        bufs: &mut Buffers,
        kernel: K,
        params: &Params,
        (max_overlap, flow): (Option<f64>, Option<HostFlow>),
        (adaptive, relax): ((f64, f64), (u64, f64)),
        start: Start,
        f: impl FnOnce(&mut dyn Engine) -> R,
    ) -> Result<R, Error> {
        let pair_loop = bufs.pair_loop;
        let mut sim: Sim<K, S> = Sim::new(
            &mut bufs.header,
            &mut bufs.arena,
            &mut bufs.scratch,
            &mut bufs.lists,
            &bufs.layout,
            kernel,
            params,
        )?;
        if let Some(m) = max_overlap {
            sim.set_overlap_limit(m)?;
        }
        if let Some(g) = flow {
            sim.set_flow(g)?;
        }
        if S::ADAPTIVE {
            sim.set_adaptive(adaptive.0, adaptive.1)?;
        }
        if bufs.threads.threads().0 > 1 {
            sim.set_parallel(&bufs.threads)?;
        }
        #[cfg(target_arch = "x86_64")]
        match bufs.isa {
            // SAFETY: an `Isa::Avx2` is made only after the processor was found to have AVX2.
            Isa::Avx2(_) => unsafe { sim.use_avx2(true) },
            // SAFETY: an `Isa::Avx512` is made only after the processor was found to have
            // AVX2, AVX-512F and AVX-512DQ.
            Isa::Avx512(_) => unsafe { sim.use_avx512(true) },
            Isa::Baseline => {}
        }
        if start == Start::Fresh {
            let seed = sim.header().seed;
            sim.place_random(seed)?;
            if relax.0 > 0 {
                sim.relax_start(relax.0, relax.1)?;
            }
        }
        if !sim.chooses_loop() {
            return Ok(f(&mut sim));
        }
        let tuner = Tuner::new(pair_loop, sim.header().n as usize);
        sim.use_lanes(tuner.lanes());
        Ok(f(&mut Tuned { sim, tuner }))
    }
    let rods = Spherocylinder::new(alpha);
    let flow = (!lees_edwards).then_some(host);
    let relax = (scene.particles.relax_steps, scene.particles.relax_dt);
    let (p, m, a) = (&params, (max_overlap, flow), (adaptive, relax));
    if alpha > 0.0 {
        // Both force loops, chosen as the steps go (`crate::pairloop`).
        let lanes = rods.in_lanes(!bufs.layout.spine_list);
        type Lanes = SpherocylinderLanes;
        match scene.run.integrator {
            Integrator::Euler => return go::<Lanes, Euler, R>(bufs, lanes, p, m, a, start, f),
            Integrator::Heun => return go::<Lanes, Heun, R>(bufs, lanes, p, m, a, start, f),
            Integrator::Rk4 => return go::<Lanes, Rk4, R>(bufs, lanes, p, m, a, start, f),
            Integrator::Bs23 => return go::<Lanes, Bs23, R>(bufs, lanes, p, m, a, start, f),
            // Its force loop records the contacts: no lanes there.
            Integrator::Implicit => {}
        }
    }
    match (alpha == 0.0, scene.run.integrator) {
        (true, Integrator::Euler) => go::<Disk, Euler, R>(bufs, Disk, p, m, a, start, f),
        (true, Integrator::Heun) => go::<Disk, Heun, R>(bufs, Disk, p, m, a, start, f),
        (true, Integrator::Rk4) => go::<Disk, Rk4, R>(bufs, Disk, p, m, a, start, f),
        (true, Integrator::Bs23) => go::<Disk, Bs23, R>(bufs, Disk, p, m, a, start, f),
        (true, Integrator::Implicit) => go::<Disk, Implicit, R>(bufs, Disk, p, m, a, start, f),
        (false, Integrator::Euler) => go::<Spherocylinder, Euler, R>(bufs, rods, p, m, a, start, f),
        (false, Integrator::Heun) => go::<Spherocylinder, Heun, R>(bufs, rods, p, m, a, start, f),
        (false, Integrator::Rk4) => go::<Spherocylinder, Rk4, R>(bufs, rods, p, m, a, start, f),
        (false, Integrator::Bs23) => go::<Spherocylinder, Bs23, R>(bufs, rods, p, m, a, start, f),
        (false, Integrator::Implicit) => {
            go::<Spherocylinder, Implicit, R>(bufs, rods, p, m, a, start, f)
        }
    }
}

/// A core error in the words of the scene file: which field to change, and to what.
pub fn explain(e: &Error, scene: &Scene) -> String {
    match *e {
        Error::Capacity {
            which: "neighbour list (pairs)",
            need,
            ..
        } => format!(
            "{e}: set neighbours.pairs_per_particle to at least {:.1} in the scene",
            need as f64 / scene.particles.n as f64 * 1.25
        ),
        Error::Capacity {
            which: "contact list (implicit integrator)",
            need,
            ..
        } => format!(
            "{e}: set neighbours.contacts_per_particle to at least {:.1} in the scene",
            need as f64 / scene.particles.n as f64 * 1.25
        ),
        Error::Capacity {
            which: "cell list (cells)",
            ..
        } => {
            format!(
                "{e}: set neighbours.cell_size larger (the cell list is sized for the scene's box)"
            )
        }
        _ => e.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huge_page_advice_keeps_every_word() {
        // Whole huge pages in the middle, a ragged start and end, a small and an empty buffer.
        for len in [0, 3, 1000, 3 * HUGE_PAGE / 8 + 5] {
            let mut v: Vec<f64> = (0..len).map(|k| k as f64 * 0.5).collect();
            advise_huge_pages(&mut v[len.min(1)..]);
            assert!(v.iter().enumerate().all(|(k, &w)| w == k as f64 * 0.5));
        }
        let b = buffer::<u32>(HUGE_PAGE);
        assert_eq!(b.len(), HUGE_PAGE);
        assert!(b.iter().all(|&w| w == 0));
    }

    #[test]
    fn the_huge_page_mode_is_the_bracketed_word() {
        assert_eq!(chosen("always [madvise] never\n"), Some("madvise"));
        assert_eq!(chosen("[always] madvise never"), Some("always"));
        assert_eq!(chosen("always madvise never"), None);
        assert_eq!(chosen(""), None);
    }
}
