//! The pair loop, and its deterministic split over workers (DESIGN.md rule 2).
//!
//! [`PairLoop::for_rows`] walks the half list's rows in order and shows each overlapping pair
//! to a closure: the serial force loop adds the contact to both particles at once.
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
//! for any number of workers. The pairs across a range boundary are computed by both workers, and
//! a worker reads the earlier rows' lists, which is cheap next to the contacts themselves. The
//! particles are in spatial order, so few pairs cross. The core stays free of threads: the caller
//! lends an [`Executor`] that runs the tasks, for instance on std threads.

use core::ops::Range;

use glam::DVec2;

use crate::contact::{Contact, PairKernel};
use crate::dynamics::{HostFlow, HostRotation};
use crate::lees_edwards::LeesEdwards;
use crate::state::{Columns, ColumnsMut};

/// Most workers of one parallel loop.
pub const MAX_WORKERS: usize = 16;

/// A pair closer than the overlap limit: (i, j, overlap 1 - r/d).
pub type TooClose = (usize, usize, f64);

/// What the pair loop reads: the state's columns and the half list's rows.
pub struct PairLoop<'c, K: PairKernel> {
    pub kernel: K,
    pub bx: LeesEdwards,
    pub cols: Columns<'c>,
    pub row_start: &'c [u32],
    pub nbrs: &'c [u32],
    /// Pairs with r below this fraction of d stop the loop.
    pub min_fraction: f64,
}

impl<K: PairKernel> PairLoop<'_, K> {
    /// Shows every listed overlapping pair (i, j) of the rows `rows` with `want(j)`, in order,
    /// to `f` with its minimum-image vector from i to j; stops at the first pair closer than the
    /// overlap limit.
    #[inline(always)]
    pub fn for_rows<W: Fn(usize) -> bool, F: FnMut(usize, usize, DVec2, &Contact)>(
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
        for i in rows {
            let (xi, yi, di) = (x[i], y[i], dia[i]);
            let ui = DVec2::new(ux[i], uy[i]);
            let row = &self.nbrs[self.row_start[i] as usize..self.row_start[i + 1] as usize];
            for &j in row {
                let j = j as usize;
                // The list holds indices below n; this check lets the compiler drop the others.
                assert!(j < n);
                if !want(j) {
                    continue;
                }
                let (dx, dy) = self.bx.separation(xi, yi, x[j], y[j]);
                let dr = DVec2::new(dx, dy);
                let uj = DVec2::new(ux[j], uy[j]);
                if let Some(c) = self.kernel.contact(dr, ui, uj, di, dia[j]) {
                    if c.r < self.min_fraction * c.d {
                        return Err((i, j, c.overlap()));
                    }
                    f(i, j, dr, &c);
                }
            }
        }
        Ok(())
    }
}

/// What the velocity loop reads: V = host flow + mobility times the elastic force (and the
/// same for the rotation), in place of the forces.
pub struct Velocities<'c> {
    pub cols: Columns<'c>,
    pub mob_t: &'c [f64],
    pub mob_r: &'c [f64],
    pub flow: HostFlow,
    pub host: HostRotation,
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
    /// Turns the forces (fx, fy, tau) of particles first.. (the slices' range) into velocities.
    #[inline(always)]
    pub fn apply<K: PairKernel>(
        &self,
        first: usize,
        fx: &mut [f64],
        fy: &mut [f64],
        tau: &mut [f64],
    ) -> Fastest {
        let len = fx.len();
        let r = first..first + len;
        let (x, y, ux, uy) = (
            &self.cols.x[r.clone()],
            &self.cols.y[r.clone()],
            &self.cols.ux[r.clone()],
            &self.cols.uy[r.clone()],
        );
        let (mob_t, mob_r) = (&self.mob_t[r.clone()], &self.mob_r[r]);
        let (fy, tau) = (&mut fy[..len], &mut tau[..len]);
        let (flow, host) = (&self.flow, &self.host);
        let mut check = 0.0;
        let (mut fastest, mut speed2) = (0, 0.0);
        // Kernels without torques are disks (beta = 0): the host rotation does not depend on the
        // orientation, and this is the same number the formula gives for every particle.
        let w_disk = host.omega(flow, 1.0, 0.0);
        for i in 0..len {
            let (hx, hy) = flow.velocity(x[i], y[i]);
            let (ex, ey) = (fx[i] * mob_t[i], fy[i] * mob_t[i]);
            fx[i] = hx + ex;
            fy[i] = hy + ey;
            let e2 = ex * ex + ey * ey;
            if e2 > speed2 {
                (fastest, speed2) = (i, e2);
            }
            tau[i] = if K::TORQUES {
                host.omega(flow, ux[i], uy[i]) + tau[i] * mob_r[i]
            } else {
                w_disk
            };
            check += fx[i] + fy[i] + tau[i];
        }
        Fastest {
            particle: first + fastest,
            speed2,
            check,
        }
    }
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
pub fn for_chunks(
    exec: Option<&dyn Executor>,
    cols: &mut ColumnsMut<'_>,
    f: &(dyn Fn(&mut Chunk<'_>) + Sync),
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
    let run = |t: &mut Task<'_>| {
        if let Task::Update(c) = t {
            f(c)
        }
    };
    match exec {
        Some(e) if workers > 1 => e.run(&mut tasks, &run),
        _ => Serial(1).run(&mut tasks, &run),
    }
}

/// One worker's share of the force loop: its particles' force (then velocity) columns.
pub struct ForceTask<'t> {
    pub rows: Range<usize>,
    pub fx: &'t mut [f64],
    pub fy: &'t mut [f64],
    /// Empty for kernels without torques.
    pub tau: &'t mut [f64],
    pub result: Result<Fastest, TooClose>,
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

/// The elastic forces (and torques) of the listed contacts into fx, fy, tau, then, with `vel`,
/// the velocities, split over the executor's workers: the same bits as the serial loops.
pub fn evaluate<K: PairKernel>(
    exec: &dyn Executor,
    pl: &PairLoop<'_, K>,
    vel: Option<&Velocities<'_>>,
    fx: &mut [f64],
    fy: &mut [f64],
    tau: &mut [f64],
) -> Result<Fastest, TooClose> {
    let n = pl.cols.x.len();
    let workers = exec.workers().clamp(1, MAX_WORKERS);
    let mut bounds = [0usize; MAX_WORKERS + 1];
    split_rows(pl.row_start, workers, &mut bounds);
    let mut tasks: heapless::Vec<Task<'_>, MAX_WORKERS> = heapless::Vec::new();
    let (mut fx_rest, mut fy_rest, mut tau_rest) = (&mut fx[..n], &mut fy[..n], &mut tau[..n]);
    for w in 0..workers {
        let len = bounds[w + 1] - bounds[w];
        let (a, b) = core::mem::take(&mut fx_rest).split_at_mut(len);
        let (c, d) = core::mem::take(&mut fy_rest).split_at_mut(len);
        let (e, g) = core::mem::take(&mut tau_rest).split_at_mut(len);
        (fx_rest, fy_rest, tau_rest) = (b, d, g);
        // Capacity MAX_WORKERS holds the at most MAX_WORKERS tasks.
        let _ = tasks.push(Task::Forces(ForceTask {
            rows: bounds[w]..bounds[w + 1],
            fx: a,
            fy: c,
            tau: e,
            result: Ok(Fastest::default()),
        }));
    }
    exec.run(&mut tasks, &|t| {
        if let Task::Forces(t) = t {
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

/// One worker's forces and velocities (see the module text).
fn work<K: PairKernel>(pl: &PairLoop<'_, K>, vel: Option<&Velocities<'_>>, t: &mut ForceTask<'_>) {
    let (a, b) = (t.rows.start, t.rows.end);
    let (fx, fy, tau) = (&mut *t.fx, &mut *t.fy, &mut *t.tau);
    fx.fill(0.0);
    fy.fill(0.0);
    tau.fill(0.0);
    let own = |j: usize| j >= a && j < b;
    let earlier = pl.for_rows(0..a, own, |_, j, _, c| {
        fx[j - a] -= c.force.x;
        fy[j - a] -= c.force.y;
        if K::TORQUES {
            tau[j - a] += c.torque_j;
        }
    });
    let result = earlier.and_then(|()| {
        pl.for_rows(
            a..b,
            |_| true,
            |i, j, _, c| {
                fx[i - a] += c.force.x;
                fy[i - a] += c.force.y;
                if K::TORQUES {
                    tau[i - a] += c.torque_i;
                }
                if j < b {
                    fx[j - a] -= c.force.x;
                    fy[j - a] -= c.force.y;
                    if K::TORQUES {
                        tau[j - a] += c.torque_j;
                    }
                }
            },
        )
    });
    t.result = result.map(|()| match vel {
        Some(v) => v.apply::<K>(a, fx, fy, tau),
        None => Fastest::default(),
    });
}
