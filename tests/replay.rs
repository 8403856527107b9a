//! Replay, inspection, export and diff of traces (DESIGN.md rule 5): a replay of a recorded trace
//! is identical; a replay from a perturbed embedded checkpoint names the first differing step;
//! `diff` finds the first difference; the export agrees with the Python `mcap` reader.

use std::path::Path;
use std::process::Command;
use std::sync::Arc;

use shearsim::checkpoint::Checkpoint;
use shearsim::inspect::{diff, export_csv};
use shearsim::replay::replay;
use shearsim::run::{run_scene, RunOptions};
use shearsim::scene::Scene;
use shearsim::trace::CHECKPOINT_TOPIC;
use shearsim_tests::{temp_dir, workspace};

const SCENE: &str = r#"
[particles]
n = 128
alpha = 0.5
phi = 0.86
[flow]
kind = "simple_shear"
rate = 2e-3
[run]
seed = 8
steps = 3000
[output]
every = 30
hash_every = 2
[checkpoint]
every = 250
in_trace = 2
"#;

fn recorded(dir: &Path, seed: u64) -> std::path::PathBuf {
    let mut scene = Scene::from_toml(SCENE).unwrap();
    scene.run.seed = seed;
    run_scene(
        &scene,
        &RunOptions {
            out: dir.to_path_buf(),
            force: false,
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

/// Copies a trace, passing every message through `edit`.
fn rewrite(from: &Path, to: &Path, edit: impl Fn(&str, &[u8]) -> Vec<u8>) {
    let bytes = std::fs::read(from).unwrap();
    let mut w =
        mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(to).unwrap())).unwrap();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let data = edit(&m.channel.topic, &m.data);
        w.write(&mcap::Message {
            data: data.into(),
            channel: Arc::clone(&m.channel),
            ..m
        })
        .unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn replay_of_a_recorded_trace_is_identical() {
    let dir = temp_dir("replay-same");
    let trace = recorded(&dir, 8);
    let r = replay(&trace, 0, None, None, &dir).unwrap();
    assert_eq!(r.difference, None);
    assert_eq!((r.start_step, r.end_step), (0, 3000));
    assert!(r.messages_checked > 1500, "{} messages", r.messages_checked);
    // From the middle: starts at the embedded checkpoint at or before the step asked for.
    let r = replay(&trace, 1700, Some(2600), None, &dir).unwrap();
    assert_eq!((r.start_step, r.difference), (1500, None));
}

#[test]
fn a_one_bit_change_of_an_embedded_checkpoint_is_found_at_its_step() {
    let dir = temp_dir("replay-bit");
    let trace = recorded(&dir, 8);
    let bad = dir.join("perturbed.mcap");
    rewrite(&trace, &bad, |topic, data| {
        if topic != CHECKPOINT_TOPIC {
            return data.to_vec();
        }
        let mut ck = Checkpoint::from_bytes(data).unwrap();
        if ck.header.step == 1500 {
            ck.arena[17] = f64::from_bits(ck.arena[17].to_bits() ^ 1); // one ulp of x[17]
        }
        ck.to_bytes()
    });
    let r = replay(&bad, 1500, None, None, &dir).unwrap();
    let d = r.difference.expect("the perturbation is found");
    // The first recorded quantity computed from the perturbed state: the hash at step 1500
    // (1500 is a multiple of every * hash_every = 60).
    assert_eq!(d.step, Some(1500), "{d}");
    assert_eq!(
        (d.topic.as_str(), d.field.as_str()),
        ("/state/hash", "hash"),
        "{d}"
    );
    // Replaying from before the perturbed checkpoint recomputes it and names it.
    let r = replay(&bad, 1000, None, None, &dir).unwrap();
    let d = r.difference.expect("found again");
    assert_eq!(
        (d.step, d.topic.as_str()),
        (Some(1500), CHECKPOINT_TOPIC),
        "{d}"
    );
}

#[test]
fn diff_finds_the_first_difference() {
    let dir = temp_dir("diff");
    let a = recorded(&dir.join("a"), 8);
    let b = recorded(&dir.join("b"), 8);
    let c = recorded(&dir.join("c"), 9);
    assert_eq!(diff(&a, &b).unwrap(), None, "two runs of one scene");
    let d = diff(&a, &c).unwrap().expect("another seed differs");
    assert!(d.contains("message 0 (/state/checkpoint at step 0)"), "{d}");
    let ck = dir.join("a/checkpoint.ckpt");
    let mut other = Checkpoint::read(&ck).unwrap();
    other.arena[128 + 5] += 1e-9; // y of particle 5
    let p = dir.join("other.ckpt");
    other.write(&p).unwrap();
    let d = diff(&ck, &p).unwrap().unwrap();
    assert!(d.starts_with("column y, particle 5"), "{d}");
    assert!(
        diff(&ck, &a).is_err(),
        "a checkpoint and a trace are not compared"
    );
}

#[test]
fn damaged_traces_are_refused_or_read_only_up_to_the_damage() {
    let dir = temp_dir("damaged");
    let trace = recorded(&dir, 8);
    let bytes = std::fs::read(&trace).unwrap();
    // Flipping bytes inside the data section: the chunk CRC (or the decoder) catches each.
    let good = shearsim::tracefile::RecordedTrace::parse(&bytes).unwrap();
    for at in (100..bytes.len() - 2000).step_by(bytes.len() / 37) {
        let mut b = bytes.clone();
        b[at] ^= 0x40;
        match shearsim::tracefile::RecordedTrace::parse(&b) {
            Err(_) => {}
            Ok(t) => assert!(
                t.truncated.is_some() || t.messages != good.messages,
                "flip at byte {at} of {} went unnoticed",
                bytes.len()
            ),
        }
    }
    // Cut short, as a killed run leaves its trace: what is intact is read, and it says so.
    let t = shearsim::tracefile::RecordedTrace::parse(&bytes[..bytes.len() / 2]).unwrap();
    assert!(t.truncated.is_some());
    assert!(!t.messages.is_empty() && t.messages.len() < good.messages.len());
}

#[test]
fn export_agrees_with_the_python_mcap_reader() {
    let dir = temp_dir("python");
    let trace = recorded(&dir, 8);
    let csv = dir.join("csv");
    let files = export_csv(&trace, &csv).unwrap();
    // Every channel but /distributions (the scene asks for none) has messages.
    assert_eq!(files.len(), shearsim::trace::CHANNELS.len() - 1);
    let venv = workspace().join("target").join("pyvenv");
    let python = venv.join("bin").join("python");
    if !python.exists() {
        let made = Command::new("python3")
            .arg("-m")
            .arg("venv")
            .arg(&venv)
            .status()
            .expect("python3 runs");
        assert!(made.success(), "python3 -m venv failed");
    }
    let pip = Command::new(&python)
        .args(["-m", "pip", "install", "--quiet", "mcap>=1.1"])
        .status()
        .unwrap();
    assert!(
        pip.success(),
        "pip install mcap failed (PyPI must be reachable)"
    );
    let out = Command::new(&python)
        .arg(workspace().join("tests/python/read_trace.py"))
        .arg(&trace)
        .arg(&csv)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "python reader: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("values agree"));
}

#[test]
fn dump_writes_the_state_at_a_step_as_a_resumable_checkpoint_and_csv() {
    let dir = temp_dir("dump");
    let trace = recorded(&dir.join("run"), 8);
    let final_hash = Checkpoint::read(&dir.join("run/checkpoint.ckpt"))
        .unwrap()
        .header;
    let r = replay(&trace, 1200, None, Some(2100), &dir.join("dump")).unwrap();
    assert_eq!(r.difference, None);
    assert_eq!(r.dumped.len(), 2);
    let ck = Checkpoint::read(&dir.join("dump/dump-2100.ckpt")).unwrap();
    assert_eq!(ck.header.step, 2100);
    let csv = std::fs::read_to_string(dir.join("dump/dump-2100.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "index,x,y,ux,uy,theta,angle,diameter");
    assert_eq!(lines.len(), 1 + 128);
    let x17: f64 = lines[1 + 17].split(',').nth(1).unwrap().parse().unwrap();
    assert_eq!(
        x17.to_bits(),
        ck.arena[17].to_bits(),
        "the CSV holds the exact values"
    );
    // Resuming the dump ends where the recorded run ended, bit for bit.
    let out = dir.join("dump");
    let rep = shearsim::run::resume(
        &dir.join("dump/dump-2100.ckpt"),
        None,
        &RunOptions {
            out: out.clone(),
            force: false,
            trace: true,
            progress: false,
            threads: Default::default(),
            isa: Default::default(),
            pair_loop: Default::default(),
            checkpoint_every: None,
        },
    )
    .unwrap();
    assert_eq!(rep.step, final_hash.step);
    let end = Checkpoint::read(&out.join("checkpoint.ckpt")).unwrap();
    assert_eq!(end.header, final_hash);
    assert_eq!(
        diff(
            &out.join("checkpoint.ckpt"),
            &dir.join("run/checkpoint.ckpt")
        )
        .unwrap(),
        None
    );
}
