"""The environments a controller may meet, declared as a range: ``EnvironmentRange``, the one object
that tuning (robust over its draws, its corners as stability constraints), the stability certificate
(``studies.stability``), sweeps and the CLI (``--walls``, ``--delays``, ``--mass-spread``,
``--noise``; a scenario file's ``[environment]`` table) read.

The default, ``EnvironmentRange()``, is the range the paper's scenario is certified for: walls from
1e3 to 1e5 N/m (a soft cushion to a stiff table under a patient's hand), no wall damping, a
force-sensor delay of 0 to 3 ms (one to three ticks of a 1 kHz bus and filter), link masses and
inertias within +-30 % of the model's (a patient's arm strapped to the links, an unidentified tool)
and white force noise of sigma up to 1 N.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from hic_sym.arm.params import ArmParams, finite_number
from hic_sym.sim.environment import F_DELAY_MAX

__all__ = ["EnvironmentRange", "parse_range", "ENVIRONMENT_KEYS", "GridPoint"]

ENVIRONMENT_KEYS = ("walls", "wall_damping", "delays", "mass_spread", "noise")
"""The keys of a scenario file's ``[environment]`` table (and of the range's record in gains.json):
walls = [LO, HI] (N/m), wall_damping = [LO, HI] (N s/m), delays = [LO, HI] (ms), mass_spread = F
(the masses and inertias within 1 -+ F), noise = SIGMA (N, the largest force-noise sigma)."""

_FLAGS = {"walls": "walls (--walls)", "wall_damping": "wall_damping (--wall-damping)",
          "delays": "delays (--delays)",
          "mass_spread": "mass_spread (--mass-spread)", "noise": "noise (--noise)"}
"""Each field's label in errors: its key in a TOML table and its CLI flag."""


def _pair(where: str, value) -> tuple[float, float]:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = (value, value)  # one value: a range of one point
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise ValueError(f"{where} must be a range LO:HI (two numbers), got {value!r}") from None
    lo, hi = finite_number(where, lo), finite_number(where, hi)
    if lo > hi:
        raise ValueError(f"{where}: LO must not exceed HI, got {lo:g}:{hi:g}")
    return lo, hi


def parse_range(text: str, flag: str) -> tuple[float, float]:
    """'LO:HI' (or one number, a range of one point) as (lo, hi); a ValueError names ``flag`` and
    the text otherwise."""
    parts = str(text).split(":")
    if len(parts) not in (1, 2) or not all(p.strip() for p in parts):
        raise ValueError(f"{flag} must be LO:HI (two numbers), got {text!r}")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"{flag} must be LO:HI (two numbers), got {text!r}") from None
    return _pair(flag, values if len(values) == 2 else values * 2)


@dataclass(frozen=True)
class GridPoint:
    """One environment of the range: a wall's stiffness K_e (N/m) and damping B_e (N s/m), the force
    sensor's delay (ms) and the plant's mass scale (its masses and inertias times it)."""

    K_e: float
    B_e: float
    delay_ms: float
    mass_scale: float

    def delay_steps(self, h: float) -> float:
        """The delay in steps of h (s), as the loop's ``F_delay``."""
        return self.delay_ms * 1e-3 / h


@dataclass(frozen=True)
class EnvironmentRange:
    """The environments a controller must hold in (see the module's docstring for the default's
    reasons).

    Attributes
    ----------
    walls
        the wall's stiffness K_e, (lo, hi) in N/m, lo >= 0.
    wall_damping
        the wall's damping B_e, (lo, hi) in N s/m, lo >= 0.
    delays
        the force sensor's delay, (lo, hi) in ms, >= 0 (at most the delay line's
        ``environment.F_DELAY_MAX`` steps of the run's h: ``check_steps``).
    mass_spread
        F in [0, 0.9]: every link's mass and inertia within a factor 1 -+ F of the model's.
        The certificate's grid and the tuner's corners scale every link alike (1 - F, 1, 1 + F);
        the draws (the tuner's cost, its held-out check, ``monte_carlo.monte_carlo``) scale each
        link's mass and inertia by its own factor; a sweep's ``[environment]`` every link alike.
    noise
        the largest force-noise sigma (N), >= 0; draws take sigma uniform in [0, noise].
    """

    walls: tuple[float, float] = (1e3, 1e5)
    wall_damping: tuple[float, float] = (0.0, 0.0)
    delays: tuple[float, float] = (0.0, 3.0)
    mass_spread: float = 0.3
    noise: float = 1.0

    def __post_init__(self) -> None:
        for name in ("walls", "wall_damping", "delays"):
            lo, hi = _pair(_FLAGS[name], getattr(self, name))
            if lo < 0:
                raise ValueError(f"{_FLAGS[name]} must not be negative, got {lo:g}:{hi:g}")
            object.__setattr__(self, name, (lo, hi))
        spread = finite_number(_FLAGS["mass_spread"], self.mass_spread)
        if not 0 <= spread <= 0.9:
            raise ValueError(
                f"{_FLAGS['mass_spread']} must be in [0, 0.9] (masses within 1 -+ F), got "
                f"{self.mass_spread!r}")
        noise = finite_number(_FLAGS["noise"], self.noise)
        if noise < 0:
            raise ValueError(
                f"{_FLAGS['noise']} must be a force-noise sigma >= 0 (N), got {self.noise!r}")
        object.__setattr__(self, "mass_spread", spread)
        object.__setattr__(self, "noise", noise)

    @classmethod
    def from_dict(cls, table: dict, where: str = "[environment]") -> EnvironmentRange:
        """A range from ``table``, a TOML ``[environment]`` table or a gains.json record
        (``ENVIRONMENT_KEYS``; a key left out keeps the default); unknown keys are refused, naming
        ``where``."""
        if not isinstance(table, dict):
            raise ValueError(
                f"{where} must be a table of {', '.join(ENVIRONMENT_KEYS)}, got {table!r}")
        for key in table:
            if key not in ENVIRONMENT_KEYS:
                raise ValueError(
                    f"{where}: unknown key {key!r} (expected one of {', '.join(ENVIRONMENT_KEYS)})")
        try:
            return cls(**table)
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None

    def as_dict(self) -> dict:
        """The range as plain data (``from_dict``'s inverse): lists and floats."""
        return {k: list(v) if isinstance(v, tuple) else v for k,
                v in dataclasses.asdict(self).items()}

    def with_flags(self, walls=None, delays=None, mass_spread=None, noise=None,
                   wall_damping=None) -> EnvironmentRange:
        """This range with the CLI's flags over it (each a 'LO:HI' text or a number; None keeps it).

        Parameters
        ----------
        walls
            ``--walls``, the wall's stiffness K_e (N/m).
        delays
            ``--delays``, the force sensor's delay (ms).
        mass_spread
            ``--mass-spread``, F: the masses and inertias within 1 -+ F (a number in [0, 0.9]).
        noise
            ``--noise``, the largest force-noise sigma (N, a number).
        wall_damping
            ``--wall-damping``, the wall's damping B_e (N s/m).
        """
        changes = {}
        for name, text in (("walls", walls), ("delays", delays), ("wall_damping", wall_damping)):
            if text is not None:
                changes[name] = parse_range(text, _FLAGS[name])
        for name, text in (("mass_spread", mass_spread), ("noise", noise)):
            if text is not None:
                try:
                    changes[name] = float(text)
                except ValueError:
                    raise ValueError(f"{_FLAGS[name]} must be a number, got {text!r}") from None
        return dataclasses.replace(self, **changes)

    def check_steps(self, h: float) -> tuple[float, float]:
        """The delays in steps of ``h``, the loop's time step (s): ValueError naming the delays when
        the longest exceeds the delay line's ``F_DELAY_MAX`` steps."""
        lo, hi = (d * 1e-3 / h for d in self.delays)
        if hi > F_DELAY_MAX * (1 + 1e-12):  # (1e-12: 3 ms / 1 ms is 3 to rounding)
            raise ValueError(
                f"{_FLAGS['delays']}: {self.delays[1]:g} ms is {hi:g} steps of h = {h:g} s; the "
                f"sensor's delay line holds at most {F_DELAY_MAX:g} steps "
                f"({F_DELAY_MAX * h * 1e3:g} ms)")
        return lo, min(hi, F_DELAY_MAX)

    def mass_scales(self) -> tuple[float, ...]:
        """The mass scales a grid visits: 1 - F, 1, 1 + F (1 alone without a spread)."""
        F = self.mass_spread
        return (1.0,) if F == 0 else (1.0 - F, 1.0, 1.0 + F)

    def grid(self, n_walls: int = 5, n_delays: int = 4) -> list[GridPoint]:
        """The grid over the range: ``n_walls`` stiffnesses log-spaced (linear from 0), ``n_delays``
        delays evenly spaced, both wall dampings (one without a spread), the mass scales; the
        default's 5 x 4 x 3 = 60 points. A range's two ends are always on it: a count of 1 gives
        both (one where the range is a single value)."""
        for name, count in (("n_walls (--n-walls)", n_walls), ("n_delays (--n-delays)", n_delays)):
            whole = isinstance(count, (int, float)) and not isinstance(count, bool)
            if not whole or int(count) != count or count < 1:
                raise ValueError(f"{name} must be a positive whole number, got {count!r}")
        lo, hi = self.walls
        if lo == hi or n_walls == 1:
            walls = [lo] if lo == hi else [lo, hi]
        elif lo > 0:
            walls = list(np.geomspace(lo, hi, int(n_walls)))
        else:
            walls = list(np.linspace(lo, hi, int(n_walls)))
        d0, d1 = self.delays
        delays = [d0] if d0 == d1 else list(np.linspace(d0, d1, max(int(n_delays), 2)))
        dampings = sorted(set(self.wall_damping))
        return [GridPoint(float(K), float(B), float(d), float(m))
                for m in self.mass_scales() for d in delays for B in dampings for K in walls]

    def plant(self, base: ArmParams, scale: float) -> ArmParams:
        """``base`` with every mass and inertia times ``scale``."""
        return dataclasses.replace(base, masses=tuple(m * scale for m in base.masses),
                                   inertias=tuple(i * scale for i in base.inertias))

    def draws(self, count: int, seed: int, base: ArmParams, h: float, steps: int) -> list[dict]:
        """``count`` environments drawn from the range (seeded): walls log-uniform (uniform from 0),
        wall damping and delay uniform, each link's mass and inertia scaled by its own factor
        uniform in 1 -+ F, the force noise's sigma uniform in [0, noise] and its ``steps`` x 2
        samples (N): one dict of ``simulate`` overrides each (K_e, B_e, F_delay, plant, F_noise).

        Parameters
        ----------
        count
            the number of environments (a positive whole number).
        seed
            the random generator's seed: the same seed, the same draws.
        base
            the plant (``ArmParams``) whose masses and inertias are scaled.
        h
            the run's time step (s), in which the delays are counted (``check_steps``).
        steps
            the run's steps, T / h: the force noise's samples per draw.
        """
        if int(count) != count or count < 1:
            raise ValueError(f"count must be a positive whole number, got {count!r}")
        self.check_steps(h)
        rng = np.random.default_rng(seed)
        lo, hi = self.walls
        out = []
        for _ in range(int(count)):
            K = math.exp(rng.uniform(math.log(lo), math.log(hi))) if lo > 0 else rng.uniform(lo, hi)
            B = rng.uniform(*self.wall_damping)
            d = rng.uniform(*self.delays)
            F = self.mass_spread
            a, b = rng.uniform(1 - F, 1 + F, base.n), rng.uniform(1 - F, 1 + F, base.n)
            plant = dataclasses.replace(base, masses=tuple(np.array(base.masses) * a),
                                        inertias=tuple(np.array(base.inertias) * b))
            sigma = rng.uniform(0.0, self.noise)
            noise = rng.normal(0.0, 1.0, (int(steps), 2)) * sigma
            out.append({"K_e": float(K), "B_e": float(B), "F_delay": min(d * 1e-3 / h, F_DELAY_MAX),
                        "plant": plant, "F_noise": noise})
        return out

    def distributions(self, h: float) -> dict:
        """The range as a sweep's draws (a spec's ``[environment]`` table): {input: (distribution,
        low, high)} for K_e (log-uniform from a positive bound, else uniform), B_e, F_delay (in
        steps of ``h``, the run's time step in s), mass_scale (every link alike, 1 -+ F) and
        noise_sigma (N), each uniform."""
        lo, hi = self.walls
        d_lo, d_hi = self.check_steps(h)
        return {"K_e": ("loguniform" if lo > 0 else "uniform", lo, hi),
                "B_e": ("uniform", *self.wall_damping),
                "F_delay": ("uniform", d_lo, d_hi), "mass_scale": ("uniform", 1 - self.mass_spread,
                1 + self.mass_spread),
                "noise_sigma": ("uniform", 0.0, self.noise)}

    def describe(self) -> str:
        """One line: the range in words and units."""
        return (
            f"walls {self.walls[0]:g}..{self.walls[1]:g} N/m, wall damping "
            f"{self.wall_damping[0]:g}..{self.wall_damping[1]:g} N s/m, delays "
            f"{self.delays[0]:g}..{self.delays[1]:g} ms, masses "
            f"+-{self.mass_spread * 100:g} %, force noise sigma <= {self.noise:g} N")
