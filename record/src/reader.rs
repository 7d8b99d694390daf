//! The record's reader: every channel's messages back into the types that wrote them, the
//! swarm's columns ([`crate::SwarmStateMsg`], [`crate::SwarmSetpointMsg`]) expanded into one
//! [`StateMsg`] per UAV and one [`SetpointMsg`] per setpoint.

use std::path::Path;

use encircle_runtime::timing::Loop;
use serde::de::DeserializeOwned;

use crate::swarm::{SetpointReader, SwarmSetpointMsg, SwarmStateMsg};
use crate::{
    FaultEvent, JitterMsg, MissMsg, RecordError, RunInfo, SetpointMsg, StateMsg, Summary,
    TargetMsg, TimingMsg, FAULT_TOPIC, JITTER_TOPIC, MISS_TOPIC, RUN_TOPIC, SUMMARY_TOPIC,
    SWARM_SETPOINT_TOPIC, SWARM_STATE_TOPIC, TARGET_TOPIC,
};

/// One message of a record, by channel.
#[derive(Debug, Clone)]
pub enum Message {
    /// `/run`.
    Run(RunInfo),
    /// `/swarm/state`: every UAV of one tick, indexed by UAV.
    States(Vec<StateMsg>),
    /// `/swarm/setpoint`: the setpoints received since the previous tick, with their UAV, in
    /// the order received.
    Setpoints(Vec<(usize, SetpointMsg)>),
    /// `/target`.
    Target(TargetMsg),
    /// `/timing/<loop>/<i>`.
    Timing(Loop, usize, TimingMsg),
    /// `/plant/jitter`.
    Jitter(JitterMsg),
    /// `/fault`.
    Fault(Box<FaultEvent>),
    /// `/miss`.
    Miss(Box<MissMsg>),
    /// `/summary`.
    Summary(Box<Summary>),
    /// A channel this reader does not interpret (the Foxglove poses); its topic.
    Other(String),
}

/// The UAV index of `/uav/<i><suffix>` (the earlier layout's per-UAV channels).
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

/// Parses a record's messages in file order. It keeps what a setpoint may take from an earlier
/// message (the solution its agent last held, written only when it changes), so one parser
/// reads one record, from its start.
///
/// A record of the earlier layout (one `/uav/<i>/state` and `/uav/<i>/setpoint` channel per UAV)
/// reads into the same messages: each tick's states are gathered until the run's last UAV.
#[derive(Debug, Default)]
pub struct Parser {
    setpoints: SetpointReader,
    /// The run's N, from `/run`.
    n: usize,
    /// An earlier layout's states of the tick being gathered, in UAV order.
    per_uav: Vec<StateMsg>,
}

impl Parser {
    /// The message `data` of channel `topic`, the next in file order.
    pub fn parse(&mut self, topic: &str, data: &[u8]) -> Result<Message, serde_json::Error> {
        fn json<T: DeserializeOwned>(data: &[u8]) -> Result<T, serde_json::Error> {
            serde_json::from_slice(data)
        }
        Ok(match topic {
            RUN_TOPIC => {
                let run: RunInfo = json(data)?;
                self.n = run.n;
                Message::Run(run)
            }
            SWARM_STATE_TOPIC => Message::States(json::<SwarmStateMsg>(data)?.uavs()?),
            SWARM_SETPOINT_TOPIC => {
                let m: SwarmSetpointMsg = json(data)?;
                Message::Setpoints(self.setpoints.expand(&m)?)
            }
            TARGET_TOPIC => Message::Target(json(data)?),
            JITTER_TOPIC => Message::Jitter(json(data)?),
            FAULT_TOPIC => Message::Fault(Box::new(json(data)?)),
            MISS_TOPIC => Message::Miss(Box::new(json(data)?)),
            SUMMARY_TOPIC => Message::Summary(Box::new(json(data)?)),
            _ => {
                if let Some((lp, i)) = timing_of(topic) {
                    Message::Timing(lp, i, json(data)?)
                } else if let Some(i) = uav_index(topic, "/state") {
                    self.per_uav_state(topic, i, json(data)?)
                } else if let Some(i) = uav_index(topic, "/setpoint") {
                    Message::Setpoints(vec![(i, json(data)?)])
                } else {
                    Message::Other(topic.into())
                }
            }
        })
    }

    /// UAV `i`'s state in a record of the earlier layout: the tick's states once the last UAV's
    /// came. A tick that skips a UAV (a record cut mid-tick) is left out, as the new layout would.
    fn per_uav_state(&mut self, topic: &str, i: usize, s: StateMsg) -> Message {
        if i != self.per_uav.len() || self.per_uav.first().is_some_and(|f| f.tick != s.tick) {
            self.per_uav.clear();
        }
        if i == self.per_uav.len() {
            self.per_uav.push(s);
        }
        if self.n > 0 && self.per_uav.len() == self.n {
            Message::States(std::mem::take(&mut self.per_uav))
        } else {
            Message::Other(topic.into())
        }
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
    pub misses: Vec<MissMsg>,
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
        let mut parser = Parser::default();
        for msg in mcap::MessageStream::new(&bytes).map_err(mc)? {
            let msg = msg.map_err(mc)?;
            let m = parser
                .parse(&msg.channel.topic, &msg.data)
                .map_err(|source| ReadError::Message {
                    topic: msg.channel.topic.clone(),
                    sequence: msg.sequence,
                    source,
                })?;
            record.push(m);
        }
        Ok(record)
    }

    /// Files message `m` under its channel.
    pub fn push(&mut self, m: Message) {
        match m {
            Message::Run(r) => self.run = Some(r),
            Message::States(all) => {
                for (i, s) in all.into_iter().enumerate() {
                    slot(&mut self.states, i).push(s);
                }
            }
            Message::Setpoints(all) => {
                for (i, s) in all {
                    slot(&mut self.setpoints, i).push(s);
                }
            }
            Message::Target(t) => self.target.push(t),
            Message::Timing(lp, i, t) => self.timing.push((lp, i, t)),
            Message::Jitter(j) => self.jitter.push(j),
            Message::Miss(m) => self.misses.push(*m),
            Message::Fault(f) => self.faults.push(*f),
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
    let mut parser = Parser::default();
    for msg in stream {
        let Ok(msg) = msg else {
            return Ok((out, false));
        };
        match parser.parse(&msg.channel.topic, &msg.data) {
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
        assert_eq!(timing_of("/timing/inner/3"), Some((Loop::Inner, 3)));
        assert_eq!(timing_of("/timing/mpc/0"), Some((Loop::Mpc, 0)));
        assert_eq!(timing_of("/timing/other/0"), None);
        let mut p = Parser::default();
        let m = p.parse("/swarm/poses", b"{}").unwrap();
        assert!(matches!(m, Message::Other(t) if t == "/swarm/poses"));
        let m = p
            .parse(
                "/swarm/state",
                br#"{"t":1.0,"tick":100,"target":[0.0,0.0,0.0,0.0],"x":[1.0,null],"y":[0.0,2.0],"vx":[0.0,0.0],"vy":[0.0,null],"flags":[1,1],"stamp_tick":[100,100],"dropped_setpoints":[0,0],"setpoint_tick":[99,null],"setpoint_mpc_tick":[90,null]}"#,
            )
            .unwrap();
        let Message::States(s) = m else {
            panic!("{m:?}")
        };
        assert_eq!((s.len(), s[0].r, s[1].y), (2, 1.0, 2.0));
        assert!(s[1].x.is_nan() && s[1].setpoint_tick.is_none());
        // A column short of one UAV is an error, not a panic.
        let short = br#"{"t":1.0,"tick":100,"target":[0.0,0.0,0.0,0.0],"x":[1.0,null],"y":[0.0],"vx":[0.0,0.0],"vy":[0.0,null],"flags":[1,1],"stamp_tick":[100,100],"dropped_setpoints":[0,0],"setpoint_tick":[99,null],"setpoint_mpc_tick":[90,null]}"#;
        let e = p.parse("/swarm/state", short).unwrap_err().to_string();
        assert!(e.contains("unequal length"), "{e}");
        assert!(p.parse("/run", b"[]").is_err());
    }

    #[test]
    fn a_record_of_the_per_uav_layout_reads_into_the_same_messages() {
        let mut p = Parser::default();
        let states = br#"{"t":1.0,"tick":100,"target":[0.0,0.0,0.0,0.0],"x":[1.0,null],"y":[0.0,2.0],"vx":[0.0,0.0],"vy":[0.0,null],"flags":[1,1],"stamp_tick":[100,100],"dropped_setpoints":[0,0],"setpoint_tick":[99,null],"setpoint_mpc_tick":[90,null]}"#;
        let Message::States(swarm) = p.parse("/swarm/state", states).unwrap() else {
            panic!("the swarm's states")
        };
        let mut scenario = encircle_runtime::scenario::Scenario::default();
        scenario.swarm.n = 2;
        let run = serde_json::to_vec(&RunInfo::of("old", &scenario)).unwrap();
        let mut old = Parser::default();
        assert!(matches!(old.parse("/run", &run).unwrap(), Message::Run(r) if r.n == 2));
        let each: Vec<Vec<u8>> = swarm
            .iter()
            .map(|s| serde_json::to_vec(s).unwrap())
            .collect();
        // UAV 0 alone is not a tick yet; with UAV 1 it is, the same as the swarm message.
        assert!(matches!(
            old.parse("/uav/0/state", &each[0]).unwrap(),
            Message::Other(_)
        ));
        let Message::States(back) = old.parse("/uav/1/state", &each[1]).unwrap() else {
            panic!("the tick's states")
        };
        let json = |v: &[StateMsg]| serde_json::to_string(v).unwrap();
        assert_eq!(json(&back), json(&swarm));
        // A tick that lacks a UAV (a record cut mid-tick) is left out.
        assert!(matches!(
            old.parse("/uav/1/state", &each[1]).unwrap(),
            Message::Other(_)
        ));
        assert!(matches!(
            old.parse("/uav/0/state", &each[0]).unwrap(),
            Message::Other(_)
        ));
    }
}
