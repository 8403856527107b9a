//! Threads for the core's parallel pair loop ([`shearsim_core::parallel`]): each phase's tasks
//! run on a pool of threads kept for the whole run, task 0 on the calling thread. Between phases
//! the pool's threads spin for a while before they sleep: a step's phases follow each other
//! within microseconds, and waking a sleeping thread costs about 50 us on this project's virtual
//! machines (as much as the whole step of a thousand disks). The split and the order of every
//! sum are the core's, so the results do not depend on the number of threads or on which thread
//! runs which task.

use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU64, AtomicUsize, Ordering::SeqCst};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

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

/// How long an idle pool thread spins (then yields) before it sleeps.
const SPIN: Duration = Duration::from_micros(50);
const YIELD: Duration = Duration::from_millis(2);

/// A task function with its lifetime erased (see [`Pool::run`]).
type TaskFn = dyn Fn(&mut Task<'static>) + Sync;

/// What the calling thread and the pool's threads share.
#[derive(Default)]
struct Shared {
    /// Bumped once per phase; a pool thread runs each value once.
    generation: AtomicU64,
    /// The phase's tasks and the task function (a pointer to a `&TaskFn`).
    tasks: AtomicPtr<Task<'static>>,
    len: AtomicUsize,
    f: AtomicPtr<()>,
    /// Pool threads done with the current phase.
    done: AtomicUsize,
    /// A task of the current phase panicked.
    panicked: AtomicBool,
    /// A phase is running (a second caller at the same time uses scoped threads).
    busy: AtomicBool,
    stop: AtomicBool,
    /// Pool threads asleep; they wait on `wake` holding `lock`.
    sleeping: AtomicUsize,
    lock: Mutex<()>,
    wake: Condvar,
}

/// The threads of one run: `Threads` minus one pool threads beside the calling thread.
pub struct Pool {
    threads: Threads,
    shared: Arc<Shared>,
    /// Empty for one thread, or when the system refused to start the pool's threads: then each
    /// phase runs on scoped threads (slower, the same results).
    handles: Vec<JoinHandle<()>>,
}

impl Pool {
    pub fn new(threads: Threads) -> Pool {
        let shared = Arc::new(Shared::default());
        let mut handles = Vec::new();
        for k in 1..threads.0 {
            let sh = Arc::clone(&shared);
            let started = std::thread::Builder::new()
                .name(format!("shearsim-worker-{k}"))
                .spawn(move || worker(&sh, k));
            match started {
                Ok(h) => handles.push(h),
                Err(_) => {
                    stop_all(&shared, &mut handles);
                    break;
                }
            }
        }
        Pool {
            threads,
            shared,
            handles,
        }
    }

    pub fn threads(&self) -> Threads {
        self.threads
    }
}

impl std::fmt::Debug for Pool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Pool({})", self.threads.0)
    }
}

impl Drop for Pool {
    fn drop(&mut self) {
        stop_all(&self.shared, &mut self.handles);
    }
}

/// Stops and joins the pool's threads.
fn stop_all(shared: &Shared, handles: &mut Vec<JoinHandle<()>>) {
    shared.stop.store(true, SeqCst);
    publish(shared);
    for h in handles.drain(..) {
        let _ = h.join();
    }
}

/// Bumps the generation and wakes the sleeping pool threads.
fn publish(shared: &Shared) {
    shared.generation.fetch_add(1, SeqCst);
    if shared.sleeping.load(SeqCst) > 0 {
        let _guard = shared.lock.lock().unwrap_or_else(|e| e.into_inner());
        shared.wake.notify_all();
    }
}

/// Pool thread k: runs task k of each phase.
fn worker(shared: &Shared, k: usize) {
    // The generation when the pool was made: a phase may be published before this thread runs.
    let mut seen = 0;
    loop {
        let start = Instant::now();
        let mut spins = 0u32;
        while shared.generation.load(SeqCst) == seen {
            spins = spins.wrapping_add(1);
            if !spins.is_multiple_of(64) {
                std::hint::spin_loop();
                continue;
            }
            let idle = start.elapsed();
            if idle < SPIN {
                std::hint::spin_loop();
            } else if idle < YIELD {
                std::thread::yield_now();
            } else {
                let guard = shared.lock.lock().unwrap_or_else(|e| e.into_inner());
                shared.sleeping.fetch_add(1, SeqCst);
                // Checked again under the lock: a publish after this sees `sleeping` and
                // notifies under the same lock, so the wake-up is not lost.
                let guard = shared
                    .wake
                    .wait_while(guard, |_| shared.generation.load(SeqCst) == seen)
                    .unwrap_or_else(|e| e.into_inner());
                shared.sleeping.fetch_sub(1, SeqCst);
                drop(guard);
            }
        }
        seen = shared.generation.load(SeqCst);
        if shared.stop.load(SeqCst) {
            return;
        }
        let (tasks, len) = (shared.tasks.load(SeqCst), shared.len.load(SeqCst));
        if k < len {
            let f = shared.f.load(SeqCst) as *const &TaskFn;
            // SAFETY: `Pool::run` stored these pointers before bumping the generation, and does
            // not return (or unwind) before every pool thread has counted itself in `done`, so
            // the tasks and the function outlive this use. Thread k alone touches task k.
            let (task, f) = unsafe { (&mut *tasks.add(k), &**f) };
            if catch_unwind(AssertUnwindSafe(|| f(task))).is_err() {
                shared.panicked.store(true, SeqCst);
            }
        }
        shared.done.fetch_add(1, SeqCst);
    }
}

/// Waits, also while the calling thread unwinds, until every pool thread is done with the phase,
/// then frees the pool for the next phase.
struct WaitForPool<'p>(&'p Shared, usize);

impl WaitForPool<'_> {
    fn wait(&self) {
        let mut spins = 0u32;
        while self.0.done.load(SeqCst) < self.1 {
            // More threads than cores: let the pool's threads run.
            if spins < 4096 {
                spins += 1;
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
    }

    /// Waits, then frees the pool: whether a pool thread's task panicked (read before another
    /// phase can reset it).
    fn finish(self) -> bool {
        self.wait();
        let panicked = self.0.panicked.load(SeqCst);
        self.0.busy.store(false, SeqCst);
        std::mem::forget(self);
        panicked
    }
}

impl Drop for WaitForPool<'_> {
    fn drop(&mut self) {
        self.wait();
        self.0.busy.store(false, SeqCst);
    }
}

impl Executor for Pool {
    fn workers(&self) -> usize {
        self.threads.0
    }

    fn run<'t>(&self, tasks: &mut [Task<'t>], f: &(dyn Fn(&mut Task<'t>) + Sync)) {
        if tasks.is_empty() {
            return;
        }
        let sh = &*self.shared;
        // The pool runs one task per thread; more tasks, or a second caller at the same time,
        // go to scoped threads.
        let fits = tasks.len() <= self.handles.len() + 1;
        if self.handles.is_empty() || !fits || sh.busy.swap(true, SeqCst) {
            let (first, rest) = tasks.split_first_mut().expect("not empty");
            return std::thread::scope(|s| {
                for t in rest {
                    s.spawn(move || f(t));
                }
                f(first);
            });
        }
        // SAFETY: only the lifetime 't is erased (same layout); the pool threads use these
        // pointers only until they count themselves done, and `WaitForPool` below keeps this
        // call from returning or unwinding before then.
        let f: &TaskFn = unsafe { std::mem::transmute(f) };
        let ptr: *mut Task<'static> = tasks.as_mut_ptr().cast();
        sh.tasks.store(ptr, SeqCst);
        sh.len.store(tasks.len(), SeqCst);
        sh.f.store(&f as *const &TaskFn as *mut (), SeqCst);
        sh.done.store(0, SeqCst);
        sh.panicked.store(false, SeqCst);
        let wait = WaitForPool(sh, self.handles.len());
        publish(sh);
        // SAFETY: task 0 is the calling thread's; the pool threads take tasks 1.. only.
        f(unsafe { &mut *ptr });
        if wait.finish() {
            resume_unwind(Box::new("a pool thread's task panicked"));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shearsim_core::parallel::Chunk;

    /// One phase over one task per column: `f` on each task's one-element column.
    fn phase(pool: &Pool, cols: &mut [[f64; 1]], f: &(dyn Fn(&mut Chunk<'_>) + Sync)) {
        let mut spare: Vec<[[f64; 1]; 4]> = vec![[[0.0]; 4]; cols.len()];
        let mut tasks: Vec<Task<'_>> = cols
            .iter_mut()
            .zip(spare.iter_mut())
            .enumerate()
            .map(|(k, (x, [y, ux, uy, angle]))| {
                Task::Update(Chunk {
                    first: k,
                    x,
                    y,
                    ux,
                    uy,
                    angle,
                })
            })
            .collect();
        pool.run(&mut tasks, &|t| {
            if let Task::Update(c) = t {
                f(c)
            }
        });
    }

    #[test]
    fn every_task_runs_once_per_phase_awake_or_after_sleeping() {
        for threads in 1..=4 {
            let pool = Pool::new(Threads(threads));
            let mut cols = vec![[0.0]; threads];
            let add = |c: &mut Chunk<'_>| c.x[0] += (c.first + 1) as f64;
            for _ in 0..2000 {
                phase(&pool, &mut cols, &add);
            }
            // Idle longer than the spin and yield phases: the pool threads sleep and are woken.
            for _ in 0..3 {
                std::thread::sleep(YIELD * 3);
                phase(&pool, &mut cols, &add);
            }
            for (k, c) in cols.iter().enumerate() {
                assert_eq!(c[0], 2003.0 * (k + 1) as f64, "{threads} threads, task {k}");
            }
        }
    }

    #[test]
    fn a_panicking_task_reaches_the_caller_and_the_pool_goes_on() {
        let pool = Pool::new(Threads(3));
        let mut cols = vec![[0.0]; 3];
        let caught = std::panic::catch_unwind(AssertUnwindSafe(|| {
            phase(&pool, &mut cols, &|c| {
                if c.first == 2 {
                    panic!("task 2 fails");
                }
                c.x[0] += 1.0;
            })
        }));
        assert!(
            caught.is_err(),
            "the panic of a pool thread's task is the caller's"
        );
        phase(&pool, &mut cols, &|c| c.x[0] += 10.0);
        assert_eq!(cols, vec![[11.0], [11.0], [10.0]]);
        // The calling thread's own task (0) panics: it waits for the others, and the pool is
        // free again afterwards.
        let caught = std::panic::catch_unwind(AssertUnwindSafe(|| {
            phase(&pool, &mut cols, &|c| {
                if c.first == 0 {
                    panic!("task 0 fails");
                }
                c.x[0] += 1.0;
            })
        }));
        assert!(caught.is_err());
        assert!(!pool.shared.busy.load(SeqCst));
        phase(&pool, &mut cols, &|c| c.x[0] += 100.0);
        assert_eq!(cols, vec![[111.0], [112.0], [111.0]]);
    }
}
