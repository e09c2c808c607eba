"""Desired trajectories, built as CasADi expressions of t inside the graph.

Both of the paper's references (section VI-B and VI-C) belong to one family, a constant plus a
harmonic of angular frequency w on each axis:

    x_d(t) = c_x + a_x cos(w t) + b_x sin(w t)        (m, per axis) F_d(t) = c_F + a_F cos(w
    t) + b_F sin(w t)        (N, per axis)

The coefficients are an input of the generated code, so a study can change them without regenerating
it; their time derivatives are exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from hic_sym.arm.params import as_vector

__all__ = ["Reference", "reference_expr", "N_REF"]

N_REF = 13  # length of Reference.vector()


@dataclass(frozen=True)
class Reference:
    """Coefficients of the reference family above.

    Attributes
    ----------
    c, a, b
        constant, cosine and sine parts of the desired hand position (m), one per axis.
    c_F, a_F, b_F
        the same for the desired force F_d exerted on the environment (N).
    w
        angular frequency (rad/s).
    """

    c: tuple[float, float]
    a: tuple[float, float] = (0.0, 0.0)
    b: tuple[float, float] = (0.0, 0.0)
    c_F: tuple[float, float] = (0.0, 0.0)
    a_F: tuple[float, float] = (0.0, 0.0)
    b_F: tuple[float, float] = (0.0, 0.0)
    w: float = math.pi / 2

    def __post_init__(self) -> None:
        for name in ("c", "a", "b", "c_F", "a_F", "b_F"):
            object.__setattr__(self, name, tuple(float(v)
                                                 for v in as_vector(name, getattr(self, name), 2)))
        object.__setattr__(self, "w", float(as_vector("w", self.w, 1)[0]))

    def vector(self) -> np.ndarray:
        """Packed as the generated code's ``ref`` input."""
        return np.array([*self.c, *self.a, *self.b, *self.c_F, *self.a_F, *self.b_F, self.w])

    @classmethod
    def circle(cls, centre, radius: float, period: float, F_d=(0.0, 0.0)) -> Reference:
        """A circle of ``radius`` (m) about ``centre`` (m), once every ``period`` (s),
        anticlockwise, from centre + (radius, 0); a constant desired force ``F_d`` (N)."""
        (r,), (P,) = as_vector("radius", radius, 1), as_vector("period", period, 1)
        if r <= 0.0 or P <= 0.0:
            raise ValueError(
                f"radius and period must be positive, got radius = {r!r}, period = {P!r}")
        return cls(c=centre, a=(r, 0.0), b=(0.0, r), c_F=F_d, w=2 * math.pi / P)

    @classmethod
    def line(cls, start, end, period: float, F_d=(0.0, 0.0)) -> Reference:
        """Back and forth along the segment from ``start`` to ``end`` (m), smoothly (a cosine in
        time): at ``start`` at t = 0, at ``end`` at period / 2, back at ``period`` (s); a constant
        ``F_d`` (N)."""
        s, e, (P,) = as_vector("start", start, 2), as_vector("end", end, 2), as_vector("period",
                period, 1)
        if P <= 0.0:
            raise ValueError(f"period must be positive, got {P!r}")
        return cls(c=(s + e) / 2, a=(s - e) / 2, c_F=F_d, w=2 * math.pi / P)

    @classmethod
    def paper_ic(cls) -> Reference:
        """Section VI-B: X_d = 0.3250 + 0.1 cos(pi t/2), Y_d = 0.1799 - 0.05 cos(pi t/2)."""
        return cls(c=(0.3250, 0.1799), a=(0.1, -0.05))

    @classmethod
    def paper_hic(cls, y_wall: float) -> Reference:
        """Section VI-C: X_d = 0.3250 + 0.1 cos(pi t/2), F_d,y = -30 + 5 sin(pi t/2).

        y is force-controlled, so its desired position only labels the plots: the wall's surface
        ``y_wall`` (m).
        """
        return cls(c=(0.3250, y_wall), a=(0.1, 0.0), c_F=(0.0, -30.0), b_F=(0.0, 5.0))


def reference_expr(ref, t):
    """x_d, dx_d, ddx_d and F_d at time t, for a packed reference ``ref`` (SX or MX)."""
    c, a, b = ref[0:2], ref[2:4], ref[4:6]
    c_F, a_F, b_F = ref[6:8], ref[8:10], ref[10:12]
    w = ref[12]
    cw, sw = ca.cos(w * t), ca.sin(w * t)
    x_d = c + a * cw + b * sw
    # (w b) and (w a), w^2 depend on the coefficients only: evaluated once, not at every t
    dx_d = (w * b) * cw - (w * a) * sw
    ddx_d = (w * w) * (c - x_d)
    F_d = c_F + a_F * cw + b_F * sw
    return x_d, dx_d, ddx_d, F_d
