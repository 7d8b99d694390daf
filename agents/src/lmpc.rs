//! LMPC with exact feedback linearisation (docs/ARCHITECTURE.md §4.3, the paper's
//! Sec. VII–VIII).
//!
//! - [`feedback_linearise`] turns the polar inputs v1 = r̈, v2 = φ̈ into the Qball-X4 setpoints
//!   (Xd, Yd), exactly, for any state away from the target.
//! - [`Lmpc`] solves the condensed QP over the two resulting double integrators, (r, ṙ) and
//!   (φ, φ̇), with clarabel. The solver is built once, then only q and b are updated in place.
//!   A release where no constraint binds takes the fast path instead: the unconstrained optimum
//!   in closed form, used only once it is verified to satisfy the QP's KKT conditions.

use std::fmt;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::DMatrix;

use crate::fast::FastPath;
pub use crate::fast::Refusal;
use crate::geometry::{adaptive_phi_d, polar, Polar};
use crate::separation::{Half, Limits, Near, MAX_NEAR, SLACK_WEIGHT};

/// The Qball-X4 with its autopilot in the loop (eq. 36, docs/ARCHITECTURE.md §4.1), as the
/// agents believe it: x″ = −kx x − cx x′ + bx Xd and y″ = −ky y − cy y′ + by Yd, with x, y the
/// absolute position.
/// The scenario's `[controller.model]`; its default is the paper's constants.
pub use encircle_runtime::scenario::QballConstants as QballModel;

/// Position, velocity and acceleration of the target: the plant's published target state.
pub use encircle_runtime::msg::TargetState as TargetKinematics;

/// Exact feedback linearisation (docs/ARCHITECTURE.md §4.3): the setpoints `[Xd, Yd]` that give
/// r̈ = v1 and φ̈ = v2 for the UAV at `p = [x, y, ẋ, ẏ]` (absolute) about `target`.
///
/// - [ẍ, ÿ]_des = Rot(φ)·[v1 − r φ̇², r v2 + 2 ṙ φ̇] + [ẍo, ÿo]
/// - Xd = (ẍ_des + kx x + cx ẋ)/bx and Yd = (ÿ_des + ky y + cy ẏ)/by
///
/// The map is singular at r = 0, where the result is NaN; the LMPC keeps r ≥ r_min.
pub fn feedback_linearise(
    model: &QballModel,
    p: [f64; 4],
    target: &TargetKinematics,
    v: [f64; 2],
) -> [f64; 2] {
    let [x, y, vx, vy] = p;
    let (dx, dy) = (x - target.x, y - target.y);
    let Polar {
        r, rdot, phidot, ..
    } = polar(dx, dy, vx - target.vx, vy - target.vy);
    // cos φ and sin φ without trigonometry.
    let (cos_phi, sin_phi) = (dx / r, dy / r);
    let a_radial = v[0] - r * phidot * phidot;
    let a_tangential = r * v[1] + 2.0 * rdot * phidot;
    let xdd = cos_phi * a_radial - sin_phi * a_tangential + target.ax;
    let ydd = sin_phi * a_radial + cos_phi * a_tangential + target.ay;
    [
        (xdd + model.kx * x + model.cx * vx) / model.bx,
        (ydd + model.ky * y + model.cy * vy) / model.by,
    ]
}

/// Parameters of the LMPC (docs/ARCHITECTURE.md §4.3).
///
/// The default μ = 0.01 is the design's choice; the paper's μ = 1 is allowed but makes the radial
/// loop's time constant about 25 s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LmpcParams {
    /// Horizon M (steps), 1..=50.
    pub horizon: usize,
    /// Step δ of the discretisation (s); also the control period the plan assumes.
    pub dt: f64,
    /// Weight α of the radius error (r_l − R_D)².
    pub alpha: f64,
    /// Weight β of the angular speed error (φ̇_l − φ_Di,l)².
    pub beta: f64,
    /// Weight μ of the input ‖v_l‖².
    pub mu: f64,
    /// Gain γ ∈ [0, 1] of the adaptive angular speed (eq. 33).
    pub gamma: f64,
    /// Desired radius R_D (m).
    pub r_d: f64,
    /// Desired angular speed φ_D (rad/s).
    pub phi_d: f64,
    /// Bound on |v1| = |r̈| (m/s²).
    pub v1_max: f64,
    /// Bound on |v2| = |φ̈| (rad/s²).
    pub v2_max: f64,
    /// Bound on |φ̇_l| (rad/s), the paper's ω bound.
    pub phidot_max: f64,
    /// Smallest radius allowed over the horizon (m), away from the linearisation's singularity.
    pub r_min: f64,
    /// Separation kept from the UAVs given to [`Lmpc::solve_with`] (m); 0 builds the QP without
    /// separation rows.
    pub d_min: f64,
    /// Bound on |ṙ_l| over the horizon (m/s); infinite builds the QP without its rows.
    pub rdot_max: f64,
}

impl Default for LmpcParams {
    fn default() -> LmpcParams {
        LmpcParams {
            horizon: 5,
            dt: 0.1,
            alpha: 2.0,
            beta: 1.0,
            mu: 0.01,
            gamma: 0.1,
            r_d: 1.5,
            phi_d: 0.15,
            v1_max: 1.0,
            v2_max: 1.0,
            phidot_max: 0.5,
            r_min: 0.3,
            d_min: 0.0,
            rdot_max: f64::INFINITY,
        }
    }
}

/// The largest horizon [`Lmpc::new`] accepts.
pub const MAX_HORIZON: usize = 50;

/// Why [`Lmpc::new`] refused its parameters.
#[derive(Debug)]
pub enum LmpcError {
    /// `horizon` is outside `1..=MAX_HORIZON`.
    Horizon {
        /// The horizon given.
        value: usize,
    },
    /// A real parameter is not finite or is outside its allowed range.
    Parameter {
        /// The field of [`LmpcParams`].
        name: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range, in words.
        allowed: &'static str,
    },
    /// clarabel refused to set up the QP. This is a bug for valid parameters; the message is
    /// clarabel's.
    Solver(String),
}

impl fmt::Display for LmpcError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LmpcError::Horizon { value } => write!(
                f,
                "LMPC parameter `horizon` = {value} is out of range: use 1..={MAX_HORIZON} (default 5)"
            ),
            LmpcError::Parameter {
                name,
                value,
                allowed,
            } => write!(
                f,
                "LMPC parameter `{name}` = {value} is out of range: it must be {allowed}"
            ),
            LmpcError::Solver(msg) => write!(
                f,
                "clarabel could not set up the LMPC QP ({msg}); please report this with the parameters"
            ),
        }
    }
}

impl std::error::Error for LmpcError {}

/// Outcome of one release. A status, not an error: the output always carries a usable command.
/// Defined once for every controller in [`encircle_runtime::msg::SolveStatus`].
pub use encircle_runtime::msg::SolveStatus;

/// The status of one clarabel QP solve. A QP stopped at clarabel's own iteration or time limit
/// has no solution to use: `NumericalError` ([`SolveStatus`] keeps `MaxIterations` and `MaxTime`
/// for a controller's own limits, which stop at a usable iterate).
pub(crate) fn qp_status(status: SolverStatus) -> SolveStatus {
    match status {
        SolverStatus::Solved => SolveStatus::Solved,
        SolverStatus::AlmostSolved => SolveStatus::AlmostSolved,
        SolverStatus::PrimalInfeasible
        | SolverStatus::DualInfeasible
        | SolverStatus::AlmostPrimalInfeasible
        | SolverStatus::AlmostDualInfeasible => SolveStatus::Infeasible,
        SolverStatus::MaxIterations
        | SolverStatus::MaxTime
        | SolverStatus::CallbackTerminated
        | SolverStatus::Unsolved
        | SolverStatus::NumericalError
        | SolverStatus::InsufficientProgress => SolveStatus::NumericalError,
    }
}

/// What one LMPC release needs: the UAV's polar state, and its gaps from the [`crate::geometry::Ring`].
#[derive(Clone, Copy, Debug)]
pub struct LmpcInput {
    /// Polar state of the UAV about the target.
    pub own: Polar,
    /// Δlead, the gap to the leader (rad).
    pub d_lead: f64,
    /// Δlag, the gap to the lagger (rad).
    pub d_lag: f64,
    /// Added to φ_Di at every step of the horizon, rad/s: the re-spacing law's rate
    /// (docs/ARCHITECTURE.md §5), 0 under eq. 33 alone.
    pub respace: f64,
}

/// The result of one LMPC release.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LmpcOutput {
    /// The command to hold until the next release: v1 = r̈ (m/s²) and v2 = φ̈ (rad/s²). The QP's
    /// first input when `status` is usable, the fallback otherwise; always finite and within bounds.
    pub v: [f64; 2],
    /// What the solver reported.
    pub status: SolveStatus,
    /// Interior-point iterations (0 when the solver was not called).
    pub iterations: u32,
    /// φ_Di at l = 0 (eq. 33); φ_D when the input is not finite.
    pub phi_di: f64,
    /// The largest slack of a separation row (m): how far the plan falls short of keeping
    /// `d_min` from a near UAV; 0 when it keeps it, and on a fallback.
    pub slack: f64,
    /// Whether the closed-form fast path solved this release (see [`Lmpc::set_fast_path`]):
    /// the unconstrained optimum, verified against every constraint and the KKT conditions;
    /// clarabel was not called and `iterations` is 0.
    pub fast: bool,
}

/// The LMPC of one UAV: the condensed QP over horizon M, solved with clarabel.
///
/// Decision z = [v1_0 … v1_{M−1}, v2_0 … v2_{M−1}]. With the exact zero-order-hold integrators,
/// r_l = r_0 + l δ ṙ_0 + Σ_{j<l} δ²(l − j − ½) v1_j and φ̇_l = φ̇_0 + δ Σ_{j<l} v2_j. The cost is
/// Σ_{l=1..M} α (r_l − R_D)² + β (φ̇_l − φ_Di,l)² + μ Σ_{l=0..M−1} ‖v_l‖², where the neighbours are
/// assumed to move at φ_D (eq. 35), so that φ̇_l − φ_Di,l = φ̇_l + (2γ/3)(φ_l − φ_0) − c_l is affine
/// in z. Constraints, as A z + s = b with s ≥ 0: |v1_l| ≤ v1_max, |v2_l| ≤ v2_max, and for
/// l = 1..M, |φ̇_l| ≤ φ̇_max and r_l ≥ r_min; with a finite `rdot_max`, also |ṙ_l| ≤ rdot_max
/// (relaxed while the UAV is faster, see [`fill_speed`]).
///
/// **Separation** (d_min > 0; docs/ARCHITECTURE.md §4.4.1): K = [`MAX_NEAR`] slots, one per near
/// UAV, each with a slack σ_k ≥ 0 (a row of its own; z = [v1…, v2…, σ_0 … σ_{K−1}]) costing
/// [`SLACK_WEIGHT`] σ_k (an exact L1 penalty: the QP is always feasible, and σ = 0 whenever
/// the rows can hold) and M rows, a_r r_l + a_φ (φ_l − φ_0) + σ_k ≥ bound_k(lδ), the UAV's
/// [`Half`] of the pair. r_l and φ_l − φ_0 = lδφ̇_0 + (S v2)_l are both linear in z. A slot
/// without a UAV is a zero row with bound 1 (its σ_k is 0 at the optimum), so the pattern never
/// changes.
///
/// P depends only on the parameters; each release rewrites q and b (and, with separation, the
/// separation entries of A) in place and calls `update_q`, `update_b` (`update_A`) and `solve`
/// on the solver built in [`Lmpc::new`] (presolve off, structural zeros kept). The variables are scaled once in `new` by the input bounds, and
/// clarabel's own equilibration is off, so that a solve updated in place is identical to a fresh
/// one (and takes fewer iterations; see `Scaling`).
///
/// Memory, allocated once in `new` (n = 2M + K variables, m = 7M + K(M + 1) constraints, 2M more
/// with `rdot_max`; K = 0 without separation):
/// - the prediction matrices S (r_l to v1) and G (tracking error to v2): 2·M² f64;
/// - P (upper triangle, M(M+1) entries) and A (4M + 3M(M+1)/2 + K(M(M+1) + M + 1) entries, and
///   M(M+1) more with `rdot_max`) in CSC,
///   kept for
///   [`Lmpc::solve_fresh`], and the variables' scaling (n);
/// - q (n), b (m) and the last input sequence z (n);
/// - the fast path (`FastPath`): P_uu and −P_uu⁻¹, 2·(2M)² f64, its candidate (n) and the row
///   residuals (m);
/// - the clarabel solver: its copy of the data, the equilibration, the KKT system and its LDLᵀ
///   factors, and the iterates.
///
/// [`Lmpc::solve`] itself does not allocate.
pub struct Lmpc {
    params: LmpcParams,
    /// S, M×M: ∂r_{i+1}/∂v1_j.
    s_r: DMatrix<f64>,
    /// G, M×M: ∂(φ̇_{i+1} + (2γ/3)(φ_{i+1} − φ_0))/∂v2_j.
    g_phi: DMatrix<f64>,
    /// Static scaling of the QP's variables.
    scaling: Scaling,
    /// P and A as handed to clarabel (scaled).
    p_mat: CscMatrix<f64>,
    a_mat: CscMatrix<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
    z: Vec<f64>,
    /// Separation slots K (0 without separation).
    slots: usize,
    /// Per input column j (2M): where its separation entries start in A's values, in the order
    /// (slot k, step i = j..M).
    sep_start: Vec<usize>,
    cones: [SupportedConeT<f64>; 1],
    settings: DefaultSettings<f64>,
    solver: DefaultSolver<f64>,
    /// The closed-form unconstrained solution; `None` when P's input block is singular.
    fast: Option<FastPath>,
    /// Whether [`Lmpc::solve_with`] tries `fast` before clarabel.
    fast_on: bool,
}

impl Lmpc {
    /// Validates the parameters, builds the QP matrices and the clarabel solver.
    pub fn new(params: LmpcParams) -> Result<Lmpc, LmpcError> {
        validate(&params)?;
        let m = params.horizon;
        let slots = if params.d_min > 0.0 { MAX_NEAR } else { 0 };
        let (s_r, g_phi) = prediction_matrices(&params);
        let mut p_mat = build_p(&params, &s_r, &g_phi, slots);
        let speed = params.rdot_max.is_finite();
        let (mut a_mat, sep_start) = build_a(m, &s_r, params.dt, slots, speed);
        let scaling = Scaling::new(&params, slots, &mut p_mat, &mut a_mat);
        let rows = 7 * m + slots * (m + 1) + if speed { 2 * m } else { 0 };
        let cones = [SupportedConeT::NonnegativeConeT(rows)];
        let settings = qp_settings().map_err(LmpcError::Solver)?;

        let mut q = vec![0.0; 2 * m + slots];
        let mut b = vec![0.0; rows];
        // Any state will do for the set-up (equilibration is off): take the orbit, with q = 0.
        let nominal = orbit_input(&params);
        fill_qb(&params, &s_r, &g_phi, &scaling, &nominal, &mut q, &mut b);
        b[7 * m..7 * m + slots * m].fill(1.0);
        b[7 * m + slots * m..7 * m + slots * (m + 1)].fill(0.0);
        fill_speed(&params, &nominal.own, &mut b[7 * m + slots * (m + 1)..]);
        let solver = DefaultSolver::new(&p_mat, &q, &a_mat, &b, &cones, settings.clone())
            .map_err(|e| LmpcError::Solver(e.to_string()))?;
        if !solver.is_data_update_allowed() {
            return Err(LmpcError::Solver(
                "the solver does not accept in-place updates".to_owned(),
            ));
        }
        let fast = FastPath::new(&p_mat, 2 * m, rows, settings.tol_feas);

        Ok(Lmpc {
            params,
            s_r,
            g_phi,
            scaling,
            p_mat,
            a_mat,
            q,
            b,
            z: vec![0.0; 2 * m],
            slots,
            sep_start,
            cones,
            settings,
            solver,
            fast,
            fast_on: true,
        })
    }

    /// Turns the fast path on (the default) or off. On, [`Lmpc::solve_with`] first evaluates
    /// the unconstrained optimum in closed form and returns it when it satisfies every
    /// constraint and the KKT conditions of the QP (then it is the QP's exact optimum; see
    /// `FastPath`), and calls clarabel otherwise. Off, every release calls clarabel: the
    /// baseline for tests and benchmarks.
    pub fn set_fast_path(&mut self, on: bool) {
        self.fast_on = on;
    }

    /// Whether [`Lmpc::solve_with`] tries the fast path: turned on, and available (P's input
    /// block is positive definite, as it is whenever μ > 0, or α > 0 and β > 0).
    pub fn fast_path(&self) -> bool {
        self.fast_on && self.fast.is_some()
    }

    /// The parameters the LMPC was built with.
    pub fn params(&self) -> &LmpcParams {
        &self.params
    }

    /// Solves the QP for one release, updating the solver built in [`Lmpc::new`] in place.
    ///
    /// Never fails: a non-finite input, an infeasible QP or a solver failure gives the fallback
    /// command (see [`LmpcOutput::v`]) with the matching status.
    pub fn solve(&mut self, input: &LmpcInput) -> LmpcOutput {
        self.solve_with(input, &Near::NONE)
    }

    /// [`Lmpc::solve`], keeping `d_min` from the UAVs in `near` (see [`Lmpc`], "Separation";
    /// without separation rows, `near` is ignored).
    pub fn solve_with(&mut self, input: &LmpcInput, near: &Near) -> LmpcOutput {
        let Some(phi_di) = self.prepare(input, near) else {
            return self.fallback(input, SolveStatus::InvalidInput, 0);
        };
        if self.try_fast() {
            let slack = self
                .fast
                .as_ref()
                .map_or(0.0, |f| max_slack(&f.x[2 * self.params.horizon..]));
            let mut out = self.finish(input, SolveStatus::Solved, 0, phi_di, slack);
            // `finish` falls back only on a non-finite z, which the fast path's checks exclude.
            out.fast = out.status == SolveStatus::Solved;
            return out;
        }
        // The fast path leaves the solver untouched: every solve below rewrites all of q, b
        // (and A's separation entries), so the solver is current whatever came before.
        let a_ok = self.slots == 0 || self.solver.update_A(&self.a_mat.nzval).is_ok();
        if !a_ok || self.solver.update_q(&self.q).is_err() || self.solver.update_b(&self.b).is_err()
        {
            return self.fallback(input, SolveStatus::NumericalError, 0);
        }
        self.solver.solve();
        let solution = &self.solver.solution;
        let status = qp_status(solution.status);
        let iterations = solution.iterations;
        self.scaling.unscale(&solution.x, &mut self.z);
        let slack = max_slack(&solution.x[2 * self.params.horizon..]);
        self.finish(input, status, iterations, phi_di, slack)
    }

    /// Solves the same QP as [`Lmpc::solve`] with a clarabel solver built from scratch for this
    /// call: the baseline that in-place updating is measured against. It allocates; do not use it
    /// in a control loop.
    pub fn solve_fresh(&mut self, input: &LmpcInput) -> LmpcOutput {
        self.solve_fresh_with(input, &Near::NONE)
    }

    /// [`Lmpc::solve_fresh`] with separation from `near`, as [`Lmpc::solve_with`].
    pub fn solve_fresh_with(&mut self, input: &LmpcInput, near: &Near) -> LmpcOutput {
        let Some(phi_di) = self.prepare(input, near) else {
            return self.fallback(input, SolveStatus::InvalidInput, 0);
        };
        let Ok(mut solver) = DefaultSolver::new(
            &self.p_mat,
            &self.q,
            &self.a_mat,
            &self.b,
            &self.cones,
            self.settings.clone(),
        ) else {
            return self.fallback(input, SolveStatus::NumericalError, 0);
        };
        solver.solve();
        let status = qp_status(solver.solution.status);
        self.scaling.unscale(&solver.solution.x, &mut self.z);
        let slack = max_slack(&solver.solution.x[2 * self.params.horizon..]);
        self.finish(input, status, solver.solution.iterations, phi_di, slack)
    }

    /// Tries the fast path on the q, b and A just prepared; on success the solution is in
    /// `self.z`.
    fn try_fast(&mut self) -> bool {
        if !self.fast_on {
            return false;
        }
        let Some(fast) = self.fast.as_mut() else {
            return false;
        };
        if !fast.solves(&self.q, &self.b, &self.a_mat) {
            return false;
        }
        self.scaling.unscale(&fast.x, &mut self.z);
        true
    }

    /// Why the fast path gave the last release to clarabel; `None` if it took it, or if there
    /// is no fast path.
    pub fn fast_refusal(&self) -> Option<Refusal> {
        self.fast.as_ref().and_then(|f| f.refused)
    }

    /// The input sequences (v1_0 … v1_{M−1}, v2_0 … v2_{M−1}) of the last solve; on a fallback,
    /// the fallback command repeated.
    pub fn horizon_inputs(&self) -> (&[f64], &[f64]) {
        self.z.split_at(self.params.horizon)
    }

    /// Validates the input and writes q, b and the separation rows; returns φ_Di at l = 0, or
    /// `None` for bad input.
    fn prepare(&mut self, input: &LmpcInput, near: &Near) -> Option<f64> {
        let own = &input.own;
        let finite = [
            own.r,
            own.rdot,
            own.phi,
            own.phidot,
            input.d_lead,
            input.d_lag,
            input.respace,
        ]
        .iter()
        .all(|x| x.is_finite());
        if !finite || own.r <= 0.0 {
            return None;
        }
        fill_qb(
            &self.params,
            &self.s_r,
            &self.g_phi,
            &self.scaling,
            input,
            &mut self.q,
            &mut self.b,
        );
        self.fill_separation(&input.own, near);
        let m = self.params.horizon;
        let base = 7 * m + self.slots * (m + 1);
        fill_speed(&self.params, &input.own, &mut self.b[base..]);
        Some(
            adaptive_phi_d(
                self.params.phi_d,
                self.params.gamma,
                input.d_lead,
                input.d_lag,
            ) + input.respace,
        )
    }

    /// Writes the separation slots: the entries of A (scaled) and b of each slot's M rows, from
    /// the UAV's [`Half`] of its pair with each near UAV; a zero row with bound 1 for an unused
    /// slot. q's slack entries are fixed at [`SLACK_WEIGHT`].
    fn fill_separation(&mut self, own: &Polar, near: &Near) {
        let p = &self.params;
        let (m, dt) = (p.horizon, p.dt);
        let limits = Limits {
            horizon_s: m as f64 * dt,
            v1_max: p.v1_max,
            phidot_max: p.phidot_max,
            r_safe: p.r_min,
        };
        let others = near.as_slice();
        for k in 0..self.slots {
            let half = others.get(k).map(|o| Half::new(own, o, p.d_min, &limits));
            for i in 0..m {
                let l = (i + 1) as f64;
                let row = 7 * m + k * m + i;
                let (a_r, a_phi) = half.map_or((0.0, 0.0), |h| (h.a_r, h.a_phi));
                self.b[row] = match &half {
                    Some(h) => {
                        a_r * (own.r + l * dt * own.rdot) + a_phi * l * dt * own.phidot
                            - h.bound(l * dt)
                    }
                    None => 1.0,
                };
                for j in 0..=i {
                    let at = |start: usize| start + k * (m - j) + (i - j);
                    let (d1, d2) = (self.scaling.col[j], self.scaling.col[m + j]);
                    self.a_mat.nzval[at(self.sep_start[j])] = -a_r * self.s_r[(i, j)] * d1;
                    self.a_mat.nzval[at(self.sep_start[m + j])] = -a_phi * self.s_r[(i, j)] * d2;
                }
            }
        }
        self.q[2 * m..].fill(SLACK_WEIGHT);
    }

    /// Output from the solution in `self.z`, or the fallback if it is not usable.
    fn finish(
        &mut self,
        input: &LmpcInput,
        status: SolveStatus,
        iterations: u32,
        phi_di: f64,
        slack: f64,
    ) -> LmpcOutput {
        if !status.is_usable() {
            return self.fallback(input, status, iterations);
        }
        if !self.z.iter().all(|x| x.is_finite()) {
            return self.fallback(input, SolveStatus::NumericalError, iterations);
        }
        let m = self.params.horizon;
        LmpcOutput {
            // Interior-point iterates may overshoot a bound by the tolerance.
            v: [
                clip(self.z[0], self.params.v1_max),
                clip(self.z[m], self.params.v2_max),
            ],
            status,
            iterations,
            phi_di,
            slack,
            fast: false,
        }
    }

    /// The fallback that holds the orbit: v1 = −(2(r − R_D) + 2ṙ) and v2 = −(φ̇ − φ_D)/δ, clipped
    /// to the bounds, with non-finite parts of the state read as on the orbit.
    fn fallback(&mut self, input: &LmpcInput, status: SolveStatus, iterations: u32) -> LmpcOutput {
        let p = &self.params;
        let own = &input.own;
        let r = finite_or(own.r, p.r_d);
        let rdot = finite_or(own.rdot, 0.0);
        let phidot = finite_or(own.phidot, p.phi_d);
        let v = [
            clip(-(2.0 * (r - p.r_d) + 2.0 * rdot), p.v1_max),
            clip(-(phidot - p.phi_d) / p.dt, p.v2_max),
        ];
        let (v1s, v2s) = self.z.split_at_mut(p.horizon);
        v1s.fill(v[0]);
        v2s.fill(v[1]);
        let phi_di = adaptive_phi_d(p.phi_d, p.gamma, input.d_lead, input.d_lag) + input.respace;
        LmpcOutput {
            v,
            status,
            iterations,
            phi_di: finite_or(phi_di, p.phi_d),
            slack: 0.0,
            fast: false,
        }
    }
}

/// The largest of the slacks (0 for none; a NaN reads as 0, the fallback catches it).
fn max_slack(slacks: &[f64]) -> f64 {
    slacks.iter().fold(0.0, |a: f64, &s| a.max(s))
}

fn finite_or(x: f64, default: f64) -> f64 {
    if x.is_finite() {
        x
    } else {
        default
    }
}

/// Clips `x` into [−bound, bound]; a NaN becomes 0.
fn clip(x: f64, bound: f64) -> f64 {
    if x.is_nan() {
        0.0
    } else {
        x.clamp(-bound, bound)
    }
}

fn validate(p: &LmpcParams) -> Result<(), LmpcError> {
    if !(1..=MAX_HORIZON).contains(&p.horizon) {
        return Err(LmpcError::Horizon { value: p.horizon });
    }
    let check = |name: &'static str, value: f64, ok: bool, allowed: &'static str| {
        if value.is_finite() && ok {
            Ok(())
        } else {
            Err(LmpcError::Parameter {
                name,
                value,
                allowed,
            })
        }
    };
    check("dt", p.dt, p.dt > 0.0, "finite and > 0 (s)")?;
    check("alpha", p.alpha, p.alpha >= 0.0, "finite and >= 0")?;
    check("beta", p.beta, p.beta >= 0.0, "finite and >= 0")?;
    check("mu", p.mu, p.mu >= 0.0, "finite and >= 0")?;
    check(
        "gamma",
        p.gamma,
        (0.0..=1.0).contains(&p.gamma),
        "in [0, 1]",
    )?;
    check("v1_max", p.v1_max, p.v1_max > 0.0, "finite and > 0 (m/s²)")?;
    check(
        "v2_max",
        p.v2_max,
        p.v2_max > 0.0,
        "finite and > 0 (rad/s²)",
    )?;
    check(
        "phidot_max",
        p.phidot_max,
        p.phidot_max > 0.0,
        "finite and > 0 (rad/s)",
    )?;
    check("r_min", p.r_min, p.r_min >= 0.0, "finite and >= 0 (m)")?;
    check("d_min", p.d_min, p.d_min >= 0.0, "finite and >= 0 (m)")?;
    if p.rdot_max != f64::INFINITY {
        check(
            "rdot_max",
            p.rdot_max,
            p.rdot_max > 0.0,
            "> 0 (m/s), or infinite for none",
        )?;
    }
    check(
        "r_d",
        p.r_d,
        p.r_d > p.r_min,
        "finite and > r_min (m), so that the orbit is allowed",
    )?;
    check(
        "phi_d",
        p.phi_d,
        p.phi_d.abs() < p.phidot_max,
        "finite with |phi_d| < phidot_max (rad/s), so that the orbit is allowed",
    )?;
    Ok(())
}

/// The lower-triangular prediction matrices of the two zero-order-hold double integrators:
/// S (r_{i+1} to v1_j) and G (φ̇_{i+1} + (2γ/3)(φ_{i+1} − φ_0) to v2_j), M × M each.
fn prediction_matrices(params: &LmpcParams) -> (DMatrix<f64>, DMatrix<f64>) {
    let m = params.horizon;
    let dt = params.dt;
    let kappa = 2.0 * params.gamma / 3.0;
    let s_r = DMatrix::from_fn(m, m, |i, j| {
        if j <= i {
            dt * dt * ((i + 1) as f64 - j as f64 - 0.5)
        } else {
            0.0
        }
    });
    let g_phi = DMatrix::from_fn(m, m, |i, j| {
        if j <= i {
            dt + kappa * s_r[(i, j)]
        } else {
            0.0
        }
    });
    (s_r, g_phi)
}

/// clarabel's settings for a QP updated in place, the LMPC's and the NMPC's: presolve off and
/// structural zeros kept, so that the patterns of P and A stay fixed and `update_*` can overwrite
/// their values; equilibration off, because each controller scales its variables once itself
/// (the LMPC by `Scaling`, the NMPC by its bounds), and equilibration chosen from the first P
/// and A would go stale as they change.
pub(crate) fn qp_settings() -> Result<DefaultSettings<f64>, String> {
    DefaultSettingsBuilder::default()
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .verbose(false)
        .equilibrate_enable(false)
        .build()
        .map_err(|e| e.to_string())
}

/// A UAV on the orbit (r = R_D, φ̇ = φ_D, at rest radially), with even gaps.
fn orbit_input(params: &LmpcParams) -> LmpcInput {
    LmpcInput {
        own: Polar {
            r: params.r_d,
            rdot: 0.0,
            phi: 0.0,
            phidot: params.phi_d,
        },
        d_lead: 1.0,
        d_lag: 1.0,
        respace: 0.0,
    }
}

/// P = 2 blockdiag(α SᵀS + μI, β GᵀG + μI, 0), upper triangle in CSC, every entry of the upper
/// triangles of the two blocks stored (structural zeros kept); the `slots` slack columns are
/// empty (their cost is linear).
fn build_p(
    params: &LmpcParams,
    s_r: &DMatrix<f64>,
    g_phi: &DMatrix<f64>,
    slots: usize,
) -> CscMatrix<f64> {
    let m = params.horizon;
    let nnz = m * (m + 1);
    let mut colptr = Vec::with_capacity(2 * m + 1);
    let mut rowval = Vec::with_capacity(nnz);
    let mut nzval = Vec::with_capacity(nnz);
    colptr.push(0);
    for (block, weight, mat) in [(0, params.alpha, s_r), (1, params.beta, g_phi)] {
        let gram = mat.transpose() * mat;
        for k in 0..m {
            for j in 0..=k {
                let gram = gram[(j, k)];
                let diag = if j == k { params.mu } else { 0.0 };
                rowval.push(block * m + j);
                nzval.push(2.0 * (weight * gram + diag));
            }
            colptr.push(rowval.len());
        }
    }
    colptr.extend(std::iter::repeat_n(rowval.len(), slots));
    let n = 2 * m + slots;
    CscMatrix::new(n, n, colptr, rowval, nzval)
}

/// A in CSC, 7M rows:
/// - 0..M: v1_j ≤ v1_max; M..2M: −v1_j ≤ v1_max;
/// - 2M..3M: v2_j ≤ v2_max; 3M..4M: −v2_j ≤ v2_max;
/// - 4M..5M: φ̇_l ≤ φ̇_max; 5M..6M: −φ̇_l ≤ φ̇_max (l = 1..M);
/// - 6M..7M: −r_l ≤ −r_min;
/// - 7M + kM + i (slot k, step l = i + 1): the separation rows, −(a_r r_l + a_φ (φ_l − φ_0))
///   − σ_k ≤ −bound, stored as zeros here (see [`Lmpc::fill_separation`]);
/// - 7M + KM + k: −σ_k ≤ 0;
/// - with `speed` (a finite rdot_max), 7M + K(M + 1) + i: ṙ_l − ṙ_0 ≤ b, and
///   7M + K(M + 1) + M + i: −(ṙ_l − ṙ_0) ≤ b (see [`fill_speed`]).
///
/// Returns A and, per input column, where its separation entries start in A's values.
fn build_a(
    m: usize,
    s_r: &DMatrix<f64>,
    dt: f64,
    slots: usize,
    speed: bool,
) -> (CscMatrix<f64>, Vec<usize>) {
    let speed_rows = if speed { 2 * m } else { 0 };
    let base = 7 * m + slots * (m + 1);
    let nnz = 4 * m
        + 3 * m * (m + 1) / 2
        + slots * (m * (m + 1) + m + 1)
        + if speed { m * (m + 1) } else { 0 };
    let mut colptr = Vec::with_capacity(2 * m + slots + 1);
    let mut entries: Vec<(usize, f64)> = Vec::with_capacity(nnz);
    let mut sep_start = Vec::with_capacity(2 * m);
    let separation = |j: usize, entries: &mut Vec<(usize, f64)>| {
        for k in 0..slots {
            entries.extend((j..m).map(|i| (7 * m + k * m + i, 0.0)));
        }
    };
    colptr.push(0);
    // v1 columns; rows ascend within each column.
    for j in 0..m {
        entries.push((j, 1.0));
        entries.push((m + j, -1.0));
        entries.extend((j..m).map(|i| (6 * m + i, -s_r[(i, j)])));
        sep_start.push(entries.len());
        separation(j, &mut entries);
        if speed {
            // ṙ_l − ṙ_0 = δ Σ_{j<l} v1_j.
            entries.extend((j..m).map(|i| (base + i, dt)));
            entries.extend((j..m).map(|i| (base + m + i, -dt)));
        }
        colptr.push(entries.len());
    }
    // v2 columns.
    for j in 0..m {
        entries.push((2 * m + j, 1.0));
        entries.push((3 * m + j, -1.0));
        entries.extend((j..m).map(|i| (4 * m + i, dt)));
        entries.extend((j..m).map(|i| (5 * m + i, -dt)));
        sep_start.push(entries.len());
        separation(j, &mut entries);
        colptr.push(entries.len());
    }
    // Slack columns: −σ_k in each of slot k's rows, and σ_k ≥ 0.
    for k in 0..slots {
        entries.extend((0..m).map(|i| (7 * m + k * m + i, -1.0)));
        entries.push((7 * m + slots * m + k, -1.0));
        colptr.push(entries.len());
    }
    let (rowval, nzval) = entries.into_iter().unzip();
    let a = CscMatrix::new(base + speed_rows, 2 * m + slots, colptr, rowval, nzval);
    (a, sep_start)
}

/// Writes the bounds of the radial speed rows (2M entries of b, none without them):
/// |ṙ_l| ≤ rdot_max, relaxed while the UAV is faster than that to what braking at 0.9 v1_max
/// from ṙ_0 reaches by step l, so that the QP stays feasible.
fn fill_speed(params: &LmpcParams, own: &Polar, b: &mut [f64]) {
    if b.is_empty() {
        return;
    }
    let m = params.horizon;
    for i in 0..m {
        let reach = -0.9 * (i + 1) as f64 * params.dt * params.v1_max;
        b[i] = (params.rdot_max - own.rdot).max(reach);
        b[m + i] = (params.rdot_max + own.rdot).max(reach);
    }
}

/// Writes q and b for one input (see [`Lmpc`]'s doc for the QP).
fn fill_qb(
    params: &LmpcParams,
    s_r: &DMatrix<f64>,
    g_phi: &DMatrix<f64>,
    scaling: &Scaling,
    input: &LmpcInput,
    q: &mut [f64],
    b: &mut [f64],
) {
    let m = params.horizon;
    let dt = params.dt;
    let own = &input.own;
    let third = params.gamma / 3.0;
    let (q1, q2) = q[..2 * m].split_at_mut(m);
    q1.fill(0.0);
    q2.fill(0.0);
    for i in 0..m {
        let l = (i + 1) as f64;
        // Free responses (z = 0) at step l.
        let r_free = own.r + l * dt * own.rdot;
        let c_l = params.phi_d
            + input.respace
            + third * (input.d_lead - input.d_lag + 2.0 * l * dt * params.phi_d);
        let e_free = own.phidot * (1.0 + 2.0 * third * l * dt) - c_l;
        for j in 0..=i {
            q1[j] += 2.0 * params.alpha * s_r[(i, j)] * (r_free - params.r_d);
            q2[j] += 2.0 * params.beta * g_phi[(i, j)] * e_free;
        }
        b[4 * m + i] = params.phidot_max - own.phidot;
        b[5 * m + i] = params.phidot_max + own.phidot;
        b[6 * m + i] = r_free - params.r_min;
    }
    b[..2 * m].fill(params.v1_max);
    b[2 * m..4 * m].fill(params.v2_max);
    scaling.scale(q);
}

/// A static scaling of the QP's variables, fixed in [`Lmpc::new`]: clarabel solves for
/// z' = D⁻¹ z, with D the input bounds, so that |z'| ≤ 1 whatever the bounds:
/// ½ z'ᵀ (D P D) z' + (D q)ᵀ z' subject to (A D) z' + s = b.
///
/// clarabel's own equilibration stays off: with it on, a solver updated in place keeps the cost
/// scale chosen from its first q and differs from a fresh solve by the solver tolerance (~5e-5 in
/// v), and it takes ~3 more interior-point iterations (11 against 8) on these QPs. Scaling the
/// rows of A or the cost as well only adds iterations or loses accuracy.
struct Scaling {
    /// D, one entry per variable.
    col: Vec<f64>,
}

impl Scaling {
    /// Chooses the scaling, and scales `p` and `a` in place. The `slots` slacks are in metres
    /// already and keep scale 1.
    fn new(
        params: &LmpcParams,
        slots: usize,
        p: &mut CscMatrix<f64>,
        a: &mut CscMatrix<f64>,
    ) -> Scaling {
        let m = params.horizon;
        let col: Vec<f64> = (0..2 * m + slots)
            .map(|k| match k {
                k if k < m => params.v1_max,
                k if k < 2 * m => params.v2_max,
                _ => 1.0,
            })
            .collect();
        for (k, d) in col.iter().enumerate() {
            for x in &mut a.nzval[a.colptr[k]..a.colptr[k + 1]] {
                *x *= d;
            }
        }
        for k in 0..p.n {
            for idx in p.colptr[k]..p.colptr[k + 1] {
                p.nzval[idx] *= col[p.rowval[idx]] * col[k];
            }
        }
        Scaling { col }
    }

    /// Scales q, given unscaled, in place.
    fn scale(&self, q: &mut [f64]) {
        for (x, d) in q.iter_mut().zip(&self.col) {
            *x *= d;
        }
    }

    /// The inputs z = D z' from clarabel's solution z'.
    fn unscale(&self, x: &[f64], z: &mut [f64]) {
        for ((z, x), d) in z.iter_mut().zip(x).zip(&self.col) {
            *z = x * d;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{wrap_2pi, Ring};
    use crate::separation::Other;
    use encircle_runtime::scenario::Scenario;
    use std::f64::consts::TAU;
    use std::time::Instant;

    /// How far clarabel's solution may be from the fast path's exact optimum. Its interior-point
    /// iterate stops at a duality gap of 1e-8 relative to the objective, and keeps off a bound
    /// that is nearly active by a barrier multiplier ~gap/distance, which moves it along P's
    /// weakly curved directions (μ = 0.01): 3e-4 seen with a bound 4e-5 away. The cost is the
    /// sharp test (see `FastCheck::solve`).
    const FAST_TOL: f64 = 1e-3;

    /// A tiny deterministic PRNG (xorshift64).
    struct Xorshift(u64);

    impl Xorshift {
        fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            lo + (hi - lo) * ((self.0 >> 11) as f64 / (1u64 << 53) as f64)
        }
    }

    fn derivative(model: &QballModel, s: [f64; 4], u: [f64; 2]) -> [f64; 4] {
        [
            s[2],
            s[3],
            -model.kx * s[0] - model.cx * s[2] + model.bx * u[0],
            -model.ky * s[1] - model.cy * s[3] + model.by * u[1],
        ]
    }

    /// One RK4 step of the Qball model with the setpoint held.
    fn rk4(model: &QballModel, s: [f64; 4], u: [f64; 2], h: f64) -> [f64; 4] {
        let add = |a: [f64; 4], k: [f64; 4], c: f64| std::array::from_fn(|i| a[i] + c * k[i]);
        let k1 = derivative(model, s, u);
        let k2 = derivative(model, add(s, k1, h / 2.0), u);
        let k3 = derivative(model, add(s, k2, h / 2.0), u);
        let k4 = derivative(model, add(s, k3, h), u);
        std::array::from_fn(|i| s[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
    }

    fn random_input(rng: &mut Xorshift) -> LmpcInput {
        LmpcInput {
            own: Polar {
                r: rng.uniform(0.5, 3.0),
                rdot: rng.uniform(-0.3, 0.3),
                phi: rng.uniform(-3.0, 3.0),
                phidot: rng.uniform(-0.3, 0.4),
            },
            d_lead: rng.uniform(0.3, 3.0),
            d_lag: rng.uniform(0.3, 3.0),
            respace: 0.0,
        }
    }

    /// A state near the orbit with near-even gaps, where no bound of the default LMPC binds.
    fn near_orbit(rng: &mut Xorshift) -> LmpcInput {
        LmpcInput {
            own: Polar {
                r: rng.uniform(1.3, 1.7),
                rdot: rng.uniform(-0.1, 0.1),
                phi: rng.uniform(-3.0, 3.0),
                phidot: rng.uniform(0.05, 0.25),
            },
            d_lead: rng.uniform(1.5, 2.7),
            d_lag: rng.uniform(1.5, 2.7),
            respace: 0.0,
        }
    }

    /// Propagates the double integrators under the input sequences; returns (r_l, φ̇_l), l = 1..M.
    fn predict(input: &LmpcInput, v1: &[f64], v2: &[f64], dt: f64) -> Vec<(f64, f64)> {
        let (mut r, mut rdot, mut phidot) = (input.own.r, input.own.rdot, input.own.phidot);
        v1.iter()
            .zip(v2)
            .map(|(&a1, &a2)| {
                r += dt * rdot + dt * dt / 2.0 * a1;
                rdot += dt * a1;
                phidot += dt * a2;
                (r, phidot)
            })
            .collect()
    }

    /// (r_l, φ_l − φ_0), l = 1..M, of the input sequences.
    fn predict_polar(own: &Polar, v1: &[f64], v2: &[f64], dt: f64) -> Vec<(f64, f64)> {
        let (mut r, mut rdot, mut psi, mut phidot) = (own.r, own.rdot, 0.0, own.phidot);
        v1.iter()
            .zip(v2)
            .map(|(&a1, &a2)| {
                r += dt * rdot + dt * dt / 2.0 * a1;
                rdot += dt * a1;
                psi += dt * phidot + dt * dt / 2.0 * a2;
                phidot += dt * a2;
                (r, psi)
            })
            .collect()
    }

    fn other_of(p: Polar, own_first: bool) -> Other {
        Other {
            polar: p,
            dx: p.r * p.phi.cos(),
            dy: p.r * p.phi.sin(),
            own_first,
            role: crate::separation::Role::Member,
        }
    }

    fn random_pair(rng: &mut Xorshift) -> (LmpcInput, LmpcInput) {
        let r = rng.uniform(0.8, 3.0);
        let phi = rng.uniform(-3.0, 3.0);
        let a = Polar {
            r,
            rdot: rng.uniform(-0.3, 0.3),
            phi,
            phidot: rng.uniform(-0.1, 0.3),
        };
        let b = Polar {
            r: (r + rng.uniform(-1.2, 1.2)).max(0.5),
            rdot: rng.uniform(-0.3, 0.3),
            phi: phi + rng.uniform(-0.8, 0.8),
            phidot: rng.uniform(-0.1, 0.3),
        };
        let mut input = |own| LmpcInput {
            own,
            d_lead: rng.uniform(0.5, 3.0),
            d_lag: rng.uniform(0.5, 3.0),
            respace: 0.0,
        };
        (input(a), input(b))
    }

    #[test]
    fn both_halves_keep_a_pair_apart_on_random_inputs() {
        let d = 0.8;
        let params = LmpcParams {
            d_min: d,
            ..LmpcParams::default()
        };
        let (mut la, mut lb) = (Lmpc::new(params).unwrap(), Lmpc::new(params).unwrap());
        let mut free = Lmpc::new(LmpcParams::default()).unwrap();
        let mut rng = Xorshift(0x005E_ED0F_5E9A_7A7E);
        let (mut kept, mut active, mut violated) = (0, 0, 0);
        for _ in 0..2000 {
            let (ia, ib) = random_pair(&mut rng);
            let mut na = Near::new(d);
            na.push(other_of(ib.own, true));
            let mut nb = Near::new(d);
            nb.push(other_of(ia.own, false));
            let (oa, ob) = (la.solve_with(&ia, &na), lb.solve_with(&ib, &nb));
            if !(oa.status.is_usable() && ob.status.is_usable()) {
                continue;
            }
            if oa.slack > 1e-6 || ob.slack > 1e-6 {
                violated += 1;
                continue;
            }
            kept += 1;
            let (a1, a2) = la.horizon_inputs();
            let pa = predict_polar(&ia.own, a1, a2, params.dt);
            let (b1, b2) = lb.horizon_inputs();
            let pb = predict_polar(&ib.own, b1, b2, params.dt);
            for (l, (&(ra, sa), &(rb, sb))) in pa.iter().zip(&pb).enumerate() {
                let dphi = ia.own.phi + sa - ib.own.phi - sb;
                let dist = ((ra - rb).powi(2) + 4.0 * ra * rb * (0.5 * dphi).sin().powi(2)).sqrt();
                assert!(dist >= d - 1e-6, "l = {}: {dist} m, {ia:?} {ib:?}", l + 1);
            }
            let f = free.solve(&ia);
            active += usize::from((f.v[0] - oa.v[0]).abs() + (f.v[1] - oa.v[1]).abs() > 1e-3);
        }
        eprintln!("pairs kept apart {kept}, constraint active {active}, infeasible {violated}");
        assert!(kept > 1000 && active > 100, "{kept} {active}");
    }

    #[test]
    fn an_inactive_separation_is_the_unconstrained_solution_with_zero_slack() {
        let params = LmpcParams {
            d_min: 0.8,
            ..LmpcParams::default()
        };
        let mut sep = Lmpc::new(params).unwrap();
        let mut free = Lmpc::new(LmpcParams::default()).unwrap();
        let mut rng = Xorshift(0xFACE_FEED_0BAD_CAFE);
        for k in 0..300 {
            let input = random_input(&mut rng);
            // A UAV across the target and 5 m farther out, or none at all.
            let mut near = Near::new(0.8);
            if k % 2 == 0 {
                let own = input.own;
                near.push(other_of(
                    Polar {
                        r: own.r + 5.0,
                        phi: own.phi + 3.0,
                        ..own
                    },
                    true,
                ));
            }
            let (a, b) = (sep.solve_with(&input, &near), free.solve(&input));
            assert_eq!(a.status, b.status);
            assert!(a.slack < 1e-7, "{a:?}");
            // Equal to the solver's tolerance: an input at its bound differs by up to ~5e-5 (the
            // slack's weight enlarges the objective, against which clarabel's gap is relative).
            let dv = (a.v[0] - b.v[0]).abs().max((a.v[1] - b.v[1]).abs());
            assert!(dv < 1e-4, "{input:?}: {a:?} vs {b:?}");
            let (s1, s2) = sep.horizon_inputs();
            let (f1, f2) = free.horizon_inputs();
            for (x, y) in s1.iter().chain(s2).zip(f1.iter().chain(f2)) {
                assert!((x - y).abs() < 1e-4, "{input:?}: {x} vs {y}");
            }
        }
    }

    #[test]
    fn feedback_linearisation_is_exact() {
        let model = QballModel::default();
        let mut rng = Xorshift(0x2545_F491_4F6C_DD1D);
        let mut worst: f64 = 0.0;
        for _ in 0..1000 {
            let target = TargetKinematics {
                x: rng.uniform(-5.0, 5.0),
                y: rng.uniform(-5.0, 5.0),
                vx: rng.uniform(-1.0, 1.0),
                vy: rng.uniform(-1.0, 1.0),
                ax: rng.uniform(-0.5, 0.5),
                ay: rng.uniform(-0.5, 0.5),
            };
            let (r, angle) = (rng.uniform(0.5, 5.0), rng.uniform(-3.2, 3.2));
            let p = [
                target.x + r * angle.cos(),
                target.y + r * angle.sin(),
                rng.uniform(-2.0, 2.0),
                rng.uniform(-2.0, 2.0),
            ];
            let v = [rng.uniform(-2.0, 2.0), rng.uniform(-2.0, 2.0)];
            let u = feedback_linearise(&model, p, &target, v);
            let acc = derivative(&model, p, u);
            // Relative position, velocity and acceleration.
            let (dx, dy) = (p[0] - target.x, p[1] - target.y);
            let (wx, wy) = (p[2] - target.vx, p[3] - target.vy);
            let (ax, ay) = (acc[2] - target.ax, acc[3] - target.ay);
            let rr = dx.hypot(dy);
            let rdot = (dx * wx + dy * wy) / rr;
            let phidot = (dx * wy - dy * wx) / (rr * rr);
            let rddot = (wx * wx + wy * wy + dx * ax + dy * ay - rdot * rdot) / rr;
            let phiddot = (dx * ay - dy * ax) / (rr * rr) - 2.0 * rdot * phidot / rr;
            worst = worst.max((rddot - v[0]).abs()).max((phiddot - v[1]).abs());
            assert!((rddot - v[0]).abs() < 1e-9, "r̈ {rddot} vs v1 {}", v[0]);
            assert!((phiddot - v[1]).abs() < 1e-9, "φ̈ {phiddot} vs v2 {}", v[1]);
        }
        eprintln!("feedback linearisation: worst error {worst:.2e}");
    }

    #[test]
    fn in_place_matches_fresh() {
        for fast in [false, true] {
            in_place_matches_fresh_with(fast);
        }
    }

    /// Clarabel updated in place equals a fresh clarabel; with the fast path on, the releases
    /// it takes equal clarabel to clarabel's tolerance and leave the solver in place current.
    fn in_place_matches_fresh_with(fast: bool) {
        let mut lmpc = Lmpc::new(LmpcParams::default()).expect("default params are valid");
        lmpc.set_fast_path(fast);
        let mut rng = Xorshift(0xDEAD_BEEF_CAFE_F00D);
        let (mut usable, mut taken) = (0, 0);
        for k in 0..50 {
            let input = if k == 17 {
                // Infeasible (too fast towards r_min): both must fall back, and recover after.
                LmpcInput {
                    own: Polar {
                        r: 0.35,
                        rdot: -0.8,
                        phi: 0.0,
                        phidot: 0.1,
                    },
                    d_lead: 2.0,
                    d_lag: 2.0,
                    respace: 0.0,
                }
            } else {
                random_input(&mut rng)
            };
            let a = lmpc.solve(&input);
            let b = lmpc.solve_fresh(&input);
            assert_eq!(a.status, b.status, "input {k}");
            assert_eq!(a.phi_di, b.phi_di);
            let tol = if a.fast { FAST_TOL } else { 1e-6 };
            for i in 0..2 {
                assert!((a.v[i] - b.v[i]).abs() < tol, "input {k}: {a:?} vs {b:?}");
            }
            usable += usize::from(a.status.is_usable());
            taken += usize::from(a.fast);
        }
        assert_eq!(usable, 49);
        assert_eq!(taken > 0, fast, "{taken}");
    }

    #[test]
    fn constraints_hold() {
        let params = LmpcParams::default();
        let mut lmpc = Lmpc::new(params).expect("valid");
        // Near r_min, flying inwards, spinning faster than allowed after one step without braking.
        let input = LmpcInput {
            own: Polar {
                r: 0.35,
                rdot: -0.25,
                phi: 1.0,
                phidot: 0.58,
            },
            d_lead: TAU / 3.0,
            d_lag: TAU / 3.0,
            respace: 0.0,
        };
        let out = lmpc.solve(&input);
        assert!(out.status.is_usable(), "{out:?}");
        assert!(out.v[0].abs() <= params.v1_max && out.v[1].abs() <= params.v2_max);
        let (v1, v2) = lmpc.horizon_inputs();
        assert_eq!(v1[0], out.v[0]);
        assert!(v1.iter().all(|v| v.abs() <= params.v1_max + 1e-7));
        assert!(v2.iter().all(|v| v.abs() <= params.v2_max + 1e-7));
        for (l, (r, phidot)) in predict(&input, v1, v2, params.dt).into_iter().enumerate() {
            assert!(r >= params.r_min - 1e-7, "r_{} = {r}", l + 1);
            assert!(
                phidot.abs() <= params.phidot_max + 1e-7,
                "φ̇_{} = {phidot}",
                l + 1
            );
        }
        // The constraint is active: it brakes harder than the unconstrained optimum would.
        assert!(out.v[0] > 0.5, "{out:?}");
        assert!(out.v[1] < -0.5, "{out:?}");

        // Too fast to stop before r_min: infeasible, and the fallback pushes outwards.
        let fast = LmpcInput {
            own: Polar {
                rdot: -0.6,
                ..input.own
            },
            ..input
        };
        let out = lmpc.solve(&fast);
        assert_eq!(out.status, SolveStatus::Infeasible);
        assert_eq!(out.v[0], params.v1_max);
        assert_eq!(out.v[1], -params.v2_max);
        // And the solver updated in place recovers.
        assert!(lmpc.solve(&input).status.is_usable());
    }

    #[test]
    fn a_degenerate_vertex_is_taken_by_the_fast_path_and_is_clarabels_optimum() {
        // A scattered start of scenarios/scale-1000.toml: 15 m off R_D = 200 m, closing. v1
        // saturates for two steps and then ṙ sits on its bound: more rows are tight than there
        // are inputs, so the active set must trade rows (FastPath::dependent), not stack them.
        let params = LmpcParams {
            r_d: 200.0,
            phi_d: 0.005,
            gamma: 0.3,
            rdot_max: 0.5,
            ..LmpcParams::default()
        };
        let mut fast = Lmpc::new(params).expect("valid");
        let mut slow = Lmpc::new(params).expect("valid");
        slow.set_fast_path(false);
        for (r, rdot) in [
            (215.0, -0.3),
            (185.0, 0.45),
            (215.0, 0.0),
            (185.0, 0.3),
            (212.0, -0.5),
        ] {
            let input = LmpcInput {
                own: Polar {
                    r,
                    rdot,
                    phi: 0.3,
                    phidot: 0.005,
                },
                d_lead: TAU / 1000.0,
                d_lag: TAU / 1000.0,
                respace: 0.0,
            };
            let (a, b) = (fast.solve(&input), slow.solve(&input));
            assert!(
                a.fast,
                "r {r}, ṙ {rdot}: refused, {:?}",
                fast.fast_refusal()
            );
            assert_eq!(b.status, SolveStatus::Solved);
            let dz = fast
                .horizon_inputs()
                .0
                .iter()
                .chain(fast.horizon_inputs().1)
                .zip(
                    slow.horizon_inputs()
                        .0
                        .iter()
                        .chain(slow.horizon_inputs().1),
                )
                .fold(0.0, |m: f64, (x, y)| m.max((x - y).abs()));
            assert!(dz < 1e-3, "r {r}, ṙ {rdot}: |Δz| {dz}");
        }
    }

    #[test]
    fn the_radial_speed_bound_holds_and_stays_feasible_when_exceeded() {
        let params = LmpcParams {
            r_d: 20.0,
            d_min: 0.8,
            rdot_max: 0.5,
            ..LmpcParams::default()
        };
        let mut lmpc = Lmpc::new(params).expect("valid");
        // 5 m outside R_D at rest: unbounded, it would accelerate inwards at v1_max.
        let input = LmpcInput {
            own: Polar {
                r: 25.0,
                rdot: 0.0,
                phi: 0.3,
                phidot: 0.05,
            },
            d_lead: TAU / 100.0,
            d_lag: TAU / 100.0,
            respace: 0.0,
        };
        let rdot_l = |rdot0: f64, v1: &[f64]| {
            v1.iter()
                .scan(rdot0, |v, a| {
                    *v += a * params.dt;
                    Some(*v)
                })
                .collect::<Vec<_>>()
        };
        for rdot in [0.0, -0.45, -1.0, 1.0] {
            let input = LmpcInput {
                own: Polar { rdot, ..input.own },
                ..input
            };
            let out = lmpc.solve(&input);
            assert!(out.status.is_usable(), "ṙ_0 = {rdot}: {out:?}");
            let (v1, _) = lmpc.horizon_inputs();
            for (l, v) in rdot_l(rdot, v1).into_iter().enumerate() {
                // Within the bound, or braking towards it at 0.9 v1_max.
                let reach = (rdot.abs() - 0.9 * (l + 1) as f64 * params.dt * params.v1_max)
                    .max(params.rdot_max);
                assert!(v.abs() <= reach + 1e-6, "ṙ_0 = {rdot}: ṙ_{} = {v}", l + 1);
            }
        }
        // Without the bound the same state plans past it.
        let mut free = Lmpc::new(LmpcParams {
            rdot_max: f64::INFINITY,
            ..params
        })
        .expect("valid");
        let input = LmpcInput {
            own: Polar {
                rdot: -0.45,
                ..input.own
            },
            ..input
        };
        assert!(free.solve(&input).status.is_usable());
        let fastest = rdot_l(-0.45, free.horizon_inputs().0)
            .into_iter()
            .fold(0.0, |m: f64, v| m.max(v.abs()));
        assert!(fastest > 0.6, "{fastest}");
        // A bound <= 0 is refused.
        assert!(Lmpc::new(LmpcParams {
            rdot_max: 0.0,
            ..params
        })
        .is_err());
    }

    /// The cost of the input sequences, by a rollout written straight from the paper's terms:
    /// the neighbours move at φ_D (eq. 35) and φ_Di,l follows eq. 33.
    fn rollout_cost(p: &LmpcParams, input: &LmpcInput, v1: &[f64], v2: &[f64]) -> f64 {
        let dt = p.dt;
        let (mut r, mut rdot) = (input.own.r, input.own.rdot);
        let (mut phi, mut phidot) = (0.0, input.own.phidot); // φ − φ_0
        let mut cost = 0.0;
        for (j, (&a1, &a2)) in v1.iter().zip(v2).enumerate() {
            let l = (j + 1) as f64;
            r += dt * rdot + dt * dt / 2.0 * a1;
            rdot += dt * a1;
            phi += dt * phidot + dt * dt / 2.0 * a2;
            phidot += dt * a2;
            let d_lead = input.d_lead + l * dt * p.phi_d - phi;
            let d_lag = input.d_lag + phi - l * dt * p.phi_d;
            let phi_di = adaptive_phi_d(p.phi_d, p.gamma, d_lead, d_lag);
            cost += p.alpha * (r - p.r_d).powi(2) + p.beta * (phidot - phi_di).powi(2);
            cost += p.mu * (a1 * a1 + a2 * a2);
        }
        cost
    }

    #[test]
    fn solution_minimises_the_paper_cost() {
        let mut rng = Xorshift(0x0BAD_5EED_1234_5678);
        for params in [
            LmpcParams::default(),
            LmpcParams {
                gamma: 0.9,
                alpha: 5.0,
                mu: 0.1,
                horizon: 8,
                ..LmpcParams::default()
            },
        ] {
            let mut lmpc = Lmpc::new(params).expect("valid");
            let m = params.horizon;
            let mut checked = 0;
            for _ in 0..200 {
                let input = near_orbit(&mut rng);
                assert!(lmpc.solve(&input).status.is_usable());
                let (v1, v2) = lmpc.horizon_inputs();
                let z: Vec<f64> = v1.iter().chain(v2).copied().collect();
                let inactive = z[..m].iter().all(|v| v.abs() < 0.95 * params.v1_max)
                    && z[m..].iter().all(|v| v.abs() < 0.95 * params.v2_max)
                    && predict(&input, &z[..m], &z[m..], params.dt)
                        .iter()
                        .all(|&(r, w)| {
                            r > params.r_min + 0.01 && w.abs() < params.phidot_max - 0.01
                        });
                if !inactive {
                    continue;
                }
                checked += 1;
                // Unconstrained optimum: the gradient of the rollout cost vanishes (central
                // differences are exact on a quadratic, up to rounding).
                let h = 1e-4;
                let cost = |z: &[f64]| rollout_cost(&params, &input, &z[..m], &z[m..]);
                let zero = vec![0.0; 2 * m];
                let mut grad_at_opt: f64 = 0.0;
                let mut grad_at_zero: f64 = 0.0;
                for k in 0..2 * m {
                    let partial = |base: &[f64]| {
                        let (mut up, mut down) = (base.to_vec(), base.to_vec());
                        up[k] += h;
                        down[k] -= h;
                        (cost(&up) - cost(&down)) / (2.0 * h)
                    };
                    grad_at_opt = grad_at_opt.max(partial(&z).abs());
                    grad_at_zero = grad_at_zero.max(partial(&zero).abs());
                }
                assert!(
                    grad_at_opt < 1e-6 + 1e-4 * grad_at_zero,
                    "{input:?}: gradient {grad_at_opt:e} at the solution, {grad_at_zero:e} at 0"
                );
            }
            assert!(checked > 50, "only {checked} unconstrained cases");
        }
    }

    use crate::test_support::{settle_time, show};

    /// A solver with the fast path, checked at every release against clarabel from scratch.
    struct FastCheck {
        lmpc: Lmpc,
        fresh: Lmpc,
        releases: usize,
        /// Releases the fast path took, and of them those with rows held active.
        taken: usize,
        active: usize,
        /// Releases sent to clarabel whose unconstrained optimum clarabel moved by > 1e-3: a
        /// bound was active, and the fast path rightly refused.
        bound: usize,
        /// Releases the fast path took with a slack > 0 (a pair that cannot keep d_min), and
        /// their largest |Δz| and relative cost difference from clarabel's.
        with_slack: usize,
        worst_slack_dz: f64,
        worst_slack_cost: f64,
        /// The largest difference of a horizon input from clarabel's, fast path and not.
        worst_fast: f64,
        worst_clarabel: f64,
        /// The largest relative excess of clarabel's cost over the fast path's.
        worst_cost: f64,
    }

    impl FastCheck {
        fn new(params: LmpcParams) -> FastCheck {
            let lmpc = Lmpc::new(params).expect("valid");
            assert!(lmpc.fast_path(), "the fast path is on by default");
            FastCheck {
                lmpc,
                fresh: Lmpc::new(params).expect("valid"),
                releases: 0,
                taken: 0,
                active: 0,
                bound: 0,
                with_slack: 0,
                worst_slack_dz: 0.0,
                worst_slack_cost: 0.0,
                worst_fast: 0.0,
                worst_clarabel: 0.0,
                worst_cost: 0.0,
            }
        }

        fn solve(&mut self, input: &LmpcInput, near: &Near) -> LmpcOutput {
            let a = self.lmpc.solve_with(input, near);
            let b = self.fresh.solve_fresh_with(input, near);
            assert_eq!(a.status, b.status, "{input:?}");
            assert_eq!(a.phi_di, b.phi_di);
            let (a1, a2) = self.lmpc.horizon_inputs();
            let (b1, b2) = self.fresh.horizon_inputs();
            let dz = a1.iter().chain(a2).zip(b1.iter().chain(b2));
            let dz = dz.fold(0.0, |m: f64, (x, y)| m.max((x - y).abs()));
            self.releases += 1;
            if a.fast {
                assert_eq!((a.iterations, a.status), (0, SolveStatus::Solved));
                // The same slack as clarabel's, to its tolerance: 0 where the rows can hold.
                assert!(
                    (a.slack - b.slack).abs() < 1e-6 * (1.0 + b.slack),
                    "{input:?}: slack {} against clarabel's {}",
                    a.slack,
                    b.slack
                );
                // The difference is clarabel's: the exact optimum costs no more than its iterate,
                // which is suboptimal by at most its duality gap (1e-8 relative; 1e-7 here, the
                // rollout's cost adding the constant terms the QP leaves out). With a slack > 0
                // the slack's L1 cost is in the objective too: compared as |Δz| and slack above.
                if b.slack < 1e-7 {
                    let p = self.lmpc.params;
                    let (fast, slow) = (
                        rollout_cost(&p, input, a1, a2),
                        rollout_cost(&p, input, b1, b2),
                    );
                    let excess = (slow - fast) / (1.0 + slow.abs());
                    assert!(
                        excess > -1e-12 && excess < 1e-7,
                        "{input:?}: {fast} vs {slow}"
                    );
                    self.worst_cost = self.worst_cost.max(excess);
                } else {
                    // The whole objective: the tracking cost and the slack's L1 price (one
                    // slack per near UAV; these cases have one).
                    let p = self.lmpc.params;
                    let (fast, slow) = (
                        rollout_cost(&p, input, a1, a2) + SLACK_WEIGHT * a.slack,
                        rollout_cost(&p, input, b1, b2) + SLACK_WEIGHT * b.slack,
                    );
                    // With a slack > 0 the objective is nearly flat along the held pair's
                    // row: clarabel's iterate, within its 1e-8 gap, may sit 1e-2 from the
                    // exact optimum in z while costing the same to 1e-8. So the test is the
                    // cost, both ways within that gap, and |Δz| is reported apart.
                    let excess = (slow - fast) / (1.0 + slow.abs());
                    assert!(excess.abs() < 1e-7, "{input:?}: {fast} vs {slow}");
                    self.worst_slack_cost = self.worst_slack_cost.max(excess.abs());
                    self.worst_slack_dz = self.worst_slack_dz.max(dz);
                    self.with_slack += 1;
                }
                self.taken += 1;
                let fast = self.lmpc.fast.as_ref().expect("available");
                self.active += usize::from(fast.had_active_rows());
                if b.slack < 1e-7 {
                    self.worst_fast = self.worst_fast.max(dz);
                }
            } else {
                assert!(a.iterations > 0 || !a.status.is_usable(), "{a:?}");
                assert_eq!(a.v, b.v, "{input:?}: in place must equal fresh");
                self.worst_clarabel = self.worst_clarabel.max(dz);
                let mut z = [0.0; 2 * MAX_HORIZON];
                let fast = self.lmpc.fast.as_ref().expect("available");
                self.lmpc.scaling.unscale(&fast.x, &mut z);
                let moved = z
                    .iter()
                    .zip(a1.iter().chain(a2))
                    .any(|(x, y)| (x - y).abs() > 1e-3);
                self.bound += usize::from(moved && a.status.is_usable());
            }
            a
        }

        fn report(&self, what: &str) {
            eprintln!(
                "{what}: fast path {} of {} releases ({:.1} %; {} with rows active, {} with a slack \
                 > 0: |Δz| ≤ {:.1e}, cost within {:.1e} relative), largest |Δz| from fresh \
                 clarabel {:.1e} (fast path without slack; clarabel's cost higher by up to {:.1e} \
                 relative), {:.1e} (clarabel in place); {} refused with a bound active",
                self.taken,
                self.releases,
                100.0 * self.taken as f64 / self.releases.max(1) as f64,
                self.active,
                self.with_slack,
                self.worst_slack_dz,
                self.worst_slack_cost,
                self.worst_fast,
                self.worst_cost,
                self.worst_clarabel,
                self.bound
            );
        }
    }

    /// Flies the paper case (the built-in scenario's start, rates, target and agents' model) in
    /// closed loop for `seconds`; `solve(input)` answers each release of each UAV.
    fn fly_paper(seconds: f64, mut solve: impl FnMut(&LmpcInput) -> [f64; 2]) {
        let s = Scenario::default();
        let (model, target) = (s.controller.model, TargetKinematics::default());
        let n = s.swarm.n;
        let h = 1.0 / s.plant.rate_hz;
        let tpc = s.ticks_per_control() as usize;
        let mut state: Vec<[f64; 4]> = s
            .plant
            .initial
            .iter()
            .map(|p| [p[0], p[1], 0.0, 0.0])
            .collect();
        let mut ring = Ring::with_capacity(n);
        let mut held = vec![[0.0; 2]; n];
        for k in 0..(seconds / h).round() as usize {
            if k % tpc == 0 {
                let polars: Vec<Polar> = state
                    .iter()
                    .map(|s| polar(s[0] - target.x, s[1] - target.y, s[2], s[3]))
                    .collect();
                ring.rebuild(polars.iter().enumerate().map(|(i, p)| (i, p.phi)));
                for (i, own) in polars.into_iter().enumerate() {
                    let nb = ring.neighbours(i).expect("all live");
                    let (d_lead, d_lag) = (nb.d_lead, nb.d_lag);
                    held[i] = solve(&LmpcInput {
                        own,
                        d_lead,
                        d_lag,
                        respace: 0.0,
                    });
                }
            }
            for (s, v) in state.iter_mut().zip(&held) {
                let u = feedback_linearise(&model, *s, &target, *v);
                *s = rk4(&model, *s, u, h);
            }
        }
    }

    #[test]
    fn without_a_definite_hessian_clarabel_solves_every_release() {
        // α = μ = 0: v1 costs nothing, the unconstrained optimum is not unique.
        let params = LmpcParams {
            alpha: 0.0,
            mu: 0.0,
            ..LmpcParams::default()
        };
        let mut lmpc = Lmpc::new(params).expect("valid");
        assert!(!lmpc.fast_path());
        let out = lmpc.solve(&orbit_input(&params));
        assert!(
            out.status.is_usable() && !out.fast && out.iterations > 0,
            "{out:?}"
        );
        let mut on = Lmpc::new(LmpcParams::default()).expect("valid");
        assert!(on.fast_path());
        on.set_fast_path(false);
        assert!(!on.fast_path() && !on.solve(&orbit_input(&params)).fast);
    }

    #[test]
    fn the_fast_path_equals_clarabel_with_rows_active_or_not() {
        let paper = crate::agent::lmpc_params(&Scenario::default());
        assert!(paper.d_min > 0.0, "the paper case has separation rows");
        // As the agents fly the paper case (no UAV is ever near: the solver without rows), and
        // the solver with rows on the same releases.
        let mut plain = FastCheck::new(LmpcParams {
            d_min: 0.0,
            ..paper
        });
        let mut rows = FastCheck::new(paper);
        fly_paper(Scenario::default().timing.duration, |input| {
            rows.solve(input, &Near::NONE);
            plain.solve(input, &Near::NONE).v
        });
        plain.report("paper case, no rows");
        rows.report("paper case, separation rows");
        for c in [&plain, &rows] {
            assert!(c.taken * 2 > c.releases, "{} of {}", c.taken, c.releases);
        }
        // Random states, many far from the orbit, and random pairs whose separation may bind.
        let mut random = FastCheck::new(LmpcParams {
            d_min: 0.0,
            ..paper
        });
        let mut pairs = FastCheck::new(LmpcParams {
            d_min: 0.8,
            ..paper
        });
        let mut rng = Xorshift(0xF457_9A7B_0000_0001);
        for k in 0..2000 {
            let input = if k % 2 == 0 {
                random_input(&mut rng)
            } else {
                near_orbit(&mut rng)
            };
            random.solve(&input, &Near::NONE);
            let (a, b) = random_pair(&mut rng);
            let mut near = Near::new(0.8);
            near.push(other_of(b.own, true));
            pairs.solve(&a, &near);
        }
        random.report("random inputs");
        pairs.report("random pairs with separation");
        for c in [&plain, &rows, &random, &pairs] {
            assert!(c.worst_fast < FAST_TOL, "{}", c.worst_fast);
            assert!(c.worst_clarabel < 1e-6, "{}", c.worst_clarabel);
        }
        // Every path is exercised: the unconstrained map, rows held active (bounds and
        // separation rows), and clarabel where the optimum needs a slack > 0.
        assert!(
            random.taken > 100 && random.active > 300,
            "{} {}",
            random.taken,
            random.active
        );
        assert!(
            pairs.taken > 20 && pairs.active > 100 && pairs.bound > 100,
            "{} {} {}",
            pairs.taken,
            pairs.active,
            pairs.bound
        );
    }

    #[test]
    fn paper_scenario_converges() {
        const N: usize = 3;
        const T: f64 = 0.01;
        const TICKS_PER_RELEASE: usize = 10;
        let ticks = 6000;
        let model = QballModel::default();
        let params = LmpcParams::default();
        let target = TargetKinematics::default();
        let start = [(1.8, 0.18), (-1.4, 2.1), (-0.93, -1.613)];
        let mut state: [[f64; 4]; N] = std::array::from_fn(|i| [start[i].0, start[i].1, 0.0, 0.0]);
        let mut lmpcs: Vec<Lmpc> = (0..N).map(|_| Lmpc::new(params).expect("valid")).collect();
        let mut ring = Ring::with_capacity(N);
        let mut held = [[0.0; 2]; N];
        let mut history = Vec::with_capacity(ticks + 1);
        for k in 0..=ticks {
            let polars: [Polar; N] = std::array::from_fn(|i| {
                let s = state[i];
                polar(
                    s[0] - target.x,
                    s[1] - target.y,
                    s[2] - target.vx,
                    s[3] - target.vy,
                )
            });
            ring.rebuild(polars.iter().enumerate().map(|(i, p)| (i, p.phi)));
            if k % TICKS_PER_RELEASE == 0 {
                for i in 0..N {
                    let n = ring.neighbours(i).expect("all live");
                    let out = lmpcs[i].solve(&LmpcInput {
                        own: polars[i],
                        d_lead: n.d_lead,
                        d_lag: n.d_lag,
                        respace: 0.0,
                    });
                    assert!(out.status.is_usable(), "tick {k}, UAV {i}: {out:?}");
                    held[i] = out.v;
                }
            }
            let d_lead: [f64; N] =
                std::array::from_fn(|i| ring.neighbours(i).map_or(f64::NAN, |n| n.d_lead));
            history.push((polars, d_lead));
            if k == ticks {
                break;
            }
            // The inner loop: feedback linearisation at every tick with the held v.
            for i in 0..N {
                let u = feedback_linearise(&model, state[i], &target, held[i]);
                state[i] = rk4(&model, state[i], u, T);
            }
        }

        let (polars, d_lead) = history[ticks];
        let gap = TAU / N as f64;
        for i in 0..N {
            let settle_r = settle_time(
                history.iter().map(|h| (h.0[i].r - params.r_d).abs() < 0.05),
                T,
            );
            let settle_w = settle_time(
                history
                    .iter()
                    .map(|h| (h.0[i].phidot - params.phi_d).abs() < 0.01),
                T,
            );
            let settle_g = settle_time(history.iter().map(|h| (h.1[i] - gap).abs() < 0.05), T);
            eprintln!(
                "UAV {i}: settle r {}, φ̇ {}, lead gap {}; \
                 final errors r {:+.2e} m, φ̇ {:+.2e} rad/s, lead gap {:+.2e} rad",
                show(settle_r),
                show(settle_w),
                show(settle_g),
                polars[i].r - params.r_d,
                polars[i].phidot - params.phi_d,
                d_lead[i] - gap,
            );
        }
        let settle_gaps = settle_time(
            history
                .iter()
                .map(|h| h.1.iter().all(|g| (g - gap).abs() < 0.05)),
            T,
        );
        eprintln!("all gaps settle at {}", show(settle_gaps));
        for (i, p) in polars.iter().enumerate() {
            assert!((p.r - params.r_d).abs() < 1e-3, "UAV {i}: {p:?}");
            assert!((p.phidot - params.phi_d).abs() < 1e-3, "UAV {i}: {p:?}");
        }
        ring.rebuild(polars.iter().enumerate().map(|(i, p)| (i, p.phi)));
        assert!(ring.gaps().all(|g| (g - gap).abs() < 5e-3), "{d_lead:?}");
        assert!(d_lead.iter().all(|g| (wrap_2pi(*g) - gap).abs() < 5e-3));
    }

    #[test]
    fn bad_input_and_bad_params() {
        let params = LmpcParams::default();
        let mut lmpc = Lmpc::new(params).expect("valid");
        for bad in [
            LmpcInput {
                own: Polar {
                    r: f64::NAN,
                    rdot: 0.0,
                    phi: 0.0,
                    phidot: 0.0,
                },
                d_lead: 1.0,
                d_lag: 1.0,
                respace: 0.0,
            },
            LmpcInput {
                own: Polar {
                    r: 1.0,
                    rdot: f64::INFINITY,
                    phi: 0.0,
                    phidot: f64::NAN,
                },
                d_lead: f64::NAN,
                d_lag: 1.0,
                respace: 0.0,
            },
            LmpcInput {
                own: Polar::default(),
                d_lead: 1.0,
                d_lag: 1.0,
                respace: 0.0,
            },
        ] {
            for out in [lmpc.solve(&bad), lmpc.solve_fresh(&bad)] {
                assert_eq!(out.status, SolveStatus::InvalidInput);
                assert_eq!(out.iterations, 0);
                assert!(out.v.iter().all(|v| v.is_finite()), "{out:?}");
                assert!(out.v[0].abs() <= params.v1_max && out.v[1].abs() <= params.v2_max);
                assert!(out.phi_di.is_finite());
            }
        }
        assert!(!SolveStatus::InvalidInput.is_usable());
        assert_eq!(SolveStatus::InvalidInput as u32, 6);

        let cases: [(&str, LmpcParams); 8] = [
            (
                "horizon",
                LmpcParams {
                    horizon: 0,
                    ..params
                },
            ),
            (
                "horizon",
                LmpcParams {
                    horizon: 51,
                    ..params
                },
            ),
            ("dt", LmpcParams { dt: -0.1, ..params }),
            (
                "mu",
                LmpcParams {
                    mu: f64::NAN,
                    ..params
                },
            ),
            (
                "gamma",
                LmpcParams {
                    gamma: 1.5,
                    ..params
                },
            ),
            (
                "v2_max",
                LmpcParams {
                    v2_max: 0.0,
                    ..params
                },
            ),
            (
                "r_d",
                LmpcParams {
                    r_min: 2.0,
                    ..params
                },
            ),
            (
                "phi_d",
                LmpcParams {
                    phi_d: 0.6,
                    ..params
                },
            ),
        ];
        for (name, p) in cases {
            let err = Lmpc::new(p).err().expect("invalid params must be refused");
            let msg = err.to_string();
            assert!(msg.contains(&format!("`{name}`")), "{msg}");
            eprintln!("{msg}");
        }
        // The paper's μ = 1 and a long horizon are allowed.
        assert!(Lmpc::new(LmpcParams {
            mu: 1.0,
            horizon: 50,
            ..params
        })
        .is_ok());
    }

    #[test]
    fn solve_time_in_place_vs_fresh() {
        fn median(mut t: Vec<f64>) -> f64 {
            t.sort_unstable_by(f64::total_cmp);
            t[t.len() / 2]
        }
        let mut lmpc = Lmpc::new(LmpcParams::default()).expect("valid");
        // Clarabel in place against clarabel fresh (the fast path is timed by the bench).
        lmpc.set_fast_path(false);
        let mut rng = Xorshift(0x1234_5678_9ABC_DEF1);
        let inputs: Vec<LmpcInput> = (0..1000).map(|_| random_input(&mut rng)).collect();
        let mut in_place = Vec::with_capacity(inputs.len());
        let mut fresh = Vec::with_capacity(inputs.len());
        let mut iterations = Vec::with_capacity(inputs.len());
        let mut worst: f64 = 0.0;
        for input in &inputs {
            let t0 = Instant::now();
            let a = lmpc.solve(input);
            let t1 = Instant::now();
            let b = lmpc.solve_fresh(input);
            let t2 = Instant::now();
            assert!(a.status.is_usable() && b.status.is_usable(), "{a:?} {b:?}");
            worst = worst
                .max((a.v[0] - b.v[0]).abs())
                .max((a.v[1] - b.v[1]).abs());
            in_place.push((t1 - t0).as_secs_f64() * 1e6);
            fresh.push((t2 - t1).as_secs_f64() * 1e6);
            iterations.push(f64::from(a.iterations));
        }
        let (a, b) = (median(in_place), median(fresh));
        eprintln!(
            "median solve time over 1000 QPs (M = 5): in place {a:.1} µs, fresh {b:.1} µs, \
             fresh/in place {:.2}; median iterations {}; largest |Δv| {worst:.1e}",
            b / a,
            median(iterations)
        );
        assert!(worst < 1e-6);
    }
}
