"""The device loop's one-step map and its operating points, for the stability certificate
(``studies.stability``) and the tuner's margin (``studies.margin``).

**The map.** One period h of the loop that ``export c``, the FMU and PIL run (``sampling="tick"``,
``sim.device_horizon``): the plant's sense (the wall's force), the force sensor's delay line
(``environment.sensor_expr``, a fractional delay interpolating), the device tick ``hic_tick`` (its
low-pass force filter, torque-rate limit and the law), the plant's RK4 step over h with the torque
held. Its continuous state z = (q, dq, F_past, F_f, tau_prev, F_i): the plant, the sensor's last
``N_DELAY`` samples, the filter, the torque the rate limit starts from and the force integral
(SR-16; with K_I = 0 it holds, a constant: 0 in the map). The tick's discrete state (latch,
counters) is held at a running, unlatched tick's, the soft start's counter at its cap (the ramp
complete); the energy tank's E_t at E_t0 (its integrator is not a mode of the loop).

**The operating points.** The contact equilibrium of each frozen reference point (x_d(t_i),
F_d(t_i)) along the scenario's path (dx_d = ddx_d = 0): the hand at rest where K_d S
(x - x_d) - (I - S) F_d + F_e(x) = 0 (the outer loop's acceleration zero: on the force axis the wall
presses F_d, on the position axes x = x_d), the self-motion where the additional task's z = 0, the
sensor and the filter reading F_e, the torque the law's. It is polished by Newton's method on the
map itself (a plant that is not the controller's model moves it), where the map's I - A is regular.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from hic_sym.arm.model import ArmModel, arm_model, inertial_vector
from hic_sym.arm.params import ArmParams
from hic_sym.control.law import GAIN_NAMES, build_controller, gain_sizes
from hic_sym.control.shaping import TICKS_ON_MAX
from hic_sym.control.tank import TANK_NAMES
from hic_sym.control.tasks import additional_task_expr
from hic_sym.control.tick import TICK_PARAMS, build_tick, state_layout
from hic_sym.layout import Layout
from hic_sym.sim.environment import N_DELAY, sensor_expr, sensor_shift, wall_force_expr
from hic_sym.sim.plant import build_plant_step

__all__ = ["radius_of", "device_step", "STEP_INPUTS", "state_size", "map_layout", "Equilibrium",
           "OperatingPoint", "rest_pose", "rest_poses", "fixed_point", "contact_equilibrium",
           "reference_at", "path_points", "point_args", "PATH_SUBSTEPS", "FIXED_POINT_TOL"]

STEP_INPUTS = ("z", *GAIN_NAMES, "wall", "x_d", "F_d", "F_delay", *TICK_PARAMS, "tank", "inertial")
"""The inputs of ``device_step``, in order: the state, the gains, the wall (y_wall, K_e, B_e),
the frozen reference, the sensor's delay (steps), the tick's parameters, the tank, the plant's
inertia."""


def radius_of(step: ca.Function, z, *args) -> tuple[float, np.ndarray]:
    """(rho, eigenvalues): the spectral radius of the one-step map ``step(z, *args) -> z_next`` (its
    first input and output) linearized at ``z`` by CasADi's AD, and the eigenvalues of that
    Jacobian. rho < 1: the fixed point is locally asymptotically stable; > 1: perturbations grow."""
    zs = ca.MX.sym("z", step.sparsity_in(0))
    z_next = step.call([zs, *(ca.MX(ca.DM(a)) for a in args)])[0]
    A = ca.Function("A", [zs], [ca.jacobian(z_next, zs)])
    eig = np.linalg.eigvals(np.asarray(A(np.asarray(z, dtype=float))))
    return float(np.max(np.abs(eig))), eig


def map_layout(n: int) -> Layout:
    """The map's state z = (s = (q, dq), F_past, F_f, tau_prev, F_i) for an n-joint arm: the
    plant's state, the force sensor's buffer (``sim.environment.sensor_expr``) and the tick's
    filtered force, last torque and force integral (the rest of the tick's state is constant at a
    rest point)."""
    return Layout.of(s=2 * n, F_past=2 * N_DELAY, F_f=2, tau_prev=n, F_i=2)


def state_size(n: int) -> int:
    """Entries of the map's state z for an n-joint arm (``map_layout``)."""
    return map_layout(n).size


@functools.lru_cache(maxsize=8)
def device_step(ctrl: ArmParams, plant: ArmParams | None = None) -> ca.Function:
    """``device_step(z, gains..., wall, x_d, F_d, F_delay, dt, f_c, dtau_max, k_stale, tank,
    inertial) -> z_next, A``: one period of the device loop (the module's docstring) for the
    controller's arm ``ctrl`` and a plant with ``plant``'s lengths (None: the controller's) whose
    masses, centres of mass and inertias are the input ``inertial`` (``arm.model.inertial_vector``);
    A = dz_next/dz. Kept per arm pair (the certificate, the tuner's constraints and its final
    certificate share one)."""
    plant = ctrl if plant is None else plant
    n = ctrl.n
    z = ca.SX.sym("z", state_size(n))
    g = {k: ca.SX.sym(k, size) for k, size in gain_sizes(n).items()}
    wall, x_d, F_d, F_delay = ca.SX.sym("wall", 3), ca.SX.sym("x_d", 2), ca.SX.sym("F_d",
            2), ca.SX.sym("F_delay")
    tp = {k: ca.SX.sym(k) for k in TICK_PARAMS}
    tank, inertial = ca.SX.sym("tank", len(TANK_NAMES)), ca.SX.sym("inertial", 3 * n)
    s, F_past, F_f, tau_prev, F_i = map_layout(n).split(z).values()
    sense, step = build_plant_step(plant, uncertain_plant=True)
    F_e = sense(s, wall, inertial)[0]
    reading = sensor_expr(F_e, F_past, F_delay)
    layout = state_layout(n)  # the tick's xs at a rest point, field by field
    running = {"F_f": F_f, "tau_prev": tau_prev, "E_t": tank[1], "latch": 0, "seq_prev": 0,
               "stale_count": 0,
               # (x_d at rest: the governor passes it as it is)
               "started": 1, "reset_prev": 0, "x_g": x_d,
               # a joint sensor consistent with the motion (the plausibility check is a comparison:
               # no gradient)
               "q_pred": s[:n] - 0.5 * tp["dt"] * s[n:], "e_q": ca.DM.zeros(n),
               # the soft start complete (its counter at the cap); the force integral a mode
               "ticks_on": TICKS_ON_MAX, "F_i": F_i,
               # the momentum observer at the state's momentum (its residual a comparison: no
               # gradient; about 0 at a rest point, where the torque balances the force)
               "p_hat": arm_model(ctrl).momentum(s[:n], s[n:])}
    xs = ca.vertcat(*[running[k] for k in layout.names])
    out = build_tick(ctrl, name="tick").call({
        "q": s[:n], "dq": s[n:], "x_d": x_d, "dx_d": ca.DM.zeros(2), "ddx_d": ca.DM.zeros(2),
        "F_d": F_d,
        "F_e": reading, **g, **tp, **{k: tank[i] for i, k in enumerate(TANK_NAMES)}, "F_seq": 1,
        "reset": 0, "xs": xs})
    xs_next = out["xs_next"]
    tick_next = state_layout(n).split(xs_next)
    s_next = step(s, out["tau"], wall, tp["dt"], inertial)
    # (with K_I = 0 the tick's integral holds its value, 0 from the zero state: a constant, not a
    # mode of the loop, whose eigenvalue 1 would read as marginal stability)
    z_next = ca.vertcat(s_next, sensor_shift(F_past, F_e), tick_next["F_f"], tick_next["tau_prev"],
                        ca.if_else(tp["K_I"] > 0, tick_next["F_i"], ca.DM.zeros(2)))
    ins = [z, *(g[k] for k in GAIN_NAMES), wall, x_d, F_d, F_delay, *(tp[k] for k in TICK_PARAMS),
           tank, inertial]
    return ca.Function("device_step", ins, [z_next, ca.jacobian(z_next, z)], list(STEP_INPUTS),
                       ["z_next", "A"],
                       {"cse": True})


@dataclass(frozen=True)
class Equilibrium:
    """A fixed point of the device loop's map: the state ``z`` (``device_step``'s), the hand's
    position ``x`` (m) and force on the wall ``F_e`` (N), the residual ``|z_next - z|`` of the map
    there."""

    z: np.ndarray
    x: np.ndarray
    F_e: np.ndarray
    residual: float


@dataclass(frozen=True)
class OperatingPoint:
    """A frozen reference point of the scenario's path: its time t (s), x_d (m), F_d (N)."""

    t: float
    x_d: tuple[float, float]
    F_d: tuple[float, float]


@functools.lru_cache(maxsize=8)
def _rest_solvers(ctrl: ArmParams) -> tuple:
    """The rest conditions' root finders for an arm: (ik, statics, check). ``ik(q0, target) -> q``:
    the hand at ``target`` with the additional task's z = 0 (n - 2 entries); ``statics(q0, S, K_d,
    wall, x_d, F_d) -> q``: the outer loop's acceleration zero on both axes, K_d S
    (x - x_d) - (I - S) F_d + F_e(x) = 0, with z = 0; ``check`` the same residual and the hand's x
    and F_e at q."""
    n = ctrl.n
    model = ArmModel(ctrl)
    q, target = ca.SX.sym("q", n), ca.SX.sym("target", 2)
    S, K_d = ca.SX.sym("S", 2), ca.SX.sym("K_d", 2)
    wall, x_d, F_d = ca.SX.sym("wall", 3), ca.SX.sym("x_d", 2), ca.SX.sym("F_d", 2)
    x = model.fk(q)
    F_e = wall_force_expr(x, ca.SX.zeros(2), wall)
    task = additional_task_expr(ctrl, q, ca.SX.zeros(n), model.J(q))[0]
    rest = ca.vertcat(K_d * S * (x - x_d) - (1 - S) * F_d + F_e, task)
    opts = {"error_on_fail": False, "max_iter": 50, "show_eval_warnings": False}
    ik = ca.rootfinder("ik", "newton", ca.Function("g", [q, target],
                                                   [ca.vertcat(x - target, task)]), opts)
    statics = ca.rootfinder("statics", "newton", ca.Function("g", [q, S, K_d, wall, x_d, F_d],
            [rest]), opts)
    check = ca.Function("check", [q, S, K_d, wall, x_d, F_d], [rest, x, F_e])
    return ik, statics, check


def rest_pose(ctrl: ArmParams, args: dict, q_guess, where: str) -> np.ndarray:
    """The joint angles (rad) at which the loop rests for the frozen reference in ``args`` (the rest
    conditions of ``_rest_solvers``), from ``q_guess``; ValueError naming ``where`` when there is
    none (a force-controlled axis without a wall, a reference out of reach). ``q_guess``: one pose,
    or several (rows), tried in turn."""
    ik, statics, check = _rest_solvers(ctrl)
    S, wall, x_d, F_d = (np.asarray(args[k], dtype=float).ravel()
                         for k in ("S", "wall", "x_d", "F_d"))
    if S[0] == 0 or (S[1] == 0 and wall[1] <= 0):
        axis = "x" if S[0] == 0 else "y"
        raise ValueError(
            f"{where}: no rest point: the force-controlled axis {axis} meets no wall (S = "
            f"{tuple(float(v) for v in S)}, K_e = {wall[1]:g} N/m), so nothing balances F_d there")
    # the hand's rest point: x_d on the position axes, on the force axis the depth that presses F_d
    target = np.array([x_d[0], x_d[1] if S[1] else wall[0] + F_d[1] / wall[1]])
    guesses = [np.asarray(g, dtype=float) for g in np.atleast_2d(np.asarray(q_guess, dtype=float))]
    for guess in guesses:  # Newton from each guess in turn (the first that converges)
        q = np.asarray(ik(guess, target)).ravel()
        q = np.asarray(statics(q, S, args["K_d"], wall, x_d, F_d)).ravel()
        r = np.asarray(check(q, S, args["K_d"], wall, x_d, F_d)[0]).ravel()
        # the rows are forces (N): a position converged to 1e-13 m times the stiffest spring (K_d or
        # the wall's K_e, up to 1e5 N/m) is ~1e-8 N; 1e-12 m of it, and 1e-9 N, is converged
        tol = 1e-9 + 1e-12 * max(float(np.max(np.abs(args["K_d"]))), float(wall[1]))
        if np.all(np.isfinite(q)) and np.max(np.abs(r)) < tol:
            return q
    raise ValueError(
        f"{where}: no rest point of the loop for x_d = {tuple(float(v) for v in np.round(x_d, 4))} "
        f"m, F_d = {tuple(float(v) for v in np.round(F_d, 3))} N (the reference out of "
        f"the arm's reach?)")


def fixed_point(step: ca.Function, ctrl: ArmParams, args: dict, q) -> Equilibrium:
    """The device loop's fixed point for the frozen reference in ``args`` (``device_step``'s inputs
    but z, by name) at the rest pose q (rad, ``rest_pose``): at rest, the sensor's line and the
    filter reading the wall's force, the torque the law's; polished by Newton on the map."""
    n = ctrl.n
    _, _, check = _rest_solvers(ctrl)
    F_e = np.asarray(check(q, args["S"], args["K_d"], args["wall"], args["x_d"],
                           args["F_d"])[2]).ravel()
    tau = np.asarray(_law(ctrl)(q=q, dq=np.zeros(n), x_d=args["x_d"], F_d=args["F_d"], F_e=F_e,
                                **{k: args[k] for k in GAIN_NAMES})["tau"]).ravel()
    lay = map_layout(n)
    z0 = lay.pack({"s": np.concatenate([q, np.zeros(n)]), "F_past": np.tile(F_e, N_DELAY),
                   "F_f": F_e,
                   "tau_prev": tau, "F_i": np.zeros(2)}, np.concatenate)
    rest = [args[k] for k in STEP_INPUTS[1:]]
    z = z0
    z = _polish(step, z, rest)
    z_next = np.asarray(step(z, *rest)[0]).ravel()
    # continuation from the controller's own plant
    if not np.max(np.abs(z_next - z)) < FIXED_POINT_TOL:
        z, i = z0, STEP_INPUTS.index("inertial") - 1
        for s in np.linspace(0.0, 1.0, CONTINUATION + 1):
            part = list(rest)
            part[i] = (1 - s) * inertial_vector(ctrl) + s * np.asarray(rest[i], dtype=float)
            z = _polish(step, z, part)
        z_next = np.asarray(step(z, *rest)[0]).ravel()
    if not np.max(np.abs(z_next - z)) < FIXED_POINT_TOL:
        raise ValueError(
            f"no rest point of the device loop on the wall near q = "
            f"{tuple(round(float(v), 4) for v in q)} "
            f"rad for x_d = {tuple(round(float(v), 4) for v in args['x_d'])} m: "
            f"Newton on the map, and a "
            f"continuation from the controller's own plant, left a residual of "
            f"{np.max(np.abs(z_next - z)):.3g}; the hand does not rest pressing F_d "
            f"there (a plant off "
            "the controller's model under gravity can lift it off the wall)")
    return Equilibrium(z=z, x=np.asarray(check(lay.split(z)["s"][:n], args["S"], args["K_d"],
                                               args["wall"], args["x_d"],
                                               args["F_d"])[1]).ravel(),
                       F_e=np.asarray(lay.split(z_next)["F_past"][:2]),
                       residual=float(np.max(np.abs(z_next - z))))


@functools.lru_cache(maxsize=8)
def _law(ctrl: ArmParams) -> ca.Function:
    return build_controller(ctrl)


def contact_equilibrium(step: ca.Function, ctrl: ArmParams, args: dict, q_guess) -> Equilibrium:
    """The device loop's fixed point for the frozen reference in ``args`` near the joint angles
    ``q_guess`` (rad): ``fixed_point`` at ``rest_pose``."""
    return fixed_point(step, ctrl, args, rest_pose(ctrl, args, q_guess, "the operating point"))


def _polish(step: ca.Function, z, rest, iterations: int = 12):
    """Newton on z - f(z) = 0 from z: full steps (its first may raise the residual before it falls:
    a plant heavier than the controller's model sags off the analytic rest point, and the wall's
    stiffness makes I - A ill-conditioned), the iterate of least residual kept; a singular I - A
    (the self-motion of a redundant arm without its additional task) keeps z."""
    best = z = np.asarray(z, dtype=float)
    out = step(z, *rest)
    r = np.asarray(out[0]).ravel() - z
    r_best = np.max(np.abs(r))
    for _ in range(iterations):
        if r_best < 1e-13:
            break
        try:
            z = z + np.linalg.solve(np.eye(len(z)) - np.asarray(out[1]), r)
        except np.linalg.LinAlgError:
            break
        out = step(z, *rest)
        r = np.asarray(out[0]).ravel() - z
        if not np.all(np.isfinite(r)):
            break
        if np.max(np.abs(r)) < r_best:
            best, r_best = z, np.max(np.abs(r))
    return best


def reference_at(ref, t: float) -> OperatingPoint:
    """The reference (a packed ``Reference.vector()``) frozen at time t (s)."""
    ref = np.asarray(ref, dtype=float).ravel()
    cw, sw = math.cos(ref[12] * t), math.sin(ref[12] * t)
    x_d = ref[0:2] + ref[2:4] * cw + ref[4:6] * sw
    F_d = ref[6:8] + ref[8:10] * cw + ref[10:12] * sw
    return OperatingPoint(float(t), (float(x_d[0]), float(x_d[1])), (float(F_d[0]), float(F_d[1])))


def path_points(ref, T: float, count: int) -> list[OperatingPoint]:
    """``count`` frozen points of the reference (a packed ``Reference.vector()``) evenly over one of
    its periods (2 pi / w, at most T; T for a constant reference), from t = 0."""
    if int(count) != count or count < 1:
        raise ValueError(f"n_path must be a positive whole number, got {count!r}")
    w = float(np.asarray(ref, dtype=float).ravel()[12])
    period = min(2 * math.pi / abs(w), T) if w != 0 else T
    return [reference_at(ref, period * i / int(count)) for i in range(int(count))]


CONTINUATION = 8
"""Where Newton from the analytic rest point fails (a plant far off the controller's model under
gravity), the plant's inertia is moved to its own in 8 steps from the controller's, Newton at
each."""
FIXED_POINT_TOL = 1e-9
"""A fixed point's largest residual ``|f(z) - z|`` (rad, rad/s, N, N m a tick): Newton reaches
~1e-13."""
PATH_SUBSTEPS = 16
"""Rest poses along the path are followed by continuation: Newton from the pose at the last of 16
intermediate reference points between two operating points (a 10 cm jump of x_d in one Newton solve
can land on no solution; 6 mm steps converge in a few iterations)."""


def rest_poses(ctrl: ArmParams, args: dict, ref, ops: list[OperatingPoint], q0) -> list[np.ndarray]:
    """The rest pose (``rest_pose``) at each of ``ops`` (in time order) on the wall of ``args``,
    followed along the reference ``ref`` from the pose q0 (rad) at t = 0 by continuation
    (``PATH_SUBSTEPS``)."""
    out, q, t_prev = [], np.asarray(q0, dtype=float), 0.0
    for op in ops:
        for t in np.linspace(t_prev, op.t, PATH_SUBSTEPS + 1)[1:] if op.t > t_prev else [op.t]:
            at = reference_at(ref, t)
            where = f"the path's point at t = {t:g} s on a wall of {args['wall'][1]:g} N/m"
            q = rest_pose(ctrl, {**args, "x_d": np.array(at.x_d), "F_d": np.array(at.F_d)},
                          [q, q0], where)
        out.append(q)
        t_prev = op.t
    return out


def point_args(fixed: dict, y_wall: float, point, op: OperatingPoint, h: float,
               plant: ArmParams) -> dict:
    """``device_step``'s inputs but z, by name, at one environment of a range (``point``: a
    ``sim.env_range.GridPoint``, its wall, delay and the plant of its mass scale: ``plant``) and one
    frozen reference point ``op``; ``fixed``: the gains, the tick's parameters and the tank, by
    name."""
    return {**fixed, "wall": np.array([y_wall, point.K_e, point.B_e]), "x_d": np.array(op.x_d),
            "F_d": np.array(op.F_d), "F_delay": point.delay_steps(h),
            "inertial": inertial_vector(plant)}
