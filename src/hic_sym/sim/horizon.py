"""The whole horizon of closed-loop steps as one CasADi Function (``mapaccum``), so that the
generated code does not grow with the number of steps: the logs of every step, or with ``metrics``
the run's metrics reduced as it goes (the accumulators ride in the loop's state, ``sim.metrics``).
The step is ``sim.closed_loop``'s; the device loop's horizon (``sim.device_horizon``) shares the
packed state's layout and the tower of nested loops (``last_state``).
"""

from __future__ import annotations

import math

import casadi as ca

from hic_sym.arm.params import ArmParams
from hic_sym.control.faults import FAULT_BITS
from hic_sym.control.tank import N_TANK_STATE, tank_budget_expr
from hic_sym.layout import Layout
from hic_sym.sim import metrics as run_metrics
from hic_sym.sim.closed_loop import ClosedLoop, param_defaults
from hic_sym.sim.environment import N_DELAY, sensor_shift

__all__ = ["build_horizon", "step_layout", "last_state"]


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
    n_acc = len(run_metrics.ACCUMULATORS) if metrics else 0
    lay = step_layout(n, "xt", N_TANK_STATE, n_acc)
    xk = ca.SX.sym("xk", lay.size)
    # (h, the parameters[, t_settle, E_max, p_max])
    p_lay = Layout.of(h=1, **{k: loop.step.size1_in(k) for k in names}, extra=3 * metrics)
    p = ca.SX.sym("p", p_lay.size)
    nk = ca.SX.sym("nk", 2)
    p_parts = p_lay.split(p)
    h = p_parts["h"]
    pv = [p_parts[k] for k in names]
    sk, k, F_prev, xt, acc = (xk[lay[f]] for f in lay.names)
    out = loop.step.call([sk, k * h, h, *pv, F_prev, nk, xt])  # s_next, the logs, xt_next
    # the step's own F_e at its start (shared by cse)
    F_now = loop.wall(sk, pv[names.index("wall")], k * h)
    F_next = sensor_shift(F_prev, F_now)  # the buffer, shifted: the latest first
    if metrics:
        acc_next = _accumulate(loop, acc, k, h, dict(zip(loop.logs, out[1:-1])), sk,
                               dict(zip(names, pv)), p_parts["extra"])
        exprs = [lay.pack({"s": out[0], "k": k + 1, "F_past": F_next, "xt": out[-1],
                           "acc": acc_next}, ca.vcat)]
    else:
        exprs = [lay.pack({"s": out[0], "k": k + 1, "F_past": F_next, "xt": out[-1],
                           "acc": ca.SX(0, 1)}, ca.vcat), ca.vertcat(*out[1:-1])]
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
    defaults = [0.0, 0.0] + param_defaults(loop.ctrl or ArmParams.paper(),
                                            loop.uncertain_plant) + [0.0]
    if metrics:
        return _metric_horizon(loop, N, name, packed, invariants, (s0, hm, p_in, noise, F0, xt0),
                               defaults)
    pm = ca.vertcat(hm, *p_in)
    x0 = lay.pack({"s": s0, "k": 0, "F_past": ca.repmat(F0, N_DELAY, 1), "xt": xt0,
                   "acc": ca.DM.zeros(0, 1)}, ca.vcat)
    X, L = packed.mapaccum("steps", N)(x0, pm, invariants(pm), noise)
    xt_end = X[lay["xt"], -1]
    final = loop.log.call([ca.vertcat(X[lay["s"], -1], xt_end), N * hm, *p_in, X[lay["F_past"], -1],
                           ca.DM.zeros(2), tank_budget_expr(xt_end[0], named["tank"], hm)])
    L = ca.horzcat(L, ca.vertcat(*final)) if loop.logs else L
    rows = Layout.of(**{k: loop.log.size1_out(k) for k in loop.logs})
    logs = [L[rows[k], :] for k in rows]
    s_all = ca.horzcat(s0, X[lay["s"], :])
    tank_all = ca.horzcat(xt0, X[lay["xt"], :])
    return ca.Function(
        name, [s0, hm] + p_in + [noise], [s_all] + logs + [tank_all], ["s0", "h", *names, "noise"],
        ["s", *loop.logs, "tank_state"], {"default_in": defaults},
    )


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
    lay = step_layout(n, "xt", N_TANK_STATE, len(run_metrics.ACCUMULATORS))
    x0 = lay.pack({"s": s0, "k": 0, "F_past": F_buf, "xt": xt0, "acc": acc0}, ca.vcat)
    x_end = last_state(packed, N, "steps")(x0, pm, invariants(pm), noise)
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
