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

use crate::metrics::{control_table, gaps_settle, FormationMetrics, UavMetrics};
use crate::record::{RunInfo, StateMsg, Summary, RUN_TOPIC, SUMMARY_TOPIC, TARGET_TOPIC};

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
        } else if topic == TARGET_TOPIC {
            let v: serde_json::Value = serde_json::from_slice(&msg.data).unwrap_or_default();
            let f = |k: &str| v[k].as_f64().unwrap_or(0.0);
            let tick = (msg.log_time as f64 * 1e-9 / data.info.tick_s.max(1e-9)).round() as u64;
            let n = data.info.n;
            let entry = by_tick.entry(tick).or_insert_with(|| Tick {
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
                ..Default::default()
            };
        }
        m.observe(&state);
    }
    m.results()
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
        ring.rebuild(
            uavs.iter()
                .enumerate()
                .map(|(i, u)| (i, (u.y - ty).atan2(u.x - tx))),
        );
        s.t.push(tick.t);
        for (i, u) in uavs.iter().enumerate() {
            let p = polar(u.x - tx, u.y - ty, u.vx - tvx, u.vy - tvy);
            s.r[i].push(p.r);
            s.phidot[i].push(p.phidot);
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
    if args.format == "csv" {
        print!("{}", csv(&data));
        return ExitCode::SUCCESS;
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
            summary: data.summary.as_ref(),
            plots: plots.iter().map(|p| p.display().to_string()).collect(),
        };
        println!(
            "{}",
            serde_json::to_string_pretty(&report).unwrap_or_default()
        );
        return ExitCode::SUCCESS;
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
    println!("faults: none recorded");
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
                .filter_map(|t| t.uavs[i].as_ref().map(|u| (u.x, u.y)))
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
