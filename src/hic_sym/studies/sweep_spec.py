"""A sweep's specification as a record (``SweepSpec``, with its drawn inputs ``Varied``): the
rows it runs, its digest, the scenario and arm it names. ``studies.spec`` reads and validates the
TOML file into it (``load_spec``); ``studies.sweep`` runs it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["METRICS", "DISTRIBUTIONS", "STUDY_INPUTS", "GRAPH_INPUTS", "SpecError", "Varied",
           "SweepSpec"]

METRICS = ("tracking_mm", "force_err_N", "excursion_deg", "peak_tau_Nm", "faults", "diverged")
DISTRIBUTIONS = ("uniform", "loguniform", "normal")
STUDY_INPUTS = ("mass_scale", "noise_sigma")
GRAPH_INPUTS = ("T", "h")
"""The inputs a [grid] may cross that change the generated code (the horizon's T/h steps): the sweep
runs each group of rows that shares them on one compiled library."""


class SpecError(ValueError):
    """A sweep spec with a bad field; raised before any run starts."""


@dataclass(frozen=True)
class Varied:
    """One drawn input: its distribution and parameters (in the input's own unit)."""

    name: str
    dist: str
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    sd: float | None = None

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """The values at unit-interval points u (inverse CDF), for random draws and Sobol'
        samples."""
        if self.dist == "uniform":
            return self.low + u * (self.high - self.low)
        if self.dist == "loguniform":
            return np.exp(np.log(self.low) + u * (np.log(self.high) - np.log(self.low)))
        from scipy.stats import truncnorm

        lo = -np.inf if self.low is None else (self.low - self.mean) / self.sd
        hi = np.inf if self.high is None else (self.high - self.mean) / self.sd
        return truncnorm.ppf(u, lo, hi, loc=self.mean, scale=self.sd)


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: see the module's docstring for the fields."""

    scenario: str = "hic"
    jla: bool = True
    chunk: int = 100
    seed: int = 0
    runs: int = 1
    metrics: tuple[str, ...] = METRICS
    fixed: dict = field(default_factory=dict)
    grid: dict = field(default_factory=dict)
    vary: tuple[Varied, ...] = ()
    scenario_file: str | None = None
    arm: dict | None = None

    @property
    def run_scenario(self):
        """What the runs simulate: the ``Scenario`` of ``scenario_file`` (read again here, so a
        worker sees the same file), else the scenario's name."""
        if self.scenario_file is None:
            return self.scenario
        from hic_sym.sim.scenario_file import load_scenario_file

        return dataclasses.replace(load_scenario_file(self.scenario_file), jla=self.jla)

    @property
    def ctrl(self):
        """The arm the runs use (``arm``, an ``ArmParams.as_dict()``), or the paper's."""
        from hic_sym.arm.params import ArmParams

        return ArmParams.paper() if self.arm is None else ArmParams(**self.arm)

    @property
    def uncertain_plant(self) -> bool:
        return "mass_scale" in self.inputs_named

    @property
    def inputs_named(self) -> tuple[str, ...]:
        return tuple(self.grid) + tuple(v.name for v in self.vary)

    @property
    def repeats(self) -> bool:
        """Whether a grid point's ``runs`` differ: by their [vary] draws, or by their sensor noise
        (seeded per run) when the spec sets noise_sigma."""
        return bool(self.vary) or "noise_sigma" in self.fixed or "noise_sigma" in self.grid

    @property
    def n_runs(self) -> int:
        return math.prod(len(v) for v in self.grid.values()) * (self.runs if self.repeats else 1)

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["vary"] = {v["name"]: {k: x for k, x in v.items() if k != "name" and x is not None}
                     for v in d["vary"]}
        d["metrics"] = list(self.metrics)
        if self.scenario_file is not None:
            del d["scenario"]  # the file's
        return d

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.as_dict(), sort_keys=True).encode()).hexdigest()

    def rows(self, unit: np.ndarray | None = None) -> list[dict]:
        """Every run's inputs: {"run": i, name: value, ...}. Random draws come from the seed (run
        i's from its own stream, so a row does not depend on the others), or from ``unit`` (runs x
        len(vary) points in [0, 1), e.g. a Sobol' sample) when given."""
        grid_points = list(itertools.product(*self.grid.values())) or [()]
        n_draw = (len(unit) if unit is not None and self.vary else self.runs) if self.repeats else 1
        out = []
        for g, point in enumerate(grid_points):
            for d in range(n_draw):
                i = g * n_draw + d
                row = {"run": i, **dict(zip(self.grid, point))}
                if self.vary:
                    u = unit[d] if unit is not None else np.random.default_rng([self.seed,
                            i]).random(len(self.vary))
                    for v, x in zip(self.vary, u):
                        row[v.name] = float(v.from_unit(np.asarray(x)))
                out.append(row)
        return out
