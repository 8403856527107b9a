//! Std threads for the core's parallel pair loop ([`shearsim_core::parallel`]): each phase's
//! tasks run on scoped threads, one on the calling thread. The split and the order of every sum
//! are the core's, so the results do not depend on the number of threads.

use shearsim_core::parallel::{Executor, Task, MAX_WORKERS};

/// Runs each phase on this many threads (1: in the calling thread).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Threads(pub usize);

impl Default for Threads {
    fn default() -> Self {
        Threads(1)
    }
}

impl Threads {
    /// The allowed counts, for error messages.
    pub const ALLOWED: &'static str = "1 to 16";

    /// Checks a requested thread count.
    pub fn new(n: usize) -> Result<Threads, String> {
        if (1..=MAX_WORKERS).contains(&n) {
            Ok(Threads(n))
        } else {
            Err(format!(
                "--threads {n}: the allowed values are {}",
                Self::ALLOWED
            ))
        }
    }
}

impl Executor for Threads {
    fn workers(&self) -> usize {
        self.0
    }

    fn run<'t>(&self, tasks: &mut [Task<'t>], f: &(dyn Fn(&mut Task<'t>) + Sync)) {
        let Some((first, rest)) = tasks.split_first_mut() else {
            return;
        };
        std::thread::scope(|s| {
            for t in rest {
                s.spawn(move || f(t));
            }
            f(first);
        });
    }
}
