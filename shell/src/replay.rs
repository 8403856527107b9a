//! `shearsim replay`: restart from the nearest embedded checkpoint of a trace, re-run, and check
//! every recorded message (observables, state hashes, embedded checkpoints) against the re-run.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::checkpoint::Checkpoint;
use crate::distributions::Distributions;
use crate::driver::{checkpoint_of, Drive, Stop};
use crate::engine::{explain, with_engine, Buffers, Start};
use crate::trace::{Message, Sink, CHECKPOINT_TOPIC};
use crate::tracefile::{first_json_difference, Recorded, RecordedTrace};

/// The first place where a re-run and its recording part.
#[derive(Clone, Debug, PartialEq)]
pub struct Difference {
    pub sequence: u32,
    pub step: Option<u64>,
    pub topic: String,
    pub field: String,
    pub recorded: String,
    pub replayed: String,
}

impl std::fmt::Display for Difference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let step = self.step.map_or("?".to_string(), |s| s.to_string());
        write!(
            f,
            "first difference at step {step} (message {}): {} field {}: recorded {}, replayed {}",
            self.sequence, self.topic, self.field, self.recorded, self.replayed
        )
    }
}

/// What a replay found.
#[derive(Clone, Debug)]
pub struct ReplayReport {
    /// The embedded checkpoint the replay started from.
    pub start_step: u64,
    pub end_step: u64,
    pub messages_checked: usize,
    pub difference: Option<Difference>,
    /// Files written by --dump.
    pub dumped: Vec<PathBuf>,
}

/// Compares the re-run's messages with the recorded ones, by sequence number.
struct Comparator<'a> {
    recorded: BTreeMap<u32, &'a Recorded>,
    next: u32,
    checked: usize,
    difference: Option<Difference>,
    last_recorded: u32,
}

fn describe(topic: &str, rec: &[u8], new: &[u8]) -> (Option<u64>, String, String, String) {
    if topic == CHECKPOINT_TOPIC {
        let step = Checkpoint::from_bytes(new).ok().map(|c| c.header.step);
        let at = rec
            .iter()
            .zip(new)
            .position(|(a, b)| a != b)
            .unwrap_or(rec.len().min(new.len()));
        return (
            step,
            format!("byte {at}"),
            format!("{} bytes", rec.len()),
            format!("{} bytes", new.len()),
        );
    }
    let (a, b) = (
        serde_json::from_slice::<serde_json::Value>(rec),
        serde_json::from_slice::<serde_json::Value>(new),
    );
    match (a, b) {
        (Ok(a), Ok(b)) => {
            let step = b["step"].as_u64();
            let (field, x, y) =
                first_json_difference(&a, &b).unwrap_or(("encoding".into(), "".into(), "".into()));
            (step, field, x, y)
        }
        _ => (
            None,
            "body".into(),
            String::from_utf8_lossy(rec).into(),
            String::from_utf8_lossy(new).into(),
        ),
    }
}

impl Sink for Comparator<'_> {
    fn put(&mut self, m: Message) -> Result<(), String> {
        let seq = self.next;
        self.next = self.next.wrapping_add(1);
        let Some(rec) = self.recorded.get(&seq) else {
            return Err(format!(
                "the trace ends (last message {}) before the replay does: message {seq} on {} has no recording",
                self.last_recorded, m.topic
            ));
        };
        self.checked += 1;
        if rec.topic != m.topic || rec.data != m.data || rec.log_time != m.log_time {
            let (step, field, recorded, replayed) = if rec.topic != m.topic {
                (None, "topic".into(), rec.topic.clone(), m.topic.to_string())
            } else if rec.data == m.data {
                (
                    rec.step(),
                    "log_time".into(),
                    rec.log_time.to_string(),
                    m.log_time.to_string(),
                )
            } else {
                describe(m.topic, &rec.data, &m.data)
            };
            self.difference = Some(Difference {
                sequence: seq,
                step,
                topic: m.topic.into(),
                field,
                recorded,
                replayed,
            });
            return Err("difference".into());
        }
        Ok(())
    }

    fn sequence(&self) -> u32 {
        self.next
    }
}

/// Replays `trace` from the last embedded checkpoint at or before `from` up to step `to` (default:
/// the last recorded step). With `dump`, also writes the state at that step as a checkpoint and as
/// CSV into `dump_dir`, and stops there.
pub fn replay(
    trace: &Path,
    from: u64,
    to: Option<u64>,
    dump: Option<u64>,
    dump_dir: &Path,
) -> Result<ReplayReport, String> {
    let t = RecordedTrace::read(trace)?;
    let checkpoints = t.checkpoints();
    let Some(&(start_step, index)) = checkpoints.iter().rev().find(|(s, _)| *s <= from) else {
        return Err(match checkpoints.first() {
            Some((s, _)) => {
                format!("no embedded checkpoint at or before step {from}: the first is at step {s}")
            }
            None => "the trace holds no embedded checkpoint to replay from".into(),
        });
    };
    let ck = Checkpoint::from_bytes(&t.messages[index].data)
        .map_err(|e| format!("embedded checkpoint at step {start_step}: {e}"))?;
    let scene = ck.scene().map_err(|e| e.0)?;
    let last_recorded = t
        .messages
        .iter()
        .filter_map(|m| m.step())
        .max()
        .unwrap_or(start_step);
    let mut end = to.unwrap_or(last_recorded);
    if let Some(d) = dump {
        if d < start_step {
            return Err(format!(
                "--dump {d} is before the replay's start (step {start_step})"
            ));
        }
        end = d;
    }
    if end > scene.total_steps() {
        return Err(format!(
            "--to {end} is beyond the run's last step {}",
            scene.total_steps()
        ));
    }
    if end < start_step {
        return Err(format!(
            "--to {end} is before the replay's start (step {start_step})"
        ));
    }
    let mut bufs = Buffers::holding(&scene, ck.header, &ck.arena)?;
    let distributions = Distributions::resumed(&scene, &ck.header, &ck.driver.observers)?;
    let mut cmp = Comparator {
        recorded: t.messages.iter().map(|m| (m.sequence, m)).collect(),
        next: ck.driver.sequence,
        checked: 0,
        difference: None,
        last_recorded: t.messages.last().map_or(0, |m| m.sequence),
    };
    let mut dumped = Vec::new();
    let outcome = with_engine(&scene, &mut bufs, Start::AsIs, |e| {
        let mut drive = Drive {
            scene: &scene,
            scene_toml: &ck.scene_toml,
            until: end,
            averages: ck.driver.averages.clone(),
            distributions,
            sink: Some(&mut cmp),
            checkpoint_file: None,
            checkpoint_every: None,
            interrupt: None,
            progress: None,
            hash_at_end: false,
        };
        let driven = drive.run(e);
        let averages = drive.averages;
        let distributions = drive.distributions;
        let mut dump_result = Ok(());
        if let (Some(d), Stop::Completed) = (dump, &driven.stop) {
            // The dump continues the recorded numbering, so a run resumed from it traces on
            // exactly as the recorded run did.
            let sequence = driven.sequence_at_stop;
            let dist = distributions.as_ref();
            dump_result = write_dump(e, &ck.scene_toml, &averages, dist, sequence, d, dump_dir)
                .map(|files| dumped = files);
        }
        (driven.stop, dump_result)
    })
    .map_err(|e| explain(&e, &scene))?;
    let (stop, dump_result) = outcome;
    dump_result?;
    if let Stop::Failed(m) = stop {
        if cmp.difference.is_none() {
            return Err(m);
        }
    }
    Ok(ReplayReport {
        start_step,
        end_step: end,
        messages_checked: cmp.checked,
        difference: cmp.difference,
        dumped,
    })
}

/// The state at `step` as a checkpoint file and a CSV file (one row a particle).
fn write_dump(
    e: &mut dyn crate::engine::Engine,
    scene_toml: &str,
    averages: &shearsim_core::averages::RunAverages,
    distributions: Option<&Distributions>,
    sequence: u32,
    step: u64,
    dir: &Path,
) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(dir).map_err(|x| format!("cannot create {}: {x}", dir.display()))?;
    let ck = checkpoint_of(e, scene_toml, averages, distributions, sequence);
    let ck_path = dir.join(format!("dump-{step}.ckpt"));
    ck.write(&ck_path)
        .map_err(|x| format!("cannot write {}: {x}", ck_path.display()))?;
    let c = e.columns();
    let mut csv = String::from("index,x,y,ux,uy,theta,angle,diameter\n");
    for i in 0..c.x.len() {
        // For people reading the CSV only; never fed back into a state.
        let theta = c.uy[i].atan2(c.ux[i]);
        csv.push_str(&format!(
            "{i},{},{},{},{},{},{},{}\n",
            c.x[i], c.y[i], c.ux[i], c.uy[i], theta, c.angle[i], c.diameter[i]
        ));
    }
    let csv_path = dir.join(format!("dump-{step}.csv"));
    crate::run::write_atomic(&csv_path, csv.as_bytes())
        .map_err(|x| format!("cannot write {}: {x}", csv_path.display()))?;
    Ok(vec![ck_path, csv_path])
}
