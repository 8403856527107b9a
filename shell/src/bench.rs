//! `shearsim bench`: the standard workloads, timed in this process: ns per particle-step,
//! particle-steps per second, memory per particle and the speed-up on several threads, the
//! medians of several rounds after a warm-up from the random start (a round times every workload
//! once, [`measure_all`]). Speed is measured here and in the criterion benches, never asserted in
//! a test.

use std::fmt::Write as _;
use std::time::Instant;

use crate::engine::{explain, with_engine, Buffers, Engine, Start};
use crate::isa::Isa;
use crate::pairloop::{LoopUse, PairLoop};
use crate::scene::Scene;
use crate::threads::Threads;

/// One workload of the table.
#[derive(Clone, Debug)]
pub struct Workload {
    pub name: String,
    pub scene: Scene,
    pub threads: Threads,
}

/// One measured row.
#[derive(Clone, Debug)]
pub struct BenchRow {
    pub name: String,
    pub n: usize,
    pub threads: usize,
    pub steps: u64,
    pub ns_per_particle_step: f64,
    pub particle_steps_per_second: f64,
    /// The fastest and slowest of the timed stretches (ns per particle-step).
    pub spread: (f64, f64),
    /// ns per particle-step of each round, in order.
    pub rounds: Vec<f64>,
    pub bytes_per_particle: f64,
    /// Neighbour list builds per 1000 timed steps.
    pub builds_per_kstep: f64,
    /// The rods' force loop at the end of the rounds and the share of the timed steps in lanes
    /// (`None` for a kernel with one loop).
    pub pair_loop: Option<(String, f64)>,
}

/// A standard workload's scene; an N from the command line that no scene allows is an error
/// naming it (and the scene's own message gives the allowed values).
fn scene(n: usize, alpha: f64, integrator: &str, rate: f64) -> Result<Scene, String> {
    Scene::from_toml(&format!(
        "[particles]\nn = {n}\nalpha = {alpha}\nphi = 0.84\n[flow]\nkind = \"simple_shear\"\n\
         rate = {rate}\n[run]\ndt = 0.02\nintegrator = \"{integrator}\"\nseed = 1\nsteps = 1000000000\n"
    ))
    .map_err(|e| format!("bench workload with N = {n}: {e}"))
}

/// The standard set: the three particle shapes at N = 1024 with Euler (one force evaluation per
/// step, so the rows compare the pair kernels), the paper's rods with its Heun integrator, then
/// disks over N (the scaling check), each size with every thread count of `threads`, and the
/// rods over `rod_sizes` (alpha 0.001 and 1, Euler, one thread).
pub fn standard(
    sizes: &[usize],
    threads: &[usize],
    rod_sizes: &[usize],
) -> Result<Vec<Workload>, String> {
    let one = |name: &str, alpha: f64, integrator: &str| Workload {
        name: name.into(),
        scene: scene(1024, alpha, integrator, 1e-4).expect("N = 1024 is a valid scene"),
        threads: Threads(1),
    };
    let mut w = vec![
        one("disks, Euler", 0.0, "euler"),
        one("alpha 0.001, Euler", 0.001, "euler"),
        one("alpha 1, Euler", 1.0, "euler"),
        one("alpha 0.001, Heun (the paper's)", 0.001, "heun"),
    ];
    for &n in sizes {
        for &t in threads {
            w.push(Workload {
                name: format!("disks, Euler, N = {n}"),
                scene: scene(n, 0.0, "euler", 1e-4)?,
                threads: Threads::new(t)?,
            });
        }
    }
    for &n in rod_sizes {
        for alpha in [0.001, 1.0] {
            w.push(Workload {
                name: format!("alpha {alpha}, Euler, N = {n}"),
                scene: scene(n, alpha, "euler", 1e-4)?,
                threads: Threads(1),
            });
        }
    }
    Ok(w)
}

/// One workload's timing in the rounds of [`measure_all`].
struct Timed {
    /// Steps per timed stretch.
    steps: u64,
    /// ns per particle-step of each round.
    times: Vec<f64>,
    /// The engine's list builds before the first round, then the builds during the rounds.
    builds: u64,
    /// The loop use before the first round, then the loop running at the end and the lanes'
    /// share of the rounds' steps.
    loops: Option<LoopUse>,
    pair_loop: Option<(String, f64)>,
}

/// Times every workload of `ws`: each one's warm-up of `warmup` steps, then `repeats` rounds, a
/// round timing one stretch of at least `seconds` of every workload in turn. On a shared machine
/// whose speed swings over minutes, a slow stretch then falls on every row of that round rather
/// than on all the repeats of one row, and the table's ratios (against the first row, and the
/// thread speed-ups) are medians of the ratios within each round. `progress` hears each
/// workload's warm-up and each round as they end. Every step is compiled for `isa`, the rods'
/// force loop is `pair_loop`.
pub fn measure_all(
    ws: &[Workload],
    (isa, pair_loop): (Isa, PairLoop),
    warmup: u64,
    seconds: f64,
    repeats: usize,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<BenchRow>, String> {
    let mut bufs = Vec::with_capacity(ws.len());
    for w in ws {
        let mut b = Buffers::for_scene(&w.scene).map_err(|e| explain(&e, &w.scene))?;
        b.set_threads(w.threads);
        b.set_isa(isa);
        b.set_pair_loop(pair_loop);
        bufs.push(b);
    }
    let bytes: Vec<f64> = bufs.iter().map(|b| b.layout.bytes_per_particle()).collect();
    let mut timed: Vec<Timed> = Vec::with_capacity(ws.len());
    nest(ws, &mut bufs, Vec::new(), &mut |engines| {
        for (w, e) in ws.iter().zip(engines.iter_mut()) {
            let err = |x| explain(&x, &w.scene);
            e.steps(warmup).map_err(err)?;
            // Under `auto` the rods' loops were timed at the start of the warm-up, in the
            // relaxation from the random placement (or in a slow stretch of a shared machine):
            // at N = 256 a bench once ran its rods with the branches, 1.4x slower there than
            // the lanes in the other runs (2026-12-22). They are timed again
            // here, and the rounds start once the choice is made (the timing takes a few
            // thousand steps at most; the bound only guards against a tuner that never decides).
            e.retime_pair_loop();
            for _ in 0..1000 {
                if !e.timing_pair_loop() {
                    break;
                }
                e.steps(100).map_err(err)?;
            }
            // Steps per stretch: from a short probe, enough for `seconds`.
            let t = Instant::now();
            let probe = 200;
            e.steps(probe).map_err(err)?;
            let per_step = t.elapsed().as_secs_f64() / probe as f64;
            timed.push(Timed {
                steps: ((seconds / per_step).ceil() as u64).max(100),
                times: Vec::with_capacity(repeats),
                builds: e.list_builds(),
                loops: e.pair_loop(),
                pair_loop: None,
            });
            progress(&format!("{}, {} thread(s): warmed up", w.name, w.threads.0));
        }
        for round in 1..=repeats.max(1) {
            for ((w, e), r) in ws.iter().zip(engines.iter_mut()).zip(&mut timed) {
                let t = Instant::now();
                e.steps(r.steps).map_err(|x| explain(&x, &w.scene))?;
                let ns = t.elapsed().as_secs_f64() * 1e9;
                r.times
                    .push(ns / (r.steps as f64 * w.scene.particles.n as f64));
            }
            progress(&format!("round {round} of {repeats} timed"));
        }
        for (e, r) in engines.iter().zip(&mut timed) {
            r.builds = e.list_builds() - r.builds;
            if let (Some(before), Some(after)) = (&r.loops, e.pair_loop()) {
                let lanes = after.lanes_steps - before.lanes_steps;
                let all = lanes + after.branches_steps - before.branches_steps;
                r.pair_loop = Some((after.running, lanes as f64 / all.max(1) as f64));
            }
        }
        Ok(())
    })?;
    Ok(ws
        .iter()
        .zip(timed)
        .zip(bytes)
        .map(|((w, t), bytes)| {
            let sorted = sorted(t.times.clone());
            let ns = middle(&sorted);
            let timed_steps = t.steps * t.times.len() as u64;
            BenchRow {
                name: w.name.clone(),
                n: w.scene.particles.n,
                threads: w.threads.0,
                steps: t.steps,
                ns_per_particle_step: ns,
                particle_steps_per_second: 1e9 / ns,
                spread: (sorted[0], sorted[sorted.len() - 1]),
                rounds: t.times,
                bytes_per_particle: bytes,
                builds_per_kstep: t.builds as f64 * 1000.0 / timed_steps as f64,
                pair_loop: t.pair_loop,
            }
        })
        .collect())
}

/// The median (the upper one of an even count); `v` not empty.
fn median(v: Vec<f64>) -> f64 {
    middle(&sorted(v))
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

/// The median of sorted values (the upper middle one of an even count).
fn middle(sorted: &[f64]) -> f64 {
    sorted[sorted.len() / 2]
}

/// The median over the rounds of `a`'s time over `b`'s in the same round.
fn ratio(a: &BenchRow, b: &BenchRow) -> f64 {
    median(round_ratios(a, b))
}

/// `a`'s time over `b`'s in each round.
fn round_ratios(a: &BenchRow, b: &BenchRow) -> Vec<f64> {
    a.rounds.iter().zip(&b.rounds).map(|(x, y)| x / y).collect()
}

/// Rounds from which a ratio's quartiles are shown: with fewer, the quartiles would be the
/// extremes of three values or fewer, which the range column already tells.
const QUARTILE_ROUNDS: usize = 4;

/// The lower and upper quartiles of `v` (not empty) by rank: the values a quarter of the way
/// in from either end of the sorted values, so that half the values lie between them.
fn quartiles(v: Vec<f64>) -> (f64, f64) {
    let s = sorted(v);
    let k = s.len() / 4;
    (s[k], s[s.len() - 1 - k])
}

/// A ratio of rounds as the table shows it: the median, and from [`QUARTILE_ROUNDS`] rounds
/// on the quartiles in brackets (half the rounds gave a ratio between them: how far the
/// machine's speed swings moved the ratio).
fn ratio_cell(ratios: Vec<f64>, unit: &str) -> String {
    let m = median(ratios.clone());
    if ratios.len() < QUARTILE_ROUNDS {
        return format!("{m:.2}{unit}");
    }
    let (lo, hi) = quartiles(ratios);
    format!("{m:.2}{unit} ({lo:.2} - {hi:.2})")
}

/// The largest of the cost ratios `qs` over the smallest, the smallest size's 1 counted.
fn spread(qs: impl Iterator<Item = f64>) -> f64 {
    let (lo, hi) = qs.fold((1.0f64, 1.0f64), |(lo, hi), q| (lo.min(q), hi.max(q)));
    hi / lo
}

/// What [`nest`] runs over all the engines at once.
type OverAll<'f> = dyn FnMut(&mut [&mut dyn Engine]) -> Result<(), String> + 'f;

/// Runs `f` over the engines of all `ws` at once (each one's [`with_engine`] inside the last's).
fn nest(
    ws: &[Workload],
    bufs: &mut [Buffers],
    mut engines: Vec<&mut dyn Engine>,
    f: &mut OverAll<'_>,
) -> Result<(), String> {
    let (Some((w, ws)), Some((b, bufs))) = (ws.split_first(), bufs.split_first_mut()) else {
        return f(&mut engines);
    };
    with_engine(&w.scene, b, Start::Fresh, |e| {
        let mut engines: Vec<&mut dyn Engine> = engines.drain(..).map(|x| x as _).collect();
        engines.push(e);
        nest(ws, bufs, engines, f)
    })
    .map_err(|e| explain(&e, &w.scene))?
}

/// The Markdown table of the rows: each row's cost relative to the first (disks, Euler, one
/// thread) and, for rows on several threads, the speed-up over the same workload on one, both
/// the medians of the ratios within each round.
pub fn table(rows: &[BenchRow], repeats: usize) -> String {
    let mut s = format!(
        "| workload | N | threads | ns per particle-step (median of {repeats} rounds) | range | particle-steps/s | vs first row (median of the rounds' ratios{q}) | thread speed-up (same) | bytes per particle | list builds per 1000 steps | rods' pair loop (timed steps in lanes) |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
        q = if repeats >= QUARTILE_ROUNDS {
            "; their quartiles"
        } else {
            ""
        }
    );
    let base = rows.first();
    for r in rows {
        let relative = base.map_or("".into(), |b| ratio_cell(round_ratios(r, b), "x"));
        let speedup = rows
            .iter()
            .find(|o| o.name == r.name && o.n == r.n && o.threads == 1)
            .filter(|_| r.threads > 1)
            .map_or("".into(), |o| ratio_cell(round_ratios(o, r), ""));
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1} | {:.1} - {:.1} | {:.3e} | {} | {} | {:.0} | {:.2} | {} |",
            r.name,
            r.n,
            r.threads,
            r.ns_per_particle_step,
            r.spread.0,
            r.spread.1,
            r.particle_steps_per_second,
            relative,
            speedup,
            r.bytes_per_particle,
            r.builds_per_kstep,
            r.pair_loop
                .as_ref()
                .map_or(String::new(), |(l, share)| format!(
                    "{l} ({:.0}%)",
                    100.0 * share
                ))
        );
    }
    s
}

/// The cost over N of each workload timed at several sizes on one thread (the scaling rows:
/// names "..., N = n"): every size's time over the smallest size's, both from the same round,
/// the median over the rounds, and the largest of these over the smallest (the smallest size
/// counting 1). Within a round the sizes are timed minutes apart at most, so a slow stretch of a
/// shared machine moves both times of a ratio, where it moves a median of one size alone.
/// Empty when no workload has two sizes.
pub fn over_n(rows: &[BenchRow]) -> String {
    let mut families: Vec<(&str, Vec<&BenchRow>)> = Vec::new();
    for r in rows.iter().filter(|r| r.threads == 1) {
        let Some((family, _)) = r.name.split_once(", N = ") else {
            continue;
        };
        match families.iter_mut().find(|(f, _)| *f == family) {
            Some((_, members)) => members.push(r),
            None => families.push((family, vec![r])),
        }
    }
    let mut s = String::new();
    for (family, mut members) in families {
        if members.len() < 2 {
            continue;
        }
        members.sort_by_key(|r| r.n);
        let base = members[0];
        let ratios: Vec<(usize, f64)> = members.iter().map(|r| (r.n, ratio(r, base))).collect();
        if s.is_empty() {
            s.push_str(
                "Cost over N on one thread: each size's time over the smallest size's in the same round (median of the rounds), and the largest of these over the smallest:\n",
            );
        }
        let cells: Vec<String> = ratios
            .iter()
            .map(|(n, q)| format!("N = {n} {q:.2}"))
            .collect();
        // The same spread within each round alone: how far the rounds' own figures scatter.
        let rounds = base.rounds.len();
        let per_round: Vec<f64> = (0..rounds)
            .map(|k| spread(members.iter().map(|r| r.rounds[k] / base.rounds[k])))
            .collect();
        let each = if rounds >= QUARTILE_ROUNDS {
            let m = median(per_round.clone());
            let (q1, q3) = quartiles(per_round);
            format!(" (in each round alone: median {m:.2}x, quartiles {q1:.2}x - {q3:.2}x)")
        } else {
            String::new()
        };
        let _ = writeln!(
            s,
            "- {family}: {}; largest / smallest {:.2}x{each}",
            cells.join(", "),
            spread(ratios.iter().map(|&(_, q)| q))
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(name: &str, threads: usize, rounds: &[f64]) -> BenchRow {
        BenchRow {
            name: name.into(),
            n: 256,
            threads,
            steps: 100,
            ns_per_particle_step: median(rounds.to_vec()),
            particle_steps_per_second: 1e9 / median(rounds.to_vec()),
            spread: (0.0, 0.0),
            rounds: rounds.to_vec(),
            bytes_per_particle: 140.0,
            builds_per_kstep: 0.0,
            pair_loop: None,
        }
    }

    /// The ratios come from within the rounds: a slow stretch of the machine that fell on the
    /// base row in rounds 2 and 3 and on the rods only in round 3 leaves the rods at 2x the
    /// base in two rounds of three, while the ratio of the medians would be 20 / 30.
    #[test]
    fn ratios_are_taken_within_rounds() {
        let base = row("disks", 1, &[10.0, 30.0, 30.0]);
        let rods = row("rods", 1, &[20.0, 20.0, 60.0]);
        let two = row("rods", 2, &[12.5, 12.5, 40.0]);
        assert_eq!(ratio(&rods, &base), 2.0);
        assert_eq!(
            rods.ns_per_particle_step / base.ns_per_particle_step,
            20.0 / 30.0
        );
        assert_eq!(ratio(&rods, &two), 1.6);
        let table = table(&[base, rods, two], 3);
        let cells: Vec<Vec<&str>> = table
            .lines()
            .skip(2)
            .map(|l| l.split('|').map(str::trim).collect())
            .collect();
        assert_eq!(cells[0][7], "1.00x");
        assert_eq!(cells[1][7], "2.00x");
        assert_eq!(cells[2][8], "1.60");
    }

    fn sized(name: &str, n: usize, threads: usize, rounds: &[f64]) -> BenchRow {
        BenchRow {
            n,
            ..row(&format!("{name}, N = {n}"), threads, rounds)
        }
    }

    /// The cost over N is taken within rounds, against the family's smallest size whatever
    /// order the sizes were timed in, and the spread counts a size cheaper than the smallest.
    /// A slow stretch (3x) fell on N = 256 in rounds 2 and 3 and on the others in round 3
    /// only: the medians of the sizes alone read 30, 12 and 8 (3.75x), the rounds' ratios
    /// 1, 1.2 and 0.8 (1.5x).
    #[test]
    fn the_cost_over_n_is_taken_within_rounds_against_the_smallest_size() {
        let rows = [
            row("disks, Euler", 1, &[5.0, 5.0, 5.0]),
            sized("rods", 4096, 1, &[12.0, 12.0, 36.0]),
            sized("rods", 256, 1, &[10.0, 30.0, 30.0]),
            sized("rods", 65536, 1, &[8.0, 8.0, 24.0]),
            sized("rods", 256, 2, &[1.0, 1.0, 1.0]),
            sized("disks", 1024, 1, &[7.0, 7.0, 7.0]),
        ];
        let text = over_n(&rows);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2, "{text}");
        assert_eq!(
            lines[1],
            "- rods: N = 256 1.00, N = 4096 1.20, N = 65536 0.80; largest / smallest 1.50x"
        );
        assert_eq!(over_n(&rows[..2]), "");
    }

    /// From four rounds on, a ratio shows the quartiles of its rounds, by rank: of eight
    /// rounds the third lowest and the third highest ratio (two lie beyond each). One slow
    /// round of the base row (ratio 0.5) moves neither the median nor the quartiles.
    #[test]
    fn ratios_of_four_rounds_or_more_show_their_quartiles() {
        assert_eq!(quartiles(vec![3.0, 1.0, 2.0]), (1.0, 3.0));
        assert_eq!(quartiles(vec![5.0, 1.0, 4.0, 2.0, 3.0]), (2.0, 4.0));
        let base = row(
            "disks",
            1,
            &[10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 40.0],
        );
        let rods = row("rods", 1, &[18.0, 19.0, 20.0, 20.0, 20.0, 21.0, 22.0, 20.0]);
        let two = row("rods", 2, &[9.0, 9.5, 10.0, 10.0, 10.0, 10.5, 11.0, 10.0]);
        let table = table(&[base, rods.clone(), two], 8);
        let cells: Vec<Vec<&str>> = table
            .lines()
            .skip(2)
            .map(|l| l.split('|').map(str::trim).collect())
            .collect();
        assert!(table.starts_with("| workload |") && table.contains("; their quartiles)"));
        assert_eq!(cells[0][7], "1.00x (1.00 - 1.00)");
        assert_eq!(cells[1][7], "2.00x (1.90 - 2.00)");
        assert_eq!(cells[2][8], "2.00 (2.00 - 2.00)");
        // Three rounds: the median alone, as before.
        let three = |r: &BenchRow| BenchRow {
            rounds: r.rounds[..3].to_vec(),
            ..r.clone()
        };
        let short = super::table(&[three(&rods), three(&rods)], 3);
        assert!(!short.contains("quartiles"), "{short}");
    }

    /// With four rounds or more the cost over N also gives the spread of each round alone
    /// (largest over smallest of that round's ratios), its median and quartiles: here the
    /// rounds' spreads are 1.5, 1.5, 1.5, 1.5 and 3 (a slow stretch on N = 65536 only).
    #[test]
    fn the_cost_over_n_gives_each_round_s_own_spread() {
        let rows = [
            sized("rods", 256, 1, &[10.0, 10.0, 10.0, 10.0, 10.0]),
            sized("rods", 4096, 1, &[12.0, 12.0, 12.0, 12.0, 12.0]),
            sized("rods", 65536, 1, &[15.0, 15.0, 15.0, 15.0, 30.0]),
        ];
        let text = over_n(&rows);
        assert_eq!(
            text.lines().nth(1).unwrap(),
            "- rods: N = 256 1.00, N = 4096 1.20, N = 65536 1.50; largest / smallest 1.50x \
             (in each round alone: median 1.50x, quartiles 1.50x - 1.50x)"
        );
    }

    /// Every workload is timed once per round, each after its own warm-up.
    #[test]
    fn every_workload_gets_one_stretch_per_round() {
        let ws: Vec<Workload> = [(0.0, 1), (1.0, 1), (0.0, 2)]
            .iter()
            .map(|&(alpha, t)| Workload {
                name: format!("alpha {alpha}"),
                scene: scene(64, alpha, "euler", 1e-4).unwrap(),
                threads: Threads::new(t).unwrap(),
            })
            .collect();
        let mut heard = Vec::new();
        let rows = measure_all(
            &ws,
            (Isa::best(), PairLoop::default()),
            5,
            1e-6,
            2,
            &mut |m| heard.push(m.to_string()),
        )
        .unwrap();
        assert_eq!(rows.len(), 3);
        for (r, w) in rows.iter().zip(&ws) {
            assert_eq!(r.rounds.len(), 2);
            assert_eq!((r.n, r.threads), (64, w.threads.0));
            assert_eq!(r.steps, 100, "the shortest stretch");
            assert!(r.rounds.iter().all(|&t| t > 0.0 && t.is_finite()));
        }
        assert_eq!(heard.len(), 5, "{heard:?}");
        assert_eq!(heard[4], "round 2 of 2 timed");
    }
}
