//! The record's writer: one MCAP file, zstd chunks, a flush at least every [`FLUSH_EVERY_NS`].
//! Every flush leaves a complete (unindexed) MCAP file on disk ([`crate::sink`]); messages are
//! in log-time order, and both of a message's times are sim time ([`LogClock`]).

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use encircle_runtime::msg::{Setpoint, SwarmState};
use encircle_runtime::timing::{Loop, LoopStats};
use schemars::JsonSchema;
use serde::Serialize;

use crate::msg::{schema, PoseMsg, PosesMsg, POSES_SCHEMA, POSE_SCHEMA};
use crate::sink::RecordFile;
use crate::swarm::{SetpointBatch, SwarmSetpointMsg, SwarmStateMsg};
use crate::{
    timing_topic, FaultEvent, JitterMsg, MissMsg, RecordError, RunInfo, Summary, TargetMsg,
    TimingMsg, FAULT_TOPIC, JITTER_TOPIC, MISS_TOPIC, POSES_TOPIC, RUN_TOPIC, SUMMARY_TOPIC,
    SWARM_SETPOINT_TOPIC, SWARM_STATE_TOPIC, TARGET_POSE_TOPIC, TARGET_TOPIC,
};

/// Target size of a chunk before compression, bytes. A chunk also ends at every
/// [`Recorder::flush_due`] that finds [`FLUSH_EVERY_NS`] passed.
pub const CHUNK_SIZE: u64 = 256 * 1024;
/// The longest sim or wall time, ns, whose messages may sit in an unfinished chunk: a SIGKILLed
/// recorder loses at most about this much.
pub const FLUSH_EVERY_NS: u64 = 1_000_000_000;
/// How often the poses are published, in plant ticks (10 Hz at 100 Hz).
const POSES_EVERY: u64 = 10;

type Writer = mcap::Writer<RecordFile>;

/// Adds the channel `topic` of messages `T`, with `T`'s derived schema (added once per type:
/// the MCAP writer reuses a schema it has seen).
fn channel<T: JsonSchema>(w: &mut Writer, topic: &str) -> Result<u16, mcap::McapError> {
    let (name, data) = schema::<T>();
    let id = w.add_schema(&name, "jsonschema", &data)?;
    w.add_channel(id, topic, "json", &BTreeMap::new())
}

/// Adds the channel `topic` with one of Foxglove's official schemas, `name` and its text.
fn foxglove_channel(
    w: &mut Writer,
    topic: &str,
    name: &str,
    text: &str,
) -> Result<u16, mcap::McapError> {
    let id = w.add_schema(name, "jsonschema", text.as_bytes())?;
    w.add_channel(id, topic, "json", &BTreeMap::new())
}

/// The record's clock. A message's `publish_time` is the sim time of what it reports (the state
/// tick of a state, target, pose or setpoint; the sim time a fault was seen; the end of the run
/// for the summary). Its `log_time` is the sim time the record had reached when it was written:
/// its publish time, or the previous message's log time if that is later (a setpoint can arrive
/// after the states of later ticks). So log times never decrease in file order, and every
/// chunk's time range starts where the previous one ended.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LogClock {
    last_ns: u64,
}

impl LogClock {
    /// The log time of a message published at sim time `publish_ns`, written now.
    pub fn log_time(&mut self, publish_ns: u64) -> u64 {
        self.last_ns = self.last_ns.max(publish_ns);
        self.last_ns
    }
}

/// The channels of a record of `n` UAVs.
struct Channels {
    state: u16,
    setpoint: u16,
    target: u16,
    summary: u16,
    /// Per UAV: the MPC and inner-loop timing channels, and the misses last written to them.
    timing: Vec<[(u16, u64); 2]>,
    jitter: u16,
    run: u16,
    poses: u16,
    target_pose: u16,
    fault: u16,
    miss: u16,
}

impl Channels {
    fn add(w: &mut Writer, n: usize) -> Result<Self, mcap::McapError> {
        let state = channel::<SwarmStateMsg>(w, SWARM_STATE_TOPIC)?;
        let setpoint = channel::<SwarmSetpointMsg>(w, SWARM_SETPOINT_TOPIC)?;
        let target = channel::<TargetMsg>(w, TARGET_TOPIC)?;
        let summary = channel::<Summary>(w, SUMMARY_TOPIC)?;
        let mut timing = Vec::with_capacity(n);
        for i in 0..n {
            timing.push([
                (channel::<TimingMsg>(w, &timing_topic(Loop::Mpc, i))?, 0),
                (channel::<TimingMsg>(w, &timing_topic(Loop::Inner, i))?, 0),
            ]);
        }
        Ok(Self {
            state,
            setpoint,
            target,
            summary,
            timing,
            jitter: channel::<JitterMsg>(w, JITTER_TOPIC)?,
            run: channel::<RunInfo>(w, RUN_TOPIC)?,
            poses: foxglove_channel(w, POSES_TOPIC, "foxglove.PosesInFrame", POSES_SCHEMA)?,
            target_pose: foxglove_channel(
                w,
                TARGET_POSE_TOPIC,
                "foxglove.PoseInFrame",
                POSE_SCHEMA,
            )?,
            fault: channel::<FaultEvent>(w, FAULT_TOPIC)?,
            miss: channel::<MissMsg>(w, MISS_TOPIC)?,
        })
    }
}

/// Writes the record.
pub struct Recorder {
    path: PathBuf,
    w: Writer,
    ch: Channels,
    /// The UAVs recorded.
    n: usize,
    /// The `/swarm/state` message, refilled every tick in the same room.
    states: SwarmStateMsg,
    /// The setpoints received since the last `/swarm/setpoint` message.
    setpoints: SetpointBatch,
    /// The JSON of the message being written.
    buf: Vec<u8>,
    seq: u32,
    clock: LogClock,
    /// Messages written since the last flush.
    dirty: bool,
    /// Sim and wall (CLOCK_MONOTONIC) time of the last flush, ns.
    flushed_sim_ns: u64,
    flushed_wall_ns: u64,
}

impl Recorder {
    /// Creates the file (and its directory), writes the header, the schemas, the channels and
    /// the `/run` message, and flushes them, so that they are on disk before any data.
    pub fn create(path: &Path, info: &RunInfo) -> Result<Self, RecordError> {
        let io = |source| RecordError::Io {
            path: path.into(),
            source,
        };
        let mc = |source| RecordError::Mcap {
            path: path.into(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let file = File::create(path).map_err(io)?;
        // Without seeking, the writer builds each chunk in memory and writes it whole: no
        // placeholder chunk header is ever on file.
        // zstd level 1: at N = 1000 it costs the recorder about half the CPU of the default
        // level 3, and its records are no larger (`encircle-bench record`).
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            .chunk_size(Some(CHUNK_SIZE))
            .disable_seeking(true)
            .profile("")
            .create(RecordFile::new(file))
            .map_err(mc)?;
        let ch = Channels::add(&mut w, info.n).map_err(mc)?;
        let json = serde_json::to_vec(info).expect("plain struct serialises");
        let header = mcap::records::MessageHeader {
            channel_id: ch.run,
            sequence: 0,
            log_time: 0,
            publish_time: 0,
        };
        w.write_to_known_channel(&header, &json).map_err(mc)?;
        w.flush().map_err(mc)?;
        Ok(Self {
            path: path.into(),
            w,
            ch,
            n: info.n,
            states: SwarmStateMsg::with_capacity(info.n),
            setpoints: SetpointBatch::new(info.n),
            // A /swarm/setpoint message of 1000 UAVs is about 150 kB of JSON.
            buf: Vec::with_capacity(1024 + 256 * info.n),
            seq: 0,
            clock: LogClock::default(),
            dirty: false,
            flushed_sim_ns: 0,
            flushed_wall_ns: encircle_runtime::clock::monotonic_ns(),
        })
    }

    /// Writes `msg` on `channel`, published at sim time `publish_ns` ([`LogClock`]).
    fn write<T: Serialize>(
        &mut self,
        channel: u16,
        publish_ns: u64,
        msg: &T,
    ) -> Result<(), RecordError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, msg).expect("plain structs serialise");
        self.seq = self.seq.wrapping_add(1);
        self.dirty = true;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.seq,
            log_time: self.clock.log_time(publish_ns),
            publish_time: publish_ns,
        };
        self.w
            .write_to_known_channel(&header, &self.buf)
            .map_err(|source| RecordError::Mcap {
                path: self.path.clone(),
                source,
            })
    }

    /// Records one state sample: first the setpoints received since the previous one (as one
    /// `/swarm/setpoint`), then `/swarm/state` with every UAV, and `/target`; every
    /// `POSES_EVERY` ticks and at the end, the Foxglove poses too (without the UAVs, or the
    /// target, whose pose is not finite: Foxglove's schemas allow numbers only).
    pub fn state(&mut self, s: &SwarmState) -> Result<(), RecordError> {
        self.write_setpoints()?;
        // Taken out for the write and put back: the room is kept, nothing is allocated.
        let mut msg = std::mem::take(&mut self.states);
        msg.fill(s, self.n);
        let written = self.write(self.ch.state, s.t_ns, &msg);
        self.states = msg;
        written?;
        self.write(self.ch.target, s.t_ns, &TargetMsg::of(s))?;
        if s.tick.is_multiple_of(POSES_EVERY) || s.is_end() {
            self.write(self.ch.poses, s.t_ns, &PosesMsg::of(s))?;
            if let Some(pose) = PoseMsg::target(s) {
                self.write(self.ch.target_pose, s.t_ns, &pose)?;
            }
        }
        Ok(())
    }

    /// Records one setpoint; `tick_ns` is the sim time of its state tick. It is written with
    /// the others received before the next state sample, flush or end.
    pub fn setpoint(
        &mut self,
        sp: &Setpoint,
        tick_ns: u64,
        response_ns: Option<u64>,
        round_trip: Option<(u64, u64)>,
    ) -> Result<(), RecordError> {
        self.setpoints.push(sp, tick_ns, response_ns, round_trip);
        Ok(())
    }

    /// Writes the setpoints received since the last `/swarm/setpoint`, if any, published at the
    /// newest state tick they answer.
    fn write_setpoints(&mut self) -> Result<(), RecordError> {
        if self.setpoints.msg.is_empty() {
            return Ok(());
        }
        let (ch, at) = (self.ch.setpoint, self.setpoints.newest_ns);
        // Taken out for the write and put back: the room is kept, nothing is allocated.
        let batch = std::mem::take(&mut self.setpoints);
        let written = self.write(ch, at, &batch.msg);
        self.setpoints = batch;
        self.setpoints.clear();
        written
    }

    /// Records the cumulative timing of one loop of agent `uav` at sim time `t_ns`.
    pub fn timing(
        &mut self,
        lp: Loop,
        uav: usize,
        t_ns: u64,
        stats: &LoopStats,
    ) -> Result<(), RecordError> {
        let k = if lp == Loop::Mpc { 0 } else { 1 };
        let Some(&(ch, last)) = self.ch.timing.get(uav).map(|c| &c[k]) else {
            return Ok(());
        };
        self.ch.timing[uav][k].1 = stats.misses;
        self.write(ch, t_ns, &TimingMsg::of(t_ns, stats, last))
    }

    /// Records the plant's lateness at one tick.
    pub fn jitter(
        &mut self,
        t_ns: u64,
        tick: u64,
        lateness_ns: u64,
        overrun: bool,
    ) -> Result<(), RecordError> {
        let msg = JitterMsg {
            t: t_ns as f64 * 1e-9,
            tick,
            lateness_ns,
            overrun,
        };
        self.write(self.ch.jitter, t_ns, &msg)
    }

    /// Records the `/summary`, published at sim time `t_ns` (the end of the run).
    pub fn summary(&mut self, s: &Summary, t_ns: u64) -> Result<(), RecordError> {
        self.write_setpoints()?;
        self.write(self.ch.summary, t_ns, s)
    }

    /// Records one `/fault` message, seen at sim time `t_ns`.
    pub fn fault(&mut self, e: &FaultEvent, t_ns: u64) -> Result<(), RecordError> {
        self.write(self.ch.fault, t_ns, e)
    }

    /// Records a deadline miss and its causes, decided at sim time `t_ns`.
    pub fn miss(&mut self, m: &MissMsg, t_ns: u64) -> Result<(), RecordError> {
        self.write(self.ch.miss, t_ns, m)
    }

    /// Ends the current chunk and hands everything written so far to the file, followed by the
    /// trailer that makes it a complete MCAP file, so that a SIGKILL of the recorder loses
    /// nothing before this point and leaves a file every reader opens.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.write_setpoints()?;
        self.w.flush().map_err(|source| RecordError::Mcap {
            path: self.path.clone(),
            source,
        })?;
        self.dirty = false;
        Ok(())
    }

    /// Flushes ([`Recorder::flush`]) if messages were written and [`FLUSH_EVERY_NS`] of sim time
    /// (`sim_ns`) or of wall time (`wall_ns`, CLOCK_MONOTONIC) passed since the last flush,.
    /// Returns whether it flushed. Call it
    /// after each batch of messages.
    pub fn flush_due(&mut self, sim_ns: u64, wall_ns: u64) -> Result<bool, RecordError> {
        let due = sim_ns.abs_diff(self.flushed_sim_ns) >= FLUSH_EVERY_NS
            || wall_ns.saturating_sub(self.flushed_wall_ns) >= FLUSH_EVERY_NS;
        if !((self.dirty || !self.setpoints.msg.is_empty()) && due) {
            return Ok(false);
        }
        self.flush()?;
        self.flushed_sim_ns = sim_ns;
        self.flushed_wall_ns = wall_ns;
        Ok(true)
    }

    /// Messages written so far (the MCAP sequence number of the newest).
    #[cfg(test)]
    pub fn written(&self) -> u32 {
        self.seq
    }

    /// Writes the summary section (the index) and closes the file, which then ends in its own
    /// footer.
    pub fn finish(mut self) -> Result<(), RecordError> {
        self.write_setpoints()?;
        self.w.finish().map_err(|source| RecordError::Mcap {
            path: self.path.clone(),
            source,
        })?;
        let path = self.path;
        self.w
            .into_inner()
            .close()
            .map_err(|source| RecordError::Io { path, source })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EventClass, EventSource, Reaction, SetpointMsg, StateMsg, UavRef};
    use encircle_runtime::msg::{flags, SetpointKind, NO_SETPOINT, NO_UAV};

    struct TempDir(PathBuf);

    impl TempDir {
        fn new(tag: &str) -> Self {
            let d = std::env::temp_dir().join(format!(
                "encircle-record-{tag}-{}-{}",
                std::process::id(),
                encircle_runtime::clock::monotonic_ns()
            ));
            std::fs::create_dir_all(&d).unwrap();
            Self(d)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn info(n: usize) -> RunInfo {
        RunInfo {
            run_id: "test".into(),
            n,
            r_d: 1.5,
            phi_d: 0.15,
            tick_s: 0.01,
            scenario: String::new(),
        }
    }

    /// Writes `ticks` plant ticks of 3 UAVs (states, a setpoint each, a fault at tick 500),
    /// calling `after` after each tick with the recorder and the tick's sim time.
    fn write_run(rec: &mut Recorder, ticks: u64, mut after: impl FnMut(&mut Recorder, u64)) {
        let mut s = Box::new(SwarmState::default());
        s.n = 3;
        for tick in 0..ticks {
            s.tick = tick;
            s.t_ns = tick * 10_000_000;
            for (i, u) in s.uavs.iter_mut().take(3).enumerate() {
                let a = i as f64 * 2.1 + 0.0015 * tick as f64;
                u.x = 1.5 * a.cos();
                u.y = 1.5 * a.sin();
                u.flags = flags::ACTIVE;
                u.stamp_tick = tick;
            }
            rec.state(&s).unwrap();
            for i in 0..3 {
                let sp = Setpoint {
                    uav: i,
                    kind: SetpointKind::Inner as u32,
                    tick,
                    reply_tick: tick,
                    seq: tick,
                    cmd: [0.1, -0.2],
                    lead: NO_UAV,
                    lag: NO_UAV,
                    ..Default::default()
                };
                rec.setpoint(&sp, s.t_ns, Some(50_000), Some((60_000, 20_000)))
                    .unwrap();
            }
            if tick == 500 {
                let e = FaultEvent::new(
                    5.0,
                    EventClass::Reaction,
                    Reaction::FailsafeEntered,
                    UavRef::One(1),
                    EventSource::Plant,
                );
                rec.fault(&e, s.t_ns).unwrap();
            }
            after(rec, s.t_ns);
        }
    }

    /// The messages a linear read gets before the file ends or breaks off, and whether it broke.
    fn read_linear(bytes: &[u8]) -> (Vec<u32>, bool) {
        let options = enumset::enum_set!(mcap::read::Options::IgnoreEndMagic);
        let Ok(stream) = mcap::MessageStream::new_with_options(bytes, options) else {
            return (Vec::new(), true);
        };
        let mut seqs = Vec::new();
        for m in stream {
            match m {
                Ok(m) => seqs.push(m.sequence),
                Err(_) => return (seqs, true),
            }
        }
        (seqs, false)
    }

    /// The state of tick `tick` and the setpoint of UAV `i` answering it: odd values (NaN,
    /// a stuck stamp, no setpoint yet), an MPC release every 10 ticks, and at tick 15 an inner
    /// setpoint whose held solution changed (a fallback) without a release.
    fn sample(s: &mut SwarmState, tick: u64) {
        (s.n, s.tick, s.t_ns) = (3, tick, tick * 10_000_000);
        s.target.x = 0.1 * tick as f64;
        for (i, u) in s.uavs.iter_mut().take(3).enumerate() {
            let a = i as f64 * 2.1 + 0.0015 * tick as f64;
            (u.x, u.y, u.vx, u.vy) = (1.5 * a.cos(), 1.5 * a.sin(), -a.sin() / 3.0, a.cos() / 7.0);
            u.flags = flags::ACTIVE | (tick % 3) as u32;
            u.stamp_tick = if i == 2 { 4 } else { tick };
            u.setpoint_tick = if tick == 0 { NO_SETPOINT } else { tick - 1 };
            u.setpoint_mpc_tick = tick / 10 * 10;
        }
        s.uavs[1].vy = if tick == 7 { f64::NAN } else { s.uavs[1].vy };
    }

    fn setpoint_of(i: u32, tick: u64) -> Setpoint {
        let mpc = tick.is_multiple_of(10);
        let release = tick / 10 * 10 + u64::from(tick >= 15 && i == 1);
        Setpoint {
            uav: i,
            kind: if mpc {
                SetpointKind::Mpc
            } else {
                SetpointKind::Inner
            } as u32,
            tick,
            reply_tick: tick,
            seq: tick,
            mpc_tick: tick / 10 * 10,
            release_ns: 1_000_000 + tick * 9_999_937,
            finish_ns: 1_000_000 + tick * 9_999_937 + 4321,
            publish_ns: 1_000_000 + tick * 9_999_937 + 5432,
            solve_ns: if mpc { 80_000 + tick } else { 0 },
            cmd: [(tick as f64).sqrt(), -1.0 / (1.0 + tick as f64)],
            v: [release as f64 / 3.0, f64::NAN],
            phi_di: 0.15 + release as f64 * 1e-7,
            input: [1.5, -0.1 * release as f64, 2.0, 2.1],
            lead: if i == 0 { NO_UAV } else { i - 1 },
            lag: (i + 1) % 3,
            status: u32::from(!release.is_multiple_of(10)),
            iterations: 6,
            ..Default::default()
        }
    }

    #[test]
    fn the_swarm_channels_read_back_bit_for_bit() {
        let dir = TempDir::new("columns");
        let path = dir.0.join("run.mcap");
        let mut rec = Recorder::create(&path, &info(3)).unwrap();
        let mut s = Box::new(SwarmState::default());
        let (mut states, mut setpoints) = (Vec::new(), vec![Vec::new(); 3]);
        for tick in 0..40 {
            sample(&mut s, tick);
            rec.state(&s).unwrap();
            states.push(
                (0..3)
                    .map(|i| StateMsg::of(&s, &s.uavs[i]))
                    .collect::<Vec<_>>(),
            );
            for i in [2, 0, 1, 7] {
                let sp = setpoint_of(i, tick);
                let rt = (i != 2).then_some((60_000 + tick, 20_000));
                rec.setpoint(&sp, s.t_ns, Some(50_000 + tick), rt).unwrap();
                if let Some(v) = setpoints.get_mut(i as usize) {
                    v.push(SetpointMsg::of(&sp, s.t_ns, Some(50_000 + tick), rt));
                }
            }
            rec.flush_due(s.t_ns, 0).unwrap();
        }
        rec.finish().unwrap();
        let json = |v: &[StateMsg]| serde_json::to_string(v).unwrap();
        let back = crate::Record::read(&path).unwrap();
        for i in 0..3 {
            let want: Vec<StateMsg> = states.iter().map(|t| t[i].clone()).collect();
            assert_eq!(json(&back.states[i]), json(&want), "UAV {i}");
            let sp = |v: &[SetpointMsg]| serde_json::to_string(v).unwrap();
            assert_eq!(sp(&back.setpoints[i]), sp(&setpoints[i]), "UAV {i}");
        }
        assert_eq!(
            back.setpoints.len(),
            3,
            "UAV 7 of a 3-UAV record is not recorded"
        );
        // One message per tick on each channel; the solutions only when they change.
        let bytes = std::fs::read(&path).unwrap();
        let msgs: Vec<_> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        let on = |t: &str| msgs.iter().filter(|m| m.channel.topic == t).count();
        assert_eq!((on(SWARM_STATE_TOPIC), on(SWARM_SETPOINT_TOPIC)), (40, 40));
        let held: usize = msgs
            .iter()
            .filter(|m| m.channel.topic == SWARM_SETPOINT_TOPIC)
            .map(|m| serde_json::from_slice::<SwarmSetpointMsg>(&m.data).unwrap())
            .map(|m| m.held.at.len())
            .sum();
        // 3 UAVs × 4 releases, and UAV 1's solution changing at tick 15.
        assert_eq!(held, 13);
    }

    #[test]
    fn a_killed_recorder_leaves_every_flushed_chunk_readable() {
        let dir = TempDir::new("kill");
        let path = dir.0.join("run.mcap");
        let mut rec = Recorder::create(&path, &info(3)).unwrap();
        let mut flushes = Vec::new();
        // 10.5 s of sim time; a flush at least every simulated second.
        write_run(&mut rec, 1050, |rec, t_ns| {
            if rec
                .flush_due(t_ns, encircle_runtime::clock::monotonic_ns())
                .unwrap()
            {
                flushes.push((t_ns, rec.written()));
            }
        });
        assert!(flushes.len() >= 10, "{flushes:?}");
        for w in flushes.windows(2) {
            assert!(
                w[1].0 - w[0].0 <= FLUSH_EVERY_NS + 10_000_000,
                "{flushes:?}"
            );
        }
        let (flushed_ns, flushed_seq) = *flushes.last().unwrap();
        assert!(rec.written() > flushed_seq, "messages after the last flush");
        // SIGKILL: no destructor runs, whatever the writer still buffers is lost.
        std::mem::forget(rec);

        let bytes = std::fs::read(&path).unwrap();
        let (seqs, broke) = read_linear(&bytes);
        assert!(!broke, "the file ends at a record boundary");
        // A complete MCAP file: a strict reader (end magic and footer required) reads it all.
        let strict: Vec<_> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(strict.len(), seqs.len());
        assert!(bytes.ends_with(&crate::sink::TRAILER));
        // Every message up to the last flush, in order, none missing (/run is message 0).
        assert!(
            seqs.len() as u32 > flushed_seq,
            "read {} messages, {} written by the flush at {} s",
            seqs.len(),
            flushed_seq + 1,
            flushed_ns as f64 / 1e9
        );
        assert!(seqs.iter().enumerate().all(|(k, &q)| q == k as u32));
        // The fault of tick 500 is among them, and reads back.
        let options = enumset::enum_set!(mcap::read::Options::IgnoreEndMagic);
        let fault = mcap::MessageStream::new_with_options(&bytes, options)
            .unwrap()
            .map_while(Result::ok)
            .find(|m| m.channel.topic == FAULT_TOPIC)
            .expect("the /fault message");
        let e: FaultEvent = serde_json::from_slice(&fault.data).unwrap();
        assert_eq!(
            (e.kind.as_ref(), e.uav),
            ("failsafe_entered", UavRef::One(1))
        );
        // The records of the chunks: all whole.
        let chunks = mcap::read::LinearReader::new_with_options(&bytes, options)
            .unwrap()
            .map_while(Result::ok)
            .filter(|r| matches!(r, mcap::records::Record::Chunk { .. }))
            .count();
        assert!(chunks >= flushes.len(), "{chunks} chunks");
    }

    #[test]
    fn log_times_never_decrease_and_publish_times_keep_the_tick() {
        let mut clock = LogClock::default();
        let log: Vec<u64> = [0, 10, 30, 20, 30, 40].map(|t| clock.log_time(t)).into();
        assert_eq!(log, [0, 10, 30, 30, 30, 40]);

        let dir = TempDir::new("order");
        let path = dir.0.join("run.mcap");
        let mut rec = Recorder::create(&path, &info(3)).unwrap();
        // A setpoint of tick 3 that arrives after the state of tick 5, as in a lockstep run
        // whose recorder is behind.
        let mut s = Box::new(SwarmState::default());
        (s.n, s.tick, s.t_ns) = (3, 5, 50_000_000);
        rec.state(&s).unwrap();
        let sp = Setpoint {
            uav: 1,
            tick: 3,
            ..Default::default()
        };
        rec.setpoint(&sp, 30_000_000, None, None).unwrap();
        rec.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let msgs: Vec<_> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert!(msgs.windows(2).all(|w| w[0].log_time <= w[1].log_time));
        let sp = msgs
            .iter()
            .find(|m| m.channel.topic == SWARM_SETPOINT_TOPIC);
        let sp = sp.unwrap();
        assert_eq!((sp.log_time, sp.publish_time), (50_000_000, 30_000_000));
        // A finished file has its index, and no trailer after its own footer.
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        assert!(!summary.chunk_indexes.is_empty());
        assert!(!bytes[..bytes.len() - 8].ends_with(&crate::sink::TRAILER[..42]));
    }

    #[test]
    fn a_record_cut_anywhere_reads_up_to_its_last_complete_chunk() {
        let dir = TempDir::new("cut");
        let path = dir.0.join("run.mcap");
        let mut rec = Recorder::create(&path, &info(3)).unwrap();
        write_run(&mut rec, 600, |rec, t_ns| {
            rec.flush_due(t_ns, 0).unwrap();
        });
        rec.summary(&Summary::default(), 6_000_000_000).unwrap();
        rec.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let (all, broke) = read_linear(&bytes);
        assert!(!broke);
        let summary = mcap::Summary::read(&bytes)
            .unwrap()
            .expect("a summary section");
        let chunks: Vec<(u64, usize)> = summary
            .chunk_indexes
            .iter()
            .map(|c| {
                let n = summary.stream_chunk(&bytes, c).unwrap().count();
                (c.chunk_start_offset + c.chunk_length, n)
            })
            .collect();
        assert!(chunks.len() >= 6, "{} chunks", chunks.len());
        assert_eq!(chunks.iter().map(|c| c.1).sum::<usize>(), all.len());
        // Cut at, around and between the chunk ends, and at arbitrary offsets.
        let mut cuts: Vec<u64> = chunks
            .iter()
            .flat_map(|c| [c.0 - 1, c.0, c.0 + 1, c.0 + 100])
            .collect();
        cuts.extend((1..40).map(|k| bytes.len() as u64 * k / 40));
        for cut in cuts {
            let cut = (cut as usize).min(bytes.len());
            let whole = chunks.iter().filter(|c| c.0 as usize <= cut).count();
            let want: usize = chunks[..whole].iter().map(|c| c.1).sum();
            let (got, _) = read_linear(&bytes[..cut]);
            // Every complete chunk; the streaming reader may also get the first messages of the
            // chunk that was cut, never anything else.
            let most = want + chunks.get(whole).map_or(0, |c| c.1);
            assert!(
                (want..=most).contains(&got.len()),
                "cut at byte {cut} of {}: read {}, complete chunks hold {want}",
                bytes.len(),
                got.len()
            );
            assert!(got.iter().enumerate().all(|(k, &q)| q == k as u32));
        }
    }
}
