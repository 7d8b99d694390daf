//! Pure vehicle models: state in, derivative out. No IPC, no clock. The caller owns the state.

use encircle_runtime::fault::Rng;
use encircle_runtime::msg::TargetState;
use encircle_runtime::scenario::{QballConstants, Target, TargetMotion, UnicycleConstants};

/// Qball-X4 with its autopilot in the loop (eq. 36): per axis x″ = −k x − c x′ + b u.
/// State `[x, y, vx, vy]`, input `[Xd, Yd]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Qball {
    pub c: QballConstants,
}

impl Qball {
    pub fn new(c: QballConstants) -> Self {
        Self { c }
    }

    /// ṡ = f(s, u).
    pub fn derivative(&self, s: &[f64; 4], u: [f64; 2]) -> [f64; 4] {
        self.derivative_disturbed(s, u, [0.0; 2])
    }

    /// ṡ = f(s, u) + [0, 0, a_x, a_y]: with an external acceleration `a` (a gust's F/m).
    pub fn derivative_disturbed(&self, s: &[f64; 4], u: [f64; 2], a: [f64; 2]) -> [f64; 4] {
        let c = &self.c;
        [
            s[2],
            s[3],
            -c.kx * s[0] - c.cx * s[2] + c.bx * u[0] + a[0],
            -c.ky * s[1] - c.cy * s[3] + c.by * u[1] + a[1],
        ]
    }

    /// The command that holds the vehicle at rest at `(x, y)`: the failsafe's hover.
    pub fn hover_command(&self, x: f64, y: f64) -> [f64; 2] {
        [self.c.kx * x / self.c.bx, self.c.ky * y / self.c.by]
    }

    /// One classical Runge–Kutta step of length `h` with the input held (zero-order hold).
    pub fn rk4_step(&self, s: &mut [f64; 4], u: [f64; 2], h: f64) {
        self.rk4_step_disturbed(s, u, [0.0; 2], h)
    }

    /// [`Qball::rk4_step`] under an external acceleration `a`, held over the step.
    pub fn rk4_step_disturbed(&self, s: &mut [f64; 4], u: [f64; 2], a: [f64; 2], h: f64) {
        let add = |a: &[f64; 4], k: &[f64; 4], f: f64| {
            [
                a[0] + f * k[0],
                a[1] + f * k[1],
                a[2] + f * k[2],
                a[3] + f * k[3],
            ]
        };
        let k1 = self.derivative_disturbed(s, u, a);
        let k2 = self.derivative_disturbed(&add(s, &k1, h / 2.0), u, a);
        let k3 = self.derivative_disturbed(&add(s, &k2, h / 2.0), u, a);
        let k4 = self.derivative_disturbed(&add(s, &k3, h), u, a);
        for i in 0..4 {
            s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
}

/// The unicycle (Sec. III-B): state `[x, y, θ, V]`, input `[ω, a]`. The plant enforces the bounds:
/// ω and a are clamped, and V is held in [v_min, v_max].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unicycle {
    pub c: UnicycleConstants,
}

impl Unicycle {
    pub fn new(c: UnicycleConstants) -> Self {
        Self { c }
    }

    /// The input as the vehicle can apply it.
    pub fn clamp(&self, u: [f64; 2]) -> [f64; 2] {
        [
            u[0].clamp(-self.c.w_max, self.c.w_max),
            u[1].clamp(-self.c.a_max, self.c.a_max),
        ]
    }

    fn derivative(s: &[f64; 4], u: [f64; 2]) -> [f64; 4] {
        [s[3] * s[2].cos(), s[3] * s[2].sin(), u[0], u[1]]
    }

    /// One RK4 step of length `h` with the (clamped) input held; V saturates at its bounds.
    pub fn rk4_step(&self, s: &mut [f64; 4], u: [f64; 2], h: f64) {
        let u = self.clamp(u);
        let add = |a: &[f64; 4], k: &[f64; 4], f: f64| {
            [
                a[0] + f * k[0],
                a[1] + f * k[1],
                a[2] + f * k[2],
                a[3] + f * k[3],
            ]
        };
        let k1 = Self::derivative(s, u);
        let k2 = Self::derivative(&add(s, &k1, h / 2.0), u);
        let k3 = Self::derivative(&add(s, &k2, h / 2.0), u);
        let k4 = Self::derivative(&add(s, &k3, h), u);
        for i in 0..4 {
            s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        s[3] = s[3].clamp(self.c.v_min, self.c.v_max);
    }

    /// The failsafe of a vehicle that cannot hover: loiter at the slowest speed on the tightest
    /// circle (radius v_min / w_max).
    pub fn loiter_command(&self, s: &[f64; 4], h: f64) -> [f64; 2] {
        [
            self.c.w_max,
            ((self.c.v_min - s[3]) / h).clamp(-self.c.a_max, self.c.a_max),
        ]
    }
}

/// The target's motion (`[target]`): position, velocity and acceleration at every tick. A random
/// walk draws from a seeded generator, so a run reproduces exactly.
#[derive(Debug, Clone)]
pub struct TargetPath {
    cfg: Target,
    state: TargetState,
    rng: u64,
}

impl TargetPath {
    pub fn new(cfg: &Target) -> Self {
        let mut path = Self {
            cfg: cfg.clone(),
            state: TargetState::default(),
            rng: cfg.seed.max(1),
        };
        path.state = path.at(0.0);
        path
    }

    /// The closed-form motions at time t.
    fn at(&self, t: f64) -> TargetState {
        let c = &self.cfg;
        match c.motion {
            TargetMotion::Stationary | TargetMotion::RandomWalk => TargetState {
                x: c.x,
                y: c.y,
                ..Default::default()
            },
            TargetMotion::Line => TargetState {
                x: c.x + c.vx * t,
                y: c.y + c.vy * t,
                vx: c.vx,
                vy: c.vy,
                ax: 0.0,
                ay: 0.0,
            },
            TargetMotion::Circle => {
                let (w, r, a) = (c.omega, c.radius, c.omega * t);
                TargetState {
                    x: c.x + r * a.cos(),
                    y: c.y + r * a.sin(),
                    vx: -r * w * a.sin(),
                    vy: r * w * a.cos(),
                    ax: -r * w * w * a.cos(),
                    ay: -r * w * w * a.sin(),
                }
            }
        }
    }

    /// A standard normal draw (xorshift64* and Box–Muller).
    fn normal(&mut self) -> f64 {
        let mut uniform = || {
            self.rng ^= self.rng >> 12;
            self.rng ^= self.rng << 25;
            self.rng ^= self.rng >> 27;
            ((self.rng.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 + 0.5)
                / (1u64 << 53) as f64
        };
        let (u1, u2) = (uniform(), uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// The target at tick k + 1, given that `self` is at tick k, with ticks of `h` s.
    pub fn advance(&mut self, k: u64, h: f64) -> TargetState {
        if self.cfg.motion == TargetMotion::RandomWalk {
            // Ornstein–Uhlenbeck velocity: a = −v/τ + σ·ξ; the acceleration is what the agents see.
            let (tau, sigma) = (self.cfg.tau, self.cfg.sigma);
            let (nx, ny) = (self.normal(), self.normal());
            let s = &mut self.state;
            s.ax = -s.vx / tau + sigma * nx;
            s.ay = -s.vy / tau + sigma * ny;
            s.x += s.vx * h + 0.5 * s.ax * h * h;
            s.y += s.vy * h + 0.5 * s.ay * h * h;
            s.vx += s.ax * h;
            s.vy += s.ay * h;
        } else {
            self.state = self.at((k + 1) as f64 * h);
        }
        self.state
    }

    pub fn state(&self) -> TargetState {
        self.state
    }
}

/// How far the wash reaches, in e-fold lengths: beyond 5λ it is below 1 % of its strength.
pub const WASH_REACH: f64 = 5.0;

/// The rotors' downwash (`[plant.wash]`, docs/ARCHITECTURE.md §4.1): each vehicle j pushes each
/// neighbour i away from itself, a_i = Σ_j a0 e^(−d_ij/λ) (1 + turbulence · w_j(t)) u_ji, u_ji
/// the unit vector from j to i, over the neighbours within [`WASH_REACH`] λ. The turbulence w_j
/// is one Ornstein–Uhlenbeck process per vehicle (the fluctuation of the wake that vehicle j
/// sheds, felt alike by every neighbour), of unit variance and correlation time τ, drawn from
/// one seeded stream in vehicle order: the same seed gives the same draws.
#[derive(Debug, Clone)]
pub struct Wash {
    strength: f64,
    length: f64,
    turbulence: f64,
    /// e^(−h/τ) and √(1 − e^(−2h/τ)): the OU process sampled exactly at the tick.
    decay: f64,
    kick: f64,
    w: Vec<f64>,
    rng: Rng,
}

impl Wash {
    /// The wash of `n` vehicles, sampled every `h` s; off when `strength` is 0.
    pub fn new(cfg: &encircle_runtime::scenario::Wash, n: usize, h: f64) -> Self {
        let decay = (-h / cfg.tau).exp();
        let mut rng = Rng::new(cfg.seed);
        // Drawn from the stationary law, so the turbulence is as strong at tick 0 as later.
        let w = (0..n).map(|_| rng.normal()).collect();
        Self {
            strength: cfg.strength,
            length: cfg.length,
            turbulence: cfg.turbulence,
            decay,
            kick: (1.0 - decay * decay).sqrt(),
            w,
            rng,
        }
    }

    pub fn is_on(&self) -> bool {
        self.strength > 0.0
    }

    /// Beyond this distance the wash is left out, m.
    pub fn cutoff(&self) -> f64 {
        WASH_REACH * self.length
    }

    /// The push vehicle j gives a vehicle `d` m away, along the line from j to it, m/s².
    pub fn push(&self, j: usize, d: f64) -> f64 {
        self.strength * (-d / self.length).exp() * (1.0 + self.turbulence * self.w[j])
    }

    /// Adds the pushes of the pair (i, j), `d` m apart, to their accelerations `acc`.
    pub fn add_pair(&self, acc: &mut [[f64; 2]], p: &[[f64; 2]], (i, j): (usize, usize), d: f64) {
        // Vehicles on top of each other have no direction to push in.
        if d <= 0.0 || d >= self.cutoff() {
            return;
        }
        let u = [(p[i][0] - p[j][0]) / d, (p[i][1] - p[j][1]) / d];
        let (on_i, on_j) = (self.push(j, d), self.push(i, d));
        acc[i][0] += on_i * u[0];
        acc[i][1] += on_i * u[1];
        acc[j][0] -= on_j * u[0];
        acc[j][1] -= on_j * u[1];
    }

    /// Moves the turbulence on by one tick.
    pub fn advance(&mut self) {
        for w in &mut self.w {
            *w = self.decay * *w + self.kick * self.rng.normal();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_unicycle_keeps_its_bounds() {
        let m = Unicycle::new(UnicycleConstants::default());
        let mut s = [0.0, 0.0, 0.0, 0.2];
        for _ in 0..200 {
            m.rk4_step(&mut s, [9.0, 9.0], 0.01);
        }
        assert!(
            (s[3] - 0.5).abs() < 1e-12,
            "speed saturates at v_max: {s:?}"
        );
        // ω was clamped to 0.5 rad/s: θ after 2 s is 1 rad.
        assert!((s[2] - 1.0).abs() < 1e-9, "{s:?}");
        for _ in 0..200 {
            m.rk4_step(&mut s, [0.0, -9.0], 0.01);
        }
        assert!(
            (s[3] - 0.1).abs() < 1e-12,
            "speed saturates at v_min: {s:?}"
        );
    }

    #[test]
    fn target_motions() {
        let mut circle = TargetPath::new(&Target {
            motion: TargetMotion::Circle,
            radius: 1.0,
            omega: 0.1,
            ..Default::default()
        });
        assert!((circle.state().x - 1.0).abs() < 1e-12);
        let mut last = circle.state();
        for k in 0..1000 {
            last = circle.advance(k, 0.01);
        }
        // 10 s at 0.1 rad/s: 1 rad round the unit circle, with the matching velocity.
        assert!((last.x - 1f64.cos()).abs() < 1e-12 && (last.y - 1f64.sin()).abs() < 1e-12);
        assert!((last.vx + 0.1 * 1f64.sin()).abs() < 1e-12);
        let mut line = TargetPath::new(&Target {
            motion: TargetMotion::Line,
            vx: 0.05,
            ..Default::default()
        });
        for k in 0..100 {
            last = line.advance(k, 0.01);
        }
        assert!((last.x - 0.05).abs() < 1e-12);
        let walk = |seed| {
            let mut w = TargetPath::new(&Target {
                motion: TargetMotion::RandomWalk,
                seed,
                ..Default::default()
            });
            (0..1000).map(|k| w.advance(k, 0.01)).last().unwrap()
        };
        assert_eq!(walk(7), walk(7), "a seeded walk reproduces");
        assert_ne!(walk(7), walk(8));
    }

    #[test]
    fn hover_command_is_an_equilibrium() {
        let m = Qball::new(QballConstants::default());
        let u = m.hover_command(1.2, -0.7);
        let d = m.derivative(&[1.2, -0.7, 0.0, 0.0], u);
        assert!(d.iter().all(|v| v.abs() < 1e-12), "{d:?}");
    }

    #[test]
    fn rk4_matches_the_exact_solution_of_one_axis() {
        // x'' = -k x - c x' with k = 2.6, c = 1.7 from x = 1, x' = 0: underdamped, exact solution
        // x(t) = e^{-ζt}(cos ωt + ζ/ω sin ωt), ζ = c/2, ω = sqrt(k - ζ²).
        let m = Qball::new(QballConstants::default());
        let mut s = [1.0, 0.0, 0.0, 0.0];
        let h = 0.01;
        for _ in 0..300 {
            m.rk4_step(&mut s, [0.0, 0.0], h);
        }
        let (z, w) = (0.85f64, (2.6f64 - 0.85 * 0.85).sqrt());
        let t = 3.0;
        let exact = (-z * t).exp() * ((w * t).cos() + z / w * (w * t).sin());
        assert!((s[0] - exact).abs() < 1e-8, "{} vs {exact}", s[0]);
    }

    fn wash(strength: f64, seed: u64) -> encircle_runtime::scenario::Wash {
        encircle_runtime::scenario::Wash {
            strength,
            length: 0.6,
            turbulence: 1.0,
            tau: 0.5,
            seed,
        }
    }

    /// The wash accelerations of the vehicles at `p`, by comparing every pair.
    fn pushes(w: &Wash, p: &[[f64; 2]]) -> Vec<[f64; 2]> {
        let mut acc = vec![[0.0; 2]; p.len()];
        for i in 0..p.len() {
            for j in i + 1..p.len() {
                let d = (p[i][0] - p[j][0]).hypot(p[i][1] - p[j][1]);
                w.add_pair(&mut acc, p, (i, j), d);
            }
        }
        acc
    }

    #[test]
    fn the_wash_pushes_apart_falls_off_with_distance_and_is_off_at_zero_strength() {
        let steady = Wash {
            turbulence: 0.0,
            ..Wash::new(&wash(0.3, 11), 2, 0.01)
        };
        let near = pushes(&steady, &[[0.0, 0.0], [0.5, 0.0]]);
        let far = pushes(&steady, &[[0.0, 0.0], [1.5, 0.0]]);
        assert!(near[1][0] > 0.0 && near[0][0] < 0.0, "apart: {near:?}");
        assert!((near[1][0] - 0.3 * (-0.5f64 / 0.6).exp()).abs() < 1e-12);
        assert!((far[1][0] / near[1][0] - (-1.0f64 / 0.6).exp()).abs() < 1e-12);
        assert_eq!(near[0][1], 0.0);
        assert_eq!(
            pushes(&steady, &[[0.0, 0.0], [3.1, 0.0]])[1],
            [0.0; 2],
            "beyond 5λ"
        );
        let off = Wash::new(&wash(0.0, 11), 2, 0.01);
        assert!(!off.is_on());
        assert_eq!(pushes(&off, &[[0.0, 0.0], [0.5, 0.0]]), vec![[0.0; 2]; 2]);
    }

    #[test]
    fn the_turbulence_is_seeded_and_has_unit_variance_and_its_correlation_time() {
        let run = |seed| {
            let mut w = Wash::new(&wash(0.3, seed), 3, 0.01);
            (0..500)
                .map(|_| {
                    w.advance();
                    w.w.clone()
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(11), run(11), "same seed, same draws");
        assert_ne!(run(11), run(12));
        // 200 000 ticks of 10 ms = 4000 τ: variance 1, lag-τ autocorrelation e^(−1).
        let mut w = Wash::new(&wash(0.3, 3), 1, 0.01);
        let xs: Vec<f64> = (0..200_000)
            .map(|_| {
                w.advance();
                w.w[0]
            })
            .collect();
        let var = xs.iter().map(|x| x * x).sum::<f64>() / xs.len() as f64;
        assert!((var - 1.0).abs() < 0.1, "variance {var}");
        let lag = 50;
        let cov = xs.windows(lag + 1).map(|p| p[0] * p[lag]).sum::<f64>() / xs.len() as f64;
        assert!(
            (cov / var - (-1.0f64).exp()).abs() < 0.08,
            "autocorrelation {}",
            cov / var
        );
    }

    #[test]
    fn a_hovering_qball_2_6_m_from_two_others_stays_within_2_cm() {
        // The paper's start (Sec. IX): three vehicles on a circle of 1.5 m, 2.6 m apart, each
        // holding its hover command; 20 s of the paper-experiment wash.
        let q = Qball::new(QballConstants::default());
        let start = [[1.5, 0.0], [-0.75, 1.299], [-0.75, -1.299]];
        let mut s: Vec<[f64; 4]> = start.iter().map(|p| [p[0], p[1], 0.0, 0.0]).collect();
        let mut w = Wash::new(&wash(0.3, 11), 3, 0.01);
        let mut worst = 0.0f64;
        for _ in 0..2000 {
            let p: Vec<[f64; 2]> = s.iter().map(|v| [v[0], v[1]]).collect();
            let acc = pushes(&w, &p);
            for (i, v) in s.iter_mut().enumerate() {
                q.rk4_step_disturbed(v, q.hover_command(start[i][0], start[i][1]), acc[i], 0.01);
                let off = (v[0] - start[i][0]).hypot(v[1] - start[i][1]);
                worst = worst.max(off);
            }
            w.advance();
        }
        assert!(worst < 0.02, "{worst} m off the hover point");
        assert!(worst > 1e-4, "the wash does move it: {worst} m");
    }
}
