//! The `shearsim` command line end to end: bad scene files are refused with the field named and
//! nothing written; a good run writes a complete MCAP trace and summary; existing results are
//! never replaced unasked.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Output};

use shearsim_tests::{shearsim_bin, temp_dir, workspace};

const GOOD: &str = r#"
[particles]
n = 64
alpha = 0.5
phi = 0.8
[flow]
kind = "simple_shear"
rate = 1e-3
[run]
seed = 2
steps = 450
[output]
every = 100
hash_every = 2
"#;

fn shearsim(args: &[&str], scene: &Path, out: &Path) -> Output {
    Command::new(shearsim_bin("dev"))
        .args(args)
        .arg(scene)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

fn files_in(dir: &Path) -> Vec<String> {
    match std::fs::read_dir(dir) {
        Ok(rd) => rd
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect(),
        Err(_) => Vec::new(),
    }
}

#[test]
fn bad_scene_files_name_the_field_and_write_nothing() {
    let dir = temp_dir("bad-scenes");
    let cases: [(&str, String, &str); 8] = [
        ("missing", GOOD.replace("phi = 0.8\n", ""), "phi"),
        (
            "phi-zero",
            GOOD.replace("phi = 0.8", "phi = 0.0"),
            "particles.phi",
        ),
        (
            "phi-one",
            GOOD.replace("phi = 0.8", "phi = 1.0"),
            "particles.phi",
        ),
        (
            "alpha-negative",
            GOOD.replace("alpha = 0.5", "alpha = -0.1"),
            "particles.alpha",
        ),
        (
            "one-particle",
            GOOD.replace("n = 64", "n = 1"),
            "particles.n",
        ),
        (
            "unknown-key",
            GOOD.replace("phi = 0.8", "phi = 0.8\ncolour = \"red\""),
            "colour",
        ),
        (
            "dt-negative",
            GOOD.replace("seed = 2", "seed = 2\ndt = -0.01"),
            "run.dt",
        ),
        (
            "bad-integrator",
            GOOD.replace("seed = 2", "seed = 2\nintegrator = \"leapfrog\""),
            "heun",
        ),
    ];
    for (name, text, field) in cases {
        let scene = dir.join(format!("{name}.toml"));
        std::fs::write(&scene, text).unwrap();
        let out_dir = dir.join(format!("out-{name}"));
        let out = shearsim(&["run"], &scene, &out_dir);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{name}: accepted");
        assert!(
            err.contains(field),
            "{name}: error does not name {field}: {err}"
        );
        assert!(
            files_in(&out_dir).is_empty(),
            "{name}: wrote {:?}",
            files_in(&out_dir)
        );
    }
}

#[test]
fn too_small_a_neighbour_capacity_names_the_field_and_the_size() {
    let dir = temp_dir("capacity");
    let scene = dir.join("small.toml");
    std::fs::write(
        &scene,
        format!("{GOOD}[neighbours]\npairs_per_particle = 0.2\n"),
    )
    .unwrap();
    let out = shearsim(&["run"], &scene, &dir.join("out"));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("neighbour list (pairs) capacity too small: have 13, need at least"),
        "{err}"
    );
    assert!(err.contains("neighbours.pairs_per_particle"), "{err}");
    assert!(
        files_in(&dir.join("out")).is_empty(),
        "a run that never started leaves no files"
    );
    // The suggested capacity works.
    let want: f64 = err
        .rsplit("at least ")
        .next()
        .unwrap()
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    std::fs::write(
        &scene,
        format!("{GOOD}[neighbours]\npairs_per_particle = {want}\n"),
    )
    .unwrap();
    let ok = shearsim(&["run"], &scene, &dir.join("out"));
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
}

#[test]
fn a_run_writes_a_complete_trace_and_summary() {
    let dir = temp_dir("good-run");
    let scene = dir.join("good.toml");
    std::fs::write(&scene, GOOD).unwrap();
    let out_dir = dir.join("out");
    let out = shearsim(&["run"], &scene, &out_dir);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    for needle in [
        "S2 (ordering tensor)",
        "ns per particle-step",
        "steps/s",
        "final state hash",
    ] {
        assert!(stdout.contains(needle), "summary lacks {needle}:\n{stdout}");
    }
    let mut names = files_in(&out_dir);
    names.sort();
    assert_eq!(names, ["checkpoint.ckpt", "summary.json", "trace.mcap"]);

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap())
            .unwrap();
    let hash = summary["final_hash"].as_str().unwrap().to_string();
    assert!(stdout.contains(&hash));

    // The trace: every observable channel holds one message per sample (steps 0, 100, ..., 400),
    // the hash channel one per 2 samples plus the start and the end.
    let bytes = std::fs::read(out_dir.join("trace.mcap")).unwrap();
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    let mut last_hash = String::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        *counts.entry(m.channel.topic.clone()).or_default() += 1;
        if m.channel.topic == shearsim::trace::CHECKPOINT_TOPIC {
            let ck = shearsim::checkpoint::Checkpoint::from_bytes(&m.data).unwrap();
            assert_eq!(
                ck.header.step % 44,
                0,
                "embedded every 2nd checkpoint of every 22 steps"
            );
            continue;
        }
        assert_eq!(m.channel.message_encoding, "json");
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        if m.channel.topic == "/state/hash" {
            last_hash = v["hash"].as_str().unwrap().to_string();
        }
    }
    assert_eq!(
        counts.get(shearsim::trace::CHECKPOINT_TOPIC).copied(),
        Some(11),
        "steps 0, 44, ..., 440"
    );
    for &(topic, _, _) in shearsim::trace::CHANNELS {
        if topic == "/distributions" {
            // The scene asks for no distribution.
            assert_eq!(counts.get(topic), None);
            continue;
        }
        let want = if topic == "/state/hash" { 4 } else { 5 };
        assert_eq!(
            counts.get(topic).copied(),
            Some(want),
            "{topic}: {counts:?}"
        );
    }
    assert_eq!(
        last_hash, hash,
        "the last recorded hash is the final state's"
    );
    let summary_section = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("indexed summary");
    assert!(summary_section
        .attachment_indexes
        .iter()
        .any(|a| a.name == "scene.toml"));
}

/// The run's time breakdown (stdout and summary.json): the steps split as the driver's cadence
/// splits them, every part counted once (the parts and the rest add up to the wall time), and
/// nothing booked to a trace that is not written.
#[test]
fn a_run_says_where_its_time_went() {
    let dir = temp_dir("time-spent");
    let scene = dir.join("good.toml");
    std::fs::write(&scene, GOOD).unwrap();
    for traced in [true, false] {
        let out_dir = dir.join(format!("out-{traced}"));
        let args: &[&str] = if traced {
            &["run"]
        } else {
            &["run", "--no-trace"]
        };
        let out = shearsim(args, &scene, &out_dir);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let stdout = String::from_utf8_lossy(&out.stdout);
        // 450 steps sampled every 100: steps 0, 100, ..., 400 are observed.
        assert!(
            stdout.contains("time: steps ") && stdout.contains("(445 unobserved, "),
            "{stdout}"
        );
        assert!(stdout.contains("; 5 observed, "), "{stdout}");
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap())
                .unwrap();
        let t = &summary["time"];
        assert_eq!(t["unobserved_steps"], 445, "{t}");
        assert_eq!(t["observed_steps"], 5, "{t}");
        let part = |k: &str| t[k].as_f64().unwrap_or_else(|| panic!("{k} in {t}"));
        let parts = [
            "steps_seconds",
            "observed_seconds",
            "trace_seconds",
            "checkpoints_seconds",
            "hashes_seconds",
            "other_seconds",
        ];
        assert!(parts.iter().all(|k| part(k) >= 0.0), "{t}");
        let sum: f64 = parts.iter().map(|k| part(k)).sum();
        let wall = summary["wall_seconds"].as_f64().unwrap();
        assert!(
            (sum - wall).abs() <= 1e-9 * wall.max(1.0),
            "{sum} against {wall}: {t}"
        );
        assert!(
            part("steps_seconds") > 0.0 && part("observed_seconds") > 0.0,
            "{t}"
        );
        assert!(summary["checkpoints_written"].as_u64().unwrap() > 0);
        assert!(part("checkpoints_seconds") > 0.0, "{t}");
        if traced {
            assert!(part("trace_seconds") > 0.0, "{t}");
        } else {
            assert_eq!(part("trace_seconds"), 0.0, "no trace, no trace time: {t}");
        }
    }
}

#[test]
fn existing_results_are_not_replaced_without_force() {
    let dir = temp_dir("no-clobber");
    let scene = dir.join("good.toml");
    std::fs::write(&scene, GOOD).unwrap();
    let out_dir = dir.join("out");
    assert!(shearsim(&["run"], &scene, &out_dir).status.success());
    let before = std::fs::read(out_dir.join("trace.mcap")).unwrap();
    let again = shearsim(&["run", "--seed", "3"], &scene, &out_dir);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
    assert_eq!(std::fs::read(out_dir.join("trace.mcap")).unwrap(), before);
    let forced = shearsim(&["run", "--seed", "3", "--force"], &scene, &out_dir);
    assert!(forced.status.success());
    assert_ne!(std::fs::read(out_dir.join("trace.mcap")).unwrap(), before);
}

#[test]
fn help_explains_every_option() {
    let out = Command::new(shearsim_bin("dev"))
        .args(["run", "--help"])
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    for flag in [
        "--out",
        "--steps",
        "--strain",
        "--seed",
        "--transient",
        "--force",
        "--no-trace",
        "--quiet",
        "--threads",
        "--isa",
    ] {
        assert!(help.contains(flag), "run --help lacks {flag}");
    }
    let top = Command::new(shearsim_bin("dev"))
        .arg("--help")
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&top.stdout).contains("run"));
    // The shipped scenes all parse.
    for entry in std::fs::read_dir(workspace().join("fixtures/scenes")).unwrap() {
        let p = entry.unwrap().path();
        shearsim::scene::Scene::from_file(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    }
}

#[test]
fn the_instruction_set_is_checked_named_and_changes_no_bit() {
    let dir = temp_dir("isa");
    let scene = dir.join("good.toml");
    std::fs::write(&scene, GOOD).unwrap();
    // An unknown choice is refused before anything is written, naming the allowed values.
    let bad_out = dir.join("bad");
    let bad = shearsim(&["run", "--isa", "sse4"], &scene, &bad_out);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success());
    assert!(
        err.contains("\"sse4\"") && err.contains("auto, avx512, avx2, baseline"),
        "{err}"
    );
    assert!(!bad_out.exists());
    // Each copy of the step runs the same bits; the summary names the one that ran.
    let best = shearsim::isa::Isa::best();
    let mut hashes = Vec::new();
    for (choice, named) in [
        ("baseline", "baseline".to_string()),
        ("auto", best.to_string()),
    ] {
        let out_dir = dir.join(choice);
        let run = shearsim(&["run", "--isa", choice, "--quiet"], &scene, &out_dir);
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        hashes.push(String::from_utf8_lossy(&run.stdout).trim().to_string());
        let summary: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out_dir.join("summary.json")).unwrap()).unwrap();
        let isa = summary["isa"].as_str().unwrap();
        assert!(isa.starts_with(&named), "{choice}: summary says {isa}");
    }
    assert_eq!(hashes[0], hashes[1]);
    assert!(!hashes[0].is_empty());
    // Asking for AVX2 works exactly where auto picks it, and is an error naming it elsewhere.
    let avx2 = shearsim(
        &["run", "--isa", "avx2", "--quiet"],
        &scene,
        &dir.join("avx2"),
    );
    assert_eq!(avx2.status.success(), best.avx2());
    if !best.avx2() {
        assert!(String::from_utf8_lossy(&avx2.stderr).contains("does not run AVX2"));
    }
    // And AVX-512 exactly where the processor has it.
    let avx512 = shearsim(
        &["run", "--isa", "avx512", "--quiet"],
        &scene,
        &dir.join("avx512"),
    );
    assert_eq!(avx512.status.success(), best.avx512());
    if !best.avx512() {
        assert!(String::from_utf8_lossy(&avx512.stderr).contains("does not run AVX-512F"));
    }
}

/// Unmounts the test's tmpfs however the test ends.
struct Mounted(std::path::PathBuf);

impl Drop for Mounted {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_file_system_too_small_for_the_run_is_refused_before_it_starts() {
    let dir = temp_dir("tiny-disk");
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=256k", "tmpfs"])
        .arg(&dir)
        .output();
    if !mounted.as_ref().is_ok_and(|o| o.status.success()) {
        eprintln!("SKIPPED: cannot mount a small tmpfs here (needs root and mount)");
        return;
    }
    let _guard = Mounted(dir.to_path_buf());
    let scene = workspace().join("fixtures/scenes/quick.toml");
    let out = shearsim(&["run"], &scene, &dir.join("q"));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("not enough space") && err.contains("MB free"),
        "{err}"
    );
    assert!(
        files_in(&dir.join("q")).is_empty(),
        "nothing written: {:?}",
        files_in(&dir.join("q"))
    );
}

/// `shearsim bench` prints one row per standard workload (what it measures is speed, so nothing
/// here asserts a number beyond its being a positive rate).
#[test]
fn bench_prints_the_standard_table() {
    // A short bench: one round of 0.01 s stretches after 10 warm-up steps.
    let bench = |extra: &[&str]| {
        let quick = [
            "bench",
            "--seconds",
            "0.01",
            "--repeats",
            "1",
            "--warmup",
            "10",
        ];
        let out = Command::new(shearsim_bin("dev"))
            .args(quick.iter().chain(extra))
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(out.status.success(), "{text}");
        text
    };
    let text = bench(&["--sizes", "256", "--threads", "1,2", "--rod-sizes", "256"]);
    let rows: Vec<&str> = text.lines().filter(|l| l.starts_with("| ")).collect();
    // Header, four workloads at N = 1024, N = 256 on one and two threads, and the two rod
    // shapes at N = 256.
    assert_eq!(rows.len(), 9, "{text}");
    assert!(
        rows[7].starts_with("| alpha 0.001, Euler, N = 256 | 256 | 1 |"),
        "{text}"
    );
    assert!(
        rows[8].starts_with("| alpha 1, Euler, N = 256 | 256 | 1 |"),
        "{text}"
    );
    for r in &rows[1..] {
        let rate: f64 = r.split('|').nth(6).unwrap().trim().parse().unwrap();
        assert!(rate > 0.0, "{r}");
    }
    // The two-thread row states its speed-up over the one-thread row.
    let speedup: f64 = rows[6].split('|').nth(8).unwrap().trim().parse().unwrap();
    assert!(speedup > 0.0, "{}", rows[6]);
    // One size per workload: no cost over N to show.
    assert!(!text.contains("Cost over N"), "{text}");
    let text = bench(&["--sizes", "256,512", "--threads", "1"]);
    let line = text
        .lines()
        .find(|l| l.starts_with("- disks, Euler: N = 256 1.00, N = 512 "))
        .unwrap_or_else(|| panic!("no cost over N of the disks: {text}"));
    let spread: f64 = line
        .rsplit("largest / smallest ")
        .next()
        .and_then(|v| v.strip_suffix('x'))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    assert!(spread >= 1.0, "{line}");
    let bad = Command::new(shearsim_bin("dev"))
        .args(["bench", "--repeats", "0"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--repeats"));
    // A particle number no scene allows is an error naming it and the allowed values, for
    // the disk and the rod rows alike, before anything is timed.
    for flag in ["--sizes", "--rod-sizes"] {
        let bad = Command::new(shearsim_bin("dev"))
            .args(["bench", flag, "1"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&bad.stderr);
        assert_eq!(bad.status.code(), Some(1), "{flag}: {err}");
        assert!(
            err.contains("N = 1") && err.contains(">= 2"),
            "{flag}: {err}"
        );
        assert!(bad.stdout.is_empty(), "{flag}");
    }
}
