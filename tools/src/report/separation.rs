//! Separation from the record: each UAV's and the swarm's least distance to another over the
//! run, the near misses, and `separation.png`, the swarm's least pairwise distance over time
//! with d_min. Computed as the monitor computes its summary ([`SeparationMetrics`]: a grid, O(N)
//! per tick), so N = 1000 records stay fast.

use std::path::{Path, PathBuf};

use encircle_record::metrics::{Separation, SeparationMetrics};
use encircle_runtime::msg::{SwarmState, MAX_UAVS};
use encircle_runtime::scenario::ScenarioSource;
use plotters::prelude::*;

use super::plots::{draw_onsets, err, finish, range, SIZE};
use super::{fill, ReportError, RunData};

/// The run's `controller.d_min`: from its resolved scenario, else from the summary (0: off, or
/// not known).
pub(super) fn d_min(data: &RunData) -> f64 {
    ScenarioSource::from_str("record", &data.info.scenario)
        .and_then(|s| s.load())
        .map(|s| s.d_min())
        .ok()
        .or_else(|| data.summary.as_ref().map(|s| s.separation.d_min_m))
        .unwrap_or(0.0)
}

/// The separation figures of the record, and per tick the swarm's least pairwise distance
/// (NaN where fewer than two UAVs count).
pub(super) fn separation(data: &RunData) -> (Separation, Vec<f64>) {
    let n = data.info.n;
    let mut m = SeparationMetrics::new(n, d_min(data));
    let mut state = Box::new(SwarmState::default());
    state.n = n.min(MAX_UAVS) as u32;
    let least = data
        .ticks
        .iter()
        .map(|tick| {
            fill(&mut state, tick);
            m.observe(&state).unwrap_or(f64::NAN)
        })
        .collect();
    (m.results(), least)
}

/// At most 4000 points of `pts`: of each run of consecutive points, the lowest, so thinning a
/// long run never hides a close pass.
fn lowest(pts: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let step = pts.len().div_ceil(4000).max(1);
    pts.chunks(step)
        .filter_map(|c| c.iter().copied().min_by(|a, b| a.1.total_cmp(&b.1)))
        .collect()
}

/// `separation.png`: the swarm's least pairwise distance over time, d_min as a line, and the
/// faults' onsets.
pub(super) fn draw(data: &RunData, faults: &[f64], dir: &Path) -> Result<PathBuf, ReportError> {
    let path = dir.join("separation.png");
    let (sep, least) = separation(data);
    let t: Vec<f64> = data.ticks.iter().map(|k| k.t).collect();
    let t_end = t.last().copied().unwrap_or(1.0).max(1e-3);
    let root = BitMapBackend::new(&path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&path, e))?;
    let (_, top) = range(least.iter().copied().chain([sep.d_min_m]), 0.08);
    let mut chart = ChartBuilder::on(&root)
        .caption("Least distance between any two UAVs", ("sans-serif", 26))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(0.0..t_end, 0.0..top.max(1e-3))
        .map_err(|e| err(&path, e))?;
    chart
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc("min pairwise distance [m]")
        .draw()
        .map_err(|e| err(&path, e))?;
    if sep.d_min_m > 0.0 {
        chart
            .draw_series(LineSeries::new(
                [(0.0, sep.d_min_m), (t_end, sep.d_min_m)],
                RED.stroke_width(2),
            ))
            .map_err(|e| err(&path, e))?
            .label(format!("d_min = {} m", sep.d_min_m))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
    }
    draw_onsets(&mut chart, faults, (0.0, top), &path)?;
    let pts: Vec<(f64, f64)> = t
        .iter()
        .copied()
        .zip(least.iter().copied())
        .filter(|p| p.1.is_finite())
        .collect();
    let blue = RGBColor(31, 119, 180);
    chart
        .draw_series(LineSeries::new(lowest(&pts), blue.stroke_width(2)))
        .map_err(|e| err(&path, e))?
        .label("swarm")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], blue.stroke_width(3)));
    finish(chart, &root, &path)
}
