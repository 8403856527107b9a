//! The rods' force loop: in lanes (two listed pairs at a time, every test a lane mask) or with
//! branches (the staged loop, which skips the pairs that do not touch). Both give the same bits
//! (tests/lanes.rs, tests/pair_loop.rs), so the choice is only one of speed, and which is faster
//! depends on the processor and on N: the branches win where the branch predictor learns a
//! step's outcomes, which repeat from step to step in small systems, and how far that reaches
//! differs between processors (README, Performance). `auto`, the default, therefore times both
//! on the run itself, as HOOMD-blue's autotuner does for its kernels' launch parameters: a few
//! alternated stretches of each at the start, again every few minutes, then the faster one.
//! The timed stretches are steps of the run (nothing is repeated or thrown away).
//!
//! Disks and the implicit scheme have one loop; the choice does not apply there.

use std::fmt;
use std::time::{Duration, Instant};

use serde::Serialize;

/// What `--pair-loop` asks for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PairLoop {
    /// Time both, run the faster.
    Auto(Tuning),
    Lanes,
    Branches,
}

impl Default for PairLoop {
    fn default() -> Self {
        PairLoop::Auto(Tuning::default())
    }
}

/// How `auto` times the two loops.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tuning {
    /// Steps per timed stretch; `None`: enough for about 20 ms (2e5 / N steps, at least 4).
    pub probe_steps: Option<u64>,
    /// Timed stretches of each loop per timing (alternated; the medians are compared).
    pub rounds: usize,
    /// Wall time between timings: the configuration changes over a run, and with it the
    /// branches' speed.
    pub retune: Duration,
}

impl Default for Tuning {
    fn default() -> Self {
        Tuning {
            probe_steps: None,
            rounds: 3,
            retune: Duration::from_secs(300),
        }
    }
}

impl PairLoop {
    /// The allowed values, for error messages and help texts.
    pub const ALLOWED: &'static str = "auto, lanes, branches";

    pub fn parse(s: &str) -> Result<PairLoop, String> {
        match s {
            "auto" => Ok(PairLoop::default()),
            "lanes" => Ok(PairLoop::Lanes),
            "branches" => Ok(PairLoop::Branches),
            _ => Err(format!(
                "{s:?} is not a pair loop: the allowed values are {}",
                Self::ALLOWED
            )),
        }
    }
}

impl fmt::Display for PairLoop {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            PairLoop::Auto(_) => "auto",
            PairLoop::Lanes => "lanes",
            PairLoop::Branches => "branches",
        })
    }
}

/// How a run's unobserved steps used the two loops (observed steps run the loop that records
/// contacts, which has no lanes).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LoopUse {
    /// What was asked for: auto, lanes or branches.
    pub asked: String,
    /// The loop running at the end: lanes or branches.
    pub running: String,
    pub lanes_steps: u64,
    pub branches_steps: u64,
    /// How many times auto timed the two.
    pub timings: u64,
    /// The last timing's medians, ns per particle-step: (lanes, branches).
    pub last_timing: Option<(f64, f64)>,
}

impl LoopUse {
    /// One line for the run's report.
    pub fn describe(&self) -> String {
        let mut s = format!("{} ({}", self.running, self.asked);
        if let Some((l, b)) = self.last_timing {
            s += &format!(
                ": timed {} time{}, last lanes {l:.1} / branches {b:.1} ns per particle-step",
                self.timings,
                if self.timings == 1 { "" } else { "s" }
            );
        }
        s += &format!(
            "; {} steps in lanes, {} with branches)",
            self.lanes_steps, self.branches_steps
        );
        s
    }
}

/// Where `auto` is.
#[derive(Clone, Debug)]
enum Phase {
    /// Timing: the stretch now running (its loop, steps done, time so far) and the finished
    /// stretches' ns per particle-step of each loop.
    Timing {
        lanes: bool,
        done: u64,
        elapsed: Duration,
        times: [Vec<f64>; 2],
    },
    /// Running the faster loop since then (the tuner's clock).
    Decided(Duration),
}

/// The tuner's clock: wall time since the tuner was made (in the unit tests, a counter the fake
/// engine advances, so that they time nothing).
#[derive(Clone, Debug)]
enum Clock {
    Wall(Instant),
    #[cfg(test)]
    Fake(std::rc::Rc<std::cell::Cell<u64>>),
}

impl Clock {
    fn now(&self) -> Duration {
        match self {
            Clock::Wall(origin) => origin.elapsed(),
            #[cfg(test)]
            Clock::Fake(ns) => Duration::from_nanos(ns.get()),
        }
    }
}

/// Runs a kernel's steps in the loop asked for, timing both under `auto`.
#[derive(Clone, Debug)]
pub struct Tuner {
    asked: PairLoop,
    n: usize,
    probe: u64,
    phase: Phase,
    lanes: bool,
    usage: LoopUse,
    clock: Clock,
}

impl Tuner {
    /// A tuner for N particles; `lanes` is the loop a fixed choice or `auto`'s timing starts
    /// with.
    pub fn new(asked: PairLoop, n: usize) -> Tuner {
        let (lanes, probe) = match asked {
            PairLoop::Auto(t) => (
                true,
                t.probe_steps
                    .unwrap_or_else(|| (200_000 / n.max(1) as u64).max(4))
                    .max(1),
            ),
            PairLoop::Lanes => (true, 0),
            PairLoop::Branches => (false, 0),
        };
        Tuner {
            asked,
            n,
            probe,
            phase: Tuner::timing(),
            lanes,
            usage: LoopUse {
                asked: asked.to_string(),
                ..LoopUse::default()
            },
            clock: Clock::Wall(Instant::now()),
        }
    }

    fn timing() -> Phase {
        Phase::Timing {
            lanes: true,
            done: 0,
            elapsed: Duration::ZERO,
            times: [Vec::new(), Vec::new()],
        }
    }

    /// The loop to run first (set it on the engine before the first step).
    pub fn lanes(&self) -> bool {
        self.lanes
    }

    /// How the steps so far used the loops.
    pub fn usage(&self) -> LoopUse {
        LoopUse {
            running: if self.lanes { "lanes" } else { "branches" }.into(),
            ..self.usage.clone()
        }
    }

    /// Runs `k` steps: `run(lanes, m)` runs m steps in the loop `lanes` says. Under `auto` the
    /// steps are cut into timed stretches while a timing lasts. Stops at the first error.
    pub fn steps<E>(
        &mut self,
        mut k: u64,
        run: &mut dyn FnMut(bool, u64) -> Result<(), E>,
    ) -> Result<(), E> {
        let PairLoop::Auto(tuning) = self.asked else {
            self.count(k);
            return run(self.lanes, k);
        };
        while k > 0 {
            match &mut self.phase {
                Phase::Decided(since) => {
                    if self.clock.now() - *since >= tuning.retune {
                        self.phase = Tuner::timing();
                        continue;
                    }
                    self.count(k);
                    return run(self.lanes, k);
                }
                Phase::Timing {
                    lanes,
                    done,
                    elapsed,
                    times,
                } => {
                    let m = k.min(self.probe - *done);
                    let t = self.clock.now();
                    let result = run(*lanes, m);
                    *elapsed += self.clock.now() - t;
                    *done += m;
                    k -= m;
                    let which = *lanes;
                    if *done == self.probe {
                        let ns = elapsed.as_secs_f64() * 1e9 / (self.probe * self.n as u64) as f64;
                        times[usize::from(!which)].push(ns);
                        *lanes = !which;
                        (*done, *elapsed) = (0, Duration::ZERO);
                    }
                    let finished = times[1].len() >= tuning.rounds.max(1);
                    let medians = finished.then(|| (median(&times[0]), median(&times[1])));
                    self.lanes = which;
                    self.count(m);
                    result?;
                    if let Some((l, b)) = medians {
                        self.lanes = l <= b;
                        self.usage.timings += 1;
                        self.usage.last_timing = Some((l, b));
                        self.phase = Phase::Decided(self.clock.now());
                    } else if let Phase::Timing { lanes, .. } = self.phase {
                        self.lanes = lanes;
                    }
                }
            }
        }
        Ok(())
    }

    fn count(&mut self, m: u64) {
        if self.lanes {
            self.usage.lanes_steps += m;
        } else {
            self.usage.branches_steps += m;
        }
    }
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let h = s.len() / 2;
    if s.len() % 2 == 1 {
        s[h]
    } else {
        0.5 * (s[h - 1] + s[h])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs a tuner over a fake engine whose loops take `lanes_ns` and `branches_ns` per step
    /// on the tuner's clock; returns the tuner and each loop's steps as the engine saw them.
    fn drive(asked: PairLoop, calls: &[u64], lanes_ns: u64, branches_ns: u64) -> (Tuner, [u64; 2]) {
        let ns = std::rc::Rc::new(std::cell::Cell::new(0));
        let mut t = Tuner::new(asked, 1);
        t.clock = Clock::Fake(ns.clone());
        let mut seen = [0u64; 2];
        for &k in calls {
            t.steps::<()>(k, &mut |lanes, m| {
                seen[usize::from(!lanes)] += m;
                ns.set(ns.get() + m * if lanes { lanes_ns } else { branches_ns });
                Ok(())
            })
            .unwrap();
        }
        (t, seen)
    }

    fn auto(probe: u64, retune: Duration) -> PairLoop {
        PairLoop::Auto(Tuning {
            probe_steps: Some(probe),
            rounds: 3,
            retune,
        })
    }

    #[test]
    fn auto_runs_every_step_once_and_picks_the_faster_loop() {
        // Calls that cut through the stretches of 7 steps at odd places.
        let calls = [1, 5, 3, 10, 2, 9, 30, 4, 100];
        let total: u64 = calls.iter().sum();
        for (l, b, lanes_win) in [(20_000, 60_000, true), (60_000, 20_000, false)] {
            let (t, seen) = drive(auto(7, Duration::from_secs(3600)), &calls, l, b);
            let u = t.usage();
            assert_eq!(seen[0] + seen[1], total);
            assert_eq!([u.lanes_steps, u.branches_steps], seen);
            // Three stretches of each, then all the rest in the faster loop.
            let (fast, slow) = if lanes_win {
                (seen[0], seen[1])
            } else {
                (seen[1], seen[0])
            };
            assert_eq!(slow, 21, "{u:?}");
            assert_eq!(fast, total - 21);
            assert_eq!(t.lanes(), lanes_win);
            assert_eq!(u.timings, 1);
            let (tl, tb) = u.last_timing.unwrap();
            assert_eq!(tl < tb, lanes_win, "{u:?}");
            assert_eq!(u.running, if lanes_win { "lanes" } else { "branches" });
        }
    }

    #[test]
    fn auto_times_again_after_the_retune_interval() {
        let (t, seen) = drive(auto(2, Duration::ZERO), &[40], 1000, 1000);
        let u = t.usage();
        assert_eq!(seen[0] + seen[1], 40);
        // Every timing takes 12 steps (3 stretches of 2 of each) and the next starts at once.
        assert_eq!(u.timings, 3, "{u:?}");
    }

    #[test]
    fn a_fixed_loop_is_never_timed() {
        for (asked, lanes) in [(PairLoop::Lanes, true), (PairLoop::Branches, false)] {
            let (t, seen) = drive(asked, &[3, 50, 1], 0, 0);
            let u = t.usage();
            assert_eq!(seen[usize::from(!lanes)], 54);
            assert_eq!(seen[usize::from(lanes)], 0);
            assert_eq!((u.timings, u.last_timing), (0, None));
            assert_eq!(u.asked, asked.to_string());
        }
    }

    #[test]
    fn an_unknown_loop_is_refused_with_the_allowed_values() {
        let e = PairLoop::parse("simd").unwrap_err();
        assert!(
            e.contains("\"simd\"") && e.contains(PairLoop::ALLOWED),
            "{e}"
        );
        assert_eq!(PairLoop::parse("branches"), Ok(PairLoop::Branches));
    }
}
