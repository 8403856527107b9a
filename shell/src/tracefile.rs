//! Reading shearsim traces back: messages, the scene attachment, metadata and embedded
//! checkpoints. Chunk CRCs are checked; a trace cut short (a killed run's `.partial` file) is read
//! up to its last intact record and says so.

use std::collections::BTreeMap;
use std::path::Path;

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::checkpoint::Checkpoint;
use crate::trace::CHECKPOINT_TOPIC;

/// One recorded message.
#[derive(Clone, Debug, PartialEq)]
pub struct Recorded {
    pub sequence: u32,
    pub topic: String,
    pub log_time: u64,
    pub data: Vec<u8>,
}

impl Recorded {
    /// The message's JSON body (None for binary channels or bad JSON).
    pub fn json(&self) -> Option<serde_json::Value> {
        serde_json::from_slice(&self.data).ok()
    }

    /// The step a JSON message or an embedded checkpoint belongs to.
    pub fn step(&self) -> Option<u64> {
        if self.topic == CHECKPOINT_TOPIC {
            return Checkpoint::from_bytes(&self.data)
                .ok()
                .map(|c| c.header.step);
        }
        self.json().and_then(|v| v["step"].as_u64())
    }
}

/// A trace read into memory.
#[derive(Clone, Debug)]
pub struct RecordedTrace {
    pub scene_toml: Option<String>,
    /// Messages in sequence order.
    pub messages: Vec<Recorded>,
    /// Channel topic and message encoding, by channel id.
    pub channels: BTreeMap<u16, (String, String)>,
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Why reading stopped early, for a trace cut short or damaged at its end.
    pub truncated: Option<String>,
}

impl RecordedTrace {
    pub fn read(path: &Path) -> Result<RecordedTrace, String> {
        let bytes = std::fs::read(path)
            .map_err(|e| format!("cannot read trace {}: {e}", path.display()))?;
        RecordedTrace::parse(&bytes).map_err(|e| format!("trace {}: {e}", path.display()))
    }

    pub fn parse(bytes: &[u8]) -> Result<RecordedTrace, String> {
        if bytes.len() < 8 || &bytes[..8] != b"\x89MCAP0\r\n" {
            return Err("not an MCAP file (magic bytes differ)".into());
        }
        let mut t = RecordedTrace {
            scene_toml: None,
            messages: Vec::new(),
            channels: BTreeMap::new(),
            metadata: BTreeMap::new(),
            truncated: None,
        };
        for record in Records::new(bytes) {
            let record = match record {
                Ok(r) => r,
                Err(e) => {
                    t.truncated = Some(e);
                    break;
                }
            };
            match record {
                Record::Channel(c) => {
                    t.channels
                        .insert(c.id, (c.topic.clone(), c.message_encoding.clone()));
                }
                Record::Message { header, data } => {
                    let topic = match t.channels.get(&header.channel_id) {
                        Some((topic, _)) => topic.clone(),
                        None => {
                            return Err(format!(
                                "message {} on an unknown channel",
                                header.sequence
                            ))
                        }
                    };
                    t.messages.push(Recorded {
                        sequence: header.sequence,
                        topic,
                        log_time: header.log_time,
                        data: data.to_vec(),
                    });
                }
                Record::Attachment { header, data, .. } if header.name == "scene.toml" => {
                    t.scene_toml = Some(
                        String::from_utf8(data.to_vec())
                            .map_err(|_| "scene attachment is not UTF-8")?,
                    );
                }
                Record::Metadata(m) => {
                    t.metadata.insert(m.name.clone(), m.metadata.clone());
                }
                _ => {}
            }
        }
        if t.messages.is_empty() && t.truncated.is_some() {
            return Err(format!(
                "damaged before its first message: {}",
                t.truncated.unwrap_or_default()
            ));
        }
        t.messages.sort_by_key(|m| m.sequence);
        Ok(t)
    }

    /// The embedded checkpoints as (step, index into `messages`), in step order.
    pub fn checkpoints(&self) -> Vec<(u64, usize)> {
        let mut v: Vec<(u64, usize)> = self
            .messages
            .iter()
            .enumerate()
            .filter(|(_, m)| m.topic == CHECKPOINT_TOPIC)
            .filter_map(|(k, m)| m.step().map(|s| (s, k)))
            .collect();
        v.sort();
        v
    }
}

/// Largest record or decompressed chunk a trace may hold. A corrupted length field can then make
/// the reader fail with an error, never try to allocate an absurd amount of memory.
const RECORD_LIMIT: usize = 1 << 30;

/// The records of an MCAP file with chunks decompressed, chunk CRCs checked, and the length limit.
struct Records<'a> {
    buf: &'a [u8],
    reader: LinearReader,
}

impl<'a> Records<'a> {
    fn new(buf: &'a [u8]) -> Self {
        let options = LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_record_length_limit(RECORD_LIMIT);
        Records {
            buf,
            reader: LinearReader::new_with_options(options),
        }
    }
}

impl Iterator for Records<'_> {
    type Item = Result<Record<'static>, String>;

    fn next(&mut self) -> Option<Self::Item> {
        while let Some(event) = self.reader.next_event() {
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let len = need.min(self.buf.len());
                    self.reader.insert(len).copy_from_slice(&self.buf[..len]);
                    self.reader.notify_read(len);
                    self.buf = &self.buf[len..];
                }
                Ok(LinearReadEvent::Record { data, opcode }) => {
                    return Some(
                        mcap::parse_record(opcode, data)
                            .map(|r| r.into_owned())
                            .map_err(|e| e.to_string()),
                    );
                }
                Err(e) => return Some(Err(e.to_string())),
            }
        }
        None
    }
}

/// Where two JSON messages first differ: the first field in the message's order.
pub fn first_json_difference(
    a: &serde_json::Value,
    b: &serde_json::Value,
) -> Option<(String, String, String)> {
    match (a.as_object(), b.as_object()) {
        (Some(x), Some(y)) => {
            for (k, v) in x {
                let w = y.get(k).cloned().unwrap_or(serde_json::Value::Null);
                if *v != w {
                    return Some((k.clone(), v.to_string(), w.to_string()));
                }
            }
            y.keys()
                .find(|k| !x.contains_key(*k))
                .map(|k| (k.clone(), "(absent)".into(), y[k].to_string()))
        }
        _ => (a != b).then(|| ("body".into(), a.to_string(), b.to_string())),
    }
}
