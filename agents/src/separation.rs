//! Separation between UAVs (docs/ARCHITECTURE.md §4.4.1): which UAVs a controller keeps apart
//! from, and each one's half of the pair's condition.
//!
//! - [`Near`]: the few UAVs near one UAV, gathered from the angle-sorted [`Ring`] at a release
//!   ([`gather_near`]), a fixed-size array that lives on the stack.
//! - [`Half`]: the LMPC's condition for one pair, split so that each UAV keeps its own half of
//!   the gap; the two halves together keep the pair at least d_min apart.

use std::f64::consts::PI;

use crate::geometry::{polar, Polar, Ring};
use encircle_runtime::msg::{flags, TargetState, UavState};

/// The most UAVs one controller keeps apart from: [`PER_SIDE`] on each side of the ring.
pub const MAX_NEAR: usize = 2 * PER_SIDE;

/// How many ring steps a UAV looks ahead and behind for near UAVs.
pub const PER_SIDE: usize = 3;

/// The weight of the exact L1 penalty on a pair's slack, per metre of violation. It exceeds the
/// multipliers of the separation rows by orders of magnitude for the formations here (the
/// tracking cost's gradient is 2α|r − R_D| per step, ~10² at 20 m off), so that the slack is
/// zero whenever the condition can hold.
pub const SLACK_WEIGHT: f64 = 1e4;

/// How much more than d_min a UAV keeps from an obstacle, which does not share the margin: the
/// condition holds at the horizon's steps, and the vehicle's path between them and its
/// autopilot's lag cut it by a little (measured: 0.15 mm of 0.8 m without it).
pub const OBSTACLE_MARGIN: f64 = 1.02;

/// Another UAV near the one being controlled, as seen at the release.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Other {
    /// Its polar state about the target.
    pub polar: Polar,
    /// Its position relative to the target (m).
    pub dx: f64,
    pub dy: f64,
    /// Whether the controlled UAV's id is the smaller: breaks exact ties the same way on both
    /// sides of the pair.
    pub own_first: bool,
    /// Whether it keeps its half of the pair's separation, and how it is passed.
    pub role: Role,
}

/// How another UAV takes part in keeping a pair apart (docs/ARCHITECTURE.md §4.4.1).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Role {
    /// A live member of the formation: it keeps its half.
    #[default]
    Member,
    /// Out of the formation and staying where it is (a crashed agent's vehicle hovering under
    /// `plant.failsafe = "hover"`, or removed and not landing): it keeps no half, and is passed
    /// radially, outside it.
    Obstacle,
    /// Holding where it is for a while: in failsafe while still in the formation (its agent
    /// stalled or crashed: it resumes, or is removed), or landing (`flags::LANDING`: it leaves
    /// the airspace within `plant.landing.descent`). It keeps no half: the whole distance is
    /// kept, angularly, so a UAV behind it on the circle waits rather than detours. It takes
    /// two slots: the angle, and the floor under the radius that makes the angle enough
    /// ([`Role::Floor`]).
    Holding,
    /// The companion of a [`Role::Holding`] slot: r ≥ ρ, the radius its angle is computed at.
    Floor,
}

impl Role {
    /// The role of a ring member `u`: holding while in failsafe.
    pub fn of_member(u: &UavState) -> Role {
        if u.has(flags::FAILSAFE) {
            Role::Holding
        } else {
            Role::Member
        }
    }

    /// The role of an absent UAV `u` whose state is still valid: holding while it lands.
    pub fn of_absent(u: &UavState) -> Role {
        if u.has(flags::LANDING) {
            Role::Holding
        } else {
            Role::Obstacle
        }
    }
}

/// The UAVs one controller keeps apart from at a release, and the distance to keep.
#[derive(Clone, Copy, Debug)]
pub struct Near {
    d_min: f64,
    len: usize,
    others: [Other; MAX_NEAR],
}

impl Near {
    /// No UAV to keep apart from.
    pub const NONE: Near = Near {
        d_min: 0.0,
        len: 0,
        others: [Other {
            polar: Polar {
                r: 0.0,
                rdot: 0.0,
                phi: 0.0,
                phidot: 0.0,
            },
            dx: 0.0,
            dy: 0.0,
            own_first: false,
            role: Role::Member,
        }; MAX_NEAR],
    };

    /// An empty set, to keep `d_min` (m) from.
    pub fn new(d_min: f64) -> Near {
        Near {
            d_min,
            ..Near::NONE
        }
    }

    /// The distance to keep, m (0: none).
    pub fn d_min(&self) -> f64 {
        self.d_min
    }

    /// Adds `o`; false (and nothing added) when full or when `o` is not finite.
    pub fn push(&mut self, o: Other) -> bool {
        let p = &o.polar;
        let finite = [p.r, p.rdot, p.phi, p.phidot, o.dx, o.dy]
            .iter()
            .all(|x| x.is_finite());
        if self.len == MAX_NEAR || !finite || p.r <= 0.0 {
            return false;
        }
        self.others[self.len] = o;
        self.len += 1;
        true
    }

    /// The UAVs held.
    pub fn as_slice(&self) -> &[Other] {
        &self.others[..self.len]
    }

    /// How many UAVs are held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether none is held.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// Whether two UAVs at distance `dist` with speeds `v_own` and `v_other` (m/s) can come within
/// `d_min` over a horizon of `horizon_s`: closer than 2 d_min plus what both cover at their
/// current speeds. The second d_min stands for what they may gain by accelerating; a pair left
/// out is checked again at the next release, 0.1 s later.
pub fn is_near(dist: f64, v_own: f64, v_other: f64, d_min: f64, horizon_s: f64) -> bool {
    dist < 2.0 * d_min + (v_own + v_other) * horizon_s
}

/// The UAVs near `uav` (see [`is_near`]) among the [`PER_SIDE`] ring neighbours on each side,
/// from the sample `uavs` about `target`. The same rule on both sides of a pair: j is within
/// `PER_SIDE` steps of i on one side exactly when i is within `PER_SIDE` steps of j on the other,
/// and the distance test is symmetric, so a pair is kept apart by both or by neither.
pub fn gather_near(
    ring: &Ring,
    obstacles: &[usize],
    uavs: &[UavState],
    target: &TargetState,
    uav: usize,
    d_min: f64,
    horizon_s: f64,
) -> Near {
    let mut near = Near::new(d_min);
    let (Some(pos), Some(own)) = (ring.position(uav), uavs.get(uav)) else {
        return near;
    };
    if d_min <= 0.0 {
        return near;
    }
    let n = ring.len();
    let v_own = own.vx.hypot(own.vy);
    // Obstacles first: they do not give way.
    for &j in obstacles.iter().filter(|&&j| j != uav) {
        let Some(o) = uavs.get(j) else { continue };
        let dist = (o.x - own.x).hypot(o.y - own.y);
        if is_near(dist, v_own, o.vx.hypot(o.vy), d_min, horizon_s) {
            let (dx, dy) = (o.x - target.x, o.y - target.y);
            let other = Other {
                polar: polar(dx, dy, o.vx - target.vx, o.vy - target.vy),
                dx,
                dy,
                own_first: uav < j,
                role: Role::of_absent(o),
            };
            push_with_floor(&mut near, other);
        }
    }
    let steps = PER_SIDE.min(n.saturating_sub(1));
    let mut taken = [usize::MAX; MAX_NEAR];
    for side in [1, n - 1] {
        for s in 1..=steps {
            let j = ring.id_at((pos + side * s) % n);
            let Some(o) = uavs.get(j) else { continue };
            let dist = (o.x - own.x).hypot(o.y - own.y);
            let far = !is_near(dist, v_own, o.vx.hypot(o.vy), d_min, horizon_s);
            if j == uav || taken.contains(&j) || far {
                continue;
            }
            let (dx, dy) = (o.x - target.x, o.y - target.y);
            let other = Other {
                polar: polar(dx, dy, o.vx - target.vx, o.vy - target.vy),
                dx,
                dy,
                own_first: uav < j,
                role: Role::of_member(o),
            };
            if push_with_floor(&mut near, other) {
                taken[near.len() - 1] = j;
            }
        }
    }
    near
}

/// Pushes `o`, and after a [`Role::Holding`] one its [`Role::Floor`] (both or neither).
fn push_with_floor(near: &mut Near, o: Other) -> bool {
    if o.role != Role::Holding {
        return near.push(o);
    }
    if near.len() + 2 > MAX_NEAR {
        return false;
    }
    near.push(o)
        && near.push(Other {
            role: Role::Floor,
            ..o
        })
}

/// How far under the lesser of the two radii a UAV keeping clear of a holding vehicle may go,
/// m: its angular condition is computed at that radius, and its floor row keeps it there.
pub const HOLD_MARGIN: f64 = 0.05;

/// One UAV's half of the separation of a pair (docs/ARCHITECTURE.md §4.4.1), in its own polar
/// coordinates:
///
/// a_r (r(t) − r̄(t)) + a_φ (φ(t) − φ̄(t)) ≥ d_min / 2,
///
/// with r̄, φ̄ the pair's mean radius and angle moving at the pair's mean ṙ and φ̇. The other UAV
/// keeps the same condition with a_r and a_φ negated, so the two add up to
/// a_r Δr + a_φ Δφ ≥ d_min, which bounds the distance from below.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Half {
    /// Coefficient of r (dimensionless).
    pub a_r: f64,
    /// Coefficient of φ (m/rad).
    pub a_phi: f64,
    r_mid: f64,
    rdot_mid: f64,
    /// φ_own(0) − φ̄(0), rad.
    phi_off: f64,
    phidot_mid: f64,
    half_d: f64,
}

impl Half {
    /// The pair of `own` and `other`, kept `d_min` apart over a horizon of `horizon_s`, by UAVs
    /// with |r̈| ≤ `v1_max`, |φ̇| ≤ `phidot_max` and r ≥ `r_safe`.
    ///
    /// With Δr = r_own − r_other and Δφ = φ_own − φ_other (wrapped into (−π, π]), the distance is
    /// d² = Δr² + 4 r_own r_other sin²(Δφ/2) ≥ Δr² + (2ρ sin(|Δφ|/2))², ρ a lower bound on both
    /// radii over the horizon. On [0, x₀], 2ρ sin(x/2) ≥ κ x with κ = 2ρ sin(x₀/2)/x₀ (a chord of
    /// a concave function), and x₀ = min(π, |Δφ| + 2 φ̇_max T) bounds |Δφ| over the horizon. Then
    /// by Cauchy–Schwarz, for any unit (a, b) ≥ 0, d ≥ a |Δr| + b κ |Δφ| ≥ a s_r Δr + b κ s_φ Δφ
    /// (s the current signs), which is linear in the two UAVs' coordinates. (a, b) is the
    /// current direction of (|Δr|, κ|Δφ|), the tangent of the disc of radius d_min in that plane:
    /// radial separation (b = 0) when the UAVs share an angle, angular (a = 0) when they share a
    /// radius.
    pub fn new(own: &Polar, other: &Other, d_min: f64, limits: &Limits) -> Half {
        match other.role {
            Role::Member => Self::member(own, other, d_min, limits),
            Role::Holding | Role::Floor => Self::holding(own, other, d_min, limits),
            Role::Obstacle => Self::obstacle(own, other, d_min),
        }
    }

    /// A member's half (see [`Half::new`]).
    fn member(own: &Polar, other: &Other, d_min: f64, limits: &Limits) -> Half {
        let o = &other.polar;
        let g = wrap_pi(own.phi - o.phi);
        let dr = own.r - o.r;
        let t = limits.horizon_s;
        let low = |p: &Polar| p.r - (-p.rdot).max(0.0) * t - 0.5 * limits.v1_max * t * t;
        let rho = low(own).min(low(o)).max(limits.r_safe);
        let x0 = (g.abs() + 2.0 * limits.phidot_max * t).min(PI);
        let kappa = if x0 > 1e-12 {
            2.0 * rho * (0.5 * x0).sin() / x0
        } else {
            rho
        };
        let (ra, ca) = (dr.abs(), kappa * g.abs());
        let norm = ra.hypot(ca);
        let (a, b) = if norm > 1e-12 {
            (ra / norm, ca / norm)
        } else {
            (
                std::f64::consts::FRAC_1_SQRT_2,
                std::f64::consts::FRAC_1_SQRT_2,
            )
        };
        Half {
            a_r: a * side(dr, other.own_first),
            a_phi: b * kappa * side(g, other.own_first),
            r_mid: 0.5 * (own.r + o.r),
            rdot_mid: 0.5 * (own.rdot + o.rdot),
            phi_off: 0.5 * g,
            phidot_mid: 0.5 * (own.phidot + o.phidot),
            half_d: 0.5 * d_min,
        }
    }

    /// A holding vehicle's rows: the whole distance, angularly, at the radius ρ_h that its
    /// floor row keeps this UAV above. With both radii ≥ ρ_h, d ≥ 2ρ_h sin(|Δφ|/2), so
    /// s_φ (φ − φ_o(t)) ≥ θ = 2 asin(1.02 d_min/(2ρ_h)) keeps it whatever Δr. Scaled by ρ_h so
    /// that the row and its slack are in metres.
    fn holding(own: &Polar, other: &Other, d_min: f64, limits: &Limits) -> Half {
        let o = &other.polar;
        let t = limits.horizon_s;
        let rho_h = (own.r - (-own.rdot).max(0.0) * t - HOLD_MARGIN)
            .min(o.r)
            .max(limits.r_safe);
        if other.role == Role::Floor {
            return Half {
                a_r: 1.0,
                a_phi: 0.0,
                r_mid: 0.0,
                rdot_mid: 0.0,
                phi_off: 0.0,
                phidot_mid: 0.0,
                half_d: rho_h,
            };
        }
        let g = wrap_pi(own.phi - o.phi);
        let theta = 2.0 * (OBSTACLE_MARGIN * d_min / (2.0 * rho_h)).min(1.0).asin();
        Half {
            a_r: 0.0,
            a_phi: rho_h * side(g, other.own_first),
            r_mid: o.r,
            rdot_mid: o.rdot,
            phi_off: g,
            phidot_mid: o.phidot,
            half_d: rho_h * theta,
        }
    }

    /// An obstacle keeps no half, and an angular condition would stop the UAV behind it for
    /// good (it cannot pass along the circle): the whole distance, radially, outside it unless
    /// already well inside. d ≥ |Δr| ≥ ±Δr, so either sign bounds d.
    fn obstacle(own: &Polar, other: &Other, d_min: f64) -> Half {
        let o = &other.polar;
        let out = if own.r - o.r >= -0.5 * d_min {
            1.0
        } else {
            -1.0
        };
        Half {
            a_r: out,
            a_phi: 0.0,
            r_mid: o.r,
            rdot_mid: o.rdot,
            phi_off: wrap_pi(own.phi - o.phi),
            phidot_mid: o.phidot,
            half_d: OBSTACLE_MARGIN * d_min,
        }
    }

    /// The lower bound on a_r r(t) + a_φ (φ(t) − φ_own(0)) at time t after the release.
    pub fn bound(&self, t: f64) -> f64 {
        self.half_d
            + self.a_r * (self.r_mid + self.rdot_mid * t)
            + self.a_phi * (self.phidot_mid * t - self.phi_off)
    }

    /// How far the UAV at radius `r` and angle `dphi` from its own at the release (time `t`)
    /// is inside its half (≥ 0: the half holds), m.
    pub fn margin(&self, r: f64, dphi: f64, t: f64) -> f64 {
        self.a_r * r + self.a_phi * dphi - self.bound(t)
    }
}

/// What bounds a UAV's motion over the horizon, for [`Half::new`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// The horizon M δ, s.
    pub horizon_s: f64,
    /// Bound on |r̈|, m/s².
    pub v1_max: f64,
    /// Bound on |φ̇|, rad/s.
    pub phidot_max: f64,
    /// Every UAV keeps r ≥ r_safe, m.
    pub r_safe: f64,
}

/// The sign of `x`, an exact tie broken the same way on both sides of a pair (the UAV with the
/// smaller id takes +1).
fn side(x: f64, own_first: bool) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else if own_first {
        1.0
    } else {
        -1.0
    }
}

/// Wraps an angle into (−π, π].
pub(crate) fn wrap_pi(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(std::f64::consts::TAU) - PI;
    if w <= -PI {
        w + std::f64::consts::TAU
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn other(r: f64, phi: f64, own_first: bool) -> Other {
        Other {
            polar: Polar {
                r,
                rdot: 0.0,
                phi,
                phidot: 0.15,
            },
            dx: r * phi.cos(),
            dy: r * phi.sin(),
            own_first,
            role: Role::Member,
        }
    }

    const LIMITS: Limits = Limits {
        horizon_s: 0.5,
        v1_max: 1.0,
        phidot_max: 0.5,
        r_safe: 0.3,
    };

    #[test]
    fn the_two_halves_add_up_to_a_lower_bound_on_the_distance() {
        let mut s: u64 = 0x1234_5678_9ABC_DEF1;
        let mut uniform = |lo: f64, hi: f64| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            lo + (hi - lo) * ((s >> 11) as f64 / (1u64 << 53) as f64)
        };
        let mut checked = 0;
        for _ in 0..10_000 {
            let (a, b) = (
                other(uniform(0.5, 3.0), uniform(-3.1, 3.1), true),
                other(uniform(0.5, 3.0), uniform(-3.1, 3.1), false),
            );
            let ha = Half::new(&a.polar, &b, 0.8, &LIMITS);
            let hb = Half::new(&b.polar, &a, 0.8, &LIMITS);
            assert!((ha.a_r + hb.a_r).abs() < 1e-12 && (ha.a_phi + hb.a_phi).abs() < 1e-12);
            // Any motion within the limits: both halves' margins sum to the pair's lower bound.
            let t = uniform(0.0, 0.5);
            // Radii stay above ρ (r − ½ v1_max T² at rest), angles move at most φ̇_max T.
            let (ra, rb) = (
                a.polar.r + uniform(-0.12, 0.2),
                b.polar.r + uniform(-0.12, 0.2),
            );
            let (pa, pb) = (uniform(-0.25, 0.25), uniform(-0.25, 0.25));
            let (ma, mb) = (ha.margin(ra, pa, t), hb.margin(rb, pb, t));
            let wrapped = (wrap_pi(a.polar.phi - b.polar.phi) + pa - pb).abs() > PI;
            if ma >= 0.0 && mb >= 0.0 && !wrapped {
                checked += 1;
                let dphi = a.polar.phi + pa - b.polar.phi - pb;
                let d2 = (ra - rb).powi(2) + 4.0 * ra * rb * (0.5 * dphi).sin().powi(2);
                assert!(d2.sqrt() >= 0.8 - 1e-9, "{a:?} {b:?}: {}", d2.sqrt());
            }
        }
        assert!(checked > 1000, "{checked}");
    }

    #[test]
    fn same_angle_is_radial_same_radius_is_angular() {
        let own = other(2.0, 0.1, true).polar;
        let h = Half::new(&own, &other(1.0, 0.1, false), 0.8, &LIMITS);
        assert!(
            (h.a_r - 1.0).abs() < 1e-12 && h.a_phi.abs() < 1e-12,
            "{h:?}"
        );
        let h = Half::new(&own, &other(2.0, 0.6, false), 0.8, &LIMITS);
        assert!(h.a_r.abs() < 1e-12 && h.a_phi < 0.0, "{h:?}");
    }

    #[test]
    fn a_holding_vehicle_is_kept_the_whole_distance_angularly_above_a_radius_floor() {
        let own = Polar {
            r: 1.5,
            rdot: 0.0,
            phi: -0.8,
            phidot: 0.15,
        };
        let mut holding = other(1.5, 0.0, true);
        holding.polar.phidot = 0.0;
        holding.role = Role::Holding;
        let h = Half::new(&own, &holding, 0.8, &LIMITS);
        assert_eq!(h.a_r, 0.0, "angular only");
        // Behind it: φ − φ_o ≤ −θ with θ = 2 asin(1.02 d_min / (2 ρ)), ρ = 1.5 − HOLD_MARGIN.
        let rho = 1.5 - HOLD_MARGIN;
        let theta = 2.0 * (OBSTACLE_MARGIN * 0.8 / (2.0 * rho)).asin();
        assert!(
            h.margin(1.5, -theta - (-0.8), 0.0).abs() < 1e-12,
            "at the limit"
        );
        assert!(h.margin(1.5, -theta + 0.8 - 0.01, 0.0) > 0.0);
        assert!(h.margin(1.5, -theta + 0.8 + 0.01, 0.0) < 0.0);
        // At that angle and radius ρ the chord is the whole distance: 2ρ sin(θ/2) = 1.02 d_min.
        assert!((2.0 * rho * (theta / 2.0).sin() - OBSTACLE_MARGIN * 0.8).abs() < 1e-12);
        // Its floor: r ≥ ρ, whatever the angle.
        let floor = Half::new(
            &own,
            &Other {
                role: Role::Floor,
                ..holding
            },
            0.8,
            &LIMITS,
        );
        assert_eq!((floor.a_r, floor.a_phi), (1.0, 0.0));
        assert!(floor.margin(rho, 0.3, 0.2).abs() < 1e-12);
        // Both are gathered together, or neither.
        let mut near = Near::new(0.8);
        for _ in 0..2 {
            assert!(push_with_floor(&mut near, holding));
        }
        let roles: Vec<Role> = near.as_slice().iter().map(|o| o.role).collect();
        assert_eq!(
            roles,
            [Role::Holding, Role::Floor, Role::Holding, Role::Floor]
        );
        assert!(push_with_floor(&mut near, other(1.5, 1.0, true)));
        assert!(
            !push_with_floor(&mut near, holding),
            "one slot left: not half a pair"
        );
        assert_eq!(near.len(), 5);
    }

    #[test]
    fn an_obstacle_is_kept_the_whole_distance_radially_outside_it() {
        let own = Polar {
            r: 1.5,
            rdot: 0.0,
            phi: 0.3,
            phidot: 0.15,
        };
        let mut obstacle = other(1.5, 0.0, true);
        obstacle.polar.phidot = 0.0;
        obstacle.role = Role::Obstacle;
        let h = Half::new(&own, &obstacle, 0.8, &LIMITS);
        assert_eq!((h.a_r, h.a_phi), (1.0, 0.0), "radial, outside");
        // r ≥ 1.5 + 0.8 (and the margin), wherever the angle is.
        let need = 1.5 + OBSTACLE_MARGIN * 0.8;
        assert!(h.margin(need, 0.7, 0.2).abs() < 1e-12);
        assert!(h.margin(need - 0.01, 0.0, 0.0) < 0.0);
        // Well inside it already: inside it stays.
        let inner = Polar { r: 0.9, ..own };
        let h = Half::new(&inner, &obstacle, 0.8, &LIMITS);
        assert_eq!(h.a_r, -1.0);
        assert!(h.margin(1.5 - OBSTACLE_MARGIN * 0.8, 0.0, 0.0).abs() < 1e-12);
        // A cooperating neighbour at the same place is shared half and half, along the angle.
        let shared = Half::new(&own, &other(1.5, 0.0, true), 0.8, &LIMITS);
        assert!(shared.a_phi > 0.0 && shared.a_r.abs() < 1e-12);
    }
}
