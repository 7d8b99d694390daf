//! The report's plots (PNG, with `plotters`): the paper's Figs. 7–10 and the response-time
//! histograms. Every plot has axis labels with units, one colour per UAV and a legend.

use std::path::{Path, PathBuf};

use plotters::coord::types::{RangedCoordf64, RangedCoordu64};
use plotters::coord::{CoordTranslate, Shift};
use plotters::prelude::*;

use encircle_record::metrics::{tolerance_text as tol_text, Tolerances};
use std::f64::consts::TAU;

use super::ReportError;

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
    /// Per UAV i: the angle from UAV i to UAV i + 1 (mod N) about the target, in [0, 2π), rad
    /// (the paper's Fig. 13 separation between consecutive UAVs).
    pub separation: Vec<Vec<f64>>,
    /// The tactic's starts and stops, sim s (`tactic_started`, `tactic_stopped` on `/fault`),
    /// in order; the first start later than 0 makes the experiment's plots.
    pub starts: Vec<f64>,
    pub stops: Vec<f64>,
}

/// The experiment's plots (the paper's Figs. 11–13), drawn when the tactic started later than
/// at 0: radius, angular speed and separation between consecutive UAVs, on a time axis from the
/// first start, with this much of the wait before it shown, s.
const BEFORE_START_S: f64 = 5.0;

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

pub(super) fn thin<T: Copy>(v: &[T]) -> impl Iterator<Item = T> + '_ {
    let step = v.len().div_ceil(MAX_POINTS).max(1);
    v.iter()
        .copied()
        .step_by(step)
        .chain(v.last().copied().filter(|_| v.len() % step != 1))
}

pub(super) fn err(path: &Path, e: impl std::fmt::Display) -> ReportError {
    ReportError::Plot {
        path: path.into(),
        reason: e.to_string(),
    }
}

pub(super) fn range(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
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

/// One of the time plots (Figs. 8–10): per UAV one series over t, and the bands `want ± tol` in
/// which a UAV counts as settled, each over its stretch of time.
struct TimePlot<'a> {
    file: &'a str,
    title: &'a str,
    y_desc: &'a str,
    ys: &'a [Vec<f64>],
    /// (from, to, want), s and the series' unit.
    bands: Vec<(f64, f64, f64)>,
    band_label: String,
    /// The tolerance of a band, from its desired value (docs/ARCHITECTURE.md §4.5).
    tol: fn(f64) -> f64,
    /// Sim time drawn at x = 0 (the tactic's start on the experiment's plots), s.
    shift: f64,
}

impl TimePlot<'_> {
    /// The lower and upper edge of every band.
    fn band_edges(&self) -> impl Iterator<Item = f64> + '_ {
        let tol = self.tol;
        self.bands
            .iter()
            .flat_map(move |b| [b.2 - tol(b.2), b.2 + tol(b.2)])
    }
}

/// The stretches of constant live count of the gap series (a UAV is in the formation at a
/// sample when its gap is finite), each with its desired gap 2π/n_live: (from, to, 2π/n), s and
/// rad. A stretch with no UAV in the formation has no band; with no samples, one band of 2π/`n`.
fn gap_bands(t: &[f64], gap: &[Vec<f64>], n: usize, t_end: f64) -> Vec<(f64, f64, f64)> {
    let live = |k: usize| {
        gap.iter()
            .filter(|g| g.get(k).is_some_and(|v| v.is_finite()))
            .count()
    };
    let want = |n: usize| TAU / n as f64;
    if t.is_empty() {
        return vec![(0.0, t_end, want(n.max(1)))];
    }
    let mut out = Vec::new();
    let mut start = (0.0, live(0));
    for (k, &t_k) in t.iter().enumerate().skip(1) {
        let n_k = live(k);
        if n_k != start.1 {
            if start.1 > 0 {
                out.push((start.0, t_k, want(start.1)));
            }
            start = (t_k, n_k);
        }
    }
    if start.1 > 0 {
        out.push((start.0, t_end, want(start.1)));
    }
    out
}

/// Draws every plot into `dir`; returns their paths.
pub fn draw(d: &PlotData, dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    std::fs::create_dir_all(dir).map_err(|e| err(dir, e))?;
    let mut out = vec![xy(d, &dir.join("xy.png"))?];
    let t_end = d.t.last().copied().unwrap_or(1.0).max(1e-3);
    let time_plots = [
        TimePlot {
            file: "radius.png",
            title: "Radius (Fig. 8)",
            y_desc: "r [m]",
            ys: &d.r,
            bands: vec![(0.0, t_end, d.r_d)],
            band_label: format!("{:.3} ± {}", d.r_d, tol_text(Tolerances::radius(d.r_d))),
            tol: Tolerances::radius,
            shift: 0.0,
        },
        TimePlot {
            file: "phidot.png",
            title: "Angular speed (Fig. 9)",
            y_desc: "φ̇ [rad/s]",
            ys: &d.phidot,
            bands: vec![(0.0, t_end, d.phi_d)],
            band_label: format!("{:.3} ± {}", d.phi_d, tol_text(Tolerances::phidot(d.phi_d))),
            tol: Tolerances::phidot,
            shift: 0.0,
        },
        TimePlot {
            file: "gaps.png",
            title: "Angle-sorted gaps (Fig. 10)",
            y_desc: "gap to leader [rad]",
            ys: &d.gap,
            bands: gap_bands(&d.t, &d.gap, d.n, t_end),
            band_label: format!(
                "2π/n_live ± {} (UAVs in the formation)",
                tol_text(Tolerances::gap(TAU / d.n.max(1) as f64))
            ),
            tol: Tolerances::gap,
            shift: 0.0,
        },
    ];
    for p in &time_plots {
        out.push(time_plot(&dir.join(p.file), p, (0.0, t_end), d)?);
    }
    if let Some(&start) = d.starts.first().filter(|s| **s > 0.0) {
        out.extend(experiment(d, dir, start, t_end)?);
    }
    for (i, r) in d.responses.iter().enumerate() {
        if r[0].is_empty() && r[1].is_empty() {
            continue;
        }
        out.push(histogram(&dir.join(format!("response-{i}.png")), i, r)?);
    }
    Ok(out)
}

/// The experiment's Figs. 11–13 (`experiment-radius.png`, `experiment-phidot.png`,
/// `experiment-separation.png`): the time axis starts at the tactic's first start, marked with
/// its stops and restarts.
fn experiment(
    d: &PlotData,
    dir: &Path,
    start: f64,
    t_end: f64,
) -> Result<Vec<PathBuf>, ReportError> {
    let from = -BEFORE_START_S.min(start);
    let x = (from, (t_end - start).max(1e-3));
    let plot = |file, title, y_desc, ys, want: f64, label: String, tol: fn(f64) -> f64| TimePlot {
        file,
        title,
        y_desc,
        ys,
        bands: vec![(from + start, t_end, want)],
        band_label: label,
        tol,
        shift: start,
    };
    let sep = TAU / d.n.max(1) as f64;
    let plots = [
        plot(
            "experiment-radius.png",
            "Radius from the start (Fig. 11)",
            "r [m]",
            &d.r,
            d.r_d,
            format!("{:.3} ± {}", d.r_d, tol_text(Tolerances::radius(d.r_d))),
            Tolerances::radius,
        ),
        plot(
            "experiment-phidot.png",
            "Angular speed from the start (Fig. 12)",
            "φ̇ [rad/s]",
            &d.phidot,
            d.phi_d,
            format!("{:.3} ± {}", d.phi_d, tol_text(Tolerances::phidot(d.phi_d))),
            Tolerances::phidot,
        ),
        plot(
            "experiment-separation.png",
            "Separation between consecutive UAVs, i → i + 1 (Fig. 13)",
            "separation [rad]",
            &d.separation,
            sep,
            format!("2π/{} ± {}", d.n, tol_text(Tolerances::gap(sep))),
            Tolerances::gap,
        ),
    ];
    plots
        .iter()
        .map(|p| time_plot(&dir.join(p.file), p, x, d))
        .collect()
}

/// A chart whose axes are both f64.
pub(super) type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draws the legend of `chart` and writes the file.
pub(super) fn finish<'a, CT: CoordTranslate>(
    mut chart: ChartContext<'a, BitMapBackend<'a>, CT>,
    root: &DrawingArea<BitMapBackend<'a>, Shift>,
    path: &Path,
) -> Result<PathBuf, ReportError> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))?;
    Ok(path.into())
}

/// Fig. 7: the x–y paths, the final formation and the target.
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
        draw_path(&mut chart, i, p, path)?;
    }
    if let Some(&target) = d.target.last() {
        draw_formation(&mut chart, d, target, path)?;
    }
    draw_target(&mut chart, d, path)?;
    finish(chart, &root, path)
}

/// UAV `i`'s path, a cross where it starts and a dot where it ends.
fn draw_path(
    chart: &mut Chart,
    i: usize,
    p: &[(f64, f64)],
    path: &Path,
) -> Result<(), ReportError> {
    let c = colour(i);
    // Garbage (non-finite or far out) states are not drawn.
    let p: Vec<(f64, f64)> = p
        .iter()
        .copied()
        .filter(|q| q.0.is_finite() && q.1.is_finite())
        .collect();
    chart
        .draw_series(LineSeries::new(thin(&p), c.stroke_width(2)))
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
    Ok(())
}

/// The circle of radius R_D about the final target, and the polygon of the final positions,
/// angle-sorted.
fn draw_formation(
    chart: &mut Chart,
    d: &PlotData,
    (tx, ty): (f64, f64),
    path: &Path,
) -> Result<(), ReportError> {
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
    Ok(())
}

/// The target's path, and a triangle where it ends.
fn draw_target(chart: &mut Chart, d: &PlotData, path: &Path) -> Result<(), ReportError> {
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
    Ok(())
}

/// A time plot over `x0..x1` (s after `p.shift`): its settled band, the faults' onsets, the
/// tactic's starts and stops on a shifted plot, and one series per UAV.
fn time_plot(
    path: &Path,
    p: &TimePlot,
    (x0, x1): (f64, f64),
    d: &PlotData,
) -> Result<PathBuf, ReportError> {
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let (tol, shift) = (p.tol, p.shift);
    let shown = |t: f64| t - shift >= x0;
    let (y0, y1) = range(
        p.ys.iter()
            .flat_map(|y| {
                d.t.iter()
                    .zip(y)
                    .filter(|(t, _)| shown(**t))
                    .map(|(_, v)| *v)
            })
            .chain(p.band_edges()),
        0.06,
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(p.title, ("sans-serif", 26))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| err(path, e))?;
    let x_desc = if shift > 0.0 {
        format!("t − {shift:.1} s (since the tactic started) [s]")
    } else {
        "t [s]".into()
    };
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(p.y_desc)
        .draw()
        .map_err(|e| err(path, e))?;
    // The tolerance bands of "settled" (docs/ARCHITECTURE.md §4.5).
    chart
        .draw_series(p.bands.iter().map(|&(a, b, want)| {
            Rectangle::new(
                [(a - shift, want - tol(want)), (b - shift, want + tol(want))],
                GREEN.mix(0.15).filled(),
            )
        }))
        .map_err(|e| err(path, e))?
        .label(p.band_label.as_str())
        .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], GREEN.mix(0.3).filled()));
    let at = |v: &[f64]| -> Vec<f64> { v.iter().map(|t| t - shift).collect() };
    draw_onsets(&mut chart, &at(&d.faults), (y0, y1), path)?;
    if shift > 0.0 {
        let marks = [
            ("tactic start", &d.starts, BLUE),
            ("tactic stop", &d.stops, BLACK),
        ];
        for (label, times, c) in marks {
            draw_marks(&mut chart, &at(times), (y0, y1), label, c, path)?;
        }
    }
    for (i, y) in p.ys.iter().enumerate() {
        let c = colour(i);
        // A UAV's samples while it is absent (invalid or stale) are NaN: not drawn.
        let pts: Vec<(f64, f64)> =
            d.t.iter()
                .map(|t| t - shift)
                .zip(y.iter().copied())
                .filter(|p| p.0 >= x0 && p.1.is_finite())
                .collect();
        chart
            .draw_series(LineSeries::new(thin(&pts), c.stroke_width(2)))
            .map_err(|e| err(path, e))?
            .label(format!("UAV {i}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3)));
    }
    finish(chart, &root, path)
}

/// A dashed vertical line at each of `times`, across `y0..y1`; one legend entry for all.
fn draw_marks(
    chart: &mut Chart,
    times: &[f64],
    (y0, y1): (f64, f64),
    label: &str,
    c: RGBColor,
    path: &Path,
) -> Result<(), ReportError> {
    for (k, &at) in times.iter().enumerate() {
        let style = c.stroke_width(2);
        let line = chart
            .draw_series(DashedLineSeries::new([(at, y0), (at, y1)], 8, 6, style))
            .map_err(|e| err(path, e))?;
        if k == 0 {
            line.label(label.to_string())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
        }
    }
    Ok(())
}

/// A vertical line at each fault's onset, across `y0..y1`; one legend entry for all.
pub(super) fn draw_onsets(
    chart: &mut Chart,
    faults: &[f64],
    (y0, y1): (f64, f64),
    path: &Path,
) -> Result<(), ReportError> {
    for (k, &at) in faults.iter().enumerate() {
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
    Ok(())
}

/// The response times of one agent, inner loop and MPC releases.
fn histogram(path: &Path, uav: usize, r: &[Vec<u64>; 2]) -> Result<PathBuf, ReportError> {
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
    let caption = format!("Response time, agent {uav} (state publish → setpoint publish)");
    let axes = Axes {
        caption: &caption,
        x: "response time [µs] (last bin: ≥ p99.9)",
        y: "setpoints",
        width: bin * bins as f64,
        top: counts.iter().flatten().copied().max().unwrap_or(1).max(1),
    };
    bar_chart(path, &axes, |chart| {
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
        Ok(())
    })
}

/// The frame of a histogram: its caption, axis names, the x extent and the tallest bar.
struct Axes<'a> {
    caption: &'a str,
    x: &'a str,
    y: &'a str,
    width: f64,
    top: u64,
}

/// Draws a histogram at `path`: the frame of `a`, the bars `bars` draws, and the legend.
fn bar_chart(
    path: &Path,
    a: &Axes<'_>,
    bars: impl FnOnce(
        &mut ChartContext<'_, BitMapBackend<'_>, Cartesian2d<RangedCoordf64, RangedCoordu64>>,
    ) -> Result<(), ReportError>,
) -> Result<PathBuf, ReportError> {
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(a.caption, ("sans-serif", 24))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(0.0..a.width, 0u64..(a.top + a.top / 10 + 1))
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc(a.x)
        .y_desc(a.y)
        .draw()
        .map_err(|e| err(path, e))?;
    bars(&mut chart)?;
    finish(chart, &root, path)
}

/// The bin width (s) and each kind's counts over `bins` bins from 0 to the longest recovery.
fn recovery_bins(kinds: &[(String, Vec<f64>)], bins: usize) -> (f64, Vec<Vec<u64>>) {
    let top_s = kinds
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .fold(0.0f64, f64::max)
        .max(0.1);
    let bin = top_s / (bins - 1) as f64;
    let counts = kinds
        .iter()
        .map(|(_, v)| {
            let mut c = vec![0u64; bins];
            for &t in v {
                c[((t / bin) as usize).min(bins - 1)] += 1;
            }
            c
        })
        .collect();
    (bin, counts)
}

/// Recovery times of a campaign's faults, a series of bars per fault kind.
pub fn recovery_histogram(
    path: &Path,
    kinds: &[(String, Vec<f64>)],
) -> Result<PathBuf, ReportError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| err(path, e))?;
    }
    let bins = 40;
    let (bin, counts) = recovery_bins(kinds, bins);
    let axes = Axes {
        caption: "Recovery time per fault kind (campaign)",
        x: "recovery time [s] (onset → formation back within tolerances)",
        y: "faults",
        width: bin * bins as f64,
        top: counts.iter().flatten().copied().max().unwrap_or(1).max(1),
    };
    let width = bin / kinds.len().max(1) as f64;
    bar_chart(path, &axes, |chart| {
        for (k, ((name, v), c)) in kinds.iter().zip(&counts).enumerate() {
            let colour = colour(k);
            let left = |b: usize| b as f64 * bin + k as f64 * width;
            chart
                .draw_series(
                    c.iter()
                        .enumerate()
                        .filter(|(_, n)| **n > 0)
                        .map(|(b, &n)| {
                            Rectangle::new(
                                [(left(b), 0), (left(b) + width * 0.9, n)],
                                colour.mix(0.7).filled(),
                            )
                        }),
                )
                .map_err(|e| err(path, e))?
                .label(format!("{name} ({} recovered)", v.len()))
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 20, y + 5)], colour.filled())
                });
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    #[test]
    fn recovery_bins_span_the_longest_recovery() {
        let kinds = vec![
            ("a".to_string(), vec![0.0, 3.9, 4.0]),
            ("b".to_string(), vec![2.0]),
        ];
        let (bin, counts) = recovery_bins(&kinds, 5);
        assert_eq!(bin, 1.0);
        assert_eq!(counts, vec![vec![1, 0, 0, 1, 1], vec![0, 0, 1, 0, 0]]);
        let (_, none) = recovery_bins(&[], 5);
        assert!(none.is_empty());
    }

    #[test]
    fn the_gap_band_follows_the_live_count() {
        // Four UAVs; UAV 1 is out of the formation over samples 2..4, then back.
        let t: Vec<f64> = (0..6).map(f64::from).collect();
        let mut gap = vec![vec![1.0; 6]; 4];
        gap[1][2] = f64::NAN;
        gap[1][3] = f64::NAN;
        let bands = gap_bands(&t, &gap, 4, 5.0);
        assert_eq!(
            bands,
            vec![
                (0.0, 2.0, TAU / 4.0),
                (2.0, 4.0, TAU / 3.0),
                (4.0, 5.0, TAU / 4.0)
            ]
        );
        // No UAV in the formation: no band there; no samples: the band of N.
        let none = vec![vec![f64::NAN, 1.0]];
        assert_eq!(gap_bands(&[0.0, 1.0], &none, 1, 2.0), vec![(1.0, 2.0, TAU)]);
        assert_eq!(gap_bands(&[], &[], 3, 1.0), vec![(0.0, 1.0, TAU / 3.0)]);
    }
}
