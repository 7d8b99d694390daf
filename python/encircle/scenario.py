"""The resolved scenario of a run: the TOML the launcher leaves in the run's directory
(`<runtime root>/<domain id>/scenario.toml`, `domain.run_dir(run_id)`), or one printed by `encircle run --print-scenario`.

A resolved scenario names every key, so nothing here knows a default: a missing key is an
error that names it.
"""

import math
import tomllib

from . import domain


class ScenarioError(ValueError):
    """The scenario file is unreadable, not TOML, or lacks a key."""


def round_half_away(x: float) -> int:
    """Rust's `f64::round` (Python's `round` rounds half to even)."""
    r = math.floor(x)
    return int(r + 1 if x - r >= 0.5 else r)


class Scenario:
    def __init__(self, data: dict, source: str = "<scenario>"):
        self.data = data
        self.source = source

    @classmethod
    def load(cls, path: str) -> "Scenario":
        try:
            with open(path, "rb") as f:
                return cls(tomllib.load(f), path)
        except OSError as e:
            raise ScenarioError(f"cannot read the scenario {path}: {e.strerror}") from e
        except tomllib.TOMLDecodeError as e:
            raise ScenarioError(f"{path} is not TOML: {e}") from e

    @classmethod
    def of_run(cls, run_id: str) -> "Scenario":
        """The resolved scenario the launcher left for run `run_id`."""
        return cls.load(domain.run_dir(domain.check_run_id(run_id)) + "/scenario.toml")

    def get(self, key: str, default=KeyError):
        """The value at the dotted `key` (`"plant.rate_hz"`)."""
        node = self.data
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                if default is not KeyError:
                    return default
                raise ScenarioError(f"{self.source}: no key {key} (is it a resolved scenario?)")
            node = node[part]
        return node

    def section(self, key: str) -> dict:
        value = self.get(key)
        if not isinstance(value, dict):
            raise ScenarioError(f"{self.source}: {key} is not a table")
        return value

    @property
    def n(self) -> int:
        return int(self.get("swarm.n"))

    @property
    def lockstep(self) -> bool:
        return self.get("timing.mode") == "lockstep"

    @property
    def rate_hz(self) -> float:
        return float(self.get("plant.rate_hz"))

    def tick_ns(self) -> int:
        return round_half_away(1e9 / self.rate_hz)

    def tick_s(self) -> float:
        return 1.0 / self.rate_hz

    def ticks(self, key: str) -> int:
        """A duration of the scenario (s, at `key`) in plant ticks."""
        return round_half_away(float(self.get(key)) * self.rate_hz)

    def release_phase(self, uav: int) -> int:
        """UAV `uav`'s MPC release phase: its releases are the ticks k with k mod Tc/T = phase,
        0 for every UAV unless `timing.releases = "spread"` (docs/ARCHITECTURE.md §3.1)."""
        per = self.ticks("controller.dt")
        return uav % per if self.get("timing.releases", "aligned") == "spread" else 0

    def total_ticks(self) -> int:
        return self.ticks("timing.duration")

    def d_min(self) -> float:
        """`controller.d_min`, 0.8 m when unset (every vehicle's default)."""
        return float(self.get("controller.d_min", 0.8))

    def start_at_ns(self) -> int | None:
        """`timing.start` as the sim time the tactic starts, or None for `on_command`."""
        start = str(self.get("timing.start", "immediately")).strip()
        if start == "immediately":
            return 0
        if start == "on_command":
            return None
        if start.startswith("at "):
            return round_half_away(float(start[3:]) * 1e9)
        raise ScenarioError(f"{self.source}: timing.start = {start!r} is not understood")

    def agent_processes(self) -> int:
        """Agent processes a launcher starts (one per UAV, or hosts of `agents_per_process`)."""
        per = int(self.get("swarm.agents_per_process", 1))
        return self.n if per <= 1 else -(-self.n // per)
