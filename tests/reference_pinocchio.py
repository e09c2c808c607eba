"""An independent model of the same planar arm in Pinocchio (used by the tests only)."""

import numpy as np
import pinocchio as pin

from hic_sym import ArmParams


class PinArm:
    def __init__(self, p: ArmParams):
        model = pin.Model()
        parent = 0
        placement = pin.SE3.Identity()
        for i in range(p.n):
            jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"j{i + 1}")
            # inertia about the centre of mass: Izz from the arm; Ixx, Iyy do not act in the plane
            I_c = np.diag([p.inertias[i] + 1e-3, p.inertias[i] + 1e-3, p.inertias[i]])
            model.appendBodyToJoint(jid, pin.Inertia(p.masses[i], np.array([p.com[i], 0.0, 0.0]), I_c),
                                    pin.SE3.Identity())
            placement = pin.SE3(np.eye(3), np.array([p.lengths[i], 0.0, 0.0]))
            parent = jid
        self.hand = model.addFrame(pin.Frame("hand", parent, 0, placement, pin.FrameType.OP_FRAME))
        model.gravity.linear = np.array([0.0, -p.gravity, 0.0])
        self.model, self.data = model, model.createData()

    def M(self, q):
        M = pin.crba(self.model, self.data, q)
        return np.triu(M) + np.triu(M, 1).T

    def Cdq(self, q, dq):
        return pin.rnea(self.model, self.data, q, dq, np.zeros_like(q)) - self.G(q)

    def G(self, q):
        return pin.computeGeneralizedGravity(self.model, self.data, q)

    def fk(self, q):
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.hand].translation[:2].copy()

    def J(self, q):
        pin.computeJointJacobians(self.model, self.data, q)
        pin.framesForwardKinematics(self.model, self.data, q)
        J = pin.getFrameJacobian(self.model, self.data, self.hand, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return J[:2].copy()

    def Jdot_dq(self, q, dq):
        """The hand's classical acceleration at zero joint acceleration."""
        pin.forwardKinematics(self.model, self.data, q, dq, np.zeros_like(q))
        pin.updateFramePlacements(self.model, self.data)
        a = pin.getFrameClassicalAcceleration(self.model, self.data, self.hand,
                                              pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return a.linear[:2].copy()

    def aba(self, q, dq, tau):
        return pin.aba(self.model, self.data, q, dq, tau)
