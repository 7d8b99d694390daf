//! The run's record (DESIGN §6): one MCAP file, JSON messages, a JSON schema per channel, written
//! in compressed chunks so that a crash of the writer still leaves a file readable up to its last
//! chunk. Only the recorder process writes it, never a plant or agent loop.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use encircle_agents::geometry::polar;
use encircle_runtime::msg::{Setpoint, SwarmState};
use encircle_runtime::timing::{LatencySummary, Loop, LoopStats, TimingSummary};
use serde::{Deserialize, Serialize};

use crate::metrics::UavMetrics;

/// Channel names.
pub fn state_topic(i: usize) -> String {
    format!("/uav/{i}/state")
}
pub fn setpoint_topic(i: usize) -> String {
    format!("/uav/{i}/setpoint")
}
pub fn timing_topic(lp: Loop, i: usize) -> String {
    format!("/timing/{}/{i}", lp.as_str())
}
pub const JITTER_TOPIC: &str = "/plant/jitter";
pub const TARGET_TOPIC: &str = "/target";
pub const RUN_TOPIC: &str = "/run";
/// Foxglove's 3D panel shows `foxglove.PosesInFrame` without set-up.
pub const POSES_TOPIC: &str = "/swarm/poses";
pub const TARGET_POSE_TOPIC: &str = "/target/pose";
/// How often the poses are published, in plant ticks (10 Hz at 100 Hz).
const POSES_EVERY: u64 = 10;
pub const SUMMARY_TOPIC: &str = "/summary";

const STATE_SCHEMA: &str = r#"{"type":"object","title":"encircle.UavState","properties":{
"t":{"type":"number","description":"sim time, s"},"x":{"type":"number"},"y":{"type":"number"},
"vx":{"type":"number"},"vy":{"type":"number"},"r":{"type":"number","description":"distance to the target, m"},
"phi":{"type":"number","description":"angle about the target, rad"},"phidot":{"type":"number","description":"angular speed, rad/s"},
"flags":{"type":"integer"},"tick":{"type":"integer"}}}"#;
const SETPOINT_SCHEMA: &str = r#"{"type":"object","title":"encircle.Setpoint","properties":{
"t":{"type":"number"},"tick":{"type":"integer"},"seq":{"type":"integer"},"kind":{"type":"string"},
"mpc_tick":{"type":"integer"},"release_ns":{"type":"integer"},"finish_ns":{"type":"integer"},
"publish_ns":{"type":"integer"},"solve_ns":{"type":"integer"},"response_ns":{"type":["integer","null"]},
"status":{"type":"integer"},"iterations":{"type":"integer"},"cmd":{"type":"array","items":{"type":"number"},"description":"Xd, Yd (Qball-X4) or omega, a (unicycle)"},"xd":{"type":"number"},"yd":{"type":"number"},
"v1":{"type":"number"},"v2":{"type":"number"},"phi_di":{"type":"number"}}}"#;
const TARGET_SCHEMA: &str = r#"{"type":"object","title":"encircle.Target","properties":{
"t":{"type":"number"},"x":{"type":"number"},"y":{"type":"number"},"vx":{"type":"number"},"vy":{"type":"number"}}}"#;
const TIMING_SCHEMA: &str = r#"{"type":"object","title":"encircle.Timing","description":"one loop of one agent, once per simulated second, cumulative",
"properties":{"t":{"type":"number"},"releases":{"type":"integer"},"responses":{"type":"integer"},"misses":{"type":"integer"},
"new_misses":{"type":"integer","description":"misses since the previous message"},"response_p50_ns":{"type":"integer"},
"response_p99_ns":{"type":"integer"},"response_max_ns":{"type":"integer"}}}"#;
const JITTER_SCHEMA: &str = r#"{"type":"object","title":"encircle.PlantJitter","properties":{
"t":{"type":"number"},"tick":{"type":"integer"},"lateness_ns":{"type":"integer","description":"wake time minus ideal tick time"},"overrun":{"type":"boolean"}}}"#;
const RUN_SCHEMA: &str = r#"{"type":"object","title":"encircle.Run","properties":{"run_id":{"type":"string"},
"n":{"type":"integer"},"r_d":{"type":"number"},"phi_d":{"type":"number"},"tick_s":{"type":"number"},"scenario":{"type":"string","description":"the resolved scenario, TOML"}}}"#;
const POSES_SCHEMA: &str = r#"{"title":"foxglove.PosesInFrame","type":"object","properties":{
"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},
"frame_id":{"type":"string"},
"poses":{"type":"array","items":{"type":"object","properties":{
"position":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},
"orientation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}}}}}"#;
const POSE_SCHEMA: &str = r#"{"title":"foxglove.PoseInFrame","type":"object","properties":{
"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},
"frame_id":{"type":"string"},
"pose":{"type":"object","properties":{
"position":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},
"orientation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}}}}"#;
const SUMMARY_SCHEMA: &str = r#"{"type":"object","title":"encircle.Summary"}"#;

/// One `/uav/<i>/state` message.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StateMsg {
    pub t: f64,
    pub tick: u64,
    pub x: f64,
    pub y: f64,
    pub vx: f64,
    pub vy: f64,
    pub r: f64,
    pub phi: f64,
    pub phidot: f64,
    pub flags: u32,
}

#[derive(Serialize)]
struct SetpointMsg {
    t: f64,
    tick: u64,
    seq: u64,
    kind: &'static str,
    mpc_tick: u64,
    release_ns: u64,
    finish_ns: u64,
    publish_ns: u64,
    solve_ns: u64,
    response_ns: Option<u64>,
    status: u32,
    iterations: u32,
    /// The command: `Xd, Yd` for the Qball-X4, `ω, a` for the unicycle.
    cmd: [f64; 2],
    xd: f64,
    yd: f64,
    v1: f64,
    v2: f64,
    phi_di: f64,
}

#[derive(Serialize)]
struct TimingMsg {
    t: f64,
    releases: u64,
    responses: u64,
    misses: u64,
    new_misses: u64,
    response_p50_ns: u64,
    response_p99_ns: u64,
    response_max_ns: u64,
}

#[derive(Serialize)]
struct JitterMsg {
    t: f64,
    tick: u64,
    lateness_ns: u64,
    overrun: bool,
}

#[derive(Serialize)]
struct TargetMsg {
    t: f64,
    x: f64,
    y: f64,
    vx: f64,
    vy: f64,
}

/// The `/run` message: what a reader needs to interpret the record alone.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct RunInfo {
    pub run_id: String,
    pub n: usize,
    pub r_d: f64,
    pub phi_d: f64,
    pub tick_s: f64,
    pub scenario: String,
}

impl RunInfo {
    pub fn of(run_id: &str, s: &encircle_runtime::scenario::Scenario) -> Self {
        Self {
            run_id: run_id.into(),
            n: s.swarm.n,
            r_d: s.swarm.r_d,
            phi_d: s.swarm.phi_d,
            tick_s: s.tick_s(),
            scenario: encircle_runtime::scenario::ScenarioSource::resolved_toml(s),
        }
    }
}

#[derive(Serialize)]
struct Stamp {
    sec: u64,
    nsec: u64,
}

#[derive(Serialize)]
struct Vec3 {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Serialize)]
struct Quat {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Serialize)]
struct Pose {
    position: Vec3,
    orientation: Quat,
}

impl Pose {
    /// A pose in the plane, heading `theta` about z.
    fn planar(x: f64, y: f64, theta: f64) -> Self {
        let h = theta / 2.0;
        Self {
            position: Vec3 { x, y, z: 0.0 },
            orientation: Quat {
                x: 0.0,
                y: 0.0,
                z: h.sin(),
                w: h.cos(),
            },
        }
    }
}

#[derive(Serialize)]
struct PosesMsg {
    timestamp: Stamp,
    frame_id: &'static str,
    poses: Vec<Pose>,
}

#[derive(Serialize)]
struct PoseMsg {
    timestamp: Stamp,
    frame_id: &'static str,
    pose: Pose,
}

/// The `/summary` message: what `encircle run` prints at the end.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Summary {
    pub run_id: String,
    pub scenario: String,
    pub mode: String,
    pub n: usize,
    /// The recorder saw the plant's last sample.
    pub complete: bool,
    pub ticks: u64,
    pub sim_time_s: f64,
    /// Wall time from the first to the last state sample, s.
    pub wall_time_s: f64,
    pub uavs: Vec<UavMetrics>,
    /// When every angle-sorted gap has settled, s.
    pub gaps_settle_s: Option<f64>,
    /// LMPC solve time over all releases of all agents, ns.
    pub solve_time: LatencySummary,
    /// State publish → setpoint publish, per loop, ns.
    pub response_time_inner: LatencySummary,
    pub response_time_mpc: LatencySummary,
    /// MPC releases whose solver status was not usable (the agent fell back).
    pub solver_fallbacks: u64,
    /// State samples the recorder did not see (realtime mode drops the oldest for a slow reader).
    pub lost_state_samples: u64,
    /// UAV-ticks spent in failsafe.
    pub failsafe_ticks: u64,
    /// Times the state did not arrive within 5 plant periods during the run.
    pub plant_silences: u64,
    /// The deadline monitor's figures.
    pub timing: TimingSummary,
    /// How the run broke the checked timing contract; empty when it held.
    pub violations: Vec<String>,
}

/// Why the record could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The MCAP writer or reader failed (for a reader: not an MCAP file, or damaged).
    #[error("{path}: {source}")]
    Mcap {
        path: PathBuf,
        source: mcap::McapError,
    },
}

/// Writes the record.
pub struct Recorder {
    path: PathBuf,
    w: mcap::Writer<BufWriter<File>>,
    state_ch: Vec<u16>,
    setpoint_ch: Vec<u16>,
    target_ch: u16,
    summary_ch: u16,
    /// Per UAV: the MPC and inner-loop timing channels, and the misses last written to them.
    timing_ch: Vec<[(u16, u64); 2]>,
    jitter_ch: u16,
    poses_ch: u16,
    target_pose_ch: u16,
    buf: Vec<u8>,
    seq: u32,
}

impl Recorder {
    pub fn create(path: &Path, info: &RunInfo) -> Result<Self, RecordError> {
        let n = info.n;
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
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(256 * 1024))
            .profile("")
            .create(BufWriter::new(file))
            .map_err(mc)?;
        let meta = BTreeMap::new();
        let s_state = w
            .add_schema("encircle.UavState", "jsonschema", STATE_SCHEMA.as_bytes())
            .map_err(mc)?;
        let s_sp = w
            .add_schema(
                "encircle.Setpoint",
                "jsonschema",
                SETPOINT_SCHEMA.as_bytes(),
            )
            .map_err(mc)?;
        let s_tg = w
            .add_schema("encircle.Target", "jsonschema", TARGET_SCHEMA.as_bytes())
            .map_err(mc)?;
        let s_sum = w
            .add_schema("encircle.Summary", "jsonschema", SUMMARY_SCHEMA.as_bytes())
            .map_err(mc)?;
        let s_timing = w
            .add_schema("encircle.Timing", "jsonschema", TIMING_SCHEMA.as_bytes())
            .map_err(mc)?;
        let s_jitter = w
            .add_schema(
                "encircle.PlantJitter",
                "jsonschema",
                JITTER_SCHEMA.as_bytes(),
            )
            .map_err(mc)?;
        let mut state_ch = Vec::with_capacity(n);
        let mut setpoint_ch = Vec::with_capacity(n);
        for i in 0..n {
            state_ch.push(
                w.add_channel(s_state, &state_topic(i), "json", &meta)
                    .map_err(mc)?,
            );
            setpoint_ch.push(
                w.add_channel(s_sp, &setpoint_topic(i), "json", &meta)
                    .map_err(mc)?,
            );
        }
        let target_ch = w
            .add_channel(s_tg, TARGET_TOPIC, "json", &meta)
            .map_err(mc)?;
        let summary_ch = w
            .add_channel(s_sum, SUMMARY_TOPIC, "json", &meta)
            .map_err(mc)?;
        let mut timing_ch = Vec::with_capacity(n);
        for i in 0..n {
            timing_ch.push([
                (
                    w.add_channel(s_timing, &timing_topic(Loop::Mpc, i), "json", &meta)
                        .map_err(mc)?,
                    0,
                ),
                (
                    w.add_channel(s_timing, &timing_topic(Loop::Inner, i), "json", &meta)
                        .map_err(mc)?,
                    0,
                ),
            ]);
        }
        let jitter_ch = w
            .add_channel(s_jitter, JITTER_TOPIC, "json", &meta)
            .map_err(mc)?;
        let s_run = w
            .add_schema("encircle.Run", "jsonschema", RUN_SCHEMA.as_bytes())
            .map_err(mc)?;
        let s_poses = w
            .add_schema(
                "foxglove.PosesInFrame",
                "jsonschema",
                POSES_SCHEMA.as_bytes(),
            )
            .map_err(mc)?;
        let s_pose = w
            .add_schema("foxglove.PoseInFrame", "jsonschema", POSE_SCHEMA.as_bytes())
            .map_err(mc)?;
        let run_ch = w.add_channel(s_run, RUN_TOPIC, "json", &meta).map_err(mc)?;
        let poses_ch = w
            .add_channel(s_poses, POSES_TOPIC, "json", &meta)
            .map_err(mc)?;
        let target_pose_ch = w
            .add_channel(s_pose, TARGET_POSE_TOPIC, "json", &meta)
            .map_err(mc)?;
        let json = serde_json::to_vec(info).expect("plain struct serialises");
        let header = mcap::records::MessageHeader {
            channel_id: run_ch,
            sequence: 0,
            log_time: 0,
            publish_time: 0,
        };
        w.write_to_known_channel(&header, &json).map_err(mc)?;
        Ok(Self {
            poses_ch,
            target_pose_ch,
            path: path.into(),
            w,
            state_ch,
            setpoint_ch,
            target_ch,
            summary_ch,
            timing_ch,
            jitter_ch,
            buf: Vec::with_capacity(1024),
            seq: 0,
        })
    }

    fn write<T: Serialize>(
        &mut self,
        channel: u16,
        log_ns: u64,
        publish_ns: u64,
        msg: &T,
    ) -> Result<(), RecordError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, msg).expect("plain structs serialise");
        self.seq = self.seq.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.seq,
            log_time: log_ns,
            publish_time: publish_ns,
        };
        self.w
            .write_to_known_channel(&header, &self.buf)
            .map_err(|source| RecordError::Mcap {
                path: self.path.clone(),
                source,
            })
    }

    /// Records one state sample: `/uav/<i>/state` for every UAV, and `/target`.
    pub fn state(&mut self, s: &SwarmState) -> Result<(), RecordError> {
        let t = s.t_ns as f64 * 1e-9;
        let tg = s.target;
        for (i, u) in s.active().iter().enumerate().take(self.state_ch.len()) {
            let p = polar(u.x - tg.x, u.y - tg.y, u.vx - tg.vx, u.vy - tg.vy);
            let msg = StateMsg {
                t,
                tick: s.tick,
                x: u.x,
                y: u.y,
                vx: u.vx,
                vy: u.vy,
                r: p.r,
                phi: p.phi,
                phidot: p.phidot,
                flags: u.flags,
            };
            self.write(self.state_ch[i], s.t_ns, s.publish_ns, &msg)?;
        }
        let msg = TargetMsg {
            t,
            x: tg.x,
            y: tg.y,
            vx: tg.vx,
            vy: tg.vy,
        };
        self.write(self.target_ch, s.t_ns, s.publish_ns, &msg)?;
        if s.tick % POSES_EVERY == 0 || s.is_end() {
            let stamp = || Stamp {
                sec: s.t_ns / 1_000_000_000,
                nsec: s.t_ns % 1_000_000_000,
            };
            let poses = s
                .active()
                .iter()
                .map(|u| Pose::planar(u.x, u.y, u.vy.atan2(u.vx)))
                .collect();
            self.write(
                self.poses_ch,
                s.t_ns,
                s.publish_ns,
                &PosesMsg {
                    timestamp: stamp(),
                    frame_id: "world",
                    poses,
                },
            )?;
            let pose = PoseMsg {
                timestamp: stamp(),
                frame_id: "world",
                pose: Pose::planar(tg.x, tg.y, 0.0),
            };
            self.write(self.target_pose_ch, s.t_ns, s.publish_ns, &pose)?;
        }
        Ok(())
    }

    /// Records one setpoint; `tick_ns` is the sim time of its state tick.
    pub fn setpoint(
        &mut self,
        sp: &Setpoint,
        tick_ns: u64,
        response_ns: Option<u64>,
    ) -> Result<(), RecordError> {
        let Some(&ch) = self.setpoint_ch.get(sp.uav as usize) else {
            return Ok(());
        };
        let msg = SetpointMsg {
            t: tick_ns as f64 * 1e-9,
            tick: sp.tick,
            seq: sp.seq,
            kind: if sp.is_mpc() { "mpc" } else { "inner" },
            mpc_tick: sp.mpc_tick,
            release_ns: sp.release_ns,
            finish_ns: sp.finish_ns,
            publish_ns: sp.publish_ns,
            solve_ns: sp.solve_ns,
            response_ns,
            status: sp.status,
            iterations: sp.iterations,
            cmd: sp.cmd,
            xd: sp.cmd[0],
            yd: sp.cmd[1],
            v1: sp.v[0],
            v2: sp.v[1],
            phi_di: sp.phi_di,
        };
        self.write(ch, tick_ns, sp.publish_ns, &msg)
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
        let Some(&(ch, last)) = self.timing_ch.get(uav).map(|c| &c[k]) else {
            return Ok(());
        };
        let r = stats.response.summary();
        let msg = TimingMsg {
            t: t_ns as f64 * 1e-9,
            releases: stats.releases,
            responses: stats.responses,
            misses: stats.misses,
            new_misses: stats.misses - last,
            response_p50_ns: r.p50_ns,
            response_p99_ns: r.p99_ns,
            response_max_ns: r.max_ns,
        };
        self.timing_ch[uav][k].1 = stats.misses;
        self.write(ch, t_ns, t_ns, &msg)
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
        self.write(self.jitter_ch, t_ns, t_ns, &msg)
    }

    pub fn summary(&mut self, s: &Summary, log_ns: u64) -> Result<(), RecordError> {
        self.write(self.summary_ch, log_ns, log_ns, s)
    }

    /// Writes the summary section and closes the file.
    pub fn finish(mut self) -> Result<(), RecordError> {
        self.w.finish().map_err(|source| RecordError::Mcap {
            path: self.path.clone(),
            source,
        })?;
        Ok(())
    }
}

/// Reads the `/summary` of a record.
pub fn read_summary(path: &Path) -> Result<Option<Summary>, RecordError> {
    let bytes = std::fs::read(path).map_err(|source| RecordError::Io {
        path: path.into(),
        source,
    })?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|source| RecordError::Mcap {
        path: path.into(),
        source,
    })?;
    let mut found = None;
    for msg in stream {
        let msg = msg.map_err(|source| RecordError::Mcap {
            path: path.into(),
            source,
        })?;
        if msg.channel.topic == SUMMARY_TOPIC {
            found = serde_json::from_slice(&msg.data).ok();
        }
    }
    Ok(found)
}
