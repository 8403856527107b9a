//! The engine: state, box, neighbour list, contact kernel, dynamics and integrator in one place.
//!
//! A [`Sim`] borrows every buffer from its caller ([`Layout`] says how large) and is generic over
//! the contact kernel and the integration scheme, so each scene runs a loop specialised for it.

use core::marker::PhantomData;

use glam::DVec2;
use rand_core::SeedableRng;
use rand_pcg::Pcg64;

use crate::contact::{Contact, PairKernel};
use crate::dynamics::{HostFlow, HostRotation};
use crate::error::Error;
use crate::implicit::{self, Both, Recorder, System, Vec3};
use crate::init;
use crate::lanes::Lanes;
use crate::lees_edwards::{advance_offset, LeesEdwards};
use crate::neighbours::{ListSettings, NeighbourList};
use crate::observe::{
    ContactStats, Nematic, NoObserver, Pair, PairObserver, Sample, CROSSING_FRACTION,
};
use crate::parallel::{
    self, Chunk, Executor, Fastest, LaneUpdate, PairLoop, Split, TwoSizes, Velocities,
};
use crate::rotation::{
    rotate, rotate_columns, shared_turn, turn_columns, MeanRateTimes, RateTimes,
};
use crate::shape::Mobility;
use crate::state::{state_hash, Columns, ColumnsMut, Header};

/// An integration scheme (the only place time advances).
pub trait Scheme {
    const NAME: &'static str;
    /// Force evaluations per step.
    const STAGES: usize;
    /// Scratch columns the scheme keeps across the stages of a step.
    const SAVED: usize;
    /// Whether the scheme chooses its own step size (error control).
    const ADAPTIVE: bool = false;
    /// Whether the scheme solves the linearised implicit step (and needs a contact list).
    const IMPLICIT: bool = false;
}

/// Forward Euler: q(t + dt) = q + dt V(q, t).
pub struct Euler;
/// Heun (explicit trapezoidal predictor-corrector), the paper's integrator (MODEL.md section 4).
pub struct Heun;

/// The classical fourth-order Runge-Kutta method (four force evaluations a step).
pub struct Rk4;

impl Scheme for Rk4 {
    const NAME: &'static str = "rk4";
    const STAGES: usize = 4;
    const SAVED: usize = 7;
}

/// Bogacki-Shampine 3(2): an adaptive embedded pair. Third order, with a second-order estimate
/// of the local error from the same stages; steps whose error exceeds the tolerance are
/// rejected and retried with a smaller step. Every decision is a function of the state alone,
/// so accepted and rejected steps are as reproducible as everything else.
pub struct Bs23;

impl Scheme for Bs23 {
    const NAME: &'static str = "bs23";
    const STAGES: usize = 4;
    const SAVED: usize = 13;
    const ADAPTIVE: bool = true;
}

/// Linearly implicit Euler with the Gauss-Newton contact Hessian (see [`crate::implicit`]): first
/// order, one force evaluation and one conjugate-gradient solve a step, stable on stiff overlaps
/// far past the explicit limit.
pub struct Implicit;

impl Scheme for Implicit {
    const NAME: &'static str = "implicit";
    const STAGES: usize = 1;
    /// The solution, residual, search direction, its image and the preconditioner (3 each).
    const SAVED: usize = 15;
    const IMPLICIT: bool = true;
}

impl Scheme for Euler {
    const NAME: &'static str = "euler";
    const STAGES: usize = 1;
    const SAVED: usize = 0;
}
impl Scheme for Heun {
    const NAME: &'static str = "heun";
    const STAGES: usize = 2;
    const SAVED: usize = 7;
}

/// Scratch columns per particle: mobilities (2), velocities (3), list reference positions (2).
const BASE_SCRATCH: usize = 7;
/// The most columns a scheme keeps across stages (Implicit: five vectors of the solve).
const MAX_SAVED: usize = 15;
/// The most scratch columns of n words a scheme splits off (two more for a list by spines, two
/// for the disks' force pairs).
const MAX_COLUMNS: usize = BASE_SCRATCH + MAX_SAVED + 4;

/// The sizes of the buffers a scene needs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    pub n: usize,
    /// State arena, f64 words.
    pub arena: usize,
    /// Scratch, f64 words.
    pub scratch: usize,
    /// Cell and neighbour lists, u32 words.
    pub lists: usize,
    pub max_cells: usize,
    pub neighbour_capacity: usize,
    /// Contacts the implicit scheme can linearise in one step (0 for explicit schemes).
    pub contacts: usize,
    /// The neighbour list is by spine distance, keeping the orientations of its build (two
    /// scratch columns more; see [`NeighbourList::with_spines`]).
    pub spine_list: bool,
    /// Room for the force pairs (F_x, F_y) of every particle side by side, which the disks'
    /// serial AVX2 loop adds to (two scratch columns more; see [`Layout::with_pair_forces`]).
    pub pair_forces: bool,
}

impl Layout {
    pub fn new<S: Scheme>(n: usize, max_cells: usize, neighbour_capacity: usize) -> Self {
        let cols = BASE_SCRATCH + S::SAVED;
        let layout = Layout {
            n,
            arena: crate::state::COLUMNS_2D.len() * n,
            scratch: cols * column_stride(n),
            lists: (max_cells + 1)
                + n
                + (n + 1)
                + neighbour_capacity
                + neighbour_capacity.div_ceil(4),
            max_cells,
            neighbour_capacity,
            contacts: 0,
            spine_list: false,
            pair_forces: false,
        };
        if S::IMPLICIT {
            layout.with_contacts(implicit::DEFAULT_CONTACTS_PER_PARTICLE * n)
        } else {
            layout
        }
    }

    /// The same layout with room for `contacts` linearised contacts (the implicit scheme).
    pub fn with_contacts(self, contacts: usize) -> Self {
        Layout {
            scratch: self.scratch - implicit::CONTACT_F64 * self.contacts
                + implicit::CONTACT_F64 * contacts,
            lists: self.lists - implicit::CONTACT_U32 * self.contacts
                + implicit::CONTACT_U32 * contacts,
            contacts,
            ..self
        }
    }

    /// The same layout with a neighbour list by spine distance (rods).
    pub fn with_spine_list(self) -> Self {
        if self.spine_list {
            return self;
        }
        Layout {
            scratch: self.scratch + 2 * column_stride(self.n),
            spine_list: true,
            ..self
        }
    }

    /// The same layout with room for the force pairs of a disk scene: its serial pair loop in
    /// AVX2 then adds each pair's force to (F_x, F_y) side by side, in two two-word operations
    /// where the columns F_x and F_y take four one-word ones (the same additions in the same
    /// order, so the same bits; 16 bytes per particle more). Other kernels, instruction sets
    /// and thread counts leave it unused; a disk scene without it runs the general loop.
    pub fn with_pair_forces(self) -> Self {
        if self.pair_forces {
            return self;
        }
        Layout {
            scratch: self.scratch + 2 * column_stride(self.n),
            pair_forces: true,
            ..self
        }
    }

    /// Bytes per particle of state, scratch and lists together.
    pub fn bytes_per_particle(&self) -> f64 {
        ((self.arena + self.scratch) * 8 + self.lists * 4) as f64 / self.n as f64
    }
}

/// Run parameters the core needs (everything else is in the state).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    pub dt: f64,
    /// Shear rate gdot of simple shear (0: relaxation in a fixed box).
    pub gdot: f64,
    pub skin: f64,
    /// Smallest cell size (0: the list range).
    pub cell_size: f64,
}

impl Params {
    pub fn validate(&self) -> Result<(), Error> {
        if !(self.dt > 0.0 && self.dt.is_finite()) {
            return Err(Error::InvalidParameter {
                name: "dt",
                value: self.dt,
                allowed: "a finite value > 0",
            });
        }
        if !(self.gdot >= 0.0 && self.gdot.is_finite()) {
            return Err(Error::InvalidParameter {
                name: "rate",
                value: self.gdot,
                allowed: "a finite shear rate >= 0",
            });
        }
        Ok(())
    }
}

/// Elastic forces and torques of every particle, with the pair statistics, from [`Sim::forces`].
pub struct Forces<'s> {
    pub fx: &'s [f64],
    pub fy: &'s [f64],
    pub tau: &'s [f64],
    pub stats: ContactStats,
}

/// The simulation of one scene.
pub struct Sim<'a, K: PairKernel, S: Scheme> {
    header: &'a mut Header,
    cols: ColumnsMut<'a>,
    mob_t: &'a mut [f64],
    mob_r: &'a mut [f64],
    /// The mobilities by diameter when there are at most two diameters (the velocity loop's
    /// choice; the columns above are filled either way, for the implicit scheme and the rest).
    sizes: Option<TwoSizes>,
    vx: &'a mut [f64],
    vy: &'a mut [f64],
    w: &'a mut [f64],
    /// The force pairs of [`Layout::with_pair_forces`] (empty without them; only the AVX2
    /// copy on x86_64 reads them).
    #[cfg_attr(
        not(all(target_arch = "x86_64", not(feature = "soft-float"))),
        allow(dead_code)
    )]
    pair_f: &'a mut [f64],
    /// Whether every force pair is +0 (as the velocities leave them after a step's sums); when
    /// not, the loop clears them first (the caller's scratch may hold anything, and a step that
    /// stopped with an error leaves sums behind).
    #[cfg_attr(
        not(all(target_arch = "x86_64", not(feature = "soft-float"))),
        allow(dead_code)
    )]
    pair_f_zero: bool,
    saved: [&'a mut [f64]; MAX_SAVED],
    /// The implicit scheme's linearised contacts (empty for the others).
    contact_ij: &'a mut [u32],
    contact_g: &'a mut [f64],
    list: NeighbourList<'a>,
    kernel: K,
    flow: HostFlow,
    host: HostRotation,
    dt: f64,
    placement: Option<Placement>,
    /// Pairs with r below this fraction of d stop the run (1 - the overlap limit; 0: no limit).
    min_distance_fraction: f64,
    /// The overlap limit as given (for the error message).
    overlap_limit: f64,
    /// Adaptive schemes: the local error tolerance (positions in D_s, angles in radians), the
    /// largest step, and a time no step may pass.
    tolerance: f64,
    dt_max: f64,
    time_limit: f64,
    /// Largest displacement relative to the host flow allowed in one step (the skin).
    max_step_displacement: f64,
    /// An upper bound of every particle's non-affine displacement since the list's last build
    /// (sums of step lengths times the largest stage speed), so that most steps skip the list's
    /// exact check. It changes no result: the check's answer is the same.
    drift: f64,
    /// The largest non-affine speed of the stages evaluated so far in the current step.
    stage_speed: f64,
    /// For a list by spines, the same for the rotations: a bound of every particle's rotation
    /// angle since the build over the steps completed, and of the step `spin_step` so far the
    /// largest angular speed, the longest step length and whether the list was built in it
    /// (see [`Sim::fold_spin`]).
    turn: f64,
    stage_spin: f64,
    spin_dt: f64,
    spin_step: u64,
    spin_built: bool,
    /// The current step's length (the attempt's, for adaptive schemes).
    step_dt: f64,
    /// Whether the list was built during the current step.
    built_in_step: bool,
    /// The workers of the parallel force and velocity loops, when lent.
    par: Option<&'a dyn Executor>,
    /// The step runs as code compiled for AVX2 ([`Sim::use_avx2`]).
    avx2: bool,
    /// Its lane loops run in eight lanes of AVX-512 ([`Sim::use_avx512`]).
    avx512: bool,
    /// The parallel loop's split of the current list over the workers.
    split: Split,
    _scheme: PhantomData<S>,
}

/// What a step records of its first stage (the configuration it starts from) for a sample.
#[derive(Default)]
struct FirstStage<'o> {
    /// Sum of the angular velocities.
    wsum: f64,
    /// Every angular velocity, when asked.
    omega: Option<&'o mut [f64]>,
}

impl FirstStage<'_> {
    fn record(&mut self, w: &[f64]) {
        let mut s = 0.0;
        for &x in w {
            s += x;
        }
        self.wsum = s;
        if let Some(out) = self.omega.as_deref_mut() {
            if out.len() == w.len() {
                out.copy_from_slice(w);
            }
        }
    }
}

/// What the velocity loop reads of a [`Sim`] (a macro: it borrows fields, not the whole `Sim`).
macro_rules! velocities {
    ($sim:ident) => {
        Velocities {
            cols: $sim.cols.view(),
            mob_t: &*$sim.mob_t,
            mob_r: &*$sim.mob_r,
            sizes: $sim.sizes.as_ref(),
            flow: $sim.flow,
            host: $sim.host,
            wide: $sim.avx512,
        }
    };
}

/// Side of the grid squares of [`Sim::sort_spatially`], in D_s.
pub const SORT_CELL: f64 = 2.0;

/// Re-draw rounds stop when the best count of crossings has not improved for this many.
const PATIENCE: usize = 2000;

/// Spine distance, as a fraction of d, that particles drawn for a later compression keep.
const COMPRESSION_MARGIN: f64 = 0.2;

/// How an initial configuration was made.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    /// Re-draw rounds until no spine crossed another.
    pub rounds: usize,
    /// When the target was too dense to draw without crossings: the packing fraction the
    /// particles were drawn at, relative to the target (the box was compressed from there).
    pub drawn_at_fraction: Option<f64>,
    /// Relaxation steps spent compressing.
    pub relaxation_steps: u64,
}

/// The rotation bookkeeping of a list by spines after taking in the last evaluation's angular
/// velocities (see [`Sim::fold_spin`]).
struct FoldedSpin {
    turn: f64,
    stage_spin: f64,
    spin_dt: f64,
}

fn split<T>(buf: &mut [T], n: usize) -> (&mut [T], &mut [T]) {
    buf.split_at_mut(n)
}

/// Words from one scratch column of n words to the next: n and at least one cache line more,
/// so that no two of the columns (at most [`MAX_COLUMNS`]) start a multiple of 4 KiB apart,
/// nor within a cache line of that. A load from one column after a store to the same index of
/// another then does not look like it reads the stored word: processors compare the low 12
/// address bits first ("4K aliasing"), and with N = 1024 (8 KiB per column) every column of the
/// step's loops did that (the paper's Heun step at N = 1024: 126.4 ns per particle-step with
/// the columns packed, 112.7 padded, in pinned bench pairs; the other rows 2-5% faster).
fn column_stride(n: usize) -> usize {
    const PAGE: usize = 4096 / 8;
    const LINE: usize = 64 / 8;
    let mut stride = n.next_multiple_of(LINE) + LINE;
    while (1..MAX_COLUMNS).any(|k| {
        let r = k * stride % PAGE;
        !(LINE..=PAGE - LINE).contains(&r)
    }) {
        stride += LINE;
    }
    stride
}

/// The next scratch column of n words and what follows its padding.
fn split_column(buf: &mut [f64], n: usize) -> (&mut [f64], &mut [f64]) {
    let (a, b) = buf.split_at_mut(column_stride(n));
    (&mut a[..n], b)
}

impl<'a, K: PairKernel, S: Scheme> Sim<'a, K, S> {
    /// Builds a simulation over lent buffers. The arena's diameter column must be filled; the
    /// positions and orientations are used as they are (see [`Sim::place_random`]).
    pub fn new(
        header: &'a mut Header,
        arena: &'a mut [f64],
        scratch: &'a mut [f64],
        lists: &'a mut [u32],
        layout: &Layout,
        kernel: K,
        params: &Params,
    ) -> Result<Self, Error> {
        header.validate()?;
        params.validate()?;
        let n = header.n as usize;
        let mut expected = Layout::new::<S>(n, layout.max_cells, layout.neighbour_capacity);
        if S::IMPLICIT {
            expected = expected.with_contacts(layout.contacts);
        }
        if layout.spine_list {
            expected = expected.with_spine_list();
        }
        if layout.pair_forces {
            expected = expected.with_pair_forces();
        }
        if layout.n != n || *layout != expected {
            return Err(Error::BufferLength {
                which: "layout (particle count or scheme)",
                have: layout.n,
                need: n,
            });
        }
        for (which, have, need) in [
            ("scratch", scratch.len(), layout.scratch),
            ("lists", lists.len(), layout.lists),
        ] {
            if have != need {
                return Err(Error::BufferLength { which, have, need });
            }
        }
        if !K::TORQUES && header.alpha != 0.0 {
            return Err(Error::InvalidParameter {
                name: "alpha",
                value: header.alpha,
                allowed: "0 for a kernel without torques (disks)",
            });
        }
        let cols = ColumnsMut::split(arena, n)?;
        let mut dmax: f64 = 0.0;
        for &d in cols.diameter.iter() {
            if !(d > 0.0 && d.is_finite()) {
                return Err(Error::InvalidParameter {
                    name: "diameter",
                    value: d,
                    allowed: "finite and > 0",
                });
            }
            dmax = dmax.max(d);
        }
        let (mob_t, rest) = split_column(scratch, n);
        let (mob_r, rest) = split_column(rest, n);
        let (vx, rest) = split_column(rest, n);
        let (vy, rest) = split_column(rest, n);
        let (w, rest) = split_column(rest, n);
        let (x0, rest) = split_column(rest, n);
        let (y0, rest) = split_column(rest, n);
        let (ux0, rest) = if layout.spine_list {
            split_column(rest, n)
        } else {
            split(rest, 0)
        };
        let (uy0, mut rest) = if layout.spine_list {
            split_column(rest, n)
        } else {
            split(rest, 0)
        };
        let mut saved: [&'a mut [f64]; MAX_SAVED] = Default::default();
        {
            for slot in saved.iter_mut().take(S::SAVED) {
                let (a, b) = split_column(rest, n);
                *slot = a;
                rest = b;
            }
        }
        let (pair_f, contact_g) = if layout.pair_forces {
            let (a, b) = split(rest, 2 * column_stride(n));
            (&mut a[..2 * n], b)
        } else {
            split(rest, 0)
        };
        let alpha = header.alpha;
        for i in 0..n {
            let m = Mobility::new(alpha, cols.diameter[i]);
            mob_t[i] = m.translational;
            mob_r[i] = m.rotational;
        }
        let sizes = TwoSizes::of(cols.diameter, |d| {
            let m = Mobility::new(alpha, d);
            (m.translational, m.rotational)
        });
        let (cell_start, rest) = split(lists, layout.max_cells + 1);
        let (cell_members, rest) = split(rest, n);
        let (row_start, rest) = split(rest, n + 1);
        let (nbrs, rest) = split(rest, layout.neighbour_capacity);
        // One byte per list entry, in u32 words.
        let (advance, contact_ij) = split(rest, layout.neighbour_capacity.div_ceil(4));
        let advance =
            &mut bytemuck::cast_slice_mut::<u32, u8>(advance)[..layout.neighbour_capacity];
        let settings = ListSettings {
            skin: params.skin,
            min_cell: params.cell_size,
            shear_factor: if params.gdot > 0.0 { 1.5 } else { 1.0 },
            deforming: false,
        };
        let list = NeighbourList::new(
            x0,
            y0,
            cell_start,
            cell_members,
            row_start,
            nbrs,
            advance,
            settings,
            kernel.reach(dmax, dmax),
        )?;
        let list = if layout.spine_list {
            list.with_spines(ux0, uy0, 0.5 * header.alpha, dmax)?
        } else {
            list
        };
        if header.dt == 0.0 {
            header.dt = params.dt;
        }
        let step0 = header.step;
        let l = if header.lx < header.ly {
            header.lx
        } else {
            header.ly
        };
        if l < 2.0 * list.range() {
            return Err(Error::BoxTooSmall {
                length: l,
                need: 2.0 * list.range(),
            });
        }
        Ok(Sim {
            header,
            cols,
            mob_t,
            mob_r,
            sizes,
            vx,
            vy,
            w,
            pair_f,
            pair_f_zero: false,
            saved,
            contact_ij,
            contact_g,
            list,
            kernel,
            flow: HostFlow::simple_shear(params.gdot),
            host: HostRotation::new(alpha),
            dt: params.dt,
            placement: None,
            min_distance_fraction: 0.0,
            overlap_limit: 1.0,
            tolerance: 1e-6,
            dt_max: 10.0 * params.dt,
            time_limit: f64::INFINITY,
            max_step_displacement: params.skin,
            drift: 0.0,
            stage_speed: 0.0,
            turn: 0.0,
            stage_spin: 0.0,
            spin_dt: params.dt,
            spin_step: step0,
            spin_built: false,
            step_dt: params.dt,
            built_in_step: false,
            par: None,
            avx2: false,
            avx512: false,
            split: Split::default(),
            _scheme: PhantomData,
        })
    }

    pub fn header(&self) -> &Header {
        self.header
    }

    pub fn columns(&self) -> Columns<'_> {
        self.cols.view()
    }

    /// Mutable access to the state columns (tests, initial configurations). Invalidates the list.
    pub fn columns_mut(&mut self) -> &mut ColumnsMut<'a> {
        self.list.invalidate();
        &mut self.cols
    }

    pub fn n(&self) -> usize {
        self.header.n as usize
    }

    /// Changes x of one particle by one unit in the last place (the smallest change there is).
    /// A hook for checking that reproducibility checks are not vacuous.
    pub fn perturb_x_ulp(&mut self, particle: usize) {
        if let Some(x) = self.cols.x.get_mut(particle) {
            *x = f64::from_bits(x.to_bits() ^ 1);
        }
        self.list.invalidate();
    }

    /// The 64-bit hash of the full state (header and arena).
    pub fn state_hash(&self) -> u64 {
        state_hash(self.header, self.cols.view())
    }

    /// How many times the neighbour list was built.
    pub fn list_builds(&self) -> u64 {
        self.list.builds()
    }

    /// Entries of the neighbour list as last built (0 before the first build).
    pub fn listed_pairs(&self) -> usize {
        self.list.rows().0[self.n()] as usize
    }

    /// The strain rate gdot of the host flow (simple or pure shear).
    pub fn gdot(&self) -> f64 {
        self.flow.strain_rate()
    }

    pub fn flow(&self) -> HostFlow {
        self.flow
    }

    /// Replaces the host flow (simple shear at the scene's rate is the default). Boundaries exist
    /// for simple shear (G_xy only: Lees-Edwards) and pure shear (G_xx only: the box deforms
    /// with the flow, L_x growing as e^(G_xx t) and L_y shrinking so that the area stays).
    pub fn set_flow(&mut self, flow: HostFlow) -> Result<(), Error> {
        let finite = flow.gxx.is_finite() && flow.gxy.is_finite() && flow.gyx.is_finite();
        if !finite || !flow.has_boundaries() {
            return Err(Error::InvalidParameter {
                name: "velocity gradient",
                value: flow.gyx,
                allowed: "finite, with G_yx = 0 and either G_xx = 0 (simple shear, Lees-Edwards) \
                          or G_xy = 0 (pure shear, a deforming box)",
            });
        }
        self.flow = flow;
        let shear_factor = if flow.gxy != 0.0 { 1.5 } else { 1.0 };
        self.list.set_motion(shear_factor, flow.gxx != 0.0);
        Ok(())
    }

    fn box_at(&self, offset: f64) -> LeesEdwards {
        LeesEdwards::rect(self.header.lx, self.header.ly, offset)
    }

    /// The box `tau` after the current state's time: the Lees-Edwards offset advanced by
    /// G_xy tau, the sides stretched by e^(+-G_xx tau) (pure shear; L_y = area / L_x).
    fn box_after(&self, tau: f64) -> LeesEdwards {
        let offset = advance_offset(self.header.le_offset, self.flow.gxy * tau);
        let (lx, ly) = (self.header.lx, self.header.ly);
        if self.flow.gxx == 0.0 {
            LeesEdwards::rect(lx, ly, offset)
        } else {
            let lx1 = lx * libm::exp(self.flow.gxx * tau);
            LeesEdwards::rect(lx1, (lx * ly) / lx1, offset)
        }
    }

    /// The stability guard's overlap limit: a pair overlapping by more than `limit` (1 - r/d, in
    /// (0, 1]) stops the step with [`Error::Overlap`]. 1 (the default) never fires.
    pub fn set_overlap_limit(&mut self, limit: f64) -> Result<(), Error> {
        if !(limit > 0.0 && limit <= 1.0) {
            return Err(Error::InvalidParameter {
                name: "max_overlap",
                value: limit,
                allowed: "0 < max_overlap <= 1 (1 - r/d)",
            });
        }
        self.min_distance_fraction = 1.0 - limit;
        self.overlap_limit = limit;
        Ok(())
    }

    /// Error control of adaptive schemes: the local error tolerance per step (positions in units
    /// of D_s, angles in radians) and the largest step (default: 1e-6 and 10 times the scene's dt).
    pub fn set_adaptive(&mut self, tolerance: f64, dt_max: f64) -> Result<(), Error> {
        if !(tolerance > 0.0 && tolerance.is_finite()) {
            return Err(Error::InvalidParameter {
                name: "tolerance",
                value: tolerance,
                allowed: "a finite value > 0",
            });
        }
        if !(dt_max > 0.0 && dt_max.is_finite()) {
            return Err(Error::InvalidParameter {
                name: "dt_max",
                value: dt_max,
                allowed: "a finite value > 0",
            });
        }
        self.tolerance = tolerance;
        self.dt_max = dt_max;
        Ok(())
    }

    /// Adaptive schemes never step past this time (so that a run can end, or sample, exactly at a
    /// given time); infinity lifts the limit.
    pub fn set_time_limit(&mut self, time: f64) {
        self.time_limit = time;
    }

    /// How the initial configuration was made, when [`Sim::place_random`] made it.
    pub fn placement(&self) -> Option<Placement> {
        self.placement
    }

    /// Runs every step as code compiled for AVX2 (the same operations in the same order, so the
    /// same bits: only the instructions differ).
    ///
    /// # Safety
    /// The processor must have AVX2 (`is_x86_feature_detected!("avx2")`).
    #[cfg(target_arch = "x86_64")]
    #[allow(unsafe_code)]
    pub unsafe fn use_avx2(&mut self, on: bool) {
        self.avx2 = on;
        self.avx512 &= on;
    }

    /// Runs every step as code compiled for AVX2 ([`Sim::use_avx2`]) whose lane loops (the rods'
    /// pairs, the disks' list entries, the velocities and the per-particle updates) take eight
    /// at a time in AVX-512 instead of four (the same operations on each, so the same bits);
    /// off, the AVX2 copy stays as it was.
    ///
    /// # Safety
    /// The processor must have AVX2, AVX-512F and AVX-512DQ (`is_x86_feature_detected!` of
    /// "avx2", "avx512f" and "avx512dq").
    #[cfg(target_arch = "x86_64")]
    #[allow(unsafe_code)]
    pub unsafe fn use_avx512(&mut self, on: bool) {
        self.avx512 = on;
        self.avx2 |= on;
    }

    /// Whether the kernel has two force loops to choose from (lanes and staged,
    /// [`PairKernel::use_lanes`]).
    pub fn chooses_loop(&self) -> bool {
        K::LANES && K::STAGED
    }

    /// Runs the force loops that only add forces in lanes (true) or staged, for a kernel with
    /// both ([`Sim::chooses_loop`]); the same bits either way, so it can change at any step.
    pub fn use_lanes(&mut self, on: bool) {
        self.kernel.use_lanes(on);
    }

    /// Whether those loops run in lanes now ([`Sim::use_lanes`]).
    pub fn runs_lanes(&self) -> bool {
        K::LANES && self.kernel.in_lanes_now()
    }

    /// Whether the steps run as code compiled for AVX2 ([`Sim::use_avx2`]).
    pub fn runs_avx2(&self) -> bool {
        self.avx2
    }

    /// Whether the lane loops run in AVX-512 ([`Sim::use_avx512`]).
    pub fn runs_avx512(&self) -> bool {
        self.avx512
    }

    /// Splits the force and velocity loops of unobserved evaluations over `exec`'s workers.
    /// Results are the same bits as without it (see [`crate::parallel`]).
    pub fn set_parallel(&mut self, exec: &'a dyn Executor) -> Result<(), Error> {
        let workers = exec.workers();
        if !(1..=parallel::MAX_WORKERS).contains(&workers) {
            return Err(Error::InvalidParameter {
                name: "threads",
                value: workers as f64,
                allowed: "1 to 16",
            });
        }
        self.par = Some(exec);
        Ok(())
    }

    /// Renumbers the particles in spatial order: the same configuration, with neighbours close
    /// in memory, so that the pair loop of a large system reads cached columns. The order is row
    /// by row along y, then along x, on a grid of [`SORT_CELL`] squares fixed by the box alone (not
    /// by any list setting, which must change no bit), ties in the old index order. Rows stay
    /// neighbours under any shear strain. The initial placements end with it.
    pub fn sort_spatially(&mut self) -> Result<(), Error> {
        let n = self.n();
        let (lx, ly) = (self.header.lx, self.header.ly);
        let ncx = ((lx / SORT_CELL) as u64).max(1);
        let ncy = ((ly / SORT_CELL) as u64).max(1);
        // (cell << 32) | index, sorted: keys are distinct, so the unstable sort is deterministic.
        let keys: &mut [u64] = bytemuck::cast_slice_mut(&mut *self.vx);
        let c = &mut self.cols;
        for i in 0..n {
            let (x, y) = (c.x[i] + 0.5 * lx, c.y[i] + 0.5 * ly);
            let ix = ((x / lx * ncx as f64) as u64).min(ncx - 1);
            let iy = ((y / ly * ncy as f64) as u64).min(ncy - 1);
            keys[i] = ((iy * ncx + ix) << 32) | i as u64;
        }
        keys.sort_unstable();
        let tmp = &mut *self.vy;
        for col in [
            &mut *c.x,
            &mut *c.y,
            &mut *c.ux,
            &mut *c.uy,
            &mut *c.angle,
            &mut *c.diameter,
            &mut *self.mob_t,
            &mut *self.mob_r,
        ] {
            for (k, &key) in keys.iter().enumerate() {
                tmp[k] = col[(key & 0xffff_ffff) as usize];
            }
            col.copy_from_slice(tmp);
        }
        self.list.invalidate();
        Ok(())
    }

    /// Relaxes the initial configuration without flow for `steps` steps of length `dt` (smaller
    /// than the run's: a random start overlaps deeply, and a large run step would move
    /// particles by more than the skin), then resets the clock, the strain and the accumulated
    /// angles as the placements do.
    pub fn relax_start(&mut self, steps: u64, dt: f64) -> Result<(), Error> {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(Error::InvalidParameter {
                name: "particles.relax_dt",
                value: dt,
                allowed: "a finite time step > 0",
            });
        }
        let (flow, run_dt) = (self.flow, self.dt);
        self.flow = HostFlow::simple_shear(0.0);
        self.dt = dt;
        let mut result = Ok(());
        for _ in 0..steps {
            if let Err(e) = self.step() {
                result = Err(e);
                break;
            }
        }
        (self.flow, self.dt) = (flow, run_dt);
        self.list.invalidate();
        let h = &mut *self.header;
        (h.step, h.time, h.strain, h.le_offset) = (0, 0.0, 0.0, 0.0);
        self.cols.angle.fill(0.0);
        (self.drift, self.stage_speed, self.turn, self.stage_spin) = (0.0, 0.0, 0.0, 0.0);
        self.spin_step = 0;
        result
    }

    /// Draws random centres (overlaps allowed, as in the paper) and uniform random orientations
    /// from `seed`, re-drawing every particle whose spine crosses a lower-indexed one until none
    /// does (MODEL.md, hazard 1). Where that fails at the target density (long rods, very dense),
    /// the particles are drawn at a lower packing fraction (halved up to four times) and the box
    /// is compressed affinely to the target in small steps with overdamped relaxation in between;
    /// a crossing created on the way is an error. The particles are then numbered in spatial
    /// order ([`Sim::sort_spatially`]).
    pub fn place_random(&mut self, seed: u64) -> Result<Placement, Error> {
        let mut rng = Pcg64::seed_from_u64(seed);
        self.header.seed = seed;
        let target = self.header.lx;
        let aspect = self.header.ly / self.header.lx;
        match self.draw_without_crossings(&mut rng, target, aspect, PATIENCE, CROSSING_FRACTION) {
            Ok(rounds) => {
                let placement = Placement {
                    rounds,
                    drawn_at_fraction: None,
                    relaxation_steps: 0,
                };
                self.sort_spatially()?;
                self.placement = Some(placement);
                return Ok(placement);
            }
            Err(Error::Placement { .. }) => {}
            Err(e) => return Err(e),
        }
        let mut last = Error::Placement {
            crossings: 0,
            rounds: 0,
        };
        let mut fraction = 1.0;
        for _ in 0..4 {
            fraction *= 0.5;
            match self.compressed_placement(&mut rng, fraction) {
                Ok(p) => return Ok(p),
                Err(e @ Error::Placement { .. }) => last = e,
                Err(e) => return Err(e),
            }
        }
        Err(last)
    }

    /// Draws the particles at `fraction` times the target packing fraction (0 < fraction <= 1),
    /// without crossing spines and with spine distances of at least 0.2 d, then compresses the box
    /// affinely to the target with relaxation in between (see [`Sim::place_random`]).
    pub fn place_compressed(&mut self, seed: u64, fraction: f64) -> Result<Placement, Error> {
        if !(fraction > 0.0 && fraction <= 1.0) {
            return Err(Error::InvalidParameter {
                name: "compression fraction",
                value: fraction,
                allowed: "0 < fraction <= 1 (the starting packing fraction relative to the target)",
            });
        }
        let mut rng = Pcg64::seed_from_u64(seed);
        self.header.seed = seed;
        self.compressed_placement(&mut rng, fraction)
    }

    fn compressed_placement(&mut self, rng: &mut Pcg64, fraction: f64) -> Result<Placement, Error> {
        let (target, target_y) = (self.header.lx, self.header.ly);
        let aspect = target_y / target;
        let min_cell = self.list.min_cell();
        let l0 = target / crate::lanes::sqrt(fraction);
        // Cells no smaller than the target box would have: the lent cell capacity holds.
        self.list.set_min_cell(self.list.range() * l0 / target);
        // Spines keep a margin: nearly crossed spines could be pushed through each other by the
        // relaxation.
        let result = self
            .draw_without_crossings(rng, l0, aspect, PATIENCE, COMPRESSION_MARGIN)
            .and_then(|rounds| {
                let steps = self.compress(l0, target, aspect)?;
                Ok(Placement {
                    rounds,
                    drawn_at_fraction: Some(fraction),
                    relaxation_steps: steps,
                })
            });
        self.list.set_min_cell(min_cell);
        self.list.invalidate();
        self.header.lx = target;
        self.header.ly = target_y;
        let placement = result?;
        self.sort_spatially()?;
        self.placement = Some(placement);
        Ok(placement)
    }

    /// Draws every particle in an l x (aspect l) box and re-draws crossing ones until none cross,
    /// giving up when `patience` rounds have not lowered the best count of crossings.
    fn draw_without_crossings(
        &mut self,
        rng: &mut Pcg64,
        l: f64,
        aspect: f64,
        patience: usize,
        margin: f64,
    ) -> Result<usize, Error> {
        let ly = l * aspect;
        self.header.lx = l;
        self.header.ly = ly;
        let n = self.n();
        let draw = |cols: &mut ColumnsMut<'a>, i: usize, rng: &mut Pcg64| {
            cols.x[i] = (init::uniform(rng) - 0.5) * l;
            cols.y[i] = (init::uniform(rng) - 0.5) * ly;
            let (ux, uy) = init::unit_vector(rng);
            cols.ux[i] = ux;
            cols.uy[i] = uy;
            cols.angle[i] = 0.0;
        };
        for i in 0..n {
            draw(&mut self.cols, i, rng);
        }
        let (mut best, mut best_round) = (usize::MAX, 0);
        for round in 0.. {
            let crossings = self.mark_crossings(margin)?;
            if crossings == 0 {
                self.list.invalidate();
                return Ok(round);
            }
            if crossings < best {
                (best, best_round) = (crossings, round);
            } else if round - best_round >= patience {
                return Err(Error::Placement {
                    crossings,
                    rounds: round + 1,
                });
            }
            for i in 0..n {
                if self.vx[i] != 0.0 {
                    draw(&mut self.cols, i, rng);
                }
            }
        }
        unreachable!("the loop over rounds only ends by returning")
    }

    /// Counts pairs whose spines are closer than `margin` d (crossed, for CROSSING_FRACTION) and
    /// flags the higher index of each in vx.
    fn mark_crossings(&mut self, margin: f64) -> Result<usize, Error> {
        let bx = self.box_at(self.header.le_offset);
        let strain = self.header.strain;
        self.list.invalidate();
        let kernel = self.kernel;
        self.list.build(
            &self.cols.view(),
            &bx,
            strain,
            |a, b| kernel.reach(a, b),
            self.par,
        )?;
        self.vx.fill(0.0);
        let mut crossings = 0usize;
        let cols = self.cols.view();
        let (row_start, nbrs) = self.list.rows();
        for i in 0..self.n() {
            let ui = DVec2::new(cols.ux[i], cols.uy[i]);
            for &j in &nbrs[row_start[i] as usize..row_start[i + 1] as usize] {
                let j = j as usize;
                let (dx, dy) = bx.separation(cols.x[i], cols.y[i], cols.x[j], cols.y[j]);
                let uj = DVec2::new(cols.ux[j], cols.uy[j]);
                if let Some(c) = kernel.contact(
                    DVec2::new(dx, dy),
                    ui,
                    uj,
                    cols.diameter[i],
                    cols.diameter[j],
                ) {
                    if c.r <= margin * c.d {
                        self.vx[j] = 1.0;
                        crossings += 1;
                    }
                }
            }
        }
        Ok(crossings)
    }

    /// Shrinks the box from l0 to `target` affinely, relaxing without flow after each shrink
    /// until no overlap exceeds `COMPRESSION_OVERLAP` (at most `RELAX_CAP` steps a stage). Each
    /// shrink moves neighbours by at most 1% of a small diameter relative to each other.
    /// Returns the number of relaxation steps; the clock and the strain are reset afterwards.
    fn compress(&mut self, l0: f64, target: f64, aspect: f64) -> Result<u64, Error> {
        const RELAX_CAP: u64 = 5000;
        const COMPRESSION_OVERLAP: f64 = 0.25;
        let flow = self.flow;
        self.flow = HostFlow::simple_shear(0.0);
        let range = self.list.range();
        let shrink = 0.01 / range;
        let mut l = l0;
        let mut steps = 0;
        let mut result = Ok(());
        'stages: while l > target {
            let next = if l * (1.0 - shrink) > target {
                l * (1.0 - shrink)
            } else {
                target
            };
            let f = next / l;
            for i in 0..self.n() {
                self.cols.x[i] *= f;
                self.cols.y[i] *= f;
            }
            l = next;
            self.header.lx = l;
            self.header.ly = l * aspect;
            self.list.set_min_cell(range * l / target);
            self.list.invalidate();
            for _ in 0..RELAX_CAP {
                let mut stats = ContactStats::default();
                if let Err(e) = self.step_with(&mut stats) {
                    result = Err(e);
                    break 'stages;
                }
                steps += 1;
                if stats.crossings > 0 {
                    result = Err(Error::Placement {
                        crossings: stats.crossings as usize,
                        rounds: 0,
                    });
                    break 'stages;
                }
                if stats.max_overlap < COMPRESSION_OVERLAP {
                    break;
                }
            }
        }
        if result.is_ok() {
            let crossings = self.mark_crossings(CROSSING_FRACTION)?;
            if crossings > 0 {
                result = Err(Error::Placement {
                    crossings,
                    rounds: 0,
                });
            }
        }
        self.flow = flow;
        let h = &mut *self.header;
        (h.step, h.time, h.strain, h.le_offset) = (0, 0.0, 0.0, 0.0);
        self.cols.angle.fill(0.0);
        result.map(|()| steps)
    }

    /// Rebuilds the neighbour list when the positions may have left it incomplete. Kept out of
    /// the force loop's function: inlined there, it changed how the pair loop was compiled and
    /// made Heun steps 1.6x slower.
    #[inline(never)]
    fn update_list(&mut self, bx: &LeesEdwards, strain: f64) -> Result<(), Error> {
        if self.list.by_spines() {
            self.fold_spin();
        }
        let kernel = self.kernel;
        let cols = self.cols.view();
        // The positions of this stage are at most 2 dt (largest stage speed so far in this
        // step) from where the step began (stage positions go back and forth within a step).
        let bound = self.drift + 2.0 * self.step_dt * self.stage_speed;
        // The same for the rotation angles (read by a list by spines).
        let turn = self.turn + 2.0 * self.spin_dt * self.stage_spin;
        let rebuild = match self.list.quick_answer(bx, strain, bound, turn) {
            Some(answer) => answer,
            None => {
                // The exact check, split over the workers (a maximum: the same number).
                let (list, wide) = (&self.list, self.avx512);
                let deviation = |r| list_deviation2(list, wide, &cols, bx, strain, r);
                let m2 = parallel::largest(self.par, cols.x.len(), &deviation);
                let rebuild = self.list.answer(bx, strain, m2);
                if !rebuild {
                    // Later quick answers count from this check, at these (stage) positions.
                    self.list.kept(bx, strain, m2);
                    (self.drift, self.turn) = (0.0, 0.0);
                    (self.built_in_step, self.spin_built) = (true, true);
                }
                rebuild
            }
        };
        if rebuild {
            self.list
                .build(&cols, bx, strain, |a, b| kernel.reach(a, b), self.par)?;
            (self.drift, self.turn) = (0.0, 0.0);
            self.built_in_step = true;
            self.spin_built = true;
        }
        Ok(())
    }

    /// Accounts for the rotations since the last evaluation, for a list by spines. They were
    /// made with that evaluation's angular velocities, still in `w` (nothing else writes it), so
    /// each evaluation's largest |omega| is taken here, at the next one: into the step it
    /// belongs to, whose rotations it bounds the way `drift` bounds displacements (a weighted
    /// mean of stage velocities with positive weights, stages within twice the step of its
    /// start). At the first evaluation of a new step the step before is closed: its rotation is
    /// at most its length times its largest |omega|, twice that from a list built inside it.
    /// The velocities stay in the new step's maximum too (a scheme may reuse its last stage as
    /// the next step's first). Kept out of the step loops (like [`Sim::update_list`]): each line
    /// there changed how the force loop was compiled.
    fn fold_spin(&mut self) {
        let f = self.folded_spin();
        (self.turn, self.stage_spin, self.spin_dt) = (f.turn, f.stage_spin, f.spin_dt);
        if self.spin_step != self.header.step {
            (self.spin_step, self.spin_built) = (self.header.step, false);
        }
    }

    /// What [`Sim::fold_spin`] makes of the rotation bookkeeping, without changing it.
    fn folded_spin(&self) -> FoldedSpin {
        let spin = largest_abs(self.w);
        if self.header.step != self.spin_step {
            let last = if spin > self.stage_spin {
                spin
            } else {
                self.stage_spin
            };
            let f = if self.spin_built { 2.0 } else { 1.0 };
            FoldedSpin {
                turn: self.turn + f * self.spin_dt * last,
                stage_spin: spin,
                spin_dt: self.step_dt,
            }
        } else {
            FoldedSpin {
                turn: self.turn,
                stage_spin: if spin > self.stage_spin {
                    spin
                } else {
                    self.stage_spin
                },
                spin_dt: if self.step_dt > self.spin_dt {
                    self.step_dt
                } else {
                    self.spin_dt
                },
            }
        }
    }

    /// The neighbour list's two views of how far the particles (spine points, for a list by
    /// spines) have moved from their affinely advected places since its build: the bound the
    /// next force evaluation's quick check would use, and the exact largest deviation. The
    /// bound is never below the deviation; `None` while no list is built. (A diagnostic: it
    /// changes nothing.)
    pub fn list_deviation(&self) -> Option<(f64, f64)> {
        if !self.list.is_valid() {
            return None;
        }
        let bx = self.box_at(self.header.le_offset);
        let strain = self.header.strain;
        let bound = self.drift + 2.0 * self.step_dt * self.stage_speed;
        let turn = if self.list.by_spines() {
            let f = self.folded_spin();
            f.turn + 2.0 * f.spin_dt * f.stage_spin
        } else {
            0.0
        };
        let quick = self.list.quick_deviation(&bx, strain, bound, turn);
        let cols = self.cols.view();
        let exact = self
            .list
            .largest_deviation2(&cols, &bx, strain, 0..self.n());
        Some((quick, crate::lanes::sqrt(exact)))
    }

    /// Elastic forces and torques at the current columns, accumulated into vx, vy, w.
    fn accumulate_forces<O: PairObserver>(
        &mut self,
        bx: &LeesEdwards,
        strain: f64,
        obs: &mut O,
    ) -> Result<(), Error> {
        self.forces_then_velocities::<_, false>(bx, strain, obs, false)
            .map(|_| ())
    }

    /// [`Sim::accumulate_forces`]; with `velocities` and no active observer, the loop (serial
    /// or on the parallel workers) also turns each block of rows' forces into velocities as
    /// soon as they are final, and the fastest particle is returned (`None`: the caller
    /// computes the velocities).
    fn forces_then_velocities<O: PairObserver, const AVX2: bool>(
        &mut self,
        bx: &LeesEdwards,
        strain: f64,
        obs: &mut O,
        velocities: bool,
    ) -> Result<Option<Fastest>, Error> {
        let kernel = self.kernel;
        self.update_list(bx, strain)?;
        let n = self.n();
        let (row_start, nbrs) = self.list.rows();
        if let (false, Some(exec)) = (O::ACTIVE, self.par) {
            self.split
                .update(row_start, nbrs, exec.workers(), self.list.builds());
        }
        let pl = PairLoop::<K, AVX2> {
            kernel,
            bx: *bx,
            cols: self.cols.view(),
            row_start,
            nbrs,
            advance: self.list.advance(),
            min_fraction: self.min_distance_fraction,
            wide: AVX2 && self.avx512,
        };
        // Cut to the pair loop's own n (the length of its x column, which it checks each
        // entry's indices against): the compiler then knows the force columns are as long and
        // drops the add's checks (4 instructions per disk pair, cachegrind).
        let m = pl.cols.x.len();
        let (fx, fy, tau) = (&mut self.vx[..m], &mut self.vy[..m], &mut self.w[..m]);
        let (step, limit) = (self.header.step, self.overlap_limit);
        let too_close = |(i, j, overlap)| Error::Overlap {
            step,
            i,
            j,
            overlap,
            limit,
        };
        if let (false, Some(exec)) = (O::ACTIVE, self.par) {
            let vel = velocities!(self);
            let vel = velocities.then_some(&vel);
            return parallel::evaluate(exec, &pl, &self.split, vel, fx, fy, tau)
                .map(|f| vel.map(|_| f))
                .map_err(too_close);
        }
        #[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
        if PairLoop::<K, AVX2>::CENTRAL_IN_LANES
            && !O::ACTIVE
            && velocities
            && self.pair_f.len() == 2 * m
        {
            // The disks' loop below, into force pairs: vx, vy and w are only written, and the
            // velocities set the pairs they read back to zero (no pass of its own clears them).
            let pairs = &mut *self.pair_f;
            if !self.pair_f_zero {
                pairs.fill(0.0);
            }
            // Until every block's velocities have read their pairs.
            self.pair_f_zero = false;
            let vel = velocities!(self);
            let mut out = Fastest::default();
            for rows in parallel::blocks(0..n) {
                pl.add_central_forces(rows.clone(), pairs)
                    .expect("a loop into force pairs where CENTRAL_IN_LANES")
                    .map_err(too_close)?;
                let r = rows.clone();
                out = out.then(vel.apply_block_from_pairs::<K>(
                    r.start,
                    &mut pairs[2 * r.start..2 * r.end],
                    &mut fx[rows],
                    &mut fy[r.clone()],
                    &mut tau[r],
                ));
            }
            self.pair_f_zero = true;
            return Ok(Some(out));
        }
        fx.fill(0.0);
        fy.fill(0.0);
        if K::TORQUES {
            // Without torques the column is only written (with the host rotation) afterwards.
            tau.fill(0.0);
        }
        if !O::ACTIVE && velocities {
            // The velocities of each block of rows as soon as its forces are final (the half
            // list's row i holds only j > i, so no later row adds to particles 0..=i): they
            // are computed while the block's columns are still in the cache, not in a second
            // pass over all of them. Each force receives the same additions in the same order.
            let vel = velocities!(self);
            let mut out = Fastest::default();
            for rows in parallel::blocks(0..n) {
                pl.add_forces(
                    rows.clone(),
                    |_| true,
                    |i, j, c| add_pair::<K>(fx, fy, tau, i, j, c),
                )
                .map_err(too_close)?;
                let r = rows.clone();
                out = out.then(vel.apply_block::<K, AVX2>(
                    r.start,
                    &mut fx[rows],
                    &mut fy[r.clone()],
                    &mut tau[r],
                ));
            }
            return Ok(Some(out));
        }
        let mut add = |i: usize, j: usize, c: &Contact| add_pair::<K>(fx, fy, tau, i, j, c);
        if !O::ACTIVE {
            return pl
                .add_forces(0..n, |_| true, add)
                .map(|()| None)
                .map_err(too_close);
        }
        let (ux, uy, dia) = (pl.cols.ux, pl.cols.uy, pl.cols.diameter);
        pl.for_rows(
            0..n,
            |_| true,
            |i, j, dr, c| {
                add(i, j, c);
                let pair = Pair {
                    i,
                    j,
                    dr,
                    ui: DVec2::new(ux[i], uy[i]),
                    uj: DVec2::new(ux[j], uy[j]),
                    di: dia[i],
                    dj: dia[j],
                };
                obs.contact(&pair, c);
            },
        )
        .map(|()| None)
        .map_err(too_close)
    }

    /// Elastic forces, torques and pair statistics of the current state, without advancing
    /// (for tests and diagnostics): (F_x, F_y, tau) per particle.
    pub fn forces(&mut self) -> Result<Forces<'_>, Error> {
        let bx = self.box_at(self.header.le_offset);
        let mut stats = ContactStats::default();
        self.accumulate_forces(&bx, self.header.strain, &mut stats)?;
        Ok(Forces {
            fx: self.vx,
            fy: self.vy,
            tau: self.w,
            stats,
        })
    }

    /// Elastic forces and torques at the current columns, then the velocities V(q) into vx, vy, w.
    #[allow(unsafe_code)]
    fn evaluate<O: PairObserver, const AVX2: bool>(
        &mut self,
        bx: &LeesEdwards,
        strain: f64,
        obs: &mut O,
    ) -> Result<(), Error> {
        #[cfg(target_arch = "x86_64")]
        if AVX2 {
            // SAFETY: AVX2 instances run only below `advance_avx2`.
            return unsafe { self.evaluate_avx2(bx, strain, obs) };
        }
        self.evaluate_in::<O, false>(bx, strain, obs)
    }

    /// [`Sim::evaluate_in`] compiled for AVX2, for the schemes that evaluate more than once per
    /// step (the compiler does not inline the evaluation into the step there).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[inline(never)]
    #[allow(unsafe_code)]
    unsafe fn evaluate_avx2<O: PairObserver>(
        &mut self,
        bx: &LeesEdwards,
        strain: f64,
        obs: &mut O,
    ) -> Result<(), Error> {
        self.evaluate_in::<O, true>(bx, strain, obs)
    }

    #[inline]
    fn evaluate_in<O: PairObserver, const AVX2: bool>(
        &mut self,
        bx: &LeesEdwards,
        strain: f64,
        obs: &mut O,
    ) -> Result<(), Error> {
        let Fastest {
            particle: fastest,
            speed2,
            check,
        } = match self.forces_then_velocities::<_, AVX2>(bx, strain, obs, true)? {
            Some(f) => f,
            None => {
                let vel = velocities!(self);
                let (fx, fy, tau) = (&mut *self.vx, &mut *self.vy, &mut *self.w);
                vel.apply_block::<K, AVX2>(0, fx, fy, tau)
            }
        };
        if !check.is_finite() {
            return Err(self.non_finite());
        }
        // The stability guard: no stage of a step may move a particle by more than the skin
        // relative to the host flow (a stage moves it by at most dt times this velocity).
        let speed = crate::lanes::sqrt(speed2);
        if speed > self.stage_speed {
            self.stage_speed = speed;
        }
        let displacement = self.dt * speed;
        if displacement > self.max_step_displacement {
            return Err(Error::Unstable {
                step: self.header.step,
                particle: fastest,
                displacement,
                limit: self.max_step_displacement,
            });
        }
        Ok(())
    }

    /// Names the first particle with a non-finite velocity.
    fn non_finite(&self) -> Error {
        let step = self.header.step;
        for i in 0..self.n() {
            for (field, v) in [
                ("x velocity", self.vx[i]),
                ("y velocity", self.vy[i]),
                ("angular velocity", self.w[i]),
            ] {
                if !v.is_finite() {
                    return Error::NonFinite {
                        step,
                        particle: i,
                        field,
                    };
                }
            }
        }
        Error::NonFinite {
            step,
            particle: 0,
            field: "velocity sum (overflow)",
        }
    }

    /// Advances one step.
    pub fn step(&mut self) -> Result<(), Error> {
        self.step_with(&mut NoObserver)
    }

    /// Advances one step, showing every overlapping pair of its first stage (the configuration it
    /// starts from) to `obs`.
    pub fn step_with<O: PairObserver>(&mut self, obs: &mut O) -> Result<(), Error> {
        self.advance_with(obs, &mut FirstStage::default())
    }

    /// Advances one step and returns the sample of the configuration it started from.
    pub fn step_observed(&mut self) -> Result<Sample, Error> {
        self.step_observed_with(&mut NoObserver, None)
    }

    /// [`Sim::step_observed`], also showing the pairs of the sampled configuration to `extra`
    /// and, with `omega`, copying every particle's angular velocity there (in that configuration).
    pub fn step_observed_with<O: PairObserver>(
        &mut self,
        extra: &mut O,
        omega: Option<&mut [f64]>,
    ) -> Result<Sample, Error> {
        let mut stats = ContactStats::default();
        let (nematic, angle_sum, head) = self.pre_sample();
        let mut first = FirstStage { wsum: 0.0, omega };
        self.advance_with(&mut Both(&mut stats, extra), &mut first)?;
        Ok(self.make_sample(head, nematic, angle_sum, first.wsum, stats))
    }

    /// The sample of the current configuration, without advancing (one extra force evaluation).
    pub fn observe(&mut self) -> Result<Sample, Error> {
        let mut stats = ContactStats::default();
        let (nematic, angle_sum, head) = self.pre_sample();
        let bx = self.box_at(self.header.le_offset);
        // Not a step: the displacement guard (dt times the speed) does not apply.
        self.evaluate_unguarded::<_, false>(&bx, self.header.strain, &mut stats)?;
        let mut wsum = 0.0;
        for &w in self.w.iter() {
            wsum += w;
        }
        Ok(self.make_sample(head, nematic, angle_sum, wsum, stats))
    }

    fn pre_sample(&self) -> (Nematic, f64, Header) {
        let cols = self.cols.view();
        let mut angle_sum = 0.0;
        for &a in cols.angle {
            angle_sum += a;
        }
        (Nematic::of(&cols), angle_sum, *self.header)
    }

    fn make_sample(
        &self,
        head: Header,
        nematic: Nematic,
        angle_sum: f64,
        wsum: f64,
        stats: ContactStats,
    ) -> Sample {
        let n = self.n();
        let volume = head.lx * head.ly;
        let mut pressure_tensor = [0.0; 4];
        for k in 0..4 {
            pressure_tensor[k] = stats.virial[k] / volume;
        }
        let gdot = self.gdot();
        Sample {
            step: head.step,
            time: head.time,
            strain: head.strain,
            nematic,
            omega: if gdot > 0.0 {
                -(wsum / n as f64) / gdot
            } else {
                f64::NAN
            },
            angle_sum,
            stats,
            pressure_tensor,
            n,
            volume,
        }
    }

    /// Saves the start of a multi-stage step: x, y, ux, uy and the first-stage velocities into
    /// the first seven saved columns (restored by [`Sim::restore_saved`]).
    fn save_start(&mut self) {
        let [xs, ys, uxs, uys, vx0, vy0, w0, ..] = &mut self.saved;
        let c = &self.cols;
        xs.copy_from_slice(c.x);
        ys.copy_from_slice(c.y);
        uxs.copy_from_slice(c.ux);
        uys.copy_from_slice(c.uy);
        vx0.copy_from_slice(self.vx);
        vy0.copy_from_slice(self.vy);
        w0.copy_from_slice(self.w);
    }

    /// Puts back the configuration saved at the start of a multi-stage step (after a failed stage:
    /// the last good state stays in place).
    fn restore_saved(&mut self) {
        let [xs, ys, uxs, uys, ..] = &self.saved;
        let c = &mut self.cols;
        c.x.copy_from_slice(xs);
        c.y.copy_from_slice(ys);
        c.ux.copy_from_slice(uxs);
        c.uy.copy_from_slice(uys);
        self.list.invalidate();
    }

    /// Stages 2 to 4 of classical RK4 and the update, with k1 in vx, vy, w:
    /// k2 = V(q + dt/2 k1, t + dt/2), k3 = V(q + dt/2 k2, t + dt/2), k4 = V(q + dt k3, t + dt),
    /// q(t + dt) = q + dt/6 (k1 + 2 k2 + 2 k3 + k4). The saved velocity columns accumulate the sum.
    /// Stage positions stay unwrapped (so every stage sees the same images); angles are rotated
    /// from the start of the step, which is exact in 2D where rotations commute.
    fn rk4_stages<const AVX2: bool>(
        &mut self,
        dt: f64,
        strain0: f64,
        dstrain: f64,
        bx1: &LeesEdwards,
    ) -> Result<(), Error> {
        let n = self.n();
        let half = self.box_after(0.5 * dt);
        self.save_start();
        let stages: [(f64, f64, f64, &LeesEdwards); 3] = [
            (0.5 * dt, 2.0, strain0 + 0.5 * dstrain, &half),
            (0.5 * dt, 2.0, strain0 + 0.5 * dstrain, &half),
            (dt, 1.0, strain0 + dstrain, bx1),
        ];
        for (h, weight, strain, bx) in stages {
            {
                let [xs, ys, uxs, uys, ..] = &self.saved;
                let c = &mut self.cols;
                for i in 0..n {
                    c.x[i] = xs[i] + h * self.vx[i];
                    c.y[i] = ys[i] + h * self.vy[i];
                    let (ux, uy) = rotate(uxs[i], uys[i], h * self.w[i]);
                    c.ux[i] = ux;
                    c.uy[i] = uy;
                }
            }
            if let Err(e) = self.evaluate::<_, AVX2>(bx, strain, &mut NoObserver) {
                self.restore_saved();
                return Err(e);
            }
            let [_, _, _, _, ax, ay, aw, ..] = &mut self.saved;
            for i in 0..n {
                ax[i] += weight * self.vx[i];
                ay[i] += weight * self.vy[i];
                aw[i] += weight * self.w[i];
            }
        }
        let sixth = dt / 6.0;
        let [xs, ys, uxs, uys, ax, ay, aw, ..] = &self.saved;
        let c = &mut self.cols;
        for i in 0..n {
            let (x, y) = bx1.wrap(xs[i] + sixth * ax[i], ys[i] + sixth * ay[i]);
            c.x[i] = x;
            c.y[i] = y;
            let (ux, uy) = rotate(uxs[i], uys[i], sixth * aw[i]);
            c.ux[i] = ux;
            c.uy[i] = uy;
            c.angle[i] += sixth * aw[i];
        }
        Ok(())
    }

    /// One accepted Bogacki-Shampine 3(2) step, after as many rejected attempts as the error
    /// control needs. k1 = V(q, t) is computed once (and observed); an attempt with step h computes
    /// k2 = V(q + h/2 k1), k3 = V(q + 3h/4 k2), q' = q + h (2/9 k1 + 1/3 k2 + 4/9 k3), k4 = V(q'),
    /// and the error estimate h (-5/72 k1 + 1/12 k2 + 1/9 k3 - 1/8 k4). An attempt is accepted
    /// when its largest error component (positions in D_s, angles in radians) is within the
    /// tolerance; a stage that trips the stability guard is a rejection. The next step is
    /// h * clamp(0.9 (1/e)^(1/3), 0.2, 5), at most dt_max.
    fn bs23_step<O: PairObserver, const AVX2: bool>(
        &mut self,
        obs: &mut O,
        first: &mut FirstStage<'_>,
    ) -> Result<(), Error> {
        let (strain0, offset0) = (self.header.strain, self.header.le_offset);
        let bx0 = self.box_at(offset0);
        // k1 does not depend on the step: the displacement guard (dt times speed) applies to the
        // attempts, where it rejects a step that is too large and shrinks it.
        self.dt = 0.0;
        self.evaluate::<_, AVX2>(&bx0, strain0, obs)?;
        if O::ACTIVE {
            first.record(self.w);
        }
        self.save_start();
        let mut h = self.header.dt;
        loop {
            let room = self.time_limit - self.header.time;
            let clamped = room > 0.0 && room < h;
            let h_step = if clamped { room } else { h };
            self.dt = h_step;
            self.step_dt = h_step;
            let outcome = self.bs23_attempt::<AVX2>(h_step, strain0);
            let shrink = match outcome {
                Ok(e) if e <= 1.0 => {
                    self.bs23_accept(h_step);
                    let factor = if e > 0.0 {
                        (0.9 / libm::cbrt(e)).clamp(0.2, 5.0)
                    } else {
                        5.0
                    };
                    let next = if clamped { h } else { h_step * factor };
                    self.header.dt = if next < self.dt_max {
                        next
                    } else {
                        self.dt_max
                    };
                    return Ok(());
                }
                Ok(e) => (0.9 / libm::cbrt(e)).clamp(0.2, 1.0),
                Err(Error::Unstable { .. } | Error::NonFinite { .. }) => 0.2,
                Err(other) => {
                    self.restore_saved();
                    return Err(other);
                }
            };
            self.restore_saved();
            self.header.rejected += 1;
            h = h_step * shrink;
            self.header.dt = h;
            if h < 1e-12 * self.dt_max {
                return Err(Error::StepSizeUnderflow {
                    step: self.header.step,
                    dt: h,
                });
            }
        }
    }

    /// Stages 2 to 4 of one attempt; returns the error norm. Leaves q' (unwrapped) in the columns.
    fn bs23_attempt<const AVX2: bool>(&mut self, h: f64, strain0: f64) -> Result<f64, Error> {
        let n = self.n();
        let gdot = self.flow.strain_rate();
        // (stage fraction c, coefficients on k1, k2) for the positions of stages 2 and 3.
        let stages: [(f64, f64, f64); 2] = [(0.5, 0.5, 0.0), (0.75, 0.0, 0.75)];
        for (k, (c, a1, a2)) in stages.into_iter().enumerate() {
            {
                let sv = &self.saved;
                let cols = &mut self.cols;
                for i in 0..n {
                    let (vx, vy, w) = if k == 0 {
                        (sv[4][i], sv[5][i], sv[6][i])
                    } else {
                        (sv[7][i], sv[8][i], sv[9][i])
                    };
                    let a = if k == 0 { a1 } else { a2 };
                    cols.x[i] = sv[0][i] + (a * h) * vx;
                    cols.y[i] = sv[1][i] + (a * h) * vy;
                    let (ux, uy) = rotate(sv[2][i], sv[3][i], (a * h) * w);
                    cols.ux[i] = ux;
                    cols.uy[i] = uy;
                }
            }
            let bx = self.box_after(c * h);
            self.evaluate::<_, AVX2>(&bx, strain0 + gdot * (c * h), &mut NoObserver)?;
            let base = 7 + 3 * k;
            self.saved[base].copy_from_slice(self.vx);
            self.saved[base + 1].copy_from_slice(self.vy);
            self.saved[base + 2].copy_from_slice(self.w);
        }
        // q' = q + h (2/9 k1 + 1/3 k2 + 4/9 k3).
        {
            let sv = &self.saved;
            let cols = &mut self.cols;
            for i in 0..n {
                let vx = (2.0 / 9.0) * sv[4][i] + (1.0 / 3.0) * sv[7][i] + (4.0 / 9.0) * sv[10][i];
                let vy = (2.0 / 9.0) * sv[5][i] + (1.0 / 3.0) * sv[8][i] + (4.0 / 9.0) * sv[11][i];
                let w = (2.0 / 9.0) * sv[6][i] + (1.0 / 3.0) * sv[9][i] + (4.0 / 9.0) * sv[12][i];
                cols.x[i] = sv[0][i] + h * vx;
                cols.y[i] = sv[1][i] + h * vy;
                let (ux, uy) = rotate(sv[2][i], sv[3][i], h * w);
                cols.ux[i] = ux;
                cols.uy[i] = uy;
            }
        }
        let bx1 = self.box_after(h);
        self.evaluate::<_, AVX2>(&bx1, strain0 + gdot * h, &mut NoObserver)?;
        let sv = &self.saved;
        let mut e: f64 = 0.0;
        for i in 0..n {
            let ex = h
                * ((-5.0 / 72.0) * sv[4][i] + (1.0 / 12.0) * sv[7][i] + (1.0 / 9.0) * sv[10][i]
                    - 0.125 * self.vx[i]);
            let ey = h
                * ((-5.0 / 72.0) * sv[5][i] + (1.0 / 12.0) * sv[8][i] + (1.0 / 9.0) * sv[11][i]
                    - 0.125 * self.vy[i]);
            let ew = h
                * ((-5.0 / 72.0) * sv[6][i] + (1.0 / 12.0) * sv[9][i] + (1.0 / 9.0) * sv[12][i]
                    - 0.125 * self.w[i]);
            for v in [ex, ey, ew] {
                let a = v.abs();
                if a > e || a.is_nan() {
                    e = if a.is_nan() { f64::INFINITY } else { a };
                }
            }
        }
        Ok(e / self.tolerance)
    }

    /// Completes an accepted attempt: wraps q', accumulates the angles, advances the clock.
    fn bs23_accept(&mut self, h: f64) {
        let n = self.n();
        let bx1 = self.box_after(h);
        let sv = &self.saved;
        let cols = &mut self.cols;
        for i in 0..n {
            let (x, y) = bx1.wrap(cols.x[i], cols.y[i]);
            cols.x[i] = x;
            cols.y[i] = y;
            let w = (2.0 / 9.0) * sv[6][i] + (1.0 / 3.0) * sv[9][i] + (4.0 / 9.0) * sv[12][i];
            cols.angle[i] += h * w;
        }
        self.advance_clock(h, &bx1);
        self.add_step_drift();
    }

    /// Ends a step of length `dt` whose box at the end is `bx1`: step, time, strain, box.
    fn advance_clock(&mut self, dt: f64, bx1: &LeesEdwards) {
        let rate = self.flow.strain_rate();
        let hd = &mut *self.header;
        hd.step += 1;
        hd.time += dt;
        hd.strain += rate * dt;
        (hd.le_offset, hd.lx, hd.ly) = (bx1.offset, bx1.lx, bx1.ly);
    }

    /// [`Sim::evaluate`] without the step-displacement guard (a configuration that is not a
    /// stage of an explicit step: a sample, or the start of an implicit step).
    fn evaluate_unguarded<O: PairObserver, const AVX2: bool>(
        &mut self,
        bx: &LeesEdwards,
        strain: f64,
        obs: &mut O,
    ) -> Result<(), Error> {
        let dt = self.dt;
        self.dt = 0.0;
        let result = self.evaluate::<_, AVX2>(bx, strain, obs);
        self.dt = dt;
        result
    }

    /// After a step: every particle moved by at most the step length times the largest stage
    /// speed (a weighted mean of stage velocities with positive weights), twice that from a
    /// list built inside the step.
    fn add_step_drift(&mut self) {
        let f = if self.built_in_step { 2.0 } else { 1.0 };
        self.drift += f * self.step_dt * self.stage_speed;
    }

    /// One linearly implicit Euler step (see [`crate::implicit`]): forces and the contacts'
    /// linearisation at q0, the explicit Euler displacement as the first guess, a conjugate-
    /// gradient solve, then the update. The guard checks the solved displacement (less the affine
    /// flow) against the skin; the state is untouched when the step fails.
    fn implicit_step<O: PairObserver, const AVX2: bool>(
        &mut self,
        obs: &mut O,
        first: &mut FirstStage<'_>,
    ) -> Result<(), Error> {
        let dt = self.dt;
        let (strain0, offset0) = (self.header.strain, self.header.le_offset);
        let (bx0, bx1) = (self.box_at(offset0), self.box_after(dt));
        let mut rec = Recorder {
            ij: core::mem::take(&mut self.contact_ij),
            g: core::mem::take(&mut self.contact_g),
            count: 0,
            overflow: 0,
            flow: self.flow,
            dt,
        };
        // The explicit guard (dt times the speed) does not bound an implicit step; the solved
        // displacement is checked below instead.
        let result = self.evaluate_unguarded::<_, AVX2>(&bx0, strain0, &mut Both(obs, &mut rec));
        let (count, overflow) = (rec.count, rec.overflow);
        self.contact_ij = rec.ij;
        self.contact_g = rec.g;
        result?;
        if overflow > 0 {
            return Err(Error::Capacity {
                which: "contact list (implicit integrator)",
                have: count,
                need: count + overflow,
            });
        }
        if O::ACTIVE {
            first.record(self.w);
        }
        let n = self.n();
        let [yx, yy, yt, rx, ry, rt, px, py, pt, ax, ay, at, dx, dy, dtt, ..] = &mut self.saved;
        let c = &mut self.cols;
        for i in 0..n {
            let (hx, hy) = self.flow.velocity(c.x[i], c.y[i]);
            yx[i] = dt * (self.vx[i] - hx);
            yy[i] = dt * (self.vy[i] - hy);
            yt[i] = dt * self.w[i];
        }
        let system = System {
            ij: self.contact_ij,
            g: self.contact_g,
            count,
            mt: self.mob_t,
            mr: self.mob_r,
            dt,
        };
        let mut y = Vec3 {
            x: yx,
            y: yy,
            t: yt,
        };
        let v = |x, y, t| Vec3 { x, y, t };
        let work = [
            v(&mut **rx, &mut **ry, &mut **rt),
            v(&mut **px, &mut **py, &mut **pt),
            v(&mut **ax, &mut **ay, &mut **at),
            v(&mut **dx, &mut **dy, &mut **dtt),
        ];
        system.solve(&mut y, work, self.header.step)?;
        let (mut fastest, mut d2max, mut turn) = (0, 0.0, 0.0);
        for i in 0..n {
            if y.t[i].abs() > turn {
                turn = y.t[i].abs();
            }
            if !(y.x[i].is_finite() && y.y[i].is_finite() && y.t[i].is_finite()) {
                return Err(Error::NonFinite {
                    step: self.header.step,
                    particle: i,
                    field: "implicit displacement",
                });
            }
            let d2 = y.x[i] * y.x[i] + y.y[i] * y.y[i];
            if d2 > d2max {
                (fastest, d2max) = (i, d2);
            }
        }
        let displacement = crate::lanes::sqrt(d2max);
        if displacement > self.max_step_displacement {
            return Err(Error::Unstable {
                step: self.header.step,
                particle: fastest,
                displacement,
                limit: self.max_step_displacement,
            });
        }
        for i in 0..n {
            let (hx, hy) = self.flow.velocity(c.x[i], c.y[i]);
            let (xn, yn) = bx1.wrap(c.x[i] + (dt * hx + y.x[i]), c.y[i] + (dt * hy + y.y[i]));
            c.x[i] = xn;
            c.y[i] = yn;
        }
        for i in 0..n {
            let (ux, uy) = rotate(c.ux[i], c.uy[i], y.t[i]);
            c.ux[i] = ux;
            c.uy[i] = uy;
            c.angle[i] += y.t[i];
        }
        self.advance_clock(dt, &bx1);
        // The only evaluation was at the start: the solved displacement is the whole move.
        self.drift += displacement;
        self.turn += turn;
        Ok(())
    }

    /// One step of the scheme; the first stage is observed by `obs`, and with an active observer
    /// the first-stage angular velocities are recorded in `first`.
    #[allow(unsafe_code)]
    fn advance_with<O: PairObserver>(
        &mut self,
        obs: &mut O,
        first: &mut FirstStage<'_>,
    ) -> Result<(), Error> {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: set only by `use_avx2`, whose caller has checked that the processor has AVX2.
            return unsafe { self.advance_avx2(obs, first) };
        }
        self.advance_in::<O, false>(obs, first)
    }

    /// [`Sim::advance_in`] compiled for AVX2: its own copy of the step's functions (the `AVX2`
    /// instances), which the compiler inlines here as it inlines the others into `advance_with`.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[inline(never)]
    #[allow(unsafe_code)]
    unsafe fn advance_avx2<O: PairObserver>(
        &mut self,
        obs: &mut O,
        first: &mut FirstStage<'_>,
    ) -> Result<(), Error> {
        self.advance_in::<O, true>(obs, first)
    }

    #[inline]
    fn advance_in<O: PairObserver, const AVX2: bool>(
        &mut self,
        obs: &mut O,
        first: &mut FirstStage<'_>,
    ) -> Result<(), Error> {
        (self.stage_speed, self.built_in_step, self.step_dt) = (0.0, false, self.dt);
        if S::ADAPTIVE {
            return self.bs23_step::<_, AVX2>(obs, first);
        }
        if S::IMPLICIT {
            return self.implicit_step::<_, AVX2>(obs, first);
        }
        let dt = self.dt;
        let dstrain = self.flow.strain_rate() * dt;
        let strain0 = self.header.strain;
        let strain1 = strain0 + dstrain;
        let bx0 = self.box_at(self.header.le_offset);
        let bx1 = self.box_after(dt);
        self.evaluate::<_, AVX2>(&bx0, strain0, obs)?;
        if O::ACTIVE {
            first.record(self.w);
        }
        let n = self.n();
        if S::STAGES == 1 {
            let update = EulerMove {
                bx: bx1,
                dt,
                shared: shared_factors::<K>(n, || dt * self.w[0]),
                v: [&*self.vx, &*self.vy, &*self.w],
            };
            parallel::update_in_lanes::<_, AVX2>(self.par, &mut self.cols, &update, self.avx512);
        } else if S::STAGES == 4 {
            self.rk4_stages::<AVX2>(dt, strain0, dstrain, &bx1)?;
        } else {
            // Predictor: q* = q + dt V(q, t), left unwrapped so that V(q*) uses the same image.
            self.save_start();
            {
                let [xs, ys, _, _, vx0, vy0, w0, ..] = &self.saved;
                let predict = HeunPredict {
                    dt,
                    turns: K::TORQUES,
                    start: [&**xs, &**ys],
                    v0: [&**vx0, &**vy0, &**w0],
                };
                parallel::update_in_lanes::<_, AVX2>(
                    self.par,
                    &mut self.cols,
                    &predict,
                    self.avx512,
                );
            }
            if let Err(e) = self.evaluate::<_, AVX2>(&bx1, strain1, &mut NoObserver) {
                self.restore_saved();
                return Err(e);
            }
            // Corrector: q(t + dt) = q + (dt/2)(V(q, t) + V(q*, t + dt)).
            let h = 0.5 * dt;
            let [xs, ys, uxs, uys, vx0, vy0, w0, ..] = &self.saved;
            let correct = HeunCorrect {
                bx: bx1,
                h,
                shared: shared_factors::<K>(n, || h * (w0[0] + self.w[0])),
                start: [&**xs, &**ys, &**uxs, &**uys],
                v0: [&**vx0, &**vy0, &**w0],
                v: [&*self.vx, &*self.vy, &*self.w],
            };
            parallel::update_in_lanes::<_, AVX2>(self.par, &mut self.cols, &correct, self.avx512);
        }
        self.advance_clock(dt, &bx1);
        self.add_step_drift();
        Ok(())
    }
}

/// The largest |x| of `xs` (+0 for none; NaN is never larger). Eight running maxima side by
/// side, so that the comparisons do not wait for each other (a single running maximum was
/// 3% of the alpha = 1 step at N = 1024), then the largest of them: the maximum of values
/// that are all +0 or more, with NaN left out, is one number in whatever order they are met.
fn largest_abs(xs: &[f64]) -> f64 {
    let larger = |m: f64, x: f64| if x.abs() > m { x.abs() } else { m };
    let mut acc = [0.0f64; 8];
    let mut chunks = xs.chunks_exact(8);
    for c in &mut chunks {
        for k in 0..8 {
            acc[k] = larger(acc[k], c[k]);
        }
    }
    let m = acc.iter().fold(0.0, |m, &x| larger(m, x));
    chunks.remainder().iter().fold(m, |m, &x| larger(m, x))
}

/// The rotation factors all n particles share in a stage without torques (disks turn alike,
/// with the host rotation), from the first particle's angle `phi0()`: [`shared_turn`], computed
/// once instead of per particle, which spares each particle its square root and division.
/// `None` with torques (each particle its own) or without particles.
#[inline(always)]
fn shared_factors<K: PairKernel>(n: usize, phi0: impl FnOnce() -> f64) -> Option<(f64, f64)> {
    if K::TORQUES || n == 0 {
        None
    } else {
        Some(shared_turn(phi0()))
    }
}

/// [`NeighbourList::largest_deviation2`], in AVX-512 where `wide` ([`Sim::use_avx512`]).
#[allow(unsafe_code)]
fn list_deviation2(
    list: &NeighbourList<'_>,
    wide: bool,
    cols: &Columns<'_>,
    bx: &LeesEdwards,
    strain: f64,
    range: core::ops::Range<usize>,
) -> f64 {
    #[cfg(all(
        target_arch = "x86_64",
        target_feature = "sse2",
        not(feature = "soft-float")
    ))]
    if wide {
        // SAFETY: `avx512` is set only by `Sim::use_avx512`, whose caller has checked the
        // processor for AVX-512F and DQ.
        return unsafe { list.largest_deviation2_avx512(cols, bx, strain, range) };
    }
    let _ = wide;
    list.largest_deviation2(cols, bx, strain, range)
}

/// Adds the contact of the pair (i, j) to both particles' forces (and torques).
#[inline(always)]
fn add_pair<K: PairKernel>(
    fx: &mut [f64],
    fy: &mut [f64],
    tau: &mut [f64],
    i: usize,
    j: usize,
    c: &Contact,
) {
    // One check for the six accesses: the compiler does not know that the three columns have
    // the same length, and in the staged loop's batch function it reloads them (about 10
    // instructions fewer per touching rod pair, cachegrind).
    let n = fx.len();
    assert!(i < n && j < n && fy.len() == n && tau.len() == n);
    fx[i] += c.force.x;
    fy[i] += c.force.y;
    fx[j] -= c.force.x;
    fy[j] -= c.force.y;
    if K::TORQUES {
        tau[i] += c.torque_i;
        tau[j] += c.torque_j;
    }
}

/// Euler's update: q += dt V(q) for the velocities `v` (vx, vy, omega), the positions wrapped
/// into the box `bx` after the step, the orientations turned and their angles advanced.
struct EulerMove<'v> {
    bx: LeesEdwards,
    dt: f64,
    /// [`shared_factors`] of the step's turn.
    shared: Option<(f64, f64)>,
    v: [&'v [f64]; 3],
}

impl LaneUpdate for EulerMove<'_> {
    #[inline(always)]
    fn chunk<L: Lanes>(&self, c: &mut Chunk<'_>) {
        let (a, dt, [vx, vy, w]) = (c.first, self.dt, self.v);
        let n = c.x.len();
        let (x, y, vx, vy) = (&mut *c.x, &mut c.y[..n], &vx[a..a + n], &vy[a..a + n]);
        let dtl = L::splat(dt);
        let mut k = 0;
        while k + L::N <= n {
            let (px, py) = self.bx.wrap_lanes(
                L::load(&x[k..]) + dtl * L::load(&vx[k..]),
                L::load(&y[k..]) + dtl * L::load(&vy[k..]),
            );
            px.store(&mut x[k..]);
            py.store(&mut y[k..]);
            k += L::N;
        }
        for k in k..n {
            (x[k], y[k]) = self.bx.wrap(x[k] + dt * vx[k], y[k] + dt * vy[k]);
        }
        // Cut to the chunk's length, so the lanes' reads need no check of their own.
        let w = &w[a..a + c.ux.len()];
        rotate_columns::<L, _>(c.ux, c.uy, c.angle, RateTimes { dt, w }, self.shared);
    }
}

/// Heun's predictor: q* = q + dt V(q, t) from the saved start (x, y) and velocities `v0`,
/// left unwrapped so that V(q*) uses the same image. The orientations are still those of the
/// start (saved, not yet changed): they turn in place; the angles wait for the corrector.
/// Without torques nothing reads the predicted orientations (disk forces and the host rotation
/// at beta = 0 do not depend on them) and the corrector turns the saved start's: then they stay.
struct HeunPredict<'v> {
    dt: f64,
    /// Whether the orientations turn ([`PairKernel::TORQUES`]): then each by its own angle, as
    /// [`shared_factors`] are only for kernels without torques.
    turns: bool,
    start: [&'v [f64]; 2],
    v0: [&'v [f64]; 3],
}

impl LaneUpdate for HeunPredict<'_> {
    #[inline(always)]
    fn chunk<L: Lanes>(&self, c: &mut Chunk<'_>) {
        let (a, dt, [xs, ys], [vx0, vy0, w0]) = (c.first, self.dt, self.start, self.v0);
        let n = c.x.len();
        let (y, xs, ys) = (&mut c.y[..n], &xs[a..a + n], &ys[a..a + n]);
        let (vx0, vy0) = (&vx0[a..a + n], &vy0[a..a + n]);
        // A plain loop: the compiler puts it in lanes of the function's instruction set.
        for k in 0..n {
            c.x[k] = xs[k] + dt * vx0[k];
            y[k] = ys[k] + dt * vy0[k];
        }
        if self.turns {
            let w0 = &w0[a..a + c.ux.len()];
            turn_columns::<L, _>(c.ux, c.uy, RateTimes { dt, w: w0 }, None);
        }
    }
}

/// Heun's corrector: q(t + dt) = q + (dt/2)(V(q, t) + V(q*, t + dt)) from the saved start
/// (x, y, ux, uy), the start's velocities `v0` and the predicted point's `v`, the positions
/// wrapped into the box `bx` after the step.
struct HeunCorrect<'v> {
    bx: LeesEdwards,
    /// dt / 2.
    h: f64,
    shared: Option<(f64, f64)>,
    start: [&'v [f64]; 4],
    v0: [&'v [f64]; 3],
    v: [&'v [f64]; 3],
}

impl LaneUpdate for HeunCorrect<'_> {
    #[inline(always)]
    fn chunk<L: Lanes>(&self, c: &mut Chunk<'_>) {
        let (a, h, n) = (c.first, self.h, c.x.len());
        let r = a..a + n;
        let ([xs, ys, uxs, uys], [vx0, vy0, w0], [vx, vy, w]) = (self.start, self.v0, self.v);
        let (x, y) = (&mut *c.x, &mut c.y[..n]);
        let (xs, ys, vx0, vy0) = (
            &xs[r.clone()],
            &ys[r.clone()],
            &vx0[r.clone()],
            &vy0[r.clone()],
        );
        let (vx, vy) = (&vx[r.clone()], &vy[r.clone()]);
        let hl = L::splat(h);
        let mut k = 0;
        while k + L::N <= n {
            let at = |c: &[f64]| L::load(&c[k..]);
            let (px, py) = self.bx.wrap_lanes(
                at(xs) + hl * (at(vx0) + at(vx)),
                at(ys) + hl * (at(vy0) + at(vy)),
            );
            px.store(&mut x[k..]);
            py.store(&mut y[k..]);
            k += L::N;
        }
        for k in k..n {
            (x[k], y[k]) = self
                .bx
                .wrap(xs[k] + h * (vx0[k] + vx[k]), ys[k] + h * (vy0[k] + vy[k]));
        }
        c.ux.copy_from_slice(&uxs[r.clone()]);
        c.uy.copy_from_slice(&uys[r]);
        let (w0, w) = (&w0[a..a + c.ux.len()], &w[a..a + c.ux.len()]);
        let phi = MeanRateTimes { h, w0, w };
        rotate_columns::<L, _>(c.ux, c.uy, c.angle, phi, self.shared);
    }
}

#[cfg(test)]
mod tests {
    use super::{column_stride, largest_abs, MAX_COLUMNS};

    #[test]
    fn the_largest_abs_is_the_running_maximum_of_the_absolute_values() {
        let running = |xs: &[f64]| {
            xs.iter()
                .fold(0.0, |m: f64, &x| if x.abs() > m { x.abs() } else { m })
        };
        let vals = [
            0.5,
            -3.0,
            f64::NAN,
            -0.0,
            2.5,
            1e-300,
            -7.25,
            0.0,
            3.0,
            f64::NAN,
            -1e300,
            4.0,
        ];
        let mut xs = [0.0; 40];
        for len in 0..=xs.len() {
            for shift in 0..vals.len() {
                for (k, x) in xs.iter_mut().enumerate() {
                    *x = vals[(k * 5 + shift) % vals.len()];
                }
                let (a, b) = (largest_abs(&xs[..len]), running(&xs[..len]));
                assert_eq!(a.to_bits(), b.to_bits(), "len {len}, shift {shift}");
            }
        }
        assert_eq!(largest_abs(&[f64::NAN; 9]).to_bits(), 0.0f64.to_bits());
        assert_eq!(largest_abs(&[-0.0; 3]).to_bits(), 0.0f64.to_bits());
    }

    #[test]
    fn scratch_columns_never_start_a_multiple_of_4_kib_apart() {
        // For every N up to 70000 and the powers of two beyond: the stride holds the column
        // plus at least a cache line, stays a whole number of cache lines (so columns keep the
        // alignment of the buffer), and no two of the columns start within a cache line of a
        // multiple of 4 KiB apart.
        let check = |n: usize| {
            let s = column_stride(n);
            assert!(
                s >= n + 8 && s <= n + 32 && s.is_multiple_of(8),
                "N = {n}: stride {s}"
            );
            for k in 1..MAX_COLUMNS {
                let r = (k * s * 8) % 4096;
                assert!(
                    (64..=4096 - 64).contains(&r),
                    "N = {n}: columns {k} apart: {r}"
                );
            }
        };
        (1..70000).for_each(check);
        (17..24).for_each(|p| check(1 << p));
    }
}
