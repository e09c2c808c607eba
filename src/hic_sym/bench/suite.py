"""The benchmark cases: what is timed, and the check each result passes before it is timed.

Each case checks its result against a reference computed by another path, named in its ``reference``
(the report's "against" column): the controller and one-step cases against the numpy law
(``oracle.NumpyController``); the horizons (compiled, held, interpreted) and the Python loops
against ``oracle.reference_run`` (Pinocchio's ABA under the numpy law); the peers against the
compiled run. Where the reference is the same code (the explorer against ``simulate``), the column
says so.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from hic_sym.arm.params import ArmParams
from hic_sym.bench import peers as engines
from hic_sym.bench.loops import loop_naive, loop_naive_c, loop_one_step, loop_one_step_c
from hic_sym.bench.oracle import (
    InterpretedArm,
    NumpyController,
    closed_loop_field,
    law_torque,
    model_function,
    reference_at,
    reference_run,
    rk4_loop,
)
from hic_sym.control.gains import ControllerGains
from hic_sym.control.law import GAIN_NAMES
from hic_sym.control.tank import TankParams
from hic_sym.sim.closed_loop import build_closed_loop, param_names
from hic_sym.sim.environment import N_DELAY
from hic_sym.sim.library import c_function, compiled, controller, horizon_function
from hic_sym.sim.scenarios import Scenario
from hic_sym.sim.scenarios import scenario as named_scenario
from hic_sym.sim.simulate import simulate

__all__ = ["Case", "Inputs", "inputs", "trajectory_check", "cases", "controller_cases",
           "step_cases", "horizon_cases", "python_loop_cases", "peer_cases", "tuning_cases",
           "explorer_cases"]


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


@dataclass(frozen=True)
class Inputs:
    """One scenario's closed-loop inputs as the horizon Function takes them: the scenario, its
    gains, the parameter arrays by name (``sim.closed_loop.param_names``), the initial state, N
    steps."""

    sc: Scenario
    gains: ControllerGains
    params: dict
    s0: np.ndarray
    N: int

    @property
    def h(self) -> float:
        return self.sc.h


def inputs(name: str, jla: bool) -> Inputs:
    """The inputs of the named scenario with JLA on or off, the paper's W_v = 20."""
    sc = named_scenario(name, jla)
    n = 3
    gains = ControllerGains(S=sc.S, jla=1.0 if jla else 0.0, W_v=(20.0,) * n)
    params = {k: np.atleast_1d(np.asarray(getattr(gains, k), dtype=float)) for k in GAIN_NAMES}
    params["wall"] = np.array(sc.wall.vector())
    params["tank"] = np.array(TankParams().vector())  # off
    params["ref"] = sc.ref.vector()
    params["F_delay"] = np.zeros(1)
    return Inputs(sc, gains, params, np.concatenate([sc.q0, sc.dq0]), round(sc.T / sc.h))


def trajectory_check(tol: float, reference, what: str) -> Callable[[object], float]:
    """A check that a trajectory is within ``tol`` (absolute, every entry) of ``reference``."""
    def check(traj):
        err = np.abs(np.asarray(traj) - reference).max()
        assert err <= tol, f"trajectory differs from {what} by {err:.3g} (tolerance {tol:g})"
        return float(err)
    return check


def controller_cases(inp: Inputs, ref) -> list[Case]:
    """One controller call, four ways, at state 100 of the reference run ``ref``; against the numpy
    law's torque there."""
    P = ArmParams.paper()
    state = {"q": ref.q[100], "dq": ref.dq[100], "F_e": ref.F_e[100]}
    x_d, dx_d, ddx_d, F_d = reference_at(100 * inp.h, inp.params["ref"])
    state.update(x_d=x_d, dx_d=dx_d, ddx_d=ddx_d, F_d=F_d)
    model_M = np.array(model_function("M")(state["q"]))
    model_h = np.array(model_function("bias")(state["q"], state["dq"])).ravel()
    tau_np, _ = NumpyController(P, inp.gains)(state["q"], state["dq"], x_d, dx_d, ddx_d, F_d,
                                              state["F_e"],
                                              model_M, model_h)
    np_args = {**state, **{k: inp.params[k] for k in GAIN_NAMES}}
    dm_args = {k: ca.DM(v) for k, v in np_args.items()}

    def same_tau(out):
        out = np.asarray(out, dtype=float).ravel()
        # two implementations of the law: rounding of O(10) N m torques through a well-conditioned
        # solve
        np.testing.assert_allclose(out, tau_np, rtol=1e-10, atol=1e-10)
        return float(np.abs(out - tau_np).max())

    interp_ctrl = controller("interpreted")
    ext_ctrl = compiled("hic_controller")
    tick = c_function("hic_controller")
    law = "the numpy law"
    return [
        Case("controller: interpreted SX, numpy args", "controller",
             lambda: interp_ctrl.call(np_args)["tau"], same_tau, law),
        Case("controller: compiled external, numpy args", "controller",
             lambda: ext_ctrl.call(np_args)["tau"], same_tau, law),
        Case("controller: compiled external, DM args", "controller",
             lambda: ext_ctrl.call(dm_args)["tau"], same_tau, law),
        Case("controller: compiled, ctypes tick (runtime.CFunction)", "controller",
             lambda: tick(**np_args)["tau"].copy(), same_tau, law),
    ]


def step_cases(inp: Inputs) -> list[Case]:
    """One RK4 step from s0, three ways; against the numpy law's step on the interpreted model."""
    P = ArmParams.paper()
    arm = InterpretedArm(P)
    field, _ = closed_loop_field(arm, law_torque(arm, NumpyController(P, inp.gains),
                                                 inp.params["ref"]),
                                 inp.params["wall"])
    step_np = rk4_loop(inp.s0, 1, inp.h, field)[1]
    loop = build_closed_loop()
    step_args = [inp.s0, 0.0, inp.h, *(inp.params[k] for k in param_names()),
                 np.zeros(2 * N_DELAY), np.zeros(2),
                 np.zeros(3)]  # the sensor's buffer, the noise, the tank's state
    ext_step = compiled("hic_step")
    c_step = c_function("hic_step")
    c_step(s=inp.s0, t=0.0, h=inp.h, **inp.params)

    def same_step(out):
        out = np.asarray(out, dtype=float).ravel()
        # one RK4 step by numpy and by generated code: rounding of the state (O(1))
        np.testing.assert_allclose(out, step_np, rtol=1e-12, atol=1e-13)
        return float(np.abs(out - step_np).max())

    law = "the numpy law"
    return [
        Case("one RK4 step: interpreted SX", "step", lambda: loop.step(*step_args)[0], same_step,
             law),
        Case("one RK4 step: compiled external", "step", lambda: ext_step(*step_args)[0], same_step,
             law),
        Case("one RK4 step: compiled, ctypes", "step", lambda: (c_step.eval(),
            c_step.outputs["s_next"].copy())[1],
             same_step, law),
    ]


def horizon_cases(inp: Inputs, vs_numpy: Callable[[object], float], numpy_what: str) -> list[Case]:
    """The 4-s run as one Function: compiled (``simulate``), compiled with the controller held over
    each step, and interpreted; each against the numpy law on Pinocchio, sampled the same way."""
    sc, s0, N, h = inp.sc, inp.s0, inp.N, inp.h
    zoh_s, zoh_what = reference_run(s0, N, h, inp.params, inp.gains, sampling="zoh")
    # different arithmetic (numpy against generated code), rounding amplified over 4000 steps
    vs_zoh = trajectory_check(1e-9, zoh_s, zoh_what)
    label = sc.label
    tick_loop, tick_horizon = (_device_traj(simulate(sc, sampling="tick", python_loop=pl))
                               for pl in (True, False))
    return [
        Case(f"{label} 4 s: compiled full horizon (simulate)", "horizon",
             lambda: np.column_stack([(r := simulate(sc)).q, r.dq]), vs_numpy, numpy_what),
        Case(
        f"{label} 4 s: compiled full horizon, controller held over each step (sampling='zoh')",
        "horizon",
             lambda: np.column_stack([(r := simulate(sc, sampling="zoh")).q, r.dq]), vs_zoh,
             zoh_what),
        # the device loop, compiled and in Python: the same SX graph, bit for bit
        # (tests/test_device_horizon.py)
        Case(f"{label} 4 s: compiled device horizon, hic_tick once a step (sampling='tick')",
             "horizon",
             lambda: _device_traj(simulate(sc, sampling="tick")),
             trajectory_check(0.0, tick_loop, "the Python device loop"),
             "the Python device loop (python_loop=True)"),
        Case(
        f"{label} 4 s: Python device loop over the compiled tick and plant step (sampling='tick', "
        f"python_loop=True)",
             "horizon", lambda: _device_traj(simulate(sc, sampling="tick", python_loop=True)),
             trajectory_check(0.0, tick_horizon, "the compiled device horizon"),
             "the compiled device horizon"),
        Case(f"{label} 4 s: interpreted full horizon", "horizon",
             lambda: np.asarray(horizon_function(N, "interpreted").call(
        {"s0": s0, "h": h, **inp.params})["s"]).T,
             vs_numpy, numpy_what),
    ]


def _device_traj(r) -> np.ndarray:
    """A device run's trajectory and what its tick decided: (q, dq, tau, fault bits) a row per
    step."""
    return np.column_stack([r.q, r.dq, r.tau, r.fault])


def python_loop_cases(inp: Inputs, vs_numpy: Callable[[object], float],
                      numpy_what: str) -> list[Case]:
    """The loops a user would write instead (``loops``), each against the numpy reference run."""
    s0, N, h, params = inp.s0, inp.N, inp.h, inp.params
    ext_ctrl, ext_step = compiled("hic_controller"), compiled("hic_step")
    fk, J, fd = (compiled(f"hic_{k}") for k in ("fk", "J", "fd"))
    label = inp.sc.label
    return [
        Case(f"{label} 4 s: Python loop over compiled one-step, casadi.external", "horizon",
             lambda: loop_one_step(ext_step, s0, N, h, params), vs_numpy, numpy_what),
        Case(f"{label} 4 s: Python loop over compiled one-step, ctypes (runtime.CFunction)",
             "horizon",
             lambda: loop_one_step_c(s0, N, h, params), vs_numpy, numpy_what),
        Case(
        f"{label} 4 s: naive Python RK4, compiled controller + model per stage, casadi.external",
        "horizon",
             lambda: loop_naive(ext_ctrl, fk, J, fd, s0, N, h, params), vs_numpy, numpy_what),
        Case(f"{label} 4 s: naive Python RK4, compiled controller + model per stage, ctypes",
             "horizon",
             lambda: loop_naive_c(s0, N, h, params), vs_numpy, numpy_what),
    ]


def peer_cases(inp: Inputs, ref_s) -> list[Case]:
    """Pinocchio and MuJoCo, each with our compiled controller and with the numpy law, against the
    compiled run's trajectory ``ref_s``; a peer not installed is a skipped case with the reason."""
    # different engines and operation orders: rounding, amplified over 4000 steps, stays < 1e-9
    vs_ours = trajectory_check(1e-8, ref_s, "the compiled run")
    out = []
    for engine, fn, module in engines.PEERS:
        for numpy_ctrl in (False, True):
            what = "numpy controller" if numpy_ctrl else "our compiled controller (ctypes)"
            case_name = f"{inp.sc.label} 4 s: {engine}, {what}"
            why = engines.missing(module)
            if why:
                out.append(Case(case_name, "peer", None, None, skip=why))
            else:
                out.append(Case(case_name, "peer", lambda fn=fn,
                                nc=numpy_ctrl: fn(inp.s0, inp.N, inp.h, inp.params,
                                                                                   inp.gains, nc),
                                vs_ours, "the compiled run"))
    return out


def cases(name: str = "hic", jla: bool = True, peers: bool = True, python_loops: bool = True,
          tuning: bool = True, explorer: bool = True) -> list[Case]:
    """The benchmark cases for one scenario, each with its check (see the module's docstring).
    Peers that cannot run here are returned as skipped cases, with the reason."""
    inp = inputs(name, jla)
    ref = simulate(inp.sc)
    np_s, np_what = reference_run(inp.s0, inp.N, inp.h, inp.params, inp.gains)
    # different arithmetic (numpy against generated code), rounding amplified over 4000 steps
    vs_numpy = trajectory_check(1e-9, np_s, np_what)
    out = controller_cases(inp, ref) + step_cases(inp) + horizon_cases(inp, vs_numpy, np_what)
    if python_loops:
        out += python_loop_cases(inp, vs_numpy, np_what)
    if tuning:
        out += tuning_cases(inp.sc)
    if explorer and name == "hic":
        out += explorer_cases()
    if peers:
        out += peer_cases(inp, np.column_stack([ref.q, ref.dq]))
    return out


def explorer_cases() -> list[Case]:
    """The live explorer's update (``viz.explorer.Explorer``): the compiled run, the blitted
    redraw, and the PNG the widget shows; checked against simulate called directly with the same
    gains, which is the same code: the check is of the explorer's plumbing, not an independent
    reference."""
    import matplotlib

    matplotlib.use("Agg")
    from hic_sym.studies.analysis import tracking_stats
    from hic_sym.viz.explorer import Explorer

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
        # the same compiled run and metric, reached through the explorer: equal but for rounding
        assert err <= 1e-12, (
            f"the explorer's tracking error differs from simulate's by {err:.3g} (relative)")
        return err

    ref = "simulate called directly, relative (same code, not independent)"
    return [Case("explorer update (notebook 00): run + blitted redraw", "explorer", update, same,
                 ref),
            Case("explorer update (notebook 00): run + blitted redraw + PNG for the widget",
                 "explorer", update_png,
                 same, ref)]


def tuning_cases(sc: Scenario) -> list[Case]:
    """The tuning cost, its gradient and a whole nominal tuning run (``hic_sym.tune``)."""
    from hic_sym.sim.runs import prepare
    from hic_sym.studies import tuning as tune

    run = prepare(sc, sc.jla, {})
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
            J.append(tune.cost_of(simulate(sc, **tune.overrides_of(th, 3)), 0.5)[0])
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
            assert abs(g[i] - fd[i]) <= 1e-6 * abs(fd[i]), (
                f"dJ/d{name} = {g[i]!r}, central difference {fd[i]!r}")
            dev = max(dev, abs(g[i] - fd[i]))
        return float(dev)

    def tuned():
        r = tune.tune(sc, sc.jla)
        return r, simulate(sc, **r.overrides)

    def tuned_ok(out):
        r, rerun = out
        m = tune.run_metrics(rerun, r.t_settle)
        assert r.success, r.status
        # the bars a tuned run must meet (named in the case's reference), on the package's two
        # metrics: the tracking metric within 0.25 mm (its landing at t = 0.01 s, 0.196 mm, is
        # before t_settle), the force metric within 0.01 N
        assert m["tracking_mm"] <= 0.25 and m["force_err_N"] <= 0.01, m
        return float(tune.cost_of(rerun, r.t_settle)[0] - r.cost_after)

    label = sc.label
    return [
        Case(f"{label} 4 s: tuning cost, compiled (hic_tune_cost)", "tune", lambda: ev.cost(theta),
             same_cost,
             "numpy cost of simulate"),
        Case(f"{label} 4 s: tuning cost + AD gradient, compiled (hic_tune_grad)", "tune",
             lambda: ev.grad(theta),
             same_grad, "numpy cost; central differences of simulate"),
        Case(
        f"{label}: nominal tuning run to IPOPT's convergence (hic_sym.tune, W_v, B_d, K_d, M_d)",
        "tune", tuned,
             tuned_ok,
             "re-simulated tuned gains (bars: tracking metric <= 0.25 mm, force metric <= 0.01 N)"),
    ]
