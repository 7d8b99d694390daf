//! Control metrics of a run (docs/ARCHITECTURE.md §4.5): settle times and final errors, per UAV. Pure: fed one
//! state sample at a time, by the recorder during a run and by tests and reports afterwards.

use encircle_runtime::geometry::{polar, Ring};
use encircle_runtime::grid::Grid;
use encircle_runtime::msg::{flags, SwarmState, UavState, MAX_POSITION, MAX_UAVS};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The paper case's tolerances of "settled" (docs/ARCHITECTURE.md §4.5): |r − R_D| in m,
/// |φ̇ − φ_D| in rad/s, |gap − 2π/N| in rad. [`Tolerances`] tightens them for finer formations.
pub const TOL_R: f64 = 0.05;
pub const TOL_PHIDOT: f64 = 0.01;
pub const TOL_GAP: f64 = 0.05;

/// The fraction of the formation's own scale (R_D, |φ_D|, the spacing 2π/N) that a tolerance
/// never exceeds.
pub const TOL_FRACTION: f64 = 0.1;

/// What "settled" means for one formation (docs/ARCHITECTURE.md §4.5): each tolerance is the
/// paper case's ([`TOL_R`], [`TOL_PHIDOT`], [`TOL_GAP`]) or [`TOL_FRACTION`] of the quantity it
/// bounds, whichever is tighter. So a figure means the same at any N: the paper case (R_D = 1.5 m,
/// φ_D = 0.15 rad/s, N = 3) and every formation up to N = 12 keep 0.05 m, 0.01 rad/s and
/// 0.05 rad, while `scale-1000.toml` (R_D = 200 m, φ_D = 0.005 rad/s, spacing 6.3·10⁻³ rad)
/// gets 0.05 m, 5·10⁻⁴ rad/s and 6.3·10⁻⁴ rad, where the paper's would hold at t = 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Tolerances {
    /// Bound of |r − R_D|, m.
    pub radius_m: f64,
    /// Bound of |φ̇ − φ_D|, rad/s.
    pub phidot_rad_s: f64,
    /// Bound of |gap − 2π/N| with all N UAVs in the formation, rad; with n_live of them it is
    /// [`Tolerances::gap`] of 2π/n_live.
    pub gap_rad: f64,
}

/// Records from before the tolerances scaled used the paper case's everywhere.
impl Default for Tolerances {
    fn default() -> Self {
        Self {
            radius_m: TOL_R,
            phidot_rad_s: TOL_PHIDOT,
            gap_rad: TOL_GAP,
        }
    }
}

impl Tolerances {
    /// The tolerances of N UAVs at radius `r_d` (m) and angular speed `phi_d` (rad/s).
    pub fn new(n: usize, r_d: f64, phi_d: f64) -> Self {
        Self {
            radius_m: Self::radius(r_d),
            phidot_rad_s: Self::phidot(phi_d),
            gap_rad: Self::gap(spacing(n)),
        }
    }

    /// The radius tolerance around `r_d`, m.
    pub fn radius(r_d: f64) -> f64 {
        tighter(TOL_R, r_d)
    }

    /// The angular-speed tolerance around `phi_d`, rad/s.
    pub fn phidot(phi_d: f64) -> f64 {
        tighter(TOL_PHIDOT, phi_d)
    }

    /// The gap tolerance around a desired gap of `spacing` (2π/n_live), rad.
    pub fn gap(spacing: f64) -> f64 {
        tighter(TOL_GAP, spacing)
    }

    /// The three as one line: what the settle times are measured against.
    pub fn line(&self) -> String {
        format!(
            "settled: |r−R_D| < {} m, |φ̇−φ_D| < {} rad/s, |gap−2π/N| < {} rad, to the end \
             (the paper's tolerances, or {} of R_D, φ_D and 2π/N where that is tighter)",
            tolerance_text(self.radius_m),
            tolerance_text(self.phidot_rad_s),
            tolerance_text(self.gap_rad),
            TOL_FRACTION
        )
    }
}

/// The even spacing of `n` UAVs, 2π/n rad (2π for none).
fn spacing(n: usize) -> f64 {
    std::f64::consts::TAU / n.max(1) as f64
}

/// `absolute`, or TOL_FRACTION of |scale| where that is smaller (a zero scale, such as φ_D = 0,
/// has no fraction to offer and keeps `absolute`).
fn tighter(absolute: f64, scale: f64) -> f64 {
    let part = TOL_FRACTION * scale.abs();
    if part > 0.0 && part < absolute {
        part
    } else {
        absolute
    }
}

/// A tolerance as printed: two decimals down to 0.01, else two significant digits.
pub fn tolerance_text(v: f64) -> String {
    if v >= 0.01 {
        format!("{v:.2}")
    } else {
        format!("{v:.1e}")
    }
}

/// The first time after which a condition holds to the end of the run.
#[derive(Debug, Clone, Copy, Default)]
pub struct Settle {
    /// Start of the current run of good samples, if the newest sample is good.
    since: Option<f64>,
    seen: bool,
}

impl Settle {
    pub fn observe(&mut self, t: f64, ok: bool) {
        self.seen = true;
        if !ok {
            self.since = None;
        } else if self.since.is_none() {
            self.since = Some(t);
        }
    }

    /// The settle time, or `None` if the condition does not hold at the end.
    pub fn time(&self) -> Option<f64> {
        if self.seen {
            self.since
        } else {
            None
        }
    }
}

/// Per-UAV results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct UavMetrics {
    pub uav: usize,
    pub settle_radius_s: Option<f64>,
    pub settle_phidot_s: Option<f64>,
    pub settle_gap_s: Option<f64>,
    /// The errors of the UAV's last live sample (always finite: a UAV whose state is removed,
    /// invalid or stale keeps the errors it had when it was last in the formation).
    pub final_radius_error_m: f64,
    pub final_phidot_error_rad_s: f64,
    pub final_gap_error_rad: f64,
    /// Whether the UAV was in the formation (live: not removed, valid, fresh) at the end. A UAV
    /// that is not has no settle time.
    #[serde(default = "yes")]
    pub live: bool,
}

fn yes() -> bool {
    true
}

impl Default for UavMetrics {
    fn default() -> Self {
        Self {
            uav: 0,
            settle_radius_s: None,
            settle_phidot_s: None,
            settle_gap_s: None,
            final_radius_error_m: 0.0,
            final_phidot_error_rad_s: 0.0,
            final_gap_error_rad: 0.0,
            live: true,
        }
    }
}

/// The formation at one sample, over its live UAVs.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FormationSample {
    /// Sim time, s.
    pub t: f64,
    /// UAVs in the formation: active, not removed, valid and fresh (`UavState::is_live`).
    pub n_live: usize,
    /// The largest |r − R_D|, |φ̇ − φ_D| and |gap − 2π/n_live| over the live UAVs (0 when none).
    pub worst: [f64; 3],
    /// Every live UAV is within the tolerances (false when there is none).
    pub ok: bool,
}

/// Feeds on state samples; all memory is allocated in [`FormationMetrics::new`].
///
/// Only live UAVs ([`UavState::is_live`](encircle_runtime::msg::UavState::is_live)) count: the
/// gaps are those of the angle-sorted live UAVs against 2π/n_live, and a removed, invalid or
/// stale UAV contributes no error at all (so garbage never turns a metric into NaN). A UAV that
/// is not live at a sample breaks its own settle stretch.
pub struct FormationMetrics {
    r_d: f64,
    phi_d: f64,
    /// The tolerances at N; the gap's follows n_live sample by sample.
    tol: Tolerances,
    ring: Ring,
    uavs: Vec<UavMetrics>,
    settle: Vec<[Settle; 3]>,
    formation: Settle,
    last: FormationSample,
    /// Sim time of the tactic's first start (the first sample not flagged `WAITING`), s.
    started: Option<f64>,
    pub samples: u64,
    pub last_t: f64,
}

impl FormationMetrics {
    pub fn new(n: usize, r_d: f64, phi_d: f64) -> Self {
        Self {
            r_d,
            phi_d,
            tol: Tolerances::new(n, r_d, phi_d),
            ring: Ring::with_capacity(MAX_UAVS),
            uavs: (0..n)
                .map(|uav| UavMetrics {
                    uav,
                    live: false,
                    ..Default::default()
                })
                .collect(),
            settle: vec![[Settle::default(); 3]; n],
            formation: Settle::default(),
            last: FormationSample::default(),
            started: None,
            samples: 0,
            last_t: 0.0,
        }
    }

    /// Takes one sample. Before the tactic's first start (samples flagged `WAITING`) nothing
    /// counts as settled, so that settle times are measured from the start.
    pub fn observe(&mut self, state: &SwarmState) -> FormationSample {
        let t = state.t_ns as f64 / 1e9;
        if self.started.is_none() && !state.is_waiting() {
            self.started = Some(t);
        }
        let before_start = self.started.is_none();
        let tg = &state.target;
        let uavs = state.active();
        self.ring.rebuild(
            uavs.iter()
                .enumerate()
                .filter(|(_, u)| u.is_live(state.tick))
                .map(|(i, u)| (i, (u.y - tg.y).atan2(u.x - tg.x))),
        );
        let n_live = self.ring.len();
        let want_gap = spacing(n_live);
        let tol = [
            self.tol.radius_m,
            self.tol.phidot_rad_s,
            Tolerances::gap(want_gap),
        ];
        let mut worst = [0.0f64; 3];
        let mut ok = n_live > 0;
        for (i, u) in uavs.iter().enumerate().take(self.uavs.len()) {
            let m = &mut self.uavs[i];
            let s = &mut self.settle[i];
            let Some(nb) = self.ring.neighbours(i) else {
                m.live = false;
                for k in s.iter_mut() {
                    k.observe(t, false);
                }
                continue;
            };
            m.live = true;
            let p = polar(u.x - tg.x, u.y - tg.y, u.vx - tg.vx, u.vy - tg.vy);
            let e = [
                (p.r - self.r_d).abs(),
                (p.phidot - self.phi_d).abs(),
                (nb.d_lead - want_gap).abs(),
            ];
            let finals = [
                &mut m.final_radius_error_m,
                &mut m.final_phidot_error_rad_s,
                &mut m.final_gap_error_rad,
            ];
            for (k, f) in finals.into_iter().enumerate() {
                // Non-finite only at r = 0 (φ̇ undefined): not within tolerance, not an error value.
                let good = e[k].is_finite() && e[k] < tol[k];
                s[k].observe(t, good && !before_start);
                ok &= good;
                if e[k].is_finite() {
                    *f = e[k];
                    worst[k] = worst[k].max(e[k]);
                }
            }
        }
        self.formation.observe(t, ok && !before_start);
        self.samples += 1;
        self.last_t = t;
        self.last = FormationSample {
            t,
            n_live,
            worst,
            ok,
        };
        self.last
    }

    /// What "settled" means here: the tolerances at N.
    pub fn tolerances(&self) -> Tolerances {
        self.tol
    }

    /// The newest sample's formation figures.
    pub fn last(&self) -> FormationSample {
        self.last
    }

    /// The worst current errors over the live UAVs: |r − R_D|, |φ̇ − φ_D|, |gap − 2π/n_live|.
    pub fn worst_now(&self) -> [f64; 3] {
        self.last.worst
    }

    /// When the whole formation (every live UAV, all three tolerances) settled for good, s
    /// after the tactic's start.
    pub fn formation_settle(&self) -> Option<f64> {
        self.since_start(self.formation.time())
    }

    /// Sim time of the tactic's first start, s; `None` while it has not started.
    pub fn started(&self) -> Option<f64> {
        self.started
    }

    /// A settle instant as a settle time: s after the start (the start is 0 unless the run
    /// began waiting).
    fn since_start(&self, t: Option<f64>) -> Option<f64> {
        Some(t? - self.started?)
    }

    /// Per UAV, the settle times (s after the tactic's start) and final errors.
    pub fn results(&self) -> Vec<UavMetrics> {
        self.uavs
            .iter()
            .zip(&self.settle)
            .map(|(m, s)| UavMetrics {
                settle_radius_s: self.since_start(s[0].time()),
                settle_phidot_s: self.since_start(s[1].time()),
                settle_gap_s: self.since_start(s[2].time()),
                ..m.clone()
            })
            .collect()
    }
}

/// Faults whose recovery a [`RecoveryBook`] tracks; later ones are recorded but not tracked.
pub const MAX_TRACKED_FAULTS: usize = 256;

/// How the formation came back after one fault.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Recovery {
    /// From the onset until the formation is back within the tolerances of docs/ARCHITECTURE.md §4.5 and stays
    /// there until the next fault's onset or the end of the run, s; `None` if it never is.
    pub recovery_s: Option<f64>,
    /// The largest errors over the live UAVs during [onset, recovery] (up to the end of the
    /// window when it never recovers).
    pub max_radius_error_m: f64,
    pub max_phidot_error_rad_s: f64,
    pub max_gap_error_rad: f64,
    /// The largest errors while the fault was on, [onset, onset + duration] (the onset sample
    /// for an instant fault such as a crash): r, φ̇, gap.
    pub active_max_errors: [f64; 3],
    /// Live UAVs when it recovered (at the end of the window when it did not).
    pub n_live: usize,
    /// Where the window ends: the next fault's onset, or the last sample, s.
    pub window_end_s: f64,
    /// From the onset until the formation is within the tolerances with the UAVs live before
    /// any rejoin (N − 1 after a crash: gaps against 2π/n_live), and stays so at that live count
    /// until the rejoin, the next fault's onset or the end, s; `None`: not re-formed.
    #[serde(default)]
    pub reform_live_s: Option<f64>,
    /// The live count of that formation (at the rejoin, or at the end of the window).
    #[serde(default)]
    pub reform_live_n: usize,
    /// When the live count first rose above the lowest it had since the onset (a UAV rejoined),
    /// s after the onset; `None` when none did in the window.
    #[serde(default)]
    pub rejoin_s: Option<f64>,
    /// From the rejoin until the formation is within the tolerances with the UAVs live then (N
    /// when the crashed UAV is back) and stays so at that count to the end of the window, s;
    /// `None`: not re-formed, or no rejoin.
    #[serde(default)]
    pub reform_rejoin_s: Option<f64>,
    /// The live count of that formation (at the end of the window); 0 when there is no rejoin.
    #[serde(default)]
    pub reform_rejoin_n: usize,
}

/// A stretch of good samples at one live count: a change of the count starts a new one.
#[derive(Debug, Clone, Copy, Default)]
struct Phase {
    since: Option<f64>,
    n: usize,
}

impl Phase {
    fn observe(&mut self, s: &FormationSample) {
        if s.n_live != self.n {
            self.n = s.n_live;
            self.since = None;
        }
        if !s.ok {
            self.since = None;
        } else if self.since.is_none() {
            self.since = Some(s.t);
        }
    }
}

/// The two re-form figures of one window: with the UAVs live after the fault, and after a
/// rejoin (the live count rising above its lowest since the onset).
#[derive(Debug, Clone, Copy, Default)]
struct Reform {
    /// The lowest live count since the onset (before any rejoin).
    min_live: Option<usize>,
    /// The rejoin's time, and the live phase as it stood then.
    rejoin: Option<(f64, Phase)>,
    phase: Phase,
}

impl Reform {
    fn observe(&mut self, s: &FormationSample) {
        if self.rejoin.is_none() {
            match self.min_live {
                Some(m) if s.n_live > m => self.rejoin = Some((s.t, self.phase)),
                _ => self.min_live = Some(self.min_live.map_or(s.n_live, |m| m.min(s.n_live))),
            }
        }
        self.phase.observe(s);
    }

    /// (reform_live_s, reform_live_n, rejoin_s, reform_rejoin_s, reform_rejoin_n) for a fault
    /// at `at`.
    fn figures(&self, at: f64) -> (Option<f64>, usize, Option<f64>, Option<f64>, usize) {
        match self.rejoin {
            None => (
                self.phase.since.map(|s| s - at),
                self.phase.n,
                None,
                None,
                0,
            ),
            Some((t, live)) => (
                live.since.map(|s| s - at),
                live.n,
                Some(t - at),
                self.phase.since.map(|s| s - t),
                self.phase.n,
            ),
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Track {
    at: f64,
    /// End of the fault's own span, onset + duration.
    until: f64,
    active_max: [f64; 3],
    /// The next fault's onset, once known.
    end: Option<f64>,
    /// Start of the current stretch of good samples.
    since: Option<f64>,
    max: [f64; 3],
    max_at_since: [f64; 3],
    n_live: usize,
    last_t: Option<f64>,
    reform: Reform,
}

/// Recovery times per fault (docs/ARCHITECTURE.md §5, "reports its recovery time"). Fed the fault onsets and
/// the formation's samples ([`FormationMetrics::observe`]); all memory is allocated in
/// [`RecoveryBook::new`], and a sample costs O(open windows).
pub struct RecoveryBook {
    tracks: Vec<Track>,
    /// Tracks before this index are closed.
    first_open: usize,
    last_t: f64,
}

impl Default for RecoveryBook {
    fn default() -> Self {
        Self::new()
    }
}

impl RecoveryBook {
    pub fn new() -> Self {
        Self {
            tracks: Vec::with_capacity(MAX_TRACKED_FAULTS),
            first_open: 0,
            last_t: 0.0,
        }
    }

    /// A fault starts at sim time `at` and lasts `duration` (s): its window opens, and the
    /// windows of earlier faults close there. Returns the fault's index for
    /// [`RecoveryBook::results`], or `None` when [`MAX_TRACKED_FAULTS`] are tracked already.
    pub fn onset(&mut self, at: f64, duration: f64) -> Option<usize> {
        for t in &mut self.tracks[self.first_open..] {
            if t.end.is_none() && t.at < at {
                t.end = Some(at);
            }
        }
        while self
            .tracks
            .get(self.first_open)
            .is_some_and(|t| t.end.is_some())
        {
            self.first_open += 1;
        }
        if self.tracks.len() == MAX_TRACKED_FAULTS {
            return None;
        }
        self.tracks.push(Track {
            at,
            until: at + duration.max(0.0),
            active_max: [0.0; 3],
            end: None,
            since: None,
            max: [0.0; 3],
            max_at_since: [0.0; 3],
            n_live: 0,
            last_t: None,
            reform: Reform::default(),
        });
        Some(self.tracks.len() - 1)
    }

    pub fn observe(&mut self, s: &FormationSample) {
        self.last_t = s.t;
        for t in &mut self.tracks[self.first_open..] {
            if t.end.is_some() || s.t < t.at {
                continue;
            }
            let active = s.t <= t.until || t.last_t.is_none();
            t.last_t = Some(s.t);
            t.reform.observe(s);
            for k in 0..3 {
                t.max[k] = t.max[k].max(s.worst[k]);
                if active {
                    t.active_max[k] = t.active_max[k].max(s.worst[k]);
                }
            }
            if !s.ok {
                t.since = None;
                t.n_live = s.n_live;
            } else if t.since.is_none() {
                t.since = Some(s.t);
                t.max_at_since = t.max;
                t.n_live = s.n_live;
            }
        }
    }

    /// The recovery of every tracked fault, in onset order of the calls.
    pub fn results(&self) -> Vec<Recovery> {
        self.tracks
            .iter()
            .map(|t| {
                let window_end_s = t.end.unwrap_or(self.last_t.max(t.at));
                let (reform_live_s, reform_live_n, rejoin_s, reform_rejoin_s, reform_rejoin_n) =
                    t.reform.figures(t.at);
                let max = if t.since.is_some() {
                    t.max_at_since
                } else {
                    t.max
                };
                Recovery {
                    recovery_s: t.since.map(|s| s - t.at),
                    max_radius_error_m: max[0],
                    max_phidot_error_rad_s: max[1],
                    max_gap_error_rad: max[2],
                    active_max_errors: t.active_max,
                    n_live: t.n_live,
                    window_end_s,
                    reform_live_s,
                    reform_live_n,
                    rejoin_s,
                    reform_rejoin_s,
                    reform_rejoin_n,
                }
            })
            .collect()
    }
}

/// One UAV's separation over the run (docs/ARCHITECTURE.md §4.6).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct UavSeparation {
    pub uav: usize,
    /// The least distance to any other UAV over the run, m, from the recorded positions
    /// (`null`: never measured beside another UAV).
    pub min_distance_m: Option<f64>,
    /// When it happened (the first time), s.
    pub min_distance_t_s: Option<f64>,
    /// The other UAV.
    pub min_distance_to: Option<usize>,
    /// Times the plant flagged this UAV NEAR_MISS (rising edges of the flag).
    pub near_misses: u64,
}

/// The swarm's separation over the run (docs/ARCHITECTURE.md §4.6), from the recorded positions
/// of every UAV whose position is finite and fresh (removed ones too: they are still there).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Separation {
    /// `controller.d_min` of the run, m (0: separation off).
    pub d_min_m: f64,
    /// The least distance between any two UAVs over the run, m.
    pub min_distance_m: Option<f64>,
    /// When it happened (the first time), s.
    pub min_distance_t_s: Option<f64>,
    /// The pair, lower index first.
    pub min_pair: Option<[usize; 2]>,
    /// Near misses over all UAVs: the per-UAV counts summed (a pair counts twice, once for
    /// each vehicle the plant flags); equals the `near_miss` reactions of a complete record.
    pub near_misses: u64,
    /// Samples in which some pair was closer than d_min by the recorded positions.
    pub below_d_min_ticks: u64,
    pub uavs: Vec<UavSeparation>,
}

/// Feeds on state samples, as [`FormationMetrics`]: each UAV's nearest other UAV at each
/// sample, through a [`Grid`] whose cell follows the swarm's spread, so a sample costs O(N).
/// All memory is allocated in [`SeparationMetrics::new`].
pub struct SeparationMetrics {
    grid: Grid,
    /// Scratch for the spread's quantiles.
    coord: Vec<f64>,
    flagged: Vec<bool>,
    out: Separation,
}

/// Whether a recorded position counts: finite, in range, measured at `tick` (not stuck), and in
/// the airspace (a landed vehicle is on the ground: no distance to it counts).
fn position_counts(u: &UavState, tick: u64) -> bool {
    let ok = |v: f64| v.is_finite() && v.abs() <= MAX_POSITION;
    ok(u.x) && ok(u.y) && u.stamp_tick == tick && !u.has(flags::LANDED)
}

impl SeparationMetrics {
    pub fn new(n: usize, d_min: f64) -> Self {
        let n = n.min(MAX_UAVS);
        Self {
            grid: Grid::new(n, 1.0),
            coord: Vec::with_capacity(n),
            flagged: vec![false; n],
            out: Separation {
                d_min_m: d_min,
                uavs: (0..n)
                    .map(|uav| UavSeparation {
                        uav,
                        ..Default::default()
                    })
                    .collect(),
                ..Default::default()
            },
        }
    }

    /// Takes sample `s`; returns its least pairwise distance (`None` with fewer than two UAVs).
    pub fn observe(&mut self, s: &SwarmState) -> Option<f64> {
        let t = s.t_ns as f64 / 1e9;
        let uavs = &s.active()[..s.active().len().min(self.flagged.len())];
        self.count_flags(uavs);
        let at = |u: &UavState| {
            if position_counts(u, s.tick) {
                [u.x, u.y]
            } else {
                [f64::NAN; 2]
            }
        };
        let cell = self.spread_cell(uavs.iter().map(at));
        self.grid.set_cell(cell);
        self.grid.rebuild(uavs.iter().map(at));
        let mut least: Option<(usize, usize, f64)> = None;
        for i in 0..self.grid.len() {
            let m = &mut self.out.uavs[i];
            // Only a distance below this UAV's record or this sample's least matters.
            let bound = m
                .min_distance_m
                .unwrap_or(f64::INFINITY)
                .max(least.map_or(f64::INFINITY, |l| l.2));
            let Some((j, d)) = self.grid.nearest(i, bound) else {
                continue;
            };
            if m.min_distance_m.is_none_or(|v| d < v) {
                (m.min_distance_m, m.min_distance_t_s) = (Some(d), Some(t));
                m.min_distance_to = Some(j);
            }
            if least.is_none_or(|l| d < l.2) {
                least = Some((i.min(j), i.max(j), d));
            }
        }
        let (i, j, d) = least?;
        let o = &mut self.out;
        if o.min_distance_m.is_none_or(|v| d < v) {
            (o.min_distance_m, o.min_distance_t_s) = (Some(d), Some(t));
            o.min_pair = Some([i, j]);
        }
        if d < o.d_min_m {
            o.below_d_min_ticks += 1;
        }
        Some(d)
    }

    fn count_flags(&mut self, uavs: &[UavState]) {
        for (i, u) in uavs.iter().enumerate() {
            let on = u.has(flags::NEAR_MISS);
            if on && !self.flagged[i] {
                self.out.uavs[i].near_misses += 1;
                self.out.near_misses += 1;
            }
            self.flagged[i] = on;
        }
    }

    /// A cell of about one UAV's share of the area the middle 80 % of the UAVs span in x and
    /// in y, so a cell holds a few UAVs whatever the swarm's size, and a few far-out ones
    /// do not make it coarse.
    fn spread_cell(&mut self, points: impl Iterator<Item = [f64; 2]> + Clone) -> f64 {
        let mut span = [0.0; 2];
        let mut n = 0;
        for (k, s) in span.iter_mut().enumerate() {
            self.coord.clear();
            self.coord.extend(
                points
                    .clone()
                    .map(|p| p[k])
                    .filter(|v| v.is_finite())
                    .take(self.coord.capacity()),
            );
            n = self.coord.len();
            if n < 2 {
                return 1.0;
            }
            let (lo, hi) = (n / 10, n - 1 - n / 10);
            let low = *self.coord.select_nth_unstable_by(lo, f64::total_cmp).1;
            let high = *self.coord.select_nth_unstable_by(hi, f64::total_cmp).1;
            *s = (high - low) / 0.8;
        }
        let area = span[0] * span[1];
        let cell = if area > 0.0 {
            (area / n as f64).sqrt()
        } else {
            span[0].max(span[1]) / n as f64
        };
        cell.max(1e-3)
    }

    pub fn results(&self) -> Separation {
        self.out.clone()
    }
}

/// The separation table that `run` and `report` print.
pub fn separation_table(s: &Separation) -> Vec<String> {
    // Millimetres show at three decimals; a pass through another vehicle needs more.
    let m = |v: Option<f64>| match v {
        None => "-".into(),
        Some(v) if v >= 0.01 => format!("{v:.3}"),
        Some(v) => format!("{v:.1e}"),
    };
    let mut out = vec![format!(
        "{:>4} {:>12} {:>9} {:>6} {:>11}",
        "uav", "min dist m", "at s", "to", "near misses"
    )];
    for u in &s.uavs {
        out.push(format!(
            "{:>4} {:>12} {:>9} {:>6} {:>11}",
            u.uav,
            m(u.min_distance_m),
            u.min_distance_t_s
                .map_or_else(|| "-".into(), |t| format!("{t:.2}")),
            u.min_distance_to
                .map_or_else(|| "-".into(), |j| j.to_string()),
            u.near_misses
        ));
    }
    let pair = s
        .min_pair
        .map_or_else(String::new, |[i, j]| format!(" (UAVs {i} and {j})"));
    let at = s
        .min_distance_t_s
        .map_or_else(String::new, |t| format!(" at {t:.2} s"));
    out.push(format!(
        "separation: least pairwise distance {} m{pair}{at}; d_min {} m; {} near misses; {} samples below d_min",
        m(s.min_distance_m),
        s.d_min_m,
        s.near_misses,
        s.below_d_min_ticks
    ));
    out
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map(|v| format!("{v:.2} s"))
        .unwrap_or_else(|| "never".into())
}

/// What `run` and `report` say of the tactic's start above the control table: nothing when it
/// started at 0, else when it started (the settle times count from it), or that it never did.
pub fn start_line(started: Option<f64>) -> Option<String> {
    match started {
        Some(t) if t > 0.0 => Some(format!(
            "tactic started at {t:.2} s (timing.start): settle times are from it"
        )),
        Some(_) => None,
        None => Some("tactic never started (timing.start): no settle times".into()),
    }
}

/// The per-UAV control table that `run` and `report` print, under the tolerances it is measured
/// against. A UAV that is not in the formation at the end (removed, invalid or stale) shows
/// "absent" instead of settle times, and the errors it had when it was last in it.
pub fn control_table(
    uavs: &[UavMetrics],
    gaps_settle_s: Option<f64>,
    tol: &Tolerances,
) -> Vec<String> {
    let mut out = vec![
        tol.line(),
        format!(
            "{:>4} {:>10} {:>10} {:>10} {:>12} {:>14} {:>12}",
            "uav", "settle r", "settle φ̇", "settle gap", "|r−R_D| m", "|φ̇−φ_D| rad/s", "|gap−2π/N|"
        ),
    ];
    for u in uavs {
        let settle = |v| {
            if u.live {
                fmt_opt(v)
            } else {
                "absent".into()
            }
        };
        out.push(format!(
            "{:>4} {:>10} {:>10} {:>10} {:>12.2e} {:>14.2e} {:>12.2e}",
            u.uav,
            settle(u.settle_radius_s),
            settle(u.settle_phidot_s),
            settle(u.settle_gap_s),
            u.final_radius_error_m,
            u.final_phidot_error_rad_s,
            u.final_gap_error_rad
        ));
    }
    let live = uavs.iter().filter(|u| u.live).count();
    if live == uavs.len() {
        out.push(format!("gaps settled at {}", fmt_opt(gaps_settle_s)));
    } else {
        out.push(format!(
            "gaps settled at {} (against 2π/{live}: {live} of {} UAVs in the formation at the end)",
            fmt_opt(gaps_settle_s),
            uavs.len()
        ));
    }
    out
}

/// When every gap has settled: the latest of the per-UAV gap settle times of the UAVs in the
/// formation at the end (`None` if there is none, or one has not settled).
pub fn gaps_settle(uavs: &[UavMetrics]) -> Option<f64> {
    let mut live = uavs.iter().filter(|u| u.live).peekable();
    live.peek()?;
    live.map(|u| u.settle_gap_s)
        .try_fold(0.0f64, |m, s| s.map(|s| m.max(s)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settle_is_the_start_of_the_last_good_stretch() {
        let mut s = Settle::default();
        for (t, ok) in [
            (0.0, false),
            (1.0, true),
            (2.0, false),
            (3.0, true),
            (4.0, true),
        ] {
            s.observe(t, ok);
        }
        assert_eq!(s.time(), Some(3.0));
        s.observe(5.0, false);
        assert_eq!(s.time(), None);
        assert_eq!(Settle::default().time(), None);
    }

    use encircle_runtime::grid::distance;
    use encircle_runtime::msg::flags;
    use std::f64::consts::TAU;

    const R_D: f64 = 1.5;
    const PHI_D: f64 = 0.15;

    /// A sample at `tick` (10 ms each) with the UAVs of `phis` on the circle at R_D + dr[i],
    /// turning at φ_D.
    fn sample(tick: u64, phis: &[f64], dr: &[f64]) -> Box<SwarmState> {
        let mut s = Box::new(SwarmState::default());
        s.tick = tick;
        s.t_ns = tick * 10_000_000;
        s.n = phis.len() as u32;
        for (i, &phi) in phis.iter().enumerate() {
            let r = R_D + dr.get(i).copied().unwrap_or(0.0);
            let u = &mut s.uavs[i];
            u.x = r * phi.cos();
            u.y = r * phi.sin();
            u.vx = -PHI_D * r * phi.sin();
            u.vy = PHI_D * r * phi.cos();
            u.flags = flags::ACTIVE;
            u.stamp_tick = tick;
        }
        s
    }

    fn even(n: usize) -> Vec<f64> {
        (0..n).map(|i| i as f64 * TAU / n as f64 + 0.3).collect()
    }

    #[test]
    fn the_tolerances_are_the_papers_or_a_tenth_of_the_formations_scale() {
        let paper = Tolerances::new(3, R_D, PHI_D);
        assert_eq!(
            paper,
            Tolerances::default(),
            "the paper case keeps its tolerances"
        );
        assert_eq!(Tolerances::new(12, 0.5, -0.1), paper);
        let big = Tolerances::new(1000, 200.0, 0.005);
        assert_eq!(big.radius_m, 0.05);
        assert!((big.phidot_rad_s - 5e-4).abs() < 1e-15, "{big:?}");
        assert!((big.gap_rad - TAU / 1e4).abs() < 1e-15, "{big:?}");
        assert!(Tolerances::new(13, 0.4, 0.0).gap_rad < TOL_GAP);
        assert_eq!(
            Tolerances::new(13, 0.4, 0.0).phidot_rad_s,
            TOL_PHIDOT,
            "φ_D = 0"
        );
        assert!((Tolerances::new(13, 0.4, 0.0).radius_m - 0.04).abs() < 1e-15);
        assert!(
            paper.line().contains("< 0.05 m, |φ̇−φ_D| < 0.01 rad/s"),
            "{}",
            paper.line()
        );
        assert!(big
            .line()
            .contains("< 5.0e-4 rad/s, |gap−2π/N| < 6.3e-4 rad"));
    }

    #[test]
    fn a_thousand_uavs_settle_when_they_are_within_a_tenth_of_phi_d_and_the_spacing() {
        // scale-1000.toml's formation: every UAV 0.3 spacings off its place and 0.002 rad/s
        // fast for the first second (both inside the paper's 0.05 rad and 0.01 rad/s), then
        // exact: settled at 1 s, not at 0.
        let (n, r_d, phi_d) = (1000, 200.0, 0.005);
        let mut m = FormationMetrics::new(n, r_d, phi_d);
        let spacing = TAU / n as f64;
        for tick in 0..=200u64 {
            let early = tick < 100;
            let mut s = Box::new(SwarmState::default());
            (s.tick, s.t_ns, s.n) = (tick, tick * 10_000_000, n as u32);
            for (i, u) in s.uavs[..n].iter_mut().enumerate() {
                let off = if early && i % 2 == 0 {
                    0.3 * spacing
                } else {
                    0.0
                };
                let phi = i as f64 * spacing + off;
                let w = phi_d + if early { 0.002 } else { 0.0 };
                (u.x, u.y) = (r_d * phi.cos(), r_d * phi.sin());
                (u.vx, u.vy) = (-w * r_d * phi.sin(), w * r_d * phi.cos());
                (u.flags, u.stamp_tick) = (flags::ACTIVE, tick);
            }
            m.observe(&s);
        }
        let u = m.results();
        for k in [0, 1, 500, 999] {
            assert_eq!(u[k].settle_radius_s, Some(0.0), "{:?}", u[k]);
            let phidot = u[k].settle_phidot_s.unwrap();
            let gap = u[k].settle_gap_s.unwrap();
            assert!(
                (phidot - 1.0).abs() < 1e-9 && (gap - 1.0).abs() < 1e-9,
                "{:?}",
                u[k]
            );
        }
        assert!((m.formation_settle().unwrap() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn settle_times_count_from_the_tactics_first_start() {
        use encircle_runtime::msg::run_flags::WAITING;
        let mut m = FormationMetrics::new(3, R_D, PHI_D);
        let phis = even(3);
        // In formation from tick 0, but waiting until 20 s; UAV 0 off by 0.1 m until 23 s.
        // A STOP over [40, 41) does not move the start, and the formation holds through it.
        for tick in 0..=6000u64 {
            let t = tick as f64 * 0.01;
            let dr = if t < 23.0 { [0.1, 0.0, 0.0] } else { [0.0; 3] };
            let mut s = sample(tick, &phis, &dr);
            if t < 20.0 || (40.0..41.0).contains(&t) {
                s.run_flags |= WAITING;
            }
            m.observe(&s);
        }
        assert_eq!(m.started(), Some(20.0));
        let u = m.results();
        assert!((u[0].settle_radius_s.unwrap() - 3.0).abs() < 1e-9, "{u:?}");
        assert_eq!(
            u[1].settle_radius_s,
            Some(0.0),
            "settled at the start itself"
        );
        assert_eq!(u[1].settle_phidot_s, Some(0.0));
        assert!((m.formation_settle().unwrap() - 3.0).abs() < 1e-9);
        // Never started: nothing settled.
        let mut m = FormationMetrics::new(3, R_D, PHI_D);
        for tick in 0..100u64 {
            let mut s = sample(tick, &phis, &[0.0; 3]);
            s.run_flags |= WAITING;
            m.observe(&s);
        }
        assert_eq!(m.started(), None);
        assert!(m.results().iter().all(|u| u.settle_gap_s.is_none()));
        assert_eq!(m.formation_settle(), None);
    }

    #[test]
    fn recovery_time_is_the_start_of_the_last_good_stretch_of_each_window() {
        let mut m = FormationMetrics::new(3, R_D, PHI_D);
        let mut book = RecoveryBook::new();
        let phis = even(3);
        let mut onsets = Vec::new();
        for tick in 0..=3000u64 {
            let t = tick as f64 * 0.01;
            if tick == 1000 {
                onsets.push(book.onset(10.0, 1.0).unwrap());
            }
            if tick == 2000 {
                onsets.push(book.onset(20.0, 0.0).unwrap());
            }
            // Fault 1: UAV 0 off by 0.2 m over [10.5, 11), good over [11, 11.5), off by 0.1 m
            // over [11.5, 12), then good until fault 2. Fault 2: UAV 1 off by 0.08 m to the end.
            let dr = if (10.5..11.0).contains(&t) {
                [0.2, 0.0, 0.0]
            } else if (11.5..12.0).contains(&t) {
                [0.1, 0.0, 0.0]
            } else if t >= 20.5 {
                [0.0, 0.08, 0.0]
            } else {
                [0.0; 3]
            };
            let f = m.observe(&sample(tick, &phis, &dr));
            assert_eq!(f.n_live, 3);
            book.observe(&f);
        }
        let r = book.results();
        assert_eq!(onsets, vec![0, 1]);
        let first = r[0];
        assert!((first.recovery_s.unwrap() - 2.0).abs() < 1e-9, "{first:?}");
        assert!((first.max_radius_error_m - 0.2).abs() < 1e-9, "{first:?}");
        assert!(first.max_gap_error_rad < 1e-9, "{first:?}");
        assert_eq!(first.window_end_s, 20.0);
        // While on, [10, 11]: the first excursion only.
        assert!((first.active_max_errors[0] - 0.2).abs() < 1e-9, "{first:?}");
        assert_eq!(first.n_live, 3);
        let second = r[1];
        assert_eq!(second.recovery_s, None, "{second:?}");
        assert!((second.max_radius_error_m - 0.08).abs() < 1e-9);
        assert!((second.window_end_s - 30.0).abs() < 1e-9);
        assert_eq!(
            second.active_max_errors[0], 0.0,
            "an instant fault: its onset sample"
        );
        // The run's end: the formation is off, and so is UAV 1's radius.
        assert_eq!(m.formation_settle(), None);
        let u = m.results();
        assert_eq!(u[1].settle_radius_s, None);
        assert!((u[0].settle_radius_s.unwrap() - 12.0).abs() < 1e-9);
        assert!(u.iter().all(|u| u.live));
    }

    /// Four UAVs, UAV 1 crashes at `crash`: removed from crash + 1 s; the survivors re-space to
    /// 2π/3 at `respaced` (if any); UAV 1 rejoins at `rejoin` and the four re-space to π/2 at
    /// `reformed` (if any). Runs to 60 s; returns the crash's recovery.
    fn crash_run(respaced: Option<f64>, rejoin: Option<f64>, reformed: Option<f64>) -> Recovery {
        let mut m = FormationMetrics::new(4, R_D, PHI_D);
        let mut book = RecoveryBook::new();
        let (crash, end) = (10.0, 60.0);
        let reached = |t: f64, at: Option<f64>| at.is_some_and(|a| t >= a);
        for tick in 0..=6000u64 {
            let t = tick as f64 * 0.01;
            if tick == 1000 {
                book.onset(crash, 0.0);
            }
            let back = reached(t, rejoin);
            let removed = t >= crash + 1.0 && !back;
            // Before the re-spacing the survivors keep their places of four: gaps π/2, π/2, π.
            let mut phis = even(4);
            if removed && reached(t, respaced) {
                let three = even(3);
                phis = vec![three[0], 5.0, three[1], three[2]];
            } else if back && !reached(t, reformed) {
                phis[1] += 0.4;
            }
            let mut s = sample(tick, &phis, &[]);
            if removed {
                s.uavs[1].flags |= flags::REMOVED;
            } else if t >= crash && !back {
                s.uavs[1].x += 0.5; // in failsafe, off the circle
            }
            book.observe(&m.observe(&s));
        }
        assert_eq!(m.last_t, end);
        book.results()[0]
    }

    fn close(a: Option<f64>, b: f64) -> bool {
        a.is_some_and(|a| (a - b).abs() < 1e-9)
    }

    #[test]
    fn a_crash_has_a_reform_time_with_the_survivors_and_one_after_the_rejoin() {
        let r = crash_run(Some(25.0), Some(40.0), Some(47.5));
        assert!(close(r.reform_live_s, 15.0), "{r:?}");
        assert_eq!(r.reform_live_n, 3);
        assert!(close(r.rejoin_s, 30.0), "{r:?}");
        assert!(close(r.reform_rejoin_s, 7.5), "{r:?}");
        assert_eq!(r.reform_rejoin_n, 4);
        // The overall figure runs through the rejoin.
        assert!(close(r.recovery_s, 37.5), "{r:?}");
        // Old records, without the new figures, read back as "not re-formed".
        let old = r#"{"recovery_s":1.0,"max_radius_error_m":0.0,"max_phidot_error_rad_s":0.0,
            "max_gap_error_rad":0.0,"active_max_errors":[0,0,0],"n_live":3,"window_end_s":2.0}"#;
        let back: Recovery = serde_json::from_str(old).unwrap();
        assert_eq!((back.reform_live_s, back.rejoin_s), (None, None));
    }

    #[test]
    fn a_formation_that_never_re_forms_is_not_re_formed() {
        // No re-spacing and no rejoin: not re-formed with the survivors, and no rejoin.
        let r = crash_run(None, None, None);
        assert_eq!((r.reform_live_s, r.reform_live_n), (None, 3), "{r:?}");
        assert_eq!(
            (r.rejoin_s, r.reform_rejoin_s, r.reform_rejoin_n),
            (None, None, 0)
        );
        assert_eq!(r.recovery_s, None);
        // The rejoin comes before the survivors re-space, and the four never re-form.
        let r = crash_run(None, Some(40.0), None);
        assert_eq!((r.reform_live_s, r.reform_live_n), (None, 3), "{r:?}");
        assert!(close(r.rejoin_s, 30.0), "{r:?}");
        assert_eq!((r.reform_rejoin_s, r.reform_rejoin_n), (None, 4), "{r:?}");
        // A good stretch at the survivors' count does not carry over into the rejoin.
        let r = crash_run(Some(25.0), Some(40.0), None);
        assert!(close(r.reform_live_s, 15.0), "{r:?}");
        assert_eq!(r.reform_rejoin_s, None, "{r:?}");
    }

    #[test]
    fn a_fault_that_disturbs_nothing_recovers_at_once() {
        let mut m = FormationMetrics::new(3, R_D, PHI_D);
        let mut book = RecoveryBook::new();
        for tick in 0..=200u64 {
            if tick == 100 {
                book.onset(1.0, 0.5);
            }
            let f = m.observe(&sample(tick, &even(3), &[]));
            book.observe(&f);
        }
        assert_eq!(book.results()[0].recovery_s, Some(0.0));
        assert_eq!(m.formation_settle(), Some(0.0));
    }

    #[test]
    fn removed_invalid_and_stale_uavs_are_absent_and_never_nan() {
        // Four UAVs: 3 is removed, so the others settle against 2π/3.
        let mut m = FormationMetrics::new(4, R_D, PHI_D);
        let mut book = RecoveryBook::new();
        book.onset(0.0, 0.0);
        let mut phis = even(3);
        phis.push(1.0);
        for tick in 0..=100u64 {
            let mut s = sample(tick, &phis, &[0.0, 0.0, 0.0, 0.7]);
            s.uavs[3].flags |= flags::REMOVED;
            let f = m.observe(&s);
            assert_eq!(f.n_live, 3);
            assert!(f.ok, "{f:?}");
            book.observe(&f);
        }
        let u = m.results();
        assert!(!u[3].live && u.iter().take(3).all(|u| u.live));
        assert_eq!(
            u[3].settle_radius_s, None,
            "a removed UAV has no settle time"
        );
        assert_eq!(gaps_settle(&u), Some(0.0));
        assert_eq!(book.results()[0].recovery_s, Some(0.0));
        assert_eq!(book.results()[0].n_live, 3);

        // Then UAV 0 turns to garbage and UAV 1 freezes (its stamp stops): both absent, and
        // UAV 2 alone is a formation of one.
        let mut m = FormationMetrics::new(3, R_D, PHI_D);
        for tick in 0..=100u64 {
            let mut s = sample(tick, &even(3), &[]);
            if tick >= 50 {
                s.uavs[0].x = f64::NAN;
                s.uavs[0].vy = f64::INFINITY;
                s.uavs[1].stamp_tick = 49;
            }
            let f = m.observe(&s);
            assert!(f.worst.iter().all(|e| e.is_finite()), "{f:?}");
            if tick >= 50 {
                assert_eq!(f.n_live, 1);
                assert!(f.ok, "one UAV alone has its gap 2π: {f:?}");
            }
        }
        let u = m.results();
        assert!(!u[0].live && !u[1].live && u[2].live);
        assert_eq!(u[2].settle_gap_s, Some(0.0));
        for u in &u {
            assert!(u.final_radius_error_m.is_finite());
            assert!(u.final_phidot_error_rad_s.is_finite());
            assert!(u.final_gap_error_rad.is_finite());
        }
        // The summary's JSON round-trips (serde_json writes NaN and inf as null, which would
        // not read back into an f64).
        let text = serde_json::to_string(&u).unwrap();
        let back: Vec<UavMetrics> = serde_json::from_str(&text).unwrap();
        assert_eq!(back, u);
        let table = control_table(&u, gaps_settle(&u), &m.tolerances());
        assert!(table[0].contains("< 0.05 m"), "{table:?}");
        assert!(table[2].contains("absent"), "{table:?}");
        assert!(table.last().unwrap().contains("2π/1"), "{table:?}");
    }

    /// Per UAV the least distance to another (and to which), and the swarm's least, by
    /// comparing every pair of the UAVs whose positions count.
    fn brute(s: &SwarmState) -> (Vec<Option<(f64, usize)>>, Option<f64>) {
        let u = s.active();
        let ok = |i: usize| position_counts(&u[i], s.tick);
        let per: Vec<_> = (0..u.len())
            .map(|i| {
                (0..u.len())
                    .filter(|&j| j != i && ok(i) && ok(j))
                    .map(|j| (distance([u[i].x, u[i].y], [u[j].x, u[j].y]), j))
                    .min_by(|a, b| a.0.total_cmp(&b.0))
            })
            .collect();
        let least = per.iter().flatten().map(|p| p.0).min_by(f64::total_cmp);
        (per, least)
    }

    #[test]
    fn separation_matches_the_brute_force_over_a_run() {
        use encircle_runtime::fault::Rng;
        let mut rng = Rng::new(3);
        for (n, spread) in [(2usize, 3.0), (3, 3.0), (60, 8.0), (1000, 60.0)] {
            let mut m = SeparationMetrics::new(n, 0.8);
            let mut pos: Vec<[f64; 2]> = (0..n)
                .map(|_| [spread * rng.normal(), spread * rng.normal()])
                .collect();
            let mut want: Vec<Option<(f64, f64, usize)>> = vec![None; n];
            let mut swarm: Option<(f64, f64)> = None;
            let (mut below, mut edges) = (0u64, vec![0u64; n]);
            for tick in 0..40u64 {
                let mut s = Box::new(SwarmState::default());
                (s.tick, s.t_ns, s.n) = (tick, tick * 10_000_000, n as u32);
                for (i, p) in pos.iter_mut().enumerate() {
                    p[0] += 0.3 * rng.normal();
                    p[1] += 0.3 * rng.normal();
                    let u = &mut s.uavs[i];
                    (u.x, u.y, u.stamp_tick, u.flags) = (p[0], p[1], tick, flags::ACTIVE);
                }
                if n > 2 {
                    s.uavs[0].x = 9.0e3; // far from everyone
                    s.uavs[1].stamp_tick = 0; // stuck: does not count
                    if tick % 7 < 3 {
                        s.uavs[2].flags |= flags::NEAR_MISS | flags::REMOVED;
                    }
                }
                let t = tick as f64 / 100.0;
                let (per, least) = brute(&s);
                for (w, p) in want.iter_mut().zip(&per) {
                    if let Some((d, j)) = *p {
                        if w.is_none_or(|w| d < w.0) {
                            *w = Some((d, t, j));
                        }
                    }
                }
                if let Some(d) = least {
                    below += u64::from(d < 0.8);
                    if swarm.is_none_or(|w| d < w.0) {
                        swarm = Some((d, t));
                    }
                }
                if n > 2 && tick % 7 == 0 {
                    edges[2] += 1;
                }
                assert_eq!(m.observe(&s), least, "n {n}, tick {tick}");
            }
            let r = m.results();
            for (i, u) in r.uavs.iter().enumerate() {
                let got = u
                    .min_distance_m
                    .map(|d| (d, u.min_distance_t_s.unwrap(), u.min_distance_to.unwrap()));
                assert_eq!(got, want[i], "n {n}, UAV {i}");
                assert_eq!(u.near_misses, edges[i]);
            }
            assert_eq!(
                (r.min_distance_m, r.min_distance_t_s),
                (swarm.map(|s| s.0), swarm.map(|s| s.1))
            );
            let [i, j] = r.min_pair.unwrap();
            assert!(i < j && want[i].is_some_and(|w| w.0 == r.min_distance_m.unwrap()));
            assert_eq!(r.below_d_min_ticks, below);
            assert_eq!(r.near_misses, edges.iter().sum::<u64>());
            let table = separation_table(&r);
            assert_eq!(table.len(), n + 2);
        }
    }

    #[test]
    fn a_landed_vehicle_is_out_of_the_airspace_and_no_distance_to_it_counts() {
        let mut m = SeparationMetrics::new(3, 0.8);
        let mut s = Box::new(SwarmState::default());
        s.n = 3;
        for (i, x) in [0.0, 0.1, 5.0].into_iter().enumerate() {
            let u = &mut s.uavs[i];
            (u.x, u.y, u.flags) = (x, 0.0, flags::ACTIVE);
        }
        s.uavs[1].flags |= flags::LANDED | flags::REMOVED;
        assert_eq!(
            m.observe(&s),
            Some(5.0),
            "UAV 1 is on the ground under UAV 0"
        );
        let r = m.results();
        assert_eq!((r.below_d_min_ticks, r.min_pair), (0, Some([0, 2])));
        assert_eq!(r.uavs[1].min_distance_m, None);
    }

    #[test]
    fn no_live_uav_is_not_a_formation() {
        let mut m = FormationMetrics::new(2, R_D, PHI_D);
        let mut s = sample(0, &even(2), &[]);
        for u in s.uavs.iter_mut().take(2) {
            u.flags |= flags::REMOVED;
        }
        let f = m.observe(&s);
        assert_eq!((f.n_live, f.ok, f.worst), (0, false, [0.0; 3]));
        assert_eq!(gaps_settle(&m.results()), None);
    }
}
