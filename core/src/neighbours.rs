//! Fixed-capacity cell list feeding a sorted half neighbour list with a skin.
//!
//! Cells live in sheared coordinates s = x - offset y, y: the Lees-Edwards box is a plain torus
//! in (s, y), so a 3 x 3 stencil finds every pair once the cells are at least 1.5 times the list
//! range wide along s (|offset| <= 1/2) and the list range high along y. Each particle's row holds
//! the higher-indexed particles within its pair reach plus the skin, in increasing index order:
//! with the pair loop running i upwards this is DESIGN.md's canonical summation order, and because
//! pairs that do not overlap add nothing, the forces do not depend on the skin, the cell size or
//! when the list was built.
//!
//! The list is rebuilt only when it may have become incomplete. Displacements are measured against
//! the host's affine flow: with m the largest non-affine displacement since the build and dg the
//! strain since the build, a pair outside reach + skin at the build can now be inside reach only if
//! 2 m (1 + |dg|) + |dg| reach >= skin (the affine flow shears each pair by dg times its height,
//! and only pairs within reach + 2m in height can come into contact).
//!
//! Next to the rows the list keeps one byte per entry, the step from that entry's row to the next
//! entry's row ([`NeighbourList::advance`]), so the pair loop can walk all entries in one flat
//! loop without a loop per row. The end of a short row of varying length is a branch that is hard
//! to predict once N is large: with a loop per row the disk step cost 18 ns per particle-step at
//! N = 1024 and 28 to 33 from N = 4096 to 262144, with the flat loop 18 and 26 to 29, and 19 to
//! 22 once the disk kernel lost its branch on the overlap (README, Performance).
//!
//! With an executor the rows are built by its workers, each into its share of the pair buffer;
//! the shares are then moved together in order, so the list is the serial one for any number of
//! workers (a share too small for its rows falls back to the serial build).
//!
//! In pure shear the box itself deforms: cells are laid out afresh for the box of each build, and
//! displacements are measured against the affine stretch A = diag(L_x/L_x0, L_y/L_y0) since the
//! build. A pair's separation is then at least s_min |d_0| - 2 m (s_min the smaller stretch), so
//! a pair outside reach + skin at the build can be inside reach only if
//! 2 m + (reach + skin)(1 - s_min) >= skin.
//!
//! Long rods can be listed by the distance of their spines instead ([`NeighbourList::with_spines`]):
//! a row then holds the particles whose spines come within d + skin of its own (d = (D_i + D_j)/2),
//! a third fewer pairs than the centres within (1 + alpha) d + skin at alpha = 1. The same rules
//! hold with the spine points in place of the centres and d_max in place of the reach: m is the
//! largest deviation of a spine point, |r - A r0| + h |u - A u0| for a spine of half-length h,
//! and the orientations u0 of the build are kept for the exact check. Between exact checks the
//! rotations are bounded by the step lengths times the largest angular speeds (`Sim::fold_spin`).
//!
//! The exact check runs when a cheap bound of m (the largest speeds times the step lengths since
//! the build) no longer shows the list complete; a check that keeps the list becomes the new
//! starting point of the bound, so it need not run again at every evaluation until the rebuild.

use core::ops::Range;

use glam::DVec2;
use heapless::Vec as FixedVec;

use crate::error::Error;
#[cfg(all(
    target_arch = "x86_64",
    target_feature = "sse2",
    not(feature = "soft-float")
))]
use crate::lanes::F8;
use crate::lanes::{Lanes, F2};
use crate::lees_edwards::{image, LeesEdwards};
use crate::parallel::{Executor, RowTask, Task, MAX_WORKERS};
use crate::spine_distance::{closest_separation, spine_closest_points};
use crate::state::Columns;

/// Settings of the neighbour list (from the scene). None of them changes any result bit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ListSettings {
    /// Extra range beyond the largest pair reach.
    pub skin: f64,
    /// Smallest cell height; the list range is used when it is larger.
    pub min_cell: f64,
    /// Cell width along s relative to the height: 1 + the largest |offset| (1.5 for simple shear).
    pub shear_factor: f64,
    /// The box deforms (pure shear): the rebuild rule measures against the box's stretch.
    pub deforming: bool,
}

/// The buffers of a neighbour list, lent by the caller.
pub struct NeighbourList<'a> {
    x0: &'a mut [f64],
    y0: &'a mut [f64],
    cell_start: &'a mut [u32],
    cell_members: &'a mut [u32],
    row_start: &'a mut [u32],
    nbrs: &'a mut [u32],
    advance: &'a mut [u8],
    settings: ListSettings,
    /// Largest pair reach (centre distance at which any two particles can touch).
    reach_max: f64,
    /// Rods listed by spine distance ([`NeighbourList::with_spines`]); `None`: by centres.
    spines: Option<Spines<'a>>,
    strain0: f64,
    /// The box at the last build.
    lx0: f64,
    ly0: f64,
    /// The last exact check that kept the list (or the build): the largest deviation it found,
    /// its strain and box. Quick answers bound the deviation from there.
    check_m: f64,
    check_strain: f64,
    check_lx: f64,
    check_ly: f64,
    valid: bool,
    builds: u64,
}

/// What a list by spine distance keeps: the orientations at the build, the half spine length
/// per unit diameter and the largest diameter.
struct Spines<'a> {
    ux0: &'a mut [f64],
    uy0: &'a mut [f64],
    half_alpha: f64,
    d_max: f64,
}

/// Spine distances are compared with d + skin enlarged by this factor, so rounding in the
/// closest points never leaves out a pair within d + skin.
const SPINE_LIST_MARGIN: f64 = 1.0 + 1e-9;

/// The distinct values of c + {-1, 0, 1} modulo n (fewer than three when n < 3).
fn stencil(c: usize, n: usize) -> FixedVec<usize, 3> {
    let mut out = FixedVec::new();
    for off in [n - 1, 0, 1] {
        let v = (c + off) % n;
        if !out.contains(&v) {
            // Capacity 3 holds the at most three distinct values.
            let _ = out.push(v);
        }
    }
    out
}

impl<'a> NeighbourList<'a> {
    /// `cell_start` must hold (max cells + 1), `row_start` n + 1, `cell_members`, `x0`, `y0` n each.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        x0: &'a mut [f64],
        y0: &'a mut [f64],
        cell_start: &'a mut [u32],
        cell_members: &'a mut [u32],
        row_start: &'a mut [u32],
        nbrs: &'a mut [u32],
        advance: &'a mut [u8],
        settings: ListSettings,
        reach_max: f64,
    ) -> Result<Self, Error> {
        let n = x0.len();
        for (which, have, need) in [
            ("neighbour list y0", y0.len(), n),
            ("cell members", cell_members.len(), n),
            ("neighbour row starts", row_start.len(), n + 1),
            ("neighbour row steps", advance.len(), nbrs.len()),
        ] {
            if have != need {
                return Err(Error::BufferLength { which, have, need });
            }
        }
        if cell_start.is_empty() {
            return Err(Error::BufferLength {
                which: "cell starts",
                have: 0,
                need: 2,
            });
        }
        if !(settings.skin > 0.0 && settings.skin.is_finite()) {
            return Err(Error::InvalidParameter {
                name: "skin",
                value: settings.skin,
                allowed: "a finite value > 0",
            });
        }
        if !(settings.min_cell >= 0.0 && settings.min_cell.is_finite()) {
            return Err(Error::InvalidParameter {
                name: "cell_size",
                value: settings.min_cell,
                allowed: "a finite value >= 0 (the list range is used when larger)",
            });
        }
        Ok(NeighbourList {
            x0,
            y0,
            cell_start,
            cell_members,
            row_start,
            nbrs,
            advance,
            settings,
            reach_max,
            spines: None,
            strain0: 0.0,
            lx0: 1.0,
            ly0: 1.0,
            check_m: 0.0,
            check_strain: 0.0,
            check_lx: 1.0,
            check_ly: 1.0,
            valid: false,
            builds: 0,
        })
    }

    /// Lists rods of spine half-length `half_alpha` D by the distance of their spines, not of
    /// their centres: a pair is listed when its spines are closer than d + skin (d = (D_i +
    /// D_j)/2). For long rods that is far fewer pairs than the centres within the reach
    /// (1 + alpha) d + skin (a third fewer at alpha = 1). `ux0`, `uy0` (n each) keep the
    /// orientations of the build; `d_max` is the largest diameter. The forces are the same bits
    /// either way.
    pub fn with_spines(
        mut self,
        ux0: &'a mut [f64],
        uy0: &'a mut [f64],
        half_alpha: f64,
        d_max: f64,
    ) -> Result<Self, Error> {
        let n = self.x0.len();
        for (which, have) in [
            ("neighbour list ux0", ux0.len()),
            ("neighbour list uy0", uy0.len()),
        ] {
            if have != n {
                return Err(Error::BufferLength {
                    which,
                    have,
                    need: n,
                });
            }
        }
        self.spines = Some(Spines {
            ux0,
            uy0,
            half_alpha,
            d_max,
        });
        self.valid = false;
        Ok(self)
    }

    /// Whether pairs are listed by spine distance.
    pub fn by_spines(&self) -> bool {
        self.spines.is_some()
    }

    /// The largest distance at which two listed points can touch (the reach between centres,
    /// the contact distance d between spines), and the longest half spine (0 by centres).
    fn contact_range(&self) -> (f64, f64) {
        match &self.spines {
            Some(sp) => (sp.d_max, sp.half_alpha * sp.d_max),
            None => (self.reach_max, 0.0),
        }
    }

    /// How many times the list has been built.
    pub fn builds(&self) -> u64 {
        self.builds
    }

    /// The list range: largest reach plus skin.
    pub fn range(&self) -> f64 {
        self.reach_max + self.settings.skin
    }

    /// Smallest cell height.
    pub fn min_cell(&self) -> f64 {
        self.settings.min_cell
    }

    /// Changes the smallest cell height (changes no result; used while the box is resized).
    pub fn set_min_cell(&mut self, min_cell: f64) {
        self.settings.min_cell = min_cell;
        self.valid = false;
    }

    /// How the box moves: the cell width factor and whether it deforms (see [`ListSettings`]).
    pub fn set_motion(&mut self, shear_factor: f64, deforming: bool) {
        self.settings.shear_factor = shear_factor;
        self.settings.deforming = deforming;
        self.valid = false;
    }

    /// Forces a rebuild at the next check (after the state was changed from outside).
    pub fn invalidate(&mut self) {
        self.valid = false;
    }

    /// Rows of the half list: particle i's higher-indexed neighbours are
    /// `nbrs[row_start[i]..row_start[i + 1]]`, sorted increasingly.
    pub fn rows(&self) -> (&[u32], &[u32]) {
        (self.row_start, self.nbrs)
    }

    /// The row steps: with entry k in row i, entry k + 1 is in row i + `advance[k]`, or, where
    /// that is [`u8::MAX`], in row i + 255 or a later one (the reader looks the row up).
    pub fn advance(&self) -> &[u8] {
        self.advance
    }

    /// Whether the list must be rebuilt before forces are computed at these positions, when
    /// that is decided without looking at the particles: an invalid list, or a `bound` (an upper
    /// bound of every particle's non-affine displacement since the build, infinity when
    /// unknown) that keeps every unlisted pair apart. `None`: the exact check is needed,
    /// [`NeighbourList::largest_deviation2`] over all particles, then
    /// [`NeighbourList::answer`]. The bound never changes the answer, only its cost.
    ///
    /// `bound` and `turn` count from the last exact check that kept the list
    /// ([`NeighbourList::kept`]) or, without one, from the build. With m_c the deviation that
    /// check found and G the flow's deformation since it (|A - 1| for its deformation A), a
    /// point moves by the affine flow plus at most bound (1 + G), and the flow carries the
    /// check's deviation along: m <= (m_c + bound)(1 + G). By spines, `turn` bounds every
    /// particle's rotation angle: a spine point at distance h <= h_max from the centre adds
    /// h turn, and the flow moves it relative to its reference point by G h: m gains
    /// h_max (turn + G).
    pub fn quick_answer(
        &self,
        bx: &LeesEdwards,
        strain: f64,
        bound: f64,
        turn: f64,
    ) -> Option<bool> {
        if !self.valid {
            return Some(true);
        }
        let dg = (strain - self.strain0).abs();
        let (fx, fy) = (bx.lx / self.lx0, bx.ly / self.ly0);
        let (reach, _) = self.contact_range();
        let m = self.quick_deviation(bx, strain, bound, turn);
        let safe = if self.settings.deforming {
            let smin = if fx < fy { fx } else { fy };
            2.0 * m + (reach + self.settings.skin) * (1.0 - smin) < self.settings.skin
        } else {
            2.0 * m * (1.0 + dg) + dg * reach < self.settings.skin
        };
        if safe {
            Some(false)
        } else {
            None
        }
    }

    /// The largest squared deviation of the particles `range` from their affinely moved
    /// positions at the build. A maximum: split over ranges it gives the same number.
    pub fn largest_deviation2(
        &self,
        cols: &Columns<'_>,
        bx: &LeesEdwards,
        strain: f64,
        range: core::ops::Range<usize>,
    ) -> f64 {
        if let Some(sp) = &self.spines {
            return self.largest_spine_deviation2::<F2>(sp, cols, bx, strain, range);
        }
        let (x0, y0) = (&self.x0[range.clone()], &self.y0[range.clone()]);
        let (x, y) = (&cols.x[range.clone()], &cols.y[range]);
        let mut m2: f64 = 0.0;
        if self.settings.deforming {
            let (fx, fy) = (bx.lx / self.lx0, bx.ly / self.ly0);
            for i in 0..x.len() {
                let (dx, dy) = bx.separation(x0[i] * fx, y0[i] * fy, x[i], y[i]);
                let d2 = dx * dx + dy * dy;
                if d2 > m2 {
                    m2 = d2;
                }
            }
            return m2;
        }
        let dg = strain - self.strain0;
        for i in 0..x.len() {
            let (mut dx, dy) = bx.separation(x0[i] + dg * y0[i], y0[i], x[i], y[i]);
            // The affinely advected reference point may sit outside the box: reduce once more.
            if dx > bx.half_lx {
                dx -= bx.lx;
            } else if dx < -bx.half_lx {
                dx += bx.lx;
            }
            let d2 = dx * dx + dy * dy;
            if d2 > m2 {
                m2 = d2;
            }
        }
        m2
    }

    /// [`NeighbourList::largest_deviation2`] with a list by spines in eight lanes of AVX-512
    /// (`F8`) instead of two: the same number (each lane the scalar form's bits, and their
    /// maximum). At N = 65536 with rods at alpha = 1 the check in two lanes took 3.8% of a run
    /// (README, Performance).
    ///
    /// Not on x86_64 targets without SSE2 (x86_64-unknown-none, whose floats are soft): a
    /// function that is not generic is compiled in this crate, and LLVM cannot compile AVX-512
    /// code for such a target.
    ///
    /// # Safety
    /// The processor has AVX-512F and DQ.
    #[cfg(all(
        target_arch = "x86_64",
        target_feature = "sse2",
        not(feature = "soft-float")
    ))]
    #[target_feature(enable = "avx2,avx512f,avx512dq")]
    #[allow(unsafe_code)]
    pub(crate) unsafe fn largest_deviation2_avx512(
        &self,
        cols: &Columns<'_>,
        bx: &LeesEdwards,
        strain: f64,
        range: core::ops::Range<usize>,
    ) -> f64 {
        match &self.spines {
            Some(sp) => self.largest_spine_deviation2::<F8>(sp, cols, bx, strain, range),
            None => self.largest_deviation2(cols, bx, strain, range),
        }
    }

    /// [`NeighbourList::largest_deviation2`] by spines: the largest deviation of a spine point
    /// from its affinely moved place, |r - A r0| + h |u - A u0| for the spine's half-length h
    /// (a point s u moves by the centre's deviation plus s (u - A u0)).
    ///
    /// [`Lanes::N`] particles at a time in lanes (two in [`F2`], eight in the AVX-512 twin: the
    /// two square roots of each particle are the check's cost, and at N = 262144 with rods at
    /// alpha = 1 the check took 4% of the step, perf), the last ones alone; each lane has the scalar form's bits (the same operations, the
    /// images chosen by masks as in [`LeesEdwards::separation_lanes`]), and a maximum of the
    /// same numbers is the same number whatever their order.
    #[inline(always)]
    fn largest_spine_deviation2<L: Lanes>(
        &self,
        sp: &Spines<'_>,
        cols: &Columns<'_>,
        bx: &LeesEdwards,
        strain: f64,
        range: core::ops::Range<usize>,
    ) -> f64 {
        let r = range.clone();
        let (x0, y0, ux0, uy0) = (
            &self.x0[r.clone()],
            &self.y0[r.clone()],
            &sp.ux0[r.clone()],
            &sp.uy0[r.clone()],
        );
        let (x, y, ux, uy, dia) = (
            &cols.x[r.clone()],
            &cols.y[r.clone()],
            &cols.ux[r.clone()],
            &cols.uy[r.clone()],
            &cols.diameter[range],
        );
        let n = x.len();
        let (x0, y0, ux0, uy0) = (&x0[..n], &y0[..n], &ux0[..n], &uy0[..n]);
        let (y, ux, uy, dia) = (&y[..n], &ux[..n], &uy[..n], &dia[..n]);
        let (fx, fy) = (bx.lx / self.lx0, bx.ly / self.ly0);
        let dg = strain - self.strain0;
        let deforming = self.settings.deforming;
        let h = sp.half_alpha;
        let mut most = L::splat(0.0);
        let mut k = 0;
        while k + L::N <= n {
            let at = |c: &[f64]| L::load(&c[k..]);
            let (dx, dy, ax, ay) = if deforming {
                let (fxl, fyl) = (L::splat(fx), L::splat(fy));
                let (dx, dy) = bx.separation_lanes(at(x0) * fxl, at(y0) * fyl, at(x), at(y));
                (dx, dy, fxl * at(ux0), fyl * at(uy0))
            } else {
                let dgl = L::splat(dg);
                let (dx, dy) = bx.separation_lanes(at(x0) + dgl * at(y0), at(y0), at(x), at(y));
                // The affinely advected reference point may sit outside the box: reduce once
                // more.
                let (right, left) = (dx.gt(L::splat(bx.half_lx)), dx.lt(L::splat(-bx.half_lx)));
                let dx = dx - image::<L>(right, left, bx.lx);
                (dx, dy, at(ux0) + dgl * at(uy0), at(uy0))
            };
            let (ex, ey) = (at(ux) - ax, at(uy) - ay);
            let m = (dx * dx + dy * dy).sqrt() + L::splat(h) * at(dia) * (ex * ex + ey * ey).sqrt();
            most = L::select(m.gt(most), m, most);
            k += L::N;
        }
        let mut m_all: f64 = 0.0;
        for l in 0..L::N {
            if most.lane(l) > m_all {
                m_all = most.lane(l);
            }
        }
        for i in k..n {
            let m = self.spine_deviation(
                bx,
                fx,
                fy,
                dg,
                h,
                (x0[i], y0[i], ux0[i], uy0[i]),
                (x[i], y[i], ux[i], uy[i]),
                dia[i],
            );
            if m > m_all {
                m_all = m;
            }
        }
        m_all * m_all
    }

    /// One particle's |r - A r0| + h d |u - A u0| ([`NeighbourList::largest_spine_deviation2`])
    /// from its build's (x0, y0, ux0, uy0) and its (x, y, ux, uy), diameter d.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn spine_deviation(
        &self,
        bx: &LeesEdwards,
        fx: f64,
        fy: f64,
        dg: f64,
        h: f64,
        (x0, y0, ux0, uy0): (f64, f64, f64, f64),
        (x, y, ux, uy): (f64, f64, f64, f64),
        d: f64,
    ) -> f64 {
        let (dx, dy, ax, ay) = if self.settings.deforming {
            let (dx, dy) = bx.separation(x0 * fx, y0 * fy, x, y);
            (dx, dy, fx * ux0, fy * uy0)
        } else {
            let (mut dx, dy) = bx.separation(x0 + dg * y0, y0, x, y);
            // The affinely advected reference point may sit outside the box: reduce once more.
            if dx > bx.half_lx {
                dx -= bx.lx;
            } else if dx < -bx.half_lx {
                dx += bx.lx;
            }
            (dx, dy, ux0 + dg * uy0, uy0)
        };
        let (ex, ey) = (ux - ax, uy - ay);
        crate::lanes::sqrt(dx * dx + dy * dy) + h * d * crate::lanes::sqrt(ex * ex + ey * ey)
    }

    /// The bound of the largest deviation that [`NeighbourList::quick_answer`] uses.
    pub fn quick_deviation(&self, bx: &LeesEdwards, strain: f64, bound: f64, turn: f64) -> f64 {
        let gradient = (strain - self.check_strain).abs()
            + (bx.lx / self.check_lx - 1.0).abs()
            + (bx.ly / self.check_ly - 1.0).abs();
        let (_, h_max) = self.contact_range();
        (self.check_m + bound) * (1.0 + gradient) + h_max * (turn + gradient)
    }

    /// Whether the list has been built for the current particles (no invalidation since).
    pub fn is_valid(&self) -> bool {
        self.valid
    }

    /// Records an exact check that kept the list (its largest squared deviation `m2`): the
    /// caller's `bound` and `turn` of [`NeighbourList::quick_answer`] then count from here.
    pub fn kept(&mut self, bx: &LeesEdwards, strain: f64, m2: f64) {
        self.check_m = crate::lanes::sqrt(m2);
        self.check_strain = strain;
        (self.check_lx, self.check_ly) = (bx.lx, bx.ly);
    }

    /// The exact check's answer from the largest squared deviation of all particles.
    pub fn answer(&self, bx: &LeesEdwards, strain: f64, m2: f64) -> bool {
        let m = crate::lanes::sqrt(m2);
        let skin = self.settings.skin;
        let (reach, _) = self.contact_range();
        // The comparisons are false for NaN displacements; those are caught by the stability
        // check.
        if self.settings.deforming {
            let (fx, fy) = (bx.lx / self.lx0, bx.ly / self.ly0);
            let smin = if fx < fy { fx } else { fy };
            2.0 * m + (reach + skin) * (1.0 - smin) >= skin
        } else {
            let dg = (strain - self.strain0).abs();
            2.0 * m * (1.0 + dg) + dg * reach >= skin
        }
    }

    /// Sorts the particles into cells (counting sort, members in increasing index within each
    /// cell): fills the cell starts and members, leaves each
    /// particle's cell in `row_start`, and returns (cells along s, cells along y).
    fn bin(&mut self, cols: &Columns<'_>, bx: &LeesEdwards) -> Result<(usize, usize), Error> {
        let n = cols.x.len();
        let (lx, ly) = (bx.lx, bx.ly);
        let range = self.range();
        if bx.min_side() < 2.0 * range {
            return Err(Error::BoxTooSmall {
                length: bx.min_side(),
                need: 2.0 * range,
            });
        }
        let height = if self.settings.min_cell > range {
            self.settings.min_cell
        } else {
            range
        };
        let ncy = ((ly / height) as usize).max(1);
        let ncs = ((lx / (self.settings.shear_factor * height)) as usize).max(1);
        let ncells = ncs * ncy;
        if self.cell_start.len() < ncells + 1 {
            return Err(Error::Capacity {
                which: "cell list (cells)",
                have: self.cell_start.len() - 1,
                need: ncells,
            });
        }
        let (sy, ss) = (ncy as f64 / ly, ncs as f64 / lx);
        let cell_of = |x: f64, y: f64| -> usize {
            let mut yc = y + bx.half_ly;
            if yc < 0.0 {
                yc += ly;
            } else if yc >= ly {
                yc -= ly;
            }
            let s = x - bx.offset * y + bx.half_lx;
            let sc = s - lx * libm::floor(s / lx);
            let iy = ((yc * sy) as usize).min(ncy - 1);
            let is = ((sc * ss) as usize).min(ncs - 1);
            iy * ncs + is
        };
        // row_start temporarily holds each particle's cell.
        let starts = &mut self.cell_start[..ncells + 1];
        starts.fill(0);
        for i in 0..n {
            let c = cell_of(cols.x[i], cols.y[i]);
            self.row_start[i] = c as u32;
            starts[c + 1] += 1;
        }
        for c in 0..ncells {
            starts[c + 1] += starts[c];
        }
        for i in 0..n {
            let c = self.row_start[i] as usize;
            self.cell_members[starts[c] as usize] = i as u32;
            starts[c] += 1;
        }
        for c in (1..=ncells).rev() {
            starts[c] = starts[c - 1];
        }
        starts[0] = 0;
        Ok((ncs, ncy))
    }

    /// Builds the cell list and the half neighbour list for the positions in `cols`; with an
    /// executor, the rows are built by its workers (the same list for any number of workers).
    pub fn build<F: Fn(f64, f64) -> f64 + Sync>(
        &mut self,
        cols: &Columns<'_>,
        bx: &LeesEdwards,
        strain: f64,
        reach: F,
        exec: Option<&dyn Executor>,
    ) -> Result<(), Error> {
        self.valid = false;
        let n = cols.x.len();
        let (lx, ly) = (bx.lx, bx.ly);
        let (ncs, ncy) = self.bin(cols, bx)?;
        let skin = self.settings.skin;
        let half_alpha = self.spines.as_ref().map(|sp| sp.half_alpha);
        let shape = GridShape {
            ncs,
            ncy,
            skin,
            half_alpha,
        };
        let grid = Grid::of(self.cell_start, self.cell_members, shape);
        let cap = self.nbrs.len();
        let workers = exec.map_or(1, |e| e.workers().clamp(1, MAX_WORKERS));
        // Worker w builds rows a..b into its share of the pair buffer, proportional to its share
        // of the particles; the shares are then moved together in order. One worker, or a share
        // that overflows, is the serial build (the same list, or its capacity error).
        let mut count = 0;
        let mut done = false;
        if let Some(exec) = exec.filter(|_| workers > 1 && n >= MIN_PARALLEL_BUILD) {
            let mut tasks: FixedVec<Task<'_>, MAX_WORKERS> = FixedVec::new();
            let (mut rows_rest, mut pairs_rest) = (&mut self.row_start[..n], &mut *self.nbrs);
            for w in 0..workers {
                let (a, b) = (n * w / workers, n * (w + 1) / workers);
                let share = cap * (w + 1) / workers - cap * w / workers;
                let (r, r1) = core::mem::take(&mut rows_rest).split_at_mut(b - a);
                let (q, q1) = core::mem::take(&mut pairs_rest).split_at_mut(share);
                (rows_rest, pairs_rest) = (r1, q1);
                // Capacity MAX_WORKERS holds the at most MAX_WORKERS tasks.
                let _ = tasks.push(Task::Rows(RowTask {
                    rows: a..b,
                    row_start: r,
                    pairs: q,
                    count: 0,
                }));
            }
            exec.run(&mut tasks, &|t| {
                if let Task::Rows(t) = t {
                    t.count = grid.rows(cols, bx, &reach, t.rows.clone(), t.row_start, t.pairs);
                }
            });
            let mut shares: FixedVec<(usize, usize, usize), MAX_WORKERS> = FixedVec::new();
            let mut fits = true;
            for (w, t) in tasks.iter().enumerate() {
                if let Task::Rows(t) = t {
                    fits &= t.count <= t.pairs.len();
                    let _ = shares.push((t.rows.start, cap * w / workers, t.count));
                }
            }
            drop(tasks);
            if fits {
                for (k, &(a, from, len)) in shares.iter().enumerate() {
                    let b = shares.get(k + 1).map_or(n, |s| s.0);
                    self.nbrs.copy_within(from..from + len, count);
                    for r in &mut self.row_start[a..b] {
                        *r += count as u32;
                    }
                    count += len;
                }
                done = true;
            } else {
                // The failed shares overwrote the cells kept in row_start: bin again.
                self.bin(cols, bx)?;
            }
        }
        if !done {
            let grid = Grid::of(self.cell_start, self.cell_members, shape);
            count = grid.rows(cols, bx, &reach, 0..n, &mut self.row_start[..n], self.nbrs);
        }
        self.row_start[n] = count as u32;
        if count > cap {
            return Err(Error::Capacity {
                which: "neighbour list (pairs)",
                have: cap,
                need: count,
            });
        }
        fill_advance(&self.row_start[..=n], self.advance);
        self.x0.copy_from_slice(cols.x);
        self.y0.copy_from_slice(cols.y);
        if let Some(sp) = &mut self.spines {
            sp.ux0.copy_from_slice(cols.ux);
            sp.uy0.copy_from_slice(cols.uy);
        }
        self.strain0 = strain;
        (self.lx0, self.ly0) = (lx, ly);
        (self.check_m, self.check_strain) = (0.0, strain);
        (self.check_lx, self.check_ly) = (lx, ly);
        self.valid = true;
        self.builds += 1;
        Ok(())
    }
}

/// Writes the row steps of the entries of `row_start`'s rows (see [`NeighbourList::advance`]);
/// the last entry's step is 0.
pub fn fill_advance(row_start: &[u32], advance: &mut [u8]) {
    let n = row_start.len() - 1;
    // The last entry of the latest non-empty row, and that row.
    let mut last: Option<(usize, usize)> = None;
    for i in 0..n {
        let (a, b) = (row_start[i] as usize, row_start[i + 1] as usize);
        if a == b {
            continue;
        }
        advance[a..b - 1].fill(0);
        if let Some((k, row)) = last {
            advance[k] = (i - row).min(u8::MAX as usize) as u8;
        }
        last = Some((b - 1, i));
    }
    if let Some((k, _)) = last {
        advance[k] = 0;
    }
}

/// Fewest particles for which the rows are built by several workers.
const MIN_PARALLEL_BUILD: usize = 1024;

/// The binned cells, read by every worker of a build.
struct Grid<'g> {
    ncs: usize,
    ncy: usize,
    starts: &'g [u32],
    members: &'g [u32],
    skin: f64,
    /// By spines: the half spine length per unit diameter.
    half_alpha: Option<f64>,
}

/// The cell layout of a build and what its rows compare with.
#[derive(Clone, Copy)]
struct GridShape {
    ncs: usize,
    ncy: usize,
    skin: f64,
    half_alpha: Option<f64>,
}

impl<'g> Grid<'g> {
    fn of(starts: &'g [u32], members: &'g [u32], shape: GridShape) -> Self {
        let GridShape {
            ncs,
            ncy,
            skin,
            half_alpha,
        } = shape;
        Grid {
            ncs,
            ncy,
            starts: &starts[..ncs * ncy + 1],
            members,
            skin,
            half_alpha,
        }
    }

    /// By spines: whether the spines of i and j (centre separation `dr`) are closer than
    /// d + skin (with a margin for rounding).
    fn spines_closer(
        &self,
        half_alpha: f64,
        cols: &Columns<'_>,
        i: usize,
        j: usize,
        dr: DVec2,
    ) -> bool {
        let (di, dj) = (cols.diameter[i], cols.diameter[j]);
        let (ui, uj) = (
            DVec2::new(cols.ux[i], cols.uy[i]),
            DVec2::new(cols.ux[j], cols.uy[j]),
        );
        let c = spine_closest_points(dr, ui, half_alpha * di, uj, half_alpha * dj);
        let w = closest_separation(dr, ui, uj, c);
        let limit = (0.5 * (di + dj) + self.skin) * SPINE_LIST_MARGIN;
        w.dot(w) < limit * limit
    }

    /// Builds rows `rows` into `pairs` from its start: `row_start[k]` holds the cell of particle
    /// rows.start + k on entry and the offset of its row in `pairs` on return. Returns the
    /// number of entries; past the length of `pairs` they are counted, not written.
    fn rows<F: Fn(f64, f64) -> f64>(
        &self,
        cols: &Columns<'_>,
        bx: &LeesEdwards,
        reach: &F,
        rows: Range<usize>,
        row_start: &mut [u32],
        pairs: &mut [u32],
    ) -> usize {
        match self.half_alpha {
            None => self.rows_by::<false, F>(cols, bx, reach, rows, row_start, pairs, 0.0),
            Some(h) => self.rows_by::<true, F>(cols, bx, reach, rows, row_start, pairs, h),
        }
    }

    /// [`Grid::rows`] by centres, or (`SPINES`, with the half spine length per unit diameter
    /// `half_alpha`) by spines. By centres an entry is written wherever the count stands and
    /// the count grows by whether the pair is within reach: no branch on that test, whose
    /// outcome the predictor cannot learn in a run. Criterion's neighbour_rebuild at N = 16384
    /// took 11% less time than with the branch (and a call of the spines' test in it), at
    /// N = 1024 8% more, where the bench builds the same list again and again and the branch
    /// predictor learns its outcomes; the disk rows of `shearsim bench` at N = 65536, where the
    /// list is rebuilt about every 300 steps, went from 7.8-8.1 to 7.5-7.7 ns per particle-step
    /// (README, Performance). By spines the closest points are computed only for the pairs
    /// within reach.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn rows_by<const SPINES: bool, F: Fn(f64, f64) -> f64>(
        &self,
        cols: &Columns<'_>,
        bx: &LeesEdwards,
        reach: &F,
        rows: Range<usize>,
        row_start: &mut [u32],
        pairs: &mut [u32],
        half_alpha: f64,
    ) -> usize {
        let (ncs, ncy) = (self.ncs, self.ncy);
        let cap = pairs.len();
        let mut count = 0usize;
        let n = cols.x.len();
        let (x, y, dia) = (&cols.x[..n], &cols.y[..n], &cols.diameter[..n]);
        for (k, i) in rows.enumerate() {
            let c = row_start[k] as usize;
            row_start[k] = count as u32;
            let row_begin = count;
            let (ci_y, ci_s) = (c / ncs, c % ncs);
            let (xi, yi, di) = (x[i], y[i], dia[i]);
            for cy in stencil(ci_y, ncy) {
                for cs in stencil(ci_s, ncs) {
                    let cell = cy * ncs + cs;
                    let (a, b) = (self.starts[cell] as usize, self.starts[cell + 1] as usize);
                    let members = &self.members[a..b];
                    for &j in members {
                        let j = j as usize;
                        if j <= i {
                            continue;
                        }
                        let (dx, dy) = bx.separation(xi, yi, x[j], y[j]);
                        let r = reach(di, dia[j]) + self.skin;
                        let near = dx * dx + dy * dy < r * r;
                        if SPINES {
                            if near
                                && self.spines_closer(half_alpha, cols, i, j, DVec2::new(dx, dy))
                            {
                                if count < cap {
                                    pairs[count] = j as u32;
                                }
                                count += 1;
                            }
                        } else {
                            // Past the capacity the last place takes every entry: the count
                            // then says the list does not fit, and nothing of it is used.
                            if let Some(last) = cap.checked_sub(1) {
                                pairs[count.min(last)] = j as u32;
                            }
                            count += near as usize;
                        }
                    }
                }
            }
            if count <= cap {
                insertion_sort(&mut pairs[row_begin..count]);
            }
        }
        count
    }
}

/// Rows are short (a few to a few tens of entries): insertion sort is fast and allocation-free.
fn insertion_sort(v: &mut [u32]) {
    for k in 1..v.len() {
        let x = v[k];
        let mut m = k;
        while m > 0 && v[m - 1] > x {
            v[m] = v[m - 1];
            m -= 1;
        }
        v[m] = x;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::uniform;

    #[test]
    fn stencil_is_distinct_for_small_grids() {
        assert_eq!(stencil(0, 1).as_slice(), &[0]);
        assert_eq!(stencil(1, 2).len(), 2);
        assert_eq!(stencil(0, 5).as_slice(), &[4, 0, 1]);
    }

    const N: usize = 3000;
    const CAP: usize = 8 * N;

    /// The rows and pairs of a built list, and its number of pairs.
    type Built = ([u32; N + 1], [u32; CAP], usize);

    /// Builds the list of N random disks (diameters 1 and 1.4, packing about 0.8, in a box
    /// sheared by offset 0.3) with `cap` pair slots, on `workers` serial workers.
    fn built(cap: usize, workers: usize) -> Result<Built, Error> {
        use crate::parallel::Serial;
        use crate::state::ColumnsMut;
        let n = N;
        let l = crate::lanes::sqrt(n as f64 * 0.25 * core::f64::consts::PI * 1.48 / 0.8);
        let mut arena = [0.0; 6 * N];
        let cols = ColumnsMut::split(&mut arena, n).unwrap();
        let mut next = uniform(7);
        for i in 0..n {
            // In index order along y, as the spatial sort leaves them.
            cols.y[i] = (i as f64 + next()) / n as f64 * l - 0.5 * l;
            cols.x[i] = (next() - 0.5) * l;
            cols.diameter[i] = if i % 2 == 0 { 1.0 } else { 1.4 };
        }
        let bx = LeesEdwards::new(l, 0.3);
        let (mut x0, mut y0, mut members) = ([0.0; N], [0.0; N], [0u32; N]);
        let (mut cells, mut row_start, mut nbrs) = ([0u32; 4096], [0u32; N + 1], [0u32; CAP]);
        let mut advance = [0u8; CAP];
        let settings = ListSettings {
            skin: 0.3,
            min_cell: 0.0,
            shear_factor: 1.5,
            deforming: false,
        };
        let mut list = NeighbourList::new(
            &mut x0,
            &mut y0,
            &mut cells,
            &mut members,
            &mut row_start,
            &mut nbrs[..cap],
            &mut advance[..cap],
            settings,
            1.4,
        )?;
        let view = cols.view();
        list.build(
            &view,
            &bx,
            0.0,
            |a, b| 0.5 * (a + b),
            Some(&Serial(workers)),
        )?;
        let len = row_start[n] as usize;
        // Slots past the list are not part of it.
        nbrs[len..].fill(0);
        Ok((row_start, nbrs, len))
    }

    #[test]
    fn every_split_of_a_build_gives_the_serial_list() {
        let serial = built(CAP, 1).unwrap();
        let len = serial.2;
        // About three pairs per particle: a list that is neither empty nor trivially equal.
        assert!(len > 2 * N && len < 6 * N, "{len} pairs");
        for w in 2..=MAX_WORKERS {
            assert!(built(CAP, w).unwrap() == serial, "{w} workers");
        }
        // Room for the whole list but not for every worker's share: the serial build takes over.
        assert!(built(len + 3, 4).unwrap() == serial);
        // Too little room in total: the serial build's error, naming the pairs needed.
        match built(len - 1, 4) {
            Err(Error::Capacity { have, need, .. }) => assert_eq!((have, need), (len - 1, len)),
            other => panic!("expected a capacity error, got {:?}", other.map(|b| b.2)),
        }
    }

    const M: usize = 600;
    const ALPHA: f64 = 1.0;

    /// M rods of alpha 1, diameters 1 and 1.4, at a packing fraction of about 0.7 with random
    /// centres and orientations; returns the box side.
    fn random_rods(arena: &mut [f64; 6 * M]) -> f64 {
        use crate::state::ColumnsMut;
        let area = M as f64 * (0.25 * core::f64::consts::PI + ALPHA) * 1.48;
        let l = crate::lanes::sqrt(area / 0.7);
        let cols = ColumnsMut::split(arena, M).unwrap();
        let mut next = uniform(11);
        for i in 0..M {
            cols.y[i] = (i as f64 + next()) / M as f64 * l - 0.5 * l;
            cols.x[i] = (next() - 0.5) * l;
            let th = core::f64::consts::PI * next();
            (cols.ux[i], cols.uy[i]) = (libm::cos(th), libm::sin(th));
            cols.diameter[i] = if i % 2 == 0 { 1.0 } else { 1.4 };
        }
        l
    }

    fn rod_reach(a: f64, b: f64) -> f64 {
        (1.0 + ALPHA) * 0.5 * (a + b)
    }

    /// Turns the orientation (ux, uy) by the angle phi.
    fn turn_by(ux: &mut f64, uy: &mut f64, phi: f64) {
        let (c, s) = (libm::cos(phi), libm::sin(phi));
        (*ux, *uy) = (c * *ux - s * *uy, s * *ux + c * *uy);
    }

    /// The spine distance of rods i and j, and their d.
    fn spine_distance(view: &Columns<'_>, bx: &LeesEdwards, i: usize, j: usize) -> (f64, f64) {
        let (dx, dy) = bx.separation(view.x[i], view.y[i], view.x[j], view.y[j]);
        let (di, dj) = (view.diameter[i], view.diameter[j]);
        let (ui, uj) = (
            DVec2::new(view.ux[i], view.uy[i]),
            DVec2::new(view.ux[j], view.uy[j]),
        );
        let dr = DVec2::new(dx, dy);
        let c = spine_closest_points(dr, ui, 0.5 * ALPHA * di, uj, 0.5 * ALPHA * dj);
        (closest_separation(dr, ui, uj, c).length(), 0.5 * (di + dj))
    }

    /// The buffers of a list by spines of M rods.
    struct Buffers {
        x0: [f64; M],
        y0: [f64; M],
        ux0: [f64; M],
        uy0: [f64; M],
        cells: [u32; 1024],
        members: [u32; M],
        row_start: [u32; M + 1],
        nbrs: [u32; 12 * M],
        advance: [u8; 12 * M],
    }

    impl Buffers {
        fn new() -> Self {
            Buffers {
                x0: [0.0; M],
                y0: [0.0; M],
                ux0: [0.0; M],
                uy0: [0.0; M],
                cells: [0; 1024],
                members: [0; M],
                row_start: [0; M + 1],
                nbrs: [0; 12 * M],
                advance: [0; 12 * M],
            }
        }

        fn list(&mut self, skin: f64) -> NeighbourList<'_> {
            self.list_of(skin, false)
        }

        /// With `deforming`, a list for pure shear (the box stretches).
        fn list_of(&mut self, skin: f64, deforming: bool) -> NeighbourList<'_> {
            self.made(skin, deforming, true)
        }

        /// A list by centres, or (`spines`) by spines.
        fn made(&mut self, skin: f64, deforming: bool, spines: bool) -> NeighbourList<'_> {
            let settings = ListSettings {
                skin,
                min_cell: 0.0,
                shear_factor: 1.5,
                deforming,
            };
            let list = NeighbourList::new(
                &mut self.x0,
                &mut self.y0,
                &mut self.cells,
                &mut self.members,
                &mut self.row_start,
                &mut self.nbrs,
                &mut self.advance,
                settings,
                rod_reach(1.4, 1.4),
            )
            .unwrap();
            if !spines {
                return list;
            }
            list.with_spines(&mut self.ux0, &mut self.uy0, 0.5 * ALPHA, 1.4)
                .unwrap()
        }
    }

    #[test]
    fn a_list_by_centres_holds_exactly_the_pairs_within_reach_plus_skin() {
        // The rows by centres write every candidate and count only those within reach: the
        // list must hold each pair whose centres are within reach + skin, and no other.
        let skin = 0.3;
        with_rod_list(skin, false, |view, bx, rows, pairs| {
            let mut listed = 0;
            for i in 0..M {
                let row = &pairs[rows[i] as usize..rows[i + 1] as usize];
                assert!(row.windows(2).all(|w| w[0] < w[1]), "row {i} sorted");
                for j in i + 1..M {
                    let (dx, dy) = bx.separation(view.x[i], view.y[i], view.x[j], view.y[j]);
                    let r = crate::lanes::sqrt(dx * dx + dy * dy);
                    let limit = rod_reach(view.diameter[i], view.diameter[j]) + skin;
                    let within = row.contains(&(j as u32));
                    if (r / limit - 1.0).abs() < 1e-12 {
                        continue; // at the limit up to rounding: either answer is right
                    }
                    assert_eq!(
                        within,
                        r < limit,
                        "pair {i} {j}: r {r}, reach + skin {limit}"
                    );
                    listed += within as usize;
                }
            }
            // Each row holds only pairs above its particle.
            assert_eq!(listed, rows[M] as usize);
            assert!(listed > 3 * M, "{listed} pairs");
        });
    }

    #[test]
    fn a_list_by_spines_holds_exactly_the_pairs_whose_spines_come_within_d_plus_skin() {
        let skin = 0.3;
        with_rod_list(skin, true, |view, bx, rows, pairs| {
            let (mut listed, mut near) = (0, 0);
            for i in 0..M {
                let row = &pairs[rows[i] as usize..rows[i + 1] as usize];
                assert!(row.windows(2).all(|w| w[0] < w[1]), "row {i} sorted");
                for j in i + 1..M {
                    let (r, d) = spine_distance(view, bx, i, j);
                    let limit = d + skin;
                    let within = row.contains(&(j as u32));
                    if (r / limit - 1.0).abs() < 1e-8 {
                        continue; // inside the rounding margin: either answer is right
                    }
                    assert_eq!(
                        within,
                        r < limit,
                        "pair {i} {j}: spine distance {r}, d + skin {limit}"
                    );
                    listed += within as usize;
                    let (dx, dy) = bx.separation(view.x[i], view.y[i], view.x[j], view.y[j]);
                    near += (dx * dx + dy * dy < (rod_reach(2.0 * d, 0.0) + skin).powi(2)) as usize;
                }
            }
            // About 2.5 pairs per particle by spines, a third more centres within reach + skin.
            assert!(
                listed > 2 * M && (listed as f64) < 0.85 * near as f64,
                "{listed} of {near}"
            );
        });
    }

    /// Builds a list of [`random_rods`] (by spines, or by centres) with `skin` in a box sheared
    /// by offset 0.3 and shows `f` the columns, the box and the list's rows and entries.
    fn with_rod_list(
        skin: f64,
        spines: bool,
        f: impl FnOnce(&Columns<'_>, &LeesEdwards, &[u32], &[u32]),
    ) {
        use crate::state::ColumnsMut;
        let mut arena = [0.0; 6 * M];
        let l = random_rods(&mut arena);
        let cols = ColumnsMut::split(&mut arena, M).unwrap();
        let view = cols.view();
        let bx = LeesEdwards::new(l, 0.3);
        let mut bufs = Buffers::new();
        let mut list = bufs.made(skin, false, spines);
        list.build(&view, &bx, 0.0, rod_reach, None).unwrap();
        let (rows, pairs) = list.rows();
        f(&view, &bx, rows, pairs);
    }

    #[test]
    fn a_list_by_spines_that_its_checks_keep_holds_every_touching_pair() {
        // Random moves, rotations and shears of a built list: whenever the exact check (or the
        // quick one, from bounds of the moves) keeps the list, every pair whose spines are now
        // closer than d is in it. The rotations alone would bring unlisted pairs into contact
        // (h = 0.5 to 0.7 times up to 0.4 rad against a skin of 0.2).
        use crate::state::ColumnsMut;
        let skin = 0.2;
        let mut start = [0.0; 6 * M];
        let l = random_rods(&mut start);
        let bx0 = LeesEdwards::new(l, 0.3);
        let mut bufs = Buffers::new();
        let mut list = bufs.list(skin);
        {
            let cols = ColumnsMut::split(&mut start, M).unwrap();
            list.build(&cols.view(), &bx0, 0.0, rod_reach, None)
                .unwrap();
        }
        let mut next = uniform(5);
        let (mut kept, mut quick_kept, mut rebuilt, mut touching) = (0, 0, 0, 0);
        for trial in 0..400 {
            let (step, turn) = (0.08 * next(), 0.4 * next());
            let dg = if trial % 2 == 0 { 0.0 } else { 0.02 * next() };
            let mut arena = start;
            let cols = ColumnsMut::split(&mut arena, M).unwrap();
            for i in 0..M {
                let (a, r) = (2.0 * core::f64::consts::PI * next(), step * next());
                cols.x[i] += dg * cols.y[i] + r * libm::cos(a);
                cols.y[i] += r * libm::sin(a);
                turn_by(
                    &mut cols.ux[i],
                    &mut cols.uy[i],
                    turn * (2.0 * next() - 1.0),
                );
            }
            let view = cols.view();
            let bx = LeesEdwards::new(l, crate::lees_edwards::advance_offset(0.3, dg));
            let quick = list.quick_answer(&bx, dg, step, turn);
            let m2 = list.largest_deviation2(&view, &bx, dg, 0..M);
            let rebuild = list.answer(&bx, dg, m2);
            if quick == Some(false) {
                assert!(
                    !rebuild,
                    "trial {trial}: the quick check kept what the exact one did not"
                );
                quick_kept += 1;
            }
            if rebuild {
                rebuilt += 1;
                continue;
            }
            kept += 1;
            let (rows, pairs) = list.rows();
            for i in 0..M {
                let row = &pairs[rows[i] as usize..rows[i + 1] as usize];
                for j in i + 1..M {
                    let (r, d) = spine_distance(&view, &bx, i, j);
                    if r < d {
                        touching += 1;
                        assert!(
                            row.contains(&(j as u32)),
                            "trial {trial}: pair {i} {j} unlisted"
                        );
                    }
                }
            }
        }
        // The checks both kept and rejected lists, and the kept ones had contacts to miss.
        assert!(
            kept > 20 && rebuilt > 20 && quick_kept > 5,
            "{kept} {rebuilt} {quick_kept}"
        );
        assert!(
            touching > M * kept,
            "{touching} contacts in {kept} kept lists"
        );
    }

    #[test]
    fn the_spine_check_in_lanes_finds_the_largest_scalar_deviation() {
        // The exact check by spines takes two (or, in AVX-512, eight) particles at a time in
        // lanes, the last ones of a range alone: over the whole range it must give the bits of the largest of the
        // particles' deviations, each from a range of one (the scalar form). Moves and turns
        // of all sizes, so that some particles' advected references cross the box sides (the
        // images the lanes choose by masks), in simple shear with and without strain and in
        // pure shear, whose box stretches.
        use crate::state::ColumnsMut;
        let mut start = [0.0; 6 * M];
        let l = random_rods(&mut start);
        let mut next = uniform(11);
        for deforming in [false, true] {
            let mut bufs = Buffers::new();
            let mut list = bufs.list_of(0.3, deforming);
            let bx0 = LeesEdwards::new(l, 0.3);
            {
                let cols = ColumnsMut::split(&mut start, M).unwrap();
                list.build(&cols.view(), &bx0, 0.0, rod_reach, None)
                    .unwrap();
            }
            for trial in 0..40 {
                let (step, turn) = (3.0 * next(), 2.0 * next());
                // Up to 3 in simple shear: then dg y0 reaches past the box side, where the
                // advected reference needs the second reduction.
                let dg = match trial % 3 {
                    0 => 0.0,
                    1 => 0.5 * next() - 0.25,
                    _ if deforming => 0.5 * next() - 0.25,
                    _ => 6.0 * next() - 3.0,
                };
                let mut arena = start;
                let cols = ColumnsMut::split(&mut arena, M).unwrap();
                let bx = if deforming {
                    let stretch = 1.0 + dg;
                    LeesEdwards::rect(l * stretch, l / stretch, 0.0)
                } else {
                    LeesEdwards::new(l, crate::lees_edwards::advance_offset(0.3, dg))
                };
                for i in 0..M {
                    let (a, r) = (2.0 * core::f64::consts::PI * next(), step * next());
                    let (mut x, mut y) = (cols.x[i] + dg * cols.y[i], cols.y[i]);
                    (x, y) = (x + r * libm::cos(a), y + r * libm::sin(a));
                    // Into the box, however far the strain carried the point.
                    for _ in 0..4 {
                        (x, y) = bx.wrap(x, y);
                    }
                    assert!(x.abs() <= 0.5 * bx.lx && y.abs() <= 0.5 * bx.ly);
                    (cols.x[i], cols.y[i]) = (x, y);
                    turn_by(
                        &mut cols.ux[i],
                        &mut cols.uy[i],
                        turn * (2.0 * next() - 1.0),
                    );
                }
                let view = cols.view();
                for (a, b) in [(0, M), (0, M - 1), (3, M - 4), (7, 8)] {
                    let whole = list.largest_deviation2(&view, &bx, dg, a..b);
                    let mut one: f64 = 0.0;
                    for i in a..b {
                        let m = list.largest_deviation2(&view, &bx, dg, i..i + 1);
                        if m > one {
                            one = m;
                        }
                    }
                    assert_eq!(
                        whole.to_bits(),
                        one.to_bits(),
                        "deforming {deforming}, trial {trial}, particles {a}..{b}"
                    );
                    assert!(whole > 0.0);
                    // Eight lanes, where the processor has them: the same bits.
                    #[cfg(all(
                        target_arch = "x86_64",
                        target_feature = "sse2",
                        not(feature = "soft-float")
                    ))]
                    if crate::lanes::tests_run_f8() {
                        // SAFETY: the processor has AVX-512F and DQ (just checked).
                        #[allow(unsafe_code)]
                        let wide = unsafe { list.largest_deviation2_avx512(&view, &bx, dg, a..b) };
                        assert_eq!(
                            wide.to_bits(),
                            one.to_bits(),
                            "AVX-512: deforming {deforming}, trial {trial}, particles {a}..{b}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn insertion_sort_sorts() {
        let mut v = [5u32, 1, 4, 1, 9, 0];
        insertion_sort(&mut v);
        assert_eq!(v, [0, 1, 1, 4, 5, 9]);
    }
}
