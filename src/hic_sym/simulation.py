"""The closed loop as CasADi Functions: plant + controller + wall + references, a fixed-step RK4 step
written in CasADi, and the whole horizon as one Function (``mapaccum``), so that the generated code does
not grow with the number of steps.

The state is s = (q, dq). At every RK4 stage the wall's force is computed from the plant's hand at the
stage state, the controller is evaluated with that force as its measurement, and the plant's forward
dynamics give ddq. The controller and the plant each have their own ``ArmParams``, so a study can
give the plant a mismatched model.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .controller import GAIN_NAMES, _gain_symbols, _scalar_default, controller_expr
from .environment import N_WALL, wall_force_expr
from .model import ArmModel
from .params import ArmParams, ControllerGains
from .trajectories import N_REF, reference_expr

__all__ = ["ClosedLoop", "build_closed_loop", "build_horizon", "rk4_step", "build_free_step",
           "PARAM_NAMES", "LOG_NAMES"]

PARAM_NAMES = GAIN_NAMES + ("wall", "ref")
LOG_NAMES = ("x", "x_d", "F_e", "F_d", "tau", "Phi", "z", "fault", "E")


def _param_defaults(n: int) -> list[float]:
    """default_in for PARAM_NAMES: the paper's gains; wall and reference have no uniform default (0)."""
    gains = ControllerGains.paper(n)
    return [_scalar_default(gains, k) for k in GAIN_NAMES] + [0.0, 0.0]


def rk4_step(ode: ca.Function, s, t, h, p: dict):
    """One classical RK4 step of ``ode(s, t, **p) -> ds``, called with named arguments."""
    k1 = ode(s=s, t=t, **p)["ds"]
    k2 = ode(s=s + 0.5 * h * k1, t=t + 0.5 * h, **p)["ds"]
    k3 = ode(s=s + 0.5 * h * k2, t=t + 0.5 * h, **p)["ds"]
    k4 = ode(s=s + h * k3, t=t + h, **p)["ds"]
    return s + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


@dataclass(frozen=True)
class ClosedLoop:
    """The closed loop's Functions (all SX).

    - ``ode(s, t, params...) -> ds``
    - ``log(s, t, params...) -> x, x_d, F_e, F_d, tau, Phi, z, fault, E``: what is logged at a state
      (E is the plant's energy T + V, without the wall's).
    - ``step(s, t, h, params...) -> s_next, x, x_d, F_e, F_d, tau, Phi, z, fault, E``: one RK4 step,
      with the log at the step's initial state.
    """

    ode: ca.Function
    log: ca.Function
    step: ca.Function
    n: int


def build_closed_loop(ctrl: ArmParams | None = None, plant: ArmParams | None = None) -> ClosedLoop:
    ctrl = ArmParams.paper() if ctrl is None else ctrl
    plant = ctrl if plant is None else plant
    if plant.n != ctrl.n:
        raise ValueError(f"plant has {plant.n} joints but the controller's model has {ctrl.n}")
    n = ctrl.n
    cmodel = ArmModel(ctrl)
    pmodel = cmodel if plant == ctrl else ArmModel(plant)

    s = ca.SX.sym("s", 2 * n)
    t = ca.SX.sym("t")
    h = ca.SX.sym("h")
    g = _gain_symbols(n)
    wall = ca.SX.sym("wall", N_WALL)
    ref = ca.SX.sym("ref", N_REF)
    params = {**g, "wall": wall, "ref": ref}
    p_in = [params[k] for k in PARAM_NAMES]

    q, dq = s[:n], s[n:]
    x_true = pmodel.fk(q)
    dx_true = ca.mtimes(pmodel.J(q), dq)
    F_e = wall_force_expr(x_true, dx_true, wall)
    x_d, dx_d, ddx_d, F_d = reference_expr(ref, t)
    tau, _ddq_cmd, _x, _dx, Phi, z, fault, _w = controller_expr(cmodel, q, dq, x_d, dx_d, ddx_d, F_d, F_e, g)
    ddq = pmodel.fd(q, dq, tau, F_e)
    E = pmodel.energy(q, dq)

    ode = ca.Function("ode", [s, t] + p_in, [ca.vertcat(dq, ddq)], ["s", "t", *PARAM_NAMES], ["ds"])
    log_out = [x_true, x_d, F_e, F_d, tau, Phi, z, fault, E]
    log = ca.Function("log", [s, t] + p_in, log_out, ["s", "t", *PARAM_NAMES], list(LOG_NAMES))
    s_next = rk4_step(ode, s, t, h, params)
    step = ca.Function(
        "step", [s, t, h] + p_in, [s_next] + log_out, ["s", "t", "h", *PARAM_NAMES],
        ["s_next", *LOG_NAMES], {"cse": True, "default_in": [0.0, 0.0, 0.0] + _param_defaults(n)},
    )
    return ClosedLoop(ode=ode, log=log, step=step, n=n)


def build_horizon(loop: ClosedLoop, N: int, name: str = "horizon") -> ca.Function:
    """N steps as one Function: (s0, h, params...) -> s (2n x N+1), and each log (. x N+1).

    Column k is the state at t = k h and what is logged there; t = N h is the end. Inside, the step
    is repacked with a two-input interface, accumulator (s, k) and one parameter vector (h and the
    gains, wall and reference), so that ``mapaccum``'s tower of nested loops passes few pointers and
    t = k h is exact at every step.
    """
    if int(N) != N or N < 1:
        raise ValueError(f"N must be a positive whole number of steps, got {N!r}")
    N = int(N)
    n = loop.n
    sizes = [loop.step.size1_in(k) for k in PARAM_NAMES]
    xk = ca.SX.sym("xk", 2 * n + 1)
    p = ca.SX.sym("p", 1 + sum(sizes))
    split = np.cumsum([1] + sizes).tolist()
    h = p[0]
    pv = [p[a:b] for a, b in zip(split[:-1], split[1:])]
    out = loop.step(xk[: 2 * n], xk[2 * n] * h, h, *pv)
    packed = ca.Function("tick", [xk, p], [ca.vertcat(out[0], xk[2 * n] + 1), ca.vertcat(*out[1:])],
                         ["xk", "p"], ["xk_next", "log"], {"cse": True})

    s0 = ca.MX.sym("s0", 2 * n)
    hm = ca.MX.sym("h")
    p_in = [ca.MX.sym(k, loop.step.size_in(k)) for k in PARAM_NAMES]
    pm = ca.vertcat(hm, *p_in)
    X, L = packed.mapaccum("steps", N)(ca.vertcat(s0, 0), pm)
    final = loop.log(X[: 2 * n, -1], N * hm, *p_in)
    L = ca.horzcat(L, ca.vertcat(*final))
    rows = np.cumsum([0] + [loop.log.size1_out(i) for i in range(loop.log.n_out())]).tolist()
    logs = [L[a:b, :] for a, b in zip(rows[:-1], rows[1:])]
    s_all = ca.horzcat(s0, X[: 2 * n, :])
    return ca.Function(
        name, [s0, hm] + p_in, [s_all] + logs, ["s0", "h", *PARAM_NAMES], ["s", *LOG_NAMES],
        {"default_in": [0.0, 0.0] + _param_defaults(n)},
    )


def build_free_step(params: ArmParams) -> ca.Function:
    """The bare plant's RK4 step with tau = 0 and F_e = 0: (s, h) -> s_next (for energy checks)."""
    model = ArmModel(params)
    n = params.n
    s = ca.SX.sym("s", 2 * n)
    t = ca.SX.sym("t")
    h = ca.SX.sym("h")
    ddq = model.fd(s[:n], s[n:], ca.SX.zeros(n), ca.SX.zeros(2))
    ode = ca.Function("free_ode", [s, t], [ca.vertcat(s[n:], ddq)], ["s", "t"], ["ds"])
    return ca.Function("free_step", [s, h], [rk4_step(ode, s, t, h, {})], ["s", "h"], ["s_next"])
