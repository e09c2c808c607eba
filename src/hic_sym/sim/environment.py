"""The compliant environment of section III: a unilateral spring-damper wall below the hand.

Convention: F_e is the force the hand exerts on the wall. The wall's surface is y = y_wall; with
penetration p = y_wall - y > 0 the wall pushes the hand up with f = K_e p + B_e dp/dt, clipped at 0
so that it only pushes, never pulls, so F_e = (0, -f). Out of contact F_e = 0. There is no friction.
From t_loss on (default never), the wall gives way: f = 0 (a contact loss).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from hic_sym.arm.params import floats

__all__ = ["WallParams", "FREE_SPACE", "wall_force_expr", "N_WALL", "N_WALL_FORCE", "N_DELAY",
           "F_DELAY_MAX", "sensor_expr", "sensor_shift", "delay_weights", "check_delay"]


@dataclass(frozen=True)
class WallParams:
    """A unilateral compliant wall below the hand: its surface is the line y = y_wall.

    It pushes the hand up with K_e * p + B_e * dp/dt for a penetration p = y_wall - y > 0, clipped
    at zero so that it never pulls. By this package's convention F_e is the force the hand exerts on
    the wall, so F_e = (0, -that).

    Attributes
    ----------
    y_wall
        height of the surface (m).
    K_e
        stiffness (N/m), 0 for free space.
    B_e
        damping (N s/m).
    t_loss
        the time (s) from which the wall gives way (no force: contact lost), >= 0; inf (the default)
        never.
    """

    y_wall: float = 0.1299
    K_e: float = 1.0e4
    B_e: float = 0.0
    t_loss: float = math.inf

    def __post_init__(self) -> None:
        if isinstance(self.t_loss, (str, bytes, bool)) or not hasattr(self.t_loss, "__float__"):
            raise ValueError(f"t_loss must be a time (s) >= 0 or inf (never), got {self.t_loss!r}")
        t_loss = float(self.t_loss)
        if not t_loss >= 0.0:  # (a NaN fails too)
            raise ValueError(f"t_loss must be a time (s) >= 0 or inf (never), got {self.t_loss!r}")
        object.__setattr__(self, "t_loss", t_loss)
        for name in ("y_wall", "K_e", "B_e"):
            v = floats(name, getattr(self, name), 1)[0]
            if name != "y_wall" and v < 0.0:
                raise ValueError(f"{name} must be non-negative, got {v!r}")
            object.__setattr__(self, name, v)

    def vector(self) -> list[float]:
        """The closed loop's packed ``wall`` input: (y_wall, K_e, B_e, t_loss)."""
        return [self.y_wall, self.K_e, self.B_e, self.t_loss]


# A free-space "wall": zero stiffness and damping, so it never produces a force.
FREE_SPACE = WallParams(y_wall=0.0, K_e=0.0, B_e=0.0)

N_WALL = 4  # (y_wall, K_e, B_e, t_loss), the closed loop's ``wall`` input
N_WALL_FORCE = 3  # (y_wall, K_e, B_e), the plant step's ``wall`` input (no time: no t_loss)


def wall_force_expr(x, dx, wall, t=None):
    """F_e (2-vector) for hand position x, velocity dx and packed wall = (y_wall, K_e, B_e[,
    t_loss]); with t and t_loss, no force from t_loss on (t < inf is 1: the force bitwise as
    without)."""
    y_wall, K_e, B_e = wall[0], wall[1], wall[2]
    p = y_wall - x[1]
    # out of contact (p <= 0) the force is 0: f times the comparison (0 or 1), not an if_else, which
    # CasADi would push into every product with f (one operation per use of f instead of one in all)
    f = ca.fmax(K_e * p - B_e * dx[1], 0) * (p > 0)
    if t is not None and wall.numel() > N_WALL_FORCE:
        f = f * (t < wall[3])
    return ca.vertcat(0, -f)


N_DELAY = 3  # the force sensor's buffer: the wall's force at the starts of the last 3 steps
F_DELAY_MAX = float(N_DELAY)  # the longest delay (steps): 3 ms at h = 1 ms


def check_delay(F_delay) -> float:
    """The force sensor's delay F_delay (steps, 0..F_DELAY_MAX; a fraction interpolates between two
    samples), as a float; a ValueError names it and the value otherwise (a bool too)."""
    number = hasattr(F_delay, "__float__") and not isinstance(F_delay, (str, bytes, bool))
    d = float(F_delay) if number else math.nan  # (a string, a bool, None: refused)
    if not 0.0 <= d <= F_DELAY_MAX:  # (a NaN fails too)
        raise ValueError(
            f"F_delay must be a number of steps in [0, {F_DELAY_MAX:g}] (a fraction interpolates), "
            f"got {F_delay!r}")
    return d


def delay_weights(F_delay) -> list:
    """The sensor's weights on its samples F_0 (now), F_1, .., F_N_DELAY (the starts of the last
    steps): the hats w_j = max(0, 1 - abs(F_delay - j)), linear interpolation between samples for a
    fractional delay (steps). ``F_delay`` is a scalar (SX, MX or DM)."""
    return [ca.fmax(0, 1 - ca.fabs(F_delay - j)) for j in range(N_DELAY + 1)]


def sensor_expr(F_e, F_past, F_delay):
    """The force sensor's reading without its noise: the wall's force F_delay steps ago, sum_j w_j
    F_j (``delay_weights``) over F_0 = F_e (now) and F_j = ``F_past`` (2 N_DELAY: the force at the
    starts of the last N_DELAY steps, the latest first). For F_delay 0 and 1 it is the one-step
    sensor it extends, (1 - F_delay) F_e + F_delay F_1, bit for bit (the other weights are exactly
    0, and x + 0 F_j = x for a finite F_j); for a fraction in (0, 1) the weights are those values to
    rounding (1 - abs(d - 1) is not always d to the last bit)."""
    w = delay_weights(F_delay)
    out = F_e * w[0]
    for j in range(1, N_DELAY + 1):
        out = out + F_past[2 * (j - 1):2 * j] * w[j]
    return out


def sensor_shift(F_past, F_new):
    """The sensor's buffer one step on: ``F_new`` (the force at this step's start) first, the oldest
    reading dropped (``sensor_expr``'s F_past, 2 N_DELAY entries)."""
    return ca.vertcat(F_new, F_past[:F_past.numel() - 2])
