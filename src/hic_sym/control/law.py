"""The whole HIC + weighted DLS + JLA law as one CasADi Function, ``hic_controller``.

Conventions (stated once, here and in the README):

- **Force.** F_e is the force the hand exerts on the environment (Anderson & Spong). The plant is
  M ddq + C dq + G = tau - J^T F_e, so the inner loop is tau = M ddq_cmd + C dq + G + J^T F_e.
  The paper's eqs (13), (14) and (16) use the opposite sign (force on the robot); with those read in
  this convention, (14) becomes the inner loop above.
- **Selection.** S is the diagonal of the main task's selection matrix: 1 = position-controlled,
  0 = force-controlled (the paper's rule under eq. (4)). "Position in X, force in Y" is therefore
  S = diag(1, 0); the paper's text for section VI-C prints diag(0, 1), which by its own rule would
  control the force in X (where there is no wall) and the position in Y.

The law, per evaluation:

1. Outer loop, eq. (7), on the hand x = fk(q):
   ddx_cmd = S ddx_d - M_d^-1 [B_d (dx - S dx_d) + K_d S (x - x_d) - (I - S) F_d + F_e].
2. Additional task, eq. (8). The paper leaves it implicit. We take the optimality condition of the
   JLA cost Phi(q) of eq. (15) under the main task: z = N_e(q)^T grad Phi(q), where N_e spans the
   null space of J_e; for a 3-joint arm with a 2-D task N_e = J_e[0,:] x J_e[1,:] (cross product,
   written in closed form by ``null_vector_expr``), for n >= 4 joints the n - 2 columns of
   ``null_basis_expr`` (z has n - 2 entries, with the same scalar M_z, B_z, K_z on each). Phi is
   stationary along the self-motion exactly where z = 0, so z_d = dz_d = ddz_d = 0, S_z = 1, no
   force, and ddz_cmd = -M_z^-1 (B_z dz + K_z z), with J_c = dz/dq and dJ_c/dt from CasADi's AD.
   n = 2 (no redundancy): no additional task, z is a 0 x 1 output, J_c 0 x 2, so step 3 is the DLS
   on J alone; W_c, M_z, B_z, K_z and jla stay inputs (range-checked, unused); Phi is still
   reported.
3. Weighted DLS, eq. (11), with W_c scaled by the on/off weight ``jla``::

     ddq_cmd = [J_e^T W_e J_e + J_c^T W_c J_c + W_v]^-1 [J_e^T W_e (ddx_cmd - dJ_e dq)
               + J_c^T W_c (ddz_cmd - dJ_c dq)]

4. Inner loop, eq. (14) in our sign convention, as in 1.

Safety layer (inside the Function, so the deployed C has it). The requirements are numbered in
docs/safety.md (SR-1 .. SR-10), with the tests that try to break them:

- **Invalid input** (SR-3). A gain outside its range in the one table
  ``hic_sym.control.gain_spec.GAIN_RANGES`` (NaN and infinities included), a state or reference
  entry outside ``INPUT_RANGES`` (+-1e9, which refuses NaN and infinities), or a law result that is
  not finite: the law is bypassed and the torque is the **safe torque** tau_safe = G(q) - D_safe dq
  (pure joint damping on a horizontal arm such as the paper's; gravity held on a vertical one), each
  entry only where its inputs are valid, scaled into tau_max. Fault bit 1. An invalid tau_max,
  D_safe, F_max or w_0 is replaced by the build's own default (``fallback``,
  ``ControllerGains.for_arm`` unless given) for the safe reaction and the bits: a NULL input pointer
  reads 0, which is invalid, and must not give zero torque. Every output is finite: ddq_cmd = 0
  then, and x, dx, Phi, z, w are 0 where they are not finite.
- **Torque limit** (SR-2). The torque is divided by s = max(1, max_i ``|tau_i|`` / tau_max_i / (1 -
  2^-20)): the whole vector shrinks, keeping its direction, so the hand is never pushed in a
  direction the law did not ask for (clipping joints one by one would turn the hand's force). Bit 2
  only when s > 1.
- **Force limit.** If ``|F_e| > F_max``, the desired force in the force-controlled directions goes
  to 0, so those directions follow M_d ddx + B_d dx = -F_e: they back off, compliant. Below the
  limit F_d is clipped to [-F_max, F_max].
- **Singularity.** w = sqrt(det(J_e J_e^T)) = ``|N_e|`` (the manipulability; ``|det J|`` for n = 2).
  W_v > 0 keeps the DLS finite everywhere, the stretched-out arm included. Optional
  Nakamura-Hanafusa damping adds lambda^2 = lambda_max^2 (1 - w / w_0)^2 to W_v when w < w_0
  (lambda_max = 0, the default, is off).
- **Joint-limit barrier** (optional): beyond a limit, ddq_cmd gets -K_jl (q - limit) - B_jl dq for
  that joint: the joint is held near its limit and the hand gives way instead (K_jl = 0, the
  default, is off: the paper's law).
- **Fault bits** (output ``fault``, an integer-valued double): 1 invalid input or result, 2 torque
  scaled down, 4 force limit exceeded, 8 a joint outside its limits, 16 near a singularity
  (w < w_0).
- At the defaults the layer leaves the paper's four scenarios bitwise the law alone (SR-10; the law
  alone is ``controller_expr(..., safety=False)``, tested against a horizon built from it).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import casadi as ca

from hic_sym.arm.model import ArmModel, spd_solve
from hic_sym.arm.params import ArmParams
from hic_sym.control.faults import (
    FAULT_FORCE_LIMIT,
    FAULT_INVALID_INPUT,
    FAULT_JOINT_LIMIT,
    FAULT_NEAR_SINGULARITY,
    FAULT_TORQUE_SATURATED,
    all_ok,
    finite_expr,
    ranges_ok_expr,
    scale_to_limit,
)
from hic_sym.control.gain_spec import GAIN_NAMES, GAIN_RANGES
from hic_sym.control.gains import (
    ControllerGains,
    gain_sizes,
    most_restrictive_limit,
    scalar_default,
    valid_or_default,
)
from hic_sym.control.ranges import INPUT_RANGES, in_range
from hic_sym.control.tank import TankLink, capped_scaling_expr, governed_power_expr
from hic_sym.control.tasks import additional_task_expr, jla_cost_expr, null_terms

__all__ = ["build_controller", "law_expr", "gain_symbols", "scalar_default", "CONTROLLER_INPUTS",
           "CONTROLLER_OUTPUTS", "GAIN_NAMES", "gain_sizes", "safety_layer_expr", "SafetyLayer",
           "state_symbols", "STATE_NAMES", "LawInputs", "LawTerms", "ControllerTerms",
           "controller_expr", "beyond_limits_expr"]

# Parameter inputs, in order, that a study changes without regenerating code.
STATE_NAMES = ("q", "dq", "x_d", "dx_d", "ddx_d", "F_d", "F_e")
CONTROLLER_INPUTS = STATE_NAMES + GAIN_NAMES
CONTROLLER_OUTPUTS = ("tau", "ddq_cmd", "x", "dx", "Phi", "z", "fault", "w")

def gain_symbols(n: int) -> dict[str, ca.SX]:
    """One SX symbol per gain input, sized for an n-joint arm, by name."""
    return {name: ca.SX.sym(name, size) for name, size in gain_sizes(n).items()}


def state_symbols(n: int) -> dict[str, ca.SX]:
    """One SX symbol per state and reference input (``STATE_NAMES``), sized for an n-joint arm."""
    sizes = {"q": n, "dq": n, "x_d": 2, "dx_d": 2, "ddx_d": 2, "F_d": 2, "F_e": 2}
    return {name: ca.SX.sym(name, sizes[name]) for name in STATE_NAMES}


@dataclass(frozen=True)
class LawInputs:
    """The law's inputs, as expressions (SX): the state q, dq (rad, rad/s), the references x_d,
    dx_d, ddx_d (m, m/s, m/s^2) and F_d (N), the force reading F_e (N), the gains ``g`` by name
    (``GAIN_NAMES``); ``beyond``, how far each joint is past its limits, signed (rad; None: no
    joint-limit barrier); ``adaptive_damping``, the singularity's adaptive damping on or off;
    ``F_law`` the desired force the layer's force limit and the law act on (None: F_d; the tick's
    soft start and force integral, ``control.shaping``: the ranges still judge F_d) and ``K_z`` the
    null-space stiffness the law uses (None: g's; the gain table judges g's)."""

    q: ca.SX
    dq: ca.SX
    x_d: ca.SX
    dx_d: ca.SX
    ddx_d: ca.SX
    F_d: ca.SX
    F_e: ca.SX
    g: dict
    beyond: ca.SX | None = None
    adaptive_damping: bool = True
    F_law: ca.SX | None = None
    K_z: ca.SX | None = None


@dataclass(frozen=True)
class LawTerms:
    """What the law computes: the torque ``tau`` (N m) and ``ddq_cmd`` (rad/s^2), the hand's ``x``,
    ``dx`` (m, m/s), the JLA cost ``Phi``, the additional task ``z``, the manipulability ``w``
    (m^2); with an energy tank, the governed actions' power ``power`` (P_np, unscaled, W), the force
    axes' damping power ``dissipation`` (P_d, W) and the scaling ``gamma`` the law applied (capped
    to the step's budget; ``control.tank``); None without a tank."""

    tau: ca.SX
    ddq_cmd: ca.SX
    x: ca.SX
    dx: ca.SX
    Phi: ca.SX
    z: ca.SX
    w: ca.SX
    power: ca.SX | None = None
    dissipation: ca.SX | None = None
    gamma: ca.SX | None = None

    def outputs(self, fault=0) -> tuple:
        """The controller's outputs in CONTROLLER_OUTPUTS order, with ``fault`` (the law alone has
        none)."""
        return self.tau, self.ddq_cmd, self.x, self.dx, self.Phi, self.z, ca.SX(fault), self.w


def law_expr(model: ArmModel, inp: LawInputs, tank: TankLink | None = None) -> LawTerms:
    """The paper's law (steps 1-4 above) on ``inp``, with its optional joint-limit barrier and
    adaptive damping, and the energy tank's link (``control.tank``; None: no tank, the graph as
    without one)."""
    params = model.params
    g, q, dq, W_v, beyond = inp.g, inp.q, inp.dq, inp.g["W_v"], inp.beyond
    x_d, dx_d, ddx_d, F_d, F_e = inp.x_d, inp.dx_d, inp.ddx_d, inp.F_d, inp.F_e
    S = g["S"]
    x = model.fk(q)
    J = model.J(q)
    dx = ca.mtimes(J, dq)
    Jdot_dq = model.Jdot_dq(q, dq)

    F_act = (1 - S) * F_d  # 1. outer loop, eq. (7), below: the force-tracking action
    # 2. additional task: z = N^T grad Phi, N a basis of J's null space (n - 2 entries; for n = 3
    # N = N_e = J[0,:] x J[1,:]; for n = 2 none: z, J_c and dJ_c dq are empty and add nothing below)
    Phi = jla_cost_expr(params, q)
    z, J_c, Jcdot_dq = additional_task_expr(params, q, dq, J)
    dz = ca.mtimes(J_c, dq)
    K_z = g["K_z"] if inp.K_z is None else inp.K_z
    ddz_cmd = -(g["B_z"] * dz + K_z * z) * (1 / g["M_z"])

    # singularity: w = sqrt(det(J J^T)), = |J[0,:] x J[1,:]| for n = 3 (Lagrange's identity), |det
    # J| for n = 2
    if params.n == 3 and params.is_standard:
        As3, Bs23, Cs2 = null_terms(params, q)
        w = ca.sqrt(As3 ** 2 + (As3 + Bs23) ** 2 + (Cs2 + Bs23) ** 2)  # |N_e|
    elif params.n == 2:
        w = ca.fabs(J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0])
    else:
        JJt = ca.mtimes(J, J.T)
        w = ca.sqrt(ca.fmax(JJt[0, 0] * JJt[1, 1] - JJt[0, 1] * JJt[1, 0], 0))
    lam2 = ca.if_else(w < g["w_0"], (g["lambda_max"] * (1 - w / g["w_0"])) ** 2,
                      0) if inp.adaptive_damping else 0

    # 3. weighted DLS, eq. (11)
    W_e = g["W_e"]
    W_c = g["jla"] * g["W_c"]
    A = ca.mtimes(J.T, W_e * J) + W_c * ca.mtimes(J_c.T, J_c) + ca.diag(W_v + lam2)
    # the null-space task's part, scaled by the tank's gamma
    b_z = ca.mtimes(J_c.T, W_c * (ddz_cmd - Jcdot_dq))
    power = dissipation = gamma = None
    # the governed actions' power (unscaled), the force axes' damper's, gamma capped (control.tank)
    if tank is not None:
        power = ca.dot(dx, F_act) + governed_power_expr(model, q, dq, A, b_z)
        dissipation = ca.dot((1 - S) * g["B_d"], dx * dx)
        gamma = tank.gamma if tank.budget is None else capped_scaling_expr(tank.gamma, power,
                tank.budget[0], tank.on)
    # 1. the outer loop's command, the tank scaling F_act by its gamma
    ddx_cmd = S * ddx_d - (
        g["B_d"] * (dx - S * dx_d) + g["K_d"] * S * (x - x_d)
        - (F_act if tank is None else gamma * F_act) + F_e
    ) * (1 / g["M_d"])
    ddq_cmd = spd_solve(A, ca.mtimes(J.T, W_e * (ddx_cmd - Jdot_dq))
                        + (b_z if tank is None else gamma * b_z))

    # optional joint-limit barrier: beyond a limit, a joint is pulled back like a stiff
    # spring-damper (K_jl = B_jl = 0, the default, turns it off and leaves ddq_cmd bitwise
    # unchanged)
    if beyond is not None:
        ddq_cmd = ddq_cmd - (g["K_jl"] * beyond + g["B_jl"] * ((beyond != 0) * dq))

    # 4. inner loop, eq. (14) in the force-on-environment convention
    tau = model.ID(q, dq, ddq_cmd) + ca.mtimes(J.T, F_e)
    return LawTerms(tau, ddq_cmd, x, dx, Phi, z, w, power, dissipation, gamma)


@dataclass(frozen=True)
class SafetyLayer:
    """The law with its safety layer, as expressions (SX). ``shown`` are the controller's outputs
    but the fault (its ``tau`` the controller's torque, each other output where finite, else 0) and
    ``fault`` its fault bits; the parts the device tick reuses: ``ok`` (1 when the law's torque is
    used: every gain in range, the state finite, the result finite), the safe torque scaled into the
    limit ``tau_safe`` with its ``over_safe`` (the factor it was divided by, 1 within the limit),
    the law's torque scaled ``tau_law`` with ``over_law``, the limit in force ``tau_max`` (the
    build's default where the input is invalid) and the fault bits without bit 1 and 2
    (``observed``: 4, 8 and 16); ``law``, the law's own terms (the tank reads its power terms and
    gamma), and ``applied``, the share of the law's torque that reaches the arm (1 / over_law, 0
    under the safe torque)."""

    shown: LawTerms
    fault: ca.SX
    ok: ca.SX
    tau_law: ca.SX
    over_law: ca.SX
    tau_safe: ca.SX
    over_safe: ca.SX
    tau_max: ca.SX
    observed: ca.SX
    law: LawTerms
    applied: ca.SX

    def outputs(self) -> tuple:
        """The controller's outputs, in CONTROLLER_OUTPUTS order."""
        return self.shown.outputs(self.fault)


def beyond_limits_expr(params: ArmParams, q):
    """How far each joint is past its limits, signed (rad; 0 within [q_min, q_max])."""
    return q - ca.fmin(ca.fmax(q, ca.DM(params.q_min)), ca.DM(params.q_max))


def safety_layer_expr(model: ArmModel, inp: LawInputs, fallback: ControllerGains | None = None,
                      tank: TankLink | None = None, F_raw=None, dq_safe=None,
                      D_cap=None, tau_limit=None) -> SafetyLayer:
    """The law (steps 1-4) on ``inp`` inside its safety layer (the module's docstring;
    docs/safety.md) (``inp``'s ``beyond`` and ``adaptive_damping`` are the layer's: the barrier on
    the arm's limits and the adaptive damping on). ``tank``: the energy tank's link (None: none).
    ``F_raw``: the reading the force limit judges (the tick's unfiltered one, so that a force step
    is seen on its own tick, not after the filter's lag; default ``F_e``). ``dq_safe``: the rates
    the safe torque damps (default ``dq``; the tick's 0 where the joint sensor is implausible: a
    frozen dq is no rate). ``D_cap``: the largest damping the safe torque applies (N m s/rad; the
    tick's, ``control.supervisor.damping_cap_expr``; None: D_safe as it is). ``tau_limit``: a
    torque the safe torque adds, a function of its damping D (the tick's limit brake, SR-19,
    ``control.supervisor.limit_brake_expr``, 0 where q or dq is invalid; None: none)."""
    params = model.params
    q, dq, g, F_e = inp.q, inp.dq, inp.g, inp.F_e
    fallback = ControllerGains.for_arm(params) if fallback is None else fallback
    in_table = ranges_ok_expr(GAIN_RANGES, g)
    gains_ok = all_ok(in_table)
    state_ok = ranges_ok_expr(INPUT_RANGES, {k: getattr(inp, k) for k in INPUT_RANGES})
    inputs_ok = all_ok(state_ok)
    tau_max = most_restrictive_limit(g, fallback)
    D_safe = valid_or_default(g, in_table, fallback, "D_safe")
    F_max = valid_or_default(g, in_table, fallback, "F_max")
    w_0 = valid_or_default(g, in_table, fallback, "w_0")
    # force limit: beyond F_max the force-controlled directions get no desired force
    over = ca.sumsqr(F_e if F_raw is None else F_raw) > F_max * F_max
    F_want = inp.F_d if inp.F_law is None else inp.F_law
    F_d_eff = ca.if_else(over, ca.DM.zeros(2), ca.fmin(ca.fmax(F_want, -F_max), F_max))

    beyond = beyond_limits_expr(params, q)
    law = law_expr(model, dataclasses.replace(inp, F_d=F_d_eff, beyond=beyond,
                                              adaptive_damping=True), tank)
    tau_law, ddq_law, x, dx, Phi, z, w = law.tau, law.ddq_cmd, law.x, law.dx, law.Phi, law.z, law.w
    # Every state and reference entry is in its range (within +-INPUT_MAX, which also refuses NaN
    # and infinities), and the law's result must be finite (ddq_law needs no check of its own:
    # tau_law = M ddq_law + ..., with M positive definite).
    ok = gains_ok * inputs_ok * finite_expr(tau_law)

    # the safe torque: G(q) - D dq, D = D_safe (at most D_cap), each entry where its inputs are
    # valid (SR-3)
    D = D_safe if D_cap is None else ca.fmin(D_safe, D_cap)
    rate = D * (dq if dq_safe is None else dq_safe)
    dq_valid = INPUT_RANGES["dq"]
    damped = ca.vertcat(*[ca.if_else(in_range(dq_valid, dq[i], ca.floor), rate[i], 0)
                          for i in range(params.n)])
    q_ok = state_ok["q"]
    tau_safe = (ca.if_else(q_ok, model.G(q), ca.DM.zeros(params.n)) - damped
                if params.gravity != 0.0 else -damped)
    if tau_limit is not None:
        tau_safe = tau_limit(D) + tau_safe
    tau_law_s, over_law = scale_to_limit(tau_law, tau_max)
    tau_safe_s, over_safe = scale_to_limit(tau_safe, tau_max)
    tau = ca.if_else(ok, tau_law_s, tau_safe_s)
    applied = ca.if_else(ok, 1 / over_law, 0) if tank is not None else 1.0
    saturated = ca.if_else(ok, over_law > 1, over_safe > 1)

    outside = (ca.sum1(beyond != 0) > 0) * q_ok  # (a NaN joint is invalid, not outside)
    observed = (FAULT_FORCE_LIMIT * over + FAULT_JOINT_LIMIT * outside
                + FAULT_NEAR_SINGULARITY * ca.if_else(q_ok, w < w_0, 0))
    fault = FAULT_INVALID_INPUT * (1 - ok) + FAULT_TORQUE_SATURATED * saturated + observed

    def shown(v):  # an output where it is finite, else 0 (SR-1)
        return ca.if_else(finite_expr(v), v, ca.DM.zeros(v.shape))

    return SafetyLayer(
        shown=LawTerms(tau=tau, ddq_cmd=ca.if_else(ok, ddq_law, ca.DM.zeros(params.n)), x=shown(x),
                       dx=shown(dx),
                       Phi=shown(Phi), z=shown(z), w=shown(w)), fault=fault,
        ok=ok, tau_law=tau_law_s, over_law=over_law, tau_safe=tau_safe_s, over_safe=over_safe,
        tau_max=tau_max,
        observed=observed, law=law, applied=applied)


@dataclass(frozen=True)
class ControllerTerms:
    """The controller's ``outputs`` (CONTROLLER_OUTPUTS order), the ``law``'s terms and ``applied``,
    the share of the law's torque that reaches the arm (1 without the safety layer): what the tank's
    flows read (``control.tank.tank_flows_expr``)."""

    outputs: tuple
    law: LawTerms
    applied: ca.SX | float


def controller_expr(model: ArmModel, inp: LawInputs, fallback: ControllerGains | None = None,
                    safety: bool = True,
                    tank: TankLink | None = None) -> ControllerTerms:
    """The law with its safety layer, as expressions of ``inp`` (SX). ``safety=False``: the paper's
    law alone (no limits, no barrier, no adaptive damping, no checks; fault 0 and the rest as the
    law computes them), the reference SR-10 is tested against. ``tank``: the energy tank's link
    (None: none)."""
    if not safety:
        law = law_expr(model, dataclasses.replace(inp, beyond=None, adaptive_damping=False), tank)
        return ControllerTerms(law.outputs(), law, 1.0)
    layer = safety_layer_expr(model, inp, fallback, tank)
    return ControllerTerms(layer.outputs(), layer.law, layer.applied)


def build_controller(
    params: ArmParams | None = None, gains: ControllerGains | None = None,
    name: str = "hic_controller"
) -> ca.Function:
    """The law as one SX Function with named inputs CONTROLLER_INPUTS and outputs
    CONTROLLER_OUTPUTS.

    The parameter inputs default to ``gains`` (``ControllerGains.for_arm(params)`` unless given: the
    paper's values, tau_max the arm's own when it has one) through the Function option
    ``default_in``, so a call naming only the state and the references works.
    """
    params = ArmParams.paper() if params is None else params
    gains = ControllerGains.for_arm(params) if gains is None else gains
    if len(gains.W_v) != params.n:
        raise ValueError(f"W_v has {len(gains.W_v)} entries but the arm has {params.n} joints")
    model = ArmModel(params)
    n = params.n
    state = state_symbols(n)
    g = gain_symbols(n)
    outs = controller_expr(model, LawInputs(**{k: state[k] for k in STATE_NAMES}, g=g),
                           fallback=gains).outputs
    defaults = [0.0] * len(STATE_NAMES) + [scalar_default(gains, k) for k in GAIN_NAMES]
    return ca.Function(name, [state[k] for k in STATE_NAMES] + [g[k] for k in GAIN_NAMES],
                       list(outs),
                       list(CONTROLLER_INPUTS), list(CONTROLLER_OUTPUTS), {"default_in": defaults})

