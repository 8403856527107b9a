//! `shearsim inspect`, `export` and `diff`: looking into traces and checkpoints.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::checkpoint::{Checkpoint, MAGIC};
use crate::trace::CHECKPOINT_TOPIC;
use crate::tracefile::{first_json_difference, RecordedTrace};

/// A human summary of a trace: scene, channels, counts, strain range, status and averages.
pub fn inspect(path: &Path) -> Result<String, String> {
    let t = RecordedTrace::read(path)?;
    let mut out = String::new();
    let _ = writeln!(out, "trace {}", path.display());
    if let Some(why) = &t.truncated {
        let _ = writeln!(
            out,
            "warning: the trace ends early ({why}); read what is intact"
        );
    }
    if let Some(info) = t.metadata.get("shearsim") {
        let _ = writeln!(
            out,
            "written by {} {}",
            info.get("program").map_or("?", |s| s),
            info.get("version").map_or("?", |s| s)
        );
    }
    let mut counts: BTreeMap<&str, (usize, u64, u64, f64, f64)> = BTreeMap::new();
    for m in &t.messages {
        let (step, strain) = match m.json() {
            Some(v) => (
                v["step"].as_u64().unwrap_or(0),
                v["strain"].as_f64().unwrap_or(f64::NAN),
            ),
            None => (m.step().unwrap_or(0), f64::NAN),
        };
        let e = counts.entry(m.topic.as_str()).or_insert((
            0,
            u64::MAX,
            0,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ));
        e.0 += 1;
        e.1 = e.1.min(step);
        e.2 = e.2.max(step);
        if strain.is_finite() {
            e.3 = e.3.min(strain);
            e.4 = e.4.max(strain);
        }
    }
    let _ = writeln!(out, "\nchannels:");
    let _ = writeln!(
        out,
        "  {:<24}{:>9}  {:>12} .. {:<12}  strain",
        "topic", "messages", "steps", ""
    );
    for (topic, (n, s0, s1, g0, g1)) in &counts {
        let strain = if g0.is_finite() {
            format!("{g0:.6} .. {g1:.6}")
        } else {
            String::new()
        };
        let _ = writeln!(out, "  {topic:<24}{n:>9}  {s0:>12} .. {s1:<12}  {strain}");
    }
    let ck: Vec<String> = t.checkpoints().iter().map(|(s, _)| s.to_string()).collect();
    let _ = writeln!(
        out,
        "embedded checkpoints at steps: {}",
        if ck.is_empty() {
            "none".into()
        } else {
            ck.join(", ")
        }
    );
    if let Some(summary) = t.metadata.get("run_summary") {
        let _ = writeln!(
            out,
            "\nstatus: {}",
            summary.get("status").map_or("?", |s| s)
        );
        let _ = writeln!(
            out,
            "run averages ({} samples):",
            summary.get("samples").map_or("?", |s| s)
        );
        for (k, v) in summary {
            if k != "status" && k != "samples" {
                let _ = writeln!(out, "  {k:<16}{v}");
            }
        }
    } else {
        let _ = writeln!(
            out,
            "\nstatus: no run summary (the run did not finish this trace)"
        );
    }
    match &t.scene_toml {
        Some(s) => {
            let _ = writeln!(out, "\nscene (as run):\n{s}");
        }
        None => {
            let _ = writeln!(out, "\nno scene attachment");
        }
    }
    Ok(out)
}

fn csv_value(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Null => "nan".into(),
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// Writes each JSON channel as `DIR/<topic with / replaced by _>.csv`, columns step, strain,
/// time, then the message's other fields. Returns the files written.
pub fn export_csv(path: &Path, dir: &Path) -> Result<Vec<PathBuf>, String> {
    let t = RecordedTrace::read(path)?;
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let mut tables: BTreeMap<&str, (Vec<String>, String)> = BTreeMap::new();
    let mut files = Vec::new();
    for m in &t.messages {
        if m.topic == CHECKPOINT_TOPIC {
            continue;
        }
        if m.topic == "/distributions" {
            // Nested tables, not a time series: exported as the JSON they are.
            let p = dir.join("distributions.json");
            let v = m.json().unwrap_or_default();
            let text = serde_json::to_string_pretty(&v).expect("JSON serialises");
            crate::run::write_atomic(&p, text.as_bytes())
                .map_err(|e| format!("cannot write {}: {e}", p.display()))?;
            files.push(p);
            continue;
        }
        let Some(serde_json::Value::Object(obj)) = m.json() else {
            return Err(format!(
                "message {} on {} is not a JSON object",
                m.sequence, m.topic
            ));
        };
        let table = tables.entry(m.topic.as_str()).or_insert_with(|| {
            let mut cols: Vec<String> = vec!["step".into(), "strain".into(), "time".into()];
            cols.extend(
                obj.keys()
                    .filter(|k| !["step", "strain", "time"].contains(&k.as_str()))
                    .cloned(),
            );
            let header = cols.join(",") + "\n";
            (cols, header)
        });
        let row: Vec<String> = table
            .0
            .iter()
            .map(|c| obj.get(c).map_or("".into(), csv_value))
            .collect();
        table.1.push_str(&row.join(","));
        table.1.push('\n');
    }
    for (topic, (_, text)) in tables {
        let name = topic.trim_start_matches('/').replace('/', "_") + ".csv";
        let p = dir.join(name);
        crate::run::write_atomic(&p, text.as_bytes())
            .map_err(|e| format!("cannot write {}: {e}", p.display()))?;
        files.push(p);
    }
    Ok(files)
}

/// `Ok(None)` when the two files are bit-identical in content, `Ok(Some(first difference))`
/// otherwise. Traces are compared message by message, checkpoints field by field.
pub fn diff(a: &Path, b: &Path) -> Result<Option<String>, String> {
    let read = |p: &Path| std::fs::read(p).map_err(|e| format!("cannot read {}: {e}", p.display()));
    let (x, y) = (read(a)?, read(b)?);
    let is_ck = |v: &[u8]| v.len() >= 8 && &v[..8] == MAGIC;
    let is_mcap = |v: &[u8]| v.len() >= 8 && &v[..8] == b"\x89MCAP0\r\n";
    if is_ck(&x) && is_ck(&y) {
        let (p, q) = (
            Checkpoint::from_bytes(&x).map_err(|e| format!("{}: {e}", a.display()))?,
            Checkpoint::from_bytes(&y).map_err(|e| format!("{}: {e}", b.display()))?,
        );
        return Ok(diff_checkpoints(&p, &q));
    }
    if is_mcap(&x) && is_mcap(&y) {
        let (p, q) = (
            RecordedTrace::parse(&x).map_err(|e| format!("{}: {e}", a.display()))?,
            RecordedTrace::parse(&y).map_err(|e| format!("{}: {e}", b.display()))?,
        );
        for (m, n) in p.messages.iter().zip(&q.messages) {
            if m != n {
                let what = match (m.topic == n.topic, m.json(), n.json()) {
                    (true, Some(u), Some(v)) => match first_json_difference(&u, &v) {
                        Some((f, s, t)) => format!("field {f}: {s} vs {t}"),
                        None => "log time".into(),
                    },
                    (true, _, _) => "binary content".into(),
                    (false, _, _) => format!("topic {} vs {}", m.topic, n.topic),
                };
                let step = m.step().map_or("?".into(), |s| s.to_string());
                return Ok(Some(format!(
                    "message {} ({} at step {step}) differs: {what}",
                    m.sequence, m.topic
                )));
            }
        }
        if p.messages.len() != q.messages.len() {
            return Ok(Some(format!(
                "one trace has more messages: {} vs {} (identical up to the shorter)",
                p.messages.len(),
                q.messages.len()
            )));
        }
        return Ok(None);
    }
    Err(format!(
        "{} and {} are not two traces or two checkpoints of shearsim",
        a.display(),
        b.display()
    ))
}

fn diff_checkpoints(p: &Checkpoint, q: &Checkpoint) -> Option<String> {
    if p.header != q.header {
        return Some(format!(
            "state headers differ: {:?} vs {:?}",
            p.header, q.header
        ));
    }
    let n = p.header.n as usize;
    for (k, (u, v)) in p.arena.iter().zip(&q.arena).enumerate() {
        if u.to_bits() != v.to_bits() {
            let column = shearsim_core::state::COLUMNS_2D[k / n];
            return Some(format!(
                "column {column}, particle {}: {u:e} vs {v:e}",
                k % n
            ));
        }
    }
    if p.scene_toml != q.scene_toml {
        return Some("same state, different scene text".into());
    }
    if p.to_bytes() != q.to_bytes() {
        return Some("same state, different run-average or trace state".into());
    }
    None
}
