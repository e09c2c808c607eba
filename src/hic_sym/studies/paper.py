"""The paper's printed model (section VI-A), transcribed as printed, for audits.

These are *not* the package's model (``ArmModel`` is the derivation); they exist to compare against
it. M is printed with four-decimal constants; the derivation gives 0.438125, 0.14125, 0.14125,
0.0058, 0.0058 and 0.0058 for the constants of M11, M12, M22, M13, M23 and M33, so all but M22
(printed 0.1415) are the derivation's values rounded. The printed C is the transpose of the
Christoffel C except its (1,3) entry, and does not keep dM/dt - 2C skew-symmetric.
"""

from __future__ import annotations

import casadi as ca

from hic_sym.arm.model import ArmModel, spd_solve
from hic_sym.arm.params import ArmParams
from hic_sym.sim.plant import rk4_step

__all__ = ["printed_M", "printed_C", "printed_free_step", "PRINTED_INITIAL_HAND"]

# Section VI-B: q0 = (pi/3, -pi/3, -pi/3) "corresponding to the initial position p = [0.4250
# 0.1299]".
PRINTED_INITIAL_HAND = (0.4250, 0.1299)


def _symbols():
    return ca.SX.sym("q", 3), ca.SX.sym("dq", 3)


def _printed_M_expr(q):
    c2, c3, c23 = ca.cos(q[1]), ca.cos(q[2]), ca.cos(q[1] + q[2])
    m11 = 0.4381 + 0.025 * (10 * c2 + c3 + c23)
    m12 = 0.1413 + 0.0125 * (10 * c2 + 2 * c3 + c23)
    m13 = 0.0058 + 0.0125 * (c3 + c23)
    m22 = 0.1415 + 0.025 * c3
    m23 = 0.0058 + 0.0125 * c3
    m33 = 0.0058
    return ca.vertcat(ca.horzcat(m11, m12, m13), ca.horzcat(m12, m22, m23),
                      ca.horzcat(m13, m23, m33))


def _printed_C_expr(q, dq):
    s2, s3, s23 = ca.sin(q[1]), ca.sin(q[2]), ca.sin(q[1] + q[2])
    d1, d2, d3 = dq[0], dq[1], dq[2]
    k = 0.0125
    return ca.vertcat(
        ca.horzcat(-k * (10 * d2 * s2 + d3 * s3 + (d2 + d3) * s23),
                   k * (10 * d1 * s2 - d3 * s3 + d1 * s23),
                   k * d2 * s3),
        ca.horzcat(-k * (10 * (d1 + d2) * s2 + d3 * s3 + (d1 + d2 + d3) * s23), -k * d3 * s3,
                   k * (d1 + d2) * s3),
        ca.horzcat(-k * (d1 + d2 + d3) * (s3 + s23), -k * (d1 + d2 + d3) * s3, 0),
    )


_q, _dq = _symbols()
printed_M = ca.Function("printed_M", [_q], [_printed_M_expr(_q)], ["q"], ["M"])
printed_C = ca.Function("printed_C", [_q, _dq], [_printed_C_expr(_q, _dq)], ["q", "dq"], ["C"])


def printed_free_step() -> ca.Function:
    """RK4 step (s, h) -> s_next of the unforced paper arm whose Coriolis term is the printed C and
    whose M is the derived one (so the energy drift is the printed C's alone)."""
    model = ArmModel(ArmParams.paper())
    s = ca.SX.sym("s", 6)
    t, h = ca.SX.sym("t"), ca.SX.sym("h")
    q, dq = s[:3], s[3:]
    M = model.M(q)
    ddq = spd_solve(M, -ca.mtimes(printed_C(q, dq), dq))
    ode = ca.Function("printed_ode", [s, t], [ca.vertcat(dq, ddq)], ["s", "t"], ["ds"])
    return ca.Function("printed_free_step", [s, h], [rk4_step(ode, s, t, h, {})], ["s", "h"],
                       ["s_next"])
