//! The relaxation of the random start (particles.relax_steps): the paper shears its random
//! start directly, whose deep overlaps push particles by more than the skin in one step of a
//! large dt; relaxed first (without flow, at a small dt), the same scene runs at a dt the
//! stability map allows, and the run still starts at step 0, time 0, strain 0.

use shearsim::engine::{with_engine, Buffers, Start};
use shearsim::scene::Scene;

fn scene(relax_steps: u64) -> Scene {
    Scene::from_toml(&format!(
        "[particles]\nn = 256\nalpha = 0.001\nphi = 0.84\nrelax_steps = {relax_steps}\n\
         [flow]\nkind = \"simple_shear\"\nrate = 1e-4\n[run]\ndt = 0.32\nintegrator = \"euler\"\n\
         seed = 2\nsteps = 300\n"
    ))
    .unwrap()
}

#[test]
fn a_relaxed_start_runs_at_a_large_dt() {
    // Unrelaxed: the first step would move a particle by more than the skin.
    let s = scene(0);
    let mut bufs = Buffers::for_scene(&s).unwrap();
    let (random, r) = with_engine(&s, &mut bufs, Start::Fresh, |e| {
        (e.observe().unwrap().stats.max_overlap, e.steps(1))
    })
    .unwrap();
    let e = format!("{:?}", r.unwrap_err());
    assert!(e.contains("Unstable"), "{e}");
    // Relaxed: it runs, from step 0 and strain 0, with small overlaps left.
    let s = scene(3000);
    let mut bufs = Buffers::for_scene(&s).unwrap();
    let (start, overlap) = with_engine(&s, &mut bufs, Start::Fresh, |e| {
        let start = (e.header().step, e.header().strain, e.header().time);
        let overlap = e.observe().unwrap().stats.max_overlap;
        e.steps(300).unwrap();
        (start, overlap)
    })
    .unwrap();
    assert_eq!(start, (0, 0.0, 0.0));
    // The relaxation (60 t0) removes most of the random start's overlap (near jamming some
    // is left: the packing is at phi = 0.84).
    assert!(
        overlap < 0.25 * random,
        "largest overlap {random} at the random start, {overlap} after the relaxation"
    );
    assert_eq!(bufs.header.step, 300);
}

#[test]
fn a_bad_relaxation_step_is_refused() {
    let mut s = scene(10);
    s.particles.relax_dt = -1.0;
    let e = s.validate().unwrap_err().to_string();
    assert!(e.contains("particles.relax_dt"), "{e}");
}
