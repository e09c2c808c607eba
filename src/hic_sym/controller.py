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
   JLA cost Phi(q) of eq. (15) under the main task: z = N_e(q)^T grad Phi(q), where N_e spans the null
   space of J_e; for a 3-joint arm with a 2-D task N_e = J_e[0,:] x J_e[1,:] (cross product, written
   in closed form by ``null_vector_expr``). Phi is
   stationary along the self-motion exactly where z = 0, so z_d = dz_d = ddz_d = 0, S_z = 1, no
   force, and ddz_cmd = -M_z^-1 (B_z dz + K_z z), with J_c = dz/dq and dJ_c/dt from CasADi's AD.
3. Weighted DLS, eq. (11):
   ddq_cmd = [J_e^T W_e J_e + J_c^T W_c J_c + W_v]^-1 [J_e^T W_e (ddx_cmd - dJ_e dq)
             + J_c^T W_c (ddz_cmd - dJ_c dq)],  with W_c scaled by the on/off weight ``jla``.
4. Inner loop, eq. (14) in our sign convention, as in 1.
"""

from __future__ import annotations

import casadi as ca

from .model import ArmModel, spd_solve
from .params import ArmParams, ControllerGains

__all__ = ["build_controller", "CONTROLLER_INPUTS", "CONTROLLER_OUTPUTS", "GAIN_NAMES", "gain_values"]

# Parameter inputs, in order, that a study changes without regenerating code.
GAIN_NAMES = ("S", "M_d", "B_d", "K_d", "W_e", "W_c", "W_v", "M_z", "B_z", "K_z", "jla")
STATE_NAMES = ("q", "dq", "x_d", "dx_d", "ddx_d", "F_d", "F_e")
CONTROLLER_INPUTS = STATE_NAMES + GAIN_NAMES
CONTROLLER_OUTPUTS = ("tau", "ddq_cmd", "x", "dx", "Phi", "z")


def gain_values(gains: ControllerGains) -> dict[str, list[float]]:
    """The gains as the controller's named parameter inputs."""
    out = {}
    for name in GAIN_NAMES:
        v = getattr(gains, name)
        out[name] = list(v) if isinstance(v, tuple) else [v]
    return out


def _gain_symbols(n: int) -> dict[str, ca.SX]:
    sizes = {"S": 2, "M_d": 2, "B_d": 2, "K_d": 2, "W_e": 2, "W_c": 1, "W_v": n,
             "M_z": 1, "B_z": 1, "K_z": 1, "jla": 1}
    return {name: ca.SX.sym(name, sizes[name]) for name in GAIN_NAMES}


def jla_cost_expr(params: ArmParams, q):
    """Phi(q) of eq. (15): the mean squared distance from mid-range, in units of the range."""
    terms = [
        ((q[i] - 0.5 * (lo + hi)) / (hi - lo)) ** 2
        for i, (lo, hi) in enumerate(zip(params.q_min, params.q_max))
    ]
    return sum(terms) / params.n


def null_vector_expr(params: ArmParams, q):
    """N_e = J_e[0,:] x J_e[1,:] for a planar 3-joint arm, in relative-angle form.

    Column i of J_e is r_i rotated by +90 deg, with r_i the vector from joint i to the hand, so
    N_e = (r_2 x r_3, r_3 x r_1, r_1 x r_2) (planar cross products). With r_i = sum_{a >= i} l_a e(theta_a)
    and e(a) x e(b) = sin(b - a):
        N_1 = l2 l3 sin q3,  N_2 = -l1 l3 sin(q2 + q3) - l2 l3 sin q3,  N_3 = l1 l2 sin q2 + l1 l3 sin(q2 + q3).
    It spans J_e's null space wherever J_e has full rank, and costs a few operations instead of the
    cross product of two AD-built rows (tests check both agree).
    """
    l1, l2, l3 = params.lengths
    s2, s3, s23 = ca.sin(q[1]), ca.sin(q[2]), ca.sin(q[1] + q[2])
    return ca.vertcat(l2 * l3 * s3, -l1 * l3 * s23 - l2 * l3 * s3, l1 * l2 * s2 + l1 * l3 * s23)


def controller_expr(model: ArmModel, q, dq, x_d, dx_d, ddx_d, F_d, F_e, g: dict):
    """The law's outputs as expressions of its inputs (SX), in CONTROLLER_OUTPUTS order."""
    params = model.params
    if params.n != 3:
        raise ValueError(
            f"the cross-product additional task needs a 3-joint arm (a 1-D null space), got n = {params.n}"
        )
    S = g["S"]
    x = model.fk(q)
    J = model.J(q)
    dx = ca.mtimes(J, dq)
    Jdot_dq = ca.mtimes(model.Jdot(q, dq), dq)

    # 1. outer loop, eq. (7)
    ddx_cmd = S * ddx_d - (
        g["B_d"] * (dx - S * dx_d) + g["K_d"] * S * (x - x_d) - (1 - S) * F_d + F_e
    ) * (1 / g["M_d"])

    # 2. additional task: z = N_e^T grad Phi, N_e = J[0,:] x J[1,:]
    Phi = jla_cost_expr(params, q)
    z = ca.dot(null_vector_expr(params, q), ca.gradient(Phi, q))
    J_c = ca.jacobian(z, q)
    dz = ca.mtimes(J_c, dq)
    Jcdot_dq = ca.jtimes(dz, q, dq)  # d/dt(J_c) dq = d(J_c dq)/dq dq
    ddz_cmd = -(g["B_z"] * dz + g["K_z"] * z) * (1 / g["M_z"])

    # 3. weighted DLS, eq. (11)
    W_e = g["W_e"]
    W_c = g["jla"] * g["W_c"]
    A = ca.mtimes(J.T, W_e * J) + W_c * ca.mtimes(J_c.T, J_c) + ca.diag(g["W_v"])
    b = ca.mtimes(J.T, W_e * (ddx_cmd - Jdot_dq)) + J_c.T * (W_c * (ddz_cmd - Jcdot_dq))
    ddq_cmd = spd_solve(A, b)

    # 4. inner loop, eq. (14) in the force-on-environment convention
    tau = ca.mtimes(model.M(q), ddq_cmd) + model.bias(q, dq) + ca.mtimes(J.T, F_e)
    return tau, ddq_cmd, x, dx, Phi, z


def build_controller(
    params: ArmParams | None = None, gains: ControllerGains | None = None, name: str = "hic_controller"
) -> ca.Function:
    """The law as one SX Function with named inputs CONTROLLER_INPUTS and outputs CONTROLLER_OUTPUTS.

    The parameter inputs default to ``gains`` (the paper's values unless given) through the Function
    option ``default_in``, so a call naming only the state and the references works.
    """
    params = ArmParams.paper() if params is None else params
    gains = ControllerGains.paper(params.n) if gains is None else gains
    if len(gains.W_v) != params.n:
        raise ValueError(f"W_v has {len(gains.W_v)} entries but the arm has {params.n} joints")
    model = ArmModel(params)
    n = params.n
    state = {
        "q": ca.SX.sym("q", n), "dq": ca.SX.sym("dq", n),
        "x_d": ca.SX.sym("x_d", 2), "dx_d": ca.SX.sym("dx_d", 2), "ddx_d": ca.SX.sym("ddx_d", 2),
        "F_d": ca.SX.sym("F_d", 2), "F_e": ca.SX.sym("F_e", 2),
    }
    g = _gain_symbols(n)
    outs = controller_expr(model, *(state[k] for k in STATE_NAMES), g)
    defaults = [0.0] * len(STATE_NAMES) + [_scalar_default(gains, k) for k in GAIN_NAMES]
    return ca.Function(
        name,
        [state[k] for k in STATE_NAMES] + [g[k] for k in GAIN_NAMES],
        list(outs),
        list(CONTROLLER_INPUTS),
        list(CONTROLLER_OUTPUTS),
        {"default_in": defaults},
    )


def _scalar_default(gains: ControllerGains, name: str) -> float:
    """default_in holds one number per input; a non-uniform default cannot be expressed there."""
    v = getattr(gains, name)
    vals = v if isinstance(v, tuple) else (v,)
    if any(x != vals[0] for x in vals):
        raise ValueError(f"{name} = {v!r}: a compiled default must be uniform; pass it as an input instead")
    return float(vals[0])
