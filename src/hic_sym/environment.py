"""The compliant environment of section III: a unilateral spring-damper wall below the hand.

Convention: F_e is the force the hand exerts on the wall. The wall's surface is y = y_wall; with
penetration p = y_wall - y > 0 the wall pushes the hand up with f = K_e p + B_e dp/dt, clipped at 0 so
that it only pushes, never pulls, so F_e = (0, -f). Out of contact F_e = 0. There is no friction.
"""

from __future__ import annotations

import casadi as ca

__all__ = ["wall_force_expr", "N_WALL"]

N_WALL = 3  # (y_wall, K_e, B_e), the generated code's ``wall`` input


def wall_force_expr(x, dx, wall):
    """F_e (2-vector) for hand position x, velocity dx and packed wall = (y_wall, K_e, B_e)."""
    y_wall, K_e, B_e = wall[0], wall[1], wall[2]
    p = y_wall - x[1]
    # out of contact (p <= 0) the force is 0: f times the comparison (0 or 1), not an if_else, which
    # CasADi would push into every product with f (one operation per use of f instead of one in all)
    f = ca.fmax(K_e * p - B_e * dx[1], 0) * (p > 0)
    return ca.vertcat(0, -f)
