"""The arm's dynamics as a regressor, tau = Y(q, dq, ddq) pi, and its base parameters.

The inertial parameters of link k, in link k's frame (x along the link, origin at joint k), are
pi_k = (m_k, mx_k, my_k, Izz_k): the mass, the first moments m c_x and m c_y, and the inertia about
the joint, Izz_k = I_k + m_k (c_x^2 + c_y^2) (``ArmParams.inertias`` are about the centre of mass).
Each joint adds viscous and Coulomb friction, tau_f = fv dq + fc tanh(dq / eps) (eps in rad/s,
``FRICTION_EPS`` unless given: the tanh is a smooth sign, within 1 % of it beyond 2.65 eps).

T and V are linear in pi_k: link k's joint moves at v_k, the link turns at w_k = dtheta_k, and::

    T_k = 1/2 m_k |v_k|^2 + w_k (mx_k (-v_x s_k + v_y c_k) - my_k (v_x c_k + v_y s_k))
          + 1/2 Izz_k w_k^2
    V_k = g (m_k y_k + mx_k s_k + my_k c_k)

(c_k, s_k = cos, sin theta_k; y_k is joint k's height)

so the Euler-Lagrange equations, tau = d/dt dL/ddq - dL/dq, are linear in pi too, and Y is their
CasADi Jacobian in a symbolic pi (exact, not a fit). The kinematics are the model's (theta from
axis_sign q + q_offset, the base, the lengths); tests hold Y pi to ``ArmModel.ID`` and Y to
Pinocchio's ``computeJointTorqueRegressor``.

Not every column of Y acts, and some act only together: ``base_parameters`` finds, by QR of Y
stacked at random states, the combinations beta = E pi that the torques determine (Gautier and
Khalil's base parameters), so that tau = Y[:, independent] beta.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg

from hic_sym.arm.params import FRICTION_EPS, ArmParams, finite_number

__all__ = ["LINK_PARAMETERS", "parameter_names", "inertial_parameters", "friction_parameters",
           "regressor", "BaseParameters", "base_parameters", "stacked"]

LINK_PARAMETERS = ("m", "mx", "my", "Izz")  # per link, in this order; then fv, fc per joint
RANK_TOL = 1e-9  # a column is dependent when QR leaves less than this fraction of its norm


def parameter_names(n: int, friction: bool = True) -> tuple[str, ...]:
    """The names of pi's entries: m1, mx1, my1, Izz1, m2, ..., then fv1..fvn, fc1..fcn."""
    names = tuple(f"{s}{k + 1}" for k in range(n) for s in LINK_PARAMETERS)
    if friction:
        names += tuple(f"fv{k + 1}" for k in range(n)) + tuple(f"fc{k + 1}" for k in range(n))
    return names


def inertial_parameters(p: ArmParams, fv=None, fc=None) -> np.ndarray:
    """The arm's pi (4 n floats, in ``parameter_names`` order), with the friction (fv, fc: n each,
    0 if None) appended when either is given (``friction_parameters(p)`` gives the arm's own)."""
    out = []
    for m, cx, cy, inertia in zip(p.masses, p.com, p.com_y, p.inertias):
        out += [m, m * cx, m * cy, inertia + m * (cx * cx + cy * cy)]
    if fv is None and fc is None:
        return np.asarray(out)
    fric = [np.zeros(p.n) if v is None else np.asarray(v, dtype=float).reshape(p.n)
            for v in (fv, fc)]
    return np.concatenate([out, *fric])


def friction_parameters(p: ArmParams) -> np.ndarray:
    """The arm's full pi with its own friction (zeros where it has none): 6 n floats."""
    zeros = (0.0,) * p.n
    return inertial_parameters(p, p.viscous_friction or zeros, p.coulomb_friction or zeros)


def _lagrangian(p: ArmParams, q, dq, pi):
    """T - V of the arm in pi (module docstring), from the model's kinematics."""
    n = p.n
    psi = [p.axis_sign[i] * q[i] + p.q_offset[i] for i in range(n)]
    dpsi = [p.axis_sign[i] * dq[i] for i in range(n)]
    L = 0
    x, y, vx, vy, theta, w = p.base[0], p.base[1], 0, 0, 0, 0
    for k in range(n):
        theta, w = theta + psi[k], w + dpsi[k]
        c, s = ca.cos(theta), ca.sin(theta)
        m, mx, my, izz = (pi[4 * k + j] for j in range(4))
        L += (0.5 * m * (vx * vx + vy * vy) + w * (mx * (-vx * s + vy * c) - my * (vx * c + vy * s))
              + 0.5 * izz * w * w)
        if p.gravity != 0.0:
            L -= p.gravity * (m * y + mx * s + my * c)
        x, y = x + p.lengths[k] * c, y + p.lengths[k] * s
        vx, vy = vx - p.lengths[k] * s * w, vy + p.lengths[k] * c * w
    return L


def regressor(p: ArmParams, friction: bool = True, eps: float = FRICTION_EPS) -> ca.Function:
    """``Y(q, dq, ddq) -> Y``, n x 4n (n x 6n with friction), with tau = Y pi for pi in
    ``parameter_names`` order (``inertial_parameters``)."""
    if not isinstance(p, ArmParams):
        raise ValueError(f"p must be an ArmParams, got {type(p).__name__}")
    eps = finite_number("eps", eps)
    if eps <= 0.0:
        raise ValueError(f"eps must be positive, got {eps!r}")
    n = p.n
    q, dq, ddq, pi = ca.SX.sym("q", n), ca.SX.sym("dq", n), ca.SX.sym("ddq", n), ca.SX.sym("pi",
            4 * n)
    L = _lagrangian(p, q, dq, pi)
    dL_ddq = ca.gradient(L, dq)
    tau = ca.jtimes(dL_ddq, dq, ddq) + ca.jtimes(dL_ddq, q, dq) - ca.gradient(L, q)
    Y = ca.jacobian(tau, pi)
    if friction:
        Y = ca.horzcat(Y, ca.diag(dq), ca.diag(ca.tanh(dq / eps)))
    return ca.Function("Y", [q, dq, ddq], [ca.simplify(Y) if n <= 3 else Y], ["q", "dq", "ddq"],
                       ["Y"])


@dataclass(frozen=True)
class BaseParameters:
    """The base parameters beta = E pi: the combinations of pi the joint torques determine.

    Attributes
    ----------
    names
        pi's names (``parameter_names``).
    independent
        the indices of pi whose columns of Y span it; tau = Y[:, independent] beta.
    E
        r x len(pi): beta = E pi; E[:, independent] is the identity.
    unused
        names of the parameters that never act on the torques (their columns of Y are 0).
    words
        each base parameter as a sum, e.g. ``Izz1 + l1^2 (m2 + m3)`` (l_k: link k's length).
    lengths
        the link lengths the words name (m).
    """

    names: tuple[str, ...]
    independent: tuple[int, ...]
    E: np.ndarray
    unused: tuple[str, ...]
    words: tuple[str, ...]
    lengths: tuple[float, ...] = ()

    @property
    def count(self) -> int:
        return len(self.independent)

    def of(self, pi) -> np.ndarray:
        """beta for a full parameter vector pi."""
        return self.E @ np.asarray(pi, dtype=float)

    def describe(self) -> str:
        """The base parameters in words, a line each, with what the names mean."""
        lines = [
            f"{len(self.names)} parameters, {self.count} identifiable "
            f"combinations (base parameters):"]
        lines += [f"  beta{i + 1} = {w}" for i, w in enumerate(self.words)]
        if self.unused:
            lines.append(f"  never acting on the torques: {', '.join(self.unused)}")
        lines.append(
            "  (m_k: link k's mass; mx_k, my_k: its m c_x, m c_y in its frame; Izz_k: its inertia "
            "about joint k; fv_k, fc_k: joint k's viscous and Coulomb friction; l_k: its length, "
                     + ", ".join(f"l{k + 1} = {v:g}" for k, v in enumerate(self.lengths)) + " m)")
        return "\n".join(lines)


def stacked(Y: ca.Function, q, dq, ddq) -> np.ndarray:
    """Y at each row of (q, dq, ddq) (K x n each), stacked to K n x len(pi), sample by sample."""
    K = np.asarray(q).shape[0]
    # n x K len(pi)
    out = np.asarray(Y.map(K)(np.asarray(q).T, np.asarray(dq).T, np.asarray(ddq).T))
    n = out.shape[0]
    return out.reshape(n, K, -1).transpose(1, 0, 2).reshape(K * n, -1)


def _order(names: tuple[str, ...]) -> list[int]:
    """The QR's column order: the masses last, so that a mass is the one folded into the parameters
    of the links before it (the usual grouping: Izz_k + l_k^2 m_{k+1}, mx_k + l_k m_{k+1})."""
    return sorted(range(len(names)), key=lambda i: names[i].startswith("m")
                  and names[i][1].isdigit())


# the metres in each link parameter's unit (kg m^power)
LENGTH_POWER = {"m": 0, "mx": 1, "my": 1, "Izz": 2}


def _words(names, i: int, terms: list, lengths) -> str:
    """A base parameter as a sum: its own parameter, then each folded-in one with its coefficient,
    named l_k^e (k the parameter's own link) where it is that value to 1e-9, e the metres the
    coefficient's unit must have (``LENGTH_POWER``: Izz_k + l_k^2 m_j, mx_k + l_k m_j; not guessed
    from the value, which a 1 m link would leave ambiguous), and those of one coefficient grouped:
    ``Izz1 + l1^2 (m2 + m3)``; any other coefficient as its number."""
    own = names[i]

    def split(name):  # "Izz12" -> ("Izz", 11): the parameter's kind and its link (0-based)
        kind = name.rstrip("0123456789")
        return kind, int(name[len(kind):]) - 1

    kind, k = split(own)
    groups: dict[str, list[str]] = {}
    for c, name in terms:
        other = split(name)[0]
        e = LENGTH_POWER.get(kind, -1) - LENGTH_POWER.get(other, -9)
        label = f"{c:.6g}"
        if e in (1, 2) and k < len(lengths):
            v = lengths[k] ** e
            key = f"l{k + 1}" + ("^2" if e == 2 else "")
            label = next((f"{sign}{key}" for sign, sv in (("", v), ("-", -v)) if abs(c - sv)
                          <= 1e-9 * abs(sv)), label)
        groups.setdefault(label, []).append(name)
    parts = [own] + [f"{c} {ms[0]}" if len(ms) == 1 else f"{c} ({' + '.join(ms)})" for c,
                     ms in groups.items()]
    return " + ".join(parts).replace("+ -", "- ")


def base_parameters(p: ArmParams, friction: bool = True, samples: int = 200,
                    seed: int = 0) -> BaseParameters:
    """The base parameters of the arm (``BaseParameters``), from Y at ``samples`` seeded random
    states (q in (-pi, pi), dq and ddq in (-2, 2)). The rank is a pivoted QR's; the columns kept are
    those an unpivoted QR in ``_order`` finds independent, and their count must be that rank."""
    Y = regressor(p, friction)
    rng = np.random.default_rng(seed)
    n = p.n
    W = stacked(Y, rng.uniform(-np.pi, np.pi, (samples, n)), rng.uniform(-2, 2, (samples, n)),
                rng.uniform(-2, 2, (samples, n)))
    names = parameter_names(n, friction)
    norms = np.linalg.norm(W, axis=0)
    acting = norms > RANK_TOL * norms.max()
    order = [i for i in _order(names) if acting[i]]
    Ws = W[:, order] / norms[order]
    R = scipy.linalg.qr(Ws, mode="r")[0]
    independent = sorted(order[j] for j in range(len(order)) if abs(R[j, j]) > RANK_TOL ** 0.5)
    Rp = scipy.linalg.qr(Ws, mode="r", pivoting=True)[0]
    rank = int(np.sum(np.abs(np.diag(Rp)) > RANK_TOL ** 0.5 * abs(Rp[0, 0])))
    if rank != len(independent):
        raise ValueError(f"p: the regressor's rank {rank} and its independent columns "
                         f"({len(independent)}) disagree at these states; try more samples")
    dependent = [i for i in order if i not in independent]
    E = np.zeros((len(independent), len(names)))
    E[:, independent] = np.eye(len(independent))
    if dependent:
        K = np.linalg.lstsq(W[:, independent], W[:, dependent], rcond=None)[0]
        K[np.abs(K) < 1e-9] = 0.0
        E[:, dependent] = K
    words = tuple(_words(names, i, [(E[r, d], names[d]) for d in dependent if E[r, d]], p.lengths)
                  for r, i in enumerate(independent))
    return BaseParameters(names, tuple(independent), E,
                          tuple(names[i] for i in range(len(names)) if not acting[i]),
                          words, p.lengths)
