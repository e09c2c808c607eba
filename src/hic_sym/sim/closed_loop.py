"""The closed loop as CasADi Functions: plant + controller + wall + references + force sensor, a
fixed-step RK4 step written in CasADi, and the whole horizon as one Function (``mapaccum``), so that
the generated code does not grow with the number of steps.

The state is s = (q, dq). At every RK4 stage the wall's force F_e is computed from the plant's hand
at the stage state, the controller is evaluated with the sensor's reading of it, and the plant's
forward dynamics give ddq. The controller and the plant each have their own ``ArmParams``, so a
study can give the plant a mismatched model; with ``uncertain_plant`` the plant's masses, centres of
mass and inertias are an input (``inertial``), so a Monte
Carlo over them runs through one compiled map.

The force sensor reads the wall's force F_delay steps ago (``environment.sensor_expr``: 0 to 3
steps, a fraction interpolating between two samples) plus noise_k: its samples are F_e at the stage
and ``F_prev``, the wall's force at the starts of the last three steps (latest first; the buffer
starts filled with the force at s0), and noise_k is the k-th column of the ``noise`` input, held
over step k. With F_delay = 0 and no noise the controller sees the true force, as in the paper.

The energy tank (``control.tank``) is in the loop's state too: xt = (E_t, W_out, W_in), the tank's
energy, the energy it delivered through the governed actions and what refilled it, integrated by
the same RK4 step as (q, dq) ("stage"), or by the step's Euler increment under the held torque
("zoh"); its parameters are the ``tank`` input (``TANK_NAMES``), E_t starts at E_t0. Each step's
draw is capped (``tank.tank_budget_expr``: P_max = (E_t - E_t_min) / h from the step's start, the
ode's and the log's ``budget`` input, with the refill's P_in_max = (E_t_max - E_t) / h): RK4's
weights are positive and sum to 1, so a step whose stages each deliver at most P_max delivers at
most E_t - E_t_min, and E_t never leaves [E_t_min, E_t_max]. With
the tank off (tank[0] = 0) the law's graph gets products by exactly 1 and the tank's flows are 0:
every other output is bitwise as without the tank.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from hic_sym.arm.model import ArmModel
from hic_sym.arm.params import ArmParams
from hic_sym.control.gains import ControllerGains
from hic_sym.control.law import FAULT_BITS, GAIN_NAMES, LawInputs, controller_expr, gain_symbols, scalar_default
from hic_sym.control.tank import N_TANK, N_TANK_STATE, TankLink, tank_budget_expr, tank_flows_expr, tank_scaling_expr
from hic_sym.layout import Layout
from hic_sym.sim import metrics as run_metrics
from hic_sym.sim.environment import N_DELAY, N_WALL, sensor_expr, sensor_shift, wall_force_expr
from hic_sym.sim.plant import held_torque_ode, rk4_step, wall_function
from hic_sym.sim.references import N_REF, reference_expr

__all__ = ["ClosedLoop", "build_closed_loop", "build_horizon", "step_layout", "build_free_step",
           "param_names", "LOG_NAMES", "check_logs", "loop_arms", "last_state"]

LOG_NAMES = ("x", "x_d", "F_e", "F_d", "tau", "Phi", "z", "fault", "E")


def check_logs(logs) -> tuple[str, ...]:
    """``logs`` as a tuple in LOG_NAMES order, or ValueError naming what is not a log."""
    try:
        names = None if isinstance(logs, str) else list(logs)
    except TypeError:
        names = None
    if names is None or not all(isinstance(k, str) for k in names):
        raise ValueError(f"logs must be a sequence of names from {LOG_NAMES}, got {logs!r}")
    logs = names
    unknown = [k for k in logs if k not in LOG_NAMES]
    if unknown:
        raise ValueError(f"unknown log {unknown[0]!r} in logs; expected names from {LOG_NAMES}")
    return tuple(k for k in LOG_NAMES if k in logs)


def param_names(uncertain_plant: bool = False) -> tuple[str, ...]:
    """The closed loop's parameter inputs, in order."""
    return GAIN_NAMES + ("wall", "ref", "F_delay", "tank") + (
        ("inertial",) if uncertain_plant else ())


def _param_defaults(ctrl: ArmParams, uncertain_plant: bool) -> list[float]:
    """default_in for the parameters: the arm's default gains (``ControllerGains.for_arm``); no
    uniform default for the rest (0)."""
    gains = ControllerGains.for_arm(ctrl)
    return [scalar_default(gains, k) for k in GAIN_NAMES] + [0.0] * (4 + uncertain_plant)


@dataclass(frozen=True)
class ClosedLoop:
    """The closed loop's Functions (all SX); ``params`` stands for ``param_names(uncertain_plant)``.

    - ``ode(s, t, params..., F_prev, noise, budget) -> ds``: the closed-loop vector field, on the
      state with the tank's, s = (q, dq, xt) (2n + 3 entries); F_prev the sensor's buffer (6),
      budget the tank's over the step (W: P_max, P_in_max)
    - ``log(s, t, params..., F_prev, noise, budget) -> logs``: what is logged at a state (s as the
      ode's), the names of ``logs`` (all of x, x_d, F_e, F_d, tau, Phi, z, fault, E by default; F_e
      is the true wall force; E is the plant's T + V, without the
      wall's). A log not asked for is not computed.
    - ``step(s, t, h, params..., F_prev, noise, xt) -> s_next, logs..., xt_next``: one RK4 step
      (controller at every stage, or held over the step: ``sampling``), with the log at the step's
      start; s = (q, dq), xt the tank's state (default 0).
    - ``wall(s, wall, t) -> F_e``: the wall's force at a
      state (q, dq) and time (the next step's F_prev).
    """

    ode: ca.Function
    log: ca.Function
    step: ca.Function
    wall: ca.Function
    n: int
    uncertain_plant: bool
    sampling: str = "stage"
    logs: tuple[str, ...] = LOG_NAMES
    ctrl: ArmParams | None = None  # the controller's arm (its default gains); None: the paper's

    @property
    def param_names(self) -> tuple[str, ...]:
        return param_names(self.uncertain_plant)


SAMPLING = ("stage", "zoh")


def build_closed_loop(ctrl: ArmParams | None = None, plant: ArmParams | None = None,
                      uncertain_plant: bool = False, sampling: str = "stage",
                      logs=LOG_NAMES, safety: bool = True, extensions: bool = True) -> ClosedLoop:
    """The closed loop's Functions, logging ``logs`` (names from LOG_NAMES; the others are not
    computed: the energy alone is 16 SX instructions a step, Phi 17, the fault bits 20).
    ``sampling`` says when the controller runs:

    - "stage" (default): at every RK4 stage, a continuous-time controller, as in the paper's
      simulation; the RK4 step then integrates the closed-loop vector field.
    - "zoh": once per step, at the step's start, its torque held over the step (zero-order hold),
      as a controller ticking at 1/h on a device does; RK4 integrates the plant under that torque
      (the wall still acts at every stage). One controller evaluation a step instead of four.

    ``safety=False`` closes the loop with the paper's law alone
    (``controller_expr(..., safety=False)``: no limits, checks or barrier), the reference the safety
    layer is held to at the defaults (SR-10). ``extensions=False`` builds the graph without the
    energy tank's link and the wall's t_loss (the tank's state stays at E_t0): the loop as it was
    before them, which the defaults are held to bitwise.
    """
    if sampling not in SAMPLING:
        raise ValueError(f"sampling must be one of {SAMPLING}, got {sampling!r}")
    logs = check_logs(logs)
    ctrl, plant = loop_arms(ctrl, plant)
    n = ctrl.n
    cmodel = ArmModel(ctrl)
    pmodel = (ArmModel(plant, symbolic_inertia=True) if uncertain_plant
              else cmodel if plant == ctrl else ArmModel(plant))
    names = param_names(uncertain_plant)

    sa = ca.SX.sym("s", 2 * n + N_TANK_STATE)  # (q, dq, xt)
    t, h = ca.SX.sym("t"), ca.SX.sym("h")
    params = _parameter_symbols(n, uncertain_plant)
    g = {k: params[k] for k in GAIN_NAMES}
    inertial = [params["inertial"]] if uncertain_plant else []
    F_prev, noise = ca.SX.sym("F_prev", 2 * N_DELAY), ca.SX.sym("noise", 2)
    # the tank's over the step (W: P_max, P_in_max; control.tank.tank_budget_expr)
    budget = ca.SX.sym("budget", 2)
    p_in = [params[k] for k in names]

    q, dq, xt = Layout.of(q=n, dq=n, xt=N_TANK_STATE).split(sa).values()
    x_true = pmodel.fk(q)
    t_wall = t if extensions else None
    F_e = wall_force_expr(x_true, ca.mtimes(pmodel.J(q), dq), params["wall"], t_wall)
    F_meas = sensor_expr(F_e, F_prev, params["F_delay"]) + noise
    x_d, dx_d, ddx_d, F_d = reference_expr(params["ref"], t)
    link = TankLink(tank_scaling_expr(xt[0], params["tank"]), budget,
                    params["tank"][0]) if extensions else None
    ctl = controller_expr(cmodel, LawInputs(q, dq, x_d, dx_d, ddx_d, F_d, F_meas, g),
                          safety=safety, tank=link)
    tau, _ddq, _x, _dx, Phi, z, fault, _w = ctl.outputs
    ddq = pmodel.fd(q, dq, tau, F_e, *inertial)
    out_p, in_p = tank_flows_expr(ctl.law, ctl.applied, budget, xt[0],
                                  params["tank"]) if extensions else (0, 0)
    dxt = ca.vertcat(in_p - out_p, out_p, in_p)

    ins, in_names = [sa, t] + p_in + [F_prev, noise, budget], ["s", "t", *names, "F_prev", "noise",
            "budget"]
    ode = ca.Function("ode", ins, [ca.vertcat(dq, ddq, dxt)], in_names, ["ds"])
    every = {"x": x_true, "x_d": x_d, "F_e": F_e, "F_d": F_d, "tau": tau, "Phi": Phi, "z": z,
             "fault": fault}
    if "E" in logs:
        every["E"] = pmodel.energy(q, dq, *inertial)
    log_out = [every[k] for k in logs]
    log = ca.Function("log", ins, log_out, in_names, list(logs))

    s, xt0 = ca.SX.sym("s", 2 * n), ca.SX.sym("xt", N_TANK_STATE)  # the step's state and the tank's
    s_a, rest = ca.vertcat(s, xt0), p_in + [F_prev, noise,
                                            tank_budget_expr(xt0[0], params["tank"], h)]
    start = log.call([s_a, t] + rest)
    wall = wall_function(pmodel, params["wall"], t, t_wall)
    if sampling == "stage":
        sa_next = rk4_step(ode, s_a, t, h, dict(zip(in_names[2:], rest)))
        s_next, xt_next = Layout.of(s=2 * n, xt=N_TANK_STATE).split(sa_next).values()
    else:  # the torque and the tank's flows at the step's start, held over the step
        tau_k, dxt_k = ca.Function("held", ins, [tau, dxt]).call([s_a, t] + rest)
        s_next = rk4_step(held_torque_ode(pmodel, wall, t, inertial), s, t, h,
                          {"tau": tau_k, "wall": params["wall"],
                           **dict(zip(["inertial"] * uncertain_plant, inertial))})
        xt_next = xt0 + h * dxt_k
    # F_prev, noise, xt
    defaults = [0.0, 0.0, 0.0] + _param_defaults(ctrl, uncertain_plant) + [0.0, 0.0, 0.0]
    step = ca.Function(
        "step", [s, t, h] + p_in + [F_prev, noise, xt0], [s_next] + start + [xt_next],
        ["s", "t", "h", *names, "F_prev", "noise", "xt"], ["s_next", *logs, "xt_next"],
        {"cse": True, "default_in": defaults},
    )
    return ClosedLoop(ode=ode, log=log, step=step, wall=wall, n=n, uncertain_plant=uncertain_plant,
                      sampling=sampling, logs=logs, ctrl=ctrl)


def step_layout(n: int, state: str, n_state: int, n_acc: int) -> Layout:
    """The packed state of a horizon's step, for an n-joint arm: the plant's s = (q, dq), the step
    count k, the force sensor's buffer F_past (the latest reading first, ``N_DELAY`` of them), the
    controller's own state ``state`` (n_state entries: the tank's xt, or the device tick's xs) and
    the metric accumulators acc (n_acc entries, 0 without metrics)."""
    return Layout.of(**{"s": 2 * n, "k": 1, "F_past": 2 * N_DELAY, state: n_state, "acc": n_acc})


def build_horizon(loop: ClosedLoop, N: int, name: str = "horizon",
                  metrics: bool = False) -> ca.Function:
    """N steps as one Function: (s0, h, params..., noise (2 x N)) -> s (2n x N+1), each log
    (. x N+1) and the tank's state ``tank_state`` (3 x N+1: E_t, W_out, W_in; E_t starts at the
    ``tank`` input's E_t0). Column k is the state at t = k h and what is logged there; t = N h is
    the end (its log is taken without noise).

    With ``metrics`` the logs are not output but reduced as the run goes (``sim.metrics``: the
    accumulators ride in the loop's state): (s0, h, params..., noise, t_settle, bounds) -> s_end
    (2n, the state at t = N h), ``metrics`` (``sim.metrics.METRIC_NAMES``) and ``window`` (the means
    from t_settle of ``sim.metrics.WINDOW_TERMS``, ``window_means``: the tuning cost's terms),
    bounds = (E_max, p_max) (inf: not checked). The loop must log ``sim.metrics.METRIC_LOGS``.

    Inside, the step is repacked with a four-input interface, accumulator (s, k, F_prev), one
    parameter vector p (h and the parameters), the parts of the step that depend on p alone
    (computed once, before the loop) and the step's noise, so that ``mapaccum``'s tower of nested
    loops passes few pointers, and t = k h is exact at every step.
    """
    if int(N) != N or N < 1:
        raise ValueError(f"N must be a positive whole number of steps, got {N!r}")
    if metrics and not set(run_metrics.METRIC_LOGS) <= set(loop.logs):
        raise ValueError(
            f"metrics need the loop to log {run_metrics.METRIC_LOGS}, it logs {loop.logs}")
    N = int(N)
    n = loop.n
    names = loop.param_names
    sizes = [loop.step.size1_in(k) for k in names]
    n_acc = len(run_metrics.ACCUMULATORS) if metrics else 0
    lay = step_layout(n, "xt", N_TANK_STATE, n_acc)
    xk = ca.SX.sym("xk", lay.size)
    # (h, the parameters[, t_settle, E_max, p_max])
    p = ca.SX.sym("p", 1 + sum(sizes) + 3 * metrics)
    nk = ca.SX.sym("nk", 2)
    split = np.cumsum([1] + sizes).tolist()
    h = p[0]
    pv = [p[a:b] for a, b in zip(split[:-1], split[1:])]
    sk, k, F_prev, xt, acc = (xk[lay[f]] for f in lay.names)
    out = loop.step.call([sk, k * h, h, *pv, F_prev, nk, xt])  # s_next, the logs, xt_next
    # the step's own F_e at its start (shared by cse)
    F_now = loop.wall(sk, pv[names.index("wall")], k * h)
    F_next = sensor_shift(F_prev, F_now)  # the buffer, shifted: the latest first
    if metrics:
        acc_next = _accumulate(loop, acc, k, h, dict(zip(loop.logs, out[1:-1])), sk,
                               dict(zip(names, pv)), p[split[-1]:])
        exprs = [ca.vertcat(out[0], k + 1, F_next, out[-1], acc_next)]
    else:
        exprs = [ca.vertcat(out[0], k + 1, F_next, out[-1]), ca.vertcat(*out[1:-1])]
    # what depends on the parameters alone (the gains' checks and products, h / 6, ...) is computed
    # once per horizon, not once per step: CasADi's extract_parametric splits it off exactly
    body, e_syms, e_exprs = ca.extract_parametric(exprs, p)
    e = ca.vertcat(*e_syms)
    invariants = ca.Function("invariants", [p], [ca.vertcat(*e_exprs)], ["p"], ["e"], {"cse": True})
    packed = ca.Function("tick", [xk, p, e, nk], body, ["xk", "p", "e", "noise"],
                         ["xk_next"] + ["log"] * (not metrics), {"cse": True})

    s0 = ca.MX.sym("s0", 2 * n)
    hm = ca.MX.sym("h")
    p_in = [ca.MX.sym(k, loop.step.size_in(k)) for k in names]
    noise = ca.MX.sym("noise", 2, N)
    named = dict(zip(names, p_in))
    F0 = loop.wall(s0, named["wall"], 0)
    xt0 = ca.vertcat(named["tank"][1], 0, 0)  # E_t0; nothing delivered or refilled yet
    defaults = [0.0, 0.0] + _param_defaults(loop.ctrl or ArmParams.paper(),
                                            loop.uncertain_plant) + [0.0]
    if metrics:
        return _metric_horizon(loop, N, name, packed, invariants, (s0, hm, p_in, noise, F0, xt0),
                               defaults)
    pm = ca.vertcat(hm, *p_in)
    X, L = packed.mapaccum("steps", N)(ca.vertcat(s0, 0, ca.repmat(F0, N_DELAY, 1), xt0), pm,
                                       invariants(pm), noise)
    xt_end = X[lay["xt"], -1]
    final = loop.log.call([ca.vertcat(X[lay["s"], -1], xt_end), N * hm, *p_in, X[lay["F_past"], -1],
                           ca.DM.zeros(2), tank_budget_expr(xt_end[0], named["tank"], hm)])
    L = ca.horzcat(L, ca.vertcat(*final)) if loop.logs else L
    rows = np.cumsum([0] + [loop.log.size1_out(i) for i in range(loop.log.n_out())]).tolist()
    logs = [L[a:b, :] for a, b in zip(rows[:-1], rows[1:])]
    s_all = ca.horzcat(s0, X[lay["s"], :])
    tank_all = ca.horzcat(xt0, X[lay["xt"], :])
    return ca.Function(
        name, [s0, hm] + p_in + [noise], [s_all] + logs + [tank_all], ["s0", "h", *names, "noise"],
        ["s", *loop.logs, "tank_state"], {"default_in": defaults},
    )


def loop_arms(ctrl: ArmParams | None, plant: ArmParams | None) -> tuple[ArmParams, ArmParams]:
    """(ctrl, plant) of a closed loop: the paper's arm for None, the plant the controller's for
    None; a ValueError if their joint counts differ."""
    ctrl = ArmParams.paper() if ctrl is None else ctrl
    plant = ctrl if plant is None else plant
    if plant.n != ctrl.n:
        raise ValueError(f"plant has {plant.n} joints but the controller's model has {ctrl.n}")
    return ctrl, plant


def _parameter_symbols(n: int, uncertain_plant: bool) -> dict:
    """The closed loop's parameter symbols, by name (``param_names``)."""
    params = {**gain_symbols(n), "wall": ca.SX.sym("wall", N_WALL), "ref": ca.SX.sym("ref", N_REF),
              "F_delay": ca.SX.sym("F_delay"), "tank": ca.SX.sym("tank", N_TANK)}
    if uncertain_plant:
        params["inertial"] = ca.SX.sym("inertial", 3 * n)
    return params


def _accumulate(loop: ClosedLoop, acc, k, h, logs: dict, s, params: dict, extra):
    """The metric accumulators after sample k (``sim.metrics.accumulate``) from the sample's logs,
    the state s = (q, dq) and the parameters; extra = (t_settle, E_max, p_max)."""
    ctrl = loop.ctrl or ArmParams.paper()
    return run_metrics.accumulate(acc, k, h, logs, s, params["S"], params["wall"], ctrl.q_min,
                                  ctrl.q_max, extra[0],
                                  # the law's bits: no device tick here
                                  extra[1:3], tuple(FAULT_BITS))


def last_state(f: ca.Function, N: int, name: str, base: int = 10) -> ca.Function:
    """``f(x, p, e, noise_k) -> x_next`` applied N times, as ``f.mapaccum(N)``, the final state
    alone kept: (x0, p, e, noise (2 x N)) -> x_N. A tower of nested loops of at most ``base`` calls
    each, every level returning its last state only: mapaccum's levels each store and copy the whole
    history (a run's 4000 states, once a level), which a metric horizon never reads. A level whose
    step count is not a multiple of ``base`` takes its noise in two slices, each a copy (up to 2 N
    numbers); N = 4000 has none."""
    if int(N) != N or N < 1:
        raise ValueError(f"N must be a positive whole number of steps, got {N!r}")
    if int(base) != base or base < 2:
        raise ValueError(
            f"base must be a whole number >= 2 (the steps a level's loop makes), got {base!r}")
    N = int(N)
    x, p, e = (ca.MX.sym(k, f.sparsity_in(i)) for i, k in enumerate(("x", "p", "e")))
    noise = ca.MX.sym("noise", f.size1_in(3), N)
    if N <= base:
        last = f.mapaccum(f"{name}_{N}", N)(x, p, e, noise)[:, -1]
    else:
        each, rest = divmod(N, base)
        inner = last_state(f, each, name, base).mapaccum(f"{name}_{each * base}", base)
        last = inner(x, p, e, noise if not rest else noise[:, :each * base])[:, -1]
        if rest:
            last = last_state(f, rest, name, base)(last, p, e, noise[:, each * base:])
    return ca.Function(f"{name}_last{N}", [x, p, e, noise], [last], ["x0", "p", "e", "noise"],
                       ["x_end"])


def _metric_horizon(loop: ClosedLoop, N: int, name: str, packed: ca.Function,
                    invariants: ca.Function, sym,
                    defaults: list) -> ca.Function:
    """``build_horizon``'s Function with ``metrics``: the packed tick mapped over N steps, the last
    sample (t = N h, logged without noise) accumulated after the loop, then ``sim.metrics.finalize``
    and ``window_means``."""
    s0, hm, p_in, noise, F0, xt0 = sym
    n, names = loop.n, loop.param_names
    settle, bounds = ca.MX.sym("t_settle"), ca.MX.sym("bounds", 2)
    pm = ca.vertcat(hm, *p_in, settle, bounds)
    tank = dict(zip(names, p_in))["tank"]
    F_buf = ca.repmat(F0, N_DELAY, 1)  # the sensor's buffer, filled with the force at s0
    start = loop.log.call([ca.vertcat(s0, xt0), 0, *p_in, F_buf, ca.DM.zeros(2),
                           tank_budget_expr(xt0[0], tank, hm)])  # the plant's energy at s0
    acc0 = ca.vertcat(*run_metrics.initial(F0[1] != 0, start[loop.logs.index("E")]))
    x_end = last_state(packed, N, "steps")(ca.vertcat(s0, 0, F_buf, xt0, acc0), pm, invariants(pm),
                                           noise)
    lay = step_layout(n, "xt", N_TANK_STATE, len(run_metrics.ACCUMULATORS))
    s_end, xt_end = x_end[lay["s"]], x_end[lay["xt"]]
    final = loop.log.call([ca.vertcat(s_end, xt_end), N * hm, *p_in, x_end[lay["F_past"]],
                           ca.DM.zeros(2),
                           tank_budget_expr(xt_end[0], tank, hm)])
    # the last sample's update and the finalisation, as one SX Function of the end's logs
    acc = ca.SX.sym("acc", len(run_metrics.ACCUMULATORS))
    hs, ts, bs, ss = ca.SX.sym("h"), ca.SX.sym("t_settle"), ca.SX.sym("bounds", 2), ca.SX.sym("s",
            2 * n)
    ps = {k: ca.SX.sym(k, loop.step.size_in(k)) for k in names}
    ls = {k: ca.SX.sym(k, loop.log.size_out(k)) for k in loop.logs}
    acc_end = _accumulate(loop, acc, N, hs, ls, ss, ps, ca.vertcat(ts, bs))
    close = ca.Function("close", [acc, hs, ts, bs, ss, *ps.values(), *ls.values()],
                        list(run_metrics.outputs(acc_end, hs, ps["S"])), {"cse": True})
    m, window = close(x_end[lay["acc"]], hm, settle, bounds, s_end, *p_in, *final)
    return ca.Function(name, [s0, hm] + p_in + [noise, settle, bounds], [s_end, m, window],
                       ["s0", "h", *names, "noise", "t_settle", "bounds"],
                       ["s_end", "metrics", "window"],
                       {"default_in": defaults + [run_metrics.T_SETTLE, math.inf]})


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
