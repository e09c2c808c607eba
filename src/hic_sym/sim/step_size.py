"""The step-size guard: h against the stiffest contact mode of the wall (``contact_step_ratio``),
a ``StepSizeWarning`` before a run whose RK4 step would resolve it badly (``warn_step_size``).

The warning's advice is its criterion: it fires when h w > ``STEP_LIMIT`` and advises the largest
h (two significant figures, rounded down) with h w <= ``STEP_LIMIT``, and a step that keeps T a
whole number of steps (h / k), so that the advice followed silences it. A command that prepares many
runs (a tuning, its robust plants, a PIL run's three loops) says it once: within ``one_warning`` the
guard's findings are held and one warning names the stiffest, whose bound holds every run's;
``held`` collects them without a warning (the stability map words them as notes)."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import threading
import warnings
from dataclasses import dataclass

import casadi as ca
import numpy as np

from hic_sym.arm.model import arm_model, inertial_vector
from hic_sym.arm.params import ArmParams
from hic_sym.codegen import build as codegen
from hic_sym.sim.environment import WallParams

__all__ = ["STEP_LIMIT", "StepSizeWarning", "StepFinding", "contact_step_ratio", "step_finding",
           "warn_step_size", "one_warning", "held", "prime"]

# RK4 resolves an oscillation of angular frequency w well while h w <= 2 pi / 10 (ten steps a
# period); it goes unstable at h w = 2.83.
STEP_LIMIT = 2 * math.pi / 10


class StepSizeWarning(codegen.HicSymWarning):
    """The step is too large for the stiffest mode of the contact."""


_INERTIAL = ("masses", "com", "inertias")


@functools.lru_cache(maxsize=64)
def _mass_function(key: tuple) -> ca.Function:
    """``m_eff_y(q, inertial)``: the effective mass at the hand along y, 1 / (J M^-1 J^T)_yy (kg),
    of the arm whose other fields are ``key`` (its inertial parameters an input): one Function for
    every plant of that geometry, so a Monte Carlo over the masses builds no model per sample."""
    fields = dict(key)
    n = len(fields["lengths"])
    geometry = ArmParams(**fields, masses=(1.0,) * n, com=tuple(0.5 * v for v in fields["lengths"]),
                         inertias=(1.0,) * n)
    model = arm_model(geometry, symbolic_inertia=True)
    q, inertial = ca.SX.sym("q", n), ca.SX.sym("inertial", 3 * n)
    Jy = model.J(q)[1, :]
    return ca.Function("m_eff_y", [q, inertial], [1.0 / ca.mtimes(Jy,
            ca.solve(model.M(q, inertial), Jy.T))])


_MASSES: dict = {}  # (plant, q0) -> its effective mass (kg): the last few thousand kept
_MASSES_KEPT = 4096


def _geometry(plant: ArmParams) -> tuple:
    return tuple((f.name, getattr(plant, f.name)) for f in dataclasses.fields(plant)
                 if f.name not in _INERTIAL)


def _effective_mass_y(plant: ArmParams, q0: tuple) -> float:
    """The plant's effective mass at the hand along y at q0 (kg): 1 / (J M^-1 J^T)_yy; kept (a run
    repeated, or a sweep over the gains or the wall, evaluates it once; ``prime`` evaluates a
    batch's plants in one call)."""
    m = _MASSES.get((plant, q0))
    if m is None:
        m = _keep(plant, q0, float(_mass_function(_geometry(plant))(q0, inertial_vector(plant))))
    return m


def _keep(plant: ArmParams, q0: tuple, m: float) -> float:
    if len(_MASSES) >= _MASSES_KEPT:
        _MASSES.clear()
    _MASSES[(plant, q0)] = m
    return m


@functools.lru_cache(maxsize=16)
def _mapped_mass(key: tuple, n: int) -> ca.Function:
    return _mass_function(key).map(n)


def prime(plants, q0) -> None:
    """The effective masses of many plants at q0 (a batch's patients) in one mapped call per
    geometry, kept for the step-size guard of each run that follows; what is not an ``ArmParams`` is
    left to the run's own validation."""
    q0 = tuple(float(v) for v in np.ravel(q0))
    groups: dict = {}
    for pl in plants:
        if isinstance(pl, ArmParams) and (pl, q0) not in _MASSES:
            groups.setdefault(_geometry(pl), {})[pl] = None
    for key, group in groups.items():
        todo = list(group)
        out = _mapped_mass(key, len(todo))(q0, np.column_stack(
            [inertial_vector(pl) for pl in todo]))
        for pl, m in zip(todo, np.asarray(out).ravel()):
            _keep(pl, q0, float(m))


@dataclass(frozen=True)
class StepFinding:
    """A run whose step is too large for its wall: h (s), the wall's K_e (N/m) and B_e (N s/m), the
    mass of its contact mode m (kg), which of the hand's effective mass along y at q0 (``m_eff``)
    and the target inertia ``M_d`` (kg) it is, and h w."""

    h: float
    K_e: float
    B_e: float
    m_eff: float
    M_d: float
    ratio: float

    @property
    def bound(self) -> float:
        """The largest h (s) at which h w <= ``STEP_LIMIT`` holds, to two significant figures
        rounded down: the criterion itself, so that a step at or below it does not warn."""
        w = self.ratio / self.h
        exact = STEP_LIMIT / w
        digits = 1 - math.floor(math.log10(exact))
        b = math.floor(exact * 10 ** digits) / 10 ** digits
        while b * w > STEP_LIMIT:  # the rounding's last bit
            b -= 10.0 ** -digits
        return b

    @property
    def step(self) -> float:
        """h / k for the smallest k = 2^a 5^b that brings h within ``bound``: a step that keeps a
        horizon of whole steps of h whole, and whose decimal digits, as printed, are the step itself
        (h / 3 printed as 0.000333333 s would not divide T) (s)."""
        least = math.ceil(self.h / self.bound - 1e-12)
        k = min(2 ** a * 5 ** b for a in range(40) for b in range(20) if 2 ** a * 5 ** b >= least)
        return self.h / k

    def message(self, runs: int = 1) -> str:
        m, which = (self.M_d, "the target inertia M_d") if self.M_d <= self.m_eff else (
            self.m_eff, "the hand's effective mass along y at q0")
        other = (f"the hand's effective mass {self.m_eff:.3g} kg" if self.M_d <= self.m_eff
                 else f"M_d = {self.M_d:.3g} kg")
        of = f"; the stiffest of {runs} contacts too stiff for this h" if runs > 1 else ""
        return (
            f"h = {self.h:g} s is too large for the wall (K_e = {self.K_e:g} N/m, B_e = "
            f"{self.B_e:g} N s/m{of}): "
            f"its contact mode, w = sqrt(K_e / m) + B_e / m with m = {m:.3g} kg ({which}, "
            f"below {other}), has "
            f"h w = {self.ratio:.3g}, above {STEP_LIMIT:.2f} (ten steps a period; RK4 is "
            f"unstable beyond 2.83). Use h <= {self.bound:g} s (h w <= {STEP_LIMIT:.2f}), e.g. "
            f"h = {self.step:g} s (h / "
            f"{round(self.h / self.step)}: T stays a whole number of steps).")


# the open ``held`` lists, innermost last: the guard's findings go there
_COLLECTORS: list[list] = []
_LOCK = threading.Lock()


@contextlib.contextmanager
def held():
    """Within: the step-size guard's findings appended to the yielded list (``StepFinding``, one per
    run found too coarse), no warning issued; the innermost of nested ``held`` collects."""
    found: list = []
    with _LOCK:
        _COLLECTORS.append(found)
    try:
        yield found
    finally:
        with _LOCK:
            _COLLECTORS.remove(found)


@contextlib.contextmanager
def one_warning():
    """Within: the step-size guard's findings held, and at the end one ``StepSizeWarning`` for the
    stiffest of them (its bound holds every run's), saying how many runs it covers. Within an open
    ``held`` or ``one_warning``, the findings go to that one (its end speaks for them)."""
    if _COLLECTORS:
        yield
        return
    with held() as found:
        try:
            yield
        except BaseException:
            # said, but never in place of the body's own exception
            with contextlib.suppress(Warning):
                _warn_stiffest(found)
            raise
        _warn_stiffest(found)


def _warn_stiffest(found: list) -> None:
    if found:
        worst = max(found, key=lambda f: f.ratio / f.h)  # the largest w: the smallest bound
        warnings.warn(worst.message(len(dict.fromkeys(found))), StepSizeWarning, stacklevel=4)


def step_finding(h: float, wall: WallParams, plant: ArmParams, q0,
                 M_d: float) -> StepFinding | None:
    """The ``StepFinding`` of a run whose h w exceeds ``STEP_LIMIT`` (``contact_step_ratio``), else
    None."""
    ratio = contact_step_ratio(h, wall, plant, q0, M_d)
    if ratio <= STEP_LIMIT:
        return None
    return StepFinding(float(h), float(wall.K_e), float(wall.B_e),
                       _effective_mass_y(plant, tuple(float(v) for v in np.ravel(q0))), float(M_d),
                       ratio)


def warn_step_size(h: float, wall: WallParams, plant: ArmParams, q0, M_d: float) -> None:
    """A ``StepSizeWarning`` if h is too large for the wall (``step_finding``), or, within ``held``
    or ``one_warning``, the finding held."""
    found = step_finding(h, wall, plant, q0, M_d)
    if found is None:
        return
    with _LOCK:
        target = _COLLECTORS[-1] if _COLLECTORS else None
        if target is not None:
            target.append(found)
    if target is None:
        warnings.warn(found.message(), StepSizeWarning, stacklevel=4)


def contact_step_ratio(h: float, wall: WallParams, plant: ArmParams, q0, M_d: float) -> float:
    """h w for the stiffest contact mode, w = sqrt(K_e / m) + B_e / m, with m the smaller of the
    plant's effective mass along the wall's normal at q0 and the target inertia M_d (the controller
    makes the hand behave like M_d; a mismatch or a saturation exposes the plant's own mass)."""
    if wall.K_e == 0.0 and wall.B_e == 0.0:
        return 0.0
    m = min(_effective_mass_y(plant, tuple(float(v) for v in np.ravel(q0))), M_d)
    return h * (math.sqrt(wall.K_e / m) + wall.B_e / m)
