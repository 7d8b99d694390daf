//! Encirclement geometry relative to the target (docs/ARCHITECTURE.md §4.2).
//!
//! - [`polar`]: the polar state (r, ṙ, φ, φ̇) of one UAV about the target, with ṙ and φ̇ taken from
//!   the velocities (never from differenced angles).
//! - [`Ring`]: the live UAVs sorted by φ, built once per state sample and shared by every
//!   controller, giving each UAV its leader, its lagger and the gaps to them in O(1).
//! - [`adaptive_phi_d`]: the adaptive angular speed φ_Di of eq. 33.

use std::f64::consts::TAU;

/// Polar state of a UAV relative to the target.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Polar {
    /// Distance to the target, r = ‖p − p_o‖ (m).
    pub r: f64,
    /// Radial speed ṙ (m/s).
    pub rdot: f64,
    /// Angle φ = atan2(y − yo, x − xo), in (−π, π] (rad).
    pub phi: f64,
    /// Angular speed φ̇ (rad/s), counter-clockwise positive.
    pub phidot: f64,
}

/// Polar state from the relative position (dx, dy) = p − p_o and relative velocity
/// (dvx, dvy) = ṗ − ṗ_o.
///
/// - ṙ = (Δx·Δẋ + Δy·Δẏ)/r and φ̇ = (Δx·Δẏ − Δy·Δẋ)/r².
/// - At r = 0 the polar state is undefined: ṙ and φ̇ are NaN, so a caller that validates its input
///   (such as the agents' LMPC, `encircle_agents::lmpc::Lmpc::solve`) treats it as invalid.
pub fn polar(dx: f64, dy: f64, dvx: f64, dvy: f64) -> Polar {
    let r = dx.hypot(dy);
    let (rdot, phidot) = if r > 0.0 {
        ((dx * dvx + dy * dvy) / r, (dx * dvy - dy * dvx) / (r * r))
    } else {
        (f64::NAN, f64::NAN)
    };
    Polar {
        r,
        rdot,
        phi: dy.atan2(dx),
        phidot,
    }
}

/// Wraps an angle into [0, 2π). A non-finite angle stays non-finite.
pub fn wrap_2pi(a: f64) -> f64 {
    let w = a.rem_euclid(TAU);
    // rem_euclid of a tiny negative angle rounds up to exactly 2π.
    if w >= TAU {
        0.0
    } else {
        w
    }
}

/// The adaptive desired angular speed of eq. 33: φ_Di = φ_D + (γ/3)(Δlead − Δlag).
pub fn adaptive_phi_d(phi_d: f64, gamma: f64, d_lead: f64, d_lag: f64) -> f64 {
    phi_d + gamma / 3.0 * (d_lead - d_lag)
}

/// The gap tolerance of a settled formation, rad (docs/ARCHITECTURE.md §4.5).
pub const SETTLED_GAP_TOL: f64 = 0.05;

/// The live count of the last formation a UAV saw settled: `n_live` when both its gaps are
/// within [`SETTLED_GAP_TOL`] of 2π/n_live, `settled` otherwise (non-finite gaps never settle).
pub fn settled_count(settled: usize, n_live: usize, d_lead: f64, d_lag: f64) -> usize {
    let want = TAU / n_live.max(1) as f64;
    let near = |d: f64| (d - want).abs() < SETTLED_GAP_TOL;
    if n_live > 0 && near(d_lead) && near(d_lag) {
        n_live
    } else {
        settled
    }
}

/// Whether every gap of `ring` is within `tol` of 2π/n (an empty ring is not).
pub fn evenly_spaced(ring: &Ring, tol: f64) -> bool {
    let want = TAU / ring.len().max(1) as f64;
    !ring.is_empty() && ring.gaps().all(|g| (g - want).abs() < tol)
}

/// Whether a UAV is re-spacing: its live count differs from that of the last formation it saw
/// settled (after a crash, a removal or a rejoin), so that eq. 33 may use its recovery γ.
pub fn recovering(settled: usize, n_live: usize) -> bool {
    settled != n_live
}

/// A UAV's neighbours on the ring, and the gaps to them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Neighbours {
    /// The leader: the next UAV counter-clockwise (next larger φ, wrapping).
    pub lead: usize,
    /// The lagger: the previous UAV (next smaller φ, wrapping).
    pub lag: usize,
    /// Δlead = wrap₀,₂π(φ_lead − φ_i), in (0, 2π] (2π when the UAV is alone).
    pub d_lead: f64,
    /// Δlag = wrap₀,₂π(φ_i − φ_lag), in (0, 2π] (2π when the UAV is alone).
    pub d_lag: f64,
}

/// Marks an id that is not on the ring.
const ABSENT: usize = usize::MAX;

/// The live UAVs sorted by φ (docs/ARCHITECTURE.md §4.2, "Neighbours").
///
/// Build it once per state sample with [`Ring::rebuild`] (O(N log N)) and share it between all the
/// controllers; [`Ring::neighbours`] is then O(1) per UAV.
///
/// Memory: [`Ring::with_capacity`]`(max_ids)` allocates once a ring of `max_ids` (φ, id) pairs and a
/// reverse index of `max_ids` positions. `rebuild` never allocates.
///
/// Gaps are measured between consecutive sorted angles, so the N gaps always sum to 2π, and
/// Δlead of a UAV is the Δlag of its leader. They equal wrap₀,₂π of the angle differences, except
/// that UAVs sharing one angle get a gap of 0 between them and the gap that closes the ring is 2π
/// rather than 0.
#[derive(Clone, Debug)]
pub struct Ring {
    /// (φ wrapped into [0, 2π), id), sorted by φ then id.
    order: Vec<(f64, usize)>,
    /// id → position in `order`, or [`ABSENT`].
    position: Vec<usize>,
    /// Entries the last `rebuild` ignored.
    rejected: usize,
}

impl Ring {
    /// An empty ring for UAV ids `0..max_ids`. Allocates all of its memory.
    pub fn with_capacity(max_ids: usize) -> Ring {
        Ring {
            order: Vec::with_capacity(max_ids),
            position: vec![ABSENT; max_ids],
            rejected: 0,
        }
    }

    /// The number of ids the ring can hold (`max_ids` of [`Ring::with_capacity`]).
    pub fn capacity(&self) -> usize {
        self.position.len()
    }

    /// Rebuilds the ring from the live UAVs, as `(id, φ)` pairs in any order. φ may be any finite
    /// angle; it is wrapped into [0, 2π).
    ///
    /// Entries are ignored (and counted by [`Ring::rejected`]) when the id is not below
    /// `max_ids`, when φ is not finite, or when the id was already given. Never allocates.
    pub fn rebuild(&mut self, live: impl Iterator<Item = (usize, f64)>) {
        for &(_, id) in &self.order {
            self.position[id] = ABSENT;
        }
        self.order.clear();
        self.rejected = 0;
        for (id, phi) in live {
            // `order.len() < capacity` holds whenever the id checks pass, since ids are distinct.
            if id >= self.position.len() || !phi.is_finite() || self.position[id] != ABSENT {
                self.rejected += 1;
                continue;
            }
            // Temporary mark, so that a repeated id is caught; replaced below.
            self.position[id] = 0;
            self.order.push((wrap_2pi(phi), id));
        }
        self.order
            .sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for (k, &(_, id)) in self.order.iter().enumerate() {
            self.position[id] = k;
        }
    }

    /// The number of UAVs on the ring (N).
    pub fn len(&self) -> usize {
        self.order.len()
    }

    /// Whether the ring holds no UAV.
    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    /// How many entries the last [`Ring::rebuild`] ignored.
    pub fn rejected(&self) -> usize {
        self.rejected
    }

    /// Whether UAV `id` is on the ring.
    pub fn contains(&self, id: usize) -> bool {
        self.position.get(id).is_some_and(|&p| p != ABSENT)
    }

    /// The UAVs in counter-clockwise order, as `(id, φ)` with φ in [0, 2π).
    pub fn iter(&self) -> impl Iterator<Item = (usize, f64)> + '_ {
        self.order.iter().map(|&(phi, id)| (id, phi))
    }

    /// The position of UAV `id` in counter-clockwise order (0 = smallest φ), if it is on the ring.
    pub fn position(&self, id: usize) -> Option<usize> {
        self.position.get(id).copied().filter(|&p| p != ABSENT)
    }

    /// The id of the UAV at position `k` (see [`Ring::position`]); `k` must be below
    /// [`Ring::len`].
    pub fn id_at(&self, k: usize) -> usize {
        self.order[k].1
    }

    /// The angle in [0, 2π) of the UAV at position `k`; `k` must be below [`Ring::len`].
    pub fn angle_at(&self, k: usize) -> f64 {
        self.order[k].0
    }

    /// The first position whose angle is above `phi` (rad, in [0, 2π)): [`Ring::len`] if none.
    pub fn first_after(&self, phi: f64) -> usize {
        self.order.partition_point(|o| o.0 <= phi)
    }

    /// The leader, the lagger and the gaps to them of UAV `id`, or `None` if it is not on the
    /// ring. A UAV alone is its own leader and lagger, with both gaps 2π. O(1).
    pub fn neighbours(&self, id: usize) -> Option<Neighbours> {
        let p = *self.position.get(id)?;
        if p == ABSENT {
            return None;
        }
        let n = self.order.len();
        let lead = (p + 1) % n;
        let lag = (p + n - 1) % n;
        Some(Neighbours {
            lead: self.order[lead].1,
            lag: self.order[lag].1,
            d_lead: self.gap(p),
            d_lag: self.gap(lag),
        })
    }

    /// The gap from position `k` to the next position counter-clockwise.
    fn gap(&self, k: usize) -> f64 {
        let n = self.order.len();
        if k + 1 < n {
            self.order[k + 1].0 - self.order[k].0
        } else {
            self.order[0].0 + TAU - self.order[k].0
        }
    }

    /// The N gaps between angle-sorted UAVs, in counter-clockwise order starting after the UAV
    /// with the smallest φ. They sum to 2π (up to rounding); none for an empty ring.
    pub fn gaps(&self) -> impl Iterator<Item = f64> + '_ {
        (0..self.order.len()).map(|k| self.gap(k))
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_uav_recovers_until_its_gaps_settle_at_the_new_live_count() {
        let third = TAU / 3.0;
        // Four settled; a crash leaves three with gaps π/2 and π: re-spacing.
        let s = settled_count(4, 3, TAU / 4.0, TAU / 2.0);
        assert_eq!(s, 4);
        assert!(recovering(s, 3));
        // Both gaps within the tolerance of 2π/3: settled with three, no longer re-spacing.
        let s = settled_count(s, 3, third + 0.04, third - 0.04);
        assert_eq!(s, 3);
        assert!(!recovering(s, 3));
        // The crashed UAV rejoins: four live against a formation of three.
        assert!(recovering(settled_count(s, 4, third, third), 4));
        assert_eq!(settled_count(3, 4, f64::NAN, TAU / 4.0), 3);
    }

    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn wrap_into_zero_two_pi() {
        assert_eq!(wrap_2pi(0.0), 0.0);
        assert!((wrap_2pi(-0.5) - (TAU - 0.5)).abs() < 1e-15);
        assert!((wrap_2pi(TAU + 0.25) - 0.25).abs() < 1e-15);
        assert!((wrap_2pi(-3.0 * TAU + 1.0) - 1.0).abs() < 1e-12);
        assert_eq!(wrap_2pi(TAU), 0.0);
        let tiny = wrap_2pi(-1e-18);
        assert!((0.0..TAU).contains(&tiny));
        assert!(wrap_2pi(f64::NAN).is_nan());
    }

    #[test]
    fn polar_of_circular_motion() {
        // p(t) = p_o + R (cos ωt, sin ωt), velocity R ω (−sin ωt, cos ωt).
        let (radius, omega) = (1.5, 0.15);
        for k in 0..50 {
            let a = -PI + 0.13 * f64::from(k);
            let p = polar(
                radius * a.cos(),
                radius * a.sin(),
                -radius * omega * a.sin(),
                radius * omega * a.cos(),
            );
            assert!((p.r - radius).abs() < 1e-12);
            assert!(p.rdot.abs() < 1e-12);
            assert!((p.phidot - omega).abs() < 1e-12);
            assert!((wrap_2pi(p.phi) - wrap_2pi(a)).abs() < 1e-9);
        }
        // Clockwise, spiralling out.
        let p = polar(0.0, 2.0, 1.0, 0.5);
        assert!((p.rdot - 0.5).abs() < 1e-15);
        assert!((p.phidot + 0.5).abs() < 1e-15);
        assert!((p.phi - PI / 2.0).abs() < 1e-15);
        // Undefined at the target.
        let p = polar(0.0, 0.0, 1.0, 0.0);
        assert_eq!(p.r, 0.0);
        assert!(p.phidot.is_nan() && p.rdot.is_nan());
    }

    #[test]
    fn adaptive_law() {
        let third = TAU / 3.0;
        assert_eq!(adaptive_phi_d(0.15, 0.1, third, third), 0.15);
        // Far from the leader: speed up.
        assert!((adaptive_phi_d(0.15, 0.3, 3.0, 1.0) - 0.35).abs() < 1e-15);
    }

    #[test]
    fn ring_orders_with_wrap_around() {
        let mut ring = Ring::with_capacity(8);
        // φ given in (−π, π]: 3 at −0.1 (i.e. 2π − 0.1) is the last counter-clockwise.
        ring.rebuild([(5, 1.0), (3, -0.1), (0, 0.2), (7, 3.0)].into_iter());
        assert_eq!(ring.len(), 4);
        let ids: Vec<usize> = ring.iter().map(|(id, _)| id).collect();
        assert_eq!(ids, [0, 5, 7, 3]);

        let n3 = ring.neighbours(3).expect("3 is live");
        assert_eq!((n3.lead, n3.lag), (0, 7));
        assert!((n3.d_lead - 0.3).abs() < 1e-12);
        assert!((n3.d_lag - (TAU - 0.1 - 3.0)).abs() < 1e-12);

        let n0 = ring.neighbours(0).expect("0 is live");
        assert_eq!((n0.lead, n0.lag), (5, 3));
        assert!((n0.d_lead - 0.8).abs() < 1e-12);
        assert!((n0.d_lag - 0.3).abs() < 1e-12);
        // Δlead of a UAV is Δlag of its leader, and both agree with wrap₀,₂π.
        for (id, phi) in ring.iter() {
            let n = ring.neighbours(id).expect("live");
            let lead = ring.neighbours(n.lead).expect("live");
            assert_eq!(n.d_lead, lead.d_lag);
            let phi_lead = ring.iter().find(|&(i, _)| i == n.lead).expect("live").1;
            assert!((n.d_lead - wrap_2pi(phi_lead - phi)).abs() < 1e-12);
        }

        assert!(ring.neighbours(1).is_none());
        assert!(ring.neighbours(100).is_none());
        assert!(!ring.contains(1) && ring.contains(7));
    }

    #[test]
    fn neighbours_after_an_overtake() {
        let mut ring = Ring::with_capacity(3);
        ring.rebuild([(0, 0.0), (1, 0.5), (2, 4.0)].into_iter());
        assert_eq!(ring.neighbours(0).map(|n| n.lead), Some(1));
        // UAV 0 overtakes UAV 1.
        ring.rebuild([(0, 0.7), (1, 0.5), (2, 4.0)].into_iter());
        let n0 = ring.neighbours(0).expect("live");
        assert_eq!((n0.lead, n0.lag), (2, 1));
        assert!((n0.d_lead - 3.3).abs() < 1e-12);
        assert!((n0.d_lag - 0.2).abs() < 1e-12);
        let n1 = ring.neighbours(1).expect("live");
        assert_eq!((n1.lead, n1.lag), (0, 2));
        // A loss: UAV 2 is gone.
        ring.rebuild([(0, 0.7), (1, 0.5)].into_iter());
        assert!(ring.neighbours(2).is_none());
        let n0 = ring.neighbours(0).expect("live");
        assert_eq!((n0.lead, n0.lag), (1, 1));
        assert!((n0.d_lead - (TAU - 0.2)).abs() < 1e-12);
        assert!((n0.d_lag - 0.2).abs() < 1e-12);
    }

    #[test]
    fn single_uav_and_empty_ring() {
        let mut ring = Ring::with_capacity(4);
        assert!(ring.is_empty());
        assert_eq!(ring.gaps().count(), 0);
        ring.rebuild(std::iter::once((2, -2.0)));
        let n = ring.neighbours(2).expect("live");
        assert_eq!((n.lead, n.lag), (2, 2));
        assert_eq!((n.d_lead, n.d_lag), (TAU, TAU));
        let gaps: Vec<f64> = ring.gaps().collect();
        assert_eq!(gaps, [TAU]);
    }

    #[test]
    fn gaps_sum_to_two_pi() {
        let mut ring = Ring::with_capacity(64);
        let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
        for n in 1..64 {
            let live = (0..n).map(|id| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (id, (s >> 11) as f64 / (1u64 << 53) as f64 * 20.0 - 10.0)
            });
            ring.rebuild(live);
            assert_eq!(ring.len(), n);
            assert!(ring.gaps().all(|g| (0.0..=TAU).contains(&g)));
            let sum: f64 = ring.gaps().sum();
            assert!((sum - TAU).abs() < 1e-12, "n = {n}: sum {sum}");
        }
    }

    #[test]
    fn rebuild_rejects_bad_entries_without_allocating() {
        let mut ring = Ring::with_capacity(3);
        let before = ring.order.as_ptr();
        ring.rebuild([(0, 1.0), (3, 1.0), (1, f64::NAN), (0, 2.0), (2, 2.0)].into_iter());
        assert_eq!(ring.len(), 2);
        assert_eq!(ring.rejected(), 3);
        assert_eq!(ring.neighbours(0).map(|n| n.lead), Some(2));
        assert!(!ring.contains(1));
        ring.rebuild([(0, 1.0), (1, 1.5), (2, 2.0)].into_iter());
        assert_eq!(ring.rejected(), 0);
        assert_eq!(ring.order.as_ptr(), before);
        assert_eq!(ring.capacity(), 3);
    }
}
