//! The stability map: the linear estimate's eigenvalue is right where it is known exactly, and
//! the map is measured and written.

use shearsim::engine::{with_engine, Buffers, Start};
use shearsim::scene::{Integrator, Scene};
use shearsim::stability::{lambda_max, stability_factor, stability_map, MapOptions};
use shearsim_tests::temp_dir;

/// Two overlapping disks of diameter 1: the relative mode has stiffness k/d^2 per particle and
/// mobility 1/a each, so lambda = 2 / (a d^2) with a = pi/4; every other mode is zero.
#[test]
fn lambda_of_an_overlapping_disk_pair_is_exact() {
    let s = Scene::from_toml(
        "[particles]\nn = 2\nalpha = 0.0\nphi = 0.05\ncomposition = \"monodisperse\"\n[flow]\nkind = \"simple_shear\"\nrate = 1e-3\n[run]\nseed = 1\nsteps = 10\n",
    )
    .unwrap();
    let mut bufs = Buffers::for_scene(&s).unwrap();
    {
        let c = shearsim_core::state::ColumnsMut::split(&mut bufs.arena, 2).unwrap();
        (c.x[0], c.y[0], c.x[1], c.y[1]) = (0.0, 0.0, 0.6, 0.3);
        c.ux.fill(1.0);
    }
    let lambda = with_engine(&s, &mut bufs, Start::AsIs, |e| lambda_max(e, 0.0).unwrap()).unwrap();
    let exact = 2.0 / (std::f64::consts::PI / 4.0);
    assert!(
        (lambda - exact).abs() < 1e-6 * exact,
        "lambda {lambda}, exact {exact}"
    );
}

#[test]
fn the_map_brackets_a_stable_dt_for_every_integrator() {
    let out = temp_dir("stability-map");
    let o = MapOptions {
        integrators: vec![Integrator::Euler, Integrator::Heun, Integrator::Rk4],
        alphas: vec![0.0, 1.0],
        phis: vec![0.85],
        n: 128,
        gdot: 1e-3,
        steps: 500,
        seed: 2,
        out: out.to_path_buf(),
    };
    let (rows, files) = stability_map(&o).unwrap();
    assert_eq!(rows.len(), 6);
    for r in &rows {
        assert!(r.lambda_max > 0.0 && r.lambda_max.is_finite());
        assert!((r.dt_linear * r.lambda_max - stability_factor(r.integrator)).abs() < 1e-12);
        assert!(
            r.dt_stable > 1e-3 && r.dt_stable < r.dt_unstable && r.dt_unstable < 4.0,
            "{r:?}"
        );
        assert!(
            r.dt_unstable / r.dt_stable < 1.01,
            "bisection resolution: {r:?}"
        );
    }
    assert_eq!(files.len(), 2);
    assert_eq!(
        std::fs::read_to_string(&files[0]).unwrap().lines().count(),
        7
    );
}
