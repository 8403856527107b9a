//! `shearsim analyze` on a real trace: the means of the series after the transient are the run's
//! own (the same samples), the spectra and fits are written, and traces it cannot analyse are
//! refused with the reason.

use shearsim::analyze::{analyze, AnalyzeOptions};
use shearsim::run::{run_scene, RunOptions};
use shearsim::scene::Scene;
use shearsim_tests::temp_dir;

fn run(dir: &std::path::Path, flow: &str) -> std::path::PathBuf {
    let s = Scene::from_toml(&format!(
        "[particles]\nn = 64\nalpha = 1.0\nphi = 0.8\n[flow]\n{flow}\n\
         [run]\nseed = 2\nsteps = 30000\ntransient_steps = 3000\n[output]\nevery = 10\n"
    ))
    .unwrap();
    run_scene(
        &s,
        &RunOptions {
            out: dir.to_path_buf(),
            force: true,
            trace: true,
            progress: false,
            threads: Default::default(),
            isa: Default::default(),
            pair_loop: Default::default(),
            checkpoint_every: None,
        },
    )
    .unwrap();
    dir.join("trace.mcap")
}

fn opts(out: &std::path::Path) -> AnalyzeOptions {
    AnalyzeOptions {
        transient: None,
        segment: None,
        fit: None,
        blocks: 32,
        out: out.to_path_buf(),
    }
}

#[test]
fn analysis_of_a_sheared_run() {
    let dir = temp_dir("analyze");
    let trace = run(&dir, "kind = \"simple_shear\"\nrate = 1e-2");
    let a = analyze(&trace, &opts(&dir.join("analysis"))).unwrap();
    assert_eq!(a.samples, 2700, "samples 3000, 3010, ..., 29990");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let run_mean = summary["averages"]["S2_mean"][0].as_f64().unwrap();
    let (_, m) = a.means[0];
    assert!(
        (m.mean - run_mean).abs() <= 1e-12 * run_mean,
        "S2 mean {} against the run's {run_mean}",
        m.mean
    );
    assert!(m.error > 0.0 && m.error.is_finite());
    for (name, s, tail) in &a.spectra {
        assert_eq!(s.segment_length, 512, "{name}");
        assert!(s.power.iter().all(|p| p.is_finite() && *p >= 0.0), "{name}");
        let t = tail.expect("a fit");
        let (e, se, pts) = (t.exponent, t.error, t.points);
        assert!(
            e.is_finite() && se.is_finite() && pts > 10,
            "{name}: {e} +- {se}"
        );
    }
    for f in [
        "analysis.md",
        "analysis.json",
        "spectrum.csv",
        "spectrum.svg",
    ] {
        assert!(dir.join("analysis").join(f).exists(), "{f}");
    }
    // A strain cut instead of the scene's transient.
    let mut o = opts(&dir.join("cut"));
    // The run spans strain 30000 x 0.02 x 0.01 = 6, a sample every 0.002.
    o.transient = Some(3.0);
    let b = analyze(&trace, &o).unwrap();
    assert!((1499..=1501).contains(&b.samples), "{}", b.samples);
    // Bad options are named.
    let mut o = opts(&dir.join("bad"));
    o.segment = Some(100);
    let e = analyze(&trace, &o).err().unwrap();
    assert!(e.contains("power of two"), "{e}");
}

#[test]
fn a_run_without_shear_is_refused() {
    let dir = temp_dir("analyze-none");
    let trace = run(&dir, "kind = \"none\"");
    let e = analyze(&trace, &opts(&dir.join("a"))).err().unwrap();
    assert!(e.contains("needs a sheared run"), "{e}");
    let e = analyze(&dir.join("missing.mcap"), &opts(&dir.join("b")))
        .err()
        .unwrap();
    assert!(e.contains("missing.mcap"), "{e}");
}
