//! Pure vehicle models: state in, derivative out. No IPC, no clock. The caller owns the state.

use encircle_runtime::scenario::QballConstants;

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
        let c = &self.c;
        [
            s[2],
            s[3],
            -c.kx * s[0] - c.cx * s[2] + c.bx * u[0],
            -c.ky * s[1] - c.cy * s[3] + c.by * u[1],
        ]
    }

    /// The command that holds the vehicle at rest at `(x, y)`: the failsafe's hover.
    pub fn hover_command(&self, x: f64, y: f64) -> [f64; 2] {
        [self.c.kx * x / self.c.bx, self.c.ky * y / self.c.by]
    }

    /// One classical Runge–Kutta step of length `h` with the input held (zero-order hold).
    pub fn rk4_step(&self, s: &mut [f64; 4], u: [f64; 2], h: f64) {
        let add = |a: &[f64; 4], k: &[f64; 4], f: f64| {
            [
                a[0] + f * k[0],
                a[1] + f * k[1],
                a[2] + f * k[2],
                a[3] + f * k[3],
            ]
        };
        let k1 = self.derivative(s, u);
        let k2 = self.derivative(&add(s, &k1, h / 2.0), u);
        let k3 = self.derivative(&add(s, &k2, h / 2.0), u);
        let k4 = self.derivative(&add(s, &k3, h), u);
        for i in 0..4 {
            s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
