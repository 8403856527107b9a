//! The run loop shared by `run`, `resume` and `replay`: steps the engine and, at fixed step
//! numbers, writes checkpoints, records state hashes and samples observables.
//!
//! Every event happens at the top of a step k and depends on k alone: a checkpoint file when
//! k is a multiple of the checkpoint cadence (and at the last step), an embedded checkpoint
//! every `in_trace` of the scene's cadence, a
//! state hash every `hash_every` samples and at the last step, a sample every `every` steps. So a
//! run resumed from a checkpoint at step k emits, from k on, exactly the messages of the run that
//! was never stopped (the checkpoint carries the averages and the next message number).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use shearsim_core::averages::RunAverages;

use crate::checkpoint::{Checkpoint, DriverState};
use crate::distributions::Distributions;
use crate::engine::{explain, Engine};
use crate::scene::Scene;
use crate::trace::{checkpoint_message, hash_message, sample_messages, Sink};

/// Why the loop ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Stop {
    /// Reached the last step.
    Completed,
    /// Asked to stop (SIGINT or SIGTERM) at this step; a checkpoint of it was written.
    Interrupted(u64),
    /// A step failed; the state is the last good one (that of the step named in the message).
    Failed(String),
}

/// One drive of the engine from its current step to `until`.
pub struct Drive<'a> {
    /// The resolved scene (cadences in steps) and its TOML text as stored in checkpoints.
    pub scene: &'a Scene,
    pub scene_toml: &'a str,
    pub until: u64,
    pub averages: RunAverages,
    /// The distributions the scene asks for (None: none).
    pub distributions: Option<Distributions>,
    pub sink: Option<&'a mut dyn Sink>,
    /// Where checkpoint files go (None: no checkpoint files).
    pub checkpoint_file: Option<PathBuf>,
    /// Steps between checkpoint files instead of the scene's cadence (resume
    /// --checkpoint-every). The trace's embedded checkpoints keep the scene's, so the trace
    /// stays that of the run never stopped.
    pub checkpoint_every: Option<u64>,
    pub interrupt: Option<&'a AtomicBool>,
    pub progress: Option<&'a indicatif::ProgressBar>,
    /// Record the state hash at `until` even off the hash cadence (the end of a run; a replay
    /// that stops mid-run must not, or it would differ from the recorded trace there).
    pub hash_at_end: bool,
}

/// Where a drive's wall time went, in seconds (LAMMPS prints the like at the end of a run).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct TimeSpent {
    /// The steps without observables, and how many.
    pub steps_seconds: f64,
    pub unobserved_steps: u64,
    /// The steps that sample the observables (and the distributions), with the samples.
    pub observed_seconds: f64,
    pub observed_steps: u64,
    /// The samples' and hashes' messages into the trace (encoding, compression, writes).
    pub trace_seconds: f64,
    /// Checkpoints: their bytes, the files (written and synced) and the copies in the trace.
    pub checkpoints_seconds: f64,
    /// The state hashes.
    pub hashes_seconds: f64,
    /// The rest of the loop (the progress bar, the loop itself): the wall time less the others.
    pub other_seconds: f64,
}

impl TimeSpent {
    /// Adds the time `f` takes to `*to`.
    fn add<T>(to: &mut f64, f: impl FnOnce() -> T) -> T {
        let t = Instant::now();
        let out = f();
        *to += t.elapsed().as_secs_f64();
        out
    }

    /// One line for the end of a run: each part's share of `wall` seconds, and an observed
    /// step against an unobserved one.
    pub fn describe(&self, wall: f64) -> String {
        let pc = |x: f64| 100.0 * x / wall.max(f64::MIN_POSITIVE);
        let each = |t: f64, k: u64| {
            if k == 0 {
                "none".to_string()
            } else {
                format!("{:.1} us each", t * 1e6 / k as f64)
            }
        };
        format!(
            "steps {:.1}% ({} unobserved, {}; {} observed, {}), trace {:.1}%, checkpoints {:.1}%, \
             state hashes {:.1}%, other {:.1}%",
            pc(self.steps_seconds + self.observed_seconds),
            self.unobserved_steps,
            each(self.steps_seconds, self.unobserved_steps),
            self.observed_steps,
            each(self.observed_seconds, self.observed_steps),
            pc(self.trace_seconds),
            pc(self.checkpoints_seconds),
            pc(self.hashes_seconds),
            pc(self.other_seconds)
        )
    }
}

/// What a drive did.
#[derive(Clone, Debug)]
pub struct Driven {
    pub stop: Stop,
    /// The next message number as it was at the top of the last step, before that step's events:
    /// the numbering a checkpoint of the final state must carry.
    pub sequence_at_stop: u32,
    pub wall_seconds: f64,
    pub time: TimeSpent,
    pub steps: u64,
    pub checkpoints_written: u64,
    /// Steps between the checkpoint files.
    pub checkpoint_every: u64,
}

/// A checkpoint of the engine's current state with the driver's state.
pub fn checkpoint_of(
    e: &dyn Engine,
    scene_toml: &str,
    averages: &RunAverages,
    distributions: Option<&Distributions>,
    sequence: u32,
) -> Checkpoint {
    let cols = e.columns();
    let mut arena = Vec::with_capacity(e.header().arena_len());
    for c in cols.in_order() {
        arena.extend_from_slice(c);
    }
    Checkpoint {
        scene_toml: scene_toml.to_string(),
        header: *e.header(),
        arena,
        driver: DriverState {
            averages: averages.clone(),
            sequence,
            observers: distributions.map_or(Vec::new(), |d| d.save()),
        },
    }
}

impl Drive<'_> {
    fn sequence(&self) -> u32 {
        self.sink.as_ref().map_or(0, |s| s.sequence())
    }

    fn put(&mut self, m: crate::trace::Message) -> Result<(), String> {
        match self.sink.as_mut() {
            Some(s) => s.put(m),
            None => Ok(()),
        }
    }

    /// Writes the checkpoint file: `bytes` when they are at hand, else a checkpoint of the current
    /// state carrying `sequence`, the message number from before this step's events (a resumed
    /// run emits those events again).
    fn write_checkpoint(
        &self,
        e: &dyn Engine,
        bytes: Option<&[u8]>,
        sequence: u32,
    ) -> Result<(), String> {
        let Some(path) = &self.checkpoint_file else {
            return Ok(());
        };
        let owned;
        let bytes = match bytes {
            Some(b) => b,
            None => {
                owned = checkpoint_of(
                    e,
                    self.scene_toml,
                    &self.averages,
                    self.distributions.as_ref(),
                    sequence,
                )
                .to_bytes();
                &owned
            }
        };
        crate::run::write_atomic(path, bytes)
            .map_err(|x| format!("cannot write checkpoint {}: {x}", path.display()))
    }

    /// [`Drive::write_checkpoint`] of the current state, timed as the checkpoints'.
    fn save_state(
        &self,
        spent: &mut TimeSpent,
        e: &dyn Engine,
        sequence: u32,
    ) -> Result<(), String> {
        TimeSpent::add(&mut spent.checkpoints_seconds, || {
            self.write_checkpoint(e, None, sequence)
        })
    }

    /// Puts `messages` into the trace, if there is one, timed as the trace's.
    fn timed_put(
        &mut self,
        spent: &mut TimeSpent,
        messages: Vec<crate::trace::Message>,
    ) -> Result<(), String> {
        if self.sink.is_none() {
            return Ok(());
        }
        TimeSpent::add(&mut spent.trace_seconds, || {
            messages.into_iter().try_for_each(|m| self.put(m))
        })
    }

    /// Steps between checkpoint files: [`Drive::checkpoint_every`], else the scene's.
    fn file_every(&self) -> u64 {
        self.checkpoint_every
            .unwrap_or_else(|| self.scene.checkpoint_every())
            .max(1)
    }

    /// Runs the loop; `self.averages` holds the averages afterwards.
    pub fn run(&mut self, e: &mut dyn Engine) -> Driven {
        let scene = self.scene;
        let every = scene.sample_every();
        let hash_every = every.saturating_mul(scene.output.hash_every);
        let embed_every = scene
            .checkpoint_every()
            .saturating_mul(scene.checkpoint.in_trace);
        let ck_every = self.file_every();
        let start = Instant::now();
        let k_start = e.header().step;
        let mut last_draw = start;
        let mut written = 0;
        let mut spent = TimeSpent::default();
        let mut top_sequence;
        let stop = loop {
            let k = e.header().step;
            top_sequence = self.sequence();
            let file_due = self.checkpoint_file.is_some() && k.is_multiple_of(ck_every);
            let embed_due = self.sink.is_some() && embed_every > 0 && k.is_multiple_of(embed_every);
            if file_due || embed_due {
                let done = TimeSpent::add(&mut spent.checkpoints_seconds, || {
                    let bytes = checkpoint_of(
                        e,
                        self.scene_toml,
                        &self.averages,
                        self.distributions.as_ref(),
                        self.sequence(),
                    )
                    .to_bytes();
                    if file_due {
                        self.write_checkpoint(e, Some(&bytes), top_sequence)?;
                        written += 1;
                    }
                    if embed_due {
                        self.put(checkpoint_message(e.header().time, bytes))?;
                    }
                    Ok(())
                });
                if let Err(m) = done {
                    break Stop::Failed(m);
                }
            }
            if k.is_multiple_of(hash_every) || (self.hash_at_end && k == self.until) {
                let h = *e.header();
                let hash = TimeSpent::add(&mut spent.hashes_seconds, || e.state_hash());
                let message = hash_message(h.step, h.strain, h.time, hash);
                if let Err(m) = self.timed_put(&mut spent, vec![message]) {
                    break Stop::Failed(m);
                }
            }
            if k >= self.until {
                // The file holds the final state even when the end is off the cadence, so that
                // a resume with a later end goes on from here.
                if self.checkpoint_file.is_some() && !file_due {
                    if let Err(m) = self.save_state(&mut spent, e, top_sequence) {
                        break Stop::Failed(m);
                    }
                    written += 1;
                }
                break Stop::Completed;
            }
            if self.interrupt.is_some_and(|f| f.load(Ordering::Relaxed)) {
                break match self.save_state(&mut spent, e, top_sequence) {
                    Ok(()) => Stop::Interrupted(k),
                    Err(m) => Stop::Failed(m),
                };
            }
            let observed = k.is_multiple_of(every);
            let stepped = if observed {
                TimeSpent::add(&mut spent.observed_seconds, || {
                    match self.distributions.as_mut() {
                        Some(d) => d.sample(e),
                        None => e.step_observed(),
                    }
                    .map(|s| {
                        let rotation = self.averages.push(&s);
                        sample_messages(&s, rotation)
                    })
                })
            } else {
                let mut next = self.until;
                for c in [every, hash_every, ck_every, embed_every] {
                    if let Some(q) = k.checked_div(c) {
                        next = next.min((q + 1).saturating_mul(c));
                    }
                }
                let batch = (next - k).min(4096);
                TimeSpent::add(&mut spent.steps_seconds, || e.steps(batch)).map(|()| Vec::new())
            };
            // The steps done, also by a batch that failed part way.
            let done = e.header().step - k;
            if observed {
                spent.observed_steps += done;
            } else {
                spent.unobserved_steps += done;
            }
            match stepped {
                Ok(messages) => {
                    if let Err(m) = self.timed_put(&mut spent, messages) {
                        return self.finish(
                            Stop::Failed(m),
                            (start, spent),
                            e,
                            k_start,
                            written,
                            top_sequence,
                        );
                    }
                }
                Err(x) => {
                    // The core leaves the last good state in place: keep it.
                    let msg = explain(&x, scene);
                    // Failed at the top step k: its events were emitted already; failed later
                    // inside a batch: no event lies between k and there.
                    let sequence = if e.header().step == k {
                        top_sequence
                    } else {
                        self.sequence()
                    };
                    let saved = self.save_state(&mut spent, e, sequence);
                    break Stop::Failed(match saved {
                        Ok(()) if self.checkpoint_file.is_some() => {
                            written += 1;
                            format!(
                                "{msg}; the last good state (step {}) is checkpointed",
                                e.header().step
                            )
                        }
                        Ok(()) => msg,
                        Err(w) => format!("{msg}; {w}"),
                    });
                }
            }
            if let Some(pb) = self.progress {
                let now = Instant::now();
                if now - last_draw > Duration::from_millis(200) {
                    pb.set_position(e.header().step);
                    pb.set_message(format!("{:.4}", e.header().strain));
                    last_draw = now;
                }
            }
        };
        self.finish(stop, (start, spent), e, k_start, written, top_sequence)
    }

    fn finish(
        &self,
        stop: Stop,
        (start, mut time): (Instant, TimeSpent),
        e: &dyn Engine,
        k_start: u64,
        written: u64,
        sequence_at_stop: u32,
    ) -> Driven {
        let wall_seconds = start.elapsed().as_secs_f64();
        let parts = time.steps_seconds
            + time.observed_seconds
            + time.trace_seconds
            + time.checkpoints_seconds
            + time.hashes_seconds;
        time.other_seconds = (wall_seconds - parts).max(0.0);
        Driven {
            stop,
            sequence_at_stop,
            wall_seconds,
            time,
            steps: e.header().step - k_start,
            checkpoints_written: written,
            checkpoint_every: self.file_every(),
        }
    }
}
