//! The distributions of MODEL.md section 5 (issue 6): P(vartheta) of disks is flat at 1 within
//! its error bars and integrates to 1 over the surface (rods too); C(y) of an ideal gas is zero
//! away from y = 0 within its error bars (up to the exact fixed-N term -1/L_y); a run with every
//! distribution resumes from a checkpoint to the same distributions, bit for bit.

use rand_core::SeedableRng;
use rand_pcg::Pcg64;
use shearsim::distributions::{contact_angle_bins, correlation_bins, surface_fractions};
use shearsim::run::{resume, run_scene, RunOptions, Until};
use shearsim::scene::Scene;
use shearsim_core::distributions::{count_words, lags, layer_width, layers, LayerCorrelation};
use shearsim_tests::temp_dir;

fn sheared(alpha: f64, observe: &str, steps: u64) -> Scene {
    sheared_at(alpha, 1e-3, observe, steps)
}

fn sheared_at(alpha: f64, rate: f64, observe: &str, steps: u64) -> Scene {
    Scene::from_toml(&format!(
        "[particles]\nn = 256\nalpha = {alpha}\nphi = 0.85\n[flow]\nkind = \"simple_shear\"\nrate = {rate}\n\
         [run]\nseed = 11\nsteps = {steps}\ntransient_steps = 2000\n[output]\nevery = 100\n\
         [observe]\n{observe}\n"
    ))
    .unwrap()
}

fn opts(out: &std::path::Path) -> RunOptions {
    RunOptions {
        out: out.to_path_buf(),
        force: true,
        trace: true,
        progress: false,
        threads: Default::default(),
        isa: Default::default(),
        pair_loop: Default::default(),
        checkpoint_every: None,
    }
}

fn bins_of(v: &serde_json::Value) -> Vec<(f64, f64, f64)> {
    v["bins"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| {
            let f = |k: usize| b[k].as_f64().unwrap_or(f64::NAN);
            (f(0), f(1), f(2))
        })
        .collect()
}

/// Disks: the orientations are uniform and independent of where contacts are (each turns at the
/// host rate), so every polar angle of a contact point is equally likely: P = 1 in every bin.
/// Over strain 2 pi every orientation turns by pi (omega = -gdot/2), so even a contact that
/// lasts the whole run sweeps every bin equally; shorter runs of a slow network see the same
/// few hundred contacts at nearly fixed angles, a sample far smaller than the block errors say.
#[test]
fn contact_angles_of_disks_are_flat_at_one() {
    let out = temp_dir("p-theta-disks");
    let steps = (2.0 * std::f64::consts::PI / (0.02 * 1e-2)).round() as u64 + 2000;
    let s = sheared_at(0.0, 1e-2, "contact_angles = 12", steps);
    let r = run_scene(&s, &opts(&out)).unwrap();
    let d = r.distributions.expect("asked for");
    let bins = bins_of(&d["contact_angles"]);
    eprintln!("P(vartheta) of disks: {bins:.4?}");
    assert_eq!(bins.len(), 12);
    let frac = surface_fractions(0.0, 12);
    let mut integral = 0.0;
    for (k, &(theta, p, err)) in bins.iter().enumerate() {
        assert!(err > 0.0 && err < 0.05, "bin {k}: error {err}");
        assert!(
            (p - 1.0).abs() <= 4.0 * err,
            "bin {k} (vartheta = {theta:.3}): P = {p:.4} +- {err:.4}"
        );
        integral += p * frac[k];
    }
    assert!((integral - 1.0).abs() < 1e-12, "integral {integral}");
    // The files are written next to the trace.
    for f in [
        "distributions.json",
        "contact_angles.csv",
        "contact_angles.svg",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
}

/// Rods: contacts concentrate on the flat sides (vartheta near pi/2), yet the normalisation
/// still integrates to 1 over the surface.
#[test]
fn contact_angles_of_rods_integrate_to_one_over_the_surface() {
    let out = temp_dir("p-theta-rods");
    let s = sheared(1.0, "contact_angles = 24", 8000);
    let r = run_scene(&s, &opts(&out)).unwrap();
    let bins = bins_of(&r.distributions.unwrap()["contact_angles"]);
    let frac = surface_fractions(1.0, 24);
    let integral: f64 = bins.iter().zip(&frac).map(|(b, f)| b.1 * f).sum();
    assert!((integral - 1.0).abs() < 1e-12, "integral {integral}");
    // Counters that saw no contact give no density (not a division by zero passed off as one).
    let rows = vec![0u64; count_words(24)];
    let a = shearsim_core::distributions::ContactAngles::new(rows, 24).unwrap();
    let empty = contact_angle_bins(&a, 1.0);
    assert!(
        empty.iter().all(|b| b.value.is_nan()),
        "no contacts: no density"
    );
}

/// An ideal gas (independent uniform centres): C(y) = 0 for y != 0 except for the exact
/// fixed-N correction -1/L_y (sum over lags of C is zero because N is fixed), and
/// C(0) = (1 - 1/M)/Dy (the self term).
#[test]
fn correlation_of_an_ideal_gas_vanishes_away_from_zero() {
    let (n, ly) = (1024usize, 30.0);
    let m = layers(ly, layer_width(0.001));
    let mut c = LayerCorrelation::new(vec![0u32; m], vec![0u64; count_words(lags(m))], ly).unwrap();
    let mut rng = Pcg64::seed_from_u64(5);
    let mut y = vec![0.0; n];
    for _ in 0..2000 {
        for v in y.iter_mut() {
            *v = (shearsim_core::init::uniform(&mut rng) - 0.5) * ly;
        }
        c.observe(&y, ly).unwrap();
    }
    let (dy, bins) = correlation_bins(&c, n);
    assert!((dy - 0.01).abs() < 1e-12);
    let c0 = (1.0 - 1.0 / m as f64) / dy;
    assert!(
        (bins[0].value - c0).abs() <= 4.0 * bins[0].error,
        "C(0) = {} +- {}, expected {c0}",
        bins[0].value,
        bins[0].error
    );
    let expected = -1.0 / ly;
    let mut outside = 0;
    for b in &bins[1..] {
        assert!(b.error > 0.0 && b.error.is_finite());
        if (b.value - expected).abs() > 4.0 * b.error {
            outside += 1;
        }
    }
    // 4 sigma: about 0.006% of 1500 lags by chance.
    assert!(outside <= 2, "{outside} lags beyond 4 sigma");
    let mean: f64 = bins[1..].iter().map(|b| b.value).sum::<f64>() / (bins.len() - 1) as f64;
    assert!(
        (mean - expected).abs() < 0.05 * expected.abs(),
        "mean {mean}"
    );
}

/// Every distribution at once, run 2n steps against run n, checkpoint, resume to 2n: the same
/// distributions, bit for bit (they are integer counts carried in the checkpoint).
#[test]
fn distributions_resume_exactly() {
    let dir = temp_dir("dist-resume");
    let observe = "contact_angles = 16\ncorrelation = true\ncorrelation_every = 3\nangular_velocity = 40\nflips = true";
    let mut s = sheared(1.0, observe, 6000);
    s.checkpoint.every = Some(1000);
    let whole = dir.join("whole");
    let a = run_scene(&s, &opts(&whole)).unwrap();
    let mut half = s.clone();
    half.run.steps = Some(3000);
    let part = dir.join("part");
    run_scene(&half, &opts(&part)).unwrap();
    let b = resume(
        &part.join("checkpoint.ckpt"),
        Some(Until::Steps(6000)),
        &opts(&part),
    )
    .unwrap();
    let (da, db) = (a.distributions.unwrap(), b.distributions.unwrap());
    assert_eq!(
        serde_json::to_string(&da).unwrap(),
        serde_json::to_string(&db).unwrap()
    );
    for key in [
        "contact_angles",
        "correlation",
        "angular_velocity",
        "flip_strain",
    ] {
        assert!(!bins_of(&da[key]).is_empty(), "{key}");
    }
    // Rods rotate: some flips were seen, and the angular-velocity density integrates to the
    // fraction inside the range.
    let w = &da["angular_velocity"];
    let width = 5.0 / 40.0;
    let inside: f64 = bins_of(w).iter().map(|b| b.1 * width).sum();
    let outside = w["fraction_below"].as_f64().unwrap() + w["fraction_above"].as_f64().unwrap();
    assert!(
        (inside + outside - 1.0).abs() < 1e-12,
        "{inside} + {outside}"
    );
}

#[test]
fn observe_fields_are_checked() {
    for (observe, expect) in [
        ("contact_angles = 1", "observe.contact_angles"),
        ("correlation_every = 0", "observe.correlation_every"),
        (
            "angular_velocity_range = [2.0, 1.0]",
            "angular_velocity_range",
        ),
        ("colour = true", "unknown field"),
    ] {
        let text = format!(
            "[particles]\nn = 16\nalpha = 1.0\nphi = 0.5\n[flow]\nkind = \"simple_shear\"\nrate = 1e-3\n\
             [run]\nseed = 1\nsteps = 10\n[observe]\n{observe}\n"
        );
        let e = Scene::from_toml(&text).unwrap_err().to_string();
        assert!(e.contains(expect), "{observe}: {e}");
    }
    let text = "[particles]\nn = 16\nalpha = 1.0\nphi = 0.5\n[flow]\nkind = \"none\"\n\
                [run]\nseed = 1\nsteps = 10\n[observe]\nflips = true\n";
    let e = Scene::from_toml(text).unwrap_err().to_string();
    assert!(e.contains("need a shear rate"), "{e}");
}
