//! Reading MCAP files robustly. (Placeholder over `mcap::MessageStream` until the robust
//! reader lands.)

use std::collections::BTreeMap;
use std::ops::ControlFlow;

/// Where and why a file stopped being readable.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// Byte offset.
    pub offset: u64,
    /// What broke.
    pub message: String,
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "byte {}: {}", self.offset, self.message)
    }
}

/// A schema.
#[derive(Debug, Clone)]
pub struct Schema {
    /// Name.
    pub name: String,
}

/// A channel.
#[derive(Debug, Clone)]
pub struct Channel {
    /// Topic.
    pub topic: String,
    /// Schema.
    pub schema: Option<Schema>,
    /// Metadata.
    pub metadata: BTreeMap<String, String>,
}

/// A message.
pub struct Message<'a> {
    /// Its channel.
    pub channel: &'a Channel,
    /// Log time.
    pub log_time: u64,
    /// Data.
    pub data: &'a [u8],
}

/// How reading went.
#[derive(Debug, Default)]
pub struct ReadOutcome {
    /// Messages delivered.
    pub messages: u64,
    /// Damage.
    pub damage: Option<Damage>,
    /// Notes.
    pub skipped: Vec<String>,
}

/// Every message in file order.
pub fn read_messages(bytes: &[u8], mut visit: impl FnMut(&Message<'_>) -> ControlFlow<()>) -> ReadOutcome {
    let mut outcome = ReadOutcome::default();
    let stream = match mcap::MessageStream::new(bytes) {
        Ok(s) => s,
        Err(e) => {
            outcome.damage = Some(Damage {
                offset: 0,
                message: e.to_string(),
            });
            return outcome;
        }
    };
    for m in stream {
        match m {
            Ok(m) => {
                let channel = Channel {
                    topic: m.channel.topic.clone(),
                    schema: m.channel.schema.as_ref().map(|s| Schema { name: s.name.clone() }),
                    metadata: m.channel.metadata.clone(),
                };
                outcome.messages += 1;
                let message = Message {
                    channel: &channel,
                    log_time: m.log_time,
                    data: &m.data,
                };
                if visit(&message).is_break() {
                    break;
                }
            }
            Err(e) => {
                outcome.damage = Some(Damage {
                    offset: 0,
                    message: e.to_string(),
                });
                break;
            }
        }
    }
    outcome
}
