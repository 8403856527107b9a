//! Observers: fed by a step, never owning state (MODEL.md section 5).
//!
//! Pair observers see each overlapping pair during the force loop of the first stage of an
//! observed step, in the canonical pair order, so their sums are as reproducible as the forces.
//! Steps that nobody observes use [`NoObserver`], which the compiler removes entirely.

use glam::DVec2;

use crate::contact::Contact;
pub use crate::contact::CROSSING_FRACTION;
use crate::state::Columns;

/// Who the two particles of a contact are and where: i < j, `dr` the minimum-image vector from
/// i to j, their orientations and diameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pair {
    pub i: usize,
    pub j: usize,
    pub dr: DVec2,
    pub ui: DVec2,
    pub uj: DVec2,
    pub di: f64,
    pub dj: f64,
}

/// Receives every overlapping pair (i < j) of a force evaluation.
pub trait PairObserver {
    /// False lets the pair loop skip the call (and everything only it needs).
    const ACTIVE: bool;
    fn contact(&mut self, pair: &Pair, c: &Contact);
}

/// Observes nothing.
pub struct NoObserver;

impl PairObserver for NoObserver {
    const ACTIVE: bool = false;
    #[inline(always)]
    fn contact(&mut self, _: &Pair, _: &Contact) {}
}

/// Energy, virial, contact count and overlaps of one configuration.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContactStats {
    pub energy: f64,
    /// sum over pairs of (r_i - r_j)_a F_ij,b, in the order xx, xy, yx, yy.
    pub virial: [f64; 4],
    pub contacts: u64,
    pub max_overlap: f64,
    /// Pairs at r = 0 (crossed spines, coincident centres): deep-overlap events.
    pub crossings: u64,
}

impl PairObserver for ContactStats {
    const ACTIVE: bool = true;

    #[inline]
    fn contact(&mut self, pair: &Pair, c: &Contact) {
        let dr = pair.dr;
        self.energy += c.energy();
        // r_i - r_j = -dr.
        self.virial[0] -= dr.x * c.force.x;
        self.virial[1] -= dr.x * c.force.y;
        self.virial[2] -= dr.y * c.force.x;
        self.virial[3] -= dr.y * c.force.y;
        self.contacts += 1;
        let o = c.overlap();
        if o > self.max_overlap {
            self.max_overlap = o;
        }
        if c.r <= CROSSING_FRACTION * c.d {
            self.crossings += 1;
        }
    }
}

/// Nematic order of the orientations: c = <cos 2th>, s = <sin 2th> (index order).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nematic {
    pub c: f64,
    pub s: f64,
}

impl Nematic {
    pub fn of(cols: &Columns<'_>) -> Self {
        let (mut c, mut s) = (0.0, 0.0);
        for i in 0..cols.ux.len() {
            let (ux, uy) = (cols.ux[i], cols.uy[i]);
            c += ux * ux - uy * uy;
            s += 2.0 * ux * uy;
        }
        let n = cols.ux.len() as f64;
        Nematic { c: c / n, s: s / n }
    }

    /// S2 = |(c, s)|.
    pub fn order(&self) -> f64 {
        crate::lanes::sqrt(self.c * self.c + self.s * self.s)
    }

    /// Director angle th2 = atan2(s, c) / 2, in (-pi/2, pi/2].
    pub fn director(&self) -> f64 {
        0.5 * libm::atan2(self.s, self.c)
    }
}

/// Everything measured at one observed configuration (the state at the start of the step).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub step: u64,
    pub time: f64,
    pub strain: f64,
    pub nematic: Nematic,
    /// `-<omega>/gdot` of the instantaneous angular velocities (NaN without shear).
    pub omega: f64,
    /// Sum of the accumulated rotation angles (for exact time averages of the rotation).
    pub angle_sum: f64,
    pub stats: ContactStats,
    /// Pressure tensor p_ab = virial / V, order xx, xy, yx, yy.
    pub pressure_tensor: [f64; 4],
    pub n: usize,
    pub volume: f64,
}

impl Sample {
    pub fn s2(&self) -> f64 {
        self.nematic.order()
    }
    pub fn th2(&self) -> f64 {
        self.nematic.director()
    }
    /// p = tr(p) / d.
    pub fn pressure(&self) -> f64 {
        0.5 * (self.pressure_tensor[0] + self.pressure_tensor[3])
    }
    /// sigma = -p_xy.
    pub fn shear_stress(&self) -> f64 {
        -self.pressure_tensor[1]
    }
    /// Magnitude of the deviatoric part of the symmetrised pressure tensor.
    pub fn deviatoric(&self) -> f64 {
        let p = &self.pressure_tensor;
        let a = 0.5 * (p[0] - p[3]);
        let b = 0.5 * (p[1] + p[2]);
        crate::lanes::sqrt(a * a + b * b)
    }
    /// mu = sigma / p (NaN when p = 0).
    pub fn mu(&self) -> f64 {
        self.shear_stress() / self.pressure()
    }
    pub fn energy_per_particle(&self) -> f64 {
        self.stats.energy / self.n as f64
    }
    /// Z = 2 N_contacts / N.
    pub fn z(&self) -> f64 {
        2.0 * self.stats.contacts as f64 / self.n as f64
    }
}
