//! What the vehicles do to each other, once per tick from their true positions: the near-miss
//! check (two vehicles closer than `controller.d_min`) and the rotor wash, both over the pairs
//! the [`Grid`] finds, so the tick costs O(N) rather than O(N²). Every buffer is allocated in
//! [`Separation::new`].

use encircle_runtime::scenario::Scenario;

use crate::dynamics::Wash;
use encircle_runtime::grid::Grid;

pub struct Separation {
    grid: Grid,
    d_min: f64,
    wash: Wash,
    /// The positions of the last update.
    p: Vec<[f64; 2]>,
    /// Per vehicle: the wash's acceleration, held over the coming tick, m/s².
    acc: Vec<[f64; 2]>,
    /// Per vehicle: closer than d_min to another vehicle.
    near: Vec<bool>,
}

impl Separation {
    pub fn new(scenario: &Scenario) -> Self {
        let n = scenario.swarm.n;
        let d_min = scenario.d_min();
        let wash = Wash::new(&scenario.plant.wash, n, scenario.tick_s());
        let reach = if wash.is_on() { wash.cutoff() } else { 0.0 };
        Self {
            grid: Grid::new(n, d_min.max(reach)),
            d_min,
            wash,
            p: Vec::with_capacity(n),
            acc: vec![[0.0; 2]; n],
            near: vec![false; n],
        }
    }

    /// Whether there is anything to compute: a separation to check, or a wash.
    pub fn is_on(&self) -> bool {
        self.d_min > 0.0 || self.wash.is_on()
    }

    /// The vehicles are at `positions` (in vehicle order) at a new tick: finds the near misses,
    /// and the wash for the tick that starts here; then moves the turbulence on.
    pub fn update(&mut self, positions: impl IntoIterator<Item = [f64; 2]>) {
        if !self.is_on() {
            return;
        }
        self.p.clear();
        self.p.extend(positions.into_iter().take(self.p.capacity()));
        self.grid.rebuild(self.p.iter().copied());
        self.near.fill(false);
        self.acc.fill([0.0; 2]);
        let (d_min, wash, p) = (self.d_min, &self.wash, &self.p);
        let (near, acc) = (&mut self.near, &mut self.acc);
        self.grid.pairs_within(self.grid.cell(), |i, j, d| {
            if d < d_min {
                near[i] = true;
                near[j] = true;
            }
            if wash.is_on() {
                wash.add_pair(acc, p, (i, j), d);
            }
        });
        if self.wash.is_on() {
            self.wash.advance();
        }
    }

    /// Whether vehicle `i` was closer than d_min to another at the last update.
    pub fn near_miss(&self, i: usize) -> bool {
        self.near.get(i).copied().unwrap_or(false)
    }

    /// The wash's acceleration on vehicle `i` over the tick of the last update, m/s².
    pub fn wash(&self, i: usize) -> [f64; 2] {
        self.acc.get(i).copied().unwrap_or([0.0; 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use encircle_runtime::scenario::ScenarioSource;

    fn scenario(extra: &str) -> Scenario {
        let text = format!(
            "[swarm]\nn = 4\n[plant]\ninitial = [[1.5, 0.0], [0.0, 1.5], [-1.5, 0.0], [0.0, -1.5]]\n{extra}"
        );
        ScenarioSource::from_str("t", &text)
            .unwrap()
            .load()
            .unwrap()
    }

    #[test]
    fn near_misses_are_the_pairs_closer_than_d_min_and_zero_turns_them_off() {
        let mut s = Separation::new(&scenario(""));
        let p = [[1.5, 0.0], [1.5, 0.7], [-1.5, 0.0], [0.0, -1.5]];
        s.update(p);
        let near: Vec<bool> = (0..4).map(|i| s.near_miss(i)).collect();
        assert_eq!(near, [true, true, false, false], "0.7 m < 0.8 m");
        assert_eq!(s.wash(0), [0.0; 2], "no wash unless asked for");
        s.update([[1.5, 0.0], [1.5, 0.9], [-1.5, 0.0], [0.0, -1.5]]);
        assert!((0..4).all(|i| !s.near_miss(i)), "apart again");
        let mut off = Separation::new(&scenario("[controller]\nd_min = 0.0\n"));
        assert!(!off.is_on());
        off.update(p);
        assert!((0..4).all(|i| !off.near_miss(i)));
    }

    #[test]
    fn the_near_miss_distance_is_the_grids_to_the_last_bit() {
        // Two pairs 0.8 m apart to within one ulp, where hypot and √(dx² + dy²) round to the two
        // doubles either side of d_min; python/tests/test_vehicles.py holds the Python plant to
        // the same two answers.
        let mut s = Separation::new(&scenario(""));
        for ((dx, dy), near) in [
            ((0.253041415443653, 0.7589269016646284), false),
            ((0.11742447254492078, 0.7913352597019465), true),
        ] {
            s.update([[dx, dy], [0.0, 0.0], [-5.0, 0.0], [0.0, -5.0]]);
            assert_eq!([s.near_miss(0), s.near_miss(1)], [near, near], "{dx} {dy}");
            assert_ne!(f64::hypot(dx, dy) < 0.8, near, "not a boundary pair");
        }
    }

    #[test]
    fn the_wash_of_each_neighbour_within_5_lengths_adds_up() {
        let mut s = Separation::new(&scenario(
            "[plant.wash]\nstrength = 0.3\nlength = 0.6\nturbulence = 0.0\n",
        ));
        let p = [[1.5, 0.0], [1.5, 0.7], [-1.6, 0.0], [0.0, -1.5]];
        s.update(p);
        for i in 0..4 {
            let mut want = [0.0; 2];
            for j in (0..4).filter(|&j| j != i) {
                let (dx, dy) = (p[i][0] - p[j][0], p[i][1] - p[j][1]);
                let d = dx.hypot(dy);
                if d < 3.0 {
                    let push = 0.3 * (-d / 0.6).exp();
                    want[0] += push * dx / d;
                    want[1] += push * dy / d;
                }
            }
            let a = s.wash(i);
            assert!(
                (a[0] - want[0]).abs() < 1e-12 && (a[1] - want[1]).abs() < 1e-12,
                "{i}: {a:?} {want:?}"
            );
        }
        // UAV 0 is pushed down by 1, 0.7 m above it, and hardly by 3; 2 is beyond 3 m.
        assert!(s.wash(0)[1] < -0.08 && s.wash(2)[0] < 0.0);
    }
}
