//! Checkpoints and exact resume (DESIGN.md rule 3): a run stopped and resumed ends in the same
//! state bytes, the same averages and, from the resume point on, the same trace messages as the
//! run never stopped; a run killed with SIGKILL resumes from its last checkpoint; a damaged
//! checkpoint is refused whole.

use std::path::Path;
use std::process::Command;

use shearsim::checkpoint::Checkpoint;
use shearsim::run::{resume, run_scene, RunOptions, Until};
use shearsim::scene::Scene;
use shearsim::trace::CHECKPOINT_TOPIC;
use shearsim_tests::{shearsim_bin, temp_dir};

const SCENE: &str = r#"
[particles]
n = 128
alpha = 1.0
phi = 0.85
[flow]
kind = "simple_shear"
rate = 2e-3
[run]
seed = 6
steps = 4000
transient_steps = 500
[output]
every = 50
hash_every = 3
[checkpoint]
every = 400
in_trace = 2
"#;

fn opts(out: &Path) -> RunOptions {
    RunOptions {
        out: out.to_path_buf(),
        force: false,
        trace: true,
        progress: false,
        threads: Default::default(),
        isa: Default::default(),
        pair_loop: Default::default(),
        checkpoint_every: None,
    }
}

/// (sequence, topic, log_time, data) of every message of a trace, in sequence order.
fn messages(path: &Path) -> Vec<(u32, String, u64, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    let mut v: Vec<_> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (
                m.sequence,
                m.channel.topic.clone(),
                m.log_time,
                m.data.to_vec(),
            )
        })
        .collect();
    v.sort_by_key(|m| m.0);
    v
}

#[test]
fn stop_and_resume_equals_the_uninterrupted_run() {
    let dir = temp_dir("resume");
    let scene = Scene::from_toml(SCENE).unwrap();
    let whole = run_scene(&scene, &opts(&dir.join("whole"))).unwrap();

    let mut half = scene.clone();
    half.run.steps = Some(2000);
    let first = run_scene(&half, &opts(&dir.join("split"))).unwrap();
    assert_eq!(first.step, 2000);
    let ck = dir.join("split").join("checkpoint.ckpt");
    let resumed = resume(&ck, Some(Until::Steps(4000)), &opts(&dir.join("split"))).unwrap();

    assert_eq!(resumed.final_hash, whole.final_hash);
    let (a, b) = (
        Checkpoint::read(&dir.join("whole/checkpoint.ckpt")).unwrap(),
        Checkpoint::read(&ck).unwrap(),
    );
    assert_eq!(a.header, b.header);
    assert!(
        a.arena
            .iter()
            .zip(&b.arena)
            .all(|(x, y)| x.to_bits() == y.to_bits()),
        "state bytes"
    );
    for (k, v) in &whole.averages {
        let w = &resumed.averages[k];
        assert!(
            v.0.to_bits() == w.0.to_bits() || (v.0.is_nan() && w.0.is_nan()),
            "average {k}: {v:?} vs {w:?}"
        );
    }

    // From the resume point on the traces agree message for message, sequence numbers included.
    let all = messages(&dir.join("whole/trace.mcap"));
    let tail = messages(&dir.join("split/trace.from-2000.mcap"));
    let start = tail[0].0;
    let expected: Vec<_> = all.iter().filter(|m| m.0 >= start).cloned().collect();
    assert!(
        tail.len() > 100,
        "the resumed stretch has many messages ({})",
        tail.len()
    );
    assert_eq!(tail.len(), expected.len());
    for (x, y) in tail.iter().zip(&expected) {
        assert_eq!(x, y, "message {} differs", x.0);
    }
}

/// A resume that writes its checkpoint files at another cadence (--checkpoint-every) traces on as
/// the run never stopped (the embedded checkpoints keep the scene's cadence), and a run whose end
/// is off its cadence leaves the final state in its checkpoint file.
#[test]
fn a_resume_at_another_checkpoint_cadence_traces_as_the_run_never_stopped() {
    let dir = temp_dir("cadence");
    let scene = Scene::from_toml(SCENE).unwrap();
    let whole = run_scene(&scene, &opts(&dir.join("whole"))).unwrap();
    // Files at 0, 400, ..., 4000: the end is on the cadence, nothing more.
    assert_eq!(
        (whole.checkpoints_written, whole.checkpoint_every),
        (11, 400)
    );

    let mut half = scene.clone();
    half.run.steps = Some(1900);
    let first = run_scene(&half, &opts(&dir.join("split"))).unwrap();
    // 0, 400, ..., 1600, and the end (1900), off the cadence.
    assert_eq!(first.checkpoints_written, 6);
    let ck = dir.join("split").join("checkpoint.ckpt");
    assert_eq!(Checkpoint::read(&ck).unwrap().header.step, 1900);
    let every = RunOptions {
        checkpoint_every: Some(700),
        ..opts(&dir.join("split"))
    };
    let resumed = resume(&ck, Some(Until::Steps(4000)), &every).unwrap();
    assert_eq!(resumed.final_hash, whole.final_hash);
    // 2100, 2800, 3500 and the end.
    assert_eq!(
        (resumed.checkpoints_written, resumed.checkpoint_every),
        (4, 700)
    );
    assert_eq!(Checkpoint::read(&ck).unwrap().header.step, 4000);
    let all = messages(&dir.join("whole/trace.mcap"));
    let tail = messages(&dir.join("split/trace.from-1900.mcap"));
    let expected: Vec<_> = all.iter().filter(|m| m.0 >= tail[0].0).cloned().collect();
    let embedded =
        |m: &[(u32, String, u64, Vec<u8>)]| m.iter().filter(|x| x.1 == CHECKPOINT_TOPIC).count();
    // Embedded at 2400, 3200 and 4000 (every 2 x 400 steps), none at the files' cadence.
    assert_eq!(embedded(&tail), 3);
    assert_eq!(tail, expected);

    // A cadence below 1 is refused before anything is written.
    let bad = Command::new(shearsim_bin("release"))
        .arg("resume")
        .arg(&ck)
        .args(["--checkpoint-every", "0", "--out"])
        .arg(dir.join("bad"))
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("\"0\"") && err.contains("integers >= 1"),
        "{err}"
    );
    assert!(!dir.join("bad").exists());
}

#[test]
fn a_killed_run_resumes_from_its_last_checkpoint() {
    let dir = temp_dir("kill");
    let scene_path = dir.join("scene.toml");
    // Long enough to be killed mid-way, with frequent checkpoints.
    let text = SCENE
        .replace("steps = 4000", "steps = 400000")
        .replace("every = 400", "every = 2000");
    std::fs::write(&scene_path, &text).unwrap();
    let bin = shearsim_bin("release");
    let run = |out: &Path| {
        Command::new(&bin)
            .arg("run")
            .arg(&scene_path)
            .arg("--out")
            .arg(out)
            .arg("--quiet")
            .output()
    };
    let whole = run(&dir.join("whole")).unwrap();
    assert!(whole.status.success());
    let whole_hash = String::from_utf8(whole.stdout).unwrap().trim().to_string();

    let out = dir.join("killed");
    let mut child = Command::new(&bin)
        .arg("run")
        .arg(&scene_path)
        .arg("--out")
        .arg(&out)
        .arg("--quiet")
        .spawn()
        .unwrap();
    let ck = out.join("checkpoint.ckpt");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    // Kill once a checkpoint beyond the start exists.
    loop {
        if let Ok(c) = Checkpoint::read(&ck) {
            if c.header.step >= 20000 {
                break;
            }
        }
        assert!(
            std::time::Instant::now() < deadline,
            "no checkpoint appeared"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL
    let status = child.wait().unwrap();
    assert!(!status.success());
    let at = Checkpoint::read(&ck)
        .expect("the last checkpoint is intact after SIGKILL")
        .header
        .step;
    assert!(at < 400000, "killed before the end");
    let resumed = Command::new(&bin)
        .arg("resume")
        .arg(&ck)
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    assert_eq!(
        String::from_utf8(resumed.stdout).unwrap().trim(),
        whole_hash
    );
    // The resumed stretch's trace matches the uninterrupted trace from the resume point on.
    let tail = messages(&out.join(format!("trace.from-{at}.mcap")));
    let all = messages(&dir.join("whole/trace.mcap"));
    let expected: Vec<_> = all.iter().filter(|m| m.0 >= tail[0].0).cloned().collect();
    assert_eq!(tail, expected);
}

fn small_checkpoint() -> Vec<u8> {
    let dir = temp_dir("small-ck");
    let text = r#"
[particles]
n = 16
alpha = 0.5
phi = 0.1
[flow]
kind = "simple_shear"
rate = 1e-2
[run]
seed = 1
steps = 20
"#;
    let scene = Scene::from_toml(text).unwrap();
    run_scene(
        &scene,
        &RunOptions {
            trace: false,
            ..opts(&dir)
        },
    )
    .unwrap();
    std::fs::read(dir.join("checkpoint.ckpt")).unwrap()
}

#[test]
fn every_single_byte_corruption_and_every_truncation_is_detected() {
    let good = small_checkpoint();
    assert!(Checkpoint::from_bytes(&good).is_ok());
    let mut bytes = good.clone();
    for k in 0..bytes.len() {
        for flip in [0x01u8, 0x80, 0xff] {
            bytes[k] ^= flip;
            assert!(
                Checkpoint::from_bytes(&bytes).is_err(),
                "byte {k} ^ {flip:#x} went unnoticed"
            );
            bytes[k] ^= flip;
        }
    }
    for len in 0..good.len() {
        assert!(
            Checkpoint::from_bytes(&good[..len]).is_err(),
            "truncation to {len} bytes"
        );
    }
    let mut longer = good.clone();
    longer.push(0);
    assert!(Checkpoint::from_bytes(&longer).is_err());
}

#[test]
fn wrong_version_and_wrong_scene_are_named() {
    let good = Checkpoint::from_bytes(&small_checkpoint()).unwrap();
    // Another format version, with a valid checksum.
    let mut b = good.to_bytes();
    b[8] = 2;
    let body = b.len() - 8;
    let sum = shearsim_core::hash::fnv1a64(&b[..body]);
    b[body..].copy_from_slice(&sum.to_le_bytes());
    let e = Checkpoint::from_bytes(&b).unwrap_err().0;
    assert!(e.contains("format version 2"), "{e}");
    // A scene that does not belong to the state (another particle count), re-checksummed.
    let mut other = good.clone();
    other.scene_toml = other.scene_toml.replace("n = 16", "n = 32");
    let parsed = Checkpoint::from_bytes(&other.to_bytes()).unwrap();
    let e = parsed.scene().unwrap_err().0;
    assert!(e.contains("does not match its state"), "{e}");
}

#[test]
fn sigterm_stops_with_a_checkpoint_and_a_complete_trace() {
    let dir = temp_dir("sigterm");
    let scene_path = dir.join("scene.toml");
    let text = SCENE
        .replace("steps = 4000", "steps = 400000")
        .replace("every = 400", "every = 100000");
    std::fs::write(&scene_path, &text).unwrap();
    let bin = shearsim_bin("release");
    let out = dir.join("run");
    let mut child = Command::new(&bin)
        .arg("run")
        .arg(&scene_path)
        .arg("--out")
        .arg(&out)
        .arg("--quiet")
        .spawn()
        .unwrap();
    // Wait until the run is under way (its first checkpoint, at step 0, exists).
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while !out.join("checkpoint.ckpt").exists() {
        assert!(
            std::time::Instant::now() < deadline,
            "the run did not start"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    assert!(Command::new("kill")
        .arg("-TERM")
        .arg(child.id().to_string())
        .status()
        .unwrap()
        .success());
    let status = child.wait().unwrap();
    assert_eq!(
        status.code(),
        Some(130),
        "stopped by SIGTERM: exit status 130"
    );
    let ck = Checkpoint::read(&out.join("checkpoint.ckpt")).unwrap();
    assert!(
        ck.header.step > 0 && ck.header.step < 400000,
        "checkpoint at the stop: {}",
        ck.header.step
    );
    assert!(
        !ck.header.step.is_multiple_of(100000),
        "written at the signal, off the cadence"
    );
    let t = shearsim::tracefile::RecordedTrace::read(&out.join("trace.mcap")).unwrap();
    assert_eq!(t.truncated, None, "the trace was completed");
    assert!(t.metadata["run_summary"]["status"].starts_with("interrupted at step"));
}

#[test]
fn a_failing_step_stops_with_a_checkpoint_of_the_last_good_state() {
    let dir = temp_dir("blowup");
    // A time step far beyond any stability limit: the stability guard refuses the first step.
    let text = SCENE.replace("seed = 6", "seed = 6\ndt = 1e300");
    let scene = Scene::from_toml(&text).unwrap();
    let err = run_scene(&scene, &opts(&dir)).unwrap_err().0;
    assert!(
        err.contains("unstable step") && err.contains("particle") && err.contains("skin"),
        "{err}"
    );
    assert!(err.contains("is checkpointed"), "{err}");
    let ck = Checkpoint::read(&dir.join("checkpoint.ckpt")).unwrap();
    assert!(
        ck.arena.iter().all(|v| v.is_finite()),
        "the checkpointed state is the last good one"
    );
    assert!(
        err.contains(&format!("unstable step {}", ck.header.step)),
        "{err}"
    );
    let t = shearsim::tracefile::RecordedTrace::read(&dir.join("trace.mcap")).unwrap();
    assert!(t.metadata["run_summary"]["status"].starts_with("stopped: unstable step"));
}

/// A stop requested at a step where events fire (here the very first, with its hash and
/// embedded checkpoint): the checkpoint carries the message numbering from before those events,
/// so the resumed trace still matches the uninterrupted one message for message.
#[test]
fn an_interrupt_at_an_event_step_resumes_with_the_right_numbering() {
    use shearsim::driver::{Drive, Stop};
    use shearsim::engine::{with_engine, Buffers, Start};
    use shearsim::trace::{Sink, TraceWriter};
    use std::sync::atomic::AtomicBool;

    let dir = temp_dir("interrupt-event");
    let scene = Scene::from_toml(SCENE).unwrap().resolved();
    let whole = run_scene(&scene, &opts(&dir.join("whole"))).unwrap();

    let out = dir.join("stopped");
    std::fs::create_dir_all(&out).unwrap();
    let toml_text = toml_text(&scene);
    let mut trace = TraceWriter::create(&out.join("trace.mcap"), &toml_text, 0).unwrap();
    let mut bufs = Buffers::for_scene(&scene).unwrap();
    let stop = AtomicBool::new(true);
    let driven = with_engine(&scene, &mut bufs, Start::Fresh, |e| {
        let mut d = Drive {
            scene: &scene,
            scene_toml: &toml_text,
            until: scene.total_steps(),
            averages: shearsim_core::averages::RunAverages::new(
                scene.gdot(),
                scene.transient_steps(),
            ),
            distributions: None,
            sink: Some(&mut trace as &mut dyn Sink),
            checkpoint_file: Some(out.join("checkpoint.ckpt")),
            checkpoint_every: None,
            interrupt: Some(&stop),
            progress: None,
            hash_at_end: true,
        };
        d.run(e)
    })
    .unwrap();
    assert_eq!(driven.stop, Stop::Interrupted(0));
    assert!(
        trace.sequence() > 0,
        "step 0 emitted its events before the stop"
    );
    assert_eq!(
        Checkpoint::read(&out.join("checkpoint.ckpt"))
            .unwrap()
            .driver
            .sequence,
        0
    );
    let resumed = resume(&out.join("checkpoint.ckpt"), None, &opts(&out)).unwrap();
    assert_eq!(resumed.final_hash, whole.final_hash);
    assert_eq!(
        messages(&out.join("trace.from-0.mcap")),
        messages(&dir.join("whole/trace.mcap"))
    );
}

/// The scene text as a run stores it.
fn toml_text(scene: &Scene) -> String {
    shearsim::scene::to_toml(scene)
}
