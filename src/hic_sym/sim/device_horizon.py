"""The device loop as one Function: ``hic_device_horizon``, the closed loop ``sim.device.run``
closes in Python (the plant's sense, the force sensor, the wall's loss, the device tick
``hic_tick``, the plant's RK4 step with the torque held) over the whole horizon, the tick's state
``xs`` carried in ``mapaccum``'s accumulator as ``sampling="zoh"`` carries the held torque.

Tick k (t = k h, k = 0..N) does what the Python loop does, from the same CasADi expressions:

- the wall gives way from the first tick at or after its t_loss: its stiffness and damping times
  (k h < t_loss), exactly the wall's or 0 (the step that crosses t_loss still feels the wall, as
  the plant step has no time);
- ``plant_sense`` (``sim.plant.build_plant_step``) at the tick's state: F_e, x, E;
- the sensor's reading ``environment.sensor_expr`` over F_e and the last three ticks' F_e (the
  buffer starts filled with F_e at s0) plus noise_k (none at k = N);
- ``build_tick``'s tick with F_seq = (k + 1) mod 2^16, reset 0, the state of the last tick (zeros at
  the first: the tick starts from its first reading);
- ``plant_step`` under the tick's torque, for k < N.

The result equals the Python loop's bit for bit where the C compiler evaluates the same operations
in the same order (tests/test_device_horizon.py holds it to that): the generated code inlines
the same SX graph as ``hic_plant_sense``, ``hic_tick`` and ``hic_plant_step``; CasADi's common
subexpressions only merge identical nodes, the sensor's sum differs from the loop's only by the
order of added exact zeros (at most two of its weights are non-zero), and no input is a constant
the graph could fold (``reset`` is a parameter of the body, given 0). ``E_t`` is the tank's energy
at each tick's start, as the loop logs it: the state's after the tick before, E_t0 at the first.

With ``uncertain_plant`` the plant's masses, centres of mass and inertias are an input
(``inertial``, as the closed loop's: a Monte Carlo over patients is one compiled map); with
``metrics`` the logs are reduced as the run goes (``sim.metrics.accumulate``, the accumulators
carried beside the tick's state), the interface of ``horizon.build_horizon(..., metrics=True)``:
the device study of a sweep, a batch or the tuner at the horizon's speed without its logs.
"""

from __future__ import annotations

import math

import casadi as ca

from hic_sym.arm.params import ArmParams
from hic_sym.control.law import GAIN_NAMES
from hic_sym.control.ranges import SEQ_MODULUS
from hic_sym.control.tank import TANK_NAMES
from hic_sym.control.tick import TICK_DEFAULTS, TICK_PARAMS, build_tick, state_index, state_size
from hic_sym.layout import Layout
from hic_sym.sim import metrics as run_metrics
from hic_sym.sim.closed_loop import (
    LOG_NAMES,
    loop_arms,
    param_defaults,
    param_layout,
    param_names,
)
from hic_sym.sim.environment import N_DELAY, sensor_expr, sensor_shift
from hic_sym.sim.horizon import last_state, step_layout
from hic_sym.sim.plant import build_plant_step
from hic_sym.sim.references import reference_expr

__all__ = ["DEVICE_PARAMS", "device_params", "build_device_horizon"]


def device_params(uncertain_plant: bool = False) -> tuple[str, ...]:
    """The parameters of the device horizon, in order: the closed loop's (``param_names``) and the
    tick's (``TICK_PARAMS``)."""
    return param_names(uncertain_plant) + TICK_PARAMS


DEVICE_PARAMS = device_params()


def _wall_at(wall, t):
    """The plant's wall (y_wall, K_e, B_e) at tick time t from the loop's (y_wall, K_e, B_e,
    t_loss): its stiffness and damping times (t < t_loss), exactly the wall's or 0 (SX or MX)."""
    alive = t < wall[3]
    return ca.vertcat(wall[0], wall[1] * alive, wall[2] * alive)


def _body(ctrl: ArmParams, plant: ArmParams, sizes: list[int], uncertain_plant: bool,
          metrics: bool):
    """One tick as SX: the symbols xk = (s, k, F_past, xs[, the metric accumulators]), p = (h, the
    ``device_params``, reset[, t_settle, E_max, p_max]) and noise, xk_next, the logs by name and
    ``plant_sense``."""
    n = ctrl.n
    lay = step_layout(n, "xs", state_size(n), len(run_metrics.ACCUMULATORS) if metrics else 0)
    xk = ca.SX.sym("xk", lay.size)
    p_lay = Layout.of(h=1, **dict(zip(device_params(uncertain_plant), sizes)), reset=1,
                      extra=3 * metrics)
    p = ca.SX.sym("p", p_lay.size)
    nk = ca.SX.sym("nk", 2)
    pv = p_lay.split(p)
    h, reset = pv["h"], pv["reset"]
    s, k, F_past, xs, acc_k = (xk[lay[f]] for f in lay.names)
    sense, step = build_plant_step(plant, uncertain_plant)
    inertial = [pv["inertial"]] if uncertain_plant else []
    tick = build_tick(ctrl, name="tick")
    t = k * h
    wall_now = _wall_at(pv["wall"], t)
    F_e, x, E = sense.call([s, wall_now, *inertial])
    x_d, dx_d, ddx_d, F_d = reference_expr(pv["ref"], t)
    reading = sensor_expr(F_e, F_past, pv["F_delay"]) + nk
    tank = pv["tank"]
    tick_in = {"q": s[:n], "dq": s[n:], "x_d": x_d, "dx_d": dx_d, "ddx_d": ddx_d, "F_d": F_d,
               "F_e": reading,
               **{g: pv[g] for g in GAIN_NAMES}, **{k_: pv[k_] for k_ in TICK_PARAMS},
               **{name: tank[i] for i, name in enumerate(TANK_NAMES)},
               "F_seq": ca.fmod(k + 1, SEQ_MODULUS), "reset": reset, "xs": xs}
    out = tick.call(tick_in)
    s_next = step.call([s, out["tau"], wall_now, h, *inertial])[0]
    every = {"x": x, "x_d": x_d, "F_e": F_e, "F_d": F_d, "tau": out["tau"], "Phi": out["Phi"],
             "z": out["z"],
             "fault": out["fault"], "E": E}
    acc = []
    if metrics:
        extra = pv["extra"]
        acc = [run_metrics.accumulate(acc_k, k, h, every, s, pv["S"], pv["wall"], ctrl.q_min,
                                      ctrl.q_max, extra[0], extra[1:3])]
    xk_next = lay.pack({"s": s_next, "k": k + 1, "F_past": sensor_shift(F_past, F_e),
                        "xs": out["xs_next"], "acc": ca.vcat(acc)}, ca.vcat)
    return xk, p, nk, xk_next, every, sense


def build_device_horizon(ctrl: ArmParams | None = None, plant: ArmParams | None = None,
                         N: int = 4000,
                         name: str = "hic_device_horizon", uncertain_plant: bool = False,
                         metrics: bool = False) -> ca.Function:
    """``hic_device_horizon(s0, h, gains..., wall, ref, F_delay, tank[, inertial], dt, f_c,
    dtau_max, k_stale, noise (2 x N)) -> s (2n x N+1), x, x_d, F_e, F_d, tau, Phi, z, fault, E (each
    . x N+1), E_t (1 x N+1)``: N + 1 ticks of the device loop (see the module's docstring); column k
    is tick k, at t = k h. ``ctrl``: the controller's arm (the tick's; None: the paper's);
    ``plant``: the simulated arm (None: the controller's; with ``uncertain_plant`` its lengths, the
    rest the ``inertial`` input). The tick's parameters (dt = h, f_c, dtau_max, k_stale: checked by
    the caller, ``tick.check_tick_params``) default to ``tick.TICK_DEFAULTS``.

    With ``metrics``: (the same inputs, t_settle, bounds) -> s_end (the state at t = N h),
    ``metrics`` (``sim.metrics.METRIC_NAMES``) and ``window`` (``sim.metrics.window_means``: the
    tuning cost's terms), bounds = (E_max, p_max) (inf: not checked), as
    ``horizon.build_horizon(..., metrics=True)``."""
    if int(N) != N or N < 1:
        raise ValueError(f"N must be a positive whole number of steps, got {N!r}")
    N = int(N)
    ctrl, plant = loop_arms(ctrl, plant)
    n = ctrl.n
    names = device_params(uncertain_plant)
    param_sizes = {**param_layout(n, uncertain_plant).sizes, **dict.fromkeys(TICK_PARAMS, 1)}
    sizes = [param_sizes[k] for k in names]
    xk, p, nk, xk_next, every, sense = _body(ctrl, plant, sizes, uncertain_plant, metrics)
    log = ca.vertcat(*(every[k] for k in LOG_NAMES))
    # what depends on the parameters alone (the gains' checks, the sensor's weights, h / 6, ...),
    # once per horizon: CasADi's extract_parametric splits it off exactly
    body, e_syms, e_exprs = ca.extract_parametric([xk_next, log] if not metrics else [xk_next], p)
    e = ca.vertcat(*e_syms)
    invariants = ca.Function("device_invariants", [p], [ca.vertcat(*e_exprs)], ["p"], ["e"],
                             {"cse": True})
    packed = ca.Function("device_tick", [xk, p, e, nk], body, ["xk", "p", "e", "noise"],
                         ["xk_next"] + ["log"] * (not metrics), {"cse": True})

    s0, hm = ca.MX.sym("s0", 2 * n), ca.MX.sym("h")
    p_in = [ca.MX.sym(k, size) for k, size in zip(names, sizes)]
    noise = ca.MX.sym("noise", 2, N)
    named = dict(zip(names, p_in))
    inertial = [named["inertial"]] if uncertain_plant else []
    # the sensor's buffer starts filled with F0
    F0, _, E0 = sense.call([s0, _wall_at(named["wall"], 0), *inertial])
    # by input: the loop's parameters' (the gains'), the tick's; 0 for s0, h and the noise
    by_name = {**dict(zip(param_names(uncertain_plant), param_defaults(ctrl, uncertain_plant))),
               **{k: TICK_DEFAULTS[k] for k in TICK_PARAMS}}
    defaults = [by_name.get(k, 0.0) for k in ("s0", "h", *names, "noise")]
    x0 = {"s": s0, "k": 0, "F_past": ca.repmat(F0, N_DELAY, 1), "xs": ca.DM.zeros(state_size(n))}
    if metrics:
        settle, bounds = ca.MX.sym("t_settle"), ca.MX.sym("bounds", 2)
        pm = ca.vertcat(hm, *p_in, 0, settle, bounds)  # reset: 0 on every tick
        em = invariants(pm)
        acc0 = ca.vertcat(*run_metrics.initial(F0[1] != 0, E0))
        lay = step_layout(n, "xs", state_size(n), acc0.numel())
        x_N = last_state(packed, N, "device_ticks")(lay.pack({**x0, "acc": acc0}, ca.vcat), pm, em,
                                                    noise)
        # tick N: its sample accumulated (its plant step is not used)
        x_end = packed.call([x_N, pm, em, ca.DM.zeros(2)])[0]
        acc, S, hs = ca.SX.sym("acc", acc0.numel()), ca.SX.sym("S", 2), ca.SX.sym("h")
        close = ca.Function("close", [acc, hs, S], list(run_metrics.outputs(acc, hs, S)),
                            {"cse": True})
        m, window = close(x_end[lay["acc"]], hm, named["S"])
        return ca.Function(name, [s0, hm, *p_in, noise, settle, bounds], [x_N[lay["s"]], m, window],
                           ["s0", "h", *names, "noise", "t_settle", "bounds"],
                           ["s_end", "metrics", "window"],
                           {"default_in": defaults + [run_metrics.T_SETTLE, math.inf]})
    pm = ca.vertcat(hm, *p_in, 0)  # reset: 0 on every tick
    em = invariants(pm)
    lay = step_layout(n, "xs", state_size(n), 0)
    X, L = packed.mapaccum("device_ticks", N)(lay.pack({**x0, "acc": ca.DM.zeros(0, 1)}, ca.vcat),
                                              pm, em, noise)
    last = packed.call([X[:, -1], pm, em, ca.DM.zeros(2)])[1]  # tick N: logged, no noise, no step
    L = ca.horzcat(L, last)
    rows = Layout.of(**{k: every[k].numel() for k in LOG_NAMES})
    logs = [L[rows[k], :] for k in LOG_NAMES]
    e_t = lay.index("xs") + state_index(n, "E_t")
    E_t = ca.horzcat(named["tank"][1], X[e_t, :])  # at each tick's start: E_t0, then the state's
    return ca.Function(name, [s0, hm, *p_in, noise], [ca.horzcat(s0, X[lay["s"], :]), *logs, E_t],
                       ["s0", "h", *names, "noise"], ["s", *LOG_NAMES, "E_t"],
                       {"default_in": defaults})
