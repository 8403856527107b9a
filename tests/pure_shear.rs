//! Pure shear (issue 6, MODEL.md section 3): an isolated rod's orientation follows
//! tan th(t) = tan th(0) exp(-beta gdot t) and its centre the affine stretch, while the box keeps
//! its area; the general velocity gradient reproduces simple and pure shear bit for bit; the
//! neighbour list stays complete as the box deforms (no skin changes a bit); and a dense packing
//! of alpha = 0.001 rods from random orientations orders (S2 rises) along the stretching axis
//! (th2 decays to 0).

// Particle columns and their expected values are indexed together.
#![allow(clippy::needless_range_loop)]

use shearsim::engine::{with_engine, Buffers, Start};
use shearsim::scene::Scene;
use shearsim_core::contact::Spherocylinder;
use shearsim_core::dynamics::HostFlow;
use shearsim_core::shape;
use shearsim_core::sim::{Params, Rk4};
use shearsim_tests::Owned;

#[test]
fn an_isolated_rod_follows_the_exact_pure_shear_orbit_and_the_box_keeps_its_area() {
    let (alpha, gdot, dt, l) = (1.0, 0.1, 0.05, 60.0);
    let beta = shape::beta(alpha);
    let mut o = Owned::new::<Rk4>(l, alpha, &[1.0, 1.4, 1.0, 1.4]);
    let th0: [f64; 4] = [0.3, 1.2, 2.0, -0.7];
    {
        let c = o.columns();
        for i in 0..4 {
            c.x[i] = -15.0 + 30.0 * (i % 2) as f64;
            c.y[i] = -15.0 + 30.0 * (i / 2) as f64;
            (c.ux[i], c.uy[i]) = (th0[i].cos(), th0[i].sin());
        }
    }
    let (x0, y0): (Vec<f64>, Vec<f64>) = {
        let c = o.columns();
        (c.x.to_vec(), c.y.to_vec())
    };
    let params = Params {
        dt,
        gdot: 0.0,
        skin: 0.3,
        cell_size: 0.0,
    };
    let mut sim = o.sim::<_, Rk4>(Spherocylinder::new(alpha), &params);
    sim.set_flow(HostFlow::pure_shear(gdot)).unwrap();
    for step in 1..=400 {
        sim.step().unwrap();
        let t = step as f64 * dt;
        let h = *sim.header();
        let g = gdot * t;
        assert!(
            (h.strain - g).abs() < 1e-12,
            "strain {} at t = {t}",
            h.strain
        );
        assert!(
            (h.lx * h.ly / (l * l) - 1.0).abs() < 1e-13,
            "area {} at step {step}",
            h.lx * h.ly
        );
        assert!(
            (h.lx / (l * (0.5 * g).exp()) - 1.0).abs() < 1e-12,
            "L_x {}",
            h.lx
        );
        let c = sim.columns();
        for i in 0..4 {
            let exact = th0[i].tan() * (-beta * gdot * t).exp();
            let tan = c.uy[i] / c.ux[i];
            assert!(
                (tan / exact - 1.0).abs() < 1e-6,
                "rod {i} at t = {t}: tan th {tan}, exact {exact}"
            );
            // The centre moves with the host flow: x = x0 e^(g/2), y = y0 e^(-g/2).
            assert!(
                (c.x[i] - x0[i] * (0.5 * g).exp()).abs() < 1e-9 * l,
                "x of {i}"
            );
            assert!(
                (c.y[i] - y0[i] * (-0.5 * g).exp()).abs() < 1e-9 * l,
                "y of {i}"
            );
        }
    }
}

fn scene(flow: &str, extra: &str) -> Scene {
    Scene::from_toml(&format!(
        "[particles]\nn = 128\nalpha = 1.0\nphi = 0.86\n[flow]\n{flow}\n[run]\nseed = 7\nsteps = 3000\n{extra}"
    ))
    .unwrap()
}

fn final_hash(s: &Scene) -> u64 {
    let mut bufs = Buffers::for_scene(s).unwrap();
    with_engine(s, &mut bufs, Start::Fresh, |e| {
        e.steps(s.total_steps()).unwrap();
        e.state_hash()
    })
    .unwrap()
}

#[test]
fn the_general_gradient_reproduces_simple_and_pure_shear_bit_for_bit() {
    let g = 4e-3;
    let simple = final_hash(&scene(&format!("kind = \"simple_shear\"\nrate = {g}"), ""));
    let general = final_hash(&scene(
        &format!("kind = \"general\"\ngradient = [[0.0, {g}], [0.0, 0.0]]"),
        "",
    ));
    assert_eq!(simple, general, "simple shear");
    let pure = final_hash(&scene(
        &format!("kind = \"pure_shear\"\nrate = {g}\naspect = 2.0"),
        "",
    ));
    let half = g / 2.0;
    let general = final_hash(&scene(
        &format!(
            "kind = \"general\"\ngradient = [[{half}, 0.0], [0.0, {}]]",
            -half
        ),
        "",
    ));
    // The general scene starts from a square box; pure shear from aspect 2: not the same run.
    assert_ne!(pure, general);
    let pure_square = final_hash(&scene(
        &format!("kind = \"pure_shear\"\nrate = {g}\naspect = 1.0"),
        "",
    ));
    assert_eq!(pure_square, general, "pure shear");
    // And the flows differ from each other (the comparison is not vacuous).
    assert_ne!(simple, pure_square);
}

#[test]
fn no_skin_or_cell_size_changes_a_bit_as_the_box_deforms() {
    let flow = "kind = \"pure_shear\"\nrate = 2e-2\naspect = 3.0";
    let reference = final_hash(&scene(flow, ""));
    for nb in [
        "[neighbours]\nskin = 0.1",
        "[neighbours]\nskin = 1.2",
        "[neighbours]\nskin = 0.3\ncell_size = 5.0",
    ] {
        assert_eq!(final_hash(&scene(flow, nb)), reference, "{nb}");
    }
}

#[test]
fn gradients_without_boundaries_and_bad_pure_shear_fields_are_refused() {
    for (flow, expect) in [
        (
            "kind = \"general\"\ngradient = [[0.1, 0.2], [0.0, -0.1]]",
            "periodic boundaries exist here",
        ),
        (
            "kind = \"general\"\ngradient = [[0.1, 0.0], [0.0, 0.1]]",
            "incompressible",
        ),
        ("kind = \"general\"", "flow.gradient is required"),
        (
            "kind = \"pure_shear\"\nrate = 1e-3\naspect = -1.0",
            "flow.aspect",
        ),
        (
            "kind = \"simple_shear\"\nrate = 1e-3\naspect = 2.0",
            "only for kind = \"pure_shear\"",
        ),
    ] {
        let text = format!(
            "[particles]\nn = 64\nalpha = 1.0\nphi = 0.8\n[flow]\n{flow}\n[run]\nseed = 1\nsteps = 10\n"
        );
        let e = Scene::from_toml(&text).unwrap_err().to_string();
        assert!(e.contains(expect), "{flow}: {e}");
    }
    // A box that would become thinner than twice the list range is refused before the run.
    let s = Scene::from_toml(
        "[particles]\nn = 64\nalpha = 1.0\nphi = 0.8\n[flow]\nkind = \"pure_shear\"\nrate = 1e-2\naspect = 8.0\n[run]\nseed = 1\n",
    )
    .unwrap();
    let e = Buffers::for_scene(&s).err().expect("too thin a box");
    assert!(e.to_string().contains("twice the interaction range"), "{e}");
}

/// Pure shear of the paper's near-disk rods from random orientations: the ordering grows and the
/// director turns to the stretching axis x. S2 of random orientations is about 1/sqrt(N) = 0.06.
#[test]
fn pure_shear_orders_near_disk_rods_along_the_stretching_axis() {
    let s = Scene::from_toml(
        &std::fs::read_to_string(
            shearsim_tests::workspace().join("fixtures/scenes/pure-0.001-256.toml"),
        )
        .unwrap(),
    )
    .unwrap();
    let total = s.total_steps();
    let mut bufs = Buffers::for_scene(&s).unwrap();
    let samples = with_engine(&s, &mut bufs, Start::Fresh, |e| {
        let mut out = Vec::new();
        let h0 = *e.header();
        assert!((h0.ly / h0.lx - 8.0).abs() < 1e-12);
        while e.header().step < total {
            let smp = e.step_observed().unwrap();
            out.push((smp.strain, smp.s2(), smp.th2()));
            e.steps(199.min(total - e.header().step)).unwrap();
        }
        let h = *e.header();
        // The run ends at the first whole step at or past strain 2 ln 8, where
        // L_y/L_x = 8 e^-strain.
        let past = h.strain - 2.0 * 8f64.ln();
        assert!(
            past > -1e-9 && past < s.run.dt * s.gdot(),
            "ends {past} past 2 ln 8"
        );
        // The sides are stretched by the same rounded factor each step and the strain is a sum
        // of rounded increments: over 2e5 steps they drift apart by up to 2e5 x 2^-52 each.
        assert!((h.ly / h.lx / (8.0 * (-h.strain).exp()) - 1.0).abs() < 1e-9);
        assert!((h.lx * h.ly / (h0.lx * h0.ly) - 1.0).abs() < 1e-12);
        out
    })
    .unwrap();
    let k = samples.len() / 10;
    let mean = |v: &[(f64, f64, f64)], f: fn(&(f64, f64, f64)) -> f64| {
        v.iter().map(f).sum::<f64>() / v.len() as f64
    };
    let (first, last) = (&samples[..k], &samples[samples.len() - k..]);
    let (s_first, s_last) = (mean(first, |x| x.1), mean(last, |x| x.1));
    let (t_first, t_last) = (mean(first, |x| x.2), mean(last, |x| x.2));
    eprintln!("S2 {s_first:.4} -> {s_last:.4}, th2 {t_first:.4} -> {t_last:.4}");
    assert!(s_last > 2.0 * s_first, "S2 {s_first} -> {s_last}");
    assert!(
        t_last.abs() < 0.5 * t_first.abs() && t_last.abs() < 0.3,
        "th2 {t_first} -> {t_last}"
    );
}
