"""The step-size guard: h against the stiffest contact mode of the wall (``contact_step_ratio``),
a ``StepSizeWarning`` before a run whose RK4 step would resolve it badly (``warn_step_size``)."""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings

import casadi as ca
import numpy as np

from hic_sym.arm.model import arm_model, inertial_vector
from hic_sym.arm.params import ArmParams
from hic_sym.codegen import build as codegen
from hic_sym.sim.environment import WallParams

__all__ = ["STEP_LIMIT", "StepSizeWarning", "contact_step_ratio", "warn_step_size", "prime"]

# RK4 resolves an oscillation of angular frequency w well while h w <= 2 pi / 10 (ten steps a period);
# it goes unstable at h w = 2.83.
STEP_LIMIT = 2 * math.pi / 10


class StepSizeWarning(codegen.HicSymWarning):
    """The step is too large for the stiffest mode of the contact."""


_INERTIAL = ("masses", "com", "inertias")


@functools.lru_cache(maxsize=64)
def _mass_function(key: tuple) -> ca.Function:
    """``m_eff_y(q, inertial)``: the effective mass at the hand along y, 1 / (J M^-1 J^T)_yy (kg), of
    the arm whose other fields are ``key`` (its inertial parameters an input): one Function for
    every plant of that geometry, so a Monte Carlo over the masses builds no model per sample."""
    fields = dict(key)
    n = len(fields["lengths"])
    geometry = ArmParams(**fields, masses=(1.0,) * n, com=tuple(0.5 * v for v in fields["lengths"]),
                         inertias=(1.0,) * n)
    model = arm_model(geometry, symbolic_inertia=True)
    q, inertial = ca.SX.sym("q", n), ca.SX.sym("inertial", 3 * n)
    Jy = model.J(q)[1, :]
    return ca.Function("m_eff_y", [q, inertial], [1.0 / ca.mtimes(Jy, ca.solve(model.M(q, inertial), Jy.T))])


_MASSES: dict = {}  # (plant, q0) -> its effective mass (kg): the last few thousand kept
_MASSES_KEPT = 4096


def _geometry(plant: ArmParams) -> tuple:
    return tuple((f.name, getattr(plant, f.name)) for f in dataclasses.fields(plant) if f.name not in _INERTIAL)


def _effective_mass_y(plant: ArmParams, q0: tuple) -> float:
    """The plant's effective mass at the hand along y at q0 (kg): 1 / (J M^-1 J^T)_yy; kept (a run
    repeated, or a sweep over the gains or the wall, evaluates it once; ``prime`` evaluates a batch's
    plants in one call)."""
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
    """The effective masses of many plants at q0 (a batch's patients) in one mapped call per geometry,
    kept for the step-size guard of each run that follows; what is not an ``ArmParams`` is left to
    the run's own validation."""
    q0 = tuple(float(v) for v in np.ravel(q0))
    groups: dict = {}
    for pl in plants:
        if isinstance(pl, ArmParams) and (pl, q0) not in _MASSES:
            groups.setdefault(_geometry(pl), {})[pl] = None
    for key, group in groups.items():
        todo = list(group)
        out = _mapped_mass(key, len(todo))(q0, np.column_stack([inertial_vector(pl) for pl in todo]))
        for pl, m in zip(todo, np.asarray(out).ravel()):
            _keep(pl, q0, float(m))


def warn_step_size(h: float, wall: WallParams, plant: ArmParams, q0, M_d: float) -> None:
    ratio = contact_step_ratio(h, wall, plant, q0, M_d)  # a StepSizeWarning if h is too large for the wall
    if ratio > STEP_LIMIT:
        warnings.warn(f"h = {h:g} s is too large for the wall (K_e = {wall.K_e:g} N/m, B_e = {wall.B_e:g} N s/m): "
                      f"h w = {ratio:.2f} for its stiffest mode, above {STEP_LIMIT:.2f} (ten steps a period); RK4 "
                      f"is unstable beyond 2.83. Use h <= {h * STEP_LIMIT / ratio:.2g} s.", StepSizeWarning, stacklevel=4)


def contact_step_ratio(h: float, wall: WallParams, plant: ArmParams, q0, M_d: float) -> float:
    """h w for the stiffest contact mode, w = sqrt(K_e / m) + B_e / m, with m the smaller of the
    plant's effective mass along the wall's normal at q0 and the target inertia M_d (the controller
    makes the hand behave like M_d; a mismatch or a saturation exposes the plant's own mass)."""
    if wall.K_e == 0.0 and wall.B_e == 0.0:
        return 0.0
    m = min(_effective_mass_y(plant, tuple(float(v) for v in np.ravel(q0))), M_d)
    return h * (math.sqrt(wall.K_e / m) + wall.B_e / m)
