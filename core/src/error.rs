//! Errors as values: the core never panics on bad input, it says what is wrong and what is allowed.

use core::fmt;

/// Everything that can go wrong in the core, each naming the offending quantity and what would fix it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Error {
    /// A parameter is outside its allowed range.
    InvalidParameter {
        name: &'static str,
        value: f64,
        allowed: &'static str,
    },
    /// A buffer lent by the caller is too small. `need` is the size that would have sufficed.
    Capacity {
        which: &'static str,
        have: usize,
        need: usize,
    },
    /// A buffer lent by the caller does not have the length the layout requires.
    BufferLength {
        which: &'static str,
        have: usize,
        need: usize,
    },
    /// The periodic box is too small for the minimum-image convention with this interaction range.
    BoxTooSmall { length: f64, need: f64 },
    /// A non-finite coordinate or velocity appeared during a step.
    NonFinite {
        step: u64,
        particle: usize,
        field: &'static str,
    },
    /// A step would move a particle (relative to the host flow) by more than the neighbour skin:
    /// the time step is too large for the forces (the stability guard).
    Unstable {
        step: u64,
        particle: usize,
        displacement: f64,
        limit: f64,
    },
    /// Two particles overlap beyond the scene's limit (the stability guard).
    Overlap {
        step: u64,
        i: usize,
        j: usize,
        overlap: f64,
        limit: f64,
    },
    /// An adaptive scheme shrank its step below any useful size without meeting its tolerance.
    StepSizeUnderflow { step: u64, dt: f64 },
    /// The implicit integrator's linear solve did not converge (an ill-posed or exploding step).
    LinearSolve {
        step: u64,
        iterations: usize,
        residual: f64,
    },
    /// The initial configuration could not be built without crossing spines.
    Placement { crossings: usize, rounds: usize },
    /// The state header does not describe a state this build can use.
    BadHeader { what: &'static str },
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Error::InvalidParameter {
                name,
                value,
                allowed,
            } => {
                write!(f, "invalid {name} = {value}: allowed {allowed}")
            }
            Error::Capacity { which, have, need } => write!(
                f,
                "{which} capacity too small: have {have}, need at least {need}"
            ),
            Error::BufferLength { which, have, need } => {
                write!(
                    f,
                    "buffer {which} has length {have}, the layout needs {need}"
                )
            }
            Error::BoxTooSmall { length, need } => write!(
                f,
                "box length {length} is smaller than twice the interaction range ({need}); \
                 use more particles or a lower packing fraction"
            ),
            Error::NonFinite {
                step,
                particle,
                field,
            } => write!(
                f,
                "non-finite {field} of particle {particle} at step {step}"
            ),
            Error::Unstable { step, particle, displacement, limit } => write!(
                f,
                "unstable step {step}: particle {particle} would move {displacement:.3e} relative to the \
                 flow in one step, more than the neighbour skin {limit}; lower run.dt (or raise \
                 neighbours.skin if the motion is physical)"
            ),
            Error::Overlap { step, i, j, overlap, limit } => write!(
                f,
                "overlap limit exceeded at step {step}: particles {i} and {j} overlap by {overlap:.4} \
                 (1 - r/d), more than run.max_overlap = {limit}"
            ),
            Error::StepSizeUnderflow { step, dt } => write!(
                f,
                "adaptive step size fell to {dt:e} at step {step} without meeting the tolerance; \
                 raise run.tolerance or look for a blow-up"
            ),
            Error::LinearSolve { step, iterations, residual } => write!(
                f,
                "the implicit step {step} did not converge: relative residual {residual:.3e} after \
                 {iterations} conjugate-gradient iterations; lower run.dt"
            ),
            Error::Placement { crossings, rounds } => write!(
                f,
                "could not place particles without crossing spines: {crossings} crossings left \
                 after {rounds} rounds of re-drawing; lower phi or alpha"
            ),
            Error::BadHeader { what } => write!(f, "bad state header: {what}"),
        }
    }
}
