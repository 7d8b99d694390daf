//! Control metrics of a run (DESIGN §4.5): settle times and final errors, per UAV. Pure: fed one
//! state sample at a time, by the recorder during a run and by tests and reports afterwards.

use encircle_agents::geometry::{polar, Ring};
use encircle_runtime::msg::{SwarmState, MAX_UAVS};
use serde::{Deserialize, Serialize};

/// The tolerances of "settled".
pub const TOL_R: f64 = 0.05;
pub const TOL_PHIDOT: f64 = 0.01;
pub const TOL_GAP: f64 = 0.05;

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
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct UavMetrics {
    pub uav: usize,
    pub settle_radius_s: Option<f64>,
    pub settle_phidot_s: Option<f64>,
    pub settle_gap_s: Option<f64>,
    pub final_radius_error_m: f64,
    pub final_phidot_error_rad_s: f64,
    pub final_gap_error_rad: f64,
}

/// Feeds on state samples; all memory is allocated in [`FormationMetrics::new`].
pub struct FormationMetrics {
    r_d: f64,
    phi_d: f64,
    ring: Ring,
    uavs: Vec<UavMetrics>,
    settle: Vec<[Settle; 3]>,
    pub samples: u64,
    pub last_t: f64,
}

impl FormationMetrics {
    pub fn new(n: usize, r_d: f64, phi_d: f64) -> Self {
        Self {
            r_d,
            phi_d,
            ring: Ring::with_capacity(MAX_UAVS),
            uavs: (0..n)
                .map(|uav| UavMetrics {
                    uav,
                    ..Default::default()
                })
                .collect(),
            settle: vec![[Settle::default(); 3]; n],
            samples: 0,
            last_t: 0.0,
        }
    }

    pub fn observe(&mut self, state: &SwarmState) {
        let t = state.t_ns as f64 * 1e-9;
        let tg = &state.target;
        let uavs = state.active();
        self.ring.rebuild(
            uavs.iter()
                .enumerate()
                .filter(|(_, u)| u.is_live(state.tick))
                .map(|(i, u)| (i, (u.y - tg.y).atan2(u.x - tg.x))),
        );
        let live = self.ring.len().max(1);
        let want_gap = std::f64::consts::TAU / live as f64;
        for (i, u) in uavs.iter().enumerate().take(self.uavs.len()) {
            let p = polar(u.x - tg.x, u.y - tg.y, u.vx - tg.vx, u.vy - tg.vy);
            let e_r = (p.r - self.r_d).abs();
            let e_w = (p.phidot - self.phi_d).abs();
            let e_g = self
                .ring
                .neighbours(i)
                .map(|nb| (nb.d_lead - want_gap).abs())
                .unwrap_or(f64::INFINITY);
            let m = &mut self.uavs[i];
            m.final_radius_error_m = e_r;
            m.final_phidot_error_rad_s = e_w;
            m.final_gap_error_rad = e_g;
            let s = &mut self.settle[i];
            s[0].observe(t, e_r < TOL_R);
            s[1].observe(t, e_w < TOL_PHIDOT);
            s[2].observe(t, e_g < TOL_GAP);
        }
        self.samples += 1;
        self.last_t = t;
    }

    /// The worst current errors over the UAVs: |r − R_D|, |φ̇ − φ_D|, |gap − 2π/N|.
    pub fn worst_now(&self) -> [f64; 3] {
        self.uavs.iter().fold([0.0; 3], |w, m| {
            [
                w[0].max(m.final_radius_error_m),
                w[1].max(m.final_phidot_error_rad_s),
                w[2].max(m.final_gap_error_rad),
            ]
        })
    }

    pub fn results(&self) -> Vec<UavMetrics> {
        self.uavs
            .iter()
            .zip(&self.settle)
            .map(|(m, s)| UavMetrics {
                settle_radius_s: s[0].time(),
                settle_phidot_s: s[1].time(),
                settle_gap_s: s[2].time(),
                ..m.clone()
            })
            .collect()
    }
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map(|v| format!("{v:.2} s"))
        .unwrap_or_else(|| "never".into())
}

/// The per-UAV control table that `run` and `report` print.
pub fn control_table(uavs: &[UavMetrics], gaps_settle_s: Option<f64>) -> Vec<String> {
    let mut out = vec![format!(
        "{:>4} {:>10} {:>10} {:>10} {:>12} {:>14} {:>12}",
        "uav", "settle r", "settle φ̇", "settle gap", "|r−R_D| m", "|φ̇−φ_D| rad/s", "|gap−2π/N|"
    )];
    for u in uavs {
        out.push(format!(
            "{:>4} {:>10} {:>10} {:>10} {:>12.2e} {:>14.2e} {:>12.2e}",
            u.uav,
            fmt_opt(u.settle_radius_s),
            fmt_opt(u.settle_phidot_s),
            fmt_opt(u.settle_gap_s),
            u.final_radius_error_m,
            u.final_phidot_error_rad_s,
            u.final_gap_error_rad
        ));
    }
    out.push(format!("gaps settled at {}", fmt_opt(gaps_settle_s)));
    out
}

/// When every gap has settled: the latest of the per-UAV gap settle times.
pub fn gaps_settle(uavs: &[UavMetrics]) -> Option<f64> {
    uavs.iter()
        .map(|u| u.settle_gap_s)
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
}
