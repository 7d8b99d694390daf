//! The live view in Foxglove (`--foxglove ADDR`): the record's channels, and a
//! `foxglove.SceneUpdate` of the swarm for the 3D panel, served over the Foxglove WebSocket
//! protocol by Foxglove's SDK (plain `ws://`, no TLS).
//!
//! Nothing here may slow the loop that feeds it. A channel nobody subscribes to costs one atomic
//! load per sample ([`RawChannel::has_sinks`]): no serialisation, no allocation. With a client
//! subscribed, the per-tick channels go out at most every [`TICK_EVERY_NS`] of wall time and the
//! scene every [`SCENE_EVERY_NS`]; the SDK hands each message to a bounded queue per client
//! ([`BACKLOG`] messages) without waiting, and drops the oldest when a slow client lets it fill,
//! so a client never back-pressures the monitor. The server's I/O runs on one tokio worker
//! thread of its own.
//!
//! Times are sim time, as in the record: a message's log time is the record's ([`LogClock`]),
//! and the server publishes the sim time (the protocol's `time` capability), which Foxglove then
//! shows as the current time.

use std::net::SocketAddr;
use std::sync::Arc;

use encircle_record::{
    schema, setpoint_topic, state_topic, timing_topic, FaultEvent, JitterMsg, LogClock, PoseMsg,
    PosesMsg, RunInfo, SetpointMsg, StateMsg, Summary, TargetMsg, TimingMsg, FAULT_TOPIC,
    JITTER_TOPIC, POSES_SCHEMA, POSES_TOPIC, POSE_SCHEMA, RUN_TOPIC, SUMMARY_TOPIC,
    TARGET_POSE_TOPIC, TARGET_TOPIC,
};
use encircle_runtime::msg::{Setpoint, SetpointKind, SwarmState};
use encircle_runtime::scenario::Scenario;
use encircle_runtime::timing::{Loop, LoopStats};
use foxglove::websocket::{Capability, ChannelView, Client, ServerListener};
use foxglove::{Channel, Context, PartialMetadata, RawChannel, Schema, WebSocketServerHandle};
use schemars::JsonSchema;
use serde::Serialize;

mod scene;

use scene::Scene;

/// Where `--foxglove` alone serves: Foxglove's own default.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// The shortest wall time between two sends of the per-tick channels (states, target, jitter,
/// and each UAV's inner-loop setpoints): 100 Hz at most.
const TICK_EVERY_NS: u64 = 10_000_000;
/// The shortest wall time between two sends of the poses and the scene: 30 Hz.
const SCENE_EVERY_NS: u64 = 33_333_333;
/// Messages queued per client before the oldest are dropped (the SDK's default).
const BACKLOG: usize = 1024;
/// How long the end of the run waits for the server to stop.
const STOP_WAIT: std::time::Duration = std::time::Duration::from_millis(500);

/// Why the live view could not start.
#[derive(Debug, thiserror::Error)]
#[error("--foxglove {addr}: {source}")]
pub struct WatchError {
    addr: SocketAddr,
    source: Box<dyn std::error::Error + Send + Sync>,
}

/// A JSON channel with the record's derived schema of `T`.
fn json_channel<T: JsonSchema>(ctx: &Arc<Context>, topic: &str) -> Arc<RawChannel> {
    let (name, data) = schema::<T>();
    raw_channel(ctx, topic, Schema::new(name, "jsonschema", data))
}

/// A JSON channel with one of Foxglove's official JSON schemas, `name` and its text.
fn foxglove_channel(
    ctx: &Arc<Context>,
    topic: &str,
    name: &str,
    text: &'static str,
) -> Arc<RawChannel> {
    raw_channel(ctx, topic, Schema::new(name, "jsonschema", text.as_bytes()))
}

fn raw_channel(ctx: &Arc<Context>, topic: &str, schema: Schema) -> Arc<RawChannel> {
    ctx.channel_builder(topic)
        .message_encoding("json")
        .schema(schema)
        .build_raw()
        .expect("topics are unique and every channel has a schema")
}

/// The live channels, as in the record (`crate::record`'s writer), and the scene.
struct Channels {
    state: Vec<Arc<RawChannel>>,
    setpoint: Vec<Arc<RawChannel>>,
    /// Per UAV, the MPC and inner-loop timing, and the misses last sent on each.
    timing: Vec<[(Arc<RawChannel>, u64); 2]>,
    target: Arc<RawChannel>,
    jitter: Arc<RawChannel>,
    fault: Arc<RawChannel>,
    summary: Arc<RawChannel>,
    poses: Arc<RawChannel>,
    target_pose: Arc<RawChannel>,
    scene: Channel<foxglove::schemas::SceneUpdate>,
}

impl Channels {
    fn new(ctx: &Arc<Context>, n: usize) -> Self {
        let timing = (0..n).map(|i| {
            [Loop::Mpc, Loop::Inner]
                .map(|lp| (json_channel::<TimingMsg>(ctx, &timing_topic(lp, i)), 0))
        });
        Self {
            state: (0..n)
                .map(|i| json_channel::<StateMsg>(ctx, &state_topic(i)))
                .collect(),
            setpoint: (0..n)
                .map(|i| json_channel::<SetpointMsg>(ctx, &setpoint_topic(i)))
                .collect(),
            timing: timing.collect(),
            target: json_channel::<TargetMsg>(ctx, TARGET_TOPIC),
            jitter: json_channel::<JitterMsg>(ctx, JITTER_TOPIC),
            fault: json_channel::<FaultEvent>(ctx, FAULT_TOPIC),
            summary: json_channel::<Summary>(ctx, SUMMARY_TOPIC),
            poses: foxglove_channel(ctx, POSES_TOPIC, "foxglove.PosesInFrame", POSES_SCHEMA),
            target_pose: foxglove_channel(
                ctx,
                TARGET_POSE_TOPIC,
                "foxglove.PoseInFrame",
                POSE_SCHEMA,
            ),
            scene: ctx.channel_builder(scene::SCENE_TOPIC).build(),
        }
    }
}

/// Sends `/run` to each client that subscribes to it: the protocol has no latched messages, and
/// `/run` is written once, at the start.
struct RunOnSubscribe {
    run: Arc<RawChannel>,
    json: Vec<u8>,
}

impl ServerListener for RunOnSubscribe {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        if channel.id() == self.run.id() {
            self.run.log_with_meta_to_sink(
                &self.json,
                PartialMetadata::with_log_time(0),
                client.sink_id(),
            );
        }
    }
}

/// A message's bytes and its log time, shared by every channel.
struct Out {
    buf: Vec<u8>,
    clock: LogClock,
}

impl Out {
    /// Sends `msg()` on `ch` as JSON, published at sim time `publish_ns`, if anyone subscribes
    /// (else `msg` is not even built).
    fn send<T: Serialize>(&mut self, ch: &RawChannel, publish_ns: u64, msg: impl FnOnce() -> T) {
        if !ch.has_sinks() {
            return;
        }
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, &msg()).expect("plain structs serialise");
        let log_time = self.clock.log_time(publish_ns);
        ch.log_with_meta(&self.buf, PartialMetadata::with_log_time(log_time));
    }
}

/// The live view: the server, its channels, and when each was last sent.
pub(crate) struct Watch {
    /// The channels' context: they close when it drops.
    _ctx: Arc<Context>,
    ch: Channels,
    out: Out,
    server: WebSocketServerHandle,
    /// Owns the server's worker thread.
    runtime: tokio::runtime::Runtime,
    scene: Scene,
    tick_ns: u64,
    /// Wall time (CLOCK_MONOTONIC) before which the per-tick channels, the scene, and each
    /// UAV's inner-loop setpoints are not sent again.
    tick_due_ns: u64,
    scene_due_ns: u64,
    setpoint_due_ns: Vec<u64>,
}

impl Watch {
    /// Serves the run of `scenario` at `addr`; fails if the address cannot be bound.
    pub(crate) fn start(
        addr: SocketAddr,
        run_id: &str,
        scenario: &Scenario,
    ) -> Result<Self, WatchError> {
        let err = |source: Box<dyn std::error::Error + Send + Sync>| WatchError { addr, source };
        // One worker: the server's I/O is light, and the host's cores are the loops'.
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("foxglove")
            .enable_all()
            .build()
            .map_err(|e| err(e.into()))?;
        let ctx = Context::new();
        let n = scenario.swarm.n;
        let listener = RunOnSubscribe {
            run: json_channel::<RunInfo>(&ctx, RUN_TOPIC),
            json: serde_json::to_vec(&RunInfo::of(run_id, scenario)).expect("plain struct"),
        };
        let ch = Channels::new(&ctx, n);
        let server = ctx
            .websocket_server()
            .name(format!("encircle {run_id}"))
            .bind(addr.ip().to_string(), addr.port())
            .capabilities([Capability::Time])
            .message_backlog_size(BACKLOG)
            .listener(Arc::new(listener))
            .tokio_runtime(runtime.handle())
            .start_blocking()
            .map_err(|e| err(e.into()))?;
        Ok(Self {
            _ctx: ctx,
            ch,
            out: Out {
                buf: Vec::with_capacity(1024),
                clock: LogClock::default(),
            },
            server,
            runtime,
            scene: Scene::new(scenario.swarm.r_d),
            tick_ns: scenario.tick_ns(),
            tick_due_ns: 0,
            scene_due_ns: 0,
            setpoint_due_ns: vec![0; n],
        })
    }

    /// The port it serves on.
    pub(crate) fn port(&self) -> u16 {
        self.server.port()
    }

    /// One state sample, read at `now_ns` (wall): the states, the target and the plant's
    /// lateness at most every [`TICK_EVERY_NS`], the poses and the scene at most every
    /// [`SCENE_EVERY_NS`] (and both at the end).
    pub(crate) fn state(&mut self, s: &SwarmState, now_ns: u64) {
        let end = s.is_end();
        if now_ns >= self.tick_due_ns || end {
            self.tick_due_ns = now_ns + TICK_EVERY_NS;
            self.tick(s);
        }
        if now_ns >= self.scene_due_ns || end {
            self.scene_due_ns = now_ns + SCENE_EVERY_NS;
            self.poses(s);
        }
    }

    /// The states, the target, the plant's lateness, and the sample's sim time to every client.
    fn tick(&mut self, s: &SwarmState) {
        for (u, ch) in s.active().iter().zip(&self.ch.state) {
            self.out.send(ch, s.t_ns, || StateMsg::of(s, u));
        }
        self.out.send(&self.ch.target, s.t_ns, || TargetMsg::of(s));
        if s.ideal_ns > 0 {
            let late = s.wake_ns.saturating_sub(s.ideal_ns);
            self.out.send(&self.ch.jitter, s.t_ns, || JitterMsg {
                t: s.t_ns as f64 * 1e-9,
                tick: s.tick,
                lateness_ns: late,
                overrun: late > self.tick_ns,
            });
        }
        if self.server.client_count() > 0 {
            self.server.broadcast_time(s.t_ns);
        }
    }

    fn poses(&mut self, s: &SwarmState) {
        self.out.send(&self.ch.poses, s.t_ns, || PosesMsg::of(s));
        if let Some(p) = PoseMsg::target(s) {
            self.out.send(&self.ch.target_pose, s.t_ns, || p);
        }
        if self.ch.scene.has_sinks() {
            let log_time = self.out.clock.log_time(s.t_ns);
            let msg = self.scene.update(s);
            (self.ch.scene).log_with_meta(&msg, PartialMetadata::with_log_time(log_time));
        }
    }

    /// One setpoint, received at `now_ns` (wall): every MPC setpoint, the others of each UAV at
    /// most every [`TICK_EVERY_NS`]. The other arguments are the record's
    /// (`Recorder::setpoint`).
    pub(crate) fn setpoint(
        &mut self,
        sp: &Setpoint,
        tick_ns: u64,
        response_ns: Option<u64>,
        round_trip: Option<(u64, u64)>,
        now_ns: u64,
    ) {
        let uav = sp.uav as usize;
        let (Some(ch), Some(due)) = (self.ch.setpoint.get(uav), self.setpoint_due_ns.get_mut(uav))
        else {
            return;
        };
        if sp.kind != SetpointKind::Mpc as u32 && now_ns < *due {
            return;
        }
        *due = now_ns + TICK_EVERY_NS;
        self.out.send(ch, tick_ns, || {
            SetpointMsg::of(sp, tick_ns, response_ns, round_trip)
        });
    }

    /// The cumulative timing of one loop of agent `uav` at sim time `t_ns`.
    pub(crate) fn timing(&mut self, lp: Loop, uav: usize, t_ns: u64, stats: &LoopStats) {
        let k = usize::from(lp != Loop::Mpc);
        let Some((ch, last)) = self.ch.timing.get_mut(uav).map(|c| &mut c[k]) else {
            return;
        };
        let previous = std::mem::replace(last, stats.misses);
        self.out
            .send(ch, t_ns, || TimingMsg::of(t_ns, stats, previous));
    }

    /// One `/fault` message, seen at sim time `t_ns`.
    pub(crate) fn fault(&mut self, e: &FaultEvent, t_ns: u64) {
        self.out.send(&self.ch.fault, t_ns, || e);
    }

    /// The `/summary`, at the end of the run (sim time `t_ns`); then the server stops, which
    /// disconnects every client.
    pub(crate) fn finish(mut self, s: &Summary, t_ns: u64) {
        self.out.send(&self.ch.summary, t_ns, || s);
        let Self {
            server, runtime, ..
        } = self;
        let stopped = server.stop();
        // The timeout's timer is made inside the runtime: made outside, it panics.
        let _ = runtime.block_on(async { tokio::time::timeout(STOP_WAIT, stopped.wait()).await });
        runtime.shutdown_timeout(STOP_WAIT);
    }
}
