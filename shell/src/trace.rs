//! MCAP traces: one channel per observable, JSON messages with a JSON schema, so the Python
//! `mcap` reader and Foxglove open them as they are.
//!
//! Message times: log_time and publish_time are the simulated time in nanoseconds, reading
//! 1 t0 as 1 s. Every message also carries its step, strain and time as fields.
//! The trace is written to `NAME.partial` and renamed into place only once it is complete, so an
//! existing trace is never replaced by a broken one.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use serde_json::{json, Value};
use shearsim_core::observe::Sample;

/// Every channel of a trace: topic, schema name, and what it holds.
pub const CHANNELS: &[(&str, &str, &str)] = &[
    (
        "/nematic/S2",
        SCALAR,
        "instantaneous nematic order S2(gamma) = |(c, s)|",
    ),
    (
        "/nematic/th2",
        SCALAR,
        "instantaneous director angle th2(gamma) = atan2(s, c)/2, radians from x",
    ),
    (
        "/nematic/tensor",
        NEMATIC,
        "c = <cos 2th>, s = <sin 2th> over particles",
    ),
    (
        "/rotation/omega",
        SCALAR,
        "-<omega_z>/gdot of the instantaneous angular velocities",
    ),
    (
        "/rotation/rate",
        SCALAR,
        "-<dtheta/dt>/gdot averaged exactly over the interval since the previous sample",
    ),
    ("/stress/pressure", SCALAR, "pressure p = tr(p_ab)/2"),
    ("/stress/shear", SCALAR, "shear stress sigma = -p_xy"),
    ("/stress/mu", SCALAR, "macroscopic friction mu = sigma/p"),
    (
        "/stress/deviatoric",
        SCALAR,
        "magnitude of the deviatoric symmetrised pressure tensor",
    ),
    (
        "/stress/tensor",
        TENSOR,
        "elastic pressure tensor p_ab = (1/V) sum (r_i - r_j)_a F_ij,b",
    ),
    (
        "/energy/per_particle",
        SCALAR,
        "elastic energy per particle",
    ),
    ("/contacts/Z", SCALAR, "contact number Z = 2 N_contacts / N"),
    ("/contacts/count", SCALAR, "number of overlapping pairs"),
    ("/contacts/max_overlap", SCALAR, "largest overlap 1 - r/d"),
    (
        "/contacts/crossings",
        SCALAR,
        "pairs with crossed spines or coincident centres (r = 0)",
    ),
    (
        "/state/hash",
        HASH,
        "FNV-1a 64 hash of the full state after `step` steps",
    ),
    (
        "/distributions",
        DISTRIBUTIONS,
        "the distributions the scene asks for ([observe]: P(vartheta), C(y), omega/gdot, strain to rotate by pi), normalised with block error bars; once, at the end of a run",
    ),
];

/// The channel of embedded checkpoints: each message is the bytes of a checkpoint file
/// (format in the README, section "Checkpoints"), schema-less, message encoding below.
pub const CHECKPOINT_TOPIC: &str = "/state/checkpoint";
pub const CHECKPOINT_ENCODING: &str = "shearsim-checkpoint-v1";

/// One trace message before it gets its sequence number.
#[derive(Clone, Debug, PartialEq)]
pub struct Message {
    pub topic: &'static str,
    pub log_time: u64,
    pub data: Vec<u8>,
}

/// Where the run driver sends its messages: the trace writer, or a replay that compares them
/// with a recorded trace.
pub trait Sink {
    /// Takes the next message; it gets sequence number [`Sink::sequence`].
    fn put(&mut self, m: Message) -> Result<(), String>;
    /// Sequence number of the next message.
    fn sequence(&self) -> u32;
}

fn json_message(topic: &'static str, time: f64, body: Value) -> Message {
    Message {
        topic,
        log_time: log_time(time),
        data: serde_json::to_vec(&body).expect("a JSON value serialises"),
    }
}

/// The messages of one sample, in their fixed order; `rotation` is the interval rotation rate.
pub fn sample_messages(s: &Sample, rotation: f64) -> Vec<Message> {
    let (step, strain, time) = (s.step, s.strain, s.time);
    let scalar = |v: f64| json!({"step": step, "strain": strain, "time": time, "value": v});
    let p = s.pressure_tensor;
    let items: [(&'static str, Value); 15] = [
        ("/nematic/S2", scalar(s.s2())),
        ("/nematic/th2", scalar(s.th2())),
        (
            "/nematic/tensor",
            json!({"step": step, "strain": strain, "time": time, "c": s.nematic.c, "s": s.nematic.s}),
        ),
        ("/rotation/omega", scalar(s.omega)),
        ("/rotation/rate", scalar(rotation)),
        ("/stress/pressure", scalar(s.pressure())),
        ("/stress/shear", scalar(s.shear_stress())),
        ("/stress/mu", scalar(s.mu())),
        ("/stress/deviatoric", scalar(s.deviatoric())),
        (
            "/stress/tensor",
            json!({"step": step, "strain": strain, "time": time, "xx": p[0], "xy": p[1], "yx": p[2], "yy": p[3]}),
        ),
        ("/energy/per_particle", scalar(s.energy_per_particle())),
        ("/contacts/Z", scalar(s.z())),
        ("/contacts/count", scalar(s.stats.contacts as f64)),
        ("/contacts/max_overlap", scalar(s.stats.max_overlap)),
        ("/contacts/crossings", scalar(s.stats.crossings as f64)),
    ];
    items
        .into_iter()
        .map(|(topic, body)| json_message(topic, time, body))
        .collect()
}

/// The state-hash message after `step` steps.
pub fn hash_message(step: u64, strain: f64, time: f64, hash: u64) -> Message {
    json_message(
        "/state/hash",
        time,
        json!({"step": step, "strain": strain, "time": time, "hash": format!("{hash:016x}")}),
    )
}

/// The distributions of a run (as in summary.json), at its end.
pub fn distributions_message(time: f64, body: &Value) -> Message {
    json_message("/distributions", time, body.clone())
}

/// An embedded checkpoint.
pub fn checkpoint_message(time: f64, bytes: Vec<u8>) -> Message {
    Message {
        topic: CHECKPOINT_TOPIC,
        log_time: log_time(time),
        data: bytes,
    }
}

const SCALAR: &str = "shearsim.Scalar";
const NEMATIC: &str = "shearsim.Nematic";
const TENSOR: &str = "shearsim.Tensor2";
const HASH: &str = "shearsim.StateHash";
const DISTRIBUTIONS: &str = "shearsim.Distributions";

fn schema(name: &str) -> Value {
    let number = json!({"type": ["number", "null"]});
    let mut props = serde_json::Map::new();
    props.insert(
        "step".into(),
        json!({"type": "integer", "description": "completed steps"}),
    );
    props.insert(
        "strain".into(),
        json!({"type": "number", "description": "total strain gamma"}),
    );
    props.insert(
        "time".into(),
        json!({"type": "number", "description": "time in units of t0"}),
    );
    let fields: &[&str] = match name {
        SCALAR => &["value"],
        NEMATIC => &["c", "s"],
        TENSOR => &["xx", "xy", "yx", "yy"],
        _ => &[],
    };
    for f in fields {
        props.insert((*f).into(), number.clone());
    }
    if name == HASH {
        props.insert(
            "hash".into(),
            json!({"type": "string", "description": "16 hex digits"}),
        );
    }
    json!({"title": name, "type": "object", "properties": props})
}

/// Errors of trace writing, with the file they concern.
#[derive(Debug)]
pub struct TraceError(pub String);

impl std::fmt::Display for TraceError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for TraceError {}

impl Sink for TraceWriter {
    fn put(&mut self, m: Message) -> Result<(), String> {
        let header = mcap::records::MessageHeader {
            channel_id: self.channel_ids[m.topic],
            sequence: self.sequence,
            log_time: m.log_time,
            publish_time: m.log_time,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.writer
            .write_to_known_channel(&header, &m.data)
            .map_err(|e| format!("trace {}: {e}", self.partial.display()))
    }

    fn sequence(&self) -> u32 {
        self.sequence
    }
}

pub struct TraceWriter {
    writer: mcap::Writer<BufWriter<File>>,
    channel_ids: BTreeMap<&'static str, u16>,
    sequence: u32,
    partial: PathBuf,
    path: PathBuf,
}

fn log_time(time: f64) -> u64 {
    (time * 1e9).round().max(0.0) as u64
}

impl TraceWriter {
    /// Opens `path.partial` and writes the schemas, channels, the scene and the program version.
    /// Message sequence numbers start at `sequence` (a resumed run continues its run's numbering).
    pub fn create(path: &Path, scene_toml: &str, sequence: u32) -> Result<TraceWriter, TraceError> {
        let partial = path.with_extension("mcap.partial");
        let err =
            |e: &dyn std::fmt::Display| TraceError(format!("trace {}: {e}", partial.display()));
        let file = File::create(&partial).map_err(|e| err(&e))?;
        let options = mcap::WriteOptions::new()
            .profile("shearsim")
            .library(concat!("shearsim ", env!("CARGO_PKG_VERSION")));
        let mut writer = options.create(BufWriter::new(file)).map_err(|e| err(&e))?;
        let mut schema_ids = BTreeMap::new();
        for name in [SCALAR, NEMATIC, TENSOR, HASH, DISTRIBUTIONS] {
            let data = serde_json::to_vec(&schema(name)).expect("schema is valid JSON");
            let id = writer
                .add_schema(name, "jsonschema", &data)
                .map_err(|e| err(&e))?;
            schema_ids.insert(name, id);
        }
        let mut channel_ids = BTreeMap::new();
        for &(topic, schema_name, description) in CHANNELS {
            let meta = BTreeMap::from([("description".to_string(), description.to_string())]);
            let id = writer
                .add_channel(schema_ids[schema_name], topic, "json", &meta)
                .map_err(|e| err(&e))?;
            channel_ids.insert(topic, id);
        }
        let meta = BTreeMap::from([(
            "description".to_string(),
            "embedded checkpoints: each message is a checkpoint file's bytes (README, Checkpoints)"
                .to_string(),
        )]);
        let id = writer
            .add_channel(0, CHECKPOINT_TOPIC, CHECKPOINT_ENCODING, &meta)
            .map_err(|e| err(&e))?;
        channel_ids.insert(CHECKPOINT_TOPIC, id);
        let info = BTreeMap::from([
            ("program".to_string(), "shearsim".to_string()),
            ("version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
            (
                "time_unit".to_string(),
                "log_time ns = simulated time in t0 x 1e9".to_string(),
            ),
        ]);
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "shearsim".into(),
                metadata: info,
            })
            .map_err(|e| err(&e))?;
        writer
            .attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: "scene.toml".into(),
                media_type: "application/toml".into(),
                data: std::borrow::Cow::Borrowed(scene_toml.as_bytes()),
            })
            .map_err(|e| err(&e))?;
        Ok(TraceWriter {
            writer,
            channel_ids,
            sequence,
            partial,
            path: path.to_path_buf(),
        })
    }

    /// Removes the unfinished file (for a run that never started).
    pub fn abandon(self) {
        let partial = self.partial.clone();
        drop(self);
        let _ = std::fs::remove_file(partial);
    }

    /// Writes the closing metadata (run status and averages), completes the file, syncs it and
    /// moves it into place.
    pub fn finish(
        self,
        status: &str,
        summary: BTreeMap<String, String>,
    ) -> Result<PathBuf, TraceError> {
        let partial = self.partial.clone();
        let result = self.complete(status, summary);
        if result.is_err() {
            // A trace that cannot be completed is not left behind half-written.
            let _ = std::fs::remove_file(partial);
        }
        result
    }

    fn complete(
        mut self,
        status: &str,
        summary: BTreeMap<String, String>,
    ) -> Result<PathBuf, TraceError> {
        let err = |e: &dyn std::fmt::Display| {
            TraceError(format!("trace {}: {e}", self.partial.display()))
        };
        let mut meta = summary;
        meta.insert("status".into(), status.into());
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: "run_summary".into(),
                metadata: meta,
            })
            .map_err(|e| err(&e))?;
        self.writer.finish().map_err(|e| err(&e))?;
        let file = self
            .writer
            .into_inner()
            .into_inner()
            .map_err(|e| err(&e.error()))?;
        file.sync_all().map_err(|e| err(&e))?;
        std::fs::rename(&self.partial, &self.path).map_err(|e| err(&e))?;
        Ok(self.path)
    }
}
