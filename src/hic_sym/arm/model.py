"""The arm's dynamics, derived symbolically in CasADi SX from the Lagrangian L = T - V.

Conventions:

- q_i is joint i's angle relative to link i-1; the absolute angle of link i is
  theta_i = q_1 + ... + q_i.
- The plant is  M(q) ddq + C(q, dq) dq + G(q) + tau_f(dq) = tau - J(q)^T F_e,  where F_e is the
  force the hand exerts on the environment (Anderson & Spong's convention, used throughout the
  package) and tau_f = f_v dq + f_c tanh(dq / FRICTION_EPS) the joints' friction, present only when
  the arm has some (``ArmParams.viscous_friction``, ``coulomb_friction``; none by default, and then
  no term is built: the graphs are those without friction). ID and bias include tau_f, so a
  controller whose arm has friction compensates it in its inner loop.

T is written in relative-angle form: the velocity of link k's centre of mass is v_k = sum_a r_ka
dtheta_a e_perp(theta_a), so ``|v_k|^2 = sum_ab r_ka r_kb cos(theta_a - theta_b) dtheta_a
dtheta_b``, with r_ka = l_a for a < k and r_kk = com_k. This is the same T as the one built from
Cartesian positions, with fewer operations, and it leaves M depending on relative angles only.

C comes from M by CasADi's AD (the Christoffel symbols). M itself, and the functions the closed
loop evaluates at every RK4 stage, are closed forms of the same T, where AD's expressions are longer
than needed (n_instructions after cse, inputs and outputs included, paper's arm; ``hic-sym bench``
counts the whole step):

- ``ID(q, dq, ddq) = M ddq + C dq + G`` (inverse dynamics; ``bias`` is ``ID(q, dq, 0)``): the
  Euler-Lagrange equations in the absolute angles theta = L q (L lower-triangular ones), where
  T = 1/2 sum_a I'_a w_a^2 + sum_{a>b} D_ab cos(theta_a - theta_b) w_a w_b (w = dtheta) gives::

      tau_theta,a = sum_b M_theta,ab ddtheta_b
                    + sum_{b != a} D_ab sin(theta_a - theta_b) w_b^2 + G_theta,a

  with M_theta,ab = D_ab cos(theta_a - theta_b), M_theta,aa = I'_a, and tau = L^T tau_theta
  (virtual work). M ddq + bias by AD (Hessian, and dM/dt dq - dT/dq): 105; this form 68. The bias
  alone: 60 by AD, 36 here.
- ``M = L^T M_theta L``, T's Hessian with its constants summed once and its cosines shared with ID:
  35 (36 by AD).
- T itself is built from those products (the energy: 16 instructions a step as the closed loop's
  log, 18 when T had its own cosines).
- ``Jdot_dq(q, dq) = dJ/dt dq`` = -sum_a l_a w_a^2 (cos theta_a, sin theta_a) (the hand's
  centripetal acceleration): 37 operations beyond J by AD (jtimes of J, times dq), 22 here; J is
  the suffix sums of the links' vectors that fk adds up anyway.

Tests hold the closed forms to the AD ones (and both to Pinocchio) at random states.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from hic_sym.arm.params import FRICTION_EPS, ArmParams
from hic_sym.layout import Layout

__all__ = ["ArmModel", "AngleTrig", "arm_model", "inertial_vector", "spd_solve"]


def _suffix_sums(terms: list) -> list:
    """[sum(terms[i:]) for each i], with n - 1 additions (L^T y for L lower-triangular ones)."""
    out = [terms[-1]]
    for t in reversed(terms[:-1]):
        out.append(t + out[-1])
    return out[::-1]


def spd_solve(A: ca.SX, b: ca.SX) -> ca.SX:
    """Solve A x = b for a small symmetric positive-definite SX matrix by an unrolled LDL^T.

    CasADi's generic symbolic ``solve`` builds a QR with far more operations; A here is SPD by
    construction (an inertia matrix, or a DLS normal matrix with a positive damping term). Only the
    lower triangle of A is read, and each pivot is inverted once (n divisions in all).
    """
    n = A.shape[0]
    L = [[None] * n for _ in range(n)]
    d = [None] * n
    inv_d = [None] * n
    for j in range(n):
        dj = A[j, j]
        for k in range(j):
            dj = dj - L[j][k] * L[j][k] * d[k]
        d[j] = dj
        inv_d[j] = 1 / dj
        for i in range(j + 1, n):
            lij = A[i, j]
            for k in range(j):
                lij = lij - L[i][k] * L[j][k] * d[k]
            L[i][j] = lij * inv_d[j]
    y = [None] * n
    for i in range(n):
        yi = b[i]
        for k in range(i):
            yi = yi - L[i][k] * y[k]
        y[i] = yi
    x = [None] * n
    for i in reversed(range(n)):
        xi = y[i] * inv_d[i]
        for k in range(i + 1, n):
            xi = xi - L[k][i] * x[k]
        x[i] = xi
    return ca.vertcat(*x)


class AngleTrig:
    """cos and sin of sums of consecutive joint angles, psi_i + ... + psi_j, from the 2 n cos and
    sin of the angles alone by the addition formulas: cos(a + b) = cos a cos b - sin a sin b,
    sin(a + b) = sin a cos b + cos a sin b, chained left to right.

    Why: every trigonometric term of a planar chain is of such a sum (the links' absolute angles
    theta_a = psi_0 + ... + psi_a, their differences theta_a - theta_b = psi_(b+1) + ... + psi_a),
    so the generated code calls libm's sin and cos n times each instead of once per distinct sum (a
    3-joint arm: 6 calls instead of 12 in the tick). The same chain built twice from the same angles
    is the same graph, so CasADi's ``cse`` shares it between the model and the tasks.

    Parameters
    ----------
    psi
        the joint angles (rad): a CasADi SX column or a sequence of SX scalars.
    """

    def __init__(self, psi):
        n = psi.numel() if hasattr(psi, "numel") else len(psi)
        self._c = [ca.cos(psi[i]) for i in range(n)]
        self._s = [ca.sin(psi[i]) for i in range(n)]
        self._sums = {}

    def of(self, i: int, j: int):
        """(cos, sin) of psi_i + ... + psi_j, i <= j (0-based, inclusive)."""
        if not 0 <= i <= j < len(self._c):
            raise ValueError(
                f"AngleTrig.of: need 0 <= i <= j < {len(self._c)}, got i={i!r}, j={j!r}")
        if (i, j) not in self._sums:
            if i == j:
                self._sums[i, j] = (self._c[i], self._s[i])
            else:
                c, s = self.of(i, j - 1)
                cj, sj = self._c[j], self._s[j]
                self._sums[i, j] = (c * cj - s * sj, s * cj + c * sj)
        return self._sums[i, j]

    def cos(self, i: int, j: int):
        """cos(psi_i + ... + psi_j)."""
        return self.of(i, j)[0]

    def sin(self, i: int, j: int):
        """sin(psi_i + ... + psi_j)."""
        return self.of(i, j)[1]


class ArmModel:
    """Symbolic model of a planar arm. Every attribute named like the maths is a
    ``casadi.Function``:

    - ``M(q) -> M``: inertia matrix, the Hessian of T in dq.
    - ``C(q, dq) -> C``: Coriolis matrix from the Christoffel symbols of M (dM/dt - 2C is skew).
    - ``G(q) -> G``: dV/dq.
    - ``fk(q) -> x``: the hand (end of the last link) in the plane (m).
    - ``J(q) -> J``: dfk/dq.
    - ``Jdot(q, dq) -> Jdot``: dJ/dt.
    - ``Jdot_dq(q, dq) -> a``: dJ/dt dq (closed form).
    - ``bias(q, dq) -> h``: C(q, dq) dq + G(q) (+ tau_f(dq)) (closed form, = ID(q, dq, 0)).
    - ``ID(q, dq, ddq) -> tau``: inverse dynamics M ddq + C dq + G (+ tau_f) (closed form).
    - ``fd(q, dq, tau, F_e) -> ddq``: forward dynamics of the plant above.
    - ``energy(q, dq) -> E``: T + V.
    - ``momentum(q, dq) -> p``: the generalized momentum M dq (closed form).
    - ``momentum_rate(q, dq) -> dp``: its rate with no torque and no force at the hand, dT/dq - G
      (- tau_f) = C^T dq - G (- tau_f) (closed form): the model term of De Luca's momentum
      observer (``control.supervisor``).

    With ``symbolic_inertia`` (True) the masses, centres of mass and inertias are not the numbers of
    ``params`` but an extra last input ``inertial`` = (masses, com, inertias) of every Function, so
    a study can vary the plant without regenerating code (the lengths and limits stay those of
    params); ``inertial_vector(plant)`` is that input for a plant.
    """

    def __init__(self, params: ArmParams, symbolic_inertia: bool = False):
        if not isinstance(params, ArmParams):
            raise ValueError(f"params must be an ArmParams, got {type(params).__name__}")
        self.params = params
        n = params.n
        self.n = n
        q = ca.SX.sym("q", n)
        dq = ca.SX.sym("dq", n)
        tau = ca.SX.sym("tau", n)
        F_e = ca.SX.sym("F_e", 2)
        l = params.lengths
        if symbolic_inertia:
            inertial = ca.SX.sym("inertial", 3 * n)
            parts = Layout.of(masses=n, com=n, inertias=n).split(inertial)  # inertial_vector's
            m, c, inertia = ([parts[k][i] for i in range(n)] for k in parts)
            extra, extra_name = [inertial], ["inertial"]
        else:
            m, c, inertia = params.masses, params.com, params.inertias
            extra, extra_name = [], []

        # the links' relative angles psi = axis_sign q + q_offset (psi = q on the paper's kind of
        # arm, whose graphs stay as they were); derivatives in q are sign times those in psi
        sgn, off = params.axis_sign, params.q_offset
        def signed(v):
            return v if all(s_ == 1 for s_ in sgn) else ca.vertcat(
                *[v[i] if sgn[i] == 1 else -v[i] for i in range(n)])

        psi = signed(q) + ca.DM(off) if any(off) else signed(q)
        dpsi = signed(dq)
        trig = AngleTrig(psi)  # cos, sin of theta_a = psi_0 + ... + psi_a: trig.of(0, a)
        ct = [trig.cos(0, a) for a in range(n)]
        st = [trig.sin(0, a) for a in range(n)]
        dtheta = [ca.sum1(dpsi[: i + 1]) for i in range(n)]
        cy = params.com_y  # the centres of mass off the links' lines (numbers, not symbols)

        # Kinetic energy in relative-angle form; D[a][b] collects sum_k m_k r_ka r_kb, and
        # Pc, Ps are D_ab cos and D_ab sin of theta_a - theta_b (a > b; theta_a - theta_b = q_{b+1}
        # + ... + q_a), shared by T, M, ID and bias.
        D = [[0.0] * n for _ in range(n)]
        for k in range(n):
            r = [l[a] for a in range(k)] + [c[k]]
            for a in range(k + 1):
                for b in range(k + 1):
                    D[a][b] = D[a][b] + m[k] * r[a] * r[b]
            if cy[k]:
                D[k][k] = D[k][k] + m[k] * cy[k] ** 2  # |r_kk|^2 = com_k^2 + com_y_k^2
        # A centre of mass off its line adds Di_ab = m_a com_y_a l_b (a > b) to D's imaginary part
        # (D_ab = sum_k m_k r_ka conj(r_kb) with r_kk = com_k + i com_y_k): Pc gains -Di sin(rel)
        # and Ps (Pc's -d/d rel) gains Di cos(rel).
        Pc, Ps = {}, {}
        for a in range(n):
            for b in range(a):
                c_rel, s_rel = trig.of(b + 1, a)  # theta_a - theta_b = psi_(b+1) + ... + psi_a
                Pc[a, b] = Pc[b, a] = D[a][b] * c_rel
                Ps[a, b] = D[a][b] * s_rel
                if cy[a]:
                    Di = m[a] * cy[a] * l[b]
                    Pc[a, b] = Pc[b, a] = Pc[a, b] - Di * s_rel
                    Ps[a, b] = Ps[a, b] + Di * c_rel
                Ps[b, a] = -Ps[a, b]
        w2 = [dtheta[a] ** 2 for a in range(n)]
        T = 0.5 * sum((D[a][a] + inertia[a]) * w2[a] for a in range(n))
        for a in range(n):
            for b in range(a):
                T = T + Pc[a, b] * (dtheta[a] * dtheta[b])

        # Potential energy: gravity along -y.
        V = 0
        if params.gravity != 0.0:
            for k in range(n):
                y_k = sum(l[a] * st[a] for a in range(k)) + c[k] * st[k]
                if cy[k]:
                    y_k = y_k + cy[k] * ct[k]
                V += m[k] * params.gravity * y_k

        # M, the Hessian of T in dq, written out: M = L^T M_theta L, M_ij = sum_{a >= i, b >= j}
        # M_theta,ab, constants summed first (tests: equal to CasADi's Hessian of the energy)
        M = ca.SX(n, n)
        for i in range(n):
            for j in range(i + 1):
                entry = sum(D[a][a] + inertia[a] for a in range(i, n))
                for a in range(n):
                    for b in range(a):
                        times = (a >= i and b >= j) + (b >= i and a >= j)
                        if times:
                            entry = entry + (Pc[a, b] if times == 1 else 2 * Pc[a, b])
                M[i, j] = M[j, i] = entry if sgn[i] == sgn[j] else -entry
        # Christoffel symbols of the first kind: C_kj = sum_i 1/2
        # (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) dq_i
        dM = [ca.jacobian(M[:, j], q) for j in range(n)]  # dM[j][k, i] = dM_kj / dq_i
        C = ca.SX(n, n)
        for k in range(n):
            for j in range(n):
                C[k, j] = sum(
                    0.5 * (dM[j][k, i] + dM[i][k, j] - dM[j][i, k]) * dq[i] for i in range(n)
                )
        G = ca.gradient(V, q) if params.gravity != 0.0 else ca.SX.zeros(n, 1)

        # closed forms (module docstring): the hand, J, dJ/dt dq from u_a, v_a = l_a (cos, sin)
        # theta_a
        u = [l[a] * ct[a] for a in range(n)]
        v = [l[a] * st[a] for a in range(n)]
        su, sv = _suffix_sums(u), _suffix_sums(v)  # column i of J is the sum over links a >= i
        x = ca.vertcat(su[0],
                       sv[0]) + ca.DM(params.base) if any(params.base) else ca.vertcat(su[0], sv[0])
        J = ca.vertcat(ca.horzcat(*[-sv[i] if sgn[i] == 1 else sv[i] for i in range(n)]),
                      ca.horzcat(*[su[i] if sgn[i] == 1 else -su[i] for i in range(n)]))
        Jdot = ca.reshape(ca.jtimes(ca.vec(J), q, dq), 2, n)
        Jdot_dq = -ca.vertcat(sum(u[a] * w2[a] for a in range(n)),
                              sum(v[a] * w2[a] for a in range(n)))

        # inverse dynamics in absolute angles, tau = L^T (M_theta ddtheta + h_theta + G_theta)
        ddq_in = ca.SX.sym("ddq", n)
        ddpsi = signed(ddq_in)
        ddtheta = [ca.sum1(ddpsi[: i + 1]) for i in range(n)]
        if params.gravity != 0.0:
            # dV/dtheta_a = g cos(theta_a) (m_a c_a + l_a sum_{k > a} m_k) - g m_a com_y_a
            # sin(theta_a)
            G_theta = [params.gravity * (m[a] * c[a] + l[a] * sum(m[k] for k in range(a + 1, n)))
                       * ct[a]
                       for a in range(n)]
            G_theta = [G_theta[a] - params.gravity * m[a] * cy[a] * st[a] if cy[a] else G_theta[a]
                       for a in range(n)]
        else:
            G_theta = [0.0] * n
        rows_id, rows_h = [], []
        for a in range(n):
            acc, cor = (D[a][a] + inertia[a]) * ddtheta[a], G_theta[a]
            for b in range(n):
                if b != a:
                    acc = acc + Pc[a, b] * ddtheta[b]
                    cor = cor + Ps[a, b] * w2[b]
            rows_id.append(acc + cor)
            rows_h.append(cor)
        tau_id = signed(ca.vertcat(*_suffix_sums(rows_id)))  # tau_q = sign * tau_psi (virtual work)
        h = signed(ca.vertcat(*_suffix_sums(rows_h)))
        if params.has_friction:  # tau_f in ID and bias, so in fd too (module docstring)
            zeros = (0.0,) * n
            tau_f = (ca.DM(params.viscous_friction or zeros) * dq
                     + ca.DM(params.coulomb_friction or zeros) * ca.tanh(dq / FRICTION_EPS))
            tau_id, h = tau_id + tau_f, h + tau_f
        ddq = spd_solve(M, tau - h - ca.mtimes(J.T, F_e))
        # the generalized momentum p = dT/ddq = M dq and its rate dp/dt = tau - J^T F_e + dT/dq - G
        # - tau_f (Lagrange's equations), in closed form from the terms ID shares: p_theta,a =
        # (D_aa + I_a) dtheta_a + sum_b Pc_ab dtheta_b, and dT/dpsi_k = -sum Ps_ab dtheta_a dtheta_b
        # over a > b with b < k <= a (Pc_ab's derivative in each angle between the two links)
        rows_p = [(D[a][a] + inertia[a]) * dtheta[a]
                  + sum(Pc[a, b] * dtheta[b] for b in range(n) if b != a) for a in range(n)]
        p_mom = signed(ca.vertcat(*_suffix_sums(rows_p)))
        pair = {(a, b): Ps[a, b] * (dtheta[a] * dtheta[b]) for a in range(n) for b in range(a)}
        dT = [-sum(pair[a, b] for (a, b) in pair if b < k <= a) for k in range(n)]
        dp = signed(ca.vertcat(*[dT[k] - G_k for k, G_k in enumerate(_suffix_sums(G_theta))]))
        if params.has_friction:
            dp = dp - tau_f

        def fn(name, ins, in_names, out, out_name):
            return ca.Function(name, ins + extra, [out], in_names + extra_name, [out_name])

        self.symbolic_inertia = symbolic_inertia
        self.M = fn("M", [q], ["q"], M, "M")
        self.C = fn("C", [q, dq], ["q", "dq"], C, "C")
        self.G = fn("G", [q], ["q"], G, "G")
        self.fk = ca.Function("fk", [q], [x], ["q"], ["x"])
        self.J = ca.Function("J", [q], [J], ["q"], ["J"])
        self.Jdot = ca.Function("Jdot", [q, dq], [Jdot], ["q", "dq"], ["Jdot"])
        self.Jdot_dq = ca.Function("Jdot_dq", [q, dq], [Jdot_dq], ["q", "dq"], ["a"])
        self.bias = fn("bias", [q, dq], ["q", "dq"], h, "h")
        self.ID = fn("ID", [q, dq, ddq_in], ["q", "dq", "ddq"], tau_id, "tau")
        self.fd = fn("fd", [q, dq, tau, F_e], ["q", "dq", "tau", "F_e"], ddq, "ddq")
        self.energy = fn("energy", [q, dq], ["q", "dq"], T + V, "E")
        self.momentum = fn("momentum", [q, dq], ["q", "dq"], p_mom, "p")
        self.momentum_rate = fn("momentum_rate", [q, dq], ["q", "dq"], dp, "dp")

    FUNCTION_NAMES = ("M", "C", "G", "fk", "J", "Jdot", "Jdot_dq", "bias", "ID", "fd", "energy",
                      "momentum", "momentum_rate")

    @property
    def functions(self) -> dict[str, ca.Function]:
        """The model's Functions by name, in a fixed order."""
        return {name: getattr(self, name) for name in self.FUNCTION_NAMES}


@functools.cache
def arm_model(params: ArmParams, symbolic_inertia: bool = False) -> ArmModel:
    """The package's one cache of ``ArmModel(params, symbolic_inertia)``: built once per arm (an
    ``ArmParams`` is frozen, so it is its own key), shared by every module that needs the model's
    Functions for an arm it did not build (the simulator's checks, the analysis' projections)."""
    return ArmModel(params, symbolic_inertia)


def inertial_vector(p: ArmParams) -> np.ndarray:
    """The arm's inertial parameters as the ``inertial`` input of a ``symbolic_inertia`` model (and
    of the uncertain-plant horizon): (masses, com, inertias) stacked, 3 n floats."""
    return np.concatenate([p.masses, p.com, p.inertias])
