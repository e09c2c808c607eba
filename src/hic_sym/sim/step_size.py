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

__all__ = ["STEP_LIMIT", "StepSizeWarning", "contact_step_ratio", "warn_step_size"]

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


@functools.lru_cache(maxsize=256)
def _effective_mass_y(plant: ArmParams, q0: tuple) -> float:
    """The plant's effective mass at the hand along y at q0 (kg): 1 / (J M^-1 J^T)_yy; kept for the
    last 256 (plant, q0) (a run repeated, or a sweep over the gains or the wall, evaluates it once)."""
    key = tuple((f.name, getattr(plant, f.name)) for f in dataclasses.fields(plant) if f.name not in _INERTIAL)
    return float(_mass_function(key)(q0, inertial_vector(plant)))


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
