"""The plant alone: one classical RK4 step (``rk4_step``), the wall's force at the plant's state,
the plant's vector field under a torque held over a step, and the plant as a device sees it
(``build_plant_step``: its sensing and its step), which the closed loop, the device loop and the
stability map share."""

from __future__ import annotations

import casadi as ca

from hic_sym.arm.model import ArmModel
from hic_sym.arm.params import ArmParams
from hic_sym.sim.environment import N_WALL_FORCE, wall_force_expr

__all__ = ["rk4_step", "wall_function", "held_torque_ode", "build_plant_step"]


def rk4_step(ode: ca.Function, s, t, h, p: dict):
    """One classical RK4 step of ``ode(s, t, **p) -> ds``, called with named arguments."""
    k1 = ode(s=s, t=t, **p)["ds"]
    k2 = ode(s=s + 0.5 * h * k1, t=t + 0.5 * h, **p)["ds"]
    k3 = ode(s=s + 0.5 * h * k2, t=t + 0.5 * h, **p)["ds"]
    k4 = ode(s=s + h * k3, t=t + h, **p)["ds"]
    return s + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


def wall_function(pmodel: ArmModel, wall, t, t_wall) -> ca.Function:
    """``wall(s, wall, t) -> F_e``: the wall's force at the plant's state s = (q, dq) (at time
    t_wall: t, or None for a wall without t_loss)."""
    n = pmodel.params.n
    s = ca.SX.sym("s", 2 * n)
    F_e = wall_force_expr(pmodel.fk(s[:n]), ca.mtimes(pmodel.J(s[:n]), s[n:]), wall, t_wall)
    return ca.Function("wall", [s, wall, t], [F_e], ["s", "wall", "t"], ["F_e"])


def held_torque_ode(pmodel: ArmModel, wall_fn: ca.Function, t, inertial: list) -> ca.Function:
    """The plant's vector field under a torque held over the step (a zero-order hold), against the
    wall's force (``wall_fn``, ``wall_function``'s, or a Function of (s, wall) alone): (s, t, tau,
    wall[, inertial]) -> ds."""
    n = pmodel.params.n
    s = ca.SX.sym("s", 2 * n)
    wall = ca.SX.sym("wall", wall_fn.size1_in(1))
    F_e = wall_fn(s, wall, t) if wall_fn.n_in() == 3 else wall_fn(s, wall)
    q, dq = s[:n], s[n:]
    held = ca.SX.sym("tau", n)
    return ca.Function("plant_ode", [s, t, held, wall] + inertial,
                       [ca.vertcat(dq, pmodel.fd(q, dq, held, F_e, *inertial))],
                       ["s", "t", "tau", "wall"] + ["inertial"] * len(inertial), ["ds"])


def build_plant_step(plant: ArmParams, uncertain_plant: bool = False) -> tuple[ca.Function,
        ca.Function]:
    """The plant alone, as a device sees it: ``plant_sense(s, wall) -> F_e, x, E`` (the wall's
    force, the hand and the plant's energy at s: the sensor reading and the log) and ``plant_step(s,
    tau, wall, h) -> s_next`` (one RK4 step with the torque held, the wall acting at every stage).
    With ``uncertain_plant`` the plant's masses, centres of mass and inertias are a last input of
    both, ``inertial`` (``plant``'s lengths)."""
    model = ArmModel(plant, symbolic_inertia=True) if uncertain_plant else ArmModel(plant)
    n = plant.n
    s, t, h, tau = ca.SX.sym("s", 2 * n), ca.SX.sym("t"), ca.SX.sym("h"), ca.SX.sym("tau", n)
    wall = ca.SX.sym("wall", N_WALL_FORCE)
    inertial = [ca.SX.sym("inertial", 3 * n)] if uncertain_plant else []
    extra = ["inertial"] * uncertain_plant
    q, dq = s[:n], s[n:]
    x = model.fk(q)
    F_e = wall_force_expr(x, ca.mtimes(model.J(q), dq), wall)
    sense = ca.Function("plant_sense", [s, wall, *inertial],
                        [F_e, x, model.energy(q, dq, *inertial)],
                        ["s", "wall", *extra], ["F_e", "x", "E"])
    wall_fn = ca.Function("wall", [s, wall], [F_e])
    s_next = rk4_step(held_torque_ode(model, wall_fn, t, inertial), s, t, h,
                      {"tau": tau, "wall": wall, **dict(zip(extra, inertial))})
    step = ca.Function("plant_step", [s, tau, wall, h, *inertial], [s_next],
                       ["s", "tau", "wall", "h", *extra],
                       ["s_next"], {"cse": True})
    return sense, step
