//! `shearsim converge` end to end: on a smooth problem (two rods far apart in a large sheared
//! box, each on its Jeffery orbit) the empirical orders are those of the methods, within 0.3;
//! the table, CSV and plot are written. (On dense packings every method drops to about first
//! order: contacts open and close, and rods pass the parallel kink.)

use shearsim::converge::{converge, ConvergeOptions};
use shearsim::scene::{Integrator, Scene};
use shearsim_tests::temp_dir;

#[test]
fn orders_and_outputs_on_a_dilute_sheared_system() {
    let scene = Scene::from_toml(
        "[particles]\nn = 2\nalpha = 4.0\nphi = 0.001\n[flow]\nkind = \"simple_shear\"\nrate = 0.2\n\
         [run]\nseed = 1\nsteps = 1000\n",
    )
    .unwrap();
    let out = temp_dir("converge");
    let opts = ConvergeOptions {
        integrators: vec![
            Integrator::Euler,
            Integrator::Heun,
            Integrator::Rk4,
            Integrator::Bs23,
        ],
        dts: vec![0.1, 0.2, 0.4, 0.8],
        time: 8.0,
        averages_strain: 8.0,
        warmup_steps: Some(0),
        reference_dt: None,
        tolerances: vec![1e-5, 1e-6, 1e-7, 1e-8],
        repeats: 3,
        out: out.to_path_buf(),
    };
    let c = converge(&scene, &opts).unwrap();
    assert_eq!(c.rows.len(), 16);
    for (i, order) in &c.orders {
        let theory = match i {
            Integrator::Euler => 1.0,
            Integrator::Heun => 2.0,
            Integrator::Rk4 => 4.0,
            // Error ~ tol and mean step ~ tol^(1/3): third order in the mean step.
            Integrator::Bs23 => 3.0,
            Integrator::Implicit => 1.0,
        };
        assert!(
            (order - theory).abs() <= 0.3,
            "{i:?}: order {order:.2}, theory {theory}"
        );
    }
    for name in ["converge.csv", "converge.md", "converge.svg"] {
        let text = std::fs::read_to_string(out.join(name)).unwrap();
        assert!(text.len() > 200, "{name}");
    }
    let csv = std::fs::read_to_string(out.join("converge.csv")).unwrap();
    assert_eq!(csv.lines().count(), 17);
    // Heun at 0.2 is in the ladder: the summary names the fastest run reaching its accuracy, and
    // that run is at least as accurate.
    let md = std::fs::read_to_string(out.join("converge.md")).unwrap();
    assert!(md.contains("Fastest to Heun dt = 0.02") == c.rows.iter().any(|r| r.dt == 0.02));
    let line = shearsim::converge::fastest_to_heun(&c, 0.2).expect("heun 0.2 is in the table");
    assert!(line.contains("faster"), "{line}");
    assert!(std::fs::read_to_string(out.join("converge.svg"))
        .unwrap()
        .contains("<polyline"));
    // The averages sample the same times in every run, adaptive or not.
    assert_eq!(c.reference_samples, 50);
    assert!(
        c.rows.iter().all(|r| r.samples == c.reference_samples),
        "sample counts differ"
    );
}
