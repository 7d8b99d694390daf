//! The report of a run, from its record alone: reading the record back, the control metrics,
//! the faults with their recovery times, the tables, the per-tick CSV and the plots. A record cut
//! short (a crashed writer, a copy in progress) is reported up to the cut, and says so.
//!
//! What the rest of the binary uses: [`read`] and [`RunData`], the outputs [`text`],
//! [`json`] and [`csv`], [`draw_plots`] and [`plots_of`], and [`print_faults`] for the launcher's
//! summary.

mod expect;
mod faults;
mod misses;
mod plots;
mod separation;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

pub use expect::{expect_lines, expectations, extra_rules};
pub use faults::print_faults;
use faults::{fault_lines, recoveries};

use encircle_agents::geometry::{polar, Ring};
use encircle_runtime::msg::{run_flags, SwarmState, UavState, MAX_UAVS};
use encircle_runtime::scenario::{ScenarioSource, Start};
use serde::Serialize;

use encircle_record::metrics::{
    control_table, gaps_settle, separation_table, start_line, FormationMetrics, Separation,
    Tolerances, UavMetrics,
};
use encircle_record::{
    FaultEvent, FaultReport, Message, MissMsg, Parser, RunInfo, SetpointMsg, StateMsg, Summary,
    FAULT_TOPIC, MISS_TOPIC, RUN_TOPIC, SUMMARY_TOPIC, SWARM_SETPOINT_TOPIC, SWARM_STATE_TOPIC,
    TARGET_TOPIC,
};

/// Why a record could not be reported at all.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The file is not an MCAP record (wrong magic bytes, or unreadable from the start).
    #[error("{path} is not an MCAP record: {reason}")]
    NotMcap { path: PathBuf, reason: String },
    /// The file is MCAP but holds no Encircle run (no `/run` channel before the cut).
    #[error("{path} holds no Encircle run (no {RUN_TOPIC} message)")]
    NotARun { path: PathBuf },
    /// A plot could not be drawn.
    #[error("plot {path}: {reason}")]
    Plot { path: PathBuf, reason: String },
}

/// One tick of the record: the target and every UAV (None where the record was cut).
#[derive(Debug, Clone)]
pub struct Tick {
    pub tick: u64,
    pub t: f64,
    pub target: [f64; 4],
    pub uavs: Vec<Option<StateMsg>>,
}

/// What a record holds, read back.
#[derive(Debug, Default)]
pub struct RunData {
    pub info: RunInfo,
    pub ticks: Vec<Tick>,
    /// Per UAV: response times (ns) of the inner-loop and MPC setpoints.
    pub responses: Vec<[Vec<u64>; 2]>,
    /// The last `/timing/<loop>/<i>` message of each channel.
    pub timing: BTreeMap<String, serde_json::Value>,
    pub summary: Option<Summary>,
    /// The `/fault` messages, in record order.
    pub faults: Vec<FaultEvent>,
    /// Why the record ends early, if it does.
    pub truncated: Option<String>,
    /// Per `/timing/mpc/<i>` message: (i, t, cumulative misses), in record order.
    pub mpc_misses: Vec<(usize, f64, u64)>,
    /// The `/miss` messages: each deadline miss and its causes.
    pub misses: Vec<MissMsg>,
    /// Rules judged besides the scenario's own (`report --expect`).
    pub extra_rules: Vec<encircle_runtime::scenario::Expect>,
}

/// Reads a record. Whatever precedes a cut is kept; the cut is described in `truncated`.
pub fn read(path: &Path) -> Result<RunData, ReportError> {
    let bytes = std::fs::read(path).map_err(|source| ReportError::Io {
        path: path.into(),
        source,
    })?;
    let not_mcap = |reason: String| ReportError::NotMcap {
        path: path.into(),
        reason,
    };
    if bytes.len() < 8 || &bytes[..8] != b"\x89MCAP0\r\n" {
        return Err(not_mcap(
            "it does not start with the MCAP magic bytes".into(),
        ));
    }
    let options = enumset::enum_set!(mcap::read::Options::IgnoreEndMagic);
    let stream = mcap::MessageStream::new_with_options(&bytes, options)
        .map_err(|e| not_mcap(e.to_string()))?;
    let mut reader = Reader::default();
    for msg in stream {
        match msg {
            Ok(m) => reader.take(&m),
            Err(e) => {
                reader.data.truncated = Some(e.to_string());
                break;
            }
        }
    }
    if !reader.have_info {
        return Err(ReportError::NotARun { path: path.into() });
    }
    Ok(reader.finish())
}

/// What [`read`] has gathered so far, message by message.
#[derive(Default)]
struct Reader {
    data: RunData,
    by_tick: BTreeMap<u64, Tick>,
    parser: Parser,
    /// Whether the `/run` message came (the others need its N and tick length).
    have_info: bool,
}

impl Reader {
    fn take(&mut self, msg: &mcap::Message) {
        let topic = msg.channel.topic.as_str();
        let data = &mut self.data;
        if topic == RUN_TOPIC {
            // Through the parser, which needs N to read a record of the per-UAV layout.
            if let Ok(Message::Run(info)) = self.parser.parse(topic, &msg.data) {
                data.responses = vec![[Vec::new(), Vec::new()]; info.n];
                data.info = info;
                self.have_info = true;
            }
        } else if topic == SUMMARY_TOPIC {
            data.summary = serde_json::from_slice(&msg.data).ok();
        } else if topic == FAULT_TOPIC {
            if let Ok(e) = serde_json::from_slice::<FaultEvent>(&msg.data) {
                data.faults.push(e);
            }
        } else if topic == MISS_TOPIC {
            if let Ok(m) = serde_json::from_slice::<MissMsg>(&msg.data) {
                data.misses.push(m);
            }
        } else if topic == TARGET_TOPIC {
            self.take_target(msg);
        } else if topic == SWARM_STATE_TOPIC
            || topic == SWARM_SETPOINT_TOPIC
            || topic.starts_with("/uav/")
        {
            match self.parser.parse(topic, &msg.data) {
                Ok(Message::States(all)) => self.take_states(all),
                Ok(Message::Setpoints(all)) => self.take_setpoints(&all),
                _ => {}
            }
        } else if topic.starts_with("/timing/") {
            if let Ok(v) = serde_json::from_slice::<serde_json::Value>(&msg.data) {
                let uav = topic
                    .strip_prefix("/timing/mpc/")
                    .and_then(|i| i.parse().ok());
                if let (Some(i), Some(t), Some(m)) = (uav, v["t"].as_f64(), v["misses"].as_u64()) {
                    data.mpc_misses.push((i, t, m));
                }
                data.timing.insert(topic.to_string(), v);
            }
        }
    }

    /// The tick at sim time `t`, created empty if it is new.
    fn tick(&mut self, tick: u64, t: f64) -> &mut Tick {
        let n = self.data.info.n;
        self.by_tick.entry(tick).or_insert_with(|| Tick {
            tick,
            t,
            target: [0.0; 4],
            uavs: vec![None; n],
        })
    }

    fn take_target(&mut self, msg: &mcap::Message) {
        let v: serde_json::Value = serde_json::from_slice(&msg.data).unwrap_or_default();
        let f = |k: &str| v[k].as_f64().unwrap_or(0.0);
        let tick =
            (msg.publish_time as f64 * 1e-9 / self.data.info.tick_s.max(1e-9)).round() as u64;
        self.tick(tick, f("t")).target = [f("x"), f("y"), f("vx"), f("vy")];
    }

    /// One `/swarm/state`: every UAV of a tick (those beyond the run's N are left out).
    fn take_states(&mut self, all: Vec<StateMsg>) {
        let Some((tick, t)) = all.first().map(|s| (s.tick, s.t)) else {
            return;
        };
        let slots = &mut self.tick(tick, t).uavs;
        for (slot, s) in slots.iter_mut().zip(all) {
            *slot = Some(s);
        }
    }

    fn take_setpoints(&mut self, all: &[(usize, SetpointMsg)]) {
        for (i, sp) in all {
            if let (Some(r), Some(slot)) = (sp.response_ns, self.data.responses.get_mut(*i)) {
                slot[usize::from(sp.kind == "mpc")].push(r);
            }
        }
    }

    fn finish(self) -> RunData {
        let mut data = self.data;
        if data.truncated.is_none() && data.summary.is_none() {
            data.truncated = Some("the record has no /summary: the recorder did not finish".into());
        }
        // Keep whole ticks only: the tick at a cut may lack some UAVs.
        data.ticks = self
            .by_tick
            .into_values()
            .filter(|t| t.uavs.iter().all(Option::is_some))
            .collect();
        data
    }
}

/// The tactic's starts and stops in a record (docs/ARCHITECTURE.md §3.7): the `tactic_started`
/// and `tactic_stopped` marks of `/fault`, and whether the run began waiting (its
/// `timing.start` is not `immediately`; a record without the rule did not).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Tactic {
    pub began_waiting: bool,
    /// Sim s, in order.
    pub starts: Vec<f64>,
    pub stops: Vec<f64>,
}

impl Tactic {
    pub fn of(data: &RunData) -> Self {
        let began_waiting = ScenarioSource::from_str("run", &data.info.scenario)
            .and_then(|s| s.load())
            .is_ok_and(|s| s.timing.start != Start::Immediately);
        let at = |kind: &str| -> Vec<f64> {
            let marks = data.faults.iter().filter(|e| e.kind == kind);
            marks.map(|e| e.t).collect()
        };
        let mut starts = at("tactic_started");
        if !began_waiting {
            starts.insert(0, 0.0);
        }
        Self {
            began_waiting,
            starts,
            stops: at("tactic_stopped"),
        }
    }

    /// Whether the tactic was waiting (not running) at sim time `t`.
    pub fn waiting_at(&self, t: f64) -> bool {
        let last = |v: &[f64]| {
            v.iter()
                .copied()
                .filter(|s| *s <= t)
                .fold(None, |_, s| Some(s))
        };
        match (last(&self.starts), last(&self.stops)) {
            (None, None) => self.began_waiting,
            (Some(_), None) => false,
            (None, Some(_)) => true,
            (Some(a), Some(b)) => b >= a,
        }
    }
}

/// What the record's settle times are measured against: its formation's tolerances.
pub fn tolerances(info: &RunInfo) -> Tolerances {
    Tolerances::new(info.n, info.r_d, info.phi_d)
}

/// The control metrics of the record, computed as the recorder computes them (settle times from
/// the tactic's first start).
pub fn metrics(data: &RunData) -> Vec<UavMetrics> {
    let info = &data.info;
    let tactic = Tactic::of(data);
    let mut m = FormationMetrics::new(info.n, info.r_d, info.phi_d);
    let mut state = Box::new(SwarmState::default());
    state.n = info.n.min(MAX_UAVS) as u32;
    for tick in &data.ticks {
        fill(&mut state, tick);
        if tactic.waiting_at(tick.t) {
            state.run_flags |= run_flags::WAITING;
        }
        m.observe(&state);
    }
    m.results()
}

/// The state sample of `tick`, as far as the record holds it.
fn fill(state: &mut SwarmState, tick: &Tick) {
    state.tick = tick.tick;
    state.t_ns = (tick.t * 1e9).round() as u64;
    state.run_flags = 0;
    state.target.x = tick.target[0];
    state.target.y = tick.target[1];
    state.target.vx = tick.target[2];
    state.target.vy = tick.target[3];
    for (u, s) in state.uavs.iter_mut().zip(&tick.uavs) {
        let s = s.as_ref().expect("whole ticks only");
        *u = UavState {
            x: s.x,
            y: s.y,
            vx: s.vx,
            vy: s.vy,
            flags: s.flags,
            stamp_tick: s.stamp_tick.unwrap_or(tick.tick),
            dropped_setpoints: s.dropped_setpoints,
            ..Default::default()
        };
    }
}

/// Whether a UAV's recorded entry was usable (as `UavState::is_live`, without the flags).
fn usable(u: &StateMsg, tick: u64) -> bool {
    let ok = |v: f64, max: f64| v.is_finite() && v.abs() <= max;
    use encircle_runtime::msg::{MAX_POSITION, MAX_SPEED};
    ok(u.x, MAX_POSITION)
        && ok(u.y, MAX_POSITION)
        && ok(u.vx, MAX_SPEED)
        && ok(u.vy, MAX_SPEED)
        && u.stamp_tick.unwrap_or(tick) == tick
}

/// Per tick and UAV: r, φ̇, the gap to the leader (angle-sorted), and the separation to the
/// next UAV by index (i → i + 1 mod N, in [0, 2π)).
struct Series {
    t: Vec<f64>,
    r: Vec<Vec<f64>>,
    phidot: Vec<Vec<f64>>,
    gap: Vec<Vec<f64>>,
    separation: Vec<Vec<f64>>,
}

fn series(data: &RunData) -> Series {
    let n = data.info.n;
    let mut s = Series {
        t: Vec::new(),
        r: vec![Vec::new(); n],
        phidot: vec![Vec::new(); n],
        gap: vec![Vec::new(); n],
        separation: vec![Vec::new(); n],
    };
    let mut ring = Ring::with_capacity(MAX_UAVS);
    for tick in &data.ticks {
        let [tx, ty, tvx, tvy] = tick.target;
        let uavs: Vec<&StateMsg> = tick.uavs.iter().flatten().collect();
        // The gaps of the formation: its live UAVs only, as the metrics and the agents see it.
        let removed =
            encircle_runtime::msg::flags::REMOVED | encircle_runtime::msg::flags::INVALID_STATE;
        ring.rebuild(
            uavs.iter()
                .enumerate()
                .filter(|(_, u)| u.flags & removed == 0 && usable(u, tick.tick))
                .map(|(i, u)| (i, (u.y - ty).atan2(u.x - tx))),
        );
        s.t.push(tick.t);
        for (i, u) in uavs.iter().enumerate() {
            if usable(u, tick.tick) {
                let p = polar(u.x - tx, u.y - ty, u.vx - tvx, u.vy - tvy);
                s.r[i].push(p.r);
                s.phidot[i].push(p.phidot);
            } else {
                s.r[i].push(f64::NAN);
                s.phidot[i].push(f64::NAN);
            }
            s.gap[i].push(ring.neighbours(i).map(|nb| nb.d_lead).unwrap_or(f64::NAN));
        }
        for (i, u) in uavs.iter().enumerate() {
            let next = uavs[(i + 1) % uavs.len()];
            let phi = |u: &StateMsg| (u.y - ty).atan2(u.x - tx);
            let both = usable(u, tick.tick) && usable(next, tick.tick);
            let d = (phi(next) - phi(u)).rem_euclid(std::f64::consts::TAU);
            s.separation[i].push(if both { d } else { f64::NAN });
        }
    }
    s
}

/// The least distance of a live UAV to the target over the record, m (`None`: no live sample).
pub fn min_target_distance(data: &RunData) -> Option<f64> {
    let s = series(data);
    s.r.iter()
        .flatten()
        .copied()
        .filter(|r| r.is_finite())
        .fold(None, |m: Option<f64>, r| Some(m.map_or(r, |m| m.min(r))))
}

/// The recovery-time histogram of a campaign, one colour per fault kind: `kinds` are each
/// kind's name and recovery times, s.
pub fn recovery_histogram(
    path: &Path,
    kinds: &[(String, Vec<f64>)],
) -> Result<PathBuf, ReportError> {
    plots::recovery_histogram(path, kinds)
}

#[derive(Serialize)]
struct JsonReport<'a> {
    record: String,
    run: &'a RunInfo,
    ticks: usize,
    sim_time_s: f64,
    truncated: Option<&'a str>,
    uavs: &'a [UavMetrics],
    /// What the settle times are measured against (docs/ARCHITECTURE.md §4.5).
    tolerances: Tolerances,
    /// When the tactic first started, sim s (`None`: never); the settle times are from it.
    tactic_started_s: Option<f64>,
    gaps_settle_s: Option<f64>,
    timing: &'a BTreeMap<String, serde_json::Value>,
    /// The faults with their recovery times, recomputed from the record.
    faults: &'a [FaultReport],
    /// Every `/fault` message: injections, process events and reactions.
    fault_events: &'a [FaultEvent],
    summary: Option<&'a Summary>,
    /// Each UAV's and the swarm's least distance to another, recomputed from the record.
    separation: Separation,
    expectations: Vec<encircle_record::expect::ExpectResult>,
    /// The misses by cause, most first, from `/miss`.
    misses_by_cause: Vec<misses::CauseRow>,
    plots: Vec<String>,
}

impl RunData {
    /// The sim time of the last whole tick, s (0 for a record without one).
    pub fn sim_time_s(&self) -> f64 {
        self.ticks.last().map(|t| t.t).unwrap_or(0.0)
    }
}

/// The report as pretty JSON, with a final newline: the run, the control metrics, the timing,
/// the faults with their recovery times, every `/fault` message, the summary and the plots.
pub fn json(record: &Path, data: &RunData, plots: &[PathBuf]) -> String {
    let uavs = metrics(data);
    let report = JsonReport {
        record: record.display().to_string(),
        run: &data.info,
        ticks: data.ticks.len(),
        sim_time_s: data.sim_time_s(),
        truncated: data.truncated.as_deref(),
        uavs: &uavs,
        tolerances: tolerances(&data.info),
        tactic_started_s: Tactic::of(data).starts.first().copied(),
        gaps_settle_s: gaps_settle(&uavs),
        timing: &data.timing,
        faults: &recoveries(data),
        fault_events: &data.faults,
        summary: data.summary.as_ref(),
        separation: separation::separation(data).0,
        expectations: expectations(data),
        misses_by_cause: misses::by_cause(&data.misses),
        plots: plots.iter().map(|p| p.display().to_string()).collect(),
    };
    let mut text = serde_json::to_string_pretty(&report).unwrap_or_default();
    text.push('\n');
    text
}

/// Prints the report's tables: the run, the control metrics, the timing, the faults and
/// reactions, and the plots drawn.
pub fn text(record: &Path, data: &RunData, plots: &[PathBuf]) -> String {
    let mut out = String::new();
    let uavs = metrics(data);
    let _ = writeln!(
        out,
        "record {}: run {}, N = {}, {} ticks, {:.1} s simulated{}",
        record.display(),
        data.info.run_id,
        data.info.n,
        data.ticks.len(),
        data.sim_time_s(),
        if data.truncated.is_some() {
            " (TRUNCATED)"
        } else {
            ""
        }
    );
    if let Some(line) = start_line(Tactic::of(data).starts.first().copied()) {
        let _ = writeln!(out, "{line}");
    }
    for line in control_table(&uavs, gaps_settle(&uavs), &tolerances(&data.info)) {
        let _ = writeln!(out, "{line}");
    }
    for line in separation_table(&separation::separation(data).0) {
        let _ = writeln!(out, "{line}");
    }
    timing_text(data, &mut out);
    for line in misses::miss_lines(&data.misses) {
        let _ = writeln!(out, "{line}");
    }
    // The monitor's own figures when it finished; else recomputed from what the record holds.
    match &data.summary {
        Some(s) => {
            for line in fault_lines(&s.faults, &s.reactions, Some(&s.reaction_counts)) {
                let _ = writeln!(out, "{line}");
            }
        }
        None => {
            for line in fault_lines(&recoveries(data), &data.faults, None) {
                let _ = writeln!(out, "{line}");
            }
        }
    }
    for line in expect_lines(&expectations(data)) {
        let _ = writeln!(out, "{line}");
    }
    for p in plots {
        let _ = writeln!(out, "plot: {}", p.display());
    }
    out
}

/// The timing tables of the monitor's summary, or the last `/timing` messages before a cut.
fn timing_text(data: &RunData, out: &mut String) {
    if let Some(t) = data
        .summary
        .as_ref()
        .map(|s| &s.timing)
        .filter(|t| !t.agents.is_empty())
    {
        let _ = writeln!(out, "timing:");
        for (line, _) in encircle_record::table::table(t, &[]) {
            let _ = writeln!(out, "{line}");
        }
        let hosts = data.summary.as_ref().map_or(&[][..], |s| &s.hosts[..]);
        for line in encircle_record::table::host_table(hosts) {
            let _ = writeln!(out, "{line}");
        }
    } else if !data.timing.is_empty() {
        let _ = writeln!(
            out,
            "timing (from the last /timing messages before the cut):"
        );
        for (topic, v) in &data.timing {
            let _ = writeln!(
                out,
                "{topic:<18} releases {:>7} misses {:>5} response p99 {:>9.1} µs",
                v["releases"],
                v["misses"],
                v["response_p99_ns"].as_f64().unwrap_or(0.0) / 1e3
            );
        }
    }
}

/// Draws the plots of `data` into `dir` (default: next to the record, `<record>-plots/`).
pub fn draw_plots(
    data: &RunData,
    record: &Path,
    dir: Option<&Path>,
) -> Result<Vec<PathBuf>, ReportError> {
    let dir = dir.map_or_else(|| default_plot_dir(record), Path::to_path_buf);
    draw_all(data, &dir)
}

/// Draws the plots of a record into `<record>-plots/`.
pub fn plots_of(record: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let data = read(record)?;
    draw_all(&data, &default_plot_dir(record))
}

fn draw_all(data: &RunData, dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let d = series_for_plots(data);
    let mut out = plots::draw(&d, dir)?;
    out.push(separation::draw(data, &d.faults, dir)?);
    Ok(out)
}

fn default_plot_dir(record: &Path) -> PathBuf {
    let mut d = record.to_path_buf().into_os_string();
    d.push("-plots");
    PathBuf::from(d)
}

fn series_for_plots(data: &RunData) -> plots::PlotData {
    let s = series(data);
    let tactic = Tactic::of(data);
    let paths = (0..data.info.n)
        .map(|i| {
            data.ticks
                .iter()
                .filter_map(|t| t.uavs[i].as_ref().filter(|u| usable(u, t.tick)))
                .map(|u| (u.x, u.y))
                .collect()
        })
        .collect();
    let target = data
        .ticks
        .iter()
        .map(|t| (t.target[0], t.target[1]))
        .collect();
    plots::PlotData {
        n: data.info.n,
        r_d: data.info.r_d,
        phi_d: data.info.phi_d,
        t: s.t,
        r: s.r,
        phidot: s.phidot,
        gap: s.gap,
        paths,
        target,
        responses: data.responses.clone(),
        faults: recoveries(data).iter().map(|f| f.at).collect(),
        separation: s.separation,
        starts: tactic.starts,
        stops: tactic.stops,
    }
}

/// The per-tick table: `t`, then per UAV `x_i, y_i, r_i, phidot_i`, then per UAV `gap_i`.
pub fn csv(data: &RunData) -> String {
    let n = data.info.n;
    let s = series(data);
    let mut out = String::from("t");
    for i in 0..n {
        let _ = write!(out, ",x_{i},y_{i},r_{i},phidot_{i}");
    }
    for i in 0..n {
        let _ = write!(out, ",gap_{i}");
    }
    out.push('\n');
    for (k, tick) in data.ticks.iter().enumerate() {
        let _ = write!(out, "{}", tick.t);
        for i in 0..n {
            let u = tick.uavs[i].as_ref().expect("whole ticks only");
            let _ = write!(out, ",{},{},{},{}", u.x, u.y, s.r[i][k], s.phidot[i][k]);
        }
        for i in 0..n {
            let _ = write!(out, ",{}", s.gap[i][k]);
        }
        out.push('\n');
    }
    out
}
