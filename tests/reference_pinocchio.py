"""An independent model of the same planar arm in Pinocchio (used by the tests only)."""

import numpy as np
import pinocchio as pin

from hic_sym import ArmParams
from hic_sym.bench.oracle import pinocchio_model


class PinArm:
    def __init__(self, p: ArmParams):
        # the model is built by the same function the Pinocchio peer benchmark uses
        self.model, self.data, self.hand = pinocchio_model(p)

    @classmethod
    def from_urdf(cls, urdf: str, gravity: float) -> "PinArm":
        """The arm as Pinocchio's own URDF parser reads it (hand frame "hand")."""
        self = cls.__new__(cls)
        self.model = pin.buildModelFromXML(urdf)
        self.model.gravity.linear = np.array([0.0, -gravity, 0.0])
        self.data = self.model.createData()
        self.hand = self.model.getFrameId("hand")
        return self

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
        J = pin.getFrameJacobian(self.model, self.data, self.hand,
                                 pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return J[:2].copy()

    def Jdot_dq(self, q, dq):
        """The hand's classical acceleration at zero joint acceleration."""
        pin.forwardKinematics(self.model, self.data, q, dq, np.zeros_like(q))
        pin.updateFramePlacements(self.model, self.data)
        a = pin.getFrameClassicalAcceleration(self.model, self.data, self.hand,
                                              pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return a.linear[:2].copy()

    def rnea(self, q, dq, ddq):
        return pin.rnea(self.model, self.data, q, dq, ddq)

    def energy(self, q, dq):
        """Kinetic plus potential energy; the potential's zero is the base's height (as our V's)."""
        return pin.computeKineticEnergy(self.model, self.data, q, dq) + pin.computePotentialEnergy(
            self.model, self.data, q)

    def aba(self, q, dq, tau):
        return pin.aba(self.model, self.data, q, dq, tau)
