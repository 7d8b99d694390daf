//! The report's plots (PNG, with `plotters`): the paper's Figs. 7–10 and the response-time
//! histograms. Every plot has axis labels with units, one colour per UAV and a legend.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::report::ReportError;

/// Width and height of every plot, px.
pub const SIZE: (u32, u32) = (1024, 768);
/// Most points drawn per series (long runs are thinned evenly).
const MAX_POINTS: usize = 4000;

/// What the plots draw.
pub struct PlotData {
    pub n: usize,
    pub r_d: f64,
    pub phi_d: f64,
    pub t: Vec<f64>,
    pub r: Vec<Vec<f64>>,
    pub phidot: Vec<Vec<f64>>,
    pub gap: Vec<Vec<f64>>,
    pub paths: Vec<Vec<(f64, f64)>>,
    pub target: Vec<(f64, f64)>,
    /// Per UAV: inner-loop and MPC response times, ns.
    pub responses: Vec<[Vec<u64>; 2]>,
    /// Onsets of the run's faults, s: a vertical line on the time plots.
    pub faults: Vec<f64>,
}

fn colour(i: usize) -> RGBColor {
    const PALETTE: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
    ];
    PALETTE[i % PALETTE.len()]
}

fn thin<T: Copy>(v: &[T]) -> impl Iterator<Item = T> + '_ {
    let step = v.len().div_ceil(MAX_POINTS).max(1);
    v.iter()
        .copied()
        .step_by(step)
        .chain(v.last().copied().filter(|_| v.len() % step != 1))
}

fn err(path: &Path, e: impl std::fmt::Display) -> ReportError {
    ReportError::Plot {
        path: path.into(),
        reason: e.to_string(),
    }
}

fn range(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let span = (hi - lo).max(1e-6);
    (lo - pad * span, hi + pad * span)
}

/// Draws every plot into `dir`; returns their paths.
pub fn draw(d: &PlotData, dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    std::fs::create_dir_all(dir).map_err(|e| err(dir, e))?;
    let mut out = vec![xy(d, &dir.join("xy.png"))?];
    let t_end = d.t.last().copied().unwrap_or(1.0).max(1e-3);
    out.push(time_plot(
        &dir.join("radius.png"),
        "Radius (Fig. 8)",
        "r [m]",
        t_end,
        d,
        &d.r,
        d.r_d,
        0.05,
    )?);
    out.push(time_plot(
        &dir.join("phidot.png"),
        "Angular speed (Fig. 9)",
        "φ̇ [rad/s]",
        t_end,
        d,
        &d.phidot,
        d.phi_d,
        0.01,
    )?);
    let want = std::f64::consts::TAU / d.n.max(1) as f64;
    out.push(time_plot(
        &dir.join("gaps.png"),
        "Angle-sorted gaps (Fig. 10)",
        "gap to leader [rad]",
        t_end,
        d,
        &d.gap,
        want,
        0.05,
    )?);
    for (i, r) in d.responses.iter().enumerate() {
        if r[0].is_empty() && r[1].is_empty() {
            continue;
        }
        out.push(histogram(&dir.join(format!("response-{i}.png")), i, r)?);
    }
    Ok(out)
}

fn xy(d: &PlotData, path: &Path) -> Result<PathBuf, ReportError> {
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let all = || d.paths.iter().flatten().chain(d.target.iter());
    let (x0, x1) = range(all().map(|p| p.0), 0.08);
    let (y0, y1) = range(all().map(|p| p.1), 0.08);
    // Equal scales on both axes, as in the paper's Fig. 7.
    let span = (x1 - x0).max(y1 - y0) / 2.0;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "x–y paths and the final formation (Fig. 7)",
            ("sans-serif", 26),
        )
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(
            (cx - span * 4.0 / 3.0)..(cx + span * 4.0 / 3.0),
            (cy - span)..(cy + span),
        )
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("x [m]")
        .y_desc("y [m]")
        .draw()
        .map_err(|e| err(path, e))?;
    for (i, p) in d.paths.iter().enumerate() {
        let c = colour(i);
        // Garbage (non-finite or far out) states are not drawn.
        let p: Vec<(f64, f64)> = p
            .iter()
            .copied()
            .filter(|q| q.0.is_finite() && q.1.is_finite())
            .collect();
        let p = &p;
        chart
            .draw_series(LineSeries::new(thin(p), c.stroke_width(2)))
            .map_err(|e| err(path, e))?
            .label(format!("UAV {i}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3)));
        if let Some(&last) = p.last() {
            chart
                .draw_series(std::iter::once(Circle::new(last, 7, c.filled())))
                .map_err(|e| err(path, e))?;
        }
        if let Some(&first) = p.first() {
            chart
                .draw_series(std::iter::once(Cross::new(first, 6, c.stroke_width(2))))
                .map_err(|e| err(path, e))?;
        }
    }
    if let Some(&(tx, ty)) = d.target.last() {
        let circle: Vec<(f64, f64)> = (0..=180)
            .map(|k| {
                let a = k as f64 / 180.0 * std::f64::consts::TAU;
                (tx + d.r_d * a.cos(), ty + d.r_d * a.sin())
            })
            .collect();
        chart
            .draw_series(LineSeries::new(circle, BLACK.mix(0.4).stroke_width(1)))
            .map_err(|e| err(path, e))?
            .label("R_D about the final target")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.4)));
        // The final formation: the polygon of the final positions, angle-sorted.
        let mut last: Vec<(f64, f64)> = d.paths.iter().filter_map(|p| p.last().copied()).collect();
        last.sort_by(|a, b| {
            (a.1 - ty)
                .atan2(a.0 - tx)
                .total_cmp(&(b.1 - ty).atan2(b.0 - tx))
        });
        if let Some(&first) = last.first() {
            last.push(first);
            chart
                .draw_series(LineSeries::new(last, BLACK.stroke_width(1)))
                .map_err(|e| err(path, e))?
                .label("final formation")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        }
    }
    chart
        .draw_series(LineSeries::new(thin(&d.target), BLACK.stroke_width(2)))
        .map_err(|e| err(path, e))?;
    if let Some(&tg) = d.target.last() {
        chart
            .draw_series(std::iter::once(TriangleMarker::new(tg, 9, BLACK.filled())))
            .map_err(|e| err(path, e))?
            .label("target")
            .legend(|(x, y)| TriangleMarker::new((x + 10, y), 6, BLACK.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))?;
    Ok(path.into())
}

#[allow(clippy::too_many_arguments)]
fn time_plot(
    path: &Path,
    title: &str,
    y_desc: &str,
    t_end: f64,
    d: &PlotData,
    ys: &[Vec<f64>],
    want: f64,
    tol: f64,
) -> Result<PathBuf, ReportError> {
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let (y0, y1) = range(
        ys.iter().flatten().copied().chain([want - tol, want + tol]),
        0.06,
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 26))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(0.0..t_end, y0..y1)
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc(y_desc)
        .draw()
        .map_err(|e| err(path, e))?;
    // The tolerance band of "settled" (DESIGN §4.5).
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(0.0, want - tol), (t_end, want + tol)],
            GREEN.mix(0.15).filled(),
        )))
        .map_err(|e| err(path, e))?
        .label(format!("{want:.3} ± {tol}"))
        .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], GREEN.mix(0.3).filled()));
    for (k, &at) in d.faults.iter().enumerate() {
        let line = chart
            .draw_series(LineSeries::new(
                [(at, y0), (at, y1)],
                RED.mix(0.6).stroke_width(1),
            ))
            .map_err(|e| err(path, e))?;
        if k == 0 {
            line.label("fault onset")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.mix(0.6)));
        }
    }
    for (i, y) in ys.iter().enumerate() {
        let c = colour(i);
        // A UAV's samples while it is absent (invalid or stale) are NaN: not drawn.
        let pts: Vec<(f64, f64)> =
            d.t.iter()
                .copied()
                .zip(y.iter().copied())
                .filter(|p| p.1.is_finite())
                .collect();
        chart
            .draw_series(LineSeries::new(thin(&pts), c.stroke_width(2)))
            .map_err(|e| err(path, e))?
            .label(format!("UAV {i}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))?;
    Ok(path.into())
}

fn histogram(path: &Path, uav: usize, r: &[Vec<u64>; 2]) -> Result<PathBuf, ReportError> {
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    // Bins of 1/100 of the 99.9th percentile, so that one outlier does not squash the rest.
    let mut all: Vec<u64> = r.iter().flatten().copied().collect();
    all.sort_unstable();
    let p999 = all[((all.len() as f64 * 0.999) as usize).min(all.len() - 1)].max(1000) as f64 / 1e3;
    let bin = p999 / 100.0;
    let bins = 101usize;
    let mut counts = [vec![0u64; bins], vec![0u64; bins]];
    for (k, v) in r.iter().enumerate() {
        for &ns in v {
            let b = ((ns as f64 / 1e3 / bin) as usize).min(bins - 1);
            counts[k][b] += 1;
        }
    }
    let top = counts.iter().flatten().copied().max().unwrap_or(1).max(1);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("Response time, agent {uav} (state publish → setpoint publish)"),
            ("sans-serif", 24),
        )
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(0.0..(bin * bins as f64), 0u64..(top + top / 10 + 1))
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("response time [µs] (last bin: ≥ p99.9)")
        .y_desc("setpoints")
        .draw()
        .map_err(|e| err(path, e))?;
    for (k, (name, c)) in [("inner loop", colour(0)), ("MPC release", colour(1))]
        .into_iter()
        .enumerate()
    {
        let pts: Vec<(f64, u64)> = counts[k]
            .iter()
            .enumerate()
            .map(|(b, &n)| ((b as f64 + 0.5) * bin, n))
            .collect();
        chart
            .draw_series(pts.iter().map(|&(x, n)| {
                Rectangle::new(
                    [(x - bin * 0.45, 0), (x + bin * 0.45, n)],
                    c.mix(0.55).filled(),
                )
            }))
            .map_err(|e| err(path, e))?
            .label(format!("{name} ({} setpoints)", r[k].len()))
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], c.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))?;
    Ok(path.into())
}
