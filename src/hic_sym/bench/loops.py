"""The loops a user would write instead of ``simulate``: Python RK4 and Python loops over the
compiled one-step Function, through ``casadi.external`` or through the ctypes ``runtime.CFunction``
path. Each returns the (N + 1, 6) state trajectory of the 4-s run."""

from __future__ import annotations

import casadi as ca
import numpy as np

from hic_sym.bench.oracle import reference_at, rk4_loop, wall_force
from hic_sym.control.law import GAIN_NAMES
from hic_sym.sim.closed_loop import param_names
from hic_sym.sim.environment import N_DELAY
from hic_sym.sim.library import c_function

__all__ = ["loop_one_step", "loop_one_step_c", "loop_naive", "loop_naive_c", "tick_controller",
           "tick_torque"]


def loop_one_step(step: ca.Function, s0, N, h, params):
    """A Python loop over the compiled one-step Function (casadi.external, numpy arguments)."""
    s = np.array(s0, dtype=float)
    out = np.empty((N + 1, s.size))
    out[0] = s
    p = [params[n] for n in param_names()]
    past, zero = np.zeros(2 * N_DELAY), np.zeros(2)  # no sensor delay: F_prev is unused; no noise
    for k in range(N):
        # the tank's state: off
        s = np.asarray(step(s, k * h, h, *p, past, zero, np.zeros(3))[0]).ravel()
        out[k + 1] = s
    return out


def loop_one_step_c(s0, N, h, params):
    """A Python loop over the compiled one-step Function through ``runtime.CFunction`` (ctypes,
    parameters set once, the state and time each step)."""
    step = c_function("hic_step")
    step(**params)
    s = np.array(s0, dtype=float)
    out = np.empty((N + 1, s.size))
    out[0] = s
    for k in range(N):
        s = step(s=s, t=k * h, h=h)["s_next"].copy()
        out[k + 1] = s
    return out


def loop_naive(ctrl: ca.Function, fk: ca.Function, J: ca.Function, fd: ca.Function, s0, N, h,
               params):
    """The naive way: a Python RK4 loop calling the compiled controller and model once per stage."""
    gains = {k: params[k] for k in GAIN_NAMES}

    def deriv(s, t):
        q, dq = s[:3], s[3:]
        x = np.asarray(fk(q)).ravel()
        dx = np.asarray(J(q)) @ dq
        F_e = wall_force(x, dx, params["wall"])
        x_d, dx_d, ddx_d, F_d = reference_at(t, params["ref"])
        tau = ctrl(q=q, dq=dq, x_d=x_d, dx_d=dx_d, ddx_d=ddx_d, F_d=F_d, F_e=F_e, **gains)["tau"]
        return np.concatenate([dq, np.asarray(fd(q, dq, tau, F_e)).ravel()])

    return rk4_loop(s0, N, h, deriv)


def loop_naive_c(s0, N, h, params):
    """The naive loop of ``loop_naive``, with the controller and the model through
    ``runtime.CFunction`` (the ~2 us ctypes path the README shows) instead of
    ``casadi.external``."""
    torque = tick_torque(params)
    fk, J, fd = (c_function(f"hic_{k}") for k in ("fk", "J", "fd"))

    def deriv(s, t):
        q, dq = s[:3], s[3:]
        x = fk(q=q)["x"].copy()
        dx = J(q=q)["J"].T @ dq  # a (2, 3) output comes back as its (3, 2) column-major buffer
        F_e = wall_force(x, dx, params["wall"])
        return np.concatenate([dq, fd(q=q, dq=dq, tau=torque(q, dq, t, F_e), F_e=F_e)["ddq"]])

    return rk4_loop(s0, N, h, deriv)


def tick_controller(params):
    """Our compiled controller through the ctypes path, its gains preset from ``params``."""
    tick = c_function("hic_controller")
    for k in GAIN_NAMES:
        tick.inputs[k][:] = params[k]
    return tick


def tick_torque(params):
    """``tick_controller`` as ``oracle.closed_loop_field``'s controller: torque(q, dq, t, F_e),
    the references from ``params["ref"]``. The torque it returns is the tick's output buffer, which
    its next call overwrites."""
    tick = tick_controller(params)

    def torque(q, dq, t, F_e):
        x_d, dx_d, ddx_d, F_d = reference_at(t, params["ref"])
        return tick(q=q, dq=dq, x_d=x_d, dx_d=dx_d, ddx_d=ddx_d, F_d=F_d, F_e=F_e)["tau"]

    return torque
