"""The reference the bench and the tests check against: code that shares nothing with the CasADi
graph.

``NumpyController`` is an independent numpy implementation of the HIC + DLS + JLA law, written from
the paper's equations (the impedance target, the weighted damped least squares, the additional
task's closed-form derivatives), not from the CasADi graph in ``hic_sym.control.law``. Both the
bench's checks (``hic_sym.bench.suite``) and the tests (``tests/test_closed_loop.py``,
``benchmarks/bench_cases.py``) use it as their reference. ``pinocchio_model`` builds the same arm in
Pinocchio, an independent rigid-body library (``tests/reference_pinocchio.py`` builds on it), and
``reference_run`` integrates the closed loop with both: Pinocchio's ABA under the numpy law, with
our model's interpreted M and C dq + G only when Pinocchio is not installed.

Everything here is plain numpy (and Pinocchio); nothing is generated or compiled.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from hic_sym.arm.params import ArmParams
from hic_sym.control.gains import ControllerGains
from hic_sym.sim.references import reference_expr

__all__ = ["NumpyController", "pinocchio_model", "PinocchioArm", "InterpretedArm", "wall_force",
           "reference_at", "model_function", "rk4_loop", "closed_loop_field", "law_torque",
           "reference_run"]


class NumpyController:
    """The HIC + DLS + JLA law (without the safety layer) in numpy, written from the paper's
    equations as a user would port it: planar kinematics by hand (angle offsets, axis signs and the
    base included), M and C dq + G given by the caller (a peer engine's), and the additional task's
    derivatives in closed form (n = 3, the paper's kind of arm). For n = 2 there is no additional
    task: ddq_cmd = [J^T W_e J + W_v]^-1 J^T W_e (ddx_cmd - dJ dq). The tests check it against
    ``hic_controller``; the bench checks the generated code against it."""

    def __init__(self, params: ArmParams, gains: ControllerGains):
        if not (params.n == 2 or (params.n == 3 and params.is_standard)):
            raise ValueError(
                f"params: NumpyController writes out n = 2 and the standard n = "
                f"3 arm, got n = {params.n}"
                f"{'' if params.is_standard else ' with offsets, signs or a base'}")
        self.sign, self.offset, self.base = (np.asarray(v, dtype=float) for v in
                                             (params.axis_sign, params.q_offset, params.base))
        self.l = np.asarray(params.lengths)
        self.mid = 0.5 * (np.asarray(params.q_min) + np.asarray(params.q_max))
        self.range = np.asarray(params.q_max) - np.asarray(params.q_min)
        self.n = params.n
        self.g = gains

    def kinematics(self, q, dq):
        """The hand's position x, its Jacobian J and J-dot dq."""
        # the links' absolute angles and rates (exact for the standard arm: 1 q + 0 is q)
        th, dth = np.cumsum(self.sign * q + self.offset), np.cumsum(self.sign * dq)
        c, s = np.cos(th), np.sin(th)
        x = self.base + np.array([self.l @ c, self.l @ s])
        # column i of J is the vector from joint i to the hand, turned by +90 deg (and by the axis
        # sign)
        rx, ry = np.cumsum((self.l * c)[::-1])[::-1], np.cumsum((self.l * s)[::-1])[::-1]
        J = np.vstack([-ry, rx]) * self.sign
        Jdot_dq = -np.array([np.sum(self.l * dth**2 * c), np.sum(self.l * dth**2 * s)])
        return x, J, Jdot_dq

    def task(self, q, dq):
        """z = N_e . grad Phi, its gradient J_c and dJ_c/dt dq, in closed form (see
        control/law.py)."""
        l1, l2, l3 = self.l
        k = 2.0 / (self.n * self.range**2)
        g = k * (q - self.mid)
        phi = np.array([q[2], q[1] + q[2], q[1]])
        dphi = np.array([dq[2], dq[1] + dq[2], dq[1]])
        Dphi = np.array([[0, 0, 1.0], [0, 1.0, 1.0], [0, 1.0, 0]])
        u = np.array([l2 * l3 * (g[0] - g[1]), l1 * l3 * (g[2] - g[1]), l1 * l2 * g[2]])
        Du = np.array([[l2 * l3 * k[0], -l2 * l3 * k[1], 0], [0, -l1 * l3 * k[1], l1 * l3 * k[2]],
                       [0, 0, l1 * l2 * k[2]]])
        du = Du @ dq
        sp, cp = np.sin(phi), np.cos(phi)
        z = float(sp @ u)
        J_c = (cp * u) @ Dphi + sp @ Du
        Jcdot_dq = float(np.sum(-sp * u * dphi**2 + 2 * cp * dphi * du))
        return z, J_c, Jcdot_dq

    def __call__(self, q, dq, x_d, dx_d, ddx_d, F_d, F_e, M, h):
        """(tau, ddq_cmd) for the state, references and measured force, given M(q) and h = C
        dq + G."""
        g = self.g
        S = np.asarray(g.S)
        x, J, Jdot_dq = self.kinematics(q, dq)
        dx = J @ dq
        ddx = S * ddx_d - (np.asarray(g.B_d) * (dx - S * dx_d) + np.asarray(g.K_d) * S * (x - x_d)
                           - (1 - S) * F_d + F_e) / np.asarray(g.M_d)
        W_e, W_c = np.asarray(g.W_e), g.W_c * g.jla
        A = J.T @ (W_e[:, None] * J)
        b = J.T @ (W_e * (ddx - Jdot_dq))
        if self.n == 3:  # the additional task (none for n = 2: no redundancy)
            z, J_c, Jcdot_dq = self.task(q, dq)
            ddz = -(g.B_z * (J_c @ dq) + g.K_z * z) / g.M_z
            A = A + W_c * np.outer(J_c, J_c)
            b = b + J_c * (W_c * (ddz - Jcdot_dq))
        A = A + np.diag(g.W_v)  # (the sums in the order of eq. (11))
        ddq = np.linalg.solve(A, b)
        return M @ ddq + h + J.T @ F_e, ddq


def pinocchio_model(p: ArmParams):
    """The arm in Pinocchio: (model, data, hand frame id); Ixx, Iyy do not act in the plane."""
    import pinocchio as pin

    def rz(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    model = pin.Model()
    parent, origin = 0, np.array([p.base[0], p.base[1], 0.0])
    for i in range(p.n):
        # joint i sits at the end of link i - 1 (the base for the first), turned by its angle
        # offset, and turns about +z or -z: link i's frame has its x axis along the link
        joint = pin.JointModelRZ() if p.axis_sign[i] == 1 else pin.JointModelRevoluteUnaligned(
            np.array([0.0, 0.0, -1.0]))
        jid = model.addJoint(parent, joint, pin.SE3(rz(p.q_offset[i]), origin), f"j{i + 1}")
        I_c = np.diag([p.inertias[i] + 1e-3, p.inertias[i] + 1e-3, p.inertias[i]])
        model.appendBodyToJoint(jid, pin.Inertia(p.masses[i], np.array([p.com[i], p.com_y[i], 0]),
                                                 I_c),
                                pin.SE3.Identity())
        parent, origin = jid, np.array([p.lengths[i], 0.0, 0.0])
    placement = pin.SE3(np.eye(3), origin)
    hand = model.addFrame(pin.Frame("hand", parent, 0, placement, pin.FrameType.OP_FRAME))
    model.gravity.linear = np.array([0, -p.gravity, 0])
    return model, model.createData(), hand


class PinocchioArm:
    """The arm's queries a closed loop needs, answered by Pinocchio: the hand (x, J), the dynamics
    (M, C dq + G) and the forward dynamics under a joint force (ABA)."""

    def __init__(self, p: ArmParams):
        import pinocchio as pin

        self.pin = pin
        self.n = p.n
        self.model, self.data, self.hand_frame = pinocchio_model(p)
        self.frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def hand(self, q):
        pin = self.pin
        pin.computeJointJacobians(self.model, self.data, q)
        pin.framesForwardKinematics(self.model, self.data, q)
        x = self.data.oMf[self.hand_frame].translation[:2]
        return x, pin.getFrameJacobian(self.model, self.data, self.hand_frame, self.frame)[:2]

    def dynamics(self, q, dq):
        M = self.pin.crba(self.model, self.data, q)
        return np.triu(M) + np.triu(M, 1).T, self.pin.rnea(self.model, self.data, q, dq,
                                                           np.zeros(self.n))

    def forward(self, q, dq, tau):
        return self.pin.aba(self.model, self.data, q, dq, tau)


@functools.cache
def model_function(name: str) -> ca.Function:
    """The paper's arm's interpreted ``ArmModel`` Function ``name`` (the package's one model
    cache)."""
    from hic_sym.arm.model import arm_model

    return arm_model(ArmParams.paper()).functions[name]


class InterpretedArm:
    """The same queries as ``PinocchioArm`` without Pinocchio: the hand by the numpy law's own
    kinematics, M and C dq + G from our model's interpreted Functions (so not independent of our
    model, only of the generated code)."""

    def __init__(self, p: ArmParams):
        if p != ArmParams.paper():
            raise ValueError(f"InterpretedArm models the paper's arm only, got params = {p!r}")
        self.n = p.n
        self.law = NumpyController(p, ControllerGains.paper(p.n))

    def hand(self, q):
        x, J, _ = self.law.kinematics(q, np.zeros(self.n))
        return x, J

    def dynamics(self, q, dq):
        return np.array(model_function("M")(q)), np.array(model_function("bias")(q, dq)).ravel()

    def forward(self, q, dq, tau):
        M, bias = self.dynamics(q, dq)
        return np.linalg.solve(M, tau - bias)


def wall_force(x, dx, wall):
    """F_e, the force the hand exerts on the wall (y_wall, K_e, B_e[, t_loss]): it only pushes (the
    oracle has no time: the benchmarks run without a contact loss)."""
    y_wall, K_e, B_e = wall[:3]
    p = y_wall - x[1]
    f = max(K_e * p - B_e * dx[1], 0.0) if p > 0 else 0.0
    return np.array([0.0, -f])


def reference_at(t, ref):
    """x_d, dx_d, ddx_d, F_d at t as numpy arrays (sim.references.reference_expr on numbers)."""
    return reference_expr(ref, t)


def rk4_loop(s0, N, h, field, held=None):
    """N classical RK4 steps of ``field(s, t)`` from s0: the (N + 1, len(s0)) trajectory. With
    ``held``, u = held(s, t) is computed once at each step's start and the stages call ``field(s, t,
    u)`` (a zero-order hold)."""
    s = np.array(s0, dtype=float)
    out = np.empty((N + 1, s.size))
    out[0] = s
    for k in range(N):
        t = k * h
        u = () if held is None else (held(s, t),)
        k1 = field(s, t, *u)
        k2 = field(s + 0.5 * h * k1, t + 0.5 * h, *u)
        k3 = field(s + 0.5 * h * k2, t + 0.5 * h, *u)
        k4 = field(s + h * k3, t + h, *u)
        s = s + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        out[k + 1] = s
    return out


def closed_loop_field(arm, torque, wall):
    """The closed loop on ``arm`` (a ``PinocchioArm``, ``InterpretedArm`` or alike) against the
    wall: (field, sample). ``field(s, t)`` is ds with the controller's torque at s, ``field(s, t,
    tau)`` ds under a held tau; ``sample(s, t)`` is the controller's torque at s. ``torque(q, dq, t,
    F_e)`` is the controller."""
    n = arm.n

    def contact(s):
        q, dq = s[:n], s[n:]
        x, J = arm.hand(q)
        return q, dq, J, wall_force(x, J @ dq, wall)

    def sample(s, t):
        q, dq, _, F_e = contact(s)
        return torque(q, dq, t, F_e)

    def field(s, t, tau=None):
        q, dq, J, F_e = contact(s)
        if tau is None:
            tau = torque(q, dq, t, F_e)
        return np.concatenate([dq, arm.forward(q, dq, tau - J.T @ F_e)])

    return field, sample


def law_torque(arm, law: NumpyController, ref):
    """The numpy law as ``closed_loop_field``'s controller, M and C dq + G from ``arm``."""
    def torque(q, dq, t, F_e):
        return law(q, dq, *reference_at(t, ref), F_e, *arm.dynamics(q, dq))[0]

    return torque


def reference_run(s0, N, h, params, gains: ControllerGains, sampling: str = "stage"):
    """The reference trajectory for the horizon cases, by a path that shares no generated code with
    them: Pinocchio's ABA under the numpy law if Pinocchio is installed, else the numpy law on our
    model's interpreted M and C dq + G. ``sampling`` as ``simulate``'s: "stage" evaluates the law at
    every RK4 stage, "zoh" once a step, its torque held over the step. Returns (trajectory, what
    it is)."""
    if sampling not in ("stage", "zoh"):
        raise ValueError(f"sampling must be 'stage' or 'zoh', got {sampling!r}")
    p = ArmParams.paper()
    try:
        arm, what = PinocchioArm(p), "Pinocchio ABA + numpy law"
    except ImportError:
        arm, what = InterpretedArm(p), "numpy law + interpreted model"
    field, sample = closed_loop_field(arm, law_torque(arm, NumpyController(p, gains),
                                                      params["ref"]), params["wall"])
    if sampling == "zoh":
        return rk4_loop(s0, N, h, field, held=sample), f"{what}, torque held over each step"
    return rk4_loop(s0, N, h, field), what
