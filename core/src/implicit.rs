//! The linearly implicit Euler step: stable on stiff overlaps far past the explicit limit.
//!
//! Backward Euler, q1 = q0 + dt [v_host(q0) + M F(q1)], with the host flow kept explicit (it is
//! not stiff: its rate is gdot) and the elastic force linearised about q0 with the Gauss-Newton
//! contact Hessian H = sum over contacts of U''(r) g g^T, g = dr/dq. For the harmonic law
//! U = (k_e/2)(1 - r/d)^2, U'' = k_e/d^2, and g is the force and torques of the contact divided by
//! the force magnitude (the envelope theorem makes the spine arms exact). H is the normal,
//! positive part of the true Hessian; what it leaves out is of order U'(r)/r, the force over the
//! distance, which vanishes as the overlap does. For a head-on disk pair it is the whole Hessian,
//! so there the step is exactly implicit Euler.
//!
//! With y the displacement of the step less its affine (host-flow) translation, the step solves
//!   (M^-1 + dt H) y = dt F(q0) - dt H a,
//! a the affine relative displacement of each contact over the step (through the Lees-Edwards
//! image, per pair). The matrix is symmetric positive definite; it is solved by conjugate gradients
//! with a Jacobi preconditioner, started from the explicit Euler displacement, in a fixed order of
//! operations (bit-reproducible like everything else).

use crate::contact::Contact;
use crate::dynamics::HostFlow;
use crate::error::Error;
use crate::observe::{Pair, PairObserver};
use glam::DVec2;

/// Words per recorded contact: sqrt(U'') (n_x, n_y, a_i, a_j) and the affine gap change term.
pub const CONTACT_F64: usize = 5;
/// Indices per recorded contact: i, j.
pub const CONTACT_U32: usize = 2;
/// Contacts per particle the lent contact list holds by default (a half list: Z/2 each).
pub const DEFAULT_CONTACTS_PER_PARTICLE: usize = 4;
/// Conjugate gradients stop when the preconditioned residual norm falls below this fraction of
/// the right-hand side's.
pub const SOLVE_TOLERANCE: f64 = 1e-10;
/// Conjugate-gradient iterations before the step gives up (a well-posed step needs far fewer).
pub const MAX_ITERATIONS: usize = 1000;

/// Records the linearisation of each contact of a force evaluation.
pub struct Recorder<'r> {
    pub ij: &'r mut [u32],
    pub g: &'r mut [f64],
    pub count: usize,
    /// Contacts that did not fit (the list is then unusable; the step reports the need).
    pub overflow: usize,
    pub flow: HostFlow,
    pub dt: f64,
}

impl PairObserver for Recorder<'_> {
    const ACTIVE: bool = true;

    #[inline]
    fn contact(&mut self, pair: &Pair, c: &Contact) {
        let (i, j, dr) = (pair.i, pair.j, pair.dr);
        // Zero force: crossed spines or coincident centres, where the energy is flat (H = 0).
        let f = c.magnitude();
        if c.force == DVec2::ZERO || f <= 0.0 {
            return;
        }
        let k = self.count;
        if (k + 1) * CONTACT_U32 > self.ij.len() {
            self.overflow += 1;
            return;
        }
        let s = crate::lanes::sqrt(crate::K_E) / c.d / f;
        let (nx, ny) = (s * c.force.x, s * c.force.y);
        // Affine relative displacement of i against the image of j over the step: dt G (r_i - r_j).
        let (ax, ay) = self.flow.velocity(-dr.x, -dr.y);
        let g = &mut self.g[k * CONTACT_F64..(k + 1) * CONTACT_F64];
        g[0] = nx;
        g[1] = ny;
        g[2] = s * c.torque_i;
        g[3] = s * c.torque_j;
        g[4] = self.dt * (nx * ax + ny * ay);
        self.ij[k * CONTACT_U32] = i as u32;
        self.ij[k * CONTACT_U32 + 1] = j as u32;
        self.count = k + 1;
    }
}

/// Passes each pair to two observers in turn.
pub struct Both<'o, A, B>(pub &'o mut A, pub &'o mut B);

impl<A: PairObserver, B: PairObserver> PairObserver for Both<'_, A, B> {
    const ACTIVE: bool = A::ACTIVE || B::ACTIVE;
    #[inline(always)]
    fn contact(&mut self, pair: &Pair, c: &Contact) {
        if A::ACTIVE {
            self.0.contact(pair, c);
        }
        if B::ACTIVE {
            self.1.contact(pair, c);
        }
    }
}

/// The recorded contacts and what the solve needs per particle.
pub struct System<'s> {
    pub ij: &'s [u32],
    pub g: &'s [f64],
    pub count: usize,
    /// Mobilities, translational and rotational (M, whose inverse A holds).
    pub mt: &'s [f64],
    pub mr: &'s [f64],
    pub dt: f64,
}

/// A vector of the solve: translations x, y and rotations of every particle.
pub struct Vec3<'v> {
    pub x: &'v mut [f64],
    pub y: &'v mut [f64],
    pub t: &'v mut [f64],
}

impl Vec3<'_> {
    fn fill(&mut self, v: f64) {
        self.x.fill(v);
        self.y.fill(v);
        self.t.fill(v);
    }
}

impl System<'_> {
    /// out += scale H v (+ scale H a when `affine`): a sweep over the contacts in recorded order.
    fn add_h(&self, v: &Vec3<'_>, affine: bool, scale: f64, out: &mut Vec3<'_>) {
        for k in 0..self.count {
            let (i, j) = (
                self.ij[k * CONTACT_U32] as usize,
                self.ij[k * CONTACT_U32 + 1] as usize,
            );
            let g = &self.g[k * CONTACT_F64..(k + 1) * CONTACT_F64];
            let mut s = g[0] * (v.x[i] - v.x[j]) + g[1] * (v.y[i] - v.y[j]) + g[2] * v.t[i];
            s += g[3] * v.t[j];
            if affine {
                s += g[4];
            }
            let s = scale * s;
            out.x[i] += s * g[0];
            out.y[i] += s * g[1];
            out.t[i] += s * g[2];
            out.x[j] -= s * g[0];
            out.y[j] -= s * g[1];
            out.t[j] += s * g[3];
        }
    }

    /// out = A v = M^-1 v + dt H v.
    fn apply(&self, v: &Vec3<'_>, out: &mut Vec3<'_>) {
        for i in 0..v.x.len() {
            out.x[i] = v.x[i] / self.mt[i];
            out.y[i] = v.y[i] / self.mt[i];
            out.t[i] = v.t[i] / self.mr[i];
        }
        self.add_h(v, false, self.dt, out);
    }

    /// The Jacobi preconditioner, diag(A), into `d`.
    fn diagonal(&self, d: &mut Vec3<'_>) {
        for i in 0..d.x.len() {
            d.x[i] = 1.0 / self.mt[i];
            d.y[i] = 1.0 / self.mt[i];
            d.t[i] = 1.0 / self.mr[i];
        }
        for k in 0..self.count {
            let (i, j) = (
                self.ij[k * CONTACT_U32] as usize,
                self.ij[k * CONTACT_U32 + 1] as usize,
            );
            let g = &self.g[k * CONTACT_F64..(k + 1) * CONTACT_F64];
            let (gx, gy) = (self.dt * g[0] * g[0], self.dt * g[1] * g[1]);
            d.x[i] += gx;
            d.y[i] += gy;
            d.t[i] += self.dt * g[2] * g[2];
            d.x[j] += gx;
            d.y[j] += gy;
            d.t[j] += self.dt * g[3] * g[3];
        }
    }

    /// Solves A y = b for the step, with `y` holding the explicit Euler displacement on entry
    /// (then b = M^-1 y - dt H a) and the solution on return. Returns the iterations used.
    pub fn solve(&self, y: &mut Vec3<'_>, work: [Vec3<'_>; 4], step: u64) -> Result<usize, Error> {
        let [mut r, mut p, mut ap, mut d] = work;
        self.diagonal(&mut d);
        // r = b - A y0 = -dt H (y0 + a).
        r.fill(0.0);
        self.add_h(y, true, -self.dt, &mut r);
        // |b|^2 in the preconditioned norm sets the scale of the stopping test; b = M^-1 y0 - dt H a,
        // and H a alone is H applied to a zero displacement with the affine term.
        ap.fill(0.0);
        p.fill(0.0);
        self.add_h(&p, true, -self.dt, &mut ap);
        let n = y.x.len();
        let mut bb = 0.0;
        for i in 0..n {
            let bx = y.x[i] / self.mt[i] + ap.x[i];
            let by = y.y[i] / self.mt[i] + ap.y[i];
            let bt = y.t[i] / self.mr[i] + ap.t[i];
            bb += bx * bx / d.x[i] + by * by / d.y[i] + bt * bt / d.t[i];
        }
        let stop = SOLVE_TOLERANCE * SOLVE_TOLERANCE * bb;
        let mut rz = 0.0;
        for i in 0..n {
            p.x[i] = r.x[i] / d.x[i];
            p.y[i] = r.y[i] / d.y[i];
            p.t[i] = r.t[i] / d.t[i];
            rz += r.x[i] * p.x[i] + r.y[i] * p.y[i] + r.t[i] * p.t[i];
        }
        for iteration in 0..MAX_ITERATIONS {
            if rz.is_nan() {
                break;
            }
            if rz <= stop {
                return Ok(iteration);
            }
            self.apply(&p, &mut ap);
            let mut pap = 0.0;
            for i in 0..n {
                pap += p.x[i] * ap.x[i] + p.y[i] * ap.y[i] + p.t[i] * ap.t[i];
            }
            let alpha = rz / pap;
            let mut rz_new = 0.0;
            for i in 0..n {
                y.x[i] += alpha * p.x[i];
                y.y[i] += alpha * p.y[i];
                y.t[i] += alpha * p.t[i];
                r.x[i] -= alpha * ap.x[i];
                r.y[i] -= alpha * ap.y[i];
                r.t[i] -= alpha * ap.t[i];
                rz_new += r.x[i] * r.x[i] / d.x[i] + r.y[i] * r.y[i] / d.y[i];
                rz_new += r.t[i] * r.t[i] / d.t[i];
            }
            let beta = rz_new / rz;
            for i in 0..n {
                p.x[i] = r.x[i] / d.x[i] + beta * p.x[i];
                p.y[i] = r.y[i] / d.y[i] + beta * p.y[i];
                p.t[i] = r.t[i] / d.t[i] + beta * p.t[i];
            }
            rz = rz_new;
        }
        Err(Error::LinearSolve {
            step,
            iterations: MAX_ITERATIONS,
            residual: crate::lanes::sqrt(rz / bb),
        })
    }
}
