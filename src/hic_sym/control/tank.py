"""An energy tank for the HIC law: the non-passive actions draw from a bounded virtual reservoir.

The derivation (docs/passivity.md has it at length, with the figures measured).

**The port.** The controller meets the arm at the joints: it delivers the power P = dq^T tau. The
law's torque (``control.law``, step 4) is tau = M ddq_cmd + C dq + G + J^T F_e with, from the DLS
(step 3), ddq_cmd = A^-1 b, A = J^T W_e J + J_c^T W_c J_c + W_v and b linear in the commands. Under
the inner loop the hand follows the target dynamics of eq. (7) on each axis i::

    M_d,i ddx_i + B_d,i (dx_i - S_i dx_d,i) + K_d,i S_i (x_i - x_d,i) = S_i M_d,i ddx_d,i + (1 - S_i) F_d,i - F_e,i

With the storage H = 1/2 dx^T M_d dx (force axes) + 1/2 e^T M_d e' + 1/2 e^T K_d e on the position
axes in the error coordinates e = x - x_d (e' = de/dt), dH/dt = -sum_i B_d,i v_i^2 - v^T F_e
+ dx^T (1 - S) F_d, with v_i = dx_i - S_i dx_d,i. So:

- the **damping** dissipates sum_i B_d,i v_i^2 >= 0 in the target dynamics. The tank is refilled
  from the **force axes'** damper only: at the port its torque M A^-1 J^T W_e (-(1 - S) B_d dx / M_d)
  takes out P_d = dq^T M A^-1 J^T W_e ((1 - S) B_d dx / M_d) (clipped at 0: with the DLS's residual
  it is not sign-definite at every instant). The position axes' damper dissipates what the moving
  reference puts in (below); that energy is not the tank's to hand on (measured: refilled from every
  axis, the X axis' tracking kept the tank full after a contact loss and the force action ran on);
- the **spring and the feed-forward of the moving reference** on the position axes are passive in
  the error coordinates: the stored energy is the error's, and the reference's own motion
  (x_d, dx_d, ddx_d) is the frame the error is measured in. What the reference does on the
  environment through that frame is dx_d^T F_e on the position axes, and it does work by design
  (the task is to move the hand along it): it is not metered by the tank, so that the tank never
  changes tracking. In the paper's studies it is zero: the position axis is X, and the wall
  (``sim.environment``, frictionless) exerts no force along X. A wall with friction would need it
  metered too; that is not done here.
- the **force-tracking action** on the force axes, (1 - S) F_d, is a source: it does the work
  dx^T (1 - S) F_d, unbounded if contact is lost (the hand accelerates towards F_d / B_d and keeps
  going). It draws from the tank.
- the **null-space (JLA) task** acts through the DLS on the self-motion; null-space projection is not
  passive (Dietrich et al., RA-L 2017), so it draws from the tank too.

Both governed actions enter b linearly: b_np = J^T W_e (1 - S) F_d / M_d + J_c^T W_c (ddz_cmd -
dJ_c dq), so their torque is tau_np = M A^-1 b_np and the power they deliver at the port is
P_np = dq^T M A^-1 b_np (``port_powers_expr``: one extra solve with the DLS matrix, shared with
P_d). Draw and refill are measured at the same port, with the same map from task-space commands
to torque, so that neither is in other units than the other. The tank
scales both by gamma in [0, 1], and the power it meters is gamma P_np, divided by the torque limit's
factor (SR-2 scales the whole torque) and zero when the safety layer commands the safe torque.

**The tank.** E_t, in the closed loop's state (``sim.closed_loop``), with::

    dE_t/dt = beta(E_t) (rho P_d + max(-gamma P_np, 0)) - max(gamma P_np, 0)

the refill a fraction rho (``tank_refill``) of the damper's dissipation, plus what the governed
actions give back when they brake, gated by beta. Why rho < 1 matters: after a contact loss the
hand settles at dx = F_d / B_d, where the damper takes out exactly what the force action puts in;
the tank then drains at (1 - rho) gamma P_np, and rho = 1 would never drain it. The net energy
put into the arm and its environment, W_out - W_diss, is at most E_t0 - (1 - rho) W_diss.

The **scaling** gamma = s((E_t - E_off) / (E_on - E_off)) and the gate beta = s((E_t_max - E_t) /
(E_t_max - E_full)) use the smooth step s(u) = u^2 (3 - 2 u) on u clipped to [0, 1] (C^1, exactly
1 and 0 at its ends), with the band E_off = E_t_min + 0.1 (E_t_max - E_t_min), E_on = E_t_min +
0.3 (E_t_max - E_t_min) and E_full = E_t_max - 0.1 (E_t_max - E_t_min): gamma reaches 0 at E_off,
before E_t_min, so in continuous time the draw stops with the tank above E_t_min (a step of RK4
may overshoot E_off by the draw of one step, far less than the band), and gamma is exactly 1 above
E_on: a tank kept above 30 % leaves the law bitwise unchanged. The energy delivered through the
governed actions, W_out = int max(gamma P_np, 0) dt, is then W_out = E_t0 + W_in - E_t <= E_t0 +
W_in - E_t_min (W_in the refill): the bound the tests check step by step, with W_out and W_in
integrated by the same RK4 as E_t (the bound holds exactly when the tank never falls below
E_t_min, which is what gamma's band is for).

``tank`` = 0 (the default) turns it off: gamma = 1 exactly (a product by 1 is exact, so every output
is bitwise the law without the tank) and the tank's flows are 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from hic_sym.arm.model import spd_solve
from hic_sym.control.ranges import TANK_RANGES, check_range

__all__ = ["TankParams", "TANK_NAMES", "N_TANK", "N_TANK_STATE", "smooth_step", "tank_scaling_expr",
           "tank_gate_expr", "port_powers_expr", "tank_flows_expr", "TankLink", "OFF_FRACTION", "ON_FRACTION",
           "FULL_FRACTION"]

TANK_NAMES = tuple(TANK_RANGES)  # tank, E_t0, E_t_max, E_t_min, tank_refill: the ``tank`` input, packed
N_TANK = len(TANK_NAMES)
N_TANK_STATE = 3  # (E_t, W_out, W_in): the tank's energy, the energy it delivered and what refilled it
OFF_FRACTION = 0.1  # gamma = 0 at E_t_min + 0.1 (E_t_max - E_t_min)
ON_FRACTION = 0.3  # gamma = 1 from E_t_min + 0.3 (E_t_max - E_t_min)
FULL_FRACTION = 0.1  # no refill at E_t_max; full refill below E_t_max - 0.1 (E_t_max - E_t_min)


@dataclass(frozen=True)
class TankParams:
    """The tank's parameters (ranges: ``control.ranges.TANK_RANGES``), validated: a ValueError names
    the field and the value; E_t_min < E_t_max and E_t_min <= E_t0 <= E_t_max.

    The defaults are those that meet issue 22's contact-loss bar with the paper's gains (the tank
    off unless ``tank`` = 1): 20 mJ, full at the start, no refill (docs/passivity.md: with
    ``tank_refill`` = 0.5 the travel after the loss doubles)."""

    tank: float = 0.0
    E_t0: float = 0.02
    E_t_max: float = 0.02
    E_t_min: float = 0.0
    tank_refill: float = 0.0

    def __post_init__(self) -> None:
        for name, r in TANK_RANGES.items():
            object.__setattr__(self, name, check_range(name, r, getattr(self, name)))
        if not self.E_t_min < self.E_t_max:
            raise ValueError(f"E_t_min = {self.E_t_min!r} must be below E_t_max = {self.E_t_max!r}")
        if not self.E_t_min <= self.E_t0 <= self.E_t_max:
            raise ValueError(f"E_t0 = {self.E_t0!r} must be within [E_t_min, E_t_max] = "
                             f"[{self.E_t_min!r}, {self.E_t_max!r}]")

    def vector(self) -> list[float]:
        """The packed ``tank`` input, in TANK_NAMES order."""
        return [getattr(self, k) for k in TANK_NAMES]


def smooth_step(u):
    """s(u) = u^2 (3 - 2 u) on u clipped to [0, 1]: 0 at 0, 1 at 1 (exactly), C^1 in between."""
    u = ca.fmin(ca.fmax(u, 0), 1)
    return u * u * (3 - 2 * u)


def tank_scaling_expr(E_t, tank):
    """gamma: 1 with the tank off (tank[0] = 0), else the smooth step from 0 at E_off to 1 at E_on."""
    lo, span = tank[3], tank[2] - tank[3]
    gamma = smooth_step((E_t - (lo + OFF_FRACTION * span)) / ((ON_FRACTION - OFF_FRACTION) * span))
    return ca.if_else(tank[0], gamma, 1)


def tank_gate_expr(E_t, tank):
    """beta: the refill's gate, 1 below E_full, 0 at E_t_max and above."""
    return smooth_step((tank[2] - E_t) / (FULL_FRACTION * (tank[2] - tank[3])))


def port_powers_expr(model, q, dq, A, b_np, b_d):
    """(P_np, P_d): the power the governed actions' torque M A^-1 b_np delivers at the joints
    (unscaled), and the power the damper's torque M A^-1 b_d takes out (clipped at 0), from the law's
    DLS matrix A and the parts b_np, b_d of its right-hand side. A is symmetric, so both share one
    solve: dq^T M A^-1 b = (A^-1 M dq)^T b."""
    y = spd_solve(A, ca.mtimes(model.M(q), dq))
    return ca.dot(y, b_np), ca.fmax(-ca.dot(y, b_d), 0)


@dataclass
class TankLink:
    """What the law and the tank pass each other: the law reads ``gamma`` (it scales the governed
    actions) and sets ``power`` (P_np, unscaled) and ``dissipation`` (P_d) as expressions; the safety
    layer sets ``applied``, the share of the law's torque that reaches the arm (1 without it)."""

    gamma: ca.SX
    power: ca.SX | None = None
    dissipation: ca.SX | None = None
    applied: ca.SX | float = 1.0


def tank_flows_expr(link: TankLink, E_t, tank):
    """(out, in): the power the tank delivers (>= 0) and the power that refills it (>= 0), with the
    tank on; 0 with it off. The link's ``applied`` is the share of the law's torque that reaches the
    arm (1 / the torque limit's factor, 0 under the safe torque)."""
    delivered = link.gamma * link.power * link.applied
    on = tank[0]
    out = on * ca.fmax(delivered, 0)
    back = on * tank_gate_expr(E_t, tank) * (tank[4] * link.dissipation + ca.fmax(-delivered, 0))
    return out, back
