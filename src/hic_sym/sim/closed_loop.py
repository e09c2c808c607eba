"""The closed loop as CasADi Functions: plant + controller + wall + references + force sensor, a
fixed-step RK4 step written in CasADi (``sim.horizon`` makes the whole horizon of them one
Function).

The state is s = (q, dq). At every RK4 stage the wall's force F_e is computed from the plant's hand
at the stage state, the controller is evaluated with the sensor's reading of it, and the plant's
forward dynamics give ddq. The controller and the plant each have their own ``ArmParams``, so a
study can give the plant a mismatched model; with ``uncertain_plant`` the plant's masses, centres of
mass and inertias are an input (``inertial``), so a Monte Carlo over them runs through one compiled
map.

The force sensor reads the wall's force F_delay steps ago (``environment.sensor_expr``: 0 to 3
steps, a fraction interpolating between two samples) plus noise_k: its samples are F_e at the stage
and ``F_prev``, the wall's force at the starts of the last three steps (latest first; the buffer
starts filled with the force at s0), and noise_k is the k-th column of the ``noise`` input, held
over step k. With F_delay = 0 and no noise the controller sees the true force, as in the paper.

The energy tank (``control.tank``) is in the loop's state too: xt = (E_t, W_out, W_in), the tank's
energy, the energy it delivered through the governed actions and what refilled it, integrated by the
same RK4 step as (q, dq) ("stage"), or by the step's Euler increment under the held torque ("zoh");
its parameters are the ``tank`` input (``TANK_NAMES``), E_t starts at E_t0. Each step's draw is
capped (``tank.tank_budget_expr``: P_max = (E_t - E_t_min) / h from the step's start, the ode's and
the log's ``budget`` input, with the refill's P_in_max = (E_t_max - E_t) / h): RK4's weights are
positive and sum to 1, so a step whose stages each deliver at most P_max delivers at most
E_t - E_t_min, and E_t never leaves [E_t_min, E_t_max]. With the tank off (tank[0] = 0) the law's
graph gets products by exactly 1 and the tank's flows are 0: every other output is bitwise as
without the tank.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from hic_sym.arm.model import ArmModel
from hic_sym.arm.params import ArmParams
from hic_sym.control.gains import ControllerGains
from hic_sym.control.law import GAIN_NAMES, LawInputs, controller_expr, gain_symbols, scalar_default
from hic_sym.control.tank import (
    N_TANK,
    N_TANK_STATE,
    TankLink,
    tank_budget_expr,
    tank_flows_expr,
    tank_scaling_expr,
)
from hic_sym.layout import Layout
from hic_sym.sim.environment import N_DELAY, N_WALL, sensor_expr, wall_force_expr
from hic_sym.sim.plant import held_torque_ode, rk4_step, wall_function
from hic_sym.sim.references import N_REF, reference_expr

__all__ = ["ClosedLoop", "build_closed_loop", "build_free_step", "param_names", "param_defaults",
           "param_layout", "loop_state_layout", "LOG_NAMES", "check_logs", "loop_arms"]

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


def param_layout(n: int, uncertain_plant: bool = False) -> Layout:
    """The closed loop's parameters packed in ``param_names`` order, each its symbol's size, for an
    n-joint arm."""
    syms = _parameter_symbols(n, uncertain_plant)
    return Layout.of(**{k: syms[k].numel() for k in param_names(uncertain_plant)})


def loop_state_layout(n: int) -> Layout:
    """The closed loop's state with the tank's, s = (q, dq, xt): the plant's and the tank's
    ``N_TANK_STATE`` (E_t, W_out, W_in)."""
    return Layout.of(q=n, dq=n, xt=N_TANK_STATE)


def param_defaults(ctrl: ArmParams, uncertain_plant: bool) -> list[float]:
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
      is the true wall force; E is the plant's T + V, without the wall's). A log not asked for is
      not computed.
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

    ``safety=False`` closes the loop with the paper's law alone (``controller_expr(...,
    safety=False)``: no limits, checks or barrier), the reference the safety layer is held to at the
    defaults (SR-10). ``extensions=False`` builds the graph without the energy tank's link and the
    wall's t_loss (the tank's state stays at E_t0): the loop as it was before them, which the
    defaults are held to bitwise.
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

    sa = ca.SX.sym("s", (state := loop_state_layout(n)).size)  # (q, dq, xt)
    t, h = ca.SX.sym("t"), ca.SX.sym("h")
    params = _parameter_symbols(n, uncertain_plant)
    g = {k: params[k] for k in GAIN_NAMES}
    inertial = [params["inertial"]] if uncertain_plant else []
    F_prev, noise = ca.SX.sym("F_prev", 2 * N_DELAY), ca.SX.sym("noise", 2)
    # the tank's over the step (W: P_max, P_in_max; control.tank.tank_budget_expr)
    budget = ca.SX.sym("budget", 2)
    p_in = [params[k] for k in names]

    q, dq, xt = state.split(sa).values()
    x_true = pmodel.fk(q)
    t_wall = t if extensions else None
    F_e = wall_force_expr(x_true, ca.mtimes(pmodel.J(q), dq), params["wall"], t_wall)
    F_meas = sensor_expr(F_e, F_prev, params["F_delay"]) + noise
    x_d, dx_d, ddx_d, F_d = reference_expr(params["ref"], t)
    link = (TankLink(tank_scaling_expr(xt[0], params["tank"]), budget, params["tank"][0])
            if extensions else None)
    ctl = controller_expr(cmodel, LawInputs(q, dq, x_d, dx_d, ddx_d, F_d, F_meas, g),
                          safety=safety, tank=link)
    tau, _ddq, _x, _dx, Phi, z, fault, _w = ctl.outputs
    ddq = pmodel.fd(q, dq, tau, F_e, *inertial)
    out_p, in_p = (tank_flows_expr(ctl.law, ctl.applied, budget, xt[0], params["tank"])
                   if extensions else (0, 0))
    dxt = ca.vertcat(in_p - out_p, out_p, in_p)

    ins = [sa, t] + p_in + [F_prev, noise, budget]
    in_names = ["s", "t", *names, "F_prev", "noise", "budget"]
    ode = ca.Function("ode", ins, [ca.vertcat(dq, ddq, dxt)], in_names, ["ds"])
    every = {"x": x_true, "x_d": x_d, "F_e": F_e, "F_d": F_d, "tau": tau, "Phi": Phi, "z": z,
             "fault": fault, **({"E": pmodel.energy(q, dq, *inertial)} if "E" in logs else {})}
    log = ca.Function("log", ins, [every[k] for k in logs], in_names, list(logs))

    s, xt0 = ca.SX.sym("s", 2 * n), ca.SX.sym("xt", state.sizes["xt"])  # the plant's, the tank's
    s_a = ca.vertcat(s, xt0)
    rest = p_in + [F_prev, noise, tank_budget_expr(xt0[0], params["tank"], h)]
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
    defaults = [0.0, 0.0, 0.0] + param_defaults(ctrl, uncertain_plant) + [0.0, 0.0, 0.0]
    step = ca.Function(
        "step", [s, t, h] + p_in + [F_prev, noise, xt0], [s_next] + start + [xt_next],
        ["s", "t", "h", *names, "F_prev", "noise", "xt"], ["s_next", *logs, "xt_next"],
        {"cse": True, "default_in": defaults},
    )
    return ClosedLoop(ode=ode, log=log, step=step, wall=wall, n=n, uncertain_plant=uncertain_plant,
                      sampling=sampling, logs=logs, ctrl=ctrl)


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
