//! The exact fast path of the controllers' QPs (docs/ARCHITECTURE.md §4.3, "Fast path"): a
//! primal active-set search on the scaled QP `min ½ x'ᵀP x' + qᵀx' s.t. A x' + s = b, s ≥ 0`
//! whose inputs come first and whose separation slacks have a linear cost only, accepted by the
//! QP's KKT conditions alone. The LMPC factors its fixed P once; the NMPC, whose Gauss-Newton P
//! changes with every QP, refactors it in place ([`FastPath::refactor`]).

use clarabel::algebra::CscMatrix;
use nalgebra::DMatrix;
use std::cmp::Ordering;

use crate::separation::MAX_NEAR;

/// The QP's exact optimum in closed form when no constraint binds, as in a settled encirclement,
/// or when a few rows bind with every slack at 0 (docs/ARCHITECTURE.md §4.3, "Fast path"). Built
/// once in [`crate::lmpc::Lmpc::new`]; a release only multiplies, solves a system of at most [`MAX_ACTIVE`]
/// unknowns and checks, in buffers allocated here.
///
/// The candidate, in clarabel's scaled variables x' = [x'_u, σ]: x'_u = −P_uu⁻¹ q_u for the 2M
/// inputs, σ = 0 for the separation slacks. It is accepted only if it satisfies the KKT
/// conditions of the whole QP, `min ½ x'ᵀP x' + qᵀx' s.t. A x' + s = b, s ≥ 0`, with multipliers
/// y ≥ 0:
/// - primal feasibility: every row, b − A x' ≥ 0 (σ = 0 included);
/// - the inputs: every row that has an input entry gets y = 0, so stationarity is
///   P_uu x'_u + q_u = 0, true by construction and checked against rounding;
/// - the slacks: σ_k has no quadratic cost, the linear cost q_k ([`crate::separation::SLACK_WEIGHT`]), entries in its
///   slot's separation rows (y = 0 there) and its bound row −σ_k ≤ 0, active at σ_k = 0.
///   Stationarity q_k − y_k = 0 fixes the bound's multiplier y_k = q_k, which must be ≥ 0;
///   complementarity y_k · 0 = 0 holds.
///
/// When that candidate violates rows, a primal active-set search holds up to [`MAX_ACTIVE`] of
/// them as equalities with multipliers y ≥ 0 (x'_u = −P_uu⁻¹ (q_u + A_Wᵀ y)), and the same test,
/// with A_Wᵀ y in stationarity and the active separation rows' pull on each slack's bound
/// multiplier, decides ([`FastPath::optimal`]).
///
/// The QP is convex, so a KKT point is its optimum, unique in the inputs because P_uu is positive
/// definite. The tolerances are clarabel's own stopping test (`tol_feas` on residuals relative
/// to the data and the solution's size), so an accepted x' is at least as good a solution as
/// clarabel would return.
pub(crate) struct FastPath {
    /// P_uu (scaled), dense, 2M × 2M.
    p_uu: DMatrix<f64>,
    /// −P_uu⁻¹.
    gain: DMatrix<f64>,
    /// Room for P_uu's Cholesky factor in [`Self::refactor`].
    work: DMatrix<f64>,
    /// The candidate x' (n entries; the slacks stay 0).
    pub(crate) x: Vec<f64>,
    /// The unconstrained minimiser x⁰_u = −P_uu⁻¹ q_u of the release, computed once per release.
    x0: Vec<f64>,
    /// b − A x', one entry per row.
    resid: Vec<f64>,
    /// clarabel's `tol_feas`.
    tol: f64,
    /// The rows held active, with their multipliers (see [`Active`]).
    active: Active,
    /// Why the last release went to clarabel, if it did.
    pub(crate) refused: Option<Refusal>,
}

/// Why the fast path gave a release to clarabel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// The small system was singular: dependent active rows.
    Singular,
    /// The candidate met every row but not the KKT test (a slack or stationarity), and no
    /// slack could be freed.
    NotOptimal,
    /// A row held active came out violated (rounding).
    HeldRowViolated,
    /// More than [`MAX_ACTIVE`] rows would be active.
    TooManyRows,
    /// The search did not settle within its passes.
    Passes,
}

impl Refusal {
    pub const ALL: [Refusal; 5] = [
        Refusal::Singular,
        Refusal::NotOptimal,
        Refusal::HeldRowViolated,
        Refusal::TooManyRows,
        Refusal::Passes,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Refusal::Singular => "singular",
            Refusal::NotOptimal => "not optimal",
            Refusal::HeldRowViolated => "held row violated",
            Refusal::TooManyRows => "too many rows",
            Refusal::Passes => "passes",
        }
    }
}

/// Most rows the fast path holds active at once; a release that needs more goes to clarabel.
const MAX_ACTIVE: usize = 10;
/// Most slacks the fast path frees (σ_k > 0: a pair that cannot keep d_min) at once.
const MAX_FREE: usize = MAX_NEAR;
/// Unknowns of the small system: the active rows' multipliers and the free slacks.
const SMALL: usize = MAX_ACTIVE + MAX_FREE;
/// How small, relative to the row's own size, what is left of a row outside the span of the
/// active rows may be for it to count as their combination (see [`FastPath::dependent`]).
const DEPENDENT: f64 = 1e-9;

/// How a violated row stands to the active ones.
enum Dependence {
    Independent,
    /// It is a combination of them, and takes active row k's place.
    Replaces(usize),
    /// It is a combination of them that no trade can hold with multipliers ≥ 0.
    Infeasible,
}

/// Passes of the active-set search: each adds the rows the last candidate violates, or drops
/// the row whose multiplier came out negative.
const ACTIVE_PASSES: usize = 24;

/// The rows of A held active (as equalities, σ = 0) by the fast path, and their multipliers:
/// room for [`MAX_ACTIVE`], allocated once.
struct Active {
    /// Row indices of A.
    rows: Vec<usize>,
    /// Per active row: its input entries a_i (dense, 2M), and P_uu⁻¹ a_i.
    a: Vec<Vec<f64>>,
    ga: Vec<Vec<f64>>,
    /// The multipliers y_i ≥ 0.
    y: [f64; MAX_ACTIVE],
    /// Slack columns of x' set free (their bound row −σ ≤ 0 inactive), with their values.
    free: Vec<usize>,
    sigma: [f64; MAX_FREE],
}

impl FastPath {
    /// From the scaled P (upper triangle, CSC) with `inputs` input columns first; `None` when
    /// P_uu is not positive definite (α = μ = 0 or β = μ = 0), where the QP has no unique
    /// unconstrained optimum and only clarabel can solve it.
    pub(crate) fn new(
        p: &CscMatrix<f64>,
        inputs: usize,
        rows: usize,
        tol: f64,
    ) -> Option<FastPath> {
        let mut p_uu = DMatrix::zeros(inputs, inputs);
        read_p_uu(&mut p_uu, p);
        let gain = -nalgebra::Cholesky::new(p_uu.clone())?.inverse();
        if !gain.iter().all(|g| g.is_finite()) {
            return None;
        }
        Some(FastPath {
            p_uu,
            gain,
            work: DMatrix::zeros(inputs, inputs),
            x: vec![0.0; p.n],
            x0: vec![0.0; inputs],
            resid: vec![0.0; rows],
            tol,
            active: Active {
                rows: Vec::with_capacity(MAX_ACTIVE + 1),
                // One more than held: a row is filled in before it is known to fit.
                a: vec![vec![0.0; inputs]; MAX_ACTIVE + 1],
                ga: vec![vec![0.0; inputs]; MAX_ACTIVE + 1],
                y: [0.0; MAX_ACTIVE],
                free: Vec::with_capacity(MAX_FREE),
                sigma: [0.0; MAX_FREE],
            },
            refused: None,
        })
    }

    /// Takes a new P of the same shape, as the NMPC's Gauss-Newton P changes with every QP:
    /// P_uu and −P_uu⁻¹ are rewritten in place (a Cholesky factorisation in `work`, then
    /// 2M solves against the identity). False when P_uu is not positive definite; the fast path
    /// must then not be tried on this QP.
    pub(crate) fn refactor(&mut self, p: &CscMatrix<f64>) -> bool {
        read_p_uu(&mut self.p_uu, p);
        self.work.copy_from(&self.p_uu);
        let work = std::mem::replace(&mut self.work, DMatrix::zeros(0, 0));
        let Some(chol) = nalgebra::Cholesky::new(work) else {
            // Never for a valid NMPC (its P_uu holds 2μI, μ > 0); the room is made again.
            let n = self.p_uu.nrows();
            self.work = DMatrix::zeros(n, n);
            return false;
        };
        self.gain.fill_with_identity();
        chol.solve_mut(&mut self.gain);
        self.gain.neg_mut();
        self.work = chol.unpack();
        self.gain.iter().all(|g| g.is_finite())
    }

    /// Whether the last accepted candidate held any row active.
    #[cfg(test)]
    pub(crate) fn had_active_rows(&self) -> bool {
        !self.active.rows.is_empty()
    }

    /// Finds the QP's optimum for `q`, `b` and `a` with every slack at 0 and at most
    /// [`MAX_ACTIVE`] rows active, if there is one: true if found (then it is in `self.x`).
    /// The search (the unconstrained minimiser, then a few passes of a primal active set) only
    /// proposes; a candidate is accepted by the KKT test ([`Self::optimal`]) alone, so a wrong
    /// guess costs a clarabel solve, never a wrong answer. Any NaN fails a check.
    pub(crate) fn solves(&mut self, q: &[f64], b: &[f64], a: &CscMatrix<f64>) -> bool {
        self.refused = self.search(q, b, a).err();
        self.refused.is_none()
    }

    /// The search of [`Self::solves`]; `Err` says why it gave the release to clarabel.
    fn search(&mut self, q: &[f64], b: &[f64], a: &CscMatrix<f64>) -> Result<(), Refusal> {
        self.active.rows.clear();
        self.active.free.clear();
        let inputs = self.gain.nrows();
        for i in 0..inputs {
            self.x0[i] = (0..inputs).map(|j| self.gain[(i, j)] * q[j]).sum();
        }
        for _ in 0..ACTIVE_PASSES {
            if !self.candidate(q, b, a) {
                return Err(Refusal::Singular);
            }
            if let Some(k) = self.negative_multiplier() {
                self.release(k, a);
                continue;
            }
            if let Some(k) = self.negative_slack() {
                self.active.free.remove(k);
                continue;
            }
            self.residuals(b, a);
            if self.optimal(q, b, a) {
                return Ok(());
            }
            if self.free_pulled_slack(q, a) {
                continue;
            }
            self.activate_violated(b, a)?;
        }
        Err(Refusal::Passes)
    }

    /// Σ_W y_i A_{i,c}: the active rows' pull on slack column `c`.
    fn pull_on(&self, c: usize, a: &CscMatrix<f64>) -> f64 {
        let (lo, hi) = (a.colptr[c], a.colptr[c + 1]);
        (lo..hi)
            .filter_map(|idx| {
                let k = self.active.rows.iter().position(|&r| r == a.rowval[idx])?;
                Some(self.active.y[k] * a.nzval[idx])
            })
            .sum()
    }

    /// Frees the slack whose bound multiplier q_c + Σ_W y_i A_{i,c} is the most negative (its
    /// pair cannot keep apart at σ = 0 for the price of its L1 weight): false if none is, or
    /// [`MAX_FREE`] are free.
    fn free_pulled_slack(&mut self, q: &[f64], a: &CscMatrix<f64>) -> bool {
        let inputs = self.gain.nrows();
        let fixed = (inputs..self.x.len()).filter(|c| !self.active.free.contains(c));
        let worst = fixed
            .map(|c| (c, q[c] + self.pull_on(c, a)))
            .filter(|&(_, m)| m < 0.0)
            .min_by(|x, y| x.1.total_cmp(&y.1));
        match worst {
            Some((c, _)) if self.active.free.len() < MAX_FREE => {
                self.active.free.push(c);
                true
            }
            _ => false,
        }
    }

    /// The free slack whose value came out negative, if any (it is to be fixed at 0 again).
    fn negative_slack(&self) -> Option<usize> {
        let f = self.active.free.len();
        (0..f)
            .filter(|&k| self.active.sigma[k] < 0.0)
            .min_by(|&k, &l| self.active.sigma[k].total_cmp(&self.active.sigma[l]))
    }

    /// Releases active row k, keeping the rows' entries aligned with their indices; a free slack
    /// left in no active row is fixed at 0 again (nothing would determine it).
    fn release(&mut self, k: usize, a: &CscMatrix<f64>) {
        let act = &mut self.active;
        let w = act.rows.len();
        act.rows.remove(k);
        act.a[k..w].rotate_left(1);
        act.ga[k..w].rotate_left(1);
        let rows = &act.rows;
        act.free
            .retain(|&c| (a.colptr[c]..a.colptr[c + 1]).any(|i| rows.contains(&a.rowval[i])));
    }

    /// x'_u = −P_uu⁻¹ (q_u + A_Wᵀ y), the fixed slacks at 0 and the free ones at σ_F, with the
    /// y and σ_F that make the active rows W hold as equalities and zero each free slack's
    /// gradient: with S = A_W P_uu⁻¹ A_Wᵀ and x⁰ = −P_uu⁻¹ q_u,
    ///   S y − A_WF σ_F = A_W x⁰ − b_W   and   A_WFᵀ y = −q_F.
    /// False if that small system is singular (dependent active rows, a row without inputs).
    fn candidate(&mut self, q: &[f64], b: &[f64], a: &CscMatrix<f64>) -> bool {
        let inputs = self.gain.nrows();
        self.x[..inputs].copy_from_slice(&self.x0);
        self.x[inputs..].fill(0.0);
        let (w, f) = (self.active.rows.len(), self.active.free.len());
        if w == 0 {
            return f == 0;
        }
        let mut s = self.gram(w);
        let mut rhs = [0.0; SMALL];
        let act = &self.active;
        for k in 0..w {
            rhs[k] = dot(&act.a[k], &self.x[..inputs]) - b[act.rows[k]];
        }
        for (j, &c) in act.free.iter().enumerate() {
            for idx in a.colptr[c]..a.colptr[c + 1] {
                if let Some(k) = act.rows.iter().position(|&r| r == a.rowval[idx]) {
                    s[k][w + j] = -a.nzval[idx];
                    s[w + j][k] = a.nzval[idx];
                }
            }
            rhs[w + j] = -q[c];
        }
        let Some(sol) = solve_small(&mut s, &mut rhs, w + f) else {
            return false;
        };
        let (act, x) = (&mut self.active, &mut self.x);
        act.y[..w].copy_from_slice(&sol[..w]);
        act.sigma[..f].copy_from_slice(&sol[w..w + f]);
        for k in 0..w {
            for (xi, g) in x[..inputs].iter_mut().zip(&act.ga[k]) {
                *xi -= act.y[k] * g;
            }
        }
        for (j, &c) in act.free.iter().enumerate() {
            x[c] = act.sigma[j];
        }
        true
    }

    /// S = A_W P_uu⁻¹ A_Wᵀ of the first `w` active rows, in the top-left of a small system.
    fn gram(&self, w: usize) -> [[f64; SMALL]; SMALL] {
        let act = &self.active;
        let mut s = [[0.0; SMALL]; SMALL];
        for (k, row) in s.iter_mut().enumerate().take(w) {
            for (l, v) in row.iter_mut().enumerate().take(w) {
                *v = dot(&act.a[k], &act.ga[l]);
            }
        }
        s
    }

    /// The input entries a_k of active row k, dense, and P_uu⁻¹ a_k.
    fn fill_row(&mut self, k: usize, a: &CscMatrix<f64>) {
        let row = self.active.rows[k];
        let inputs = self.gain.nrows();
        for j in 0..inputs {
            let (lo, hi) = (a.colptr[j], a.colptr[j + 1]);
            // Rows ascend within a column.
            self.active.a[k][j] = match a.rowval[lo..hi].binary_search(&row) {
                Ok(i) => a.nzval[lo + i],
                Err(_) => 0.0,
            };
        }
        for i in 0..inputs {
            let g: f64 = (0..inputs)
                .map(|j| self.gain[(i, j)] * self.active.a[k][j])
                .sum();
            self.active.ga[k][i] = -g;
        }
    }

    /// The active row whose multiplier is the most negative, if any (it is to be released).
    fn negative_multiplier(&self) -> Option<usize> {
        let w = self.active.rows.len();
        (0..w)
            .filter(|&k| self.active.y[k] < 0.0)
            .min_by(|&k, &l| self.active.y[k].total_cmp(&self.active.y[l]))
    }

    /// Holds the most violated row active (its entries read once, here); `Err` if none is
    /// violated (the candidate is feasible but not optimal), it is held already, or
    /// [`MAX_ACTIVE`] are.
    fn activate_violated(&mut self, b: &[f64], a: &CscMatrix<f64>) -> Result<(), Refusal> {
        let tol = self.primal_tol(b);
        let worst = (0..self.resid.len())
            .filter(|&i| self.resid[i] < -tol)
            .min_by(|&i, &j| self.resid[i].total_cmp(&self.resid[j]));
        let Some(row) = worst else {
            return Err(Refusal::NotOptimal);
        };
        if self.active.rows.contains(&row) {
            return Err(Refusal::HeldRowViolated);
        }
        let w = self.active.rows.len();
        self.active.rows.push(row);
        self.fill_row(w, a);
        match self.dependent(w) {
            Dependence::Independent if w < MAX_ACTIVE => {}
            Dependence::Independent => {
                self.active.rows.pop();
                return Err(Refusal::TooManyRows);
            }
            Dependence::Replaces(k) => self.release(k, a),
            Dependence::Infeasible => return Err(Refusal::Singular),
        }
        Ok(())
    }

    /// Whether row `w` (just filled in) is a combination a_w = Σ λ_k a_k of the active rows
    /// 0..w, as at a degenerate vertex where more rows are tight than there are inputs (a
    /// saturated v1 over the whole horizon that also reaches the radial-speed bound). Holding
    /// it with them would make the small system singular. The dual step of Goldfarb and
    /// Idnani's method instead trades it for the row that leaves first as its multiplier
    /// grows: y_k − t λ_k reaches 0 at t = y_k / λ_k, the least over λ_k > 0. With no λ_k > 0
    /// no trade keeps the multipliers ≥ 0: the search gives up. Only with no slack free (else
    /// the small system's own test decides).
    fn dependent(&self, w: usize) -> Dependence {
        if w == 0 || !self.active.free.is_empty() {
            return Dependence::Independent;
        }
        let act = &self.active;
        // λ minimises ‖a_w − A_Wᵀ λ‖ in the P_uu⁻¹ metric: S λ = A_W P_uu⁻¹ a_w.
        let mut s = self.gram(w);
        let mut c = [0.0; SMALL];
        for (k, ck) in c.iter_mut().enumerate().take(w) {
            *ck = dot(&act.a[k], &act.ga[w]);
        }
        let norm = dot(&act.a[w], &act.ga[w]);
        let Some(lambda) = solve_small(&mut s, &mut c.clone(), w) else {
            return Dependence::Independent;
        };
        let left = norm - dot(&lambda[..w], &c[..w]);
        if left > DEPENDENT * norm {
            return Dependence::Independent;
        }
        (0..w)
            .filter(|&k| lambda[k] > DEPENDENT)
            .min_by(|&k, &l| (act.y[k] / lambda[k]).total_cmp(&(act.y[l] / lambda[l])))
            .map_or(Dependence::Infeasible, Dependence::Replaces)
    }

    /// The KKT conditions of the whole QP at the candidate, with the active rows' multipliers
    /// y ≥ 0 (the search leaves no negative one) and every other input row's at 0:
    /// - primal feasibility: every row b − A x' ≥ 0 (the active ones hold with equality);
    /// - stationarity in the inputs: P_uu x'_u + q_u + A_Wᵀ y = 0, checked against rounding;
    /// - the slacks, at σ = 0: stationarity in σ_k fixes the multiplier of its bound row
    ///   −σ_k ≤ 0 at (q_k + Σ_W y_i A_{i,σ_k}) / |A_{bound,σ_k}|, which must be ≥ 0.
    fn optimal(&self, q: &[f64], b: &[f64], a: &CscMatrix<f64>) -> bool {
        let inputs = self.gain.nrows();
        let tol = self.primal_tol(b);
        let dual_tol = self.tol * norm_inf(&q[inputs..]).max(1.0);
        let slacks_ok = (inputs..self.x.len()).all(|c| {
            let m = q[c] + self.pull_on(c, a);
            match self.active.free.contains(&c) {
                // Free: its bound row is inactive (σ ≥ 0 is in the residuals), so its gradient
                // must vanish.
                true => m.abs() <= dual_tol,
                false => m >= 0.0,
            }
        });
        slacks_ok && self.stationary(q) && self.resid.iter().all(|&s| s >= -tol)
    }

    /// |P_uu x'_u + q_u + A_Wᵀ y| within clarabel's dual residual test, restricted to the input
    /// rows (stricter: clarabel's scale includes the slacks' large q_k, which do not enter them).
    fn stationary(&self, q: &[f64]) -> bool {
        let inputs = self.gain.nrows();
        let w = self.active.rows.len();
        let pull =
            |i: usize| -> f64 { (0..w).map(|k| self.active.y[k] * self.active.a[k][i]).sum() };
        let scale = (0..inputs).fold(0.0, |m: f64, i| m.max(pull(i).abs()));
        let tol =
            self.tol * (norm_inf(&q[..inputs]) + norm_inf(&self.x[..inputs]) + scale).max(1.0);
        (0..inputs).all(|i| {
            let grad: f64 = (0..inputs).map(|j| self.p_uu[(i, j)] * self.x[j]).sum();
            (grad + q[i] + pull(i)).abs() <= tol
        })
    }

    /// b − A x' for every row.
    fn residuals(&mut self, b: &[f64], a: &CscMatrix<f64>) {
        self.resid.copy_from_slice(b);
        for (col, &x) in self.x.iter().enumerate() {
            for idx in a.colptr[col]..a.colptr[col + 1] {
                self.resid[a.rowval[idx]] -= a.nzval[idx] * x;
            }
        }
    }

    /// clarabel's primal residual test: relative to the data and the candidate.
    fn primal_tol(&self, b: &[f64]) -> f64 {
        self.tol * (norm_inf(b) + norm_inf(&self.x)).max(1.0)
    }
}

/// P_uu, the input block of P (upper triangle, CSC, inputs first), dense and symmetric.
fn read_p_uu(p_uu: &mut DMatrix<f64>, p: &CscMatrix<f64>) {
    let inputs = p_uu.nrows();
    p_uu.fill(0.0);
    for col in 0..inputs {
        for idx in p.colptr[col]..p.colptr[col + 1] {
            let row = p.rowval[idx];
            if row < inputs {
                p_uu[(row, col)] = p.nzval[idx];
                p_uu[(col, row)] = p.nzval[idx];
            }
        }
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Solves the w × w system s y = rhs (w ≤ [`SMALL`]) by Gaussian elimination with partial
/// pivoting, in place; `None` if it is singular to rounding.
fn solve_small(
    s: &mut [[f64; SMALL]; SMALL],
    rhs: &mut [f64; SMALL],
    w: usize,
) -> Option<[f64; SMALL]> {
    let scale = (0..w)
        .flat_map(|i| (0..w).map(move |j| (i, j)))
        .fold(0.0, |m: f64, (i, j)| m.max(s[i][j].abs()));
    for c in 0..w {
        let p = (c..w).max_by(|&i, &j| s[i][c].abs().total_cmp(&s[j][c].abs()))?;
        // Not `<=`: a NaN pivot must also end the solve.
        let pivot_ok = s[p][c].abs().partial_cmp(&(1e-12 * scale)) == Some(Ordering::Greater);
        if !pivot_ok {
            return None;
        }
        s.swap(c, p);
        rhs.swap(c, p);
        for r in c + 1..w {
            let (above, below) = s.split_at_mut(r);
            let (pivot_row, row) = (&above[c], &mut below[0]);
            let f = row[c] / pivot_row[c];
            for (x, &v) in row[c..w].iter_mut().zip(&pivot_row[c..w]) {
                *x -= f * v;
            }
            rhs[r] -= f * rhs[c];
        }
    }
    let mut y = [0.0; SMALL];
    for c in (0..w).rev() {
        let tail: f64 = (c + 1..w).map(|k| s[c][k] * y[k]).sum();
        y[c] = (rhs[c] - tail) / s[c][c];
    }
    y[..w].iter().all(|v| v.is_finite()).then_some(y)
}

/// The largest |x| (NaN if any entry is NaN, which then fails every check it bounds).
fn norm_inf(x: &[f64]) -> f64 {
    x.iter().fold(0.0, |m: f64, v| {
        if v.is_nan() || m.is_nan() {
            f64::NAN
        } else {
            m.max(v.abs())
        }
    })
}
