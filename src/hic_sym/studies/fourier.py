"""Joint trajectories as finite Fourier series (Swevers et al., 1997: the exciting trajectory's
form, ``FourierTrajectory``, and its basis, linear in the coefficients), and ``synthetic_log``, a
simulated log of one (the model's inverse dynamics plus friction on the trajectory, with seeded
noise) for the tests, the notebooks and the examples of identification (``studies.identify``,
``studies.excite``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hic_sym.arm.model import arm_model
from hic_sym.arm.params import ArmParams, as_vector, finite_number
from hic_sym.studies.logs import Log

__all__ = ["FourierTrajectory", "fourier_basis", "synthetic_log"]


@dataclass(frozen=True)
class FourierTrajectory:
    """q_j(t) = q0_j + sum_l (a_jl sin(l w t) - b_jl cos(l w t)) / (l w), w = 2 pi / period: a
    finite Fourier series per joint, periodic, its velocity sum_l a_jl cos + b_jl sin.

    Attributes
    ----------
    period
        the series' period (s).
    q0
        the joints' offsets (n, rad).
    a, b
        the sine and cosine coefficients (n x harmonics, rad/s).
    """

    period: float
    q0: tuple[float, ...]
    a: np.ndarray
    b: np.ndarray

    def __post_init__(self) -> None:
        period = finite_number("period", self.period)
        if period <= 0.0:
            raise ValueError(f"period must be positive, got {self.period!r}")
        q0 = tuple(as_vector("q0", self.q0))
        a, b = (np.asarray(getattr(self, k), dtype=float).reshape(len(q0), -1) for k in ("a", "b"))
        if a.shape != b.shape:
            raise ValueError(f"a {a.shape} and b {b.shape} must have the same shape")
        as_vector("a", a)
        as_vector("b", b)
        object.__setattr__(self, "period", period)
        object.__setattr__(self, "q0", q0)
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)

    def __call__(self, t):
        """(q, dq, ddq) at times t, each len(t) x n."""
        Pq, Pd, Pdd = fourier_basis(self.period, self.a.shape[1], t)
        c = np.hstack([self.a, self.b]).T  # (2 harmonics) x n: each joint's (a, b)
        return np.asarray(self.q0) + Pq @ c, Pd @ c, Pdd @ c


def fourier_basis(period: float, harmonics: int, t):
    """(Phi_q, Phi_dq, Phi_ddq), each K x (2 harmonics): a joint's q - q0, dq and ddq at times t are
    Phi @ (a_1..a_L, b_1..b_L) (``FourierTrajectory``'s series, linear in its coefficients: the
    exciting trajectory's optimiser uses the same matrices)."""
    t = np.asarray(t, dtype=float).reshape(-1)
    lw = 2 * np.pi / period * np.arange(1, harmonics + 1)
    s, c = np.sin(np.outer(t, lw)), np.cos(np.outer(t, lw))
    return np.hstack([s / lw, -c / lw]), np.hstack([c, s]), np.hstack([-s * lw, c * lw])


def synthetic_log(p: ArmParams, traj: FourierTrajectory, duration: float, rate: float = 1000.0,
                  q_step: float = 0.0, tau_noise: float = 0.0, seed: int = 0) -> Log:
    """A simulated log: the arm playing ``traj`` exactly, tau = the model's ID (with the arm's own
    friction, if it has some) plus seeded Gaussian noise of standard deviation ``tau_noise`` (N m),
    q rounded to ``q_step`` (rad, an encoder's quantisation; 0: none)."""
    t = np.arange(int(round(finite_number("duration", duration)
                            * finite_number("rate", rate)))) / rate
    q, dq, ddq = traj(t)
    tau = np.asarray(arm_model(p).ID.map(t.size)(q.T, dq.T, ddq.T)).T
    rng = np.random.default_rng(seed)
    tau = tau + finite_number("tau_noise", tau_noise) * rng.standard_normal(tau.shape)
    if q_step:
        q = np.round(q / q_step) * q_step
    return Log(t, q, tau)
