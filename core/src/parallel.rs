//! The pair loop, and its deterministic split over workers (DESIGN.md rule 2).
//!
//! [`PairLoop::for_rows`] and [`PairLoop::add_forces`] walk the half list's rows in order and
//! show each overlapping pair to a closure: the serial force loop adds the contact to both
//! particles at once.
//!
//! The parallel loop gives each worker a contiguous range a..b of particles; a worker writes the
//! forces (and velocities) of its own particles only, so workers share nothing they write. Its
//! particles receive contributions from two places, which it visits in the serial order:
//!
//! 1. the rows i < a (earlier workers' rows): the pairs (i, j) with j in a..b, giving -F to j;
//! 2. its own rows i in a..b: +F to i, and -F to j when j < b (later j are a later worker's).
//!
//! So every particle receives the same contributions, computed from the same (i, j) operands, in
//! the same order (increasing index of the other particle) as in the serial loop: the same bits
//! for any number of workers. The pairs across a range boundary are computed by both workers. A
//! worker does not read every earlier row: at each list build a [`Split`] records, for each
//! worker, a few ranges of earlier rows that cover all rows holding one of its particles. The
//! particles are in spatial order, so few pairs cross and the ranges are short (the rows next to
//! the boundary, and the first rows, which reach the last ones across the periodic boundary in
//! y). The core stays free of threads: the caller lends an [`Executor`] that runs the tasks, for
//! instance on std threads.

use core::ops::Range;

use glam::DVec2;

use crate::contact::{Contact, LaneTouch, PairKernel, PairLanes, Touch};
use crate::dynamics::{HostFlow, HostRotation};
use crate::lanes::{LaneMask, Lanes, F2};
#[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
use crate::lanes::{F4, F8};
use crate::lees_edwards::LeesEdwards;
use crate::state::{Columns, ColumnsMut};

/// Most workers of one parallel loop.
pub const MAX_WORKERS: usize = 16;

/// A pair closer than the overlap limit: (i, j, overlap 1 - r/d).
pub type TooClose = (usize, usize, f64);

/// What the pair loop reads: the state's columns and the half list's rows. With `AVX2`, the
/// functions it keeps out of line are compiled for AVX2 (see [`crate::sim::Sim::use_avx2`]).
/// Not exhaustive, so that pair loops are made only in this crate, where one with `AVX2` is
/// made only below `Sim::advance_avx2`: its AVX2 code then runs on a processor checked for it.
#[non_exhaustive]
pub struct PairLoop<'c, K: PairKernel, const AVX2: bool = false> {
    pub kernel: K,
    pub bx: LeesEdwards,
    pub cols: Columns<'c>,
    pub row_start: &'c [u32],
    pub nbrs: &'c [u32],
    /// The row steps of the entries ([`crate::neighbours::NeighbourList::advance`]).
    pub advance: &'c [u8],
    /// Pairs with r below this fraction of d stop the loop.
    pub min_fraction: f64,
    /// In the AVX2 copy: the lane loops (the rods' [`PairLoop::add_forces`] with
    /// [`PairKernel::LANES`], the disks' [`PairLoop::add_central_forces`]) in eight lanes of
    /// AVX-512 (`F8`) instead of four. Set only by `Sim` after `Sim::use_avx512`, whose
    /// caller has checked the processor.
    pub wide: bool,
}

impl<K: PairKernel, const AVX2: bool> PairLoop<'_, K, AVX2> {
    /// Shows every listed overlapping pair (i, j) of the rows `rows` with `want(j)`, in order,
    /// to `f` with its minimum-image vector from i to j; stops at the first pair closer than the
    /// overlap limit.
    #[inline(always)]
    pub fn for_rows<W: Fn(usize) -> bool, F: FnMut(usize, usize, DVec2, &Contact)>(
        &self,
        rows: Range<usize>,
        want: W,
        f: F,
    ) -> Result<(), TooClose> {
        self.one_stage::<false, W, F>(rows, want, f)
    }

    /// [`PairLoop::for_rows`] for loops that only add forces: `f` gets no separation vector,
    /// and a kernel that is [`PairKernel::BRANCH_FREE`] or [`PairKernel::LANES`] shows it every
    /// listed pair, those that do not touch with zero force. The staged and lane loops keep no
    /// separation vector for `f` in their batches (1.1% fewer instructions in the alpha = 1
    /// bench scene, cachegrind).
    #[inline(always)]
    pub fn add_forces<W: Fn(usize) -> bool, F: FnMut(usize, usize, &Contact)>(
        &self,
        rows: Range<usize>,
        want: W,
        mut f: F,
    ) -> Result<(), TooClose> {
        if K::LANES && self.kernel.in_lanes_now() {
            return self.for_rows_in_lanes(rows, want, f);
        }
        if K::STAGED {
            return self.for_rows_staged(rows, want, f);
        }
        self.one_stage::<true, W, _>(rows, want, |i, j, _, c| f(i, j, c))
    }

    /// Whether [`PairLoop::add_central_forces`] has a loop here: a [`PairKernel::CENTRAL`]
    /// kernel (the disks) in the step's AVX2 copy.
    pub const CENTRAL_IN_LANES: bool =
        cfg!(all(target_arch = "x86_64", not(feature = "soft-float"))) && AVX2 && K::CENTRAL;

    /// [`PairLoop::add_forces`] of a [`PairKernel::CENTRAL`] kernel (the disks) into the force
    /// pairs `pairs` (F_x, F_y of particle i at 2 i and 2 i + 1), `F_i += F`, `F_j -= F` for
    /// every listed pair in list order, in the step's AVX2 copy: four consecutive entries at a
    /// time, in lanes from their rows and columns ([`PairKernel::central_lanes`]), the same
    /// sums as the loop of [`PairKernel::listed`]. `None` where there is no such loop (not
    /// [`PairLoop::CENTRAL_IN_LANES`]): then [`PairLoop::add_forces`] is the loop. Stops, before
    /// an add, at a `pairs` shorter than 2 N.
    #[inline(always)]
    pub fn add_central_forces(
        &self,
        rows: Range<usize>,
        pairs: &mut [f64],
    ) -> Option<Result<(), TooClose>> {
        self.central::<true, true, _>(rows, 0, |_| true, pairs, &mut [])
    }

    /// [`PairLoop::add_central_forces`] for one worker of the parallel loop, whose force
    /// columns `fx`, `fy` hold the particles from `first` on: with `ROWS` `+F` to each row's
    /// particle i, and `-F` to j where `want(j)`. Only the pairs whose forces it adds are
    /// checked against the overlap limit, as in [`PairLoop::add_forces`] with `want`.
    #[inline(always)]
    pub fn add_central_forces_to<const ROWS: bool, W: Fn(usize) -> bool>(
        &self,
        rows: Range<usize>,
        first: usize,
        want: W,
        fx: &mut [f64],
        fy: &mut [f64],
    ) -> Option<Result<(), TooClose>> {
        self.central::<false, ROWS, W>(rows, first, want, fx, fy)
    }

    /// Both of the above: `SERIAL` is the whole system (`first` 0, every j wanted) into force
    /// pairs `fx` (`fy` unused), as long as the state's columns are, which spares the loop its
    /// index checks; otherwise the columns `fx`, `fy`.
    #[inline(always)]
    #[allow(unsafe_code)]
    fn central<const SERIAL: bool, const ROWS: bool, W: Fn(usize) -> bool>(
        &self,
        rows: Range<usize>,
        first: usize,
        want: W,
        fx: &mut [f64],
        fy: &mut [f64],
    ) -> Option<Result<(), TooClose>> {
        #[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
        if Self::CENTRAL_IN_LANES {
            if self.wide {
                // SAFETY: `wide` is set only on a processor checked for AVX-512F and DQ.
                return Some(unsafe {
                    self.central_forces_avx512::<SERIAL, ROWS, W>(rows, first, want, fx, fy)
                });
            }
            // SAFETY: AVX2 pair loops are made only below `Sim::advance_avx2`.
            return Some(unsafe {
                self.central_forces_avx2::<SERIAL, ROWS, W>(rows, first, want, fx, fy)
            });
        }
        let _ = (rows, first, want, fx, fy);
        None
    }

    /// [`PairLoop::central`] in four lanes, compiled for AVX2.
    #[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
    #[target_feature(enable = "avx2")]
    #[inline(never)]
    #[allow(unsafe_code)]
    unsafe fn central_forces_avx2<const SERIAL: bool, const ROWS: bool, W: Fn(usize) -> bool>(
        &self,
        rows: Range<usize>,
        first: usize,
        want: W,
        fx: &mut [f64],
        fy: &mut [f64],
    ) -> Result<(), TooClose> {
        self.central_forces_in_lanes::<F4, SERIAL, ROWS, W>(rows, first, want, fx, fy)
    }

    /// [`PairLoop::central`] in eight lanes, compiled for AVX-512 (F and DQ).
    #[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
    #[target_feature(enable = "avx2,avx512f,avx512dq")]
    #[inline(never)]
    #[allow(unsafe_code)]
    unsafe fn central_forces_avx512<const SERIAL: bool, const ROWS: bool, W: Fn(usize) -> bool>(
        &self,
        rows: Range<usize>,
        first: usize,
        want: W,
        fx: &mut [f64],
        fy: &mut [f64],
    ) -> Result<(), TooClose> {
        self.central_forces_in_lanes::<F8, SERIAL, ROWS, W>(rows, first, want, fx, fy)
    }

    /// [`PairLoop::add_central_forces`] in lanes of type `L`: each group of `L::N` consecutive
    /// entries whose rows follow from their steps (none saturated) in lanes, the others (a
    /// group with a saturated step, the last few entries) one at a time. (Used in the AVX2
    /// copy only; the tests run it in two lanes everywhere.)
    #[inline(always)]
    #[cfg_attr(
        not(all(target_arch = "x86_64", not(feature = "soft-float"))),
        allow(dead_code)
    )]
    #[allow(unsafe_code)]
    fn central_forces_in_lanes<
        L: Lanes,
        const SERIAL: bool,
        const ROWS: bool,
        W: Fn(usize) -> bool,
    >(
        &self,
        rows: Range<usize>,
        first: usize,
        want: W,
        fx: &mut [f64],
        fy: &mut [f64],
    ) -> Result<(), TooClose> {
        const MAX_LANES: usize = 8;
        let c = &self.cols;
        let n = c.x.len();
        let (x, y, dia) = (&c.x[..n], &c.y[..n], &c.diameter[..n]);
        // Serial: the pairs cut to 2 n, whose checks the entries' own then cover.
        let (fx, fy, first) = if SERIAL {
            (&mut fx[..2 * n], &mut fy[..0], 0)
        } else {
            let len = fx.len();
            (&mut fx[..len], &mut fy[..len], first)
        };
        let wanted = |j: usize| SERIAL || want(j);
        // Every caller has checked i, j < n: the entry alone its own, a group the group's.
        // +F to the row's particle i, and -F to j.
        let add_i = |fx: &mut [f64], fy: &mut [f64], i: usize, px: f64, py: f64| {
            if SERIAL {
                // SAFETY: i < n (above), and the serial pairs are 2 n long (cut above). The
                // compiler joins the particle's two adds into one of two words.
                unsafe {
                    *fx.get_unchecked_mut(2 * i) += px;
                    *fx.get_unchecked_mut(2 * i + 1) += py;
                }
            } else if ROWS {
                fx[i - first] += px;
                fy[i - first] += py;
            }
        };
        let add_j = |fx: &mut [f64], fy: &mut [f64], j: usize, px: f64, py: f64| {
            if SERIAL {
                // SAFETY: as for `add_i`.
                unsafe {
                    *fx.get_unchecked_mut(2 * j) -= px;
                    *fx.get_unchecked_mut(2 * j + 1) -= py;
                }
            } else if wanted(j) {
                fx[j - first] -= px;
                fy[j - first] -= py;
            }
        };
        let add = |fx: &mut [f64], fy: &mut [f64], i: usize, j: usize, px: f64, py: f64| {
            add_i(fx, fy, i, px, py);
            add_j(fx, fy, j, px, py);
        };
        // Only the pairs whose forces are added stop the loop.
        let checked = |j: usize| ROWS || wanted(j);
        // The start of [`PairLoop::one_stage`]'s walk, written out: a function for both cost 6%
        // more instructions in its loop and 5% in this one (cachegrind, disks).
        let (p0, p1) = (
            self.row_start[rows.start] as usize,
            self.row_start[rows.end] as usize,
        );
        let (nbrs, advance) = (&self.nbrs[p0..p1], &self.advance[p0..p1]);
        let mut i = rows.start;
        while i < rows.end && self.row_start[i + 1] as usize <= p0 {
            i += 1;
        }
        let min_fraction = L::splat(self.min_fraction);
        let (mut at, mut to) = ([0usize; MAX_LANES], [0usize; MAX_LANES]);
        let mut e = 0;
        while e < nbrs.len() {
            let lanes = e + L::N <= nbrs.len();
            let mut next = i;
            let mut saturated = !lanes;
            if lanes {
                let mut top = 0;
                for m in 0..L::N {
                    let j = nbrs[e + m] as usize;
                    (at[m], to[m]) = (next, j);
                    top = top.max(j);
                    let step = advance[e + m];
                    saturated |= step == u8::MAX;
                    next += step as usize;
                }
                // One check for the group in place of two per entry (3.6% fewer instructions in
                // the disk step, cachegrind): the rows only grow from lane to lane, by at most
                // 255 each (so a sum that wrapped would end below its start), and the columns
                // are n long. The unchecked reads and adds below rely on it.
                assert!(at[0] <= at[L::N - 1] && at[L::N - 1] < n && top < n);
            }
            if saturated {
                // One entry alone: the scalar loop's operations.
                let j = nbrs[e] as usize;
                assert!(i < n && j < n);
                let (dx, dy) = self.bx.separation(x[i], y[i], x[j], y[j]);
                let dr = DVec2::new(dx, dy);
                let c = self.kernel.listed(dr, DVec2::X, DVec2::X, dia[i], dia[j]);
                if c.r < self.min_fraction * c.d && checked(j) {
                    return Err((i, j, c.overlap()));
                }
                add(fx, fy, i, j, c.force.x, c.force.y);
                let step = advance[e];
                i += step as usize;
                if step == u8::MAX {
                    let next = p0 + e + 1;
                    while i < n && self.row_start[i + 1] as usize <= next {
                        i += 1;
                    }
                }
                e += 1;
                continue;
            }
            // SAFETY: every index of `at` and `to` is below n, the columns' length (asserted
            // above for the group).
            let column = |c: &[f64], of: &[usize; MAX_LANES]| {
                L::gather(|m| unsafe { *c.get_unchecked(of[m]) })
            };
            let (dx, dy) = self.bx.separation_lanes(
                column(x, &at),
                column(y, &at),
                column(x, &to),
                column(y, &to),
            );
            let [k, r, d] = self
                .kernel
                .central_lanes(dx, dy, column(dia, &at), column(dia, &to));
            if r.lt(min_fraction * d).any() {
                // The first of them, as the scalar loop would have stopped there.
                for m in 0..L::N {
                    let (r, d) = (r.lane(m), d.lane(m));
                    if r < self.min_fraction * d && checked(to[m]) {
                        return Err((at[m], to[m], 1.0 - r / d));
                    }
                }
            }
            let (gx, gy) = (dx * k, dy * k);
            if SERIAL {
                // The group's j sides first, then its i sides: each particle still gets its
                // additions in list order. A j is above its own row (the half list), and the
                // group's rows only grow, so an entry whose j is some row r of the group comes
                // before every entry of row r: all of a particle's j-side additions in a group
                // precede its i-side ones. (3% less time for the disks in AVX-512 on the Zen 5
                // EPYC, none in AVX2.)
                for m in 0..L::N {
                    add_j(fx, fy, to[m], gx.lane(m), gy.lane(m));
                }
                for m in 0..L::N {
                    add_i(fx, fy, at[m], gx.lane(m), gy.lane(m));
                }
            } else {
                for m in 0..L::N {
                    add(fx, fy, at[m], to[m], gx.lane(m), gy.lane(m));
                }
            }
            i = next;
            e += L::N;
        }
        Ok(())
    }

    /// The one-stage loop of [`PairLoop::for_rows`] and [`PairLoop::add_forces`]; with
    /// `EVERY_LISTED` a branch-free kernel's contact of every listed pair.
    #[inline(always)]
    fn one_stage<
        const EVERY_LISTED: bool,
        W: Fn(usize) -> bool,
        F: FnMut(usize, usize, DVec2, &Contact),
    >(
        &self,
        rows: Range<usize>,
        want: W,
        mut f: F,
    ) -> Result<(), TooClose> {
        let c = &self.cols;
        let n = c.x.len();
        // Every column cut to n: one bounds check of j below then covers all of them.
        let (x, y, ux, uy, dia) = (
            &c.x[..n],
            &c.y[..n],
            &c.ux[..n],
            &c.uy[..n],
            &c.diameter[..n],
        );
        // One flat loop over the entries of the rows, the row carried along by the row steps:
        // no loop per row, whose end is hard to predict (see the neighbours module).
        // One flat loop over the entries of the rows, the row carried along by the row steps:
        // no loop per row, whose end is hard to predict (see the neighbours module).
        let (p0, p1) = (
            self.row_start[rows.start] as usize,
            self.row_start[rows.end] as usize,
        );
        let (nbrs, advance) = (&self.nbrs[p0..p1], &self.advance[p0..p1]);
        // The row of the first entry: the range's first non-empty row.
        let mut i = rows.start;
        while i < rows.end && self.row_start[i + 1] as usize <= p0 {
            i += 1;
        }
        for (k, (&j, &step)) in nbrs.iter().zip(advance).enumerate() {
            let j = j as usize;
            // Rows and list entries are indices below n; this check lets the compiler drop the
            // others.
            assert!(i < n && j < n);
            if want(j) {
                let (dx, dy) = self.bx.separation(x[i], y[i], x[j], y[j]);
                let dr = DVec2::new(dx, dy);
                let (ui, uj) = (DVec2::new(ux[i], uy[i]), DVec2::new(ux[j], uy[j]));
                let contact = if EVERY_LISTED && K::BRANCH_FREE {
                    Some(self.kernel.listed(dr, ui, uj, dia[i], dia[j]))
                } else {
                    self.kernel.contact(dr, ui, uj, dia[i], dia[j])
                };
                if let Some(c) = contact {
                    if c.r < self.min_fraction * c.d {
                        return Err((i, j, c.overlap()));
                    }
                    f(i, j, dr, &c);
                }
            }
            i += step as usize;
            if step == u8::MAX {
                // 255 or more empty rows: look up the row of the next entry.
                let next = p0 + k + 1;
                while i < n && self.row_start[i + 1] as usize <= next {
                    i += 1;
                }
            }
        }
        Ok(())
    }

    /// [`PairLoop::add_forces`] for a kernel in [`PairKernel::LANES`]: the listed pairs go into
    /// a short batch without a branch (every entry is written, the count grows by whether it is
    /// wanted), and the batch is evaluated in lanes ([`PairLoop::show_batch`]).
    /// With [`PairKernel::sifts`] an entry also goes through a cheap test first: only the pairs
    /// whose centres are within the reach count. The pairs left out are beyond the reach, where
    /// the kernel gives zero force, and adding zero changes no sum (the sums start at +0). The
    /// pairs are shown to `f` in list order, so the sums come out as in the scalar loop. A
    /// function of its own, so that the scalar loop of the other kernels compiles as it did
    /// without it.
    ///
    /// In the step's AVX2 copy the pairs are evaluated four at a time ([`F4`]), or eight
    /// ([`F8`], AVX-512) where [`PairLoop::wide`], else two ([`F2`]): the same operations lane
    /// by lane, so the same bits.
    #[inline(always)]
    #[allow(unsafe_code)]
    fn for_rows_in_lanes<W: Fn(usize) -> bool, F: FnMut(usize, usize, &Contact)>(
        &self,
        rows: Range<usize>,
        want: W,
        f: F,
    ) -> Result<(), TooClose> {
        #[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
        if AVX2 {
            // F4 is made here only in a pair loop with `AVX2`, which runs only below
            // `Sim::advance_avx2` (the type's doc).
            if self.wide {
                // SAFETY: `wide` is set only on a processor checked for AVX-512F and DQ.
                return unsafe { self.rows_in_lanes_avx512(rows, want, f) };
            }
            return self.rows_in_lanes::<F4, W, F>(rows, want, f);
        }
        self.rows_in_lanes::<F2, W, F>(rows, want, f)
    }

    /// [`PairLoop::for_rows_in_lanes`] in eight lanes, compiled for AVX-512 (F and DQ).
    #[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
    #[target_feature(enable = "avx2,avx512f,avx512dq")]
    #[inline(never)]
    #[allow(unsafe_code)]
    unsafe fn rows_in_lanes_avx512<W: Fn(usize) -> bool, F: FnMut(usize, usize, &Contact)>(
        &self,
        rows: Range<usize>,
        want: W,
        f: F,
    ) -> Result<(), TooClose> {
        self.rows_in_lanes::<F8, W, F>(rows, want, f)
    }

    /// [`PairLoop::for_rows_in_lanes`] in lanes of type `L`.
    #[inline(always)]
    fn rows_in_lanes<L: Lanes, W: Fn(usize) -> bool, F: FnMut(usize, usize, &Contact)>(
        &self,
        rows: Range<usize>,
        want: W,
        mut f: F,
    ) -> Result<(), TooClose> {
        let c = &self.cols;
        let n = c.x.len();
        let (x, y, dia) = (&c.x[..n], &c.y[..n], &c.diameter[..n]);
        let mut batch = Batch::default();
        let mut touches = [LaneTouch::<L>::apart(); BATCH / 2];
        let mut m = 0;
        let Some(per_sum) = self.kernel.sifts() else {
            self.walk_entries(rows, |i, j| {
                let (dx, dy) = self.bx.separation(x[i], y[i], x[j], y[j]);
                batch.put(m, i, j, dx, dy);
                m += want(j) as usize;
                if m == BATCH {
                    self.batch_in_lanes(&mut f, &batch, BATCH, &mut touches)?;
                    m = 0;
                }
                Ok(())
            })?;
            return self.batch_in_lanes(&mut f, &batch, m, &mut touches);
        };
        // One multiplication per entry: the kernel's reach is (di + dj) times per_sum up to
        // its roundings, which the margin covers.
        let per_sum = per_sum * REACH_MARGIN;
        self.walk_entries(rows, |i, j| {
            let (dx, dy) = self.bx.separation(x[i], y[i], x[j], y[j]);
            let reach = per_sum * (dia[i] + dia[j]);
            // `>=` and not `<`: a NaN separation is not far and stays in (the kernel reports it).
            let far = dx * dx + dy * dy >= reach * reach;
            batch.put(m, i, j, dx, dy);
            m += (!far & want(j)) as usize;
            if m == BATCH {
                self.batch_in_lanes(&mut f, &batch, BATCH, &mut touches)?;
                m = 0;
            }
            Ok(())
        })?;
        self.batch_in_lanes(&mut f, &batch, m, &mut touches)
    }

    /// [`PairLoop::add_forces`] for a kernel that is [`PairKernel::STAGED`]: the geometry of the
    /// listed pairs first, the touching ones into a short batch, then their contacts, shown to
    /// `f` in list order (so the sums come out as in the one-stage loop). The square root and
    /// the division of a contact wait for each other; in the batch the next contact's do not
    /// wait for this one's.
    #[inline(always)]
    fn for_rows_staged<W: Fn(usize) -> bool, F: FnMut(usize, usize, &Contact)>(
        &self,
        rows: Range<usize>,
        want: W,
        mut f: F,
    ) -> Result<(), TooClose> {
        let c = &self.cols;
        let n = c.x.len();
        let (x, y, ux, uy, dia) = (
            &c.x[..n],
            &c.y[..n],
            &c.ux[..n],
            &c.uy[..n],
            &c.diameter[..n],
        );
        let mut batch = [Staged::default(); STAGED_BATCH];
        let mut m = 0;
        self.walk_entries(rows, |i, j| {
            if want(j) {
                let (dx, dy) = self.bx.separation(x[i], y[i], x[j], y[j]);
                let dr = DVec2::new(dx, dy);
                let (ui, uj) = (DVec2::new(ux[i], uy[i]), DVec2::new(ux[j], uy[j]));
                if let Some(touch) = self.kernel.touch(dr, ui, uj, dia[i], dia[j]) {
                    batch[m] = Staged {
                        i: i as u32,
                        j: j as u32,
                        touch,
                    };
                    m += 1;
                    if m == STAGED_BATCH {
                        self.show_staged(&mut f, &batch)?;
                        m = 0;
                    }
                }
            }
            Ok(())
        })?;
        self.show_staged(&mut f, &batch[..m])
    }

    /// The contacts of a batch of touching pairs, shown to `f` in order, stopping at a pair
    /// closer than the overlap limit.
    ///
    /// The batch runs in a function of its own, never inlined (`show_staged_base`, or its AVX2
    /// twin): the staged loop calls it at two places (a full batch, the rest), and inlined there
    /// twice the compiler kept `f` (the force sums) as a call of its own per contact, with the
    /// contact passed through memory. As one function per batch `f` is inlined into it: 4%
    /// fewer instructions in the alpha = 1 bench scene (cachegrind; the timings in README,
    /// Performance).
    #[inline(always)]
    #[allow(unsafe_code)]
    fn show_staged<F: FnMut(usize, usize, &Contact)>(
        &self,
        f: &mut F,
        batch: &[Staged],
    ) -> Result<(), TooClose> {
        #[cfg(target_arch = "x86_64")]
        if AVX2 {
            // SAFETY: AVX2 pair loops are made only below `Sim::advance_avx2`.
            return unsafe { self.show_staged_avx2(f, batch) };
        }
        self.show_staged_base(f, batch)
    }

    #[inline(never)]
    fn show_staged_base<F: FnMut(usize, usize, &Contact)>(
        &self,
        f: &mut F,
        batch: &[Staged],
    ) -> Result<(), TooClose> {
        self.show_staged_in(f, batch)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[inline(never)]
    #[allow(unsafe_code)]
    unsafe fn show_staged_avx2<F: FnMut(usize, usize, &Contact)>(
        &self,
        f: &mut F,
        batch: &[Staged],
    ) -> Result<(), TooClose> {
        self.show_staged_in(f, batch)
    }

    #[inline(always)]
    fn show_staged_in<F: FnMut(usize, usize, &Contact)>(
        &self,
        f: &mut F,
        batch: &[Staged],
    ) -> Result<(), TooClose> {
        for s in batch {
            let (i, j) = (s.i as usize, s.j as usize);
            let c = s.touch.contact();
            if c.r < self.min_fraction * c.d {
                return Err((i, j, c.overlap()));
            }
            f(i, j, &c);
        }
        Ok(())
    }

    /// Shows `g` the entries (row i, j) of the rows `rows` in list order (the lane loops' walk:
    /// one flat loop, the row carried along by the row steps, as in [`PairLoop::one_stage`]).
    #[inline(always)]
    fn walk_entries<G: FnMut(usize, usize) -> Result<(), TooClose>>(
        &self,
        rows: Range<usize>,
        mut g: G,
    ) -> Result<(), TooClose> {
        let n = self.cols.x.len();
        let (p0, p1) = (
            self.row_start[rows.start] as usize,
            self.row_start[rows.end] as usize,
        );
        let (nbrs, advance) = (&self.nbrs[p0..p1], &self.advance[p0..p1]);
        let mut i = rows.start;
        while i < rows.end && self.row_start[i + 1] as usize <= p0 {
            i += 1;
        }
        for (k, (&j, &step)) in nbrs.iter().zip(advance).enumerate() {
            let j = j as usize;
            assert!(i < n && j < n);
            g(i, j)?;
            i += step as usize;
            if step == u8::MAX {
                let next = p0 + k + 1;
                while i < n && self.row_start[i + 1] as usize <= next {
                    i += 1;
                }
            }
        }
        Ok(())
    }

    /// [`PairLoop::show_batch`]; in the step's AVX2 copy in a function of its own compiled for
    /// AVX2. The AVX2 instance of the force loop is not always inlined into an AVX2 function
    /// (`Sim::evaluate_avx2` calls it), and outside one the compiler calls the 256-bit
    /// intrinsics of [`F4`] as functions instead of inlining them.
    #[inline(always)]
    #[allow(unsafe_code)]
    fn batch_in_lanes<L: Lanes, F: FnMut(usize, usize, &Contact)>(
        &self,
        f: &mut F,
        batch: &Batch,
        m: usize,
        touches: &mut [LaneTouch<L>; BATCH / 2],
    ) -> Result<(), TooClose> {
        #[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
        if AVX2 && L::N == 8 {
            // SAFETY: eight lanes are made only in `rows_in_lanes_avx512`, on a processor
            // checked for AVX-512.
            return unsafe { self.show_batch_avx512(f, batch, m, touches) };
        }
        #[cfg(target_arch = "x86_64")]
        if AVX2 {
            // SAFETY: AVX2 pair loops are made only below `Sim::advance_avx2`.
            return unsafe { self.show_batch_avx2(f, batch, m, touches) };
        }
        self.show_batch(f, batch, m, touches)
    }

    #[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
    #[target_feature(enable = "avx2,avx512f,avx512dq")]
    #[inline(never)]
    #[allow(unsafe_code)]
    unsafe fn show_batch_avx512<L: Lanes, F: FnMut(usize, usize, &Contact)>(
        &self,
        f: &mut F,
        batch: &Batch,
        m: usize,
        touches: &mut [LaneTouch<L>; BATCH / 2],
    ) -> Result<(), TooClose> {
        self.show_batch(f, batch, m, touches)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[inline(never)]
    #[allow(unsafe_code)]
    unsafe fn show_batch_avx2<L: Lanes, F: FnMut(usize, usize, &Contact)>(
        &self,
        f: &mut F,
        batch: &Batch,
        m: usize,
        touches: &mut [LaneTouch<L>; BATCH / 2],
    ) -> Result<(), TooClose> {
        self.show_batch(f, batch, m, touches)
    }

    /// Evaluates the pairs of a batch [`Lanes::N`] at a time in lanes and shows them to `f` in
    /// order, stopping at a pair closer than the overlap limit. Two passes: the closest points
    /// of every N pairs ([`PairKernel::touch_lanes`], with its division) into `touches`, then
    /// their contacts (square root, division) and `f`. In one pass per pair the processor held
    /// little more than one pair's chain of division, clamps, square root and division at a
    /// time; split, a pass's pairs are short and do not wait for each other (alpha = 0.001 in
    /// lanes 8-13% faster, alpha = 1 5-8%, on the AMD EPYC 7001: README, Performance).
    ///
    /// The second pass writes each chunk's contacts out once
    /// ([`crate::contact::LaneContacts::spill`]) and reads them pair by pair from there:
    /// reading the lanes of the registers by the pair's index, the compiler wrote every
    /// register to the stack again for each pair once the batch was by columns (alpha = 1 27%
    /// slower than with the batch by pairs; written out once, 4% faster, where with the batch
    /// by pairs the same writing out was 3% slower: on the Zen 5 EPYC in AVX-512, README,
    /// Performance).
    #[inline(always)]
    fn show_batch<L: Lanes, F: FnMut(usize, usize, &Contact)>(
        &self,
        f: &mut F,
        batch: &Batch,
        m: usize,
        touches: &mut [LaneTouch<L>; BATCH / 2],
    ) -> Result<(), TooClose> {
        // Whole chunks of N: the lanes past the m-th pair hold earlier entries of the array
        // (or its initial pairs (0, 0)), evaluated and not shown.
        let whole = m.div_ceil(L::N) * L::N;
        for (k0, t) in (0..whole).step_by(L::N).zip(touches.iter_mut()) {
            *t = self.kernel.touch_lanes(&self.lanes(batch, k0));
        }
        let pairs = batch.i[..m].chunks(L::N).zip(batch.j[..m].chunks(L::N));
        for ((is, js), t) in pairs.zip(touches.iter()) {
            let lanes = t.contacts();
            let c = lanes.spill();
            // One test of the lanes against the overlap limit, then each pair alone only when
            // one of the lanes is (maybe one past the pairs shown): the first such pair stops
            // the loop, before any of the chunk's pairs is shown (as the disks' loop does).
            if lanes.closer_than(self.min_fraction).any() {
                for (k, (&i, &j)) in is.iter().zip(js).enumerate() {
                    let c = c.get(k);
                    if c.r < self.min_fraction * c.d {
                        return Err((i as usize, j as usize, c.overlap()));
                    }
                }
            }
            for (k, (&i, &j)) in is.iter().zip(js).enumerate() {
                f(i as usize, j as usize, &c.get(k));
            }
        }
        Ok(())
    }

    /// The batch's pairs `k0..k0 + N` ([`Lanes::N`]) in lanes: their separations (one load
    /// each), orientations and diameters (gathered by index, one load per lane: the gather
    /// instruction of AVX-512 made the rods 13-16% slower on the Zen 5 EPYC).
    #[inline(always)]
    #[allow(unsafe_code)]
    fn lanes<L: Lanes>(&self, b: &Batch, k0: usize) -> PairLanes<L> {
        let c = &self.cols;
        let n = c.x.len();
        let (ux, uy, dia) = (&c.ux[..n], &c.uy[..n], &c.diameter[..n]);
        let (bi, bj) = (&b.i[k0..k0 + L::N], &b.j[k0..k0 + L::N]);
        // SAFETY: a batch's i and j are below n ([`Batch`]; the test
        // `a_corrupt_list_stops_the_rods_lanes` checks that a bad list stops before this).
        let column =
            |c: &[f64], at: &[u32]| L::gather(|k| unsafe { *c.get_unchecked(at[k] as usize) });
        PairLanes {
            dx: L::load(&b.dx[k0..]),
            dy: L::load(&b.dy[k0..]),
            uix: column(ux, bi),
            uiy: column(uy, bi),
            ujx: column(ux, bj),
            ujy: column(uy, bj),
            di: column(dia, bi),
            dj: column(dia, bj),
        }
    }
}

/// Listed pairs the lane loop gathers before evaluating them ([`PairLoop::add_forces`] in lanes).
const BATCH: usize = 64;
// The batch is evaluated in whole chunks of two, four or eight lanes.
const _: () = assert!(BATCH.is_multiple_of(8));

/// The batch's test keeps the pairs within the list's reach times this: the kernel computes its
/// own reach with other roundings, and the few pairs the margin keeps get zero force there.
const REACH_MARGIN: f64 = 1.0 + 1e-9;

/// Touching pairs the staged loop gathers before their contacts.
const STAGED_BATCH: usize = 64;

/// A touching pair in the staged loop's batch: the particles and the first stage of its
/// contact.
#[derive(Clone, Copy, Default)]
struct Staged {
    i: u32,
    j: u32,
    touch: Touch,
}

/// Listed pairs in the lane loop's batch, by columns: the particles and the minimum-image
/// vector i to j (by columns, the separations are loaded into lanes without a shuffle).
/// Written only from two particles of the loop's columns (their positions read,
/// checked) or left as the default pair (0, 0), so every i and j is below their length, which
/// [`PairLoop::lanes`] relies on.
struct Batch {
    i: [u32; BATCH],
    j: [u32; BATCH],
    dx: [f64; BATCH],
    dy: [f64; BATCH],
}

impl Default for Batch {
    fn default() -> Batch {
        Batch {
            i: [0; BATCH],
            j: [0; BATCH],
            dx: [0.0; BATCH],
            dy: [0.0; BATCH],
        }
    }
}

impl Batch {
    /// Writes pair `m` (below [`BATCH`]).
    #[inline(always)]
    fn put(&mut self, m: usize, i: usize, j: usize, dx: f64, dy: f64) {
        self.i[m] = i as u32;
        self.j[m] = j as u32;
        self.dx[m] = dx;
        self.dy[m] = dy;
    }
}

/// What the velocity loop reads: V = host flow + mobility times the elastic force (and the
/// same for the rotation), in place of the forces. Not exhaustive, as [`PairLoop`]: made only
/// in this crate, so that one with `wide` (whose AVX-512 code [`Velocities::apply_block`] runs
/// with `AVX2`) is made only on a processor checked for it; from safe code outside, on one
/// without AVX-512, that would be undefined behaviour.
#[non_exhaustive]
pub struct Velocities<'c> {
    pub cols: Columns<'c>,
    pub mob_t: &'c [f64],
    pub mob_r: &'c [f64],
    /// With at most two diameters, their mobilities: the loop then chooses each particle's
    /// from its diameter, which the force loop has just read, instead of reading the mobility
    /// columns (16 bytes per particle and step less from memory for rods, 8 for disks, which
    /// do not read the rotational one; the same numbers).
    pub sizes: Option<&'c TwoSizes>,
    pub flow: HostFlow,
    pub host: HostRotation,
    /// In the AVX2 copy: eight particles at a time in AVX-512 instead of four (as
    /// [`PairLoop::wide`]).
    pub wide: bool,
}

/// The mobilities of a system of at most two diameters, by diameter: every diameter is `small`
/// or larger, and a larger one is the other size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwoSizes {
    pub small: f64,
    /// Translational and rotational mobility of the small size, then of the other.
    pub small_mob: (f64, f64),
    pub big_mob: (f64, f64),
}

impl TwoSizes {
    /// The two sizes of `diameter`, when it holds no more, with the mobility `mob` gives each
    /// (computed once per size, so the same numbers as computed per particle).
    pub fn of(diameter: &[f64], mob: impl Fn(f64) -> (f64, f64)) -> Option<TwoSizes> {
        let (&first, rest) = diameter.split_first()?;
        let (mut small, mut big) = (first, first);
        for &d in rest {
            if d != small && d != big {
                if small != big {
                    return None;
                }
                if d < small {
                    small = d;
                } else {
                    big = d;
                }
            }
        }
        Some(TwoSizes {
            small,
            small_mob: mob(small),
            big_mob: mob(big),
        })
    }
}

/// The fastest particle relative to the host flow (the first one in index order) and a sum of
/// the velocities whose only use is being finite.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Fastest {
    pub particle: usize,
    pub speed2: f64,
    pub check: f64,
}

impl Fastest {
    /// Combines the result of a later range.
    pub fn then(self, later: Fastest) -> Fastest {
        let mut f = if later.speed2 > self.speed2 {
            later
        } else {
            self
        };
        f.check = self.check + later.check;
        f
    }
}

impl Velocities<'_> {
    /// [`Velocities::apply`] as a function of its own, for the loops that call it between
    /// blocks of rows (inlined there, it made the pair loop beside it longer: 5% more
    /// instructions in paper-2d-euler, cachegrind) and for the pass after the observed force
    /// loops (inlined there with its choice by size, 0.8% more); with `AVX2` compiled for AVX2
    /// (two-operand SSE2 needs a copy where AVX's three-operand forms do not: a third more
    /// instructions).
    #[inline(always)]
    #[allow(unsafe_code)]
    pub fn apply_block<K: PairKernel, const AVX2: bool>(
        &self,
        first: usize,
        fx: &mut [f64],
        fy: &mut [f64],
        tau: &mut [f64],
    ) -> Fastest {
        #[cfg(target_arch = "x86_64")]
        if AVX2 {
            #[cfg(not(feature = "soft-float"))]
            if self.wide {
                // SAFETY: `wide` is set only on a processor checked for AVX-512F and DQ.
                return unsafe { self.apply_avx512::<K, false>(first, &mut [], fx, fy, tau) };
            }
            // SAFETY: AVX2 pair loops (whose callers pass AVX2) are made only below
            // `Sim::advance_avx2`, on a processor checked for it.
            return unsafe { self.apply_avx2::<K, false>(first, &mut [], fx, fy, tau) };
        }
        self.apply_base::<K>(first, fx, fy, tau)
    }

    /// [`Velocities::apply_block`] from the force pairs `pairs` (F_x, F_y of particle first + k
    /// at 2 k and 2 k + 1, see [`PairLoop::add_central_forces`]) into the columns vx, vy, w, in
    /// the step's AVX2 copy (where the pairs are made; crate-private, as its caller must be
    /// below `Sim::advance_avx2`). The pairs read are set to zero, ready for the next sums.
    #[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
    #[inline(always)]
    #[allow(unsafe_code)]
    pub(crate) fn apply_block_from_pairs<K: PairKernel>(
        &self,
        first: usize,
        pairs: &mut [f64],
        vx: &mut [f64],
        vy: &mut [f64],
        w: &mut [f64],
    ) -> Fastest {
        if self.wide {
            // SAFETY: `wide` is set only on a processor checked for AVX-512F and DQ.
            return unsafe { self.apply_avx512::<K, true>(first, pairs, vx, vy, w) };
        }
        // SAFETY: force pairs are made only by the AVX2 copy of the disks' loop, below
        // `Sim::advance_avx2`, on a processor checked for it.
        unsafe { self.apply_avx2::<K, true>(first, pairs, vx, vy, w) }
    }

    #[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
    #[target_feature(enable = "avx2,avx512f,avx512dq")]
    #[inline(never)]
    #[allow(unsafe_code)]
    unsafe fn apply_avx512<K: PairKernel, const PAIRS: bool>(
        &self,
        first: usize,
        pairs: &mut [f64],
        fx: &mut [f64],
        fy: &mut [f64],
        tau: &mut [f64],
    ) -> Fastest {
        self.apply::<K, F8, PAIRS>(first, pairs, fx, fy, tau)
    }

    #[inline(never)]
    fn apply_base<K: PairKernel>(
        &self,
        first: usize,
        fx: &mut [f64],
        fy: &mut [f64],
        tau: &mut [f64],
    ) -> Fastest {
        self.apply::<K, F2, false>(first, &mut [], fx, fy, tau)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[inline(never)]
    #[allow(unsafe_code)]
    unsafe fn apply_avx2<K: PairKernel, const PAIRS: bool>(
        &self,
        first: usize,
        pairs: &mut [f64],
        fx: &mut [f64],
        fy: &mut [f64],
        tau: &mut [f64],
    ) -> Fastest {
        #[cfg(not(feature = "soft-float"))]
        return self.apply::<K, F4, PAIRS>(first, pairs, fx, fy, tau);
        #[cfg(feature = "soft-float")]
        self.apply::<K, F2, PAIRS>(first, pairs, fx, fy, tau)
    }

    /// Turns the forces (fx, fy, tau) of particles first.. (the slices' range) into velocities,
    /// [`Lanes::N`] particles at a time (the last ones alone); with `PAIRS` the forces F_x, F_y
    /// are read from the force pairs `pairs` (2 k and 2 k + 1 for particle first + k), which are
    /// then set to zero, and fx, fy only written. (Zeroed here, where the pairs were just read,
    /// the pairs' column is not written once more in a pass of its own before the next sums:
    /// 4.6% of a step at N = 262144, where it does not stay in the caches.)
    #[inline(always)]
    pub fn apply<K: PairKernel, L: Lanes, const PAIRS: bool>(
        &self,
        first: usize,
        pairs: &mut [f64],
        fx: &mut [f64],
        fy: &mut [f64],
        tau: &mut [f64],
    ) -> Fastest {
        let r = first..first + fx.len();
        match self.sizes {
            Some(s) => {
                let dia = &self.cols.diameter[r];
                let (small, (st, sr), (bt, br)) = (s.small, s.small_mob, s.big_mob);
                let lanes = |k: usize| {
                    let big = L::load(&dia[k..]).gt(L::splat(small));
                    (
                        L::select(big, L::splat(bt), L::splat(st)),
                        L::select(big, L::splat(br), L::splat(sr)),
                    )
                };
                let one = |k: usize| if dia[k] > small { (bt, br) } else { (st, sr) };
                self.apply_with::<K, L, PAIRS>(first, pairs, fx, fy, tau, lanes, one)
            }
            None => {
                let (mob_t, mob_r) = (&self.mob_t[r.clone()], &self.mob_r[r]);
                let lanes = |k: usize| (L::load(&mob_t[k..]), L::load(&mob_r[k..]));
                let one = |k: usize| (mob_t[k], mob_r[k]);
                self.apply_with::<K, L, PAIRS>(first, pairs, fx, fy, tau, lanes, one)
            }
        }
    }

    /// [`Velocities::apply`] with the mobilities (translational, rotational) of the lanes'
    /// particles first + k.. from `lanes(k)`, of first + k alone from `one(k)`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn apply_with<K: PairKernel, L: Lanes, const PAIRS: bool>(
        &self,
        first: usize,
        pairs: &mut [f64],
        fx: &mut [f64],
        fy: &mut [f64],
        tau: &mut [f64],
        lanes: impl Fn(usize) -> (L, L),
        one: impl Fn(usize) -> (f64, f64),
    ) -> Fastest {
        let len = fx.len();
        let r = first..first + len;
        let (x, y, ux, uy) = (
            &self.cols.x[r.clone()],
            &self.cols.y[r.clone()],
            &self.cols.ux[r.clone()],
            &self.cols.uy[r],
        );
        let (fy, tau) = (&mut fy[..len], &mut tau[..len]);
        let pairs = if PAIRS { &mut pairs[..2 * len] } else { pairs };
        let (flow, host) = (&self.flow, &self.host);
        // The particles in lanes (the velocities have the scalar form's bits): each lane keeps
        // its own first fastest particle, and the lanes' are combined as the scalar loop would
        // have found them. Only the check's rounding differs: it sums the lanes apart, and
        // whether it is finite is all it is for.
        let w_disk = host.omega(flow, 1.0, 0.0);
        let (mut best, mut best_at, mut sums) = (L::splat(0.0), L::splat(0.0), L::splat(0.0));
        // The lanes' particle indices, counted in lanes (exact in f64 far beyond any N).
        let (mut at, width) = (L::gather(|m| m as f64), L::splat(L::N as f64));
        let mut k = 0;
        while k + L::N <= len {
            let at_k = |c: &[f64]| L::load(&c[k..]);
            let (hx, hy) = flow.velocity_lanes(at_k(x), at_k(y));
            let (mob, mob_r) = lanes(k);
            let (gx, gy) = if PAIRS {
                let p = &mut pairs[2 * k..2 * k + 2 * L::N];
                let g = L::load_pairs(p);
                p.fill(0.0);
                g
            } else {
                (at_k(fx), at_k(fy))
            };
            let (ex, ey) = (gx * mob, gy * mob);
            let (vx, vy) = (hx + ex, hy + ey);
            let e2 = ex * ex + ey * ey;
            let faster = e2.gt(best);
            best = L::select(faster, e2, best);
            best_at = L::select(faster, at, best_at);
            // Kernels without torques are disks (beta = 0): the host rotation does not depend
            // on the orientation, and this is the same number the formula gives for every
            // particle.
            let w = if K::TORQUES {
                host.omega_lanes(flow, at_k(ux), at_k(uy)) + at_k(tau) * mob_r
            } else {
                L::splat(w_disk)
            };
            vx.store(&mut fx[k..]);
            vy.store(&mut fy[k..]);
            w.store(&mut tau[k..]);
            sums = sums + (vx + vy + w);
            at = at + width;
            k += L::N;
        }
        // The lanes' bests in index order of their particles: the fastest, the first of equals.
        let (mut fastest, mut speed2) = (best_at.lane(0) as usize, best.lane(0));
        let mut check = sums.lane(0);
        for m in 1..L::N {
            let (s, i) = (best.lane(m), best_at.lane(m) as usize);
            if s > speed2 || (s == speed2 && i < fastest) {
                (fastest, speed2) = (i, s);
            }
            check += sums.lane(m);
        }
        for k in k..len {
            let (hx, hy) = flow.velocity(x[k], y[k]);
            let (mob_t, mob_r) = one(k);
            let (gx, gy) = if PAIRS {
                let g = (pairs[2 * k], pairs[2 * k + 1]);
                (pairs[2 * k], pairs[2 * k + 1]) = (0.0, 0.0);
                g
            } else {
                (fx[k], fy[k])
            };
            let (ex, ey) = (gx * mob_t, gy * mob_t);
            fx[k] = hx + ex;
            fy[k] = hy + ey;
            let e2 = ex * ex + ey * ey;
            if e2 > speed2 {
                (fastest, speed2) = (k, e2);
            }
            tau[k] = if K::TORQUES {
                host.omega(flow, ux[k], uy[k]) + tau[k] * mob_r
            } else {
                w_disk
            };
            check += fx[k] + fy[k] + tau[k];
        }
        Fastest {
            particle: first + fastest,
            speed2,
            check,
        }
    }
}

/// Rows per block of the force loops that compute each block's velocities as soon as its forces
/// are final: the nine columns of the block that the velocities read (18 KiB) stay in the
/// first-level cache until then.
pub const VELOCITY_BLOCK: usize = 256;

/// `rows` in consecutive blocks of at most [`VELOCITY_BLOCK`] rows.
pub fn blocks(rows: Range<usize>) -> impl Iterator<Item = Range<usize>> {
    rows.clone()
        .step_by(VELOCITY_BLOCK)
        .map(move |a| a..(a + VELOCITY_BLOCK).min(rows.end))
}

/// Runs tasks, each exactly once, possibly at the same time. Implemented by the caller (the
/// shell runs them on std threads); [`Serial`] runs them one after the other.
pub trait Executor: Sync {
    /// Workers a loop is split over (1 ..= [`MAX_WORKERS`]).
    fn workers(&self) -> usize;
    fn run<'t>(&self, tasks: &mut [Task<'t>], f: &(dyn Fn(&mut Task<'t>) + Sync));
}

/// Runs tasks one after the other (for tests: the split without threads).
pub struct Serial(pub usize);

impl Executor for Serial {
    fn workers(&self) -> usize {
        self.0
    }
    fn run<'t>(&self, tasks: &mut [Task<'t>], f: &(dyn Fn(&mut Task<'t>) + Sync)) {
        for t in tasks {
            f(t);
        }
    }
}

/// One worker's share of a parallel loop.
pub enum Task<'t> {
    Forces(ForceTask<'t>),
    Update(Chunk<'t>),
    /// A maximum over particles `.0`, written to `.1`.
    Largest(Range<usize>, f64),
    Rows(RowTask<'t>),
}

/// One worker's share of a neighbour-list build: its particles' rows, written into its share
/// of the pair buffer (`count` entries, which may exceed the share: then none past it is written).
pub struct RowTask<'t> {
    pub rows: Range<usize>,
    pub row_start: &'t mut [u32],
    pub pairs: &'t mut [u32],
    pub count: usize,
}

/// The largest of `f(range)` over contiguous ranges of particles 0..n, one per worker. `f` must
/// be a maximum over its range's particles that ignores NaN, so that any split gives the same
/// number (a maximum does not depend on the grouping).
pub fn largest(
    exec: Option<&dyn Executor>,
    n: usize,
    f: &(dyn Fn(Range<usize>) -> f64 + Sync),
) -> f64 {
    let workers = exec.map_or(1, |e| e.workers().clamp(1, MAX_WORKERS));
    let Some(exec) = exec.filter(|_| workers > 1) else {
        return f(0..n);
    };
    let mut tasks: heapless::Vec<Task<'_>, MAX_WORKERS> = heapless::Vec::new();
    for w in 0..workers {
        // Capacity MAX_WORKERS holds the at most MAX_WORKERS tasks.
        let _ = tasks.push(Task::Largest(n * w / workers..n * (w + 1) / workers, 0.0));
    }
    exec.run(&mut tasks, &|t| {
        if let Task::Largest(r, m) = t {
            *m = f(r.clone());
        }
    });
    let mut m = 0.0;
    for t in tasks.iter() {
        if let Task::Largest(_, v) = t {
            if *v > m {
                m = *v;
            }
        }
    }
    m
}

/// One worker's share of the state update: its particles' state columns.
pub struct Chunk<'t> {
    /// Index of the chunk's first particle.
    pub first: usize,
    pub x: &'t mut [f64],
    pub y: &'t mut [f64],
    pub ux: &'t mut [f64],
    pub uy: &'t mut [f64],
    pub angle: &'t mut [f64],
}

/// Runs `f` over the state columns in contiguous chunks, one per worker (one chunk without an
/// executor). For per-particle updates, whose results do not depend on the chunks.
#[inline(always)]
pub fn for_chunks<F: Fn(&mut Chunk<'_>) + Sync>(
    exec: Option<&dyn Executor>,
    cols: &mut ColumnsMut<'_>,
    f: &F,
) {
    let n = cols.x.len();
    let workers = exec.map_or(1, |e| e.workers().clamp(1, MAX_WORKERS));
    let mut rest = (
        &mut *cols.x,
        &mut *cols.y,
        &mut *cols.ux,
        &mut *cols.uy,
        &mut *cols.angle,
    );
    let mut tasks: heapless::Vec<Task<'_>, MAX_WORKERS> = heapless::Vec::new();
    for w in 0..workers {
        let (a, b) = (n * w / workers, n * (w + 1) / workers);
        let (x, x1) = core::mem::take(&mut rest.0).split_at_mut(b - a);
        let (y, y1) = core::mem::take(&mut rest.1).split_at_mut(b - a);
        let (ux, ux1) = core::mem::take(&mut rest.2).split_at_mut(b - a);
        let (uy, uy1) = core::mem::take(&mut rest.3).split_at_mut(b - a);
        let (angle, angle1) = core::mem::take(&mut rest.4).split_at_mut(b - a);
        rest = (x1, y1, ux1, uy1, angle1);
        let chunk = Chunk {
            first: a,
            x,
            y,
            ux,
            uy,
            angle,
        };
        // Capacity MAX_WORKERS holds the at most MAX_WORKERS tasks.
        let _ = tasks.push(Task::Update(chunk));
    }
    match exec {
        Some(e) if workers > 1 => e.run(&mut tasks, &|t: &mut Task<'_>| {
            if let Task::Update(c) = t {
                f(c)
            }
        }),
        // Called here, not through an executor, `f` is compiled into the caller (with its
        // instruction set).
        _ => {
            for t in tasks.iter_mut() {
                if let Task::Update(c) = t {
                    f(c)
                }
            }
        }
    }
}

/// A per-particle update of the state's columns, written once over the lane types: the same
/// operations lane by lane as one particle alone, so the same bits in any width.
pub(crate) trait LaneUpdate: Sync {
    /// Updates the chunk's particles, [`Lanes::N`] at a time, the last ones alone.
    fn chunk<L: Lanes>(&self, c: &mut Chunk<'_>);
}

/// [`for_chunks`] of an update in lanes: four at a time ([`F4`]) with `AVX2`, in a function
/// compiled for AVX2, else two ([`F2`]). The closure `for_chunks` calls is kept out of line by
/// the compiler, so without a function of its own the step's AVX2 copy ran it as baseline code
/// (two-operand SSE2, a copy before most operations: 16% of the disks' step, perf).
///
/// `AVX2` only from `Sim::advance_in::<_, true>`, which runs only below `Sim::advance_avx2`, on
/// a processor checked for it (hence crate-private).
#[inline(always)]
pub(crate) fn update_in_lanes<U: LaneUpdate, const AVX2: bool>(
    exec: Option<&dyn Executor>,
    cols: &mut ColumnsMut<'_>,
    update: &U,
    wide: bool,
) {
    #[cfg(not(all(target_arch = "x86_64", not(feature = "soft-float"))))]
    let _ = wide;
    for_chunks(exec, cols, &|c| {
        #[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
        if AVX2 && wide {
            // SAFETY: `wide` is set only on a processor checked for AVX-512F and DQ.
            #[allow(unsafe_code)]
            return unsafe { update_avx512(update, c) };
        }
        #[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
        if AVX2 {
            // SAFETY: with `AVX2` this runs below `Sim::advance_avx2` (above).
            #[allow(unsafe_code)]
            return unsafe { update_avx2(update, c) };
        }
        update.chunk::<F2>(c)
    })
}

/// [`update_in_lanes`]'s AVX2 chunk.
#[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
#[target_feature(enable = "avx2")]
#[inline(never)]
#[allow(unsafe_code)]
unsafe fn update_avx2<U: LaneUpdate>(update: &U, c: &mut Chunk<'_>) {
    update.chunk::<F4>(c)
}

/// [`update_in_lanes`]'s AVX-512 chunk (where `wide`).
#[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
#[target_feature(enable = "avx2,avx512f,avx512dq")]
#[inline(never)]
#[allow(unsafe_code)]
unsafe fn update_avx512<U: LaneUpdate>(update: &U, c: &mut Chunk<'_>) {
    update.chunk::<F8>(c)
}

/// One worker's share of the force loop: its particles' force (then velocity) columns.
pub struct ForceTask<'t> {
    pub rows: Range<usize>,
    /// Earlier rows that may hold pairs with these particles (see [`Split`]).
    pub incoming: &'t [Range<usize>],
    pub fx: &'t mut [f64],
    pub fy: &'t mut [f64],
    /// Empty for kernels without torques.
    pub tau: &'t mut [f64],
    pub result: Result<Fastest, TooClose>,
}

/// Most ranges of earlier rows a worker reads; past it the last range is widened.
pub const MAX_INCOMING: usize = 8;

/// Earlier rows closer than this to a range are joined to it (fewer, slightly longer ranges).
const INCOMING_GAP: usize = 64;

/// The split of one list build over the workers: each worker's particles and the ranges of
/// earlier rows that hold pairs with them (a superset: the pair loop still checks each j).
#[derive(Clone, Debug)]
pub struct Split {
    /// The list build and the worker count the split was made for.
    made_for: Option<(u64, usize)>,
    bounds: [usize; MAX_WORKERS + 1],
    incoming: [heapless::Vec<Range<usize>, MAX_INCOMING>; MAX_WORKERS],
}

impl Default for Split {
    fn default() -> Self {
        Split {
            made_for: None,
            bounds: [0; MAX_WORKERS + 1],
            incoming: core::array::from_fn(|_| heapless::Vec::new()),
        }
    }
}

impl Split {
    /// Makes the split for the list's rows unless it was made for this build (`build`, the
    /// list's build count) and worker count already: one pass over the list per build.
    pub fn update(&mut self, row_start: &[u32], nbrs: &[u32], workers: usize, build: u64) {
        let workers = workers.clamp(1, MAX_WORKERS);
        if self.made_for == Some((build, workers)) {
            return;
        }
        self.made_for = Some((build, workers));
        split_rows(row_start, workers, &mut self.bounds);
        for v in self.incoming.iter_mut() {
            v.clear();
        }
        let n = row_start.len() - 1;
        let mut owner = 0;
        for i in 0..n {
            while i >= self.bounds[owner + 1] {
                owner += 1;
            }
            let row = &nbrs[row_start[i] as usize..row_start[i + 1] as usize];
            // The row is in increasing order: walk the later workers along it.
            let mut w = owner;
            for &j in row {
                let j = j as usize;
                if j < self.bounds[w + 1] {
                    continue;
                }
                while j >= self.bounds[w + 1] {
                    w += 1;
                }
                add_row(&mut self.incoming[w], i);
            }
        }
    }

    /// Worker w's particles.
    pub fn rows(&self, w: usize) -> Range<usize> {
        self.bounds[w]..self.bounds[w + 1]
    }

    /// The ranges of earlier rows that hold worker w's particles.
    pub fn incoming(&self, w: usize) -> &[Range<usize>] {
        &self.incoming[w]
    }
}

/// Adds row i (at or after every range's rows) to a worker's incoming ranges.
fn add_row(v: &mut heapless::Vec<Range<usize>, MAX_INCOMING>, i: usize) {
    let full = v.is_full();
    if let Some(last) = v.last_mut() {
        if i < last.end + INCOMING_GAP || full {
            last.end = i + 1;
            return;
        }
    }
    // Not full (checked above).
    let _ = v.push(i..i + 1);
}

/// Splits particles 0..n into `workers` contiguous ranges of about equal work (listed pairs
/// plus particles): `bounds[w]..bounds[w + 1]` is worker w's.
pub fn split_rows(row_start: &[u32], workers: usize, bounds: &mut [usize; MAX_WORKERS + 1]) {
    let n = row_start.len() - 1;
    let total = row_start[n] as usize + n;
    bounds[0] = 0;
    let mut i = 0;
    for w in 1..workers {
        let goal = total * w / workers;
        while i < n && row_start[i] as usize + i < goal {
            i += 1;
        }
        bounds[w] = i;
    }
    bounds[workers] = n;
}

/// The elastic forces (and torques) of the listed contacts into fx, fy, tau and, with `vel`,
/// each block of rows' velocities as soon as its forces are final, split over the executor's
/// workers: the same bits as the serial loops.
/// `split` must have been updated for the pair loop's list and the executor's workers.
#[allow(unsafe_code)]
pub fn evaluate<K: PairKernel, const AVX2: bool>(
    exec: &dyn Executor,
    pl: &PairLoop<'_, K, AVX2>,
    split: &Split,
    vel: Option<&Velocities<'_>>,
    fx: &mut [f64],
    fy: &mut [f64],
    tau: &mut [f64],
) -> Result<Fastest, TooClose> {
    let n = pl.cols.x.len();
    let workers = exec.workers().clamp(1, MAX_WORKERS);
    debug_assert_eq!(split.made_for.map(|m| m.1), Some(workers));
    let mut tasks: heapless::Vec<Task<'_>, MAX_WORKERS> = heapless::Vec::new();
    let (mut fx_rest, mut fy_rest, mut tau_rest) = (&mut fx[..n], &mut fy[..n], &mut tau[..n]);
    for w in 0..workers {
        let rows = split.rows(w);
        let len = rows.len();
        let (a, b) = core::mem::take(&mut fx_rest).split_at_mut(len);
        let (c, d) = core::mem::take(&mut fy_rest).split_at_mut(len);
        let (e, g) = core::mem::take(&mut tau_rest).split_at_mut(len);
        (fx_rest, fy_rest, tau_rest) = (b, d, g);
        // Capacity MAX_WORKERS holds the at most MAX_WORKERS tasks.
        let _ = tasks.push(Task::Forces(ForceTask {
            rows,
            incoming: split.incoming(w),
            fx: a,
            fy: c,
            tau: e,
            result: Ok(Fastest::default()),
        }));
    }
    exec.run(&mut tasks, &|t| {
        if let Task::Forces(t) = t {
            #[cfg(target_arch = "x86_64")]
            if AVX2 {
                // SAFETY: AVX2 pair loops are made only below `Sim::advance_avx2`.
                return unsafe { work_avx2(pl, vel, t) };
            }
            work(pl, vel, t)
        }
    });
    let mut out = Fastest::default();
    // The first problem in the serial order: an earlier worker's rows come first.
    for t in tasks.iter() {
        if let Task::Forces(t) = t {
            out = out.then(t.result?);
        }
    }
    Ok(out)
}

/// [`work`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(unsafe_code)]
unsafe fn work_avx2<K: PairKernel, const AVX2: bool>(
    pl: &PairLoop<'_, K, AVX2>,
    vel: Option<&Velocities<'_>>,
    t: &mut ForceTask<'_>,
) {
    work(pl, vel, t)
}

/// One worker's forces and velocities (see the module text).
#[inline]
fn work<K: PairKernel, const AVX2: bool>(
    pl: &PairLoop<'_, K, AVX2>,
    vel: Option<&Velocities<'_>>,
    t: &mut ForceTask<'_>,
) {
    let (a, b) = (t.rows.start, t.rows.end);
    let (fx, fy, tau) = (&mut *t.fx, &mut *t.fy, &mut *t.tau);
    fx.fill(0.0);
    fy.fill(0.0);
    tau.fill(0.0);
    let own = |j: usize| j >= a && j < b;
    let mut earlier = Ok(());
    for rows in t.incoming {
        earlier = earlier.and_then(|()| {
            // The disks' loop in lanes where there is one (the same sums, see the serial loop).
            let central = pl.add_central_forces_to::<false, _>(rows.clone(), a, own, fx, fy);
            central.unwrap_or_else(|| {
                pl.add_forces(rows.clone(), own, |_, j, c| {
                    fx[j - a] -= c.force.x;
                    fy[j - a] -= c.force.y;
                    if K::TORQUES {
                        tau[j - a] += c.torque_j;
                    }
                })
            })
        });
    }
    let own_rows = |rows: Range<usize>, fx: &mut [f64], fy: &mut [f64], tau: &mut [f64]| {
        let later = |j: usize| j < b;
        let central = pl.add_central_forces_to::<true, _>(rows.clone(), a, later, fx, fy);
        central.unwrap_or_else(|| {
            pl.add_forces(
                rows,
                |_| true,
                |i, j, c| {
                    fx[i - a] += c.force.x;
                    fy[i - a] += c.force.y;
                    if K::TORQUES {
                        tau[i - a] += c.torque_i;
                    }
                    if later(j) {
                        fx[j - a] -= c.force.x;
                        fy[j - a] -= c.force.y;
                        if K::TORQUES {
                            tau[j - a] += c.torque_j;
                        }
                    }
                },
            )
        })
    };
    t.result = earlier.and_then(|()| {
        let Some(v) = vel else {
            return own_rows(a..b, fx, fy, tau).map(|()| Fastest::default());
        };
        // As in the serial loop, each block's velocities as soon as its forces are final: the
        // incoming rows are done, and no later own row adds to particles a..=i.
        let mut out = Fastest::default();
        for rows in blocks(a..b) {
            own_rows(rows.clone(), fx, fy, tau)?;
            let r = rows.start - a..rows.end - a;
            out = out.then(v.apply_block::<K, AVX2>(
                rows.start,
                &mut fx[r.clone()],
                &mut fy[r.clone()],
                &mut tau[r],
            ));
        }
        Ok(out)
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A half list (j > i in increasing order per row) from a little generator.
    fn list(n: usize, seed: u64, far: usize) -> ([u32; 2001], [u32; 20000]) {
        let (mut row_start, mut nbrs) = ([0u32; 2001], [0u32; 20000]);
        let mut state = seed;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as usize
        };
        let mut len = 0;
        for i in 0..n {
            row_start[i] = len as u32;
            let mut j = i;
            for _ in 0..next() % 6 {
                // Mostly near neighbours, some far ones (the periodic wrap).
                j += if next() % far == 0 {
                    1 + next() % n
                } else {
                    1 + next() % 40
                };
                if j >= n {
                    break;
                }
                nbrs[len] = j as u32;
                len += 1;
            }
        }
        row_start[n] = len as u32;
        (row_start, nbrs)
    }

    #[test]
    fn velocities_in_lanes_are_the_scalar_loop_s() {
        crate::lanes::in_each_lane_type!(velocities_in_lanes_of);
    }

    /// The velocities' bits, the first fastest particle (ties between lanes, with the last
    /// ones left to the scalar code, or none faster than zero) and a finite check, against the
    /// scalar loop of the formulas, for every count up to 13 (every tail), with and without
    /// torques, in lanes of type `L`.
    fn velocities_in_lanes_of<L: Lanes>() {
        let flow = HostFlow {
            gxx: 0.01,
            gxy: 0.3,
            gyx: -0.02,
        };
        let host = HostRotation::new(0.5);
        let mut uniform = crate::testing::uniform(0x9e37_79b9_7f4a_7c15);
        let mut next = move || uniform() - 0.5;
        const N: usize = 13;
        for case in 0..60 {
            let len = 1 + case % N;
            let col = |next: &mut dyn FnMut() -> f64| core::array::from_fn::<f64, N, _>(|_| next());
            let (x, y, ux, uy) = (
                col(&mut next),
                col(&mut next),
                col(&mut next),
                col(&mut next),
            );
            let (mut mob_t, mut mob_r) = (
                col(&mut next).map(|m| m + 1.0),
                col(&mut next).map(|m| m + 2.0),
            );
            let mut forces = [col(&mut next), col(&mut next), col(&mut next)];
            if case % 4 != 3 {
                // Equal mobilities and no force along y: equal forces make equal speeds.
                (mob_t, forces[1]) = ([1.5; N], [0.0; N]);
            }
            match case % 4 {
                // Every particle as fast as the first: the first wins.
                0 => forces[0] = [forces[0][0]; N],
                // Ties between the two lanes' bests and with the odd last particle: the first
                // of them wins.
                1 => {
                    forces[0] = forces[0].map(|f| 0.1 * f);
                    forces[0][len / 2] = 9.0;
                    forces[0][(len / 2 + 1).min(len - 1)] = -9.0;
                    forces[0][len - 1] = 9.0;
                }
                // No force: nobody is faster than zero, particle 0 is named.
                2 => forces[0] = [0.0; N],
                _ => {}
            }
            // In half the cases two sizes, whose mobilities the loop chooses by diameter: the
            // columns hold the same numbers, which the reference below reads.
            let by_size = case / 4 % 2 == 1;
            let diameter: [f64; N] = core::array::from_fn(|i| {
                if by_size && (i * 7 + case) % 3 == 0 {
                    1.4
                } else {
                    1.0
                }
            });
            let (small_t, big_t) = (mob_t[0], mob_t[1]);
            let mob_of = |d: f64| {
                if d > 1.0 {
                    (big_t, 2.9)
                } else {
                    (small_t, 2.2)
                }
            };
            let sizes = by_size.then(|| TwoSizes::of(&diameter, mob_of).expect("two sizes"));
            let sizes = sizes.as_ref();
            if by_size {
                for i in 0..N {
                    (mob_t[i], mob_r[i]) = mob_of(diameter[i]);
                }
            }
            let angle = [0.0; N];
            let v = Velocities {
                cols: Columns {
                    x: &x,
                    y: &y,
                    ux: &ux,
                    uy: &uy,
                    angle: &angle,
                    diameter: &diameter,
                },
                mob_t: &mob_t,
                mob_r: &mob_r,
                sizes,
                flow,
                host,
                wide: false,
            };
            // The rods, the disks, and the disks from force pairs (into zeroed columns, which
            // it only writes).
            for (torques, pairs) in [(true, false), (false, false), (false, true)] {
                let [mut fx, mut fy, mut tau] = forces;
                let mut paired = [0.0; 2 * N];
                for i in 0..N {
                    (paired[2 * i], paired[2 * i + 1]) = (fx[i], fy[i]);
                }
                let got = if torques {
                    v.apply::<crate::contact::Spherocylinder, L, false>(
                        0,
                        &mut [],
                        &mut fx[..len],
                        &mut fy[..len],
                        &mut tau[..len],
                    )
                } else if pairs {
                    let [mut vx, mut vy, mut w] = [[0.0; N]; 3];
                    let got = v.apply::<crate::contact::Disk, L, true>(
                        0,
                        &mut paired[..2 * len],
                        &mut vx[..len],
                        &mut vy[..len],
                        &mut w[..len],
                    );
                    // The pairs read are zero now (+0: -0 would not add as 0 does), the rest
                    // untouched.
                    for (k, p) in paired.iter().enumerate() {
                        let want = if k < 2 * len {
                            0.0
                        } else {
                            forces[k % 2][k / 2]
                        };
                        assert_eq!(p.to_bits(), want.to_bits(), "case {case} pair word {k}");
                    }
                    [fx, fy, tau] = [vx, vy, w];
                    got
                } else {
                    v.apply::<crate::contact::Disk, L, false>(
                        0,
                        &mut [],
                        &mut fx[..len],
                        &mut fy[..len],
                        &mut tau[..len],
                    )
                };
                let (mut fastest, mut speed2) = (0, 0.0);
                for i in 0..len {
                    let [fxi, fyi, ti] = forces.map(|f| f[i]);
                    let (hx, hy) = flow.velocity(x[i], y[i]);
                    let (ex, ey) = (fxi * mob_t[i], fyi * mob_t[i]);
                    let w = if torques {
                        host.omega(&flow, ux[i], uy[i]) + ti * mob_r[i]
                    } else {
                        host.omega(&flow, 1.0, 0.0)
                    };
                    let bits = [fx[i], fy[i], tau[i]].map(f64::to_bits);
                    assert_eq!(
                        bits,
                        [hx + ex, hy + ey, w].map(f64::to_bits),
                        "case {case} particle {i}, pairs {pairs}"
                    );
                    if ex * ex + ey * ey > speed2 {
                        (fastest, speed2) = (i, ex * ex + ey * ey);
                    }
                }
                assert_eq!(
                    (got.particle, got.speed2.to_bits()),
                    (fastest, speed2.to_bits()),
                    "case {case}"
                );
                assert!(got.check.is_finite());
            }
        }
    }

    /// Two sizes in either order, one size, and a third size (no choice by size then).
    #[test]
    fn two_sizes_are_found_in_any_order_and_a_third_one_refuses() {
        let mob = |d: f64| (1.0 / d, 2.0 / d);
        let two = TwoSizes {
            small: 1.0,
            small_mob: (1.0, 2.0),
            big_mob: (1.0 / 1.4, 2.0 / 1.4),
        };
        for d in [
            [1.0, 1.4, 1.0, 1.4],
            [1.4, 1.4, 1.0, 1.0],
            [1.4, 1.0, 1.4, 1.4],
        ] {
            assert_eq!(TwoSizes::of(&d, mob), Some(two), "{d:?}");
        }
        let one = TwoSizes::of(&[1.4; 3], mob).unwrap();
        assert_eq!(
            (one.small, one.small_mob, one.big_mob),
            (1.4, mob(1.4), mob(1.4))
        );
        for d in [[1.0, 1.4, 1.2], [1.2, 1.0, 1.4], [1.0, 1.0, 0.5]] {
            if d != [1.0, 1.0, 0.5] {
                assert_eq!(TwoSizes::of(&d, mob), None, "{d:?}");
            }
        }
        assert_eq!(
            TwoSizes::of(&[1.0, 1.0, 0.5], mob).map(|t| t.small),
            Some(0.5)
        );
        assert_eq!(TwoSizes::of(&[1.0, 1.4, 1.0, 0.5], mob), None);
        assert_eq!(TwoSizes::of(&[], mob), None);
    }

    #[test]
    fn incoming_ranges_cover_every_earlier_row_with_a_pair_of_the_worker() {
        let n = 2000;
        let mut widened = false;
        for (seed, far) in [(1, 1_000_000), (2, 50), (3, 7)] {
            let (row_start, nbrs) = list(n, seed, far);
            let (row_start, nbrs) = (&row_start[..=n], &nbrs[..]);
            for workers in 1..=MAX_WORKERS {
                let mut split = Split::default();
                split.update(row_start, nbrs, workers, 1);
                assert_eq!(split.rows(0).start, 0);
                assert_eq!(split.rows(workers - 1).end, n);
                for w in 0..workers {
                    let own = split.rows(w);
                    let inc = split.incoming(w);
                    widened |= inc.len() == MAX_INCOMING;
                    assert!(inc.windows(2).all(|p| p[0].end < p[1].start));
                    assert!(inc.last().is_none_or(|r| r.end <= own.start));
                    for i in 0..own.start {
                        let row = &nbrs[row_start[i] as usize..row_start[i + 1] as usize];
                        if row.iter().any(|&j| own.contains(&(j as usize))) {
                            assert!(
                                inc.iter().any(|r| r.contains(&i)),
                                "seed {seed}, {workers} workers: row {i} of worker {w} missed"
                            );
                        }
                    }
                }
            }
        }
        assert!(widened, "some worker's ranges were widened at the capacity");
    }

    /// A kernel under which every listed pair touches.
    #[derive(Clone, Copy)]
    struct Always;

    impl PairKernel for Always {
        const TORQUES: bool = false;
        fn reach(&self, _: f64, _: f64) -> f64 {
            1.0
        }
        fn contact(&self, _: DVec2, _: DVec2, _: DVec2, _: f64, _: f64) -> Option<Contact> {
            Some(Contact {
                force: DVec2::ZERO,
                torque_i: 0.0,
                torque_j: 0.0,
                r: 1.0,
                d: 1.0,
                arm_i: DVec2::ZERO,
            })
        }
    }

    /// Empties the rows `from..from + len` of each stretch of a list of n rows from [`list`].
    fn empty_rows(
        row_start: &mut [u32; 2001],
        nbrs: &mut [u32; 20000],
        n: usize,
        stretches: &[(usize, usize)],
    ) {
        for &(from, len) in stretches {
            for i in from..from + len {
                let cut = row_start[i + 1] - row_start[i];
                nbrs.copy_within(
                    row_start[i + 1] as usize..row_start[n] as usize,
                    row_start[i] as usize,
                );
                for r in &mut row_start[i + 1..=n] {
                    *r -= cut;
                }
            }
        }
    }

    #[test]
    fn the_flat_walk_shows_every_row_s_entries_in_order_across_long_empty_stretches() {
        use crate::neighbours::fill_advance;
        use crate::state::ColumnsMut;
        let n = 2000;
        let (mut row_start, mut nbrs) = list(n, 5, 30);
        // Empty stretches of 254, 255, 256 and 600 rows (the row step saturates at 255), and
        // the last rows empty.
        let stretches = [(100, 254), (400, 255), (700, 256), (1000, 600), (1900, 100)];
        empty_rows(&mut row_start, &mut nbrs, n, &stretches);
        let (row_start, nbrs) = (&row_start[..=n], &nbrs[..row_start[n] as usize]);
        let mut advance = [0u8; 20000];
        let advance = &mut advance[..nbrs.len()];
        fill_advance(row_start, advance);
        let mut arena = [0.0; 6 * 2000];
        let cols = ColumnsMut::split(&mut arena, n).unwrap();
        let pl: PairLoop<Always> = PairLoop {
            kernel: Always,
            bx: LeesEdwards::new(100.0, 0.0),
            cols: cols.view(),
            row_start,
            nbrs,
            advance,
            min_fraction: 0.0,
            wide: false,
        };
        let ranges = [
            0..n,
            0..1,
            99..355,
            100..354,
            353..356,
            399..655,
            650..1700,
            1899..n,
        ];
        for rows in ranges {
            for odd in [false, true] {
                let want = |j: usize| !odd || j % 2 == 1;
                let mut expected = [(0usize, 0usize); 20000];
                let mut len = 0;
                for i in rows.clone() {
                    for &j in &nbrs[row_start[i] as usize..row_start[i + 1] as usize] {
                        if want(j as usize) {
                            expected[len] = (i, j as usize);
                            len += 1;
                        }
                    }
                }
                let mut got = 0;
                pl.for_rows(rows.clone(), want, |i, j, _, _| {
                    assert_eq!((i, j), expected[got], "rows {rows:?}, entry {got}");
                    got += 1;
                })
                .unwrap();
                assert_eq!(got, len, "rows {rows:?}");
            }
        }
        // The walk met saturated steps and a fair number of entries.
        assert!(
            advance.contains(&u8::MAX) && nbrs.len() > 500,
            "{}",
            nbrs.len()
        );
    }

    /// The disks' loop in lanes against the one-entry loop of `Disk::listed`: the same force
    /// bits for every particle, over lists with long empty stretches (saturated row steps) and
    /// every length of the last group; and the same first pair too close (min_fraction 0.3),
    /// where the lanes then stop as the scalar loop does.
    fn central_forces_in_lanes_of<L: Lanes>() {
        use crate::contact::Disk;
        use crate::neighbours::fill_advance;
        use crate::state::ColumnsMut;
        let n = 2000;
        let mut uniform = crate::testing::uniform(0x2545_f491_4f6c_dd1d);
        let (mut row_start, mut nbrs) = list(n, 11, 25);
        empty_rows(&mut row_start, &mut nbrs, n, &[(300, 255), (800, 600)]);
        let mut arena = [0.0; 6 * 2000];
        let cols = ColumnsMut::split(&mut arena, n).unwrap();
        // A small sheared box: about one listed pair in eight touches, some across its sides.
        let bx = LeesEdwards::new(6.0, 0.3);
        for i in 0..n {
            cols.x[i] = 6.0 * uniform() - 3.0;
            cols.y[i] = 6.0 * uniform() - 3.0;
            cols.diameter[i] = if i % 3 == 0 { 1.4 } else { 1.0 };
        }
        let mut advance = [0u8; 20000];
        let (mut touching, mut saturated, mut tails) = (0, 0, 0u32);
        // The whole list, and the first rows ending in each other count of entries modulo 4.
        for row_end in (1..=n).rev() {
            let last = row_start[row_end] as usize;
            if row_end < n && tails & 1 << (last % 4) != 0 {
                continue;
            }
            tails |= 1 << (last % 4);
            let (rows, nbrs) = (&row_start[..=row_end], &nbrs[..last]);
            let advance = &mut advance[..nbrs.len()];
            fill_advance(rows, advance);
            saturated += advance.iter().filter(|&&s| s == u8::MAX).count();
            for min_fraction in [0.0, 0.3] {
                let pl: PairLoop<Disk> = PairLoop {
                    kernel: Disk,
                    bx,
                    cols: cols.view(),
                    row_start: rows,
                    nbrs,
                    advance,
                    min_fraction,
                    wide: false,
                };
                let ([mut fx, mut fy], mut g) = ([[0.0; 2000]; 2], [0.0; 4000]);
                let scalar = pl.add_forces(
                    0..row_end,
                    |_| true,
                    |i, j, c| {
                        fx[i] += c.force.x;
                        fy[i] += c.force.y;
                        fx[j] -= c.force.x;
                        fy[j] -= c.force.y;
                        touching += (c.force.x != 0.0) as usize;
                    },
                );
                // The serial loop adds into force pairs.
                let lanes = pl.central_forces_in_lanes::<L, true, true, _>(
                    0..row_end,
                    0,
                    |_| true,
                    &mut g,
                    &mut [],
                );
                let bits = |r: Result<(), TooClose>| r.map_err(|(i, j, o)| (i, j, o.to_bits()));
                assert_eq!(bits(lanes), bits(scalar), "last entry {last}");
                assert_eq!(scalar.is_err(), min_fraction > 0.0, "last entry {last}");
                if scalar.is_ok() {
                    for i in 0..n {
                        assert_eq!(
                            [g[2 * i], g[2 * i + 1]].map(f64::to_bits),
                            [fx[i], fy[i]].map(f64::to_bits),
                            "particle {i}, last entry {last}"
                        );
                    }
                }
                if row_end < n {
                    continue;
                }
                // One worker of the parallel loop, particles a..b (see `work`): the earlier
                // rows' pairs with j among them, then its own rows, j-side only for j < b.
                let (a, b) = (700, 1500);
                let own = |j: usize| j >= a && j < b;
                let later = |j: usize| j < b;
                let ([mut fx, mut fy], [mut gx, mut gy]) = ([[0.0; 800]; 2], [[0.0; 800]; 2]);
                let scalar = pl
                    .add_forces(0..a, own, |_, j, c| {
                        fx[j - a] -= c.force.x;
                        fy[j - a] -= c.force.y;
                    })
                    .and_then(|()| {
                        pl.add_forces(
                            a..b,
                            |_| true,
                            |i, j, c| {
                                fx[i - a] += c.force.x;
                                fy[i - a] += c.force.y;
                                if later(j) {
                                    fx[j - a] -= c.force.x;
                                    fy[j - a] -= c.force.y;
                                }
                            },
                        )
                    });
                let lanes = pl
                    .central_forces_in_lanes::<L, false, false, _>(0..a, a, own, &mut gx, &mut gy)
                    .and_then(|()| {
                        pl.central_forces_in_lanes::<L, false, true, _>(
                            a..b,
                            a,
                            later,
                            &mut gx,
                            &mut gy,
                        )
                    });
                assert_eq!(bits(lanes), bits(scalar), "one worker's rows");
                assert_eq!(scalar.is_err(), min_fraction > 0.0, "one worker's rows");
                if scalar.is_ok() {
                    for k in 0..b - a {
                        assert_eq!(
                            [gx[k], gy[k]].map(f64::to_bits),
                            [fx[k], fy[k]].map(f64::to_bits),
                            "particle {}, one worker's rows",
                            a + k
                        );
                    }
                    assert!(fx.iter().any(|&f| f != 0.0));
                }
            }
        }
        assert!(
            touching > 1000 && saturated > 0 && tails == 0b1111,
            "{touching} {saturated} {tails:b}"
        );
    }

    #[test]
    fn the_disks_lanes_add_the_scalar_loop_s_forces() {
        crate::lanes::in_each_lane_type!(central_forces_in_lanes_of);
    }

    /// Eight particles of diameter 1 side by side along x, 0.9 apart (only neighbours touch),
    /// oriented along y, in a box of side 8 without strain.
    fn in_a_row(arena: &mut [f64; 6 * 8]) -> (crate::state::ColumnsMut<'_>, LeesEdwards) {
        let cols = crate::state::ColumnsMut::split(arena, 8).unwrap();
        for i in 0..8 {
            cols.x[i] = 0.9 * i as f64 - 3.0;
            cols.uy[i] = 1.0;
            cols.diameter[i] = 1.0;
        }
        (cols, LeesEdwards::new(8.0, 0.0))
    }

    /// Runs a pair loop of [`in_a_row`]'s particles that adds the x forces to the given column:
    /// it must panic exactly when `corrupt`, and else give particle 0 and 1 their contact's
    /// push (and 2 none: only the pair 0.9 apart touches).
    fn stops_if(corrupt: bool, what: &str, run: impl FnOnce(&mut [f64; 8])) {
        extern crate std;
        use std::panic::{catch_unwind, AssertUnwindSafe};
        let mut fx = [0.0; 8];
        let stopped = catch_unwind(AssertUnwindSafe(|| run(&mut fx))).is_err();
        assert_eq!(stopped, corrupt, "{what}");
        if !corrupt {
            assert!(fx[0] < 0.0 && fx[1] > 0.0 && fx[2] == 0.0, "{what}: {fx:?}");
        }
    }

    /// The disks' lane loop reads and adds without index checks, on the strength of one check
    /// per group: a list entry beyond the particles, or row steps that walk past the last row,
    /// must stop it with a panic (and not read or write outside the columns).
    fn a_corrupt_list_stops_the_disks_lanes_of<L: Lanes>() {
        extern crate std;
        use crate::contact::Disk;
        let n = 8;
        let mut arena = [0.0; 6 * 8];
        let (cols, bx) = in_a_row(&mut arena);
        // Row 0 holds four entries, the rest none. Good: j = 1, 2, 3, 4 and steps 0, 0, 0, 0.
        let row_start = [0, 4, 4, 4, 4, 4, 4, 4, 4];
        let cases: [([u32; 4], [u8; 4], bool); 3] = [
            ([1, 2, 3, 4], [0; 4], false),
            ([1, 2, 3, 8], [0; 4], true),
            ([1, 2, 3, 4], [0, 200, 0, 0], true),
        ];
        for (nbrs, advance, corrupt) in cases {
            let pl: PairLoop<Disk> = PairLoop {
                kernel: Disk,
                bx,
                cols: cols.view(),
                row_start: &row_start,
                nbrs: &nbrs,
                advance: &advance,
                min_fraction: 0.0,
                wide: false,
            };
            stops_if(corrupt, &std::format!("{nbrs:?} {advance:?}"), |fx| {
                // The serial loop adds into force pairs: their x.
                let mut pairs = [0.0; 16];
                let _ = pl.central_forces_in_lanes::<L, true, true, _>(
                    0..n,
                    0,
                    |_| true,
                    &mut pairs,
                    &mut [],
                );
                for i in 0..n {
                    fx[i] = pairs[2 * i];
                }
            });
        }
    }

    #[test]
    fn a_corrupt_list_stops_the_disks_lanes() {
        crate::lanes::in_each_lane_type!(a_corrupt_list_stops_the_disks_lanes_of);
    }

    /// The rods' lane loop reads the orientations and diameters of its batch's pairs without
    /// index checks, as every pair in the batch was made from checked reads of its positions
    /// ([`Batch`]): a list entry beyond the particles must stop the loop with a panic before
    /// it reaches the batch, with and without the sift, and a good list gives the touching pair's
    /// force.
    fn a_corrupt_list_stops_the_rods_lanes_of<L: Lanes>() {
        extern crate std;
        use crate::contact::Spherocylinder;
        use crate::neighbours::fill_advance;
        let n = 8;
        let mut arena = [0.0; 6 * 8];
        let (cols, bx) = in_a_row(&mut arena);
        // Row 0 holds five entries (a whole group of four and one more), the rest none.
        let row_start = [0, 5, 5, 5, 5, 5, 5, 5, 5];
        let mut advance = [0u8; 5];
        fill_advance(&row_start, &mut advance);
        for sift in [false, true] {
            for (nbrs, corrupt) in [([1, 2, 3, 4, 5], false), ([1, 2, 3, 4, 8], true)] {
                let pl: PairLoop<_> = PairLoop {
                    kernel: Spherocylinder::new(1.0).in_lanes(sift),
                    bx,
                    cols: cols.view(),
                    row_start: &row_start,
                    nbrs: &nbrs,
                    advance: &advance,
                    min_fraction: 0.0,
                    wide: false,
                };
                stops_if(corrupt, &std::format!("sift {sift}, {nbrs:?}"), |fx| {
                    let _ = pl.rows_in_lanes::<L, _, _>(
                        0..n,
                        |_| true,
                        // Adds that never panic: only the loop may stop the run.
                        |i, j, c| {
                            if let Some(f) = fx.get_mut(i) {
                                *f += c.force.x;
                            }
                            if let Some(f) = fx.get_mut(j) {
                                *f -= c.force.x;
                            }
                        },
                    );
                });
            }
        }
    }

    #[test]
    fn a_corrupt_list_stops_the_rods_lanes() {
        crate::lanes::in_each_lane_type!(a_corrupt_list_stops_the_rods_lanes_of);
    }

    /// The lane loop's sift compares with (di + dj) times the kernel's reach per diameter sum
    /// and the margin: that must cover the kernel's own reach (else it would drop touching
    /// pairs), and by no more than the margin and a few roundings.
    #[test]
    fn the_sift_covers_the_kernel_reach_by_the_margin() {
        use crate::contact::Spherocylinder;
        let mut uniform = crate::testing::uniform(0x9e37_79b9_7f4a_7c15);
        for alpha in [0.0, 0.001, 0.25, 1.0, 3.0, 10.0] {
            let k = Spherocylinder::new(alpha).in_lanes(true);
            let per_sum = k.sifts().expect("a kernel in lanes with sift sifts") * REACH_MARGIN;
            for m in 0..20000 {
                let (di, dj) = match m {
                    0 => (1.0, 1.0),
                    1 => (1.0, 1.4),
                    2 => (1.4, 1.4),
                    _ => (0.1 + 10.0 * uniform(), 0.1 + 10.0 * uniform()),
                };
                let (reach, sift) = (k.reach(di, dj), per_sum * (di + dj));
                assert!(
                    sift >= reach && sift <= reach * (REACH_MARGIN + 1e-15),
                    "alpha {alpha}, d {di} {dj}: sift {sift}, reach {reach}"
                );
            }
        }
        assert!(Spherocylinder::new(0.001).in_lanes(false).sifts().is_none());
    }

    #[test]
    fn a_split_is_remade_only_for_a_new_build_or_worker_count() {
        let (row_start, nbrs) = list(2000, 4, 30);
        let mut split = Split::default();
        split.update(&row_start[..=2000], &nbrs, 4, 7);
        let before = split.rows(1);
        // A different list under the same build number is not looked at.
        split.update(&[0, 0], &[], 4, 7);
        assert_eq!(split.rows(1), before);
        split.update(&[0, 0], &[], 4, 8);
        assert_eq!(split.rows(3), 0..1);
    }
}
