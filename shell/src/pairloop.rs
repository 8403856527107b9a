//! The rods' force loop: in lanes (two listed pairs at a time, every test a lane mask) or with
//! branches (the staged loop, which skips the pairs that do not touch). Both give the same bits
//! (tests/lanes.rs, tests/pair_loop.rs), so the choice is only one of speed, and which is faster
//! depends on the processor and on N: the branches win where the branch predictor learns a
//! step's outcomes, which repeat from step to step in small systems, and how far that reaches
//! differs between processors (README, Performance). `auto`, the default, therefore times both
//! on the run itself, as HOOMD-blue's autotuner does for its kernels' launch parameters: a few
//! alternated stretches of each at the start, again every few minutes, then the faster one.
//! The timed stretches are steps of the run (nothing is repeated or thrown away), timed one step
//! at a time. A step that rebuilt the neighbour list is run but not timed (as many as the timing
//! has steps; after that they are timed): a build costs the same in either loop and is many
//! steps' worth of time, so builds landing in one loop's stretches decided the choice rather than
//! the loops' speeds. That happened at the start of runs from a random placement, where the list
//! is rebuilt every few steps while the first overlaps open (the bench's rods at N = 65536 ran
//! with branches, 2.2x slower, for it).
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
    /// Timing: the stretch now running (its loop, timed steps done, their time so far), the
    /// finished stretches' ns per particle-step of each loop, and how many steps of this timing
    /// went untimed for a build.
    Timing {
        lanes: bool,
        done: u64,
        elapsed: Duration,
        times: [Vec<f64>; 2],
        untimed: u64,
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
            untimed: 0,
        }
    }

    /// The loop to run first (set it on the engine before the first step).
    pub fn lanes(&self) -> bool {
        self.lanes
    }

    /// Under `auto`, times both loops again from the next step, as the retune does after its
    /// interval (for a caller that knows the configuration has changed: the bench, after the
    /// warm-up from a random placement). A fixed loop stays.
    pub fn retime(&mut self) {
        if matches!(self.asked, PairLoop::Auto(_)) {
            self.phase = Tuner::timing();
        }
    }

    /// Whether `auto` is timing the loops now (its choice not yet made).
    pub fn timing_now(&self) -> bool {
        matches!(self.asked, PairLoop::Auto(_)) && matches!(self.phase, Phase::Timing { .. })
    }

    /// How the steps so far used the loops.
    pub fn usage(&self) -> LoopUse {
        LoopUse {
            running: if self.lanes { "lanes" } else { "branches" }.into(),
            ..self.usage.clone()
        }
    }

    /// Runs `k` steps: `run(lanes, m)` runs m steps in the loop `lanes` says and returns how
    /// many times the neighbour list was built in them. Under `auto` the steps are timed one
    /// at a time into stretches while a timing lasts. Stops at the first error.
    pub fn steps<E>(
        &mut self,
        mut k: u64,
        run: &mut dyn FnMut(bool, u64) -> Result<u64, E>,
    ) -> Result<(), E> {
        let PairLoop::Auto(tuning) = self.asked else {
            self.count(k);
            return run(self.lanes, k).map(drop);
        };
        let rounds = tuning.rounds.max(1);
        while k > 0 {
            match &mut self.phase {
                Phase::Decided(since) => {
                    if self.clock.now() - *since >= tuning.retune {
                        self.phase = Tuner::timing();
                        continue;
                    }
                    self.count(k);
                    return run(self.lanes, k).map(drop);
                }
                Phase::Timing {
                    lanes,
                    done,
                    elapsed,
                    times,
                    untimed,
                } => {
                    // One step at a time, so that a build is left out with its step alone.
                    let t = self.clock.now();
                    let result = run(*lanes, 1);
                    let took = self.clock.now() - t;
                    k -= 1;
                    let which = *lanes;
                    let built = result.as_ref().is_ok_and(|&b| b > 0);
                    if built && *untimed < 2 * rounds as u64 * self.probe {
                        *untimed += 1;
                    } else {
                        *elapsed += took;
                        *done += 1;
                    }
                    if *done == self.probe {
                        let ns = elapsed.as_secs_f64() * 1e9 / (self.probe * self.n as u64) as f64;
                        times[usize::from(!which)].push(ns);
                        *lanes = !which;
                        (*done, *elapsed) = (0, Duration::ZERO);
                    }
                    let finished = times[1].len() >= rounds;
                    let medians = finished.then(|| (median(&times[0]), median(&times[1])));
                    self.lanes = which;
                    self.count(1);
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
        drive_building(asked, calls, (lanes_ns, branches_ns), &|_| None)
    }

    /// [`drive`], where the fake engine rebuilds its list at the steps (counted from 0) for
    /// which `build` gives the build's cost in ns.
    fn drive_building(
        asked: PairLoop,
        calls: &[u64],
        (lanes_ns, branches_ns): (u64, u64),
        build: &dyn Fn(u64) -> Option<u64>,
    ) -> (Tuner, [u64; 2]) {
        let ns = std::rc::Rc::new(std::cell::Cell::new(0));
        let mut t = Tuner::new(asked, 1);
        t.clock = Clock::Fake(ns.clone());
        let mut seen = [0u64; 2];
        for &k in calls {
            t.steps::<()>(k, &mut |lanes, m| {
                let first = seen[0] + seen[1];
                seen[usize::from(!lanes)] += m;
                ns.set(ns.get() + m * if lanes { lanes_ns } else { branches_ns });
                let costs = (first..first + m).filter_map(build);
                let (builds, cost) = costs.fold((0, 0), |(b, c), x| (b + 1, c + x));
                ns.set(ns.get() + cost);
                Ok(builds)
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
    fn a_retime_times_the_loops_again_and_can_change_the_choice() {
        let ns = std::rc::Rc::new(std::cell::Cell::new(0));
        let mut t = Tuner::new(auto(5, Duration::from_secs(3600)), 1);
        t.clock = Clock::Fake(ns.clone());
        let step = |t: &mut Tuner, k: u64, (lanes_ns, branches_ns): (u64, u64)| {
            t.steps::<()>(k, &mut |lanes, m| {
                ns.set(ns.get() + m * if lanes { lanes_ns } else { branches_ns });
                Ok(0)
            })
            .unwrap();
        };
        assert!(t.timing_now());
        // The first timing, where the branches are faster (as in a relaxing random start).
        step(&mut t, 100, (60_000, 20_000));
        assert!(!t.timing_now() && !t.lanes());
        t.retime();
        assert!(t.timing_now());
        // Six stretches of 5 steps time the loops again; now the lanes are faster.
        step(&mut t, 29, (20_000, 60_000));
        assert!(t.timing_now());
        step(&mut t, 1, (20_000, 60_000));
        assert!(!t.timing_now() && t.lanes());
        let u = t.usage();
        assert_eq!(u.timings, 2, "{u:?}");
        assert_eq!(u.last_timing, Some((20_000.0, 60_000.0)), "{u:?}");
        // A fixed loop is never timed.
        let mut fixed = Tuner::new(PairLoop::Branches, 1);
        fixed.retime();
        assert!(!fixed.timing_now() && !fixed.lanes());
    }

    #[test]
    fn a_step_with_a_list_build_is_run_but_not_timed() {
        // Stretches of 7 steps, alternated from lanes: builds at steps 0 and 14 would fall into
        // the first two lanes stretches, and at 1e6 ns each they would make the lanes (20000 ns
        // a step) look slower than the branches (60000 ns) if they were timed.
        let build = |step| [0, 14].contains(&step).then_some(1_000_000);
        let (t, seen) = drive_building(
            auto(7, Duration::from_secs(3600)),
            &[200],
            (20_000, 60_000),
            &build,
        );
        let u = t.usage();
        assert_eq!(seen[0] + seen[1], 200);
        assert!(t.lanes(), "{u:?}");
        // Only steps without a build were timed: the medians are the loops' own costs.
        assert_eq!(u.last_timing, Some((20_000.0, 60_000.0)), "{u:?}");
        // The two build steps went untimed, step 0 in lanes and step 14 (the 7th of the first
        // branches stretch, steps 8 to 15): the branches ran three timed stretches of 7 and
        // that one untimed step.
        assert_eq!(seen[1], 22, "{u:?}");
    }

    #[test]
    fn a_run_that_builds_every_step_is_timed_with_its_builds_after_the_untimed_ones() {
        let (t, seen) = drive_building(
            auto(3, Duration::from_secs(3600)),
            &[1000],
            (20_000, 60_000),
            &|_| Some(5_000),
        );
        let u = t.usage();
        assert_eq!(seen[0] + seen[1], 1000);
        assert_eq!(u.timings, 1, "{u:?}");
        // The timing's own length (2 x 3 stretches of 3) went untimed in lanes, then three
        // stretches of each were timed, builds and all.
        assert_eq!(seen[1], 9, "{u:?}");
        assert_eq!(u.last_timing, Some((25_000.0, 65_000.0)), "{u:?}");
        assert!(t.lanes());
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
