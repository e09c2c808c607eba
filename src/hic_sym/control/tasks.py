"""The additional task of the redundancy resolution: the joint-limit avoidance cost Phi (the paper's
eq. (8)), the null space of the hand's Jacobian and the task z = N^T grad Phi with its Jacobian J_c
and drift dJ_c dq (section IV-B), in closed form for the paper's arm and by AD for any other."""

from __future__ import annotations

import casadi as ca

from hic_sym.arm.model import AngleTrig
from hic_sym.arm.params import ArmParams

__all__ = ["jla_cost_expr", "null_vector_expr", "null_terms", "null_basis_expr",
           "additional_task_expr"]


def _mid_range(params: ArmParams) -> tuple[list[float], list[float]]:
    """Each joint's mid-range and range (rad), as Phi of eq. (15) measures them."""
    return ([0.5 * (lo + hi) for lo, hi in zip(params.q_min, params.q_max)],
            [hi - lo for lo, hi in zip(params.q_min, params.q_max)])


def jla_cost_expr(params: ArmParams, q):
    """Phi(q) of eq. (15): the mean squared distance from mid-range, in units of the range."""
    mid, rng = _mid_range(params)
    return sum(((q[i] - mid[i]) / rng[i]) ** 2 for i in range(params.n)) / params.n


def null_vector_expr(params: ArmParams, q):
    """N_e = J_e[0,:] x J_e[1,:] for a planar 3-joint arm, in relative-angle form.

    Column i of J_e is r_i rotated by +90 deg, with r_i the vector from joint i to the hand, so
    N_e = (r_2 x r_3, r_3 x r_1, r_1 x r_2) (planar cross products). With r_i = sum_{a >= i} l_a
    e(theta_a) and e(a) x e(b) = sin(b - a)::

        N_1 = l2 l3 sin q3, N_2 = -l1 l3 sin(q2 + q3) - l2 l3 sin q3, N_3 = l1 l2 sin q2 + l1 l3
        sin(q2 + q3)

    It spans J_e's null space wherever J_e has full rank, and costs a few operations instead of the
    cross product of two AD-built rows (tests check both agree).
    """
    As3, Bs23, Cs2 = null_terms(params, q)
    return ca.vertcat(As3, -(As3 + Bs23), Cs2 + Bs23)


def null_terms(params: ArmParams, q):
    """A s3, B s23, C s2 with A = l2 l3, B = l1 l3, C = l1 l2: the products N_e, z, J_c and w
    share."""
    l1, l2, l3 = params.lengths
    t = AngleTrig(q)  # the model's chains of the same angles: cse shares their sin and cos
    return l2 * l3 * t.sin(2, 2), l1 * l3 * t.sin(1, 2), l1 * l2 * t.sin(1, 1)


def null_basis_expr(params: ArmParams, q, J, closed_form: bool = True):
    """A basis N (n x (n - 2)) of the null space of the 2 x n task Jacobian J = J_e(q).

    For n = 3 it is ``null_vector_expr`` (the closed form of J[0,:] x J[1,:]). For n >= 4, column
    k - 2 (k = 3 .. n) is the null vector of the 2 x 3 block of J's columns 1, 2 and k, put back in
    place: with c_i the columns and a x b = a_x b_y - a_y b_x::

        N[1, k-2] = c_2 x c_k,  N[2, k-2] = c_k x c_1,  N[k, k-2] = c_1 x c_2   (zero elsewhere)

    and J N[:, k-2] = c_1 (c_2 x c_k) + c_2 (c_k x c_1) + c_k (c_1 x c_2) = 0 (an identity of plane
    vectors). The columns are independent wherever c_1 x c_2 != 0, i.e. unless the hand lies on the
    line of the first link (c_1 x c_2 = l_1 times the hand's distance from that line); there the
    basis degenerates (and for n = 3 too: that is where N_e vanishes). It is smooth in q, and for n
    = 3 its one column is N_e itself, so both formulations agree (tests; ``closed_form=False``
    builds the general one for n = 3 too)."""
    n = params.n
    if n == 3 and closed_form and params.is_standard:
        return null_vector_expr(params, q)

    def cross(a, b):
        return a[0] * b[1] - a[1] * b[0]

    c = [J[:, i] for i in range(n)]
    d12 = cross(c[0], c[1])
    N = ca.SX.zeros(n, n - 2)
    for k in range(2, n):
        N[0, k - 2] = cross(c[1], c[k])
        N[1, k - 2] = cross(c[k], c[0])
        N[k, k - 2] = d12
    return N


def additional_task_expr(params: ArmParams, q, dq, J, closed_form: bool = True):
    """The additional task of step 2: z = N^T grad Phi (n - 2 entries), J_c = dz/dq and dJ_c/dt dq
    (for n = 2 none: z 0 x 1, J_c 0 x 2, dJ_c/dt dq 0 x 1, empty: they add nothing to the DLS).

    For n >= 4 (and with ``closed_form=False``) J_c and dJ_c/dt dq come from CasADi's AD (jacobian,
    then jtimes of J_c dq): 108 instructions after cse for n = 3 on the closed-form N_e (239 on the
    general basis). For n = 3 they are written out (87, inputs, outputs and constants included):
    with g = grad Phi, g_i = k_i (q_i - mid_i), k_i = 2 / (n range_i^2), and N_e = (A s3, -B s23 - A
    s3, C s2 + B s23) (``null_vector_expr``; A = l2 l3, B = l1 l3, C = l1 l2, s23 = sin(q2 + q3))::

        z = A s3 u + B s23 v + C s2 g3,             u = g1 - g2, v = g3 - g2 J_c = (A k1 s3,
               -(A s3 + B s23) k2 + B c23 v + C c2 g3, A c3 u + (B s23 + C s2) k3 + B c23 v)
        dJ_c/dt dq = -A s3 dq3^2 u + 2 A c3 dq3 du - B s23 w23^2 v + 2 B c23 w23 dv
                     - C s2 dq2^2 g3 + 2 C c2 dq2 k3 dq3

    with du = k1 dq1 - k2 dq2, dv = k3 dq3 - k2 dq2, w23 = dq2 + dq3 (g is linear in q, so its
    second derivative is 0). Tests hold the two to each other to rounding."""
    n = params.n
    if n == 2:  # non-redundant: no self-motion, no additional task
        return ca.SX(0, 1), ca.SX(0, n), ca.SX(0, 1)
    if n != 3 or not closed_form or not params.is_standard:  # closed forms: links along x, axes +z
        z = ca.mtimes(null_basis_expr(params, q, J, closed_form=closed_form).T,
                      ca.gradient(jla_cost_expr(params, q), q))
        J_c = ca.jacobian(z, q)
        return z, J_c, ca.jtimes(ca.mtimes(J_c, dq), q, dq)  # d/dt(J_c) dq = d(J_c dq)/dq dq
    l1, l2, l3 = params.lengths
    A, B, C = l2 * l3, l1 * l3, l1 * l2
    As3, Bs23, Cs2 = null_terms(params, q)
    mid, rng = _mid_range(params)
    k = [2.0 / (n * r ** 2) for r in rng]  # grad Phi = k (q - mid)
    g1, g2, g3 = (k[i] * (q[i] - mid[i]) for i in range(3))
    u, v = g1 - g2, g3 - g2
    t = AngleTrig(q)
    Ac3, Bc23, Cc2 = A * t.cos(2, 2), B * t.cos(1, 2), C * t.cos(1, 1)
    z = As3 * u + Bs23 * v + Cs2 * g3
    Bc23v = Bc23 * v
    J_c = ca.horzcat(k[0] * As3, Bc23v + Cc2 * g3 - k[1] * (As3 + Bs23),
                     Ac3 * u + Bc23v + k[2] * (Bs23 + Cs2))
    dq1, dq2, dq3 = dq[0], dq[1], dq[2]
    w23 = dq2 + dq3
    du, dv, dg3 = k[0] * dq1 - k[1] * dq2, k[2] * dq3 - k[1] * dq2, k[2] * dq3
    Jcdot_dq = (dq3 * (2 * Ac3 * du - As3 * dq3 * u) + w23 * (2 * Bc23 * dv - Bs23 * w23 * v)
                + dq2 * (2 * Cc2 * dg3 - Cs2 * dq2 * g3))
    return z, J_c, Jcdot_dq
