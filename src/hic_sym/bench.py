"""Benchmarks: generated against interpreted code, and against what a user would write instead.

Every case returns the trajectory (or output) it computed, and is checked against the reference (the
compiled full-horizon run) before it is timed. ``hic-sym bench`` times all cases side by side in one
run; the pytest-benchmark files in ``benchmarks/`` reuse the same cases.

Peers (optional extra ``bench``): Pinocchio's ABA in a Python RK4 loop, and MuJoCo with
``integrator="RK4"``, each with our compiled controller (through ``runtime.CFunction``) or with a
numpy port of the law, the controller evaluated at every RK4 stage as in our closed loop.
"""

from __future__ import annotations

import functools
import itertools
import statistics
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from . import codegen
from .api import c_function, compiled, controller, horizon_function, simulate
from .controller import GAIN_NAMES
from .params import ArmParams, ControllerGains
from .scenarios import scenario as named_scenario
from .simulation import build_closed_loop, param_names
from .trajectories import reference_expr

__all__ = ["Case", "cases", "measure", "run", "NumpyController", "op_counts"]


@dataclass
class Case:
    """A timed computation: ``fn()`` returns what it computed; ``check(result)`` asserts it is right
    and returns its largest deviation from a reference computed by another path (named by
    ``reference``). A case that cannot run here has ``skip``, the reason, and no ``fn``."""

    name: str
    group: str
    fn: Callable[[], object] | None
    check: Callable[[object], float] | None
    reference: str = ""
    skip: str | None = None


# --------------------------------------------------------------------------- the closed-loop inputs


def _inputs(name: str, jla: bool):
    sc = named_scenario(name, jla)
    n = 3
    gains = ControllerGains(S=sc.S, jla=1.0 if jla else 0.0, W_v=(20.0,) * n)
    params = {k: np.atleast_1d(np.asarray(getattr(gains, k), dtype=float)) for k in GAIN_NAMES}
    params["wall"] = np.array([sc.wall.y_wall, sc.wall.K_e, sc.wall.B_e])
    params["ref"] = sc.ref.vector()
    params["F_delay"] = np.zeros(1)
    s0 = np.concatenate([sc.q0, sc.dq0])
    N = round(sc.T / sc.h)
    return sc, gains, params, s0, N


def _reference(t, x):
    """x_d, dx_d, ddx_d, F_d at t as numpy arrays (trajectories.reference_expr on numbers)."""
    return reference_expr(x, t)


def _wall(x, dx, wall):
    y_wall, K_e, B_e = wall
    p = y_wall - x[1]
    f = max(K_e * p - B_e * dx[1], 0.0) if p > 0 else 0.0
    return np.array([0.0, -f])


# --------------------------------------------------------------------------- a numpy port of the law


class NumpyController:
    """The HIC + DLS + JLA law (without the safety layer) in numpy, as a user would port it: planar
    kinematics by hand, M and C dq from the peer engine, and the additional task's derivatives in
    closed form. Checked against ``hic_controller`` in the tests."""

    def __init__(self, params: ArmParams, gains: ControllerGains):
        self.l = np.asarray(params.lengths)
        self.mid = 0.5 * (np.asarray(params.q_min) + np.asarray(params.q_max))
        self.range = np.asarray(params.q_max) - np.asarray(params.q_min)
        self.n = params.n
        self.g = gains

    def kinematics(self, q, dq):
        th, dth = np.cumsum(q), np.cumsum(dq)
        c, s = np.cos(th), np.sin(th)
        x = np.array([self.l @ c, self.l @ s])
        # column i of J is the vector from joint i to the hand, turned by +90 deg
        rx, ry = np.cumsum((self.l * c)[::-1])[::-1], np.cumsum((self.l * s)[::-1])[::-1]
        J = np.vstack([-ry, rx])
        Jdot_dq = -np.array([np.sum(self.l * dth**2 * c), np.sum(self.l * dth**2 * s)])
        return x, J, Jdot_dq

    def task(self, q, dq):
        """z = N_e . grad Phi, its gradient J_c and dJ_c/dt dq, in closed form (see controller.py)."""
        l1, l2, l3 = self.l
        k = 2.0 / (self.n * self.range**2)
        g = k * (q - self.mid)
        phi = np.array([q[2], q[1] + q[2], q[1]])
        dphi = np.array([dq[2], dq[1] + dq[2], dq[1]])
        Dphi = np.array([[0, 0, 1.0], [0, 1.0, 1.0], [0, 1.0, 0]])
        u = np.array([l2 * l3 * (g[0] - g[1]), l1 * l3 * (g[2] - g[1]), l1 * l2 * g[2]])
        Du = np.array([[l2 * l3 * k[0], -l2 * l3 * k[1], 0], [0, -l1 * l3 * k[1], l1 * l3 * k[2]],
                       [0, 0, l1 * l2 * k[2]]])
        du = Du @ dq
        sp, cp = np.sin(phi), np.cos(phi)
        z = float(sp @ u)
        J_c = (cp * u) @ Dphi + sp @ Du
        Jcdot_dq = float(np.sum(-sp * u * dphi**2 + 2 * cp * dphi * du))
        return z, J_c, Jcdot_dq

    def __call__(self, q, dq, x_d, dx_d, ddx_d, F_d, F_e, M, h):
        """(tau, ddq_cmd) for the state, references and measured force, given M(q) and h = C dq + G."""
        g = self.g
        S = np.asarray(g.S)
        x, J, Jdot_dq = self.kinematics(q, dq)
        dx = J @ dq
        ddx = S * ddx_d - (np.asarray(g.B_d) * (dx - S * dx_d) + np.asarray(g.K_d) * S * (x - x_d)
                           - (1 - S) * F_d + F_e) / np.asarray(g.M_d)
        z, J_c, Jcdot_dq = self.task(q, dq)
        ddz = -(g.B_z * (J_c @ dq) + g.K_z * z) / g.M_z
        W_e, W_c = np.asarray(g.W_e), g.W_c * g.jla
        A = J.T @ (W_e[:, None] * J) + W_c * np.outer(J_c, J_c) + np.diag(g.W_v)
        b = J.T @ (W_e * (ddx - Jdot_dq)) + J_c * (W_c * (ddz - Jcdot_dq))
        ddq = np.linalg.solve(A, b)
        return M @ ddq + h + J.T @ F_e, ddq


# --------------------------------------------------------------------------- Python loops


def _rk4_loop(s0, N, h, deriv):
    s = np.array(s0, dtype=float)
    out = np.empty((N + 1, s.size))
    out[0] = s
    for k in range(N):
        t = k * h
        k1 = deriv(s, t)
        k2 = deriv(s + 0.5 * h * k1, t + 0.5 * h)
        k3 = deriv(s + 0.5 * h * k2, t + 0.5 * h)
        k4 = deriv(s + h * k3, t + h)
        s = s + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        out[k + 1] = s
    return out


def loop_one_step(step: ca.Function, s0, N, h, params):
    """A Python loop over the compiled one-step Function (casadi.external, numpy arguments)."""
    s = np.array(s0, dtype=float)
    out = np.empty((N + 1, s.size))
    out[0] = s
    p = [params[n] for n in param_names()]
    zero = np.zeros(2)  # no sensor delay: F_prev is unused; no noise
    for k in range(N):
        s = np.asarray(step(s, k * h, h, *p, zero, zero)[0]).ravel()
        out[k + 1] = s
    return out


def loop_naive(ctrl: ca.Function, fk: ca.Function, J: ca.Function, fd: ca.Function, s0, N, h, params):
    """The naive way: a Python RK4 loop calling the compiled controller and model once per stage."""
    gains = {k: params[k] for k in GAIN_NAMES}

    def deriv(s, t):
        q, dq = s[:3], s[3:]
        x = np.asarray(fk(q)).ravel()
        dx = np.asarray(J(q)) @ dq
        F_e = _wall(x, dx, params["wall"])
        x_d, dx_d, ddx_d, F_d = _reference(t, params["ref"])
        tau = ctrl(q=q, dq=dq, x_d=x_d, dx_d=dx_d, ddx_d=ddx_d, F_d=F_d, F_e=F_e, **gains)["tau"]
        return np.concatenate([dq, np.asarray(fd(q, dq, tau, F_e)).ravel()])

    return _rk4_loop(s0, N, h, deriv)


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


def loop_naive_c(s0, N, h, params):
    """The naive loop of ``loop_naive``, with the controller and the model through ``runtime.CFunction``
    (the ~2 us ctypes path the README shows) instead of ``casadi.external``."""
    ctrl = _tick_controller(params)
    fk, J, fd = (c_function(f"hic_{k}") for k in ("fk", "J", "fd"))

    def deriv(s, t):
        q, dq = s[:3], s[3:]
        x = fk(q=q)["x"].copy()
        dx = J(q=q)["J"].T @ dq  # a (2, 3) output comes back as its (3, 2) column-major buffer
        F_e = _wall(x, dx, params["wall"])
        x_d, dx_d, ddx_d, F_d = _reference(t, params["ref"])
        tau = ctrl(q=q, dq=dq, x_d=x_d, dx_d=dx_d, ddx_d=ddx_d, F_d=F_d, F_e=F_e)["tau"]
        return np.concatenate([dq, fd(q=q, dq=dq, tau=tau, F_e=F_e)["ddq"]])

    return _rk4_loop(s0, N, h, deriv)


def loop_numpy_reference(s0, N, h, params, gains: ControllerGains):
    """The reference trajectory for the horizon cases, by a path that shares no generated code with
    them: Pinocchio's ABA and the numpy law if Pinocchio is installed, else the numpy law with our
    model's interpreted M, h and J. Returns (trajectory, what it is)."""
    try:
        import pinocchio  # noqa: F401
    except ImportError:
        pass
    else:
        return loop_pinocchio(s0, N, h, params, gains, True), "Pinocchio ABA + numpy law"
    return _rk4_loop(s0, N, h, _numpy_deriv(ArmParams.paper(), gains, params)), "numpy law + interpreted model"


def _tick_controller(params):
    """Our compiled controller through the ctypes path, parameters preset."""
    tick = c_function("hic_controller")
    for k in GAIN_NAMES:
        tick.inputs[k][:] = params[k]
    return tick


def pinocchio_model(p: ArmParams):
    """The arm in Pinocchio: (model, data, hand frame id); Ixx, Iyy do not act in the plane."""
    import pinocchio as pin

    model = pin.Model()
    parent, placement = 0, pin.SE3.Identity()
    for i in range(p.n):
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"j{i + 1}")
        I_c = np.diag([p.inertias[i] + 1e-3, p.inertias[i] + 1e-3, p.inertias[i]])
        model.appendBodyToJoint(jid, pin.Inertia(p.masses[i], np.array([p.com[i], 0, 0]), I_c), pin.SE3.Identity())
        placement, parent = pin.SE3(np.eye(3), np.array([p.lengths[i], 0, 0])), jid
    hand = model.addFrame(pin.Frame("hand", parent, 0, placement, pin.FrameType.OP_FRAME))
    model.gravity.linear = np.array([0, -p.gravity, 0])
    return model, model.createData(), hand


def loop_pinocchio(s0, N, h, params, gains: ControllerGains, numpy_controller: bool):
    """Pinocchio's ABA in a Python RK4 loop, the controller evaluated at each stage from Python."""
    import pinocchio as pin

    p = ArmParams.paper()
    model, data, hand = pinocchio_model(p)
    npc = NumpyController(p, gains)
    tick = None if numpy_controller else _tick_controller(params)
    W = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def deriv(s, t):
        q, dq = s[:3], s[3:]
        pin.computeJointJacobians(model, data, q)
        pin.framesForwardKinematics(model, data, q)
        x = data.oMf[hand].translation[:2]
        J = pin.getFrameJacobian(model, data, hand, W)[:2]
        F_e = _wall(x, J @ dq, params["wall"])
        x_d, dx_d, ddx_d, F_d = _reference(t, params["ref"])
        if tick is None:
            M = pin.crba(model, data, q)
            M = np.triu(M) + np.triu(M, 1).T
            hb = pin.rnea(model, data, q, dq, np.zeros(3))
            tau, _ = npc(q, dq, x_d, dx_d, ddx_d, F_d, F_e, M, hb)
        else:
            tau = tick(q=q, dq=dq, x_d=x_d, dx_d=dx_d, ddx_d=ddx_d, F_d=F_d, F_e=F_e)["tau"]
        return np.concatenate([dq, pin.aba(model, data, q, dq, tau - J.T @ F_e)])

    return _rk4_loop(s0, N, h, deriv)


def loop_mujoco(s0, N, h, params, gains: ControllerGains, numpy_controller: bool):
    """MuJoCo's RK4, the controller evaluated at every stage from Python (control callback)."""
    import mujoco

    p = ArmParams.paper()
    m = mujoco.MjModel.from_xml_string(p.to_mjcf(h))
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = s0[:3], s0[3:]
    site = m.site("hand").id
    npc = NumpyController(p, gains)
    tick = None if numpy_controller else _tick_controller(params)
    jacp = np.zeros((3, 3))
    Mfull = np.zeros((3, 3))

    def control(m, d):
        q, dq = d.qpos.copy(), d.qvel.copy()
        mujoco.mj_jacSite(m, d, jacp, None, site)
        J = jacp[:2]
        x = d.site_xpos[site][:2]
        F_e = _wall(x, J @ dq, params["wall"])
        x_d, dx_d, ddx_d, F_d = _reference(d.time, params["ref"])
        if tick is None:
            mujoco.mj_fullM(m, d, Mfull)
            tau, _ = npc(q, dq, x_d, dx_d, ddx_d, F_d, F_e, Mfull, d.qfrc_bias.copy())
        else:
            tau = tick(q=q, dq=dq, x_d=x_d, dx_d=dx_d, ddx_d=ddx_d, F_d=F_d, F_e=F_e)["tau"]
        d.ctrl[:] = tau - J.T @ F_e

    out = np.empty((N + 1, 6))
    out[0] = s0
    mujoco.set_mjcb_control(control)
    try:
        for k in range(N):
            mujoco.mj_step(m, d)
            out[k + 1, :3], out[k + 1, 3:] = d.qpos, d.qvel
    finally:
        mujoco.set_mjcb_control(None)
    return out


# --------------------------------------------------------------------------- cases


def op_counts() -> dict[str, int]:
    """n_instructions after common-subexpression elimination (inputs, outputs and constants
    included) of the controller, of one RK4 step of the HIC + JLA loop (controller at every stage,
    or held: sampling='zoh') with every log and with none, of the full horizon's body per step (the
    parameter-only parts hoisted out of the loop by ``extract_parametric``, counted on their own
    line, once per horizon), and of the step's parts (``op_counts_by_part``)."""
    from .controller import build_controller
    from .simulation import build_horizon

    def cse(f):
        sx = f.sx_in()
        return ca.Function(f.name(), sx, f.call(sx), {"cse": True}).n_instructions()

    def find(fn, name):
        """The Function called ``name`` somewhere inside fn's call tree (mapaccum nests loops)."""
        if fn.name() == name:
            return fn
        if not fn.is_a("MXFunction"):
            return None
        for k in range(fn.n_instructions()):
            if fn.instruction_id(k) == ca.OP_CALL:
                found = find(fn.instruction_MX(k).which_function(), name)
                if found is not None:
                    return found
        return None

    out = {"controller": cse(build_controller())}
    for sampling, label in (("stage", ""), ("zoh", ", sampling='zoh'")):
        loop = build_closed_loop(sampling=sampling)
        horizon = build_horizon(loop, 10)
        out[f"one step{label}"] = cse(loop.step)
        out[f"one step{label}, no logs"] = cse(build_closed_loop(sampling=sampling, logs=()).step)
        out[f"full-horizon body per step{label}"] = cse(find(horizon, "tick"))
        out[f"full-horizon body per step{label}, no logs"] = cse(
            find(build_horizon(build_closed_loop(sampling=sampling, logs=()), 10), "tick"))
        out[f"parameter-only parts{label}, once per horizon"] = cse(find(horizon, "invariants"))
    return {**out, **op_counts_by_part()}


def op_counts_by_part() -> dict[str, int]:
    """SX instructions after cse of the parts of one step of the HIC + JLA loop, each counted alone
    (shared subexpressions are counted in each part that uses them, so the parts add up to more than
    a stage): the plant model (forward dynamics), the paper's law (tau, no safety layer), its
    additional task (z, J_c, dJ_c dq), the safety layer (the controller's tau less the law's), the
    wall and the sensor, and each log the step computes only when asked (the step with it less the
    step without any)."""
    from .controller import STATE_NAMES, additional_task_expr, controller_expr, gain_symbols, law_expr
    from .environment import wall_force_expr
    from .model import ArmModel
    from .params import ArmParams

    P = ArmParams.paper()
    m = ArmModel(P)

    def count(ins, outs):
        return ca.Function("part", ins, outs, {"cse": True}).n_instructions()

    st = {k: ca.SX.sym(k, 3 if k in ("q", "dq") else 2) for k in STATE_NAMES}
    g = gain_symbols(3)
    ins = [st[k] for k in STATE_NAMES] + list(g.values())
    q, dq = st["q"], st["dq"]
    tau = ca.SX.sym("tau", 3)
    law = law_expr(m, q, dq, st["x_d"], st["dx_d"], st["ddx_d"], st["F_d"], st["F_e"], g, g["W_v"], ca.SX.zeros(3))
    full = controller_expr(m, *(st[k] for k in STATE_NAMES), g)
    wall = ca.SX.sym("wall", 3)
    parts = {
        "part: plant model (forward dynamics)": count([q, dq, tau, st["F_e"]], [m.fd(q, dq, tau, st["F_e"])]),
        "part: the paper's law (tau, no safety layer)": count(ins, [law[0]]),
        "part: its additional task (z, J_c, dJ_c dq)": count([q, dq], list(additional_task_expr(P, q, dq, m.J(q)))),
        "part: safety layer (controller's tau less the law's)": count(ins, [full[0]]) - count(ins, [law[0]]),
        "part: wall and sensor": count([q, dq, wall], [wall_force_expr(m.fk(q), ca.mtimes(m.J(q), dq), wall)]),
    }
    bare = build_closed_loop(logs=()).step
    sx = bare.sx_in()
    none = count(sx, bare.call(sx))
    for name in ("Phi", "fault", "E"):
        one = build_closed_loop(logs=(name,)).step
        sx = one.sx_in()
        parts[f"part: log {name} (computed only when asked)"] = count(sx, one.call(sx)) - none
    return parts


def _missing(*modules: str) -> str | None:
    import importlib.util

    gone = [m for m in modules if importlib.util.find_spec(m) is None]
    return f"{', '.join(gone)} not installed (pip install -e '.[bench]')" if gone else None


def cases(name: str = "hic", jla: bool = True, peers: bool = True, python_loops: bool = True,
          tuning: bool = True, explorer: bool = True) -> list[Case]:
    """The benchmark cases for one scenario. Each checks its result against a reference computed by
    another path: the controller and step cases against the numpy law, the compiled horizons against
    the numpy/Pinocchio reference run, the interpreted horizons and the peers against the compiled
    run. Peers that cannot run here are returned as skipped cases, with the reason."""
    sc, gains, params, s0, N = _inputs(name, jla)
    h = sc.h
    P = ArmParams.paper()
    ref = simulate(sc)
    ref_s = np.column_stack([ref.q, ref.dq])
    np_s, np_what = loop_numpy_reference(s0, N, h, params, gains)
    zoh = simulate(sc, sampling="zoh", backend="interpreted")
    zoh_s = np.column_stack([zoh.q, zoh.dq])

    def same_traj(tol, reference, what):
        def check(traj):
            err = np.abs(np.asarray(traj) - reference).max()
            assert err <= tol, f"trajectory differs from {what} by {err:.3g} (tolerance {tol:g})"
            return float(err)
        return check

    # different arithmetic (numpy against generated code), rounding amplified over 4000 steps
    vs_numpy = same_traj(1e-9, np_s, np_what)
    # the same graph, compiled against interpreted: rounding only
    vs_compiled = same_traj(1e-12, ref_s, "the compiled run")

    # one state of the reference run, and the numpy law's torque there
    state = {"q": ref.q[100], "dq": ref.dq[100], "F_e": ref.F_e[100]}
    x_d, dx_d, ddx_d, F_d = _reference(100 * h, params["ref"])
    state.update(x_d=x_d, dx_d=dx_d, ddx_d=ddx_d, F_d=F_d)
    model_M = np.array(_model_fn("M")(state["q"]))
    model_h = np.array(_model_fn("bias")(state["q"], state["dq"])).ravel()
    tau_np, _ = NumpyController(P, gains)(state["q"], state["dq"], x_d, dx_d, ddx_d, F_d, state["F_e"], model_M, model_h)
    gains_in = {k: params[k] for k in GAIN_NAMES}
    np_args = {**state, **gains_in}
    dm_args = {k: ca.DM(v) for k, v in np_args.items()}

    def same_tau(out):
        out = np.asarray(out, dtype=float).ravel()
        # two implementations of the law: rounding of O(10) N m torques through a well-conditioned solve
        np.testing.assert_allclose(out, tau_np, rtol=1e-10, atol=1e-10)
        return float(np.abs(out - tau_np).max())

    interp_ctrl = controller("interpreted")
    ext_ctrl = compiled("hic_controller")
    tick = c_function("hic_controller")
    loop = build_closed_loop()
    step_args = [s0, 0.0, h, *(params[k] for k in param_names()), np.zeros(2), np.zeros(2)]
    step_np = _rk4_loop(s0, 1, h, _numpy_deriv(P, gains, params))[1]
    ext_step = compiled("hic_step")
    c_step = c_function("hic_step")
    c_step(s=s0, t=0.0, h=h, **params)

    def same_step(out):
        out = np.asarray(out, dtype=float).ravel()
        # one RK4 step by numpy and by generated code: rounding of the state (O(1))
        np.testing.assert_allclose(out, step_np, rtol=1e-12, atol=1e-13)
        return float(np.abs(out - step_np).max())

    label = sc.label
    law = "the numpy law"
    out = [
        Case("controller: interpreted SX, numpy args", "controller", lambda: interp_ctrl.call(np_args)["tau"], same_tau, law),
        Case("controller: compiled external, numpy args", "controller", lambda: ext_ctrl.call(np_args)["tau"], same_tau, law),
        Case("controller: compiled external, DM args", "controller", lambda: ext_ctrl.call(dm_args)["tau"], same_tau, law),
        Case("controller: compiled, ctypes tick (runtime.CFunction)", "controller",
             lambda: tick(**np_args)["tau"].copy(), same_tau, law),
        Case("one RK4 step: interpreted SX", "step", lambda: loop.step(*step_args)[0], same_step, law),
        Case("one RK4 step: compiled external", "step", lambda: ext_step(*step_args)[0], same_step, law),
        Case("one RK4 step: compiled, ctypes", "step", lambda: (c_step.eval(), c_step.outputs["s_next"].copy())[1],
             same_step, law),
        Case(f"{label} 4 s: compiled full horizon (simulate)", "horizon",
             lambda: np.column_stack([(r := simulate(sc)).q, r.dq]), vs_numpy, np_what),
        Case(f"{label} 4 s: compiled full horizon, controller held over each step (sampling='zoh')", "horizon",
             lambda: np.column_stack([(r := simulate(sc, sampling="zoh")).q, r.dq]),
             same_traj(1e-12, zoh_s, "the interpreted ZOH run"), "the interpreted ZOH run"),
        Case(f"{label} 4 s: interpreted full horizon", "horizon",
             lambda: np.asarray(horizon_function(N, "interpreted").call({"s0": s0, "h": h, **params})["s"]).T,
             vs_compiled, "the compiled run"),
    ]
    if python_loops:
        fk, J, fd = (compiled(f"hic_{k}") for k in ("fk", "J", "fd"))
        out += [
            Case(f"{label} 4 s: Python loop over compiled one-step, casadi.external", "horizon",
                 lambda: loop_one_step(ext_step, s0, N, h, params), vs_numpy, np_what),
            Case(f"{label} 4 s: Python loop over compiled one-step, ctypes (runtime.CFunction)", "horizon",
                 lambda: loop_one_step_c(s0, N, h, params), vs_numpy, np_what),
            Case(f"{label} 4 s: naive Python RK4, compiled controller + model per stage, casadi.external", "horizon",
                 lambda: loop_naive(ext_ctrl, fk, J, fd, s0, N, h, params), vs_numpy, np_what),
            Case(f"{label} 4 s: naive Python RK4, compiled controller + model per stage, ctypes", "horizon",
                 lambda: loop_naive_c(s0, N, h, params), vs_numpy, np_what),
        ]
    if tuning:
        out += _tuning_cases(sc, label)
    if explorer and name == "hic":
        out += _explorer_cases()
    if peers:
        # different engines and operation orders: rounding, amplified over 4000 steps, stays < 1e-9
        vs_ours = same_traj(1e-8, ref_s, "the compiled run")
        for engine, fn, module in (("Pinocchio ABA", loop_pinocchio, "pinocchio"), ("MuJoCo RK4", loop_mujoco, "mujoco")):
            for numpy_ctrl in (False, True):
                what = "numpy controller" if numpy_ctrl else "our compiled controller (ctypes)"
                case_name = f"{label} 4 s: {engine}, {what}"
                why = _missing(module)
                if why:
                    out.append(Case(case_name, "peer", None, None, skip=why))
                else:
                    out.append(Case(case_name, "peer", (lambda fn=fn, nc=numpy_ctrl: fn(s0, N, h, params, gains, nc)),
                                    vs_ours, "the compiled run"))
    return out


def _explorer_cases() -> list[Case]:
    """The live explorer's update (notebook 00): the compiled run, the blitted redraw, and the PNG
    the widget shows; checked against simulate called directly with the same gains."""
    import matplotlib

    matplotlib.use("Agg")
    from .analysis import tracking_stats
    from .explorer import Explorer

    ex = Explorer("hic")
    moves = itertools.cycle([19.0, 21.0])  # a slider moved back and forth: a new run every call
    direct = {w: tracking_stats(simulate("hic", W_v=(w,) * 3))["e_max"] * 1e3 for w in (19.0, 21.0)}

    def update():
        w = float(next(moves))
        return w, ex.update(W_v=w)["e_max_mm"]

    def update_png():
        w, e = update()
        ex.png()
        return w, e

    def same(out):
        w, e = out
        err = abs(e - direct[w]) / direct[w]
        assert err <= 1e-12, f"the explorer's tracking error differs from simulate's by {err:.3g} (relative)"
        return err

    ref = "simulate called directly (relative)"
    return [Case("explorer update (notebook 00): run + blitted redraw", "explorer", update, same, ref),
            Case("explorer update (notebook 00): run + blitted redraw + PNG for the widget", "explorer", update_png,
                 same, ref)]


def _tuning_cases(sc, label: str) -> list[Case]:
    """The tuning cost, its gradient and a whole nominal tuning run (``hic_sym.tune``)."""
    from . import api
    from . import tuning as tune

    run = api.prepare(sc, sc.jla, {})
    ev = tune.Evaluator(run, 0.5, tune.DEFAULT_WEIGHTS)
    theta = tune.theta_of(run.args)
    J_np, _ = tune.cost_of(simulate(sc), 0.5)
    # central differences of simulate + the numpy cost for three entries (W_v[0], B_d[1], K_d[0])
    probe = {11: "W_v[0]", 5: "B_d[1]", 6: "K_d[0]"}
    fd = {}
    for i in probe:
        d = 1e-4 * theta[i]
        J = []
        for sgn in (1, -1):
            th = theta.copy()
            th[i] += sgn * d
            ov = tune.overrides_of(th, 3)
            J.append(tune.cost_of(simulate(sc, **ov), 0.5)[0])
        fd[i] = (J[0] - J[1]) / (2 * d)

    def same_cost(J):
        J = float(np.asarray(J[0] if isinstance(J, tuple) else J))
        # the same sums in another order: rounding of O(1e3) sums
        assert abs(J - J_np) <= 1e-10 * abs(J_np), f"cost {J!r} differs from numpy's {J_np!r}"
        return abs(J - J_np)

    def same_grad(out):
        J, _, g = out
        dev = same_cost(J)
        for i, name in probe.items():
            # central differences with d = 1e-4 g: truncation and rounding ~1e-8 relative
            assert abs(g[i] - fd[i]) <= 1e-6 * abs(fd[i]), f"dJ/d{name} = {g[i]!r}, central difference {fd[i]!r}"
            dev = max(dev, abs(g[i] - fd[i]))
        return float(dev)

    def tuned():
        r = tune.tune(sc, sc.jla)
        return r, simulate(sc, **r.overrides)

    def tuned_ok(out):
        r, rerun = out
        m = tune.run_metrics(rerun, r.t_settle)
        assert r.success, r.status
        assert m["rms_position_mm"] <= 0.1 and m["rms_force_N"] <= 0.1, m
        return float(tune.cost_of(rerun, r.t_settle)[0] - r.cost_after)

    return [
        Case(f"{label} 4 s: tuning cost, compiled (hic_tune_cost)", "tune", lambda: ev.cost(theta), same_cost,
             "numpy cost of simulate"),
        Case(f"{label} 4 s: tuning cost + AD gradient, compiled (hic_tune_grad)", "tune", lambda: ev.grad(theta),
             same_grad, "numpy cost; central differences of simulate"),
        Case(f"{label}: nominal tuning run to IPOPT's convergence (hic_sym.tune, W_v, B_d, K_d, M_d)", "tune", tuned,
             tuned_ok, "re-simulated tuned gains (bars: RMS <= 0.1 mm and 0.1 N)"),
    ]


@functools.cache
def _model_fn(name: str) -> ca.Function:
    from .model import ArmModel

    return ArmModel(ArmParams.paper()).functions[name]


def _numpy_deriv(p: ArmParams, gains: ControllerGains, params):
    """The closed loop's vector field with the numpy law and numpy kinematics; M and h from the model."""
    npc = NumpyController(p, gains)

    def deriv(s, t):
        q, dq = s[:3], s[3:]
        x, J, _ = npc.kinematics(q, dq)
        F_e = _wall(x, J @ dq, params["wall"])
        M, hb = np.array(_model_fn("M")(q)), np.array(_model_fn("bias")(q, dq)).ravel()
        tau, _ = npc(q, dq, *_reference(t, params["ref"]), F_e, M, hb)
        return np.concatenate([dq, np.linalg.solve(M, tau - J.T @ F_e - hb)])

    return deriv


def measure(fn: Callable[[], object], min_time: float = 0.5, min_repeats: int = 5, max_repeats: int = 2000):
    """Time fn() repeatedly: (median, min, max) in seconds and the number of repeats."""
    times = []
    start = time.perf_counter()
    while len(times) < max_repeats and (len(times) < min_repeats or time.perf_counter() - start < min_time):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times), max(times), len(times)


def _fmt(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:.2f} µs"
    if seconds < 1:
        return f"{seconds * 1e3:.3f} ms"
    return f"{seconds:.3f} s"


def c_floor(repeats: int = 200, flags: list[str] | None = None, rounds: int = 1) -> dict:
    """The C floor of ``simulate("hic", jla=True)``: ``firmware/horizon_floor.c`` calls the generated
    ``hic_horizon`` linked into the program (no shared library, no Python) on the inputs simulate
    passes, ``repeats`` times a round; between rounds ``simulate("hic", jla=True)`` itself is timed
    as many times, so that both see the same state of a shared machine. Returns the floor's median
    and min (s), simulate's median over the same rounds, the flags, and the final state's sum
    checked against simulate's (ValueError if they differ beyond rounding)."""
    import os
    import tempfile

    from .api import c_function, prepare
    from .target import FIRMWARE

    p = prepare("hic", True, {})
    cf = c_function("hic_horizon", p.config)
    cf.set(**p.args)
    flags = [*codegen.user_cflags(), "-std=c99"] if flags is None else list(flags)
    gen = codegen.config_dir(p.config)
    ref = simulate("hic", jla=True)
    floor, sim = [], []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with open(tmp / "inputs.bin", "wb") as f:
            for name in cf.names_in:
                f.write(np.ascontiguousarray(cf.inputs[name], dtype=np.float64).tobytes())
        exe = tmp / "floor"
        cmd = [os.environ.get("CC", "cc"), *flags, f"-DHIC_FLOOR_REPEATS={int(repeats)}", f"-I{gen}",
               str(FIRMWARE / "horizon_floor.c"), str(gen / "hic_closed_loop.c"), "-o", str(exe), "-lm"]
        build = subprocess.run(cmd, capture_output=True, text=True)
        if build.returncode != 0:
            raise codegen.BuildError(f"{' '.join(cmd)} failed:\n{build.stderr.strip()}")
        for _ in range(int(rounds)):
            run = subprocess.run([str(exe), str(tmp / "inputs.bin")], capture_output=True, text=True, timeout=600)
            if run.returncode != 0 or not run.stdout.strip().endswith("OK"):
                raise codegen.BuildError(f"the C floor program failed: {run.stdout}{run.stderr}")
            out = {line.split()[0]: line.split()[1] for line in run.stdout.splitlines() if " " in line}
            floor.append((int(out["median"]) * 1e-9, int(out["min"]) * 1e-9))
            for _ in range(int(repeats)):
                t0 = time.perf_counter()
                simulate("hic", jla=True)
                sim.append(time.perf_counter() - t0)
    expected = float(ref.q[-1].sum() + ref.dq[-1].sum())
    check = float(out["check"])
    if abs(check - expected) > 1e-9 * max(1.0, abs(expected)):
        raise ValueError(f"the C floor's final state ({check!r}) is not simulate's ({expected!r})")
    return {"median": statistics.median(m for m, _ in floor), "min": min(lo for _, lo in floor), "flags": flags,
            "deviation": abs(check - expected), "simulate": statistics.median(sim), "rounds": int(rounds)}


def c_floor_table(quick: bool = False) -> list[str]:
    """simulate's time against the C floor (``c_floor``), interleaved in rounds in the same run."""
    try:
        f = c_floor(40 if quick else 100, rounds=2 if quick else 5)
    except (codegen.BuildError, ValueError, OSError, subprocess.TimeoutExpired) as exc:
        return [f"C floor: skipped: {str(exc).splitlines()[0]}"]
    return ["The C floor: the generated hic_horizon linked into a C program (no shared library, no Python), "
            f"the same inputs as simulate, {' '.join(f['flags'])}; its final state checked against simulate's "
            f"(deviation {f['deviation']:.1e}); {f['rounds']} rounds, each the floor program then as many "
            "`simulate(\"hic\", jla=True)` calls:", "",
            "| case | median | min | simulate / floor |", "| --- | ---: | ---: | ---: |",
            f"| hic_jla 4 s: C floor | {_fmt(f['median'])} | {_fmt(f['min'])} | |",
            f"| hic_jla 4 s: simulate(\"hic\", jla=True), between the floor's rounds | {_fmt(f['simulate'])} | | "
            f"{f['simulate'] / f['median']:.3f} |"]


def tick_timing_table(quick: bool = False) -> list[str]:
    """The host's worst case for one hic_tick, both builds (``target.host_tick_timing``): 10^6 ticks
    (10^5 with ``quick``), half recorded, half random with NaN and Inf; Markdown lines."""
    import tempfile

    from . import target

    ticks = 100_000 if quick else 1_000_000
    lines = [f"hic_tick on the host, {ticks} ticks each timed alone (clock_gettime, its own cost included), "
             "half replaying the recorded run, half random with NaN or Inf in one input entry in eight; "
             "built without -fPIC. The max includes the OS preempting the process (a shared VM, not a real-time kernel):", "",
             "| build | inputs | median | p99.9 | max | flags |", "| --- | --- | ---: | ---: | ---: | --- |"]
    with tempfile.TemporaryDirectory() as tmp:
        for double in (True, False):
            try:
                t = target.host_tick_timing(Path(tmp), double=double, ticks=ticks)
            except (codegen.BuildError, OSError, subprocess.TimeoutExpired) as exc:
                lines.append(f"| {'double' if double else 'float32'} | skipped: {str(exc).splitlines()[0]} | | | | |")
                continue
            for what in ("recorded", "random", "all"):
                med, p999, mx = getattr(t, what)
                lines.append(f"| {t.build} | {what} | {med} ns | {p999} ns | {mx} ns | {' '.join(t.flags[:1])} |")
            lines.append(f"| {t.build} | clock alone | {t.clock[0]} ns | {t.clock[1]} ns | {t.clock[2]} ns | |")
    return lines


SWEEP_SPEC = {"scenario": "hic", "chunk": 100, "seed": 1,
              "vary": {"mass_scale": {"dist": "uniform", "low": 1.0, "high": 1.5},
                       "K_e": {"dist": "loguniform", "low": 1e3, "high": 1e5},
                       "noise_sigma": {"dist": "uniform", "low": 0.0, "high": 1.0},
                       "W_v": {"dist": "loguniform", "low": 0.1, "high": 20.0}}}


def sweep_throughput(runs: int = 2000) -> dict:
    """Runs a second of the 4-s HIC Monte Carlo (patient mass, wall, sensor noise, W_v): in this
    process without Dask, and on local Dask clusters of 1 and 2 worker processes (one thread each),
    each after a warm-up sweep that loads the library on every worker; the tables are checked equal."""
    import shutil
    import tempfile

    from . import sweep

    spec = sweep.load_spec({**SWEEP_SPEC, "runs": runs})
    out: dict = {"runs": runs}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        sweep.sweep(spec, tmp / "serial")
        out["serial"] = runs / (time.perf_counter() - t0)
        reference = sweep.read_results(tmp / "serial")
        try:
            import distributed  # noqa: F401
        except ImportError:
            out["skip"] = 'Dask is not installed (pip install -e ".[dask]")'
            return out
        for n in (1, 2):
            cluster, client = sweep.local_cluster(n)
            try:
                warm = sweep.load_spec({**SWEEP_SPEC, "runs": 200 * n, "seed": 2})
                sweep.sweep(warm, tmp / f"warm{n}", executor=client)
                t0 = time.perf_counter()
                sweep.sweep(spec, tmp / f"dask{n}", executor=client)
                out[n] = runs / (time.perf_counter() - t0)
                got = sweep.read_results(tmp / f"dask{n}")
                for k in reference:
                    if not np.array_equal(reference[k], got[k]):
                        raise AssertionError(f"the {n}-worker sweep differs from the serial one in {k}")
            finally:
                client.close()
                cluster.close()
            shutil.rmtree(tmp / f"dask{n}", ignore_errors=True)
    return out


def sweep_throughput_table(quick: bool = False) -> list[str]:
    t = sweep_throughput(600 if quick else 2000)
    lines = [f"Sweep throughput, the 4-s HIC Monte Carlo (bench.SWEEP_SPEC), {t['runs']} runs, chunks of 100, "
             "each table checked equal to the serial one:", "",
             "| executor | runs/s | ratio to 1 worker |", "| --- | ---: | ---: |",
             f"| this process, no Dask (1 thread) | {t['serial']:.0f} | |"]
    if "skip" in t:
        return lines + [f"| Dask | skipped: {t['skip']} | |"]
    for n in (1, 2):
        lines.append(f"| Dask LocalCluster, {n} worker{'s' if n > 1 else ''} | {t[n]:.0f} | {t[n] / t[1]:.2f} |")
    per_core_hour = t[1] * 3600
    lines += ["", f"At {t[1]:.0f} runs/s a worker: {per_core_hour:,.0f} runs an hour a core; a 10^6-run study takes "
              f"{1e6 / t[1] / 60:.0f} min on 1 worker, {1e6 / t[1] / 60 / 8:.1f} min on 8, {1e6 / t[1] / 60 / 64:.1f} min "
              "on 64 (if the scaling measured on 2 holds)."]
    return lines


BASE_CASE = "hic_jla 4 s: compiled full horizon (simulate)"


def run(out_dir: Path | None = None, peers: bool = True, quick: bool = False, only: str | None = None) -> list[dict]:
    """Check and time every case (or those whose name contains ``only``, and the compiled full
    horizon the ratios refer to), side by side; print one table; write bench.md and bench.png."""
    import platform

    rows = []
    all_cases = cases("hic", True, peers=peers) + [c for c in cases("ic", True, peers=False, python_loops=False,
                                                                    tuning=False) if c.group == "horizon"]
    if only is not None:
        all_cases = [c for c in all_cases if only in c.name or c.name == BASE_CASE]
    runnable = [c for c in all_cases if c.skip is None]
    deviation = {case.name: case.check(case.fn()) for case in runnable}
    for case in all_cases:
        if case.skip is not None:
            rows.append({"case": case.name, "group": case.group, "skip": case.skip})
            continue
        slow = case.group in ("peer",) or "Python" in case.name or "tuning run" in case.name
        med, lo, hi, n = measure(case.fn, min_time=0.0 if (slow or quick) else 0.5,
                                 min_repeats=3 if slow else 20)
        rows.append({"case": case.name, "group": case.group, "median": med, "min": lo, "max": hi, "n": n,
                     "deviation": deviation[case.name], "reference": case.reference, "skip": None})
    base = next(r["median"] for r in rows if r["case"] == BASE_CASE)
    for r in rows:
        if r["skip"] is None:
            r["ratio"] = r["median"] / base
    machine = f"{platform.processor() or platform.machine()}, {platform.system()}, Python {platform.python_version()}"
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name"))
        import os
        machine = f"{cpu} ({os.cpu_count()} cores), {platform.system()}, Python {platform.python_version()}"
    except (OSError, StopIteration):
        pass
    ops = op_counts()
    lines = [f"Machine: {machine}. Median, min and max of n runs, measured side by side in one run; "
             "ratio = median / median of the compiled full HIC+JLA horizon; deviation = largest difference "
             "(tau in N m, or the state trajectory) from the reference named, computed by another path and "
             "checked before timing.", "",
             "| case | median | min | max | n | ratio | deviation | against |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for r in rows:
        if r["skip"] is not None:
            lines.append(f"| {r['case']} | skipped: {r['skip']} | | | | | | |")
            continue
        lines.append(f"| {r['case']} | {_fmt(r['median'])} | {_fmt(r['min'])} | {_fmt(r['max'])} | {r['n']} | "
                     f"{r['ratio']:.3g} | {r['deviation']:.1e} | {r['reference']} |")
    lines += ["", "| SX instructions after cse | count |", "| --- | ---: |"]
    lines += [f"| {k} | {v} |" for k, v in ops.items()]
    lines += ["", *c_floor_table(quick), "", *tick_timing_table(quick), "", *sweep_throughput_table(quick)]
    text = "\n".join(lines)
    print(text)
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "bench.md").write_text(text + "\n")
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        timed = [r for r in rows if r["skip"] is None]
        fig, ax = plt.subplots(figsize=(10, 0.4 * len(timed) + 1.5), constrained_layout=True)
        ax.barh([r["case"] for r in timed][::-1], [r["median"] for r in timed][::-1], color="tab:blue")
        ax.set_xscale("log")
        ax.set_xlabel("median time per call (s, log scale)")
        ax.set_title(f"hic_sym benchmarks — {machine}", fontsize=9)
        fig.savefig(out_dir / "bench.png", dpi=110)
        plt.close(fig)
    return rows

