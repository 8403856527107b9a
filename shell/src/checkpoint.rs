//! Checkpoints: the state bytes of a run, the scene it belongs to, and the driver's own state,
//! behind a versioned header and a checksum. Resuming from one continues bit for bit the run that
//! wrote it (DESIGN.md rule 3); derived data (cell and neighbour lists) is rebuilt.
//!
//! Layout (all integers little-endian u64 unless noted):
//!
//! | offset | field |
//! |---|---|
//! | 0 | magic `SHRSMCKP` (8 bytes) |
//! | 8 | format version (u32), then 4 zero bytes |
//! | 16 | FNV-1a 64 of the scene TOML below |
//! | 24 | step |
//! | 32 | strain (f64 bits) |
//! | 40 | scene length S, header length H, arena length A, driver length D (bytes) |
//! | 72 | scene TOML (S bytes), state header (H), state arena (A), driver words (D) |
//! | end - 8 | FNV-1a 64 of every byte before it |
//!
//! The driver words are the run averages' accumulators ([`RunAverages::save`]), the trace's
//! next message sequence number, then the accumulators of the distributions the scene asks for
//! (none when it asks for none). A file that is truncated, altered anywhere, of another format
//! version or whose parts do not fit together is refused whole, with the reason.

use std::path::Path;

use shearsim_core::averages::RunAverages;
use shearsim_core::hash::fnv1a64;
use shearsim_core::state::Header;

use crate::scene::Scene;

pub const MAGIC: &[u8; 8] = b"SHRSMCKP";
pub const FORMAT_VERSION: u32 = 1;
const FIXED: usize = 72;

/// The driver's state beyond the core state: what a resumed run needs to continue its averages
/// and its trace exactly.
#[derive(Clone, Debug)]
pub struct DriverState {
    pub averages: RunAverages,
    /// Sequence number of the next trace message.
    pub sequence: u32,
    /// The distributions' accumulators ([`crate::distributions::Distributions::save`]).
    pub observers: Vec<u64>,
}

impl DriverState {
    const WORDS: usize = RunAverages::WORDS + 1;

    fn to_words(&self) -> Vec<u64> {
        let mut w = vec![0u64; Self::WORDS];
        self.averages.save(&mut w[..RunAverages::WORDS]);
        w[RunAverages::WORDS] = self.sequence as u64;
        w.extend_from_slice(&self.observers);
        w
    }

    fn from_words(w: &[u64]) -> Option<DriverState> {
        if w.len() < Self::WORDS {
            return None;
        }
        let averages = RunAverages::load(&w[..RunAverages::WORDS])?;
        let sequence = u32::try_from(w[RunAverages::WORDS]).ok()?;
        Some(DriverState {
            averages,
            sequence,
            observers: w[Self::WORDS..].to_vec(),
        })
    }
}

/// A checkpoint in memory.
#[derive(Clone, Debug)]
pub struct Checkpoint {
    /// The scene as run (TOML), so that a checkpoint alone is enough to resume.
    pub scene_toml: String,
    pub header: Header,
    pub arena: Vec<f64>,
    pub driver: DriverState,
}

/// Why a checkpoint was refused.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckpointError(pub String);

impl std::fmt::Display for CheckpointError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for CheckpointError {}

fn bad(what: impl Into<String>) -> CheckpointError {
    CheckpointError(what.into())
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

impl Checkpoint {
    /// The scene hash recorded in checkpoints: FNV-1a 64 of the scene TOML as run.
    pub fn scene_hash(scene_toml: &str) -> u64 {
        fnv1a64(scene_toml.as_bytes())
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let header = bytemuck::bytes_of(&self.header);
        let arena: &[u8] = bytemuck::cast_slice(&self.arena);
        let driver_words = self.driver.to_words();
        let driver: &[u8] = bytemuck::cast_slice(&driver_words);
        let scene = self.scene_toml.as_bytes();
        let mut b =
            Vec::with_capacity(FIXED + scene.len() + header.len() + arena.len() + driver.len() + 8);
        b.extend_from_slice(MAGIC);
        b.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        b.extend_from_slice(&[0u8; 4]);
        b.extend_from_slice(&Self::scene_hash(&self.scene_toml).to_le_bytes());
        b.extend_from_slice(&self.header.step.to_le_bytes());
        b.extend_from_slice(&self.header.strain.to_bits().to_le_bytes());
        for len in [scene.len(), header.len(), arena.len(), driver.len()] {
            b.extend_from_slice(&(len as u64).to_le_bytes());
        }
        b.extend_from_slice(scene);
        b.extend_from_slice(header);
        b.extend_from_slice(arena);
        b.extend_from_slice(driver);
        let sum = fnv1a64(&b);
        b.extend_from_slice(&sum.to_le_bytes());
        b
    }

    /// Parses and checks a checkpoint; nothing is returned unless every part is sound.
    pub fn from_bytes(b: &[u8]) -> Result<Checkpoint, CheckpointError> {
        if b.len() < 8 || &b[..8] != MAGIC {
            return Err(bad("not a shearsim checkpoint (magic bytes differ)"));
        }
        if b.len() < FIXED + 8 {
            return Err(bad(format!(
                "checkpoint truncated: {} bytes, a header alone is {}",
                b.len(),
                FIXED + 8
            )));
        }
        let version = u32::from_le_bytes(b[8..12].try_into().expect("4 bytes"));
        if version != FORMAT_VERSION {
            return Err(bad(format!(
                "checkpoint format version {version}; this shearsim reads version {FORMAT_VERSION}"
            )));
        }
        let lens: Vec<u64> = (0..4).map(|k| u64_at(b, 40 + 8 * k)).collect();
        let total = lens
            .iter()
            .try_fold(FIXED as u64 + 8, |acc, &l| acc.checked_add(l));
        match total {
            Some(t) if t == b.len() as u64 => {}
            Some(t) if t > b.len() as u64 => {
                return Err(bad(format!(
                    "checkpoint truncated: {} bytes of {t}",
                    b.len()
                )));
            }
            _ => {
                return Err(bad(format!(
                    "checkpoint corrupt: section lengths do not add up to {} bytes",
                    b.len()
                )))
            }
        }
        let body = b.len() - 8;
        if fnv1a64(&b[..body]) != u64_at(b, body) {
            return Err(bad(
                "checkpoint corrupt: checksum mismatch (the file was altered or damaged)",
            ));
        }
        let [s, h, a, d] = [
            lens[0] as usize,
            lens[1] as usize,
            lens[2] as usize,
            lens[3] as usize,
        ];
        if h != std::mem::size_of::<Header>() {
            return Err(bad(format!(
                "checkpoint state header is {h} bytes; this build's is {}",
                std::mem::size_of::<Header>()
            )));
        }
        if a % 8 != 0 || d % 8 != 0 {
            return Err(bad(
                "checkpoint corrupt: arena or driver section is not whole words",
            ));
        }
        let mut at = FIXED;
        let scene_toml = std::str::from_utf8(&b[at..at + s])
            .map_err(|_| bad("checkpoint corrupt: scene text is not UTF-8"))?
            .to_string();
        at += s;
        if Self::scene_hash(&scene_toml) != u64_at(b, 16) {
            return Err(bad("checkpoint scene hash does not match its scene text"));
        }
        let header: Header = bytemuck::pod_read_unaligned(&b[at..at + h]);
        at += h;
        header
            .validate()
            .map_err(|e| bad(format!("checkpoint: {e}")))?;
        if header.step != u64_at(b, 24) || header.strain.to_bits() != u64_at(b, 32) {
            return Err(bad(
                "checkpoint corrupt: step or strain disagree with the state header",
            ));
        }
        if a != header.arena_len() * 8 {
            return Err(bad(format!(
                "checkpoint arena is {a} bytes; {} particles need {}",
                header.n,
                header.arena_len() * 8
            )));
        }
        let arena: Vec<f64> = b[at..at + a]
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8")))
            .collect();
        at += a;
        let words: Vec<u64> = b[at..at + d]
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().expect("8")))
            .collect();
        let driver = DriverState::from_words(&words)
            .ok_or_else(|| bad("checkpoint corrupt: run-average state is inconsistent"))?;
        Ok(Checkpoint {
            scene_toml,
            header,
            arena,
            driver,
        })
    }

    /// The scene of this checkpoint, checked against the state.
    pub fn scene(&self) -> Result<Scene, CheckpointError> {
        let scene = Scene::from_toml(&self.scene_toml)
            .map_err(|e| bad(format!("checkpoint scene: {e}")))?;
        if scene.particles.n as u64 != self.header.n || scene.particles.alpha != self.header.alpha {
            return Err(bad(
                "checkpoint scene does not match its state (particle count or alpha)",
            ));
        }
        Ok(scene)
    }

    pub fn read(path: &Path) -> Result<Checkpoint, CheckpointError> {
        let b = std::fs::read(path)
            .map_err(|e| bad(format!("cannot read checkpoint {}: {e}", path.display())))?;
        Checkpoint::from_bytes(&b).map_err(|e| bad(format!("{}: {}", path.display(), e.0)))
    }

    /// Writes atomically: a temporary file beside `path`, synced, then renamed over it.
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        crate::run::write_atomic(path, &self.to_bytes())
    }
}
