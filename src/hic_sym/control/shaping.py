"""What the device tick shapes between its inputs and the law (docs/safety.md, SR-14 to SR-16), as
expressions (SX) the tick (``control.tick``) composes; each is off at its default, and off leaves
the law's inputs bitwise as they are (a product by exactly 1, a selection):

- the **soft start** (SR-14, tick parameter ``t_soft``): over the first t_soft seconds after the
  tick starts, or after a latch clears, the law pursues s F_d + (1 - s) F_fb (F_fb the force it
  feeds back), so that the force error it sees, s (F_fb - F_d), rises from 0 by the smoothstep
  s(u) = u^2 (3 - 2 u), u = (k + 1) dt / (t_soft + dt) (k the ticks before, state ``ticks_on``),
  and the null-space task's stiffness K_z is scaled by s + 1e-3 (1 - s) (so that K_z stays
  positive, in its range): the landing on a wall and the additional task start from rest rather
  than from a step, and a restart against the wall (after a latch) holds the force the hand
  presses rather than pulling it off;
- **force feedback on the force axes only** (SR-15, ``F_axes_only``): the law sees (1 - S) F_f
  instead of the filtered force F_f (its outer loop and the inner loop's J^T F_e), so that a
  reading on a position-controlled axis (noise, friction) does not move that axis; the force limit
  still judges the raw reading;
- the **force integral** (SR-16, ``K_I``, ``F_i_max``): F_i += dt K_I (1 - S) (F_d - F_f), each
  entry clipped to +-F_i_max (anti-windup: in free space, where F_f stays 0, it winds up to
  F_i_max, which bounds the force's overshoot on landing), added to the desired force the law
  pursues; 0 with K_I = 0 (off) whatever the state holds, restarted from 0 after a latched tick and
  on a reset edge (state ``F_i``).
"""

from __future__ import annotations

import casadi as ca

__all__ = ["TICKS_ON_MAX", "K_Z_FLOOR", "soft_start_expr", "force_integral_expr",
           "ticks_on_next_expr"]

TICKS_ON_MAX = 2.0 ** 24
"""The soft start's counter stops at 2^24 ticks (exact in float32, whose whole numbers above it are
not all representable): the ramp counts as complete there whatever t_soft (4.7 h at 1 kHz)."""
K_Z_FLOOR = 1e-3
"""The soft start's smallest factor on K_z (at its start): K_z's range is open at 0."""


def soft_start_expr(ticks_on, dt, t_soft):
    """SR-14: the soft start's factor on this tick, in (0, 1]: the smoothstep s(u) = u^2 (3 - 2 u),
    u = min((``|k|`` + 1) dt / (t_soft + dt), 1) (k = ``ticks_on``, the ticks before this one, read
    as its magnitude): from s(dt / (t_soft + dt)) on the first tick to exactly 1 from k dt >= t_soft
    on, and exactly 1 where ``t_soft`` is 0 (off: (``|k|`` + 1) dt / dt >= 1). No division by 0,
    so that the map's derivatives stay finite (``studies.linearize``). The counter's cap 2^24
    completes the ramp for every t_soft in its range (<= 1000 s) where dt >= 60 us (a faster tick
    with a longer t_soft stops its ramp below full force)."""
    u = ca.fmin((ca.fabs(ticks_on) + 1) * dt / (t_soft + dt), 1)
    return u * u * (3 - 2 * u)


def ticks_on_next_expr(ticks_on, unlatched):
    """SR-14: the counter's next value: one more, up to ``TICKS_ON_MAX``, times ``unlatched`` (0 on
    a latched tick: the ramp restarts when the latch clears). The count is read as its magnitude
    (the tick writes none below 0; the state's range is +-2^24, one comparison): an invalid count
    read as it is, an infinity or a NaN, gives the cap, not a NaN, before the product by 0 (the tick
    latches on it)."""
    return ca.fmin(ca.fabs(ticks_on) + 1, TICKS_ON_MAX) * unlatched


def force_integral_expr(F_i_prev, F_d, F_f, S, dt, K_I, F_i_max):
    """SR-16: (the integral the law adds to F_d on this tick, 2 entries): (1 - S) clip(F_i_prev +
    dt K_I (F_d - F_f)), each entry clipped to [-F_i_max, F_i_max] (fmin and fmax: a NaN from an
    invalid input, on which the tick latches, becomes a bound; the state then holds 0), 0 on the
    position-controlled axes (no neutral mode there, and nothing wound up where S changes). With
    K_I = 0 (off), or a step dt K_I that rounds to 0, it is 0 times that: +-0 whatever the state
    holds (a corrupted F_i does not act), so that the law sees F_d + (+-0) = F_d. ``F_d`` is the
    desired force the law pursues (after the soft start), ``F_f`` the force it sees."""
    step = dt * K_I
    F_i = ca.fmin(ca.fmax(F_i_prev + step * (F_d - F_f), -F_i_max), F_i_max)
    # off (a step dt K_I of 0: K_I = 0, or so small that the product underflows, as 1e-44 does in
    # float32): times 0, +-0 whatever the state held, its derivative 0 (no kink at the map's
    # operating point, as a bound of 0 would put there)
    return ((1 - S) * (step > 0)) * F_i
