//! Neighbour search in O(N) per tick: a uniform grid of square cells, hashed into a table of
//! buckets and filled by a counting sort, rebuilt from scratch at every sample into buffers
//! allocated once.
//!
//! Cells are unbounded (a point anywhere lands in cell ⌊x/c⌋, ⌊y/c⌋), and a cell's bucket is a
//! hash of its coordinates into a table of at least twice the capacity, so one outlier far away
//! costs nothing and two cells that share a bucket only cost a few extra comparisons: every
//! lookup compares a point's own cell, not its bucket. With the cell at least the cutoff, the
//! pairs within the cutoff lie in the 3 × 3 cells around a point, so a sweep visits each point's
//! few neighbours rather than all N: O(N) per rebuild and per sweep while the number of points
//! per cell stays bounded, which the physical size of the vehicles guarantees.

/// The distance between two points, √(dx² + dy²). Not `f64::hypot`, which guards against
/// overflow and underflow at several times the cost (a profile of the monitor at N = 1000 put
/// hypot at 23 % of its CPU); positions in metres are far from both limits. Every distance the
/// grid and its reference scans compare is this one, so they agree to the bit.
#[inline]
pub fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
    (dx * dx + dy * dy).sqrt()
}

/// A uniform grid over up to `capacity` points, indexed as they were given to
/// [`Grid::rebuild`]. Points that are not finite take no part.
#[derive(Debug, Clone)]
pub struct Grid {
    cell: f64,
    /// Table size − 1 (the size is a power of two).
    mask: usize,
    xy: Vec<[f64; 2]>,
    /// Per point: its cell, or `None` for a point that takes no part.
    cell_of: Vec<Option<(i64, i64)>>,
    /// Per bucket b: its points are `order[start[b]..start[b + 1]]`.
    start: Vec<u32>,
    order: Vec<u32>,
    /// Per point: its bucket (the counting sort's key).
    bucket_of: Vec<u32>,
}

impl Grid {
    /// A grid of square cells of side `cell` (m, > 0) for at most `capacity` points. A cutoff
    /// of at most `cell` is the cheap case: a search then looks at 3 × 3 cells.
    pub fn new(capacity: usize, cell: f64) -> Self {
        let cell = if cell.is_finite() && cell > 0.0 {
            cell
        } else {
            1.0
        };
        let table = (2 * capacity).next_power_of_two().max(16);
        Self {
            cell,
            mask: table - 1,
            xy: Vec::with_capacity(capacity),
            cell_of: Vec::with_capacity(capacity),
            start: vec![0; table + 1],
            order: Vec::with_capacity(capacity),
            bucket_of: Vec::with_capacity(capacity),
        }
    }

    /// The side of a cell, m.
    pub fn cell(&self) -> f64 {
        self.cell
    }

    /// Sets the side of a cell (m, > 0; anything else is ignored) for the next rebuild.
    pub fn set_cell(&mut self, cell: f64) {
        if cell.is_finite() && cell > 0.0 {
            self.cell = cell;
        }
    }

    /// Points given to the last rebuild (those that take no part included).
    pub fn len(&self) -> usize {
        self.xy.len()
    }

    pub fn is_empty(&self) -> bool {
        self.xy.is_empty()
    }

    /// Point `i` of the last rebuild.
    pub fn point(&self, i: usize) -> [f64; 2] {
        self.xy[i]
    }

    fn cell_at(&self, p: [f64; 2]) -> Option<(i64, i64)> {
        let finite = p[0].is_finite() && p[1].is_finite();
        // `as` saturates, so a far-out point lands in an edge cell rather than wrapping.
        finite.then(|| {
            (
                (p[0] / self.cell).floor() as i64,
                (p[1] / self.cell).floor() as i64,
            )
        })
    }

    fn bucket(&self, c: (i64, i64)) -> usize {
        let h = (c.0 as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
            ^ (c.1 as u64).wrapping_mul(0xc2b2_ae3d_27d4_eb4f);
        ((h ^ (h >> 29)) as usize) & self.mask
    }

    /// Sorts `points` into their cells (beyond the capacity, points are left out). No
    /// allocation: the buffers were sized by [`Grid::new`].
    pub fn rebuild(&mut self, points: impl IntoIterator<Item = [f64; 2]>) {
        let capacity = self.xy.capacity();
        self.xy.clear();
        self.xy.extend(points.into_iter().take(capacity));
        self.cell_of.clear();
        self.bucket_of.clear();
        self.start.fill(0);
        for k in 0..self.xy.len() {
            let c = self.cell_at(self.xy[k]);
            let b = c.map_or(u32::MAX, |c| self.bucket(c) as u32);
            self.cell_of.push(c);
            self.bucket_of.push(b);
            if c.is_some() {
                self.start[b as usize + 1] += 1;
            }
        }
        for b in 1..self.start.len() {
            self.start[b] += self.start[b - 1];
        }
        // Place each point at its bucket's next free slot: `start[b]` runs ahead while filling,
        // and ends up where bucket b + 1 begins, so shifting back restores every start.
        let placed = self.start[self.start.len() - 1] as usize;
        self.order.clear();
        self.order.resize(placed, 0);
        for k in 0..self.xy.len() {
            let b = self.bucket_of[k];
            if b != u32::MAX {
                let slot = &mut self.start[b as usize];
                self.order[*slot as usize] = k as u32;
                *slot += 1;
            }
        }
        for b in (1..self.start.len()).rev() {
            self.start[b] = self.start[b - 1];
        }
        self.start[0] = 0;
    }

    /// The points of cell `c`.
    fn in_cell(&self, c: (i64, i64)) -> impl Iterator<Item = usize> + '_ {
        let b = self.bucket(c);
        self.order[self.start[b] as usize..self.start[b + 1] as usize]
            .iter()
            .map(|&j| j as usize)
            .filter(move |&j| self.cell_of[j] == Some(c))
    }

    fn distance(&self, i: usize, j: usize) -> f64 {
        distance(self.xy[i], self.xy[j])
    }

    /// Calls `f(i, j, d)` once for every pair i < j closer than `cutoff` (d < cutoff, m).
    pub fn pairs_within(&self, cutoff: f64, mut f: impl FnMut(usize, usize, f64)) {
        let reach = self.reach(cutoff);
        if self.too_wide(reach) {
            // A cutoff far beyond the cell: comparing all pairs is cheaper than the cells.
            for i in (0..self.xy.len()).filter(|&i| self.cell_of[i].is_some()) {
                for j in (i + 1..self.xy.len()).filter(|&j| self.cell_of[j].is_some()) {
                    let d = self.distance(i, j);
                    if d < cutoff {
                        f(i, j, d);
                    }
                }
            }
            return;
        }
        for i in 0..self.xy.len() {
            let Some(c) = self.cell_of[i] else { continue };
            for dx in -reach..=reach {
                for dy in -reach..=reach {
                    let n = (c.0.wrapping_add(dx), c.1.wrapping_add(dy));
                    for j in self.in_cell(n).filter(|&j| j > i) {
                        let d = self.distance(i, j);
                        if d < cutoff {
                            f(i, j, d);
                        }
                    }
                }
            }
        }
    }

    /// How many cells away a point closer than `cutoff` can be.
    fn reach(&self, cutoff: f64) -> i64 {
        if cutoff.is_finite() {
            ((cutoff / self.cell).ceil() as i64).max(1)
        } else {
            i64::MAX / 4
        }
    }

    /// Whether the (2r + 1)² cells within `r` are more than the points are many.
    fn too_wide(&self, r: i64) -> bool {
        r > 1 && (2 * r + 1).saturating_mul(2 * r + 1) > 4 * self.xy.len() as i64 + 9
    }

    /// The nearest other point to point `i` closer than `within` (m; infinite: any), and its
    /// distance. Searches rings of cells outwards until no closer point can be left; a ring
    /// wider than the points are many gives way to a scan of all points, so a point far from
    /// every other costs O(N), not more.
    pub fn nearest(&self, i: usize, within: f64) -> Option<(usize, f64)> {
        let c = self.cell_of.get(i).copied().flatten()?;
        let mut best: Option<(usize, f64)> = None;
        let bound = |best: Option<(usize, f64)>| best.map_or(within, |b| b.1.min(within));
        let mut r: i64 = 0;
        loop {
            // Every point of ring r is at least (r − 1) cells away.
            if (r - 1).max(0) as f64 * self.cell >= bound(best) {
                return best;
            }
            if self.too_wide(r) {
                return self.scan(i, bound(best)).or(best);
            }
            for (dx, dy) in ring(r) {
                let n = (c.0.wrapping_add(dx), c.1.wrapping_add(dy));
                for j in self.in_cell(n).filter(|&j| j != i) {
                    let d = self.distance(i, j);
                    if d < bound(best) {
                        best = Some((j, d));
                    }
                }
            }
            r += 1;
        }
    }

    /// Whether no point of the last rebuild is closer than `within` (m) to `q`, a point that
    /// need not be in the grid: the scatter of initial positions asks it of each candidate. A
    /// non-finite `q` is clear of nothing.
    pub fn clear_of(&self, q: [f64; 2], within: f64) -> bool {
        let Some(c) = self.cell_at(q) else {
            return false;
        };
        let reach = self.reach(within);
        if self.too_wide(reach) {
            return (0..self.xy.len())
                .filter(|&j| self.cell_of[j].is_some())
                .all(|j| distance(q, self.xy[j]) >= within);
        }
        (-reach..=reach).all(|dx| {
            (-reach..=reach).all(|dy| {
                let n = (c.0.wrapping_add(dx), c.1.wrapping_add(dy));
                self.in_cell(n).all(|j| distance(q, self.xy[j]) >= within)
            })
        })
    }

    /// The nearest point to `i` closer than `within`, by a scan of all points.
    fn scan(&self, i: usize, within: f64) -> Option<(usize, f64)> {
        let mut best: Option<(usize, f64)> = None;
        for j in (0..self.xy.len()).filter(|&j| j != i && self.cell_of[j].is_some()) {
            let d = self.distance(i, j);
            if d < best.map_or(within, |b| b.1) {
                best = Some((j, d));
            }
        }
        best
    }
}

/// The offsets of the cells at Chebyshev distance `r` (the centre alone for r = 0).
fn ring(r: i64) -> impl Iterator<Item = (i64, i64)> {
    let side = (-r..=r).flat_map(move |d| [(d, -r), (d, r)]);
    let ends = (1 - r..r).flat_map(move |d| [(-r, d), (r, d)]);
    let centre = (r == 0).then_some((0, 0));
    centre
        .into_iter()
        .chain(side.filter(move |_| r > 0))
        .chain(ends)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fault::Rng;

    /// Every pair i < j closer than `cutoff`, by comparing all of them.
    fn brute_pairs(p: &[[f64; 2]], cutoff: f64) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        for i in 0..p.len() {
            for j in i + 1..p.len() {
                let d = distance(p[i], p[j]);
                if d < cutoff {
                    out.push((i, j));
                }
            }
        }
        out
    }

    fn grid_pairs(g: &Grid, cutoff: f64) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        g.pairs_within(cutoff, |i, j, d| {
            assert!(i < j && d < cutoff);
            out.push((i, j));
        });
        out.sort_unstable();
        out
    }

    /// `n` points: uniform in a square of side `side`, or in tight clusters.
    fn points(rng: &mut Rng, n: usize, side: f64, clusters: usize) -> Vec<[f64; 2]> {
        let centres: Vec<[f64; 2]> = (0..clusters.max(1))
            .map(|_| [side * rng.uniform() - side / 2.0, side * rng.uniform()])
            .collect();
        (0..n)
            .map(|k| {
                if clusters == 0 {
                    [side * (rng.uniform() - 0.5), side * (rng.uniform() - 0.5)]
                } else {
                    let c = centres[k % centres.len()];
                    [c[0] + 0.3 * rng.normal(), c[1] + 0.3 * rng.normal()]
                }
            })
            .collect()
    }

    #[test]
    fn pairs_within_the_cutoff_match_the_brute_force() {
        let mut rng = Rng::new(17);
        let mut g = Grid::new(1000, 0.8);
        for (n, side, clusters) in [
            (2, 1.0, 0),
            (30, 5.0, 0),
            (300, 20.0, 0),
            (1000, 40.0, 0),
            (1000, 60.0, 7),
            (500, 10.0, 1),
        ] {
            let p = points(&mut rng, n, side, clusters);
            g.rebuild(p.iter().copied());
            for cutoff in [0.3, 0.8] {
                let want = brute_pairs(&p, cutoff);
                assert_eq!(grid_pairs(&g, cutoff), want, "n {n}, clusters {clusters}");
            }
            // A cutoff wider than a cell searches farther.
            assert_eq!(grid_pairs(&g, 2.1), brute_pairs(&p, 2.1), "n {n}");
        }
    }

    #[test]
    fn clear_of_matches_the_brute_force_for_points_outside_the_grid() {
        let mut rng = Rng::new(11);
        let pts = points(&mut rng, 300, 40.0, 5);
        for (cell, within) in [(0.8, 0.8), (0.8, 3.0), (0.2, 30.0)] {
            let mut g = Grid::new(pts.len(), cell);
            g.rebuild(pts.iter().copied());
            for _ in 0..500 {
                let q = [rng.uniform() * 50.0 - 5.0, rng.uniform() * 50.0 - 5.0];
                let brute = pts.iter().all(|&p| distance(q, p) >= within);
                assert_eq!(g.clear_of(q, within), brute, "{q:?} within {within}");
            }
        }
        let g = Grid::new(4, 1.0);
        assert!(g.clear_of([0.0, 0.0], 1.0), "an empty grid is clear");
        assert!(
            !g.clear_of([f64::NAN, 0.0], 1.0),
            "a NaN is clear of nothing"
        );
    }

    #[test]
    fn nearest_matches_the_brute_force_including_far_outliers() {
        let mut rng = Rng::new(5);
        let mut g = Grid::new(1000, 0.8);
        for (n, side, clusters) in [(3, 5.0, 0), (1000, 40.0, 0), (1000, 80.0, 5)] {
            let mut p = points(&mut rng, n, side, clusters);
            p[0] = [9.0e3, -9.0e3]; // far from everyone
            p[1] = [f64::NAN, 0.0]; // takes no part
            g.rebuild(p.iter().copied());
            for i in 0..n {
                let want = (0..n)
                    .filter(|&j| j != i && j != 1)
                    .map(|j| (j, distance(p[i], p[j])))
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                let got = g.nearest(i, f64::INFINITY);
                if i == 1 {
                    assert_eq!(got, None, "a point that is not finite has no neighbour");
                    continue;
                }
                assert_eq!(got.map(|g| g.1), want.map(|w| w.1), "n {n}, point {i}");
                // Bounded: only a neighbour closer than the bound.
                let bound = 0.5;
                let near = g.nearest(i, bound);
                assert_eq!(near.map(|g| g.1), want.filter(|w| w.1 < bound).map(|w| w.1));
            }
            g.pairs_within(0.8, |i, j, _| assert!(i != 1 && j != 1));
        }
    }

    #[test]
    fn cells_that_share_a_bucket_stay_apart_and_a_rebuild_forgets_the_last() {
        // A table of 16 buckets: find two neighbouring cells that share one, and put a point in
        // each; the pair is visited once, and a far cell in the same bucket is no neighbour.
        let mut g = Grid::new(8, 1.0);
        let (a, b) = (0..1000i64)
            .flat_map(|k| [((k, 0), (k + 1, 0)), ((k, 0), (k, 1)), ((k, 0), (k + 1, 1))])
            .find(|(a, b)| g.bucket(*a) == g.bucket(*b))
            .expect("16 buckets: neighbours share one somewhere");
        let far = (10..100_000i64)
            .map(|k| (a.0 + k, a.1 + 3))
            .find(|c| g.bucket(*c) == g.bucket(a))
            .unwrap();
        let centre = |c: (i64, i64), toward: (i64, i64)| {
            // A point of cell c within 0.1 of the corner it shares with `toward`.
            let edge = |c: i64, t: i64| {
                if t > c {
                    c as f64 + 0.95
                } else {
                    c as f64 + 0.05
                }
            };
            [edge(c.0, toward.0), edge(c.1, toward.1)]
        };
        g.rebuild([
            centre(a, b),
            centre(b, a),
            [far.0 as f64 + 0.5, far.1 as f64 + 0.5],
        ]);
        assert_eq!(grid_pairs(&g, 1.0), vec![(0, 1)]);
        assert_eq!(g.nearest(0, 1.0).map(|n| n.0), Some(1));
        g.rebuild([[0.0, 0.0], [0.5, 0.0], [30.0, 30.0]]);
        assert_eq!(g.len(), 3);
        assert_eq!(grid_pairs(&g, 1.0), vec![(0, 1)]);
        assert_eq!(g.nearest(2, f64::INFINITY).map(|n| n.0), Some(1));
        assert_eq!(
            grid_pairs(&g, f64::INFINITY).len(),
            3,
            "any distance: every pair"
        );
        // More points than the capacity: the rest are left out, and nothing grows.
        g.rebuild((0..20).map(|k| [k as f64 * 0.1, 0.0]));
        assert_eq!(g.len(), 8);
        assert_eq!(g.xy.capacity(), 8);
    }
}
