"""The arm's dynamics, derived symbolically in CasADi SX from the Lagrangian L = T - V.

Conventions:

- q_i is joint i's angle relative to link i-1; the absolute angle of link i is theta_i = q_1 + ... + q_i.
- The plant is  M(q) ddq + C(q, dq) dq + G(q) = tau - J(q)^T F_e,  where F_e is the force the hand
  exerts on the environment (Anderson & Spong's convention, used throughout the package).

T is written in relative-angle form: the velocity of link k's centre of mass is
v_k = sum_a r_ka dtheta_a e_perp(theta_a), so ``|v_k|^2 = sum_ab r_ka r_kb cos(theta_a - theta_b)
dtheta_a dtheta_b``, with r_ka = l_a for a < k and r_kk = com_k. This is the same T as the one built from
Cartesian positions, with fewer operations, and it leaves M depending on relative angles only.
"""

from __future__ import annotations

import casadi as ca

from .params import ArmParams

__all__ = ["ArmModel", "spd_solve"]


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


class ArmModel:
    """Symbolic model of a planar arm. Every attribute named like the maths is a ``casadi.Function``:

    - ``M(q) -> M``: inertia matrix, the Hessian of T in dq.
    - ``C(q, dq) -> C``: Coriolis matrix from the Christoffel symbols of M (dM/dt - 2C is skew).
    - ``G(q) -> G``: dV/dq.
    - ``fk(q) -> x``: the hand (end of the last link) in the plane (m).
    - ``J(q) -> J``: dfk/dq.
    - ``Jdot(q, dq) -> Jdot``: dJ/dt.
    - ``bias(q, dq) -> h``: C(q, dq) dq + G(q), computed as dM/dt dq - d(T)/dq + G.
    - ``fd(q, dq, tau, F_e) -> ddq``: forward dynamics of the plant above.
    - ``energy(q, dq) -> E``: T + V.

    With ``symbolic_inertia=True`` the masses, centres of mass and inertias are not the numbers of
    ``params`` but an extra last input ``inertial`` = (masses, com, inertias) of every Function, so a
    study can vary the plant without regenerating code (the lengths and limits stay those of params).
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
            m, c, inertia = ([inertial[j * n + i] for i in range(n)] for j in range(3))
            extra, extra_name = [inertial], ["inertial"]
        else:
            m, c, inertia = params.masses, params.com, params.inertias
            extra, extra_name = [], []

        theta = [ca.sum1(q[: i + 1]) for i in range(n)]
        dtheta = [ca.sum1(dq[: i + 1]) for i in range(n)]

        # Kinetic energy in relative-angle form; D[a][b] collects sum_k m_k r_ka r_kb.
        D = [[0.0] * n for _ in range(n)]
        for k in range(n):
            r = [l[a] for a in range(k)] + [c[k]]
            for a in range(k + 1):
                for b in range(k + 1):
                    D[a][b] = D[a][b] + m[k] * r[a] * r[b]
        T = 0
        for a in range(n):
            T += 0.5 * (D[a][a] + inertia[a]) * dtheta[a] ** 2
            for b in range(a):
                # theta_a - theta_b = q_{b+1} + ... + q_a
                T += D[a][b] * ca.cos(ca.sum1(q[b + 1 : a + 1])) * dtheta[a] * dtheta[b]

        # Potential energy: gravity along -y.
        V = 0
        if params.gravity != 0.0:
            for k in range(n):
                y_k = sum(l[a] * ca.sin(theta[a]) for a in range(k)) + c[k] * ca.sin(theta[k])
                V += m[k] * params.gravity * y_k

        M = ca.hessian(T, dq)[0]
        # Christoffel symbols of the first kind: C_kj = sum_i 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) dq_i
        dM = [ca.jacobian(M[:, j], q) for j in range(n)]  # dM[j][k, i] = dM_kj / dq_i
        C = ca.SX(n, n)
        for k in range(n):
            for j in range(n):
                C[k, j] = sum(
                    0.5 * (dM[j][k, i] + dM[i][k, j] - dM[j][i, k]) * dq[i] for i in range(n)
                )
        G = ca.gradient(V, q) if params.gravity != 0.0 else ca.SX.zeros(n, 1)
        # C dq by the cheaper identity C dq = dM/dt dq - dT/dq (dT/dq = 1/2 d(dq^T M dq)/dq).
        Mdot = ca.reshape(ca.jtimes(ca.vec(M), q, dq), n, n)
        h = ca.mtimes(Mdot, dq) - ca.gradient(T, q) + G

        x = ca.vertcat(
            sum(l[a] * ca.cos(theta[a]) for a in range(n)),
            sum(l[a] * ca.sin(theta[a]) for a in range(n)),
        )
        J = ca.jacobian(x, q)
        Jdot = ca.reshape(ca.jtimes(ca.vec(J), q, dq), 2, n)
        ddq = spd_solve(M, tau - h - ca.mtimes(J.T, F_e))

        def fn(name, ins, in_names, out, out_name):
            return ca.Function(name, ins + extra, [out], in_names + extra_name, [out_name])

        self.symbolic_inertia = symbolic_inertia
        self.M = fn("M", [q], ["q"], M, "M")
        self.C = fn("C", [q, dq], ["q", "dq"], C, "C")
        self.G = fn("G", [q], ["q"], G, "G")
        self.fk = ca.Function("fk", [q], [x], ["q"], ["x"])
        self.J = ca.Function("J", [q], [J], ["q"], ["J"])
        self.Jdot = ca.Function("Jdot", [q, dq], [Jdot], ["q", "dq"], ["Jdot"])
        self.bias = fn("bias", [q, dq], ["q", "dq"], h, "h")
        self.fd = fn("fd", [q, dq, tau, F_e], ["q", "dq", "tau", "F_e"], ddq, "ddq")
        self.energy = fn("energy", [q, dq], ["q", "dq"], T + V, "E")

    FUNCTION_NAMES = ("M", "C", "G", "fk", "J", "Jdot", "bias", "fd", "energy")

    @property
    def functions(self) -> dict[str, ca.Function]:
        """The model's Functions by name, in a fixed order."""
        return {name: getattr(self, name) for name in self.FUNCTION_NAMES}
