//! `step` does not allocate: a counting global allocator sees no allocation during steps,
//! observed steps and neighbour-list rebuilds once the buffers exist. It counts on the stepping
//! thread only: the test harness's own thread allocates now and then while a test runs (seen on
//! a loaded machine, 2 runs in 40, before this was restricted).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use shearsim_core::contact::Spherocylinder;
use shearsim_core::init;
use shearsim_core::sim::{Heun, Params};
use shearsim_tests::Owned;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Whether this thread's allocations are counted (a const initialiser: reading it does not
    /// allocate).
    static COUNTED: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if COUNTED.try_with(Cell::get).unwrap_or(false) {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn stepping_allocates_nothing() {
    let (n, alpha) = (256, 1.0);
    let mut d = vec![0.0; n];
    init::diameters(init::Composition::Alternating, 1.4, &mut d).unwrap();
    let l = init::box_length(0.84, alpha, &d).unwrap();
    let mut o = Owned::new::<Heun>(l, alpha, &d);
    // A fast shear so that the neighbour list is rebuilt several times inside the counted stretch.
    let params = Params {
        dt: 0.02,
        gdot: 0.05,
        skin: 0.3,
        cell_size: 0.0,
    };
    let mut sim = o.sim::<_, Heun>(Spherocylinder::new(alpha), &params);
    sim.place_random(9).unwrap();
    sim.step().unwrap();
    let builds = sim.list_builds();
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    COUNTED.with(|c| c.set(true));
    for k in 0..2000 {
        if k % 10 == 0 {
            std::hint::black_box(sim.step_observed().unwrap());
        } else {
            sim.step().unwrap();
        }
    }
    COUNTED.with(|c| c.set(false));
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    let rebuilt = sim.list_builds() - builds;
    assert!(
        rebuilt >= 3,
        "the counted stretch must include list rebuilds (had {rebuilt})"
    );
    assert_eq!(after - before, 0, "allocations during 2000 steps");
}
