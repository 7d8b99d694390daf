"""The vehicle models of plant/src/dynamics.rs, operation for operation.

Python floats are IEEE doubles and `math.sin`, `cos`, `atan2`, `log` call the C library as
Rust's `f64` methods do, so keeping each expression's order gives bit-identical states.
`hypot` is taken from libm too: CPython's own `math.hypot` rounds differently.
"""

import ctypes
import ctypes.util
import math

_libm = ctypes.CDLL(ctypes.util.find_library("m"))
_libm.hypot.restype = ctypes.c_double
_libm.hypot.argtypes = (ctypes.c_double, ctypes.c_double)
hypot = _libm.hypot

_U64 = 0xFFFFFFFFFFFFFFFF
TAU = 2.0 * math.pi


def clamp(x: float, lo: float, hi: float) -> float:
    """Rust's `f64::clamp`."""
    return lo if x < lo else hi if x > hi else x


class Qball:
    """Qball-X4 with its autopilot (eq. 36): per axis x'' = -k x - c x' + b u; state [x, y, vx, vy]."""

    def __init__(self, c: dict):
        self.kx, self.cx, self.bx = float(c["kx"]), float(c["cx"]), float(c["bx"])
        self.ky, self.cy, self.by = float(c["ky"]), float(c["cy"]), float(c["by"])

    def derivative(self, s, u, a):
        return (
            s[2],
            s[3],
            -self.kx * s[0] - self.cx * s[2] + self.bx * u[0] + a[0],
            -self.ky * s[1] - self.cy * s[3] + self.by * u[1] + a[1],
        )

    def hover_command(self, x: float, y: float):
        return [self.kx * x / self.bx, self.ky * y / self.by]

    def rk4_step(self, s: list, u, a, h: float) -> None:
        """One classical RK4 step of `h` with `u` and the external acceleration `a` held."""
        f = self.derivative
        k1 = f(s, u, a)
        k2 = f([s[i] + h / 2.0 * k1[i] for i in range(4)], u, a)
        k3 = f([s[i] + h / 2.0 * k2[i] for i in range(4)], u, a)
        k4 = f([s[i] + h * k3[i] for i in range(4)], u, a)
        for i in range(4):
            s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


class Unicycle:
    """The unicycle: state [x, y, theta, V], input [omega, a]; the plant enforces its bounds."""

    def __init__(self, c: dict):
        self.v_min, self.v_max = float(c["v_min"]), float(c["v_max"])
        self.a_max, self.w_max = float(c["a_max"]), float(c["w_max"])

    def clamp(self, u):
        return [clamp(u[0], -self.w_max, self.w_max), clamp(u[1], -self.a_max, self.a_max)]

    @staticmethod
    def derivative(s, u):
        return (s[3] * math.cos(s[2]), s[3] * math.sin(s[2]), u[0], u[1])

    def rk4_step(self, s: list, u, h: float) -> None:
        u = self.clamp(u)
        f = self.derivative
        k1 = f(s, u)
        k2 = f([s[i] + h / 2.0 * k1[i] for i in range(4)], u)
        k3 = f([s[i] + h / 2.0 * k2[i] for i in range(4)], u)
        k4 = f([s[i] + h * k3[i] for i in range(4)], u)
        for i in range(4):
            s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        s[3] = clamp(s[3], self.v_min, self.v_max)

    def loiter_command(self, s, h: float):
        """The failsafe of a vehicle that cannot hover: the slowest speed on the tightest circle."""
        return [self.w_max, clamp((self.v_min - s[3]) / h, -self.a_max, self.a_max)]


class TargetPath:
    """The target's motion (`[target]`): its state at every tick, reproducible from its seed."""

    def __init__(self, cfg: dict):
        self.motion = cfg["motion"]
        if self.motion not in ("stationary", "line", "circle", "random_walk"):
            raise ValueError(f"target.motion = {self.motion!r} is not known")
        g = lambda k: float(cfg.get(k, 0.0))  # noqa: E731
        self.x, self.y, self.vx, self.vy = g("x"), g("y"), g("vx"), g("vy")
        self.radius, self.omega, self.tau, self.sigma = g("radius"), g("omega"), g("tau"), g("sigma")
        self.rng = max(int(cfg.get("seed", 0)), 1)
        self.state = self.at(0.0)

    def at(self, t: float) -> list:
        """[x, y, vx, vy, ax, ay] of the closed-form motions at time t."""
        if self.motion in ("stationary", "random_walk"):
            return [self.x, self.y, 0.0, 0.0, 0.0, 0.0]
        if self.motion == "line":
            return [self.x + self.vx * t, self.y + self.vy * t, self.vx, self.vy, 0.0, 0.0]
        w, r, a = self.omega, self.radius, self.omega * t
        ca, sa = math.cos(a), math.sin(a)
        return [self.x + r * ca, self.y + r * sa, -r * w * sa, r * w * ca, -r * w * w * ca, -r * w * w * sa]

    def _uniform(self) -> float:
        x = self.rng
        x ^= x >> 12
        x ^= (x << 25) & _U64
        x ^= x >> 27
        self.rng = x
        return (float(((x * 0x2545F4914F6CDD1D) & _U64) >> 11) + 0.5) / float(1 << 53)

    def _normal(self) -> float:
        u1, u2 = self._uniform(), self._uniform()
        return math.sqrt(-2.0 * math.log(u1)) * math.cos(TAU * u2)

    def advance(self, k: int, h: float) -> list:
        """The target at tick k + 1, given that it is at tick k, with ticks of h s."""
        if self.motion == "random_walk":
            nx, ny = self._normal(), self._normal()
            s = self.state
            s[4] = -s[2] / self.tau + self.sigma * nx
            s[5] = -s[3] / self.tau + self.sigma * ny
            s[0] += s[2] * h + 0.5 * s[4] * h * h
            s[1] += s[3] * h + 0.5 * s[5] * h * h
            s[2] += s[4] * h
            s[3] += s[5] * h
        else:
            self.state = self.at(float(k + 1) * h)
        return self.state
