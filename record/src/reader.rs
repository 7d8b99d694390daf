//! The record's reader: every channel's messages back into the types that wrote them.

use std::path::Path;

use encircle_runtime::timing::Loop;
use serde::de::DeserializeOwned;

use crate::{
    FaultEvent, JitterMsg, RecordError, RunInfo, SetpointMsg, StateMsg, Summary, TargetMsg,
    TimingMsg, FAULT_TOPIC, JITTER_TOPIC, RUN_TOPIC, SUMMARY_TOPIC, TARGET_TOPIC,
};

/// One message of a record, by channel.
#[derive(Debug, Clone)]
pub enum Message {
    /// `/run`.
    Run(RunInfo),
    /// `/uav/<i>/state`.
    State(usize, StateMsg),
    /// `/uav/<i>/setpoint`.
    Setpoint(usize, SetpointMsg),
    /// `/target`.
    Target(TargetMsg),
    /// `/timing/<loop>/<i>`.
    Timing(Loop, usize, TimingMsg),
    /// `/plant/jitter`.
    Jitter(JitterMsg),
    /// `/fault`.
    Fault(FaultEvent),
    /// `/summary`.
    Summary(Box<Summary>),
    /// A channel this reader does not interpret (the Foxglove poses); its topic.
    Other(String),
}

/// The UAV index of `/uav/<i><suffix>`.
fn uav_index(topic: &str, suffix: &str) -> Option<usize> {
    topic
        .strip_prefix("/uav/")?
        .strip_suffix(suffix)?
        .parse()
        .ok()
}

/// The loop and agent of `/timing/<loop>/<i>`.
fn timing_of(topic: &str) -> Option<(Loop, usize)> {
    let (lp, i) = topic.strip_prefix("/timing/")?.split_once('/')?;
    let lp = [Loop::Mpc, Loop::Inner]
        .into_iter()
        .find(|l| l.as_str() == lp)?;
    Some((lp, i.parse().ok()?))
}

impl Message {
    /// The message `data` of channel `topic`.
    pub fn parse(topic: &str, data: &[u8]) -> Result<Self, serde_json::Error> {
        fn json<T: DeserializeOwned>(data: &[u8]) -> Result<T, serde_json::Error> {
            serde_json::from_slice(data)
        }
        Ok(match topic {
            RUN_TOPIC => Self::Run(json(data)?),
            TARGET_TOPIC => Self::Target(json(data)?),
            JITTER_TOPIC => Self::Jitter(json(data)?),
            FAULT_TOPIC => Self::Fault(json(data)?),
            SUMMARY_TOPIC => Self::Summary(Box::new(json(data)?)),
            _ => {
                if let Some(i) = uav_index(topic, "/state") {
                    Self::State(i, json(data)?)
                } else if let Some(i) = uav_index(topic, "/setpoint") {
                    Self::Setpoint(i, json(data)?)
                } else if let Some((lp, i)) = timing_of(topic) {
                    Self::Timing(lp, i, json(data)?)
                } else {
                    Self::Other(topic.into())
                }
            }
        })
    }
}

/// Why a record could not be read through its types.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error(transparent)]
    Record(#[from] RecordError),
    /// A message does not parse as its channel's type.
    #[error("{topic}: message {sequence}: {source}")]
    Message {
        topic: String,
        sequence: u32,
        source: serde_json::Error,
    },
}

/// A whole record, by channel, each in file order.
#[derive(Debug, Clone, Default)]
pub struct Record {
    pub run: Option<RunInfo>,
    /// Per UAV.
    pub states: Vec<Vec<StateMsg>>,
    /// Per UAV.
    pub setpoints: Vec<Vec<SetpointMsg>>,
    pub target: Vec<TargetMsg>,
    pub timing: Vec<(Loop, usize, TimingMsg)>,
    pub jitter: Vec<JitterMsg>,
    pub faults: Vec<FaultEvent>,
    pub summary: Option<Summary>,
}

fn slot<T>(per_uav: &mut Vec<Vec<T>>, i: usize) -> &mut Vec<T> {
    if per_uav.len() <= i {
        per_uav.resize_with(i + 1, Vec::new);
    }
    &mut per_uav[i]
}

impl Record {
    /// Reads the whole file at `path`; any unreadable record or message is an error.
    pub fn read(path: &Path) -> Result<Self, ReadError> {
        let bytes = read_file(path)?;
        let mc = |source| RecordError::Mcap {
            path: path.into(),
            source,
        };
        let mut record = Self::default();
        for msg in mcap::MessageStream::new(&bytes).map_err(mc)? {
            let msg = msg.map_err(mc)?;
            let m = Message::parse(&msg.channel.topic, &msg.data).map_err(|source| {
                ReadError::Message {
                    topic: msg.channel.topic.clone(),
                    sequence: msg.sequence,
                    source,
                }
            })?;
            record.push(m);
        }
        Ok(record)
    }

    /// Files message `m` under its channel.
    pub fn push(&mut self, m: Message) {
        match m {
            Message::Run(r) => self.run = Some(r),
            Message::State(i, s) => slot(&mut self.states, i).push(s),
            Message::Setpoint(i, s) => slot(&mut self.setpoints, i).push(s),
            Message::Target(t) => self.target.push(t),
            Message::Timing(lp, i, t) => self.timing.push((lp, i, t)),
            Message::Jitter(j) => self.jitter.push(j),
            Message::Fault(f) => self.faults.push(f),
            Message::Summary(s) => self.summary = Some(*s),
            Message::Other(_) => {}
        }
    }
}

fn read_file(path: &Path) -> Result<Vec<u8>, RecordError> {
    std::fs::read(path).map_err(|source| RecordError::Io {
        path: path.into(),
        source,
    })
}

/// Every message of the file at `path` that reads, as (topic, message), in file order, up to
/// the first unreadable record (for a file whose writer was killed, the truncated tail), and
/// whether the whole file read. A message that does not parse as its channel's type is left
/// out and also makes the file not whole.
pub fn read_messages(path: &Path) -> Result<(Vec<(String, Message)>, bool), RecordError> {
    let bytes = read_file(path)?;
    let mut out = Vec::new();
    let Ok(stream) = mcap::MessageStream::new(&bytes) else {
        return Ok((out, false));
    };
    let mut whole = true;
    for msg in stream {
        let Ok(msg) = msg else {
            return Ok((out, false));
        };
        match Message::parse(&msg.channel.topic, &msg.data) {
            Ok(m) => out.push((msg.channel.topic.clone(), m)),
            Err(_) => whole = false,
        }
    }
    Ok((out, whole))
}

/// Reads the `/summary` of a record (`None` if it has none, or it does not parse).
pub fn read_summary(path: &Path) -> Result<Option<Summary>, RecordError> {
    let bytes = read_file(path)?;
    let mc = |source| RecordError::Mcap {
        path: path.into(),
        source,
    };
    let mut found = None;
    for msg in mcap::MessageStream::new(&bytes).map_err(mc)? {
        let msg = msg.map_err(mc)?;
        if msg.channel.topic == SUMMARY_TOPIC {
            found = serde_json::from_slice(&msg.data).ok();
        }
    }
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topics_name_their_channel_and_uav() {
        assert_eq!(uav_index("/uav/12/state", "/state"), Some(12));
        assert_eq!(uav_index("/uav/x/state", "/state"), None);
        assert_eq!(timing_of("/timing/inner/3"), Some((Loop::Inner, 3)));
        assert_eq!(timing_of("/timing/mpc/0"), Some((Loop::Mpc, 0)));
        assert_eq!(timing_of("/timing/other/0"), None);
        let m = Message::parse("/swarm/poses", b"{}").unwrap();
        assert!(matches!(m, Message::Other(t) if t == "/swarm/poses"));
        let m = Message::parse(
            "/uav/2/state",
            br#"{"t":1.0,"tick":100,"x":null,"y":2.0,"vx":0.0,"vy":null,"r":null,"phi":null,"phidot":null,"flags":1}"#,
        )
        .unwrap();
        assert!(matches!(m, Message::State(2, s) if s.x.is_nan() && s.y == 2.0));
        assert!(Message::parse("/run", b"[]").is_err());
    }
}
