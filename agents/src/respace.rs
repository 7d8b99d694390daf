//! The re-spacing law (docs/ARCHITECTURE.md §5.2): after a crash or a rejoin the live UAVs go
//! straight to their places in the evenly spaced ring of the new live count, near the limit of
//! their angular speed, instead of the consensus of eq. 33, whose slowest mode needs tens of
//! seconds at the paper's γ and grows with N².
//!
//! Every agent sees the whole sample, so each computes the same ring of places from it ([`place`])
//! and flies its own: the rate it asks of the MPC ([`rate`]) is added to φ_Di over the horizon.
//! A vehicle that holds where it is (in failsafe, or landing) cannot move with the ring: the
//! places are anchored to it, so that nobody crowds it. [`bound`] is the shortest re-spacing the
//! controllers' bounds allow, which the law is measured against.

use std::f64::consts::TAU;

use encircle_runtime::scenario::{ControllerKind, Scenario};

use crate::geometry::{wrap_2pi, Ring};
use crate::separation::{HOLD_MARGIN, OBSTACLE_MARGIN};

/// Gain of the law near its place, 1/s: the rate is k·e for a small error e. At the control
/// period δ = 0.1 s, kδ = 0.4 leaves the loop well damped.
pub const GAIN: f64 = 4.0;
/// The law brakes at this fraction of the angular acceleration the controller allows, so that
/// the MPC, which tracks the rate one release late, still stops on its place.
pub const BRAKING: f64 = 0.5;
/// How much wider than the separation's own angle a place keeps from a holding vehicle: the
/// UAV waits where its separation rows are slack, not on them.
pub const CLEARANCE: f64 = 1.1;

/// What bounds a UAV's re-spacing, from the scenario.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// How much faster than φ_D it may turn about the target, rad/s (φ̇_max − φ_D for the LMPC).
    pub ahead: f64,
    /// How much slower than φ_D, rad/s (φ̇_max + φ_D for the LMPC: it may turn backwards).
    pub behind: f64,
    /// Its largest angular acceleration, rad/s² (v2_max for the LMPC).
    pub accel: f64,
    /// The angle a place keeps from a vehicle holding where it is, rad.
    pub clear: f64,
    /// φ_D, rad/s: the ring turns at it. A vehicle holding where it is falls behind a ring
    /// that turns counter-clockwise (φ_D ≥ 0), towards the UAV that trails it.
    pub phi_d: f64,
}

impl Limits {
    /// The limits of the scenario's controller at R_D. The unicycle's angular speed at R_D is
    /// V/R_D, within [v_min, v_max]/R_D, and its tangential acceleration a_max.
    pub fn of(s: &Scenario) -> Limits {
        let (r_d, phi_d) = (s.swarm.r_d, s.swarm.phi_d);
        let c = &s.controller;
        let (ahead, behind, accel) = match c.kind {
            ControllerKind::Lmpc => (c.phidot_max - phi_d, c.phidot_max + phi_d, c.v2_max),
            ControllerKind::Nmpc => {
                let u = &s.plant.unicycle;
                (
                    (u.v_max / r_d - phi_d.abs()).max(0.0),
                    (phi_d.abs() - u.v_min / r_d).max(0.0),
                    u.a_max / r_d,
                )
            }
        };
        // The angle the separation keeps from a holding vehicle on the circle (its floor
        // HOLD_MARGIN under R_D), widened by CLEARANCE.
        let chord = OBSTACLE_MARGIN * s.d_min() / (2.0 * (r_d - HOLD_MARGIN).max(1e-9));
        Limits {
            ahead,
            behind,
            accel,
            clear: CLEARANCE * 2.0 * chord.min(1.0).asin(),
            phi_d,
        }
    }
}

/// A vehicle holding where it is: its angle about the target in [0, 2π), and its angular speed
/// φ̇ (rad/s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Anchor {
    pub phi: f64,
    pub phidot: f64,
}

/// Where a UAV's place is: `error` rad ahead of it (negative: behind), and moving at `drift`
/// rad/s relative to φ_D (0 unless the ring is anchored to a holding vehicle).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Place {
    pub error: f64,
    pub drift: f64,
}

/// The place of UAV `id` in the evenly spaced ring of the UAVs on `ring`, each keeping its order.
///
/// - The ring's rotation is chosen so that the UAV with the farthest to go ahead and the one with
///   the farthest to go back need the same time at `limits.ahead` and `limits.behind`; it stays
///   put while they fly at those speeds, so every agent finds the same ring, sample after sample.
/// - `pinned`, a ring member holding where it is (in failsafe, its position on the ring and its
///   anchor): the places are anchored to it, moving with it, so that the formation holds its
///   spacing with it while nobody knows yet whether it resumes or lands.
/// - `holding`, vehicles out of the ring that hold where they are (landing): no place may come
///   within `limits.clear` of one from the side the ring turns towards it (the trailing UAV's,
///   for φ_D ≥ 0); the ring is turned back as far as that needs, sample by sample, so the
///   formation waits behind the vehicle until it is down.
///
/// `None` if `id` is not on the ring. O(n), and O(log n) per holding vehicle; no allocation.
pub fn place(
    ring: &Ring,
    id: usize,
    limits: &Limits,
    pinned: Option<(usize, Anchor)>,
    holding: impl Iterator<Item = Anchor>,
) -> Option<Place> {
    let p = ring.position(id)?;
    let n = ring.len();
    let step = TAU / n as f64;
    let phi0 = ring.angle_at(0);
    // δ_j: how far position j's place is ahead of it, with place 0 at UAV 0's angle.
    let delta = |j: usize| j as f64 * step - (ring.angle_at(j) - phi0);
    if let Some((j, a)) = pinned {
        return Some(Place {
            error: delta(p) - delta(j),
            drift: a.phidot - limits.phi_d,
        });
    }
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for j in 0..n {
        let d = delta(j);
        lo = lo.min(d);
        hi = hi.max(d);
    }
    let (w_f, w_b) = (limits.ahead, limits.behind);
    let free = if w_f + w_b > 0.0 {
        -(w_b * hi + w_f * lo) / (w_f + w_b)
    } else {
        -0.5 * (hi + lo)
    };
    let mut c = free;
    for h in holding.filter(|h| h.phi.is_finite() && h.phidot.is_finite()) {
        let ahead = ring.first_after(h.phi) % n;
        let behind = (ahead + n - 1) % n;
        if limits.phi_d >= 0.0 {
            // The place of `behind` stays `clear` behind the vehicle.
            let room = wrap_2pi(h.phi - ring.angle_at(behind)) - limits.clear;
            let cap = room - delta(behind);
            c = c.min(cap);
        } else {
            let room = wrap_2pi(ring.angle_at(ahead) - h.phi) - limits.clear;
            let floor = -room - delta(ahead);
            c = c.max(floor);
        }
    }
    Some(Place {
        error: c + delta(p),
        drift: 0.0,
    })
}

/// The rate, relative to φ_D, that the law asks of a UAV whose place is `place`: the place's own
/// drift, plus the fastest approach that can still brake onto it, sign(e)·min(speed, √(2 a |e|),
/// k |e|) (a = BRAKING × the allowed acceleration, k = GAIN), within [−behind, ahead].
pub fn rate(place: Place, limits: &Limits) -> f64 {
    let e = place.error;
    let speed = if e > 0.0 { limits.ahead } else { limits.behind };
    let brake = (2.0 * BRAKING * limits.accel * e.abs()).sqrt();
    let approach = e.signum() * speed.min(brake).min(GAIN * e.abs());
    (place.drift + approach).clamp(-limits.behind, limits.ahead)
}

/// Time to move `d` ≥ 0 rad from rest to rest at speed ≤ `w` and acceleration ≤ `a`: a
/// trapezoid, or a triangle when the speed is never reached.
pub fn travel(d: f64, w: f64, a: f64) -> f64 {
    if d <= 0.0 {
        0.0
    } else if w <= 0.0 || a <= 0.0 {
        f64::INFINITY
    } else if d >= w * w / a {
        d / w + w / a
    } else {
        2.0 * (d / a).sqrt()
    }
}

/// The shortest time in which N − 1 UAVs, evenly spaced at 2π/N with one place empty, can
/// re-space to 2π/(N − 1) within `limits` (docs/ARCHITECTURE.md §5.2): UAV j (j = 0 next to the
/// hole, counter-clockwise) must move by c + j s, s = 2π/(N(N − 1)); the first moves back by
/// −c, the last ahead by c + (N − 2)s, each from rest to rest at its speed and acceleration
/// limits, and c balances the two. `None` below N = 3.
pub fn bound(n: usize, limits: &Limits) -> Option<f64> {
    if n < 3 {
        return None;
    }
    let s = TAU / (n * (n - 1)) as f64;
    let spread = (n - 2) as f64 * s;
    let (mut lo, mut hi) = (-spread, 0.0);
    for _ in 0..100 {
        let c = 0.5 * (lo + hi);
        let back = travel(-c, limits.behind, limits.accel);
        let fore = travel(c + spread, limits.ahead, limits.accel);
        if back > fore {
            lo = c;
        } else {
            hi = c;
        }
    }
    let c = 0.5 * (lo + hi);
    Some(travel(-c, limits.behind, limits.accel).max(travel(
        c + spread,
        limits.ahead,
        limits.accel,
    )))
}

/// How long a crashed vehicle stays in the airspace where it stopped, and the angle that must
/// be kept from it, for [`bound_landing`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obstruction {
    /// From its failsafe to its removal, s (`timing.removal_timeout − setpoint_timeout`): the
    /// ring turns on meanwhile.
    pub hover_s: f64,
    /// From its removal to the ground, s (`plant.landing.descent` when landing starts at the
    /// removal).
    pub descent_s: f64,
    /// The angle at R_D that keeps d_min from it, rad: 2 asin(d_min / 2R_D).
    pub theta: f64,
}

/// [`bound`] with the crashed vehicle in the way until it is down (docs/ARCHITECTURE.md §5.2).
/// It stopped where it was while the ring turns on at φ_D, so the last survivor (the one it
/// falls back towards) has 2π/N − φ_D·hover − θ of room at the removal, shrinking at φ_D until
/// the vehicle is down; its place, c + (N − 2)s ahead, is reached at best by waiting at that
/// room's edge (moving back at φ_D) and going on once it is down. The first survivor moves
/// away from it. `None` below N = 3.
pub fn bound_landing(n: usize, limits: &Limits, o: &Obstruction) -> Option<f64> {
    if n < 3 {
        return None;
    }
    let (w_f, w_b, a) = (limits.ahead, limits.behind, limits.accel);
    let phi_d = limits.phi_d.abs();
    let spread = (n - 2) as f64 * TAU / (n * (n - 1)) as f64;
    let room0 = (TAU / n as f64 - phi_d * o.hover_s).max(o.theta) - o.theta;
    let room_down = room0 - phi_d * o.descent_s;
    let last = |ahead: f64| {
        let free = travel(ahead, w_f, a);
        if ahead <= room_down {
            return free;
        }
        // Stop moving back at φ_D, then the rest of the way from rest.
        let rest = ahead - room_down + phi_d * phi_d / (2.0 * a);
        free.max(o.descent_s + phi_d / a + travel(rest, w_f, a))
    };
    // max(first, last) over c ∈ [−spread − 1, 0]: first decreases in c, last increases.
    let (mut lo, mut hi) = (-spread - 1.0, 0.0);
    for _ in 0..100 {
        let c = 0.5 * (lo + hi);
        if travel(-c, w_b, a) > last(c + spread) {
            lo = c;
        } else {
            hi = c;
        }
    }
    let c = 0.5 * (lo + hi);
    Some(travel(-c, w_b, a).max(last(c + spread)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn limits() -> Limits {
        Limits::of(&Scenario::default())
    }

    fn ring(phis: &[f64]) -> Ring {
        let mut r = Ring::with_capacity(phis.len());
        r.rebuild(phis.iter().copied().enumerate());
        r
    }

    #[test]
    fn the_limits_are_the_controllers_bounds_about_phi_d() {
        let l = limits();
        assert_eq!(
            (l.ahead, l.behind, l.accel, l.phi_d),
            (0.35, 0.65, 1.0, 0.15)
        );
        // 1.02 d_min at 1.45 m: 2 asin(0.816/2.9) = 0.570 rad, widened by CLEARANCE.
        assert!((l.clear - CLEARANCE * 0.5705).abs() < 1e-3, "{}", l.clear);
    }

    #[test]
    fn an_even_ring_is_in_place_and_a_hole_is_shared_by_the_fastest_balance() {
        let l = limits();
        let even = ring(&[0.1, 0.1 + 2.0 * PI / 3.0, 0.1 + 4.0 * PI / 3.0]);
        for id in 0..3 {
            let p = place(&even, id, &l, None, std::iter::empty()).unwrap();
            assert!(p.error.abs() < 1e-12 && p.drift == 0.0, "{id}: {p:?}");
            assert_eq!(rate(p, &l), 0.0);
        }
        // Four at π/2, UAV 0 gone: 1, 2, 3 at π/2, π, 3π/2 (1 after the hole).
        let three = ring(&[PI / 2.0, PI, 1.5 * PI]);
        let e: Vec<f64> = (0..3)
            .map(|id| {
                place(&three, id, &l, None, std::iter::empty())
                    .unwrap()
                    .error
            })
            .collect();
        // Places 2π/3 apart, in order; the spread is split so that the UAV moving ahead (3,
        // at 0.35 rad/s) and the one moving back (1, at 0.65 rad/s) need the same time.
        let placed: Vec<f64> = (0..3).map(|i| three.angle_at(i) + e[i]).collect();
        for w in placed.windows(2) {
            assert!((w[1] - w[0] - 2.0 * PI / 3.0).abs() < 1e-12, "{placed:?}");
        }
        assert!((e[2] - e[0] - PI / 3.0).abs() < 1e-12, "{e:?}");
        assert!((-e[0] / 0.65 - e[2] / 0.35).abs() < 1e-12, "{e:?}");
        // Every agent finds the same ring: the places do not depend on which UAV asks.
        assert!(e.iter().zip(&placed).all(|(_, p)| p.is_finite()));
        assert_eq!(place(&three, 7, &l, None, std::iter::empty()), None);
        // The rate: full speed far away, braking at √(2 a e) nearer, k e at the end.
        assert_eq!(
            rate(
                Place {
                    error: 1.0,
                    drift: 0.0
                },
                &l
            ),
            0.35
        );
        assert_eq!(
            rate(
                Place {
                    error: -1.0,
                    drift: 0.0
                },
                &l
            ),
            -0.65
        );
        assert!(
            (rate(
                Place {
                    error: -0.2,
                    drift: 0.0
                },
                &l
            ) + 0.2f64.sqrt())
            .abs()
                < 1e-12
        );
        assert!(
            (rate(
                Place {
                    error: 0.01,
                    drift: 0.0
                },
                &l
            ) - GAIN * 0.01)
                .abs()
                < 1e-12
        );
    }

    #[test]
    fn a_vehicle_in_failsafe_anchors_the_ring_and_a_landing_one_bounds_it() {
        let l = limits();
        let four = ring(&[0.0, PI / 2.0, PI, 1.5 * PI]);
        // UAV 0 in failsafe, stopped: everyone keeps its place relative to it, and slows to it.
        let still = Anchor {
            phi: 0.0,
            phidot: 0.0,
        };
        for id in 0..4 {
            let p = place(&four, id, &l, Some((0, still)), std::iter::empty()).unwrap();
            assert!(p.error.abs() < 1e-12, "{p:?}");
            assert_eq!(p.drift, -0.15);
            assert_eq!(rate(p, &l), -0.15);
        }
        // Eight at π/4, UAV 0 removed and landing at 0: the free ring would put the last
        // survivor (at 7π/4, behind it: the ring turns towards it) within `clear` of it; the
        // ring is turned back instead, and stays even.
        let phis: Vec<f64> = (1..8).map(|k| k as f64 * PI / 4.0).collect();
        let seven = ring(&phis);
        let last = |p: Place| p.error + 1.75 * PI;
        let free = place(&seven, 6, &l, None, std::iter::empty()).unwrap();
        let landing = Anchor {
            phi: 0.0,
            phidot: 0.0,
        };
        let held = place(&seven, 6, &l, None, std::iter::once(landing)).unwrap();
        assert!(
            last(free) > 2.0 * PI - l.clear,
            "the free place is too close: {free:?}"
        );
        assert!(
            (last(held) - (2.0 * PI - l.clear)).abs() < 1e-12,
            "{held:?}"
        );
        let first = place(&seven, 0, &l, None, std::iter::once(landing)).unwrap();
        let spread = last(held) - (first.error + PI / 4.0);
        assert!((spread - 6.0 * 2.0 * PI / 7.0).abs() < 1e-12, "{spread}");
    }

    #[test]
    fn the_bound_is_the_balanced_travel_of_the_first_and_last_survivors() {
        let l = limits();
        assert_eq!(bound(2, &l), None);
        // N = 3 and 4 both move the last survivor 2π/6 relative to the first.
        let b3 = bound(3, &l).unwrap();
        assert!((b3 - 1.592).abs() < 1e-3, "{b3}");
        assert!((bound(4, &l).unwrap() - b3).abs() < 1e-9);
        let want = [(6, 1.383), (10, 1.093)];
        for (n, t) in want {
            let b = bound(n, &l).unwrap();
            assert!((b - t).abs() < 1e-3, "N = {n}: {b}");
        }
        // With the vehicle in the way for 0.8 s of hover and 1 s of descent (θ at 0.8 m on
        // 1.5 m): nothing changes while the last place stays clear of it, and from N = 6 on
        // the last survivor waits for the landing.
        let o = Obstruction {
            hover_s: 0.8,
            descent_s: 1.0,
            theta: 2.0 * (0.8f64 / 3.0).asin(),
        };
        for (n, t) in [(3, 1.592), (4, 1.592), (6, 1.534), (10, 1.658)] {
            let b = bound_landing(n, &l, &o).unwrap();
            assert!((b - t).abs() < 2e-3, "N = {n}: {b}");
            assert!(b >= bound(n, &l).unwrap() - 1e-9);
        }
        assert_eq!(travel(0.0, 0.35, 1.0), 0.0);
        assert!((travel(1.0, 0.35, 1.0) - (1.0 / 0.35 + 0.35)).abs() < 1e-12);
        assert!((travel(0.04, 0.35, 1.0) - 0.4).abs() < 1e-12, "a triangle");
    }
}
