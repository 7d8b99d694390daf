//! NMPC on the unicycle (docs/ARCHITECTURE.md §4.4, the paper's Sec. V–VI), by Gauss-Newton
//! SQP.
//!
//! - [`unicycle_step`] is the discretisation the NMPC predicts with: one RK4 step with the input
//!   held, which for this model is exactly Simpson's rule on ∫ V cos θ and ∫ V sin θ.
//! - [`Nmpc`] linearises the predicted path along the shifted previous solution, solves the
//!   condensed QP in the input increments, by the exact fast path ([`crate::fast`], P
//!   refactored per QP) or, when its KKT test refuses, with clarabel (built once, updated in
//!   place with `update_P`, `update_A`, `update_q` and `update_b`), and steps. By default it does one QP per
//!   release (the real-time iteration); [`SqpMode::Full`] iterates under a wall-time budget.

use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::fmt;
use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SupportedConeT};

use crate::fast::{FastPath, Refusal};
use crate::geometry::adaptive_phi_d;
use crate::separation::{Near, Other, MAX_NEAR, SLACK_WEIGHT};

use crate::lmpc::qp_status;
/// The controllers' one solver status (see [`Nmpc::solve`] for when the NMPC reports each).
pub use crate::lmpc::SolveStatus;

/// The target's position, velocity and acceleration: the plant's published target state.
pub use encircle_runtime::msg::TargetState;

/// The safety constraints hold at the prediction's 0.1 s grid; between grid points the path can
/// dip a few tens of µm closer (22 µm at μ = 1). The QP keeps this much more, m, so that the
/// flown path itself stays at r ≥ r_safe.
pub const SAFETY_MARGIN: f64 = 1e-3;

/// The largest horizon [`Nmpc::new`] accepts.
pub const MAX_HORIZON: usize = 50;

/// Full SQP stops when the step is this small: ‖Δu‖∞ < `STEP_TOL` (rad/s and m/s²).
pub const STEP_TOL: f64 = 1e-6;

/// The unicycle's bounds (docs/ARCHITECTURE.md §4.1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnicycleBounds {
    /// Smallest speed V (m/s).
    pub v_min: f64,
    /// Largest speed V (m/s).
    pub v_max: f64,
    /// Bound on |a| = |V̇| (m/s²).
    pub a_max: f64,
    /// Bound on |ω| = |θ̇| (rad/s).
    pub w_max: f64,
}

impl Default for UnicycleBounds {
    fn default() -> UnicycleBounds {
        UnicycleBounds {
            v_min: 0.1,
            v_max: 0.5,
            a_max: 0.5,
            w_max: 0.5,
        }
    }
}

/// How many QPs one release may solve.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SqpMode {
    /// The real-time iteration: one QP per release, linearised along the shifted previous
    /// solution.
    Rti,
    /// SQP until ‖Δu‖∞ < [`STEP_TOL`], at most `max_iterations` QPs (≥ 1), within
    /// [`NmpcParams::budget_ns`].
    Full {
        /// The most QPs one release may solve.
        max_iterations: u32,
    },
}

/// Parameters of the NMPC (docs/ARCHITECTURE.md §4.4).
///
/// The default μ = 0.01 is the design's choice; the paper's μ = 1 is allowed and converges slowly,
/// but the safety constraint r_l ≥ r_safe still keeps the UAVs away from the target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NmpcParams {
    /// Horizon M (steps), 1..=[`MAX_HORIZON`].
    pub horizon: usize,
    /// Step δ of the discretisation (s); also the control period the plan assumes.
    pub dt: f64,
    /// Weight α of the radius error (r_l − R_D)².
    pub alpha: f64,
    /// Weight β of the angular speed error (φ̇_l − φ_Di,l)².
    pub beta: f64,
    /// Weight μ of the input error ‖u_l − u_D‖², u_D = (φ_D, 0).
    pub mu: f64,
    /// Gain γ ∈ [0, 1] of the adaptive angular speed (eq. 33).
    pub gamma: f64,
    /// Desired radius R_D (m).
    pub r_d: f64,
    /// Desired angular speed φ_D (rad/s).
    pub phi_d: f64,
    /// Smallest distance to the target allowed over the horizon (m).
    pub r_safe: f64,
    /// The unicycle's bounds.
    pub bounds: UnicycleBounds,
    /// One QP per release, or full SQP.
    pub mode: SqpMode,
    /// Wall-time budget of one full-SQP release (ns); unused by [`SqpMode::Rti`].
    pub budget_ns: u64,
    /// Separation kept from the UAVs given to [`Nmpc::solve_with`] (m); 0 builds the QP without
    /// separation rows.
    pub d_min: f64,
}

impl Default for NmpcParams {
    fn default() -> NmpcParams {
        NmpcParams {
            horizon: 5,
            dt: 0.1,
            alpha: 2.0,
            beta: 1.0,
            mu: 0.01,
            gamma: 0.1,
            r_d: 1.5,
            phi_d: 0.15,
            r_safe: 0.3,
            bounds: UnicycleBounds::default(),
            mode: SqpMode::Rti,
            budget_ns: 2_000_000,
            d_min: 0.0,
        }
    }
}

/// What one NMPC release needs.
#[derive(Clone, Copy, Debug)]
pub struct NmpcInput {
    /// The unicycle's state [x, y, θ, V] (absolute; m, m, rad, m/s).
    pub p: [f64; 4],
    /// The target at the release; it is predicted with constant acceleration over the horizon.
    pub target: TargetState,
    /// Δlead, the gap to the leader (rad), from the [`crate::geometry::Ring`].
    pub d_lead: f64,
    /// Δlag, the gap to the lagger (rad).
    pub d_lag: f64,
    /// Added to φ_Di at every step of the horizon, rad/s: the re-spacing law's rate
    /// (docs/ARCHITECTURE.md §5), 0 under eq. 33 alone.
    pub respace: f64,
}

/// The result of one NMPC release.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NmpcOutput {
    /// The command [ω, a] (rad/s, m/s²) to hold until the next release. Always finite and within
    /// the bounds: the SQP's first input, or the fallback (see [`Nmpc::solve`]).
    pub u: [f64; 2],
    /// What happened (see [`Nmpc::solve`]).
    pub status: SolveStatus,
    /// Interior-point iterations, summed over the QPs (0 when no QP was solved).
    pub iterations: u32,
    /// QPs solved (SQP iterations), including a failed one.
    pub sqp_iterations: u32,
    /// φ_Di at l = 0 (eq. 33); φ_D when the input is not finite.
    pub phi_di: f64,
    /// The largest slack of a separation row in the last QP (m, linearised); 0 on a fallback.
    pub slack: f64,
    /// Every QP of the release was solved by the exact fast path ([`Nmpc::set_fast_path`]).
    pub fast: bool,
}

/// Why [`Nmpc::new`] refused its parameters.
#[derive(Debug)]
pub enum NmpcError {
    /// `horizon` is outside `1..=MAX_HORIZON`.
    Horizon {
        /// The horizon given.
        value: usize,
    },
    /// `mode` is `Full { max_iterations: 0 }`.
    MaxIterations,
    /// A real parameter is not finite or is outside its allowed range.
    Parameter {
        /// The field of [`NmpcParams`] (`bounds.v_max` for a field of the bounds).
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

impl fmt::Display for NmpcError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NmpcError::Horizon { value } => write!(
                f,
                "NMPC parameter `horizon` = {value} is out of range: use 1..={MAX_HORIZON} (default 5)"
            ),
            NmpcError::MaxIterations => write!(
                f,
                "NMPC parameter `mode` = Full {{ max_iterations: 0 }} is out of range: \
                 use max_iterations >= 1, or Rti"
            ),
            NmpcError::Parameter {
                name,
                value,
                allowed,
            } => write!(
                f,
                "NMPC parameter `{name}` = {value} is out of range: it must be {allowed}"
            ),
            NmpcError::Solver(msg) => write!(
                f,
                "clarabel could not set up the NMPC QP ({msg}); please report this with the parameters"
            ),
        }
    }
}

impl std::error::Error for NmpcError {}

/// One step of the unicycle with the input held, the same integrator the NMPC predicts with
/// (exposed so that the plant and the tests can share it).
///
/// It is one classical RK4 step of ẋ = V cos θ, ẏ = V sin θ, θ̇ = ω, V̇ = a. Since θ and V are
/// linear in time with the input held, RK4's two middle stages coincide and the step is exactly
/// Simpson's rule: θ⁺ = θ + ωh and V⁺ = V + ah exactly, and
/// x⁺ = x + h/6 (V₀ cos θ₀ + 4 V½ cos θ½ + V₁ cos θ₁) (y with sin), with local error
/// O(h⁵ ω⁴ V); at h = 0.1 s and |ω| ≤ 0.5 rad/s that is below 1e-7 m. V is not clamped: a plant
/// clamps it to its bounds.
pub fn unicycle_step(p: [f64; 4], u: [f64; 2], h: f64) -> [f64; 4] {
    let [x, y, theta, v] = p;
    let [omega, a] = u;
    let (mut sx, mut sy) = (0.0, 0.0);
    for (w, t) in [(1.0, 0.0), (4.0, 0.5 * h), (1.0, h)] {
        let (s, c) = (theta + omega * t).sin_cos();
        let vk = v + a * t;
        sx += w * vk * c;
        sy += w * vk * s;
    }
    [
        x + h / 6.0 * sx,
        y + h / 6.0 * sy,
        theta + omega * h,
        v + a * h,
    ]
}

/// The Jacobians of [`unicycle_step`]: rows ∂x⁺ and ∂y⁺ as [∂/∂θ, ∂/∂V, ∂/∂ω, ∂/∂a]
/// (∂/∂x and ∂/∂y are the identity; θ⁺ and V⁺ are linear with slope h in ω and a).
fn unicycle_step_jacobian(p: [f64; 4], u: [f64; 2], h: f64) -> ([f64; 4], [f64; 4]) {
    let [_, _, theta, v] = p;
    let [omega, a] = u;
    let (mut jx, mut jy) = ([0.0; 4], [0.0; 4]);
    let h6 = h / 6.0;
    for (w, t) in [(1.0, 0.0), (4.0, 0.5 * h), (1.0, h)] {
        let (s, c) = (theta + omega * t).sin_cos();
        let vk = v + a * t;
        let w = w * h6;
        jx[0] -= w * vk * s;
        jx[1] += w * c;
        jx[2] -= w * vk * s * t;
        jx[3] += w * c * t;
        jy[0] += w * vk * c;
        jy[1] += w * s;
        jy[2] += w * vk * c * t;
        jy[3] += w * s * t;
    }
    (jx, jy)
}

/// The NMPC of one UAV: Gauss-Newton SQP on the unicycle, with clarabel.
///
/// **QP.** Decision z = Δu = [Δω_0 … Δω_{M−1}, Δa_0 … Δa_{M−1}] about the nominal inputs ū (the
/// shifted previous solution, projected onto the bounds). The nominal path p̄_l = F(p̄_{l−1}, ū_{l−1})
/// ([`unicycle_step`]) and its sensitivities S_l = ∂p_l/∂z (4 × 2M, S_{l+1} = A_l S_l + B_l E_l)
/// give p_l ≈ p̄_l + S_l z. With the target predicted as p_o(t) = p + v t + ½ a t², the residuals
/// of l = 1..M are r_l − R_D and φ̇_l − φ_Di,l, where
/// φ̇_l = (Δx Δẏ − Δy Δẋ)/r² uses the UAV velocity V(cos θ, sin θ) minus the target's, and
/// φ_Di,l = φ_D + (γ/3)(Δlead_l − Δlag_l) with the neighbours moving at φ_D (eq. 35):
/// Δlead_l − Δlag_l = Δlead − Δlag + 2 l δ φ_D − 2(φ_l − φ_0), φ_l − φ_0 summed from wrapped
/// increments along the path. With their gradients g_r,l and g_w,l (row vectors, 2M), the
/// Gauss-Newton QP is min ½ zᵀ P z + qᵀ z with
/// - P = 2 (Σ α g_rᵀ g_r + β g_wᵀ g_w + μ I) (the upper triangle, every entry stored);
/// - q = 2 (Σ α (r̄_l − R_D) g_rᵀ + β (φ̇̄_l − φ_Di,l) g_wᵀ + μ (ū − u_D));
///
/// subject to A z + s = b, s ≥ 0, 7M + 1 rows:
/// - 0..2M: |ω̄_j + Δω_j| ≤ w_max; 2M..4M: |ā_j + Δa_j| ≤ a_max;
/// - 4M..6M: V_l ∈ [v_lo,l, v_hi,l] for l = 1..M (exact: V_l = V_0 + δ Σ_{j<l} a_j), where
///   [v_lo,l, v_hi,l] is [v_min, v_max] widened to what is reachable from V_0 (so that a state a
///   little outside the bounds does not make the QP infeasible);
/// - 6M..7M: r̄_l + g_r,l z ≥ r_safe for l = 1..M (linearised);
/// - 7M: the escape circle at l = M, h_M ≥ r_safe (linearised), where h = ‖d + ρ ν‖ − ρ is the
///   clearance of the circle the UAV flies if it then holds |ω| = w_max away from the target:
///   d = p_M − o_M, ρ = V_M/w_max and ν the heading's unit normal on the side away from the
///   target. Circling on it keeps r ≥ r_safe (about a stationary target), so the shifted plan
///   stays feasible. Without this row the horizon of 0.5 s sees the target too late: with
///   μ = 1 a UAV can reach r = 0.34 m heading at the target at v_min, where even its tightest
///   turn (radius v_min/w_max = 0.2 m) passes within 0.2 m, and the QP becomes infeasible;
/// - with d_min > 0, 7M + 1 + kM + i (slot k of [`MAX_NEAR`], step l = i + 1): a separating
///   half-plane from the near UAV k, n_l·(p̄_l + S_l z − q_l) + σ_k ≥ d_min, where q_l is that
///   UAV predicted at its own current ṙ and φ̇ about the (predicted) target and n_l the unit
///   vector from q_l to the nominal p̄_l. σ_k ≥ 0 (rows 7M + 1 + KM + k) is slot k's slack (a
///   variable after Δu) with
///   cost [`SLACK_WEIGHT`] σ_k, an exact L1 penalty: the QP is always feasible. An unused slot
///   is a zero row with bound 1.
///
/// The pattern of P and A is fixed (dense, causal); each QP overwrites their values, q and b, and
/// calls `update_P`, `update_A`, `update_q`, `update_b` and `solve` on the solver built in
/// [`Nmpc::new`] (presolve off, structural zeros kept). As in the LMPC, the variables are scaled
/// by the input bounds (clarabel solves for D⁻¹ z) and clarabel's equilibration is off, so that
/// the scaling chosen at set-up does not go stale as P and A change.
///
/// **Step.** A full step ū ← ū + z, then ū is projected onto the bounds again (the QP meets
/// them to its tolerance). No line search: the QP's input bounds already limit the step, and
/// from the warm start the Gauss-Newton iteration converged in the tests without one.
///
/// Memory, allocated once in `new` (n = 2M + K variables, m = 7M + 1 + K(M + 1) constraints, K = 0
/// without separation):
/// - the input sequences ū and the plan (2 · M pairs), the nominal path (M + 1 states) and the
///   predicted target (M + 1);
/// - the sensitivities S_l (4 · n · M f64), the gradients g_r, g_w (2 · n · M) and g_h (n),
///   the residuals and the speed bounds (4M); the separation rows' gradients and values
///   (KM(2M + 1));
/// - P (n(n+1)/2 values), A (6M + 5M(M+1)/2 values), q (n), b (m), the scaling (n);
/// - the clarabel solver: its copy of the data, the KKT system and its LDLᵀ factors, the iterates;
/// - the fast path: P_uu, −P_uu⁻¹ and P_uu's Cholesky factor (3 · (2M)² f64), its candidate and
///   residuals (it reads the same P and A as clarabel is updated from).
///
/// [`Nmpc::solve`] itself does not allocate.
pub struct Nmpc {
    params: NmpcParams,
    /// Whether `buf.plan` holds a warm start.
    warm: bool,
    buf: Buffers,
    solver: DefaultSolver<f64>,
    /// The exact closed-form path tried before clarabel on every QP, and whether it is on.
    fast: Option<FastPath>,
    fast_on: bool,
    /// How the last QP was solved.
    last: Qp,
}

/// How one QP of a release was solved.
#[derive(Clone, Copy, Debug, Default)]
struct Qp {
    /// By the fast path (else by clarabel).
    fast: bool,
    /// Every QP of the release so far took the fast path.
    all_fast: bool,
    /// The largest separation slack of its solution, m.
    slack: f64,
}

/// The buffers of one [`Nmpc`], allocated in [`Nmpc::new`].
struct Buffers {
    /// ū, the inputs [ω, a] being linearised about (M).
    u_bar: Vec<[f64; 2]>,
    /// The inputs of the last release (M), shifted into ū at the next one.
    plan: Vec<[f64; 2]>,
    /// p̄_0 … p̄_M.
    p_bar: Vec<[f64; 4]>,
    /// The predicted target [x, y, ẋ, ẏ] at l = 0..M.
    target_path: Vec<[f64; 4]>,
    /// S_l for l = 1..M, row-major 4 × n blocks.
    sens: Vec<f64>,
    /// g_r,l = ∂r_l/∂z and g_w,l = ∂(φ̇_l − φ_Di,l)/∂z, l = 1..M, n each.
    g_r: Vec<f64>,
    g_w: Vec<f64>,
    /// r̄_l and the residual φ̇̄_l − φ_Di,l, l = 1..M.
    r: Vec<f64>,
    e_w: Vec<f64>,
    /// The speed bounds v_lo,l and v_hi,l, l = 1..M.
    v_lo: Vec<f64>,
    v_hi: Vec<f64>,
    /// The escape-circle clearance h̄_M and its gradient g_h = ∂h_M/∂z (n).
    h: f64,
    g_h: Vec<f64>,
    /// The UAVs to keep d_min from at this release, and the separation slots K.
    near: Near,
    slots: usize,
    /// Per separation row (k, i): its gradient n_l·S_l (2M) and its value n_l·(p̄_l − q_l) −
    /// d_min (1 for an unused slot).
    sep_g: Vec<f64>,
    sep_h: Vec<f64>,
    /// D, the scaling of each variable (1 for the slacks, in metres).
    scale: Vec<f64>,
    /// P and A in their fixed patterns (each QP rewrites their values), q and b, all scaled:
    /// what clarabel is updated with and what the fast path reads.
    p: CscMatrix<f64>,
    a: CscMatrix<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
}

impl Nmpc {
    /// Validates the parameters, allocates everything and builds the clarabel solver.
    pub fn new(params: NmpcParams) -> Result<Nmpc, NmpcError> {
        validate(&params)?;
        let slots = if params.d_min > 0.0 { MAX_NEAR } else { 0 };
        let (a_colptr, a_rowval) = a_pattern(params.horizon, slots);
        let (p_colptr, p_rowval) = p_pattern(2 * params.horizon, slots);
        let settings = crate::lmpc::qp_settings().map_err(NmpcError::Solver)?;
        let mut buf = Buffers::new(&params, (p_colptr, p_rowval), (a_colptr, a_rowval), slots);
        // Set up on the orbit (the values only have to make a valid QP: equilibration is off).
        let orbit = orbit_input(&params);
        buf.project(&params, orbit.p[3]);
        if !buf.build_qp(&params, &orbit) {
            return Err(NmpcError::Solver(
                "the QP at the orbit is not finite".to_owned(),
            ));
        }
        let (solver, fast) = build_solver(&buf, settings)?;
        Ok(Nmpc {
            params,
            warm: false,
            buf,
            solver,
            fast,
            fast_on: true,
            last: Qp::default(),
        })
    }

    /// Turns the fast path on (the default) or off. On, each QP is first tried in closed form
    /// (the LMPC's exact fast path, docs/ARCHITECTURE.md §4.3, with P refactored per QP) and
    /// given to clarabel only if the KKT test refuses it; off, clarabel solves every QP.
    pub fn set_fast_path(&mut self, on: bool) {
        self.fast_on = on;
    }

    /// Why the fast path gave the last QP to clarabel; `None` if it took it, or was off.
    pub fn fast_refusal(&self) -> Option<Refusal> {
        self.fast
            .as_ref()
            .filter(|_| self.fast_on)
            .and_then(|f| f.refused)
    }

    /// The parameters the NMPC was built with.
    pub fn params(&self) -> &NmpcParams {
        &self.params
    }

    /// Takes `other`'s plan as this solver's warm start, so that a controller switching between
    /// two solvers of one UAV (with and without separation rows) keeps one plan.
    pub fn adopt_plan(&mut self, other: &Nmpc) {
        if self.buf.plan.len() == other.buf.plan.len() {
            self.buf.plan.copy_from_slice(&other.buf.plan);
            self.warm = other.warm;
        }
    }

    /// Forgets the warm start: the next release starts from u_D = (φ_D, 0) over the horizon.
    pub fn reset(&mut self) {
        self.warm = false;
    }

    /// The input sequence [ω, a] of the last release (the fallback repeated after a fallback).
    pub fn horizon_inputs(&self) -> &[[f64; 2]] {
        &self.buf.plan
    }

    /// One release: SQP from the shifted previous solution, updating the solver in place.
    ///
    /// Never fails and never panics. The status means:
    /// - `Solved` / `AlmostSolved`: the SQP's command. In RTI mode, the QP's status; in full mode,
    ///   the last QP's status once ‖Δu‖∞ < [`STEP_TOL`], or `AlmostSolved` when a later QP
    ///   failed and the SQP stopped at the last good iterate.
    /// - `MaxIterations` (full mode): `max_iterations` QPs without converging; the command is
    ///   the last iterate, which is usable.
    /// - `MaxTime` (full mode): the budget ran out; the command is the last iterate, which is
    ///   usable. The budget is checked before each QP after the first (the first is always
    ///   solved, so it is never worse than RTI), so a release overruns it by at most one QP.
    /// - `Infeasible` or `NumericalError` from the first QP (a QP stopped at clarabel's own
    ///   limits is `NumericalError`): the fallback that holds the orbit (see
    ///   [`Nmpc::fallback_command`]).
    /// - `InvalidInput`: a non-finite input, or the UAV on the target; no QP, the fallback.
    pub fn solve(&mut self, input: &NmpcInput) -> NmpcOutput {
        self.solve_with(input, &Near::NONE)
    }

    /// [`Nmpc::solve`], keeping `d_min` from the UAVs in `near` (see [`Nmpc`]; without
    /// separation rows, `near` is ignored).
    pub fn solve_with(&mut self, input: &NmpcInput, near: &Near) -> NmpcOutput {
        let start = Instant::now();
        self.buf.near = *near;
        if !self.input_ok(input) {
            return self.fallback(input, SolveStatus::InvalidInput, 0, 0);
        }
        let p = &self.params;
        let phi_di = adaptive_phi_d(p.phi_d, p.gamma, input.d_lead, input.d_lag) + input.respace;
        self.warm_start();
        let (status, iterations, sqp) = match self.iterate(input, start) {
            Ok(done) => done,
            Err((status, iterations, sqp)) => {
                return self.fallback(input, status, iterations, sqp);
            }
        };
        self.buf.plan.copy_from_slice(&self.buf.u_bar);
        self.warm = true;
        let b = &self.params.bounds;
        NmpcOutput {
            u: [
                clip(self.buf.u_bar[0][0], -b.w_max, b.w_max),
                clip(self.buf.u_bar[0][1], -b.a_max, b.a_max),
            ],
            status,
            iterations,
            sqp_iterations: sqp,
            phi_di,
            slack: self.last.slack,
            fast: self.last.all_fast,
        }
    }

    /// Whether the input is finite and the UAV is off the target (so that its polar state is
    /// defined).
    fn input_ok(&self, input: &NmpcInput) -> bool {
        let t = &input.target;
        let finite = input.p.iter().all(|x| x.is_finite())
            && [
                t.x,
                t.y,
                t.vx,
                t.vy,
                t.ax,
                t.ay,
                input.d_lead,
                input.d_lag,
                input.respace,
            ]
            .iter()
            .all(|x| x.is_finite());
        finite && (input.p[0] - t.x).hypot(input.p[1] - t.y) > 0.0
    }

    /// Sets ū to the previous plan shifted by one, its last input repeated, or without a warm
    /// start to u_D = (φ_D, 0).
    fn warm_start(&mut self) {
        let m = self.params.horizon;
        if self.warm {
            for j in 0..m {
                self.buf.u_bar[j] = self.buf.plan[(j + 1).min(m - 1)];
            }
        } else {
            self.buf.u_bar.fill([self.params.phi_d, 0.0]);
        }
    }

    /// The SQP iterations of one release from ū, under the mode's limits and the budget counted
    /// from `start`. Returns (status, interior-point iterations, QPs) with ū the command's
    /// sequence, or the same with `Err` when the first QP failed and the release needs the
    /// fallback.
    fn iterate(
        &mut self,
        input: &NmpcInput,
        start: Instant,
    ) -> Result<(SolveStatus, u32, u32), (SolveStatus, u32, u32)> {
        let p = &self.params;
        let (max_sqp, full) = match p.mode {
            SqpMode::Rti => (1, false),
            SqpMode::Full { max_iterations } => (max_iterations, true),
        };
        let budget = std::time::Duration::from_nanos(p.budget_ns);
        self.last.all_fast = true;
        let mut iterations = 0;
        let mut sqp = 0;
        let status = loop {
            if sqp == max_sqp {
                break SolveStatus::MaxIterations;
            }
            if sqp >= 1 && start.elapsed() > budget {
                break SolveStatus::MaxTime;
            }
            let qp = self.solve_qp(input, &mut iterations);
            self.last.all_fast &= self.last.fast;
            sqp += 1;
            let step = match qp {
                Ok(step) => step,
                Err(status) if sqp == 1 => {
                    return Err((status, iterations, sqp));
                }
                Err(_) => break SolveStatus::AlmostSolved,
            };
            if !full {
                break self.last_qp_status();
            }
            if step < STEP_TOL {
                break self.last_qp_status();
            }
        };
        Ok((status, iterations, sqp))
    }

    fn last_qp_status(&self) -> SolveStatus {
        if self.last.fast {
            return SolveStatus::Solved;
        }
        match qp_status(self.solver.solution.status) {
            SolveStatus::AlmostSolved => SolveStatus::AlmostSolved,
            _ => SolveStatus::Solved,
        }
    }

    /// Projects ū, linearises, solves one QP and steps ū. Returns ‖Δu‖∞, or the QP's status if
    /// its solution is not usable (ū is then unchanged).
    fn solve_qp(&mut self, input: &NmpcInput, iterations: &mut u32) -> Result<f64, SolveStatus> {
        self.buf.project(&self.params, input.p[3]);
        let ok = self.buf.build_qp(&self.params, input);
        if !ok {
            return Err(SolveStatus::NumericalError);
        }
        let fast = self.try_fast();
        if !fast {
            self.solve_clarabel(iterations)?;
        }
        let x: &[f64] = match self.fast.as_ref() {
            Some(f) if fast => &f.x,
            _ => &self.solver.solution.x,
        };
        let m = self.params.horizon;
        self.last.slack = x[2 * m..].iter().fold(0.0, |a: f64, &v| a.max(v));
        let mut step: f64 = 0.0;
        for j in 0..m {
            let dw = x[j] * self.buf.scale[j];
            let da = x[m + j] * self.buf.scale[m + j];
            self.buf.u_bar[j][0] += dw;
            self.buf.u_bar[j][1] += da;
            step = step.max(dw.abs()).max(da.abs());
        }
        self.buf.project(&self.params, input.p[3]);
        Ok(step)
    }

    /// Tries the fast path on the QP just built: P refactored, then the KKT-checked active-set
    /// search. The solution, if it took the QP, is in the fast path's `x`.
    fn try_fast(&mut self) -> bool {
        let Some(fast) = self.fast.as_mut().filter(|_| self.fast_on) else {
            self.last.fast = false;
            return false;
        };
        let buf = &self.buf;
        self.last.fast = fast.refactor(&buf.p) && fast.solves(&buf.q, &buf.b, &buf.a);
        self.last.fast
    }

    /// Solves the QP just built with clarabel, updated in place; `Err` with its status if its
    /// solution is not usable.
    fn solve_clarabel(&mut self, iterations: &mut u32) -> Result<(), SolveStatus> {
        if self.solver.update_P(&self.buf.p.nzval).is_err()
            || self.solver.update_A(&self.buf.a.nzval).is_err()
            || self.solver.update_q(&self.buf.q).is_err()
            || self.solver.update_b(&self.buf.b).is_err()
        {
            return Err(SolveStatus::NumericalError);
        }
        self.solver.solve();
        let solution = &self.solver.solution;
        *iterations += solution.iterations;
        let status = qp_status(solution.status);
        if !status.is_usable() {
            return Err(status);
        }
        if !solution.x.iter().all(|x| x.is_finite()) {
            return Err(SolveStatus::NumericalError);
        }
        Ok(())
    }

    /// The fallback that holds the orbit, for a state `p` about a target at `target`:
    /// - heading ψ = φ + sgn(φ_D)(π/2 + atan(2 (r − R_D))), the tangent turned towards R_D;
    /// - ω = φ_D + (ψ − θ) (wrapped into (−π, π], gain 1/s) and a = (R_D |φ_D| − V) (gain 1/s),
    ///   both clipped to the bounds.
    ///
    /// With a non-finite state or the UAV on the target it is u_D = (φ_D, 0), clipped.
    pub fn fallback_command(params: &NmpcParams, p: [f64; 4], target: &TargetState) -> [f64; 2] {
        let b = &params.bounds;
        let (dx, dy) = (p[0] - target.x, p[1] - target.y);
        let r = dx.hypot(dy);
        let u = if p.iter().all(|x| x.is_finite()) && r.is_finite() && r > 0.0 {
            let phi = dy.atan2(dx);
            let sign = if params.phi_d < 0.0 { -1.0 } else { 1.0 };
            let psi = phi + sign * (FRAC_PI_2 + (2.0 * (r - params.r_d)).atan());
            [
                params.phi_d + wrap_pi(psi - p[2]),
                params.r_d * params.phi_d.abs() - p[3],
            ]
        } else {
            [params.phi_d, 0.0]
        };
        [clip(u[0], -b.w_max, b.w_max), clip(u[1], -b.a_max, b.a_max)]
    }

    fn fallback(
        &mut self,
        input: &NmpcInput,
        status: SolveStatus,
        iterations: u32,
        sqp_iterations: u32,
    ) -> NmpcOutput {
        let p = &self.params;
        let u = Nmpc::fallback_command(p, input.p, &input.target);
        self.buf.plan.fill(u);
        self.warm = true;
        let phi_di = adaptive_phi_d(p.phi_d, p.gamma, input.d_lead, input.d_lag) + input.respace;
        NmpcOutput {
            u,
            status,
            iterations,
            sqp_iterations,
            phi_di: if phi_di.is_finite() { phi_di } else { p.phi_d },
            slack: 0.0,
            fast: false,
        }
    }
}

impl Buffers {
    /// Every buffer of horizon M, with ū and the plan at u_D = (φ_D, 0), and the scaling D of
    /// each variable by its input bound; P and A in the given patterns (column pointers, row
    /// indices), their values 0.
    fn new(
        params: &NmpcParams,
        (p_colptr, p_rowval): (Vec<usize>, Vec<usize>),
        (a_colptr, a_rowval): (Vec<usize>, Vec<usize>),
        slots: usize,
    ) -> Buffers {
        let m = params.horizon;
        let n = 2 * m;
        let rows = ROWS_PER_STEP * m + 1 + slots * (m + 1);
        let (p_nnz, a_nnz) = (p_rowval.len(), a_rowval.len());
        let bounds = &params.bounds;
        let scale: Vec<f64> = (0..n + slots)
            .map(|k| match k {
                k if k < m => bounds.w_max,
                k if k < n => bounds.a_max,
                _ => 1.0,
            })
            .collect();
        Buffers {
            u_bar: vec![[params.phi_d, 0.0]; m],
            plan: vec![[params.phi_d, 0.0]; m],
            p_bar: vec![[0.0; 4]; m + 1],
            target_path: vec![[0.0; 4]; m + 1],
            sens: vec![0.0; 4 * n * m],
            g_r: vec![0.0; n * m],
            g_w: vec![0.0; n * m],
            r: vec![0.0; m],
            e_w: vec![0.0; m],
            v_lo: vec![0.0; m],
            v_hi: vec![0.0; m],
            h: 0.0,
            g_h: vec![0.0; n],
            near: Near::NONE,
            slots,
            sep_g: vec![0.0; slots * m * n],
            sep_h: vec![1.0; slots * m],
            scale,
            p: CscMatrix::new(n + slots, n + slots, p_colptr, p_rowval, vec![0.0; p_nnz]),
            a: CscMatrix::new(rows, n + slots, a_colptr, a_rowval, vec![0.0; a_nnz]),
            q: vec![0.0; n + slots],
            b: vec![0.0; rows],
        }
    }

    /// Projects ū onto the bounds: |ω_j| ≤ w_max, and a_j clipped along the speed profile so that
    /// |a_j| ≤ a_max and V_{j+1} ∈ [v_lo, v_hi]. Also sets the speed bounds, [v_min, v_max]
    /// widened to what is reachable from V_0.
    fn project(&mut self, params: &NmpcParams, v0: f64) {
        let b = &params.bounds;
        let dt = params.dt;
        let mut v = v0;
        for (j, u) in self.u_bar.iter_mut().enumerate() {
            let reach = (j + 1) as f64 * dt * b.a_max;
            self.v_lo[j] = b.v_min.min(v0 + reach);
            self.v_hi[j] = b.v_max.max(v0 - reach);
            u[0] = clip(u[0], -b.w_max, b.w_max);
            let lo = (-b.a_max).max((self.v_lo[j] - v) / dt);
            let hi = b.a_max.min((self.v_hi[j] - v) / dt);
            u[1] = clip(u[1], lo, hi);
            v += dt * u[1];
        }
    }

    /// Rolls ū out from the input's state, linearises, and writes P, q, A and b (scaled).
    /// Returns false if any of them is not finite.
    fn build_qp(&mut self, params: &NmpcParams, input: &NmpcInput) -> bool {
        self.predict_target(params, &input.target);
        self.roll_out(params, input.p);
        self.residuals(params, input);
        self.escape_circle(params);
        self.separation(params);
        self.fill_p(params);
        self.fill_q(params);
        self.fill_a(params);
        self.fill_b(params);
        self.p.nzval.iter().all(|x| x.is_finite())
            && self.a.nzval.iter().all(|x| x.is_finite())
            && self.q.iter().all(|x| x.is_finite())
            && self.b.iter().all(|x| x.is_finite())
            && self.g_h.iter().all(|x| x.is_finite())
    }

    /// The separating half-planes of every slot and step (see [`Nmpc`]): the near UAV k at
    /// q_l, its relative position at the release turned by φ_D lδ about the predicted target,
    /// and the gradient of n_l·p_l along the nominal path.
    fn separation(&mut self, params: &NmpcParams) {
        let m = params.horizon;
        let n = 2 * m;
        let block = 4 * n;
        for k in 0..self.slots {
            let other = self.near.as_slice().get(k).copied();
            for i in 0..m {
                let row = k * m + i;
                let g = &mut self.sep_g[row * n..(row + 1) * n];
                let Some(o) = other else {
                    g.fill(0.0);
                    self.sep_h[row] = 1.0;
                    continue;
                };
                let l = i + 1;
                let tp = self.target_path[l];
                let q = predict_other(&o, [tp[0], tp[1]], l as f64 * params.dt);
                let p = self.p_bar[l];
                let (ex, ey) = (p[0] - q[0], p[1] - q[1]);
                let dist = ex.hypot(ey);
                // On top of each other: push outwards from the target.
                let nrm = if dist > 1e-9 {
                    [ex / dist, ey / dist]
                } else {
                    let (rx, ry) = (p[0] - tp[0], p[1] - tp[1]);
                    let r = rx.hypot(ry).max(1e-9);
                    [rx / r, ry / r]
                };
                self.sep_h[row] = nrm[0] * ex + nrm[1] * ey - params.d_min;
                let s_l = &self.sens[i * block..(i + 1) * block];
                for (col, gc) in g.iter_mut().enumerate() {
                    *gc = nrm[0] * s_l[col] + nrm[1] * s_l[n + col];
                }
            }
        }
    }

    /// The target's path at l = 0..M, at constant acceleration: p_o(t) = p + v t + ½ a t².
    fn predict_target(&mut self, params: &NmpcParams, t: &TargetState) {
        let dt = params.dt;
        for (l, o) in self.target_path.iter_mut().enumerate() {
            let tl = l as f64 * dt;
            *o = [
                t.x + tl * t.vx + 0.5 * tl * tl * t.ax,
                t.y + tl * t.vy + 0.5 * tl * tl * t.ay,
                t.vx + tl * t.ax,
                t.vy + tl * t.ay,
            ];
        }
    }

    /// The nominal path p̄_0 = `p0`, p̄_{l+1} = F(p̄_l, ū_l), and its sensitivities
    /// S_{l+1} = A_l S_l + B_l E_l, with S_0 = 0.
    fn roll_out(&mut self, params: &NmpcParams, p0: [f64; 4]) {
        let m = params.horizon;
        let n = 2 * m;
        let dt = params.dt;
        self.p_bar[0] = p0;
        self.sens.fill(0.0);
        let block = 4 * n;
        for l in 0..m {
            let (p, u) = (self.p_bar[l], self.u_bar[l]);
            self.p_bar[l + 1] = unicycle_step(p, u, dt);
            let (jx, jy) = unicycle_step_jacobian(p, u, dt);
            let (before, after) = self.sens.split_at_mut(l * block);
            let next = &mut after[..block];
            if l > 0 {
                let prev = &before[(l - 1) * block..];
                for k in 0..n {
                    let (sx, sy, st, sv) = (prev[k], prev[n + k], prev[2 * n + k], prev[3 * n + k]);
                    next[k] = sx + jx[0] * st + jx[1] * sv;
                    next[n + k] = sy + jy[0] * st + jy[1] * sv;
                    next[2 * n + k] = st;
                    next[3 * n + k] = sv;
                }
            }
            // B_l: the columns of ω_l and a_l.
            let (kw, ka) = (l, m + l);
            next[kw] += jx[2];
            next[ka] += jx[3];
            next[n + kw] += jy[2];
            next[n + ka] += jy[3];
            next[2 * n + kw] += dt;
            next[3 * n + ka] += dt;
        }
    }

    /// The residuals r̄_l and φ̇̄_l − φ_Di,l and their gradients g_r,l and g_w,l, l = 1..M, from
    /// the nominal path and the target's (see [`Nmpc`]).
    fn residuals(&mut self, params: &NmpcParams, input: &NmpcInput) {
        let m = params.horizon;
        let n = 2 * m;
        let dt = params.dt;
        let kappa = 2.0 * params.gamma / 3.0;
        let block = 4 * n;
        let o0 = self.target_path[0];
        let mut phi_prev = (input.p[1] - o0[1]).atan2(input.p[0] - o0[0]);
        let mut phi_rel = 0.0; // φ_l − φ_0, unwrapped.
        for i in 0..m {
            let l = i + 1;
            let [x, y, theta, v] = self.p_bar[l];
            let o = self.target_path[l];
            let (s, c) = theta.sin_cos();
            let (dx, dy) = (x - o[0], y - o[1]);
            let (dvx, dvy) = (v * c - o[2], v * s - o[3]);
            let rho = dx * dx + dy * dy;
            let r = rho.sqrt();
            let num = dx * dvy - dy * dvx;
            let phidot = num / rho;
            let phi = dy.atan2(dx);
            phi_rel += wrap_pi(phi - phi_prev);
            phi_prev = phi;
            let phi_di = params.phi_d
                + input.respace
                + params.gamma / 3.0
                    * (input.d_lead - input.d_lag + 2.0 * l as f64 * dt * params.phi_d
                        - 2.0 * phi_rel);
            self.r[i] = r;
            self.e_w[i] = phidot - phi_di;
            // ∂r, ∂φ and ∂φ̇ with respect to p_l = [x, y, θ, V].
            let grad_r = [dx / r, dy / r, 0.0, 0.0];
            let grad_phi = [-dy / rho, dx / rho];
            let grad_phidot = [
                dvy / rho - 2.0 * num * dx / (rho * rho),
                -dvx / rho - 2.0 * num * dy / (rho * rho),
                v * (dx * c + dy * s) / rho,
                (dx * s - dy * c) / rho,
            ];
            let grad_w = [
                grad_phidot[0] + kappa * grad_phi[0],
                grad_phidot[1] + kappa * grad_phi[1],
                grad_phidot[2],
                grad_phidot[3],
            ];
            let s_l = &self.sens[i * block..(i + 1) * block];
            for k in 0..n {
                let col = [s_l[k], s_l[n + k], s_l[2 * n + k], s_l[3 * n + k]];
                self.g_r[i * n + k] = dot4(&grad_r, &col);
                self.g_w[i * n + k] = dot4(&grad_w, &col);
            }
        }
    }

    /// The escape circle at l = M: h = ‖d + ρ ν‖ − ρ, with d = p_M − o_M, ρ = V_M/w_max and ν
    /// the unit normal of the heading on the side away from the target, and its gradient g_h.
    fn escape_circle(&mut self, params: &NmpcParams) {
        let m = params.horizon;
        let n = 2 * m;
        let bounds = &params.bounds;
        let block = 4 * n;
        let [x, y, theta, v] = self.p_bar[m];
        let o = self.target_path[m];
        let (s, c) = theta.sin_cos();
        let (dx, dy) = (x - o[0], y - o[1]);
        // σ = +1 when the target is on the left of the heading: turn right.
        let sigma = if s * dx - c * dy > 0.0 { 1.0 } else { -1.0 };
        let nu = [sigma * s, -sigma * c];
        let rho = v / bounds.w_max;
        let (cx, cy) = (dx + rho * nu[0], dy + rho * nu[1]);
        let norm = cx.hypot(cy);
        self.h = norm - rho;
        let grad_h = [
            cx / norm,
            cy / norm,
            rho * sigma * (cx * c + cy * s) / norm,
            ((cx * nu[0] + cy * nu[1]) / norm - 1.0) / bounds.w_max,
        ];
        let s_m = &self.sens[(m - 1) * block..m * block];
        for k in 0..n {
            let col = [s_m[k], s_m[n + k], s_m[2 * n + k], s_m[3 * n + k]];
            self.g_h[k] = dot4(&grad_h, &col);
        }
    }

    /// P = 2 (Σ α g_rᵀ g_r + β g_wᵀ g_w + μ I), upper triangle by columns, scaled by D.
    fn fill_p(&mut self, params: &NmpcParams) {
        let m = params.horizon;
        let n = 2 * m;
        let mut idx = 0;
        for k in 0..n {
            for j in 0..=k {
                let mut h = if j == k { params.mu } else { 0.0 };
                for i in 0..m {
                    let (gr, gw) = (&self.g_r[i * n..], &self.g_w[i * n..]);
                    h += params.alpha * gr[j] * gr[k] + params.beta * gw[j] * gw[k];
                }
                self.p.nzval[idx] = 2.0 * h * self.scale[j] * self.scale[k];
                idx += 1;
            }
        }
    }

    /// q = 2 (Σ α (r_l − R_D) g_rᵀ + β e_w,l g_wᵀ + μ (ū − u_D)), scaled by D.
    fn fill_q(&mut self, params: &NmpcParams) {
        let m = params.horizon;
        let n = 2 * m;
        for k in 0..n {
            let (j, d) = if k < m { (k, 0) } else { (k - m, 1) };
            let u_d = if d == 0 { params.phi_d } else { 0.0 };
            let mut g = params.mu * (self.u_bar[j][d] - u_d);
            for i in 0..m {
                g += params.alpha * (self.r[i] - params.r_d) * self.g_r[i * n + k]
                    + params.beta * self.e_w[i] * self.g_w[i * n + k];
            }
            self.q[k] = 2.0 * g * self.scale[k];
        }
        self.q[n..].fill(SLACK_WEIGHT);
    }

    /// A, in the order of `a_pattern`, scaled by D.
    fn fill_a(&mut self, params: &NmpcParams) {
        let m = params.horizon;
        let n = 2 * m;
        let dt = params.dt;
        let mut idx = 0;
        for j in 0..m {
            let d = self.scale[j];
            self.a.nzval[idx] = d;
            self.a.nzval[idx + 1] = -d;
            idx += 2;
            for i in j..m {
                self.a.nzval[idx] = -self.g_r[i * n + j] * d;
                idx += 1;
            }
            self.a.nzval[idx] = -self.g_h[j] * d;
            idx += 1;
            idx = self.fill_a_separation(j, j, d, idx);
        }
        for j in 0..m {
            let k = m + j;
            let d = self.scale[k];
            self.a.nzval[idx] = d;
            self.a.nzval[idx + 1] = -d;
            idx += 2;
            for _ in j..m {
                self.a.nzval[idx] = dt * d;
                idx += 1;
            }
            for _ in j..m {
                self.a.nzval[idx] = -dt * d;
                idx += 1;
            }
            for i in j..m {
                self.a.nzval[idx] = -self.g_r[i * n + k] * d;
                idx += 1;
            }
            self.a.nzval[idx] = -self.g_h[k] * d;
            idx += 1;
            idx = self.fill_a_separation(k, j, d, idx);
        }
        // The slack columns: −σ_k in each of slot k's rows.
        self.a.nzval[idx..].fill(-1.0);
    }

    /// The separation entries of input column `col` (scale `d`), which reaches steps
    /// `first..M`, from `idx` in A's values; returns the index after them.
    fn fill_a_separation(&mut self, col: usize, first: usize, d: f64, mut idx: usize) -> usize {
        let m = self.r.len();
        let n = 2 * m;
        for k in 0..self.slots {
            for i in first..m {
                self.a.nzval[idx] = -self.sep_g[(k * m + i) * n + col] * d;
                idx += 1;
            }
        }
        idx
    }

    /// b, in the row order of [`Nmpc`]: the input bounds, the speed bounds, the safety rows and
    /// the escape circle, each with the safety margin.
    fn fill_b(&mut self, params: &NmpcParams) {
        let m = params.horizon;
        let bounds = &params.bounds;
        for j in 0..m {
            let [w, a] = self.u_bar[j];
            let v = self.p_bar[j + 1][3];
            self.b[j] = bounds.w_max - w;
            self.b[m + j] = bounds.w_max + w;
            self.b[2 * m + j] = bounds.a_max - a;
            self.b[3 * m + j] = bounds.a_max + a;
            self.b[4 * m + j] = self.v_hi[j] - v;
            self.b[5 * m + j] = v - self.v_lo[j];
            self.b[6 * m + j] = self.r[j] - (params.r_safe + SAFETY_MARGIN);
        }
        self.b[7 * m] = self.h - (params.r_safe + SAFETY_MARGIN);
        let sep = 7 * m + 1;
        self.b[sep..sep + self.sep_h.len()].copy_from_slice(&self.sep_h);
        self.b[sep + self.sep_h.len()..].fill(0.0);
    }
}

/// A UAV on the orbit, heading along it at the orbit's speed, about a target at rest at the
/// origin, with even gaps: the state [`Nmpc::new`] sets the solver up with.
fn orbit_input(params: &NmpcParams) -> NmpcInput {
    NmpcInput {
        p: [
            params.r_d,
            0.0,
            FRAC_PI_2 * params.phi_d.signum(),
            params.r_d * params.phi_d.abs(),
        ],
        target: TargetState::default(),
        d_lead: 1.0,
        d_lag: 1.0,
        respace: 0.0,
    }
}

/// The clarabel solver for the QP in `buf`, and its fast path.
fn build_solver(
    buf: &Buffers,
    settings: DefaultSettings<f64>,
) -> Result<(DefaultSolver<f64>, Option<FastPath>), NmpcError> {
    let rows = buf.b.len();
    let cones = [SupportedConeT::NonnegativeConeT(rows)];
    let inputs = buf.q.len() - buf.slots;
    let fast = FastPath::new(&buf.p, inputs, rows, settings.tol_feas);
    let solver = DefaultSolver::new(&buf.p, &buf.q, &buf.a, &buf.b, &cones, settings)
        .map_err(|e| NmpcError::Solver(e.to_string()))?;
    if !solver.is_data_update_allowed() {
        return Err(NmpcError::Solver(
            "the solver does not accept in-place updates".to_owned(),
        ));
    }
    Ok((solver, fast))
}

fn dot4(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
}

/// The pattern of P: the whole upper triangle of n × n, by columns, then `slots` empty columns
/// (the slacks' cost is linear).
fn p_pattern(n: usize, slots: usize) -> (Vec<usize>, Vec<usize>) {
    let mut colptr = Vec::with_capacity(n + slots + 1);
    let mut rowval = Vec::with_capacity(n * (n + 1) / 2);
    colptr.push(0);
    for k in 0..n {
        rowval.extend(0..=k);
        colptr.push(rowval.len());
    }
    colptr.extend(std::iter::repeat_n(rowval.len(), slots));
    (colptr, rowval)
}

/// Rows of A per horizon step; A has `ROWS_PER_STEP · M + 1` rows (see [`Nmpc`]).
const ROWS_PER_STEP: usize = 7;

/// The pattern of A (7M + 1 + K(M + 1) rows, see [`Nmpc`]), by columns with rows ascending:
/// - ω_j: rows j, M + j, then 6M + i for i = j..M (the safety rows it reaches), then 7M, then
///   7M + 1 + kM + i for each slot k and i = j..M;
/// - a_j: rows 2M + j, 3M + j, then 4M + i, 5M + i and 6M + i for i = j..M, then 7M, then the
///   separation rows as for ω_j;
/// - σ_k: 7M + 1 + kM + i for i = 0..M, then 7M + 1 + KM + k (σ_k ≥ 0).
fn a_pattern(m: usize, slots: usize) -> (Vec<usize>, Vec<usize>) {
    let mut colptr = Vec::with_capacity(2 * m + slots + 1);
    let mut rowval = Vec::with_capacity(6 * m + 5 * m * (m + 1) / 2 + slots * (m * (m + 2) + 1));
    let separation = |j: usize, rowval: &mut Vec<usize>| {
        for k in 0..slots {
            rowval.extend((j..m).map(|i| 7 * m + 1 + k * m + i));
        }
    };
    colptr.push(0);
    for j in 0..m {
        rowval.extend([j, m + j]);
        rowval.extend((j..m).map(|i| 6 * m + i));
        rowval.push(7 * m);
        separation(j, &mut rowval);
        colptr.push(rowval.len());
    }
    for j in 0..m {
        rowval.extend([2 * m + j, 3 * m + j]);
        rowval.extend((j..m).map(|i| 4 * m + i));
        rowval.extend((j..m).map(|i| 5 * m + i));
        rowval.extend((j..m).map(|i| 6 * m + i));
        rowval.push(7 * m);
        separation(j, &mut rowval);
        colptr.push(rowval.len());
    }
    for k in 0..slots {
        rowval.extend((0..m).map(|i| 7 * m + 1 + k * m + i));
        rowval.push(7 * m + 1 + slots * m + k);
        colptr.push(rowval.len());
    }
    (colptr, rowval)
}

/// Wraps an angle into (−π, π].
fn wrap_pi(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI {
        w + TAU
    } else {
        w
    }
}

/// Clips `x` into [lo, hi] (lo wins if they cross); a NaN becomes the point of the range nearest
/// 0.
fn clip(x: f64, lo: f64, hi: f64) -> f64 {
    let x = if x.is_nan() { 0.0 } else { x };
    x.min(hi).max(lo)
}

/// Checks the parameters in a fixed order; the first that fails is the error.
fn validate(p: &NmpcParams) -> Result<(), NmpcError> {
    if !(1..=MAX_HORIZON).contains(&p.horizon) {
        return Err(NmpcError::Horizon { value: p.horizon });
    }
    if p.mode == (SqpMode::Full { max_iterations: 0 }) {
        return Err(NmpcError::MaxIterations);
    }
    validate_weights(p)?;
    check("d_min", p.d_min, p.d_min >= 0.0, "finite and >= 0 (m)")?;
    validate_bounds(&p.bounds)?;
    validate_orbit(p)
}

/// `Ok` when `value` is finite and `ok`, else the error that names the parameter and what is
/// allowed.
fn check(name: &'static str, value: f64, ok: bool, allowed: &'static str) -> Result<(), NmpcError> {
    if value.is_finite() && ok {
        Ok(())
    } else {
        Err(NmpcError::Parameter {
            name,
            value,
            allowed,
        })
    }
}

/// The step and the cost's weights.
fn validate_weights(p: &NmpcParams) -> Result<(), NmpcError> {
    check("dt", p.dt, p.dt > 0.0, "finite and > 0 (s)")?;
    check("alpha", p.alpha, p.alpha >= 0.0, "finite and >= 0")?;
    check("beta", p.beta, p.beta >= 0.0, "finite and >= 0")?;
    check("mu", p.mu, p.mu >= 0.0, "finite and >= 0")?;
    check(
        "gamma",
        p.gamma,
        (0.0..=1.0).contains(&p.gamma),
        "in [0, 1]",
    )
}

/// The unicycle's bounds: a speed range, and input bounds > 0 (the variables are scaled by them).
fn validate_bounds(b: &UnicycleBounds) -> Result<(), NmpcError> {
    check(
        "bounds.v_min",
        b.v_min,
        b.v_min >= 0.0,
        "finite and >= 0 (m/s)",
    )?;
    check(
        "bounds.v_max",
        b.v_max,
        b.v_max > b.v_min,
        "finite and > bounds.v_min (m/s)",
    )?;
    check(
        "bounds.a_max",
        b.a_max,
        b.a_max > 0.0,
        "finite and > 0 (m/s²)",
    )?;
    check(
        "bounds.w_max",
        b.w_max,
        b.w_max > 0.0,
        "finite and > 0 (rad/s)",
    )
}

/// The orbit (R_D, φ_D) is allowed: outside r_safe, its turn rate and speed within the bounds.
fn validate_orbit(p: &NmpcParams) -> Result<(), NmpcError> {
    let b = &p.bounds;
    check("r_safe", p.r_safe, p.r_safe >= 0.0, "finite and >= 0 (m)")?;
    check(
        "r_d",
        p.r_d,
        p.r_d > p.r_safe,
        "finite and > r_safe (m), so that the orbit is allowed",
    )?;
    let orbit_speed = p.r_d * p.phi_d.abs();
    check(
        "phi_d",
        p.phi_d,
        p.phi_d.abs() < b.w_max && orbit_speed >= b.v_min && orbit_speed <= b.v_max,
        "finite with |phi_d| < bounds.w_max and r_d·|phi_d| in [bounds.v_min, bounds.v_max] \
         (rad/s), so that the orbit is allowed",
    )
}

/// Where the near UAV `o` is `t` s after the release, about the target's predicted position
/// `tp`: its radius and angle about the target carried on at its own current ṙ and φ̇. A
/// neighbour moving across the circle (on its way to the formation, or round another) is where
/// its own motion takes it, not where the formation's φ_D would. On a unicycle collision course
/// (tests/tests/separation.rs) the φ_D prediction let the pair come to 0.788 m of d_min = 0.8 m;
/// this one keeps 0.808 m.
fn predict_other(o: &Other, tp: [f64; 2], t: f64) -> [f64; 2] {
    let p = &o.polar;
    let r = (p.r + p.rdot * t).max(0.0);
    let (s, c) = (p.phi + p.phidot * t).sin_cos();
    [tp[0] + r * c, tp[1] + r * s]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{polar, Ring};

    const N: usize = 3;
    /// The plant's step (s) and the ticks per release.
    const H: f64 = 0.01;
    const TICKS_PER_RELEASE: usize = 10;

    /// What one simulated flight records, every 10 ms.
    struct Flight {
        /// (r, φ̇, Δlead) per UAV and tick.
        samples: Vec<[(f64, f64, f64); N]>,
        /// The smallest distance to the target over the run.
        min_r: f64,
        /// Statuses that were not `Solved`.
        not_solved: usize,
        /// RTI solve times (µs), the first `rti_samples` releases of UAV 0.
        rti_us: Vec<f64>,
        /// Full-SQP solve times (µs) and SQP iterations, on the same inputs as UAV 0.
        full_us: Vec<f64>,
        full_sqp: Vec<u32>,
        full_status: Vec<SolveStatus>,
    }

    fn target_circle(t: f64) -> TargetState {
        let (radius, w) = (1.0, 0.02);
        let (s, c) = (w * t).sin_cos();
        TargetState {
            x: radius * c,
            y: radius * s,
            vx: -radius * w * s,
            vy: radius * w * c,
            ax: -radius * w * w * c,
            ay: -radius * w * w * s,
        }
    }

    fn assert_in_bounds(params: &NmpcParams, out: &NmpcOutput) {
        let b = &params.bounds;
        assert!(
            out.u.iter().all(|u| u.is_finite())
                && out.u[0].abs() <= b.w_max
                && out.u[1].abs() <= b.a_max,
            "{out:?}"
        );
    }

    /// The paper's Sec. VI case: 3 unicycles from the paper's positions, speed 0.2 m/s, heading 0,
    /// the plant integrated at 100 Hz with V clamped, the NMPCs released every 0.1 s.
    fn fly(params: NmpcParams, seconds: f64, target: impl Fn(f64) -> TargetState) -> Flight {
        let start = [(1.8, 0.18), (-1.4, 2.1), (-0.93, -1.613)];
        let mut state: [[f64; 4]; N] = std::array::from_fn(|i| [start[i].0, start[i].1, 0.0, 0.2]);
        let mut nmpcs: Vec<Nmpc> = (0..N).map(|_| Nmpc::new(params).expect("valid")).collect();
        let full_params = NmpcParams {
            mode: SqpMode::Full { max_iterations: 20 },
            budget_ns: 20_000_000,
            ..params
        };
        let mut full = Nmpc::new(full_params).expect("valid");
        let mut ring = Ring::with_capacity(N);
        let mut held = [[0.0; 2]; N];
        let ticks = (seconds / H).round() as usize;
        let mut flight = Flight {
            samples: Vec::with_capacity(ticks + 1),
            min_r: f64::INFINITY,
            not_solved: 0,
            rti_us: Vec::new(),
            full_us: Vec::new(),
            full_sqp: Vec::new(),
            full_status: Vec::new(),
        };
        let b = params.bounds;
        for k in 0..=ticks {
            let t = k as f64 * H;
            let o = target(t);
            let polars: [_; N] = std::array::from_fn(|i| {
                let [x, y, theta, v] = state[i];
                polar(
                    x - o.x,
                    y - o.y,
                    v * theta.cos() - o.vx,
                    v * theta.sin() - o.vy,
                )
            });
            ring.rebuild(polars.iter().enumerate().map(|(i, p)| (i, p.phi)));
            if k % TICKS_PER_RELEASE == 0 {
                for i in 0..N {
                    let input = input_of(&ring, state[i], o, i);
                    let t0 = Instant::now();
                    let out = nmpcs[i].solve(&input);
                    let dt = t0.elapsed();
                    assert_in_bounds(&params, &out);
                    assert!(
                        out.status.is_usable(),
                        "t = {t:.2}, UAV {i}: {out:?}, state {:?}",
                        state[i]
                    );
                    flight.not_solved += usize::from(out.status != SolveStatus::Solved);
                    held[i] = out.u;
                    if i == 0 {
                        if flight.rti_us.len() < 1000 {
                            flight.rti_us.push(dt.as_secs_f64() * 1e6);
                        }
                        if flight.full_us.len() < 200 {
                            let t0 = Instant::now();
                            let f = full.solve(&input);
                            flight.full_us.push(t0.elapsed().as_secs_f64() * 1e6);
                            assert_in_bounds(&full_params, &f);
                            flight.full_sqp.push(f.sqp_iterations);
                            flight.full_status.push(f.status);
                        }
                    }
                }
            }
            flight.min_r = polars.iter().fold(flight.min_r, |m, p| m.min(p.r));
            flight.samples.push(std::array::from_fn(|i| {
                let d_lead = ring.neighbours(i).map_or(f64::NAN, |n| n.d_lead);
                (polars[i].r, polars[i].phidot, d_lead)
            }));
            if k == ticks {
                break;
            }
            for i in 0..N {
                let mut s = unicycle_step(state[i], held[i], H);
                s[3] = s[3].clamp(b.v_min, b.v_max);
                state[i] = s;
            }
        }
        flight
    }

    use crate::test_support::show;

    fn settle_time(ok: impl Iterator<Item = bool>) -> Option<f64> {
        crate::test_support::settle_time(ok, H)
    }

    fn percentiles(mut t: Vec<f64>) -> String {
        t.sort_unstable_by(f64::total_cmp);
        let at = |q: f64| t[((t.len() - 1) as f64 * q).round() as usize];
        format!(
            "p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs ({} solves)",
            at(0.5),
            at(0.99),
            t[t.len() - 1],
            t.len()
        )
    }

    #[test]
    fn step_is_rk4_and_its_jacobian_is_right() {
        let (p, u, h) = ([0.3, -1.2, 0.7, 0.3], [0.4, -0.3], 0.1);
        // Classical RK4 written out.
        let f = |s: [f64; 4]| [s[3] * s[2].cos(), s[3] * s[2].sin(), u[0], u[1]];
        let add = |a: [f64; 4], k: [f64; 4], c: f64| -> [f64; 4] {
            std::array::from_fn(|i| a[i] + c * k[i])
        };
        let k1 = f(p);
        let k2 = f(add(p, k1, h / 2.0));
        let k3 = f(add(p, k2, h / 2.0));
        let k4 = f(add(p, k3, h));
        let rk4: [f64; 4] =
            std::array::from_fn(|i| p[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
        let simpson = unicycle_step(p, u, h);
        for i in 0..4 {
            assert!((rk4[i] - simpson[i]).abs() < 1e-15, "{rk4:?} {simpson:?}");
        }
        // Central differences of the Jacobian.
        let (jx, jy) = unicycle_step_jacobian(p, u, h);
        let e = 1e-6;
        // Columns [θ, V, ω, a]: p[2], p[3], u[0], u[1].
        for col in 0..4 {
            let perturb = |d: f64| {
                let (mut p2, mut u2) = (p, u);
                if col < 2 {
                    p2[col + 2] += d;
                } else {
                    u2[col - 2] += d;
                }
                unicycle_step(p2, u2, h)
            };
            let (up, down) = (perturb(e), perturb(-e));
            assert!(
                ((up[0] - down[0]) / (2.0 * e) - jx[col]).abs() < 1e-8,
                "x, {col}"
            );
            assert!(
                ((up[1] - down[1]) / (2.0 * e) - jy[col]).abs() < 1e-8,
                "y, {col}"
            );
        }
    }

    #[test]
    fn qp_gradient_matches_the_nonlinear_cost() {
        // The Gauss-Newton gradient q/2 is the exact gradient of the nonlinear cost at ū.
        let params = NmpcParams {
            mu: 0.1,
            gamma: 0.7,
            ..NmpcParams::default()
        };
        let mut nmpc = Nmpc::new(params).expect("valid");
        let input = NmpcInput {
            p: [1.1, 0.4, 2.0, 0.3],
            target: TargetState {
                x: 0.1,
                y: -0.2,
                vx: 0.05,
                vy: -0.02,
                ax: 0.01,
                ay: 0.02,
            },
            d_lead: 2.5,
            d_lag: 1.7,
            respace: 0.0,
        };
        let m = params.horizon;
        for j in 0..m {
            nmpc.buf.u_bar[j] = [0.1 * j as f64 - 0.2, 0.05 - 0.02 * j as f64];
        }
        nmpc.buf.project(&params, input.p[3]);
        let base = nmpc.buf.u_bar.clone();
        let cost = |nmpc: &mut Nmpc, u: &[[f64; 2]]| {
            nmpc.buf.u_bar.copy_from_slice(u);
            assert!(nmpc.buf.build_qp(&params, &input));
            let mut c = 0.0;
            for ((r, e_w), u) in nmpc.buf.r.iter().zip(&nmpc.buf.e_w).zip(u) {
                c += params.alpha * (r - params.r_d).powi(2) + params.beta * e_w.powi(2);
                c += params.mu * ((u[0] - params.phi_d).powi(2) + u[1].powi(2));
            }
            c
        };
        cost(&mut nmpc, &base);
        let q: Vec<f64> = nmpc.buf.q.clone();
        let e = 1e-6;
        for (k, q) in q.iter().enumerate() {
            let (j, d) = (k % m, k / m);
            let (mut up, mut down) = (base.clone(), base.clone());
            up[j][d] += e;
            down[j][d] -= e;
            let numeric = (cost(&mut nmpc, &up) - cost(&mut nmpc, &down)) / (2.0 * e);
            let analytic = q / nmpc.buf.scale[k];
            assert!(
                (numeric - analytic).abs() < 1e-6 * (1.0 + numeric.abs()),
                "k = {k}: numeric {numeric}, analytic {analytic}"
            );
        }
    }

    #[test]
    fn paper_scenario_converges() {
        let params = NmpcParams::default();
        let flight = fly(params, 240.0, |_| TargetState::default());
        let gap = TAU / N as f64;
        let last = flight.samples[flight.samples.len() - 1];
        let (mut worst_r, mut worst_w, mut worst_g) = (0.0_f64, 0.0_f64, 0.0_f64);
        for i in 0..N {
            let s = &flight.samples;
            let settle_r = settle_time(s.iter().map(|h| (h[i].0 - params.r_d).abs() < 0.05));
            let settle_w = settle_time(s.iter().map(|h| (h[i].1 - params.phi_d).abs() < 0.01));
            let settle_g = settle_time(s.iter().map(|h| (h[i].2 - gap).abs() < 0.05));
            let (er, ew, eg) = (
                last[i].0 - params.r_d,
                last[i].1 - params.phi_d,
                last[i].2 - gap,
            );
            eprintln!(
                "UAV {i}: settle r {}, φ̇ {}, lead gap {}; \
                 final errors r {er:+.2e} m, φ̇ {ew:+.2e} rad/s, lead gap {eg:+.2e} rad",
                show(settle_r),
                show(settle_w),
                show(settle_g),
            );
            assert!(settle_r.is_some_and(|t| t <= 25.0), "UAV {i} radius");
            assert!(settle_w.is_some_and(|t| t <= 30.0), "UAV {i} φ̇");
            assert!(settle_g.is_some_and(|t| t <= 45.0), "UAV {i} gap");
            worst_r = worst_r.max(er.abs());
            worst_w = worst_w.max(ew.abs());
            worst_g = worst_g.max(eg.abs());
        }
        eprintln!(
            "min r {:.3} m; {} releases not Solved",
            flight.min_r, flight.not_solved
        );
        assert!(worst_r <= 1e-3 && worst_w <= 1e-3 && worst_g <= 1e-3);

        eprintln!("RTI solve time: {}", percentiles(flight.rti_us));
        let sqp = &flight.full_sqp;
        eprintln!(
            "full SQP solve time: {}; SQP iterations mean {:.2}, max {}; statuses not Solved {}",
            percentiles(flight.full_us),
            sqp.iter().map(|&s| f64::from(s)).sum::<f64>() / sqp.len() as f64,
            sqp.iter().max().expect("solves"),
            flight
                .full_status
                .iter()
                .filter(|s| **s != SolveStatus::Solved)
                .count()
        );
    }

    /// The release input of UAV `i` at state `p`, its gaps from `ring`.
    fn input_of(ring: &Ring, p: [f64; 4], target: TargetState, i: usize) -> NmpcInput {
        let nb = ring.neighbours(i).expect("all live");
        NmpcInput {
            p,
            target,
            d_lead: nb.d_lead,
            d_lag: nb.d_lag,
            respace: 0.0,
        }
    }

    /// Flies the paper's case with the agents' NMPC (fast path on) and, on the same inputs,
    /// a twin with clarabel alone: (releases the fast path took, releases, largest |Δu| between
    /// the two).
    fn fly_against_clarabel(params: NmpcParams, seconds: f64) -> (usize, usize, f64) {
        let start = [(1.8, 0.18), (-1.4, 2.1), (-0.93, -1.613)];
        let mut state: [[f64; 4]; N] = std::array::from_fn(|i| [start[i].0, start[i].1, 0.0, 0.2]);
        let mut fast: Vec<Nmpc> = (0..N).map(|_| Nmpc::new(params).expect("valid")).collect();
        let mut slow: Vec<Nmpc> = (0..N).map(|_| Nmpc::new(params).expect("valid")).collect();
        slow.iter_mut().for_each(|s| s.set_fast_path(false));
        let mut ring = Ring::with_capacity(N);
        let (mut held, mut taken, mut releases, mut worst) = ([[0.0; 2]; N], 0, 0, 0.0_f64);
        let b = params.bounds;
        for k in 0..(seconds / H).round() as usize {
            let o = target_circle(k as f64 * H);
            let phis: [f64; N] =
                std::array::from_fn(|i| (state[i][1] - o.y).atan2(state[i][0] - o.x));
            ring.rebuild(phis.iter().copied().enumerate());
            for i in (0..N).filter(|_| k % TICKS_PER_RELEASE == 0) {
                let input = input_of(&ring, state[i], o, i);
                let (a, c) = (fast[i].solve(&input), slow[i].solve(&input));
                assert!(a.status.is_usable() && c.status.is_usable(), "{a:?} {c:?}");
                assert!(!c.fast, "the twin has no fast path");
                assert_eq!(a.fast, fast[i].fast_refusal().is_none(), "{a:?}");
                taken += usize::from(a.fast);
                releases += 1;
                worst = worst.max((a.u[0] - c.u[0]).abs().max((a.u[1] - c.u[1]).abs()));
                held[i] = a.u;
            }
            for i in 0..N {
                let mut s = unicycle_step(state[i], held[i], H);
                s[3] = s[3].clamp(b.v_min, b.v_max);
                state[i] = s;
            }
        }
        (taken, releases, worst)
    }

    #[test]
    fn the_fast_path_takes_the_rti_qps_and_matches_clarabel() {
        // The paper's weights, and μ = 1, whose UAVs ride the safety rows and the bounds, about
        // a target that moves: the QP's P changes with every release, and is refactored.
        for mu in [NmpcParams::default().mu, 1.0] {
            let params = NmpcParams {
                mu,
                ..NmpcParams::default()
            };
            let (taken, releases, worst) = fly_against_clarabel(params, 60.0);
            eprintln!(
                "μ = {mu}: fast path {taken} of {releases} releases; largest |Δu| {worst:.1e}"
            );
            assert!(taken * 10 >= releases * 9, "{taken} of {releases}");
            // clarabel's interior-point iterate stops within its tolerance of the exact optimum.
            assert!(worst < 1e-3, "{worst}");
        }
    }

    #[test]
    fn paper_mu_keeps_the_safety_distance() {
        let params = NmpcParams {
            mu: 1.0,
            ..NmpcParams::default()
        };
        let flight = fly(params, 240.0, |_| TargetState::default());
        eprintln!(
            "μ = 1: min distance to the target {:.6} m; {} releases not Solved",
            flight.min_r, flight.not_solved
        );
        assert!(flight.min_r >= params.r_safe);
    }

    #[test]
    fn moving_target_is_encircled() {
        let params = NmpcParams::default();
        let flight = fly(params, 240.0, target_circle);
        let gap = TAU / N as f64;
        let from = (120.0 / H).round() as usize;
        let (mut er, mut eg) = (0.0_f64, 0.0_f64);
        for h in &flight.samples[from..] {
            for s in h {
                er = er.max((s.0 - params.r_d).abs());
                eg = eg.max((s.2 - gap).abs());
            }
        }
        eprintln!(
            "moving target, 120–240 s: max |r − R_D| {er:.2e} m, max |gap − 2π/3| {eg:.2e} rad"
        );
        // Measured: 2.45e-3 m and 1.16e-3 rad.
        assert!(er < 5e-3 && eg < 3e-3, "{er} {eg}");
    }

    #[test]
    fn full_sqp_converges_and_respects_the_budget() {
        let params = NmpcParams {
            mode: SqpMode::Full { max_iterations: 50 },
            budget_ns: 1_000_000_000,
            ..NmpcParams::default()
        };
        let input = NmpcInput {
            p: [1.8, 0.18, 0.0, 0.2],
            target: TargetState::default(),
            d_lead: 2.0,
            d_lag: 2.2,
            respace: 0.0,
        };
        let mut nmpc = Nmpc::new(params).expect("valid");
        let out = nmpc.solve(&input);
        eprintln!("full SQP from a cold start: {out:?}");
        assert!(out.sqp_iterations > 1, "{out:?}");
        assert!(out.status.is_usable(), "{out:?}");
        assert_in_bounds(&params, &out);
        // The converged plan meets the bounds.
        let b = params.bounds;
        assert!(nmpc
            .horizon_inputs()
            .iter()
            .all(|u| u[0].abs() <= b.w_max && u[1].abs() <= b.a_max));

        // A budget of 1 ns: one QP, then out of time, with a usable command.
        let tiny = NmpcParams {
            budget_ns: 1,
            ..params
        };
        let mut nmpc = Nmpc::new(tiny).expect("valid");
        let out = nmpc.solve(&input);
        assert_eq!(out.status, SolveStatus::MaxTime, "{out:?}");
        assert_eq!(out.sqp_iterations, 1);
        assert_in_bounds(&tiny, &out);
        // It is the RTI's command.
        let mut rti = Nmpc::new(NmpcParams::default()).expect("valid");
        let r = rti.solve(&input);
        assert!((r.u[0] - out.u[0]).abs() < 1e-9 && (r.u[1] - out.u[1]).abs() < 1e-9);
    }

    #[test]
    fn bad_input_and_bad_params() {
        let params = NmpcParams::default();
        let mut nmpc = Nmpc::new(params).expect("valid");
        let good = NmpcInput {
            p: [1.0, 0.5, 0.3, 0.2],
            target: TargetState::default(),
            d_lead: 2.0,
            d_lag: 2.0,
            respace: 0.0,
        };
        let mut bad_target = good;
        bad_target.target.vx = f64::INFINITY;
        for bad in [
            NmpcInput {
                p: [f64::NAN, 0.0, 0.0, 0.2],
                ..good
            },
            NmpcInput {
                p: [1.0, 0.0, 0.0, f64::NAN],
                ..good
            },
            NmpcInput {
                d_lead: f64::NAN,
                ..good
            },
            bad_target,
            // On the target.
            NmpcInput {
                p: [0.0, 0.0, 0.0, 0.2],
                ..good
            },
        ] {
            let out = nmpc.solve(&bad);
            assert_eq!(out.status, SolveStatus::InvalidInput, "{bad:?}");
            assert_eq!((out.iterations, out.sqp_iterations), (0, 0));
            assert_in_bounds(&params, &out);
            assert!(out.phi_di.is_finite());
        }
        // And it recovers.
        assert!(nmpc.solve(&good).status.is_usable());

        let b = params.bounds;
        let cases: [(&str, NmpcParams); 10] = [
            (
                "horizon",
                NmpcParams {
                    horizon: 0,
                    ..params
                },
            ),
            (
                "horizon",
                NmpcParams {
                    horizon: 51,
                    ..params
                },
            ),
            ("dt", NmpcParams { dt: 0.0, ..params }),
            (
                "mu",
                NmpcParams {
                    mu: f64::NAN,
                    ..params
                },
            ),
            (
                "gamma",
                NmpcParams {
                    gamma: -0.1,
                    ..params
                },
            ),
            (
                "bounds.v_max",
                NmpcParams {
                    bounds: UnicycleBounds { v_max: 0.05, ..b },
                    ..params
                },
            ),
            (
                "bounds.w_max",
                NmpcParams {
                    bounds: UnicycleBounds {
                        w_max: f64::INFINITY,
                        ..b
                    },
                    ..params
                },
            ),
            (
                "r_d",
                NmpcParams {
                    r_safe: 2.0,
                    ..params
                },
            ),
            (
                "phi_d",
                NmpcParams {
                    phi_d: 0.4,
                    ..params
                },
            ),
            (
                "mode",
                NmpcParams {
                    mode: SqpMode::Full { max_iterations: 0 },
                    ..params
                },
            ),
        ];
        for (name, p) in cases {
            let err = Nmpc::new(p).err().expect("invalid params must be refused");
            let msg = err.to_string();
            assert!(msg.contains(&format!("`{name}`")), "{msg}");
            eprintln!("{msg}");
        }
        assert!(Nmpc::new(NmpcParams {
            mu: 1.0,
            horizon: 50,
            ..params
        })
        .is_ok());
    }
}
