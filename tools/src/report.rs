//! `encircle report RUN.mcap`: the control metrics, the timing tables and the plots of a run, from
//! its record alone. A record cut short (a crashed writer, a copy in progress) is reported up to
//! the cut, and says so.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use encircle_agents::geometry::{polar, Ring};
use encircle_runtime::msg::{SwarmState, UavState, MAX_UAVS};
use serde::Serialize;

use crate::metrics::{control_table, gaps_settle, FormationMetrics, RecoveryBook, UavMetrics};
use crate::record::{
    event, FaultEvent, FaultReport, RunInfo, StateMsg, Summary, UavRef, FAULT_TOPIC, RUN_TOPIC,
    SUMMARY_TOPIC, TARGET_TOPIC,
};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The record of a run (`runs/<run-id>.mcap`).
    pub record: PathBuf,
    /// Where to draw the plots (default: next to the record, `<record>-plots/`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// What to print: the tables, the report as JSON, or the per-tick table as CSV.
    #[arg(long, value_parser = ["text", "json", "csv"], default_value = "text")]
    pub format: String,
    /// Skip the plots.
    #[arg(long)]
    pub no_plots: bool,
}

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
}

/// Reads a record. Whatever precedes a cut is kept; the cut is described in `truncated`.
pub fn read(path: &Path) -> Result<RunData, ReportError> {
    let bytes = std::fs::read(path).map_err(|source| ReportError::Io {
        path: path.into(),
        source,
    })?;
    if bytes.len() < 8 || &bytes[..8] != b"\x89MCAP0\r\n" {
        return Err(ReportError::NotMcap {
            path: path.into(),
            reason: "it does not start with the MCAP magic bytes".into(),
        });
    }
    let options = enumset::enum_set!(mcap::read::Options::IgnoreEndMagic);
    let stream = mcap::MessageStream::new_with_options(&bytes, options).map_err(|e| {
        ReportError::NotMcap {
            path: path.into(),
            reason: e.to_string(),
        }
    })?;
    let mut data = RunData::default();
    let mut by_tick: BTreeMap<u64, Tick> = BTreeMap::new();
    let mut have_info = false;
    for msg in stream {
        let msg = match msg {
            Ok(m) => m,
            Err(e) => {
                data.truncated = Some(e.to_string());
                break;
            }
        };
        let topic = msg.channel.topic.as_str();
        if topic == RUN_TOPIC {
            if let Ok(info) = serde_json::from_slice::<RunInfo>(&msg.data) {
                data.responses = vec![[Vec::new(), Vec::new()]; info.n];
                data.info = info;
                have_info = true;
            }
        } else if topic == SUMMARY_TOPIC {
            data.summary = serde_json::from_slice(&msg.data).ok();
        } else if topic == FAULT_TOPIC {
            if let Ok(e) = serde_json::from_slice::<FaultEvent>(&msg.data) {
                data.faults.push(e);
            }
        } else if topic == TARGET_TOPIC {
            let v: serde_json::Value = serde_json::from_slice(&msg.data).unwrap_or_default();
            let f = |k: &str| v[k].as_f64().unwrap_or(0.0);
            let tick = (msg.log_time as f64 * 1e-9 / data.info.tick_s.max(1e-9)).round() as u64;
            let n = data.info.n;
            let entry = by_tick.entry(tick).or_insert_with(|| Tick {
                tick,
                t: f("t"),
                target: [0.0; 4],
                uavs: vec![None; n],
            });
            entry.target = [f("x"), f("y"), f("vx"), f("vy")];
        } else if let Some(rest) = topic.strip_prefix("/uav/") {
            let Some((i, kind)) = rest.split_once('/') else {
                continue;
            };
            let Ok(i) = i.parse::<usize>() else { continue };
            if i >= data.info.n {
                continue;
            }
            if kind == "state" {
                if let Ok(s) = serde_json::from_slice::<StateMsg>(&msg.data) {
                    let n = data.info.n;
                    let entry = by_tick.entry(s.tick).or_insert_with(|| Tick {
                        tick: s.tick,
                        t: s.t,
                        target: [0.0; 4],
                        uavs: vec![None; n],
                    });
                    entry.uavs[i] = Some(s);
                }
            } else if kind == "setpoint" {
                let v: serde_json::Value = serde_json::from_slice(&msg.data).unwrap_or_default();
                if let Some(r) = v["response_ns"].as_u64() {
                    data.responses[i][usize::from(v["kind"] == "mpc")].push(r);
                }
            }
        } else if topic.starts_with("/timing/") {
            if let Ok(v) = serde_json::from_slice(&msg.data) {
                data.timing.insert(topic.to_string(), v);
            }
        }
    }
    if !have_info {
        return Err(ReportError::NotARun { path: path.into() });
    }
    if data.truncated.is_none() && data.summary.is_none() {
        data.truncated = Some("the record has no /summary: the recorder did not finish".into());
    }
    // Keep whole ticks only: the tick at a cut may lack some UAVs.
    data.ticks = by_tick
        .into_values()
        .filter(|t| t.uavs.iter().all(Option::is_some))
        .collect();
    Ok(data)
}

/// The control metrics of the record, computed as the recorder computes them.
pub fn metrics(data: &RunData) -> Vec<UavMetrics> {
    let info = &data.info;
    let mut m = FormationMetrics::new(info.n, info.r_d, info.phi_d);
    let mut state = Box::new(SwarmState::default());
    state.n = info.n.min(MAX_UAVS) as u32;
    for tick in &data.ticks {
        fill(&mut state, tick);
        m.observe(&state);
    }
    m.results()
}

/// The state sample of `tick`, as far as the record holds it.
fn fill(state: &mut SwarmState, tick: &Tick) {
    state.tick = tick.tick;
    state.t_ns = (tick.t * 1e9).round() as u64;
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

/// How long after an injected crash a process exit is its consequence, s (as the monitor).
const CRASH_EXPLAINS_S: f64 = 10.0;

/// The faults of a record with their recovery times, recomputed from its `/fault` injections
/// and state samples alone, as the monitor computes them: the injections, and the process exits
/// that no injected crash of the same process explains.
pub fn recoveries(data: &RunData) -> Vec<FaultReport> {
    let mut tracked: Vec<FaultReport> = Vec::new();
    for e in &data.faults {
        let at = e.at.unwrap_or(e.t);
        if e.is_injection() {
            tracked.push(FaultReport {
                source: e.source.to_string(),
                kind: e.kind.to_string(),
                uav: e.uav,
                at,
                duration: e.duration.unwrap_or(0.0),
                params: e.params.unwrap_or_default(),
                seed: e.seed.unwrap_or(0),
                recovery: Default::default(),
            });
        } else if e.event == event::PROCESS
            && e.kind == "process_exit"
            && (e.signal.is_some_and(|s| s != 0) || e.exit_code.is_some_and(|c| c != 0))
        {
            let crash = if e.uav == UavRef::Plant {
                "plant_crash"
            } else {
                "agent_crash"
            };
            let explained = tracked.iter().any(|f| {
                f.kind == crash && f.uav == e.uav && f.at <= at && at - f.at <= CRASH_EXPLAINS_S
            });
            if !explained {
                tracked.push(FaultReport {
                    source: "launcher".into(),
                    kind: e.kind.to_string(),
                    uav: e.uav,
                    at,
                    duration: 0.0,
                    params: [0.0; 4],
                    seed: 0,
                    recovery: Default::default(),
                });
            }
        }
    }
    let info = &data.info;
    let mut m = FormationMetrics::new(info.n, info.r_d, info.phi_d);
    let mut book = RecoveryBook::new();
    let mut order: Vec<usize> = (0..tracked.len()).collect();
    order.sort_by(|&a, &b| tracked[a].at.total_cmp(&tracked[b].at));
    let mut index = vec![None; tracked.len()];
    let mut next = 0;
    let mut state = Box::new(SwarmState::default());
    state.n = info.n.min(MAX_UAVS) as u32;
    for tick in &data.ticks {
        while next < order.len() && tracked[order[next]].at <= tick.t + 1e-9 {
            index[order[next]] = book.onset(tracked[order[next]].at, tracked[order[next]].duration);
            next += 1;
        }
        fill(&mut state, tick);
        let f = m.observe(&state);
        book.observe(&f);
    }
    while next < order.len() {
        index[order[next]] = book.onset(tracked[order[next]].at, tracked[order[next]].duration);
        next += 1;
    }
    let results = book.results();
    for (f, k) in tracked.iter_mut().zip(index) {
        if let Some(r) = k.and_then(|k| results.get(k)) {
            f.recovery = *r;
        }
    }
    tracked
}

fn secs(v: Option<f64>) -> String {
    v.map(|v| format!("{v:.2}"))
        .unwrap_or_else(|| "never".into())
}

/// The faults table (kind, UAV, onset, duration, recovery, the largest errors until recovery)
/// and the list of process events and reactions; `counts` adds a count per kind when the list
/// was cut.
pub fn fault_lines(
    faults: &[FaultReport],
    reactions: &[FaultEvent],
    counts: Option<&BTreeMap<String, u64>>,
) -> Vec<String> {
    let mut out = Vec::new();
    if faults.is_empty() && reactions.is_empty() {
        out.push("faults: none recorded".into());
        return out;
    }
    if faults.is_empty() {
        out.push("faults: none injected".into());
    } else {
        out.push(format!("faults ({}):", faults.len()));
        out.push(format!(
            "{:<16} {:>5} {:>8} {:>7} {:>10} {:>10} {:>12} {:>10} {:>4}",
            "kind",
            "uav",
            "at s",
            "for s",
            "recovery s",
            "max|r−R_D|",
            "max|φ̇−φ_D|",
            "max|gap|",
            "live"
        ));
        for f in faults {
            let r = &f.recovery;
            out.push(format!(
                "{:<16} {:>5} {:>8.2} {:>7.2} {:>10} {:>10.2e} {:>12.2e} {:>10.2e} {:>4}",
                f.kind,
                f.uav.to_string(),
                f.at,
                f.duration,
                secs(r.recovery_s),
                r.max_radius_error_m,
                r.max_phidot_error_rad_s,
                r.max_gap_error_rad,
                r.n_live
            ));
        }
    }
    let shown = reactions.iter().filter(|e| !e.is_injection());
    let total = counts
        .map(|c| c.values().sum::<u64>() as usize)
        .unwrap_or_else(|| shown.clone().count());
    if total == 0 {
        out.push("reactions: none".into());
        return out;
    }
    out.push(format!("reactions ({total}):"));
    for e in shown.take(MAX_PRINTED_REACTIONS) {
        out.push(format!("  {}", describe(e)));
    }
    if total > MAX_PRINTED_REACTIONS {
        out.push(format!(
            "  … {} more; by kind: {}",
            total - MAX_PRINTED_REACTIONS,
            by_kind(reactions, counts)
        ));
    }
    out
}

/// Reactions printed one per line; the rest are counted.
const MAX_PRINTED_REACTIONS: usize = 40;

fn by_kind(reactions: &[FaultEvent], counts: Option<&BTreeMap<String, u64>>) -> String {
    let mut tally = BTreeMap::new();
    let counts = match counts {
        Some(c) => c,
        None => {
            for e in reactions.iter().filter(|e| !e.is_injection()) {
                *tally.entry(e.kind.to_string()).or_insert(0u64) += 1;
            }
            &tally
        }
    };
    counts
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// One line for a process event or a reaction.
fn describe(e: &FaultEvent) -> String {
    let mut line = format!(
        "t = {:>8.2} s  {:<6} {:<18} ({})",
        e.t,
        match e.uav {
            UavRef::One(i) => format!("uav {i}"),
            u => u.to_string(),
        },
        e.kind,
        e.source
    );
    if let Some(r) = &e.reason {
        let _ = write!(line, " {r}");
    }
    if let Some(s) = e.signal {
        let _ = write!(line, " signal {s}");
    }
    if let Some(c) = e.exit_code {
        let _ = write!(line, " exit code {c}");
    }
    if let Some(p) = e.pid {
        let _ = write!(line, " pid {p}");
    }
    if let Some(s) = e.status {
        let _ = write!(line, " status {s}");
    }
    if let Some(l) = e.lasted_s {
        let _ = write!(line, " after {l:.2} s");
    }
    if let Some(g) = e.gap_s {
        let _ = write!(line, " after {g:.2} s without state (wall)");
    }
    line
}

/// Writes `text` to standard output. A reader that stops early (`| head`) ends the output, not
/// the program with a panic; any other write error is reported.
fn emit(text: &str) -> ExitCode {
    use std::io::Write as _;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: writing the report: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Prints the faults of a run's summary with their recovery times, and its reactions (what
/// `encircle run` shows after its convergence table).
pub fn print_faults(s: &Summary) {
    for line in fault_lines(&s.faults, &s.reactions, Some(&s.reaction_counts)) {
        println!("{line}");
    }
}

/// Per tick and UAV: r, φ̇ and the gap to the leader (angle-sorted).
struct Series {
    t: Vec<f64>,
    r: Vec<Vec<f64>>,
    phidot: Vec<Vec<f64>>,
    gap: Vec<Vec<f64>>,
}

fn series(data: &RunData) -> Series {
    let n = data.info.n;
    let mut s = Series {
        t: Vec::new(),
        r: vec![Vec::new(); n],
        phidot: vec![Vec::new(); n],
        gap: vec![Vec::new(); n],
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
    }
    s
}

#[derive(Serialize)]
struct JsonReport<'a> {
    record: String,
    run: &'a RunInfo,
    ticks: usize,
    sim_time_s: f64,
    truncated: Option<&'a str>,
    uavs: &'a [UavMetrics],
    gaps_settle_s: Option<f64>,
    timing: &'a BTreeMap<String, serde_json::Value>,
    /// The faults with their recovery times, recomputed from the record.
    faults: &'a [FaultReport],
    /// Every `/fault` message: injections, process events and reactions.
    fault_events: &'a [FaultEvent],
    summary: Option<&'a Summary>,
    plots: Vec<String>,
}

pub fn main(args: Args) -> ExitCode {
    let data = match read(&args.record) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    if let Some(why) = &data.truncated {
        let t = data.ticks.last().map(|t| t.t).unwrap_or(0.0);
        eprintln!(
            "warning: {} is truncated ({why}); reporting up to t = {t:.2} s",
            args.record.display()
        );
    }
    let uavs = metrics(&data);
    let gaps = gaps_settle(&uavs);
    let faults = recoveries(&data);
    if args.format == "csv" {
        return emit(&csv(&data));
    }
    let mut plots = Vec::new();
    if !args.no_plots && !data.ticks.is_empty() {
        let dir = args
            .out
            .clone()
            .unwrap_or_else(|| default_plot_dir(&args.record));
        match crate::plots::draw(&series_for_plots(&data), &dir) {
            Ok(p) => plots = p,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
    let sim_time_s = data.ticks.last().map(|t| t.t).unwrap_or(0.0);
    if args.format == "json" {
        let report = JsonReport {
            record: args.record.display().to_string(),
            run: &data.info,
            ticks: data.ticks.len(),
            sim_time_s,
            truncated: data.truncated.as_deref(),
            uavs: &uavs,
            gaps_settle_s: gaps,
            timing: &data.timing,
            faults: &faults,
            fault_events: &data.faults,
            summary: data.summary.as_ref(),
            plots: plots.iter().map(|p| p.display().to_string()).collect(),
        };
        let mut text = serde_json::to_string_pretty(&report).unwrap_or_default();
        text.push('\n');
        return emit(&text);
    }
    println!(
        "record {}: run {}, N = {}, {} ticks, {:.1} s simulated{}",
        args.record.display(),
        data.info.run_id,
        data.info.n,
        data.ticks.len(),
        sim_time_s,
        if data.truncated.is_some() {
            " (TRUNCATED)"
        } else {
            ""
        }
    );
    for line in control_table(&uavs, gaps) {
        println!("{line}");
    }
    if let Some(t) = data
        .summary
        .as_ref()
        .map(|s| &s.timing)
        .filter(|t| !t.agents.is_empty())
    {
        println!("timing:");
        for (line, _) in crate::monitor::table(t, &[]) {
            println!("{line}");
        }
    } else if !data.timing.is_empty() {
        println!("timing (from the last /timing messages before the cut):");
        for (topic, v) in &data.timing {
            println!(
                "{topic:<18} releases {:>7} misses {:>5} response p99 {:>9.1} µs",
                v["releases"],
                v["misses"],
                v["response_p99_ns"].as_f64().unwrap_or(0.0) / 1e3
            );
        }
    }
    // The monitor's own figures when it finished; else recomputed from what the record holds.
    match &data.summary {
        Some(summary) => print_faults(summary),
        None => {
            for line in fault_lines(&faults, &data.faults, None) {
                println!("{line}");
            }
        }
    }
    for p in &plots {
        println!("plot: {}", p.display());
    }
    ExitCode::SUCCESS
}

/// Draws the plots of a record into `<record>-plots/`.
pub fn plots_of(record: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let data = read(record)?;
    crate::plots::draw(&series_for_plots(&data), &default_plot_dir(record))
}

fn default_plot_dir(record: &Path) -> PathBuf {
    let mut d = record.to_path_buf().into_os_string();
    d.push("-plots");
    PathBuf::from(d)
}

fn series_for_plots(data: &RunData) -> crate::plots::PlotData {
    let s = series(data);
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
    crate::plots::PlotData {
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
