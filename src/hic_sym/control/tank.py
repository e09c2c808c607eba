"""An energy tank for the HIC law: the non-passive actions draw from a bounded virtual reservoir.

The derivation (docs/passivity.md has it at length, with the figures measured).

**The ports.** Under the inner loop (``control.law``, step 4: tau = M ddq_cmd + C dq + G + J^T F_e)
the hand follows, as far as the weighted DLS realises ddx_cmd, the target dynamics of eq. (7) on
each task axis i::

    M_d,i ddx_i + B_d,i (dx_i - S_i dx_d,i) + K_d,i S_i (x_i - x_d,i)
        = S_i M_d,i ddx_d,i + (1 - S_i) F_d,i - F_e,i

Its port with the environment is (dx, F_e). Take the storage H = 1/2 dx^T (1 - S) M_d dx on the
force axes and 1/2 e'^T S M_d e' + 1/2 e^T S K_d e on the position axes, in the error e = x - x_d
(e' = de/dt). Along the target dynamics::

    dH/dt = - sum_i B_d,i v_i^2 - dx^T (1 - S) F_e - e'^T S F_e + dx^T (1 - S) F_d, v_i = dx_i - S_i
    dx_d,i

So, action by action:

- the **damping** dissipates sum_i B_d,i v_i^2 >= 0. The tank is refilled from the **force axes'**
  part only, P_d = sum_i (1 - S_i) B_d,i dx_i^2: the position axes' damper dissipates what the
  moving reference puts in (next item), which is not the tank's to hand on;
- the **spring and the moving reference's feed-forward** (S ddx_d, and dx_d in the damper) on the
  position axes are passive in the error coordinates: they store and dissipate the error's energy.
  The reference itself moves the frame the error is measured in; through it, it does the work
  dx_d^T S F_e on the environment, by design (the task is to move the hand along it). It is not
  metered, so the tank never changes tracking. In the paper's studies it is zero: the position
  axis is X and the wall (``sim.environment``, frictionless) exerts no force along X. A wall with
  friction would need it metered too; that is not done here;
- the **force-tracking action** F_act = (1 - S) F_d (F_d the desired force after the force limit) is
  a source: in the target dynamics its power is dx^T F_act. In steady contact dx ~ 0 along the force
  axes and it does no work; if contact is lost, the hand runs towards dx = F_d / B_d and keeps
  putting in F_d^2 / B_d (4.5 W in the HIC study) until a joint limit. It draws from the tank;
- the **null-space (JLA) task** acts on the self-motion through the DLS, which the target dynamics
  above do not see; null-space projection is not passive (Dietrich et al., RA-L 2017). It draws
  from the tank too.

**Where each is metered.** The force-tracking action at the impedance model's port: P_F = dx^T F_act
(dx = J dq), the power the target dynamics of eq. (7) say it delivers, as Schindlbeck and Haddadin's
task-energy tank meters its force controller. The null-space task, which the target dynamics do not
see, at the joints, where it acts: its part of the DLS's right-hand side, b_z = J_c^T W_c (ddz_cmd -
dJ_c dq), enters ddq_cmd = A^-1 (... + gamma b_z) (A the DLS matrix) and the inner loop's torque as
gamma M A^-1 b_z, so P_z = dq^T M A^-1 b_z (``governed_power_expr``, one solve with A) is that
torque's mechanical power (``tests/test_tank.py`` checks it against CasADi's derivative of the law's
torque). The governed power is P_np = P_F + P_z, scaled by gamma in [0, 1] (F_act on the force axes
and b_z) and by the share of the law's torque that reaches the arm (1 / the torque limit's factor,
SR-2; 0 when the safety layer commands the safe torque).

What this does not bound: the force action's torque at the joints, gamma M A^-1 J^T W_e F_act / M_d.
With M_d unlike the arm's task-space inertia (inertia shaping) and a DLS that does not decouple the
task, its mechanical power is not P_F, and in contact it is cancelled by the force feedback's torque
(-F_e / M_d in ddx_cmd), which is not governed; metered at the joints, that one term of a cancelling
pair drains the tank in nominal runs (docs/passivity.md has the figures). The tank bounds the energy
at the model's port; the inertia shaping is an active action it does not govern. The refill P_d is
metered in the model too.

**The tank.** E_t, in the closed loop's state (``sim.closed_loop``), with::

    dE_t/dt = beta(E_t) (rho P_d + max(-gamma P_np, 0)) - max(gamma P_np, 0)

the refill a fraction rho (``tank_refill``) of the damper's dissipation in the model, plus what the
governed actions give back when they brake, gated by beta. Why rho < 1 matters: after a contact
loss the hand settles at dx = F_d / B_d, where the damper takes out what the force action puts in;
with rho = 1 the tank would hardly drain. With W_back the energy the governed actions gave back
and W_diss the damper's, W_in = rho W_diss + W_back (gated) and W_out <= E_t0 + W_in - E_t_min.

The **scaling** gamma = s((E_t - E_off) / (E_on - E_off)) and the gate
beta = s((E_t_max - E_t) / (E_t_max - E_full)) use the smooth step s(u) = u^2 (3 - 2 u) on u clipped
to [0, 1] (C^1, exactly 1 and 0 at its ends), with the band E_off = E_t_min + 0.1
(E_t_max - E_t_min), E_on = E_t_min + 0.3 (E_t_max - E_t_min) and E_full = E_t_max - 0.1
(E_t_max - E_t_min): gamma reaches 0 at E_off, before E_t_min, and is exactly 1 above E_on: a tank
kept above 30 % leaves the law bitwise unchanged.

**The per-step cap.** In continuous time gamma's band stops the draw above E_t_min. Discretised, it
need not: one step of a stiff wall, a delayed sensor and stiff gains can draw more than the whole
tank (docs/passivity.md). So each step's draw is capped by construction: with E_k the tank at the
step's start and h the step, the budget P_max = max(E_k - E_t_min, 0) / h (``tank_budget_expr``)
caps the scaling, gamma' = min(gamma, P_max / P_np) where gamma P_np > P_max
(``capped_scaling_expr``; it acts only there, so gamma' = gamma bitwise elsewhere). Every evaluation
of the law within the step (RK4's four stages, or the held one) then delivers at most P_max; RK4's
weights are positive and sum to 1, so the step delivers at most h P_max = E_k - E_t_min, and E_t
never falls below E_t_min (the tick's Euler update the same way, over dt). The refill is capped
alike at P_in_max = (E_t_max - E_k) / h, so E_t never exceeds E_t_max either (beta closes the refill
smoothly in continuous time, but a step may overshoot). The cap makes gamma' a minimum of two
functions, continuous but not smooth where it acts (a kink for a gradient-based tuner; it acts only
when a step would overdraw the tank). The energy delivered through the governed actions, W_out = int
max(gamma' P_np, 0) dt, is then W_out = E_t0 + W_in - E_t <= E_t0 + W_in - E_t_min (W_in the refill)
at every step: the bound the tests check, with W_out and W_in integrated by the same RK4 as E_t, so
it holds to rounding, not to the integrator's error. (Ferraguti et al.'s discrete tank does the same
over a sample: it lets through only what the tank holds.)

``tank`` = 0 (the default) turns it off: gamma = 1 exactly (a product by 1 is exact, so every output
is bitwise the law without the tank) and the tank's flows are 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from hic_sym.arm.model import spd_solve
from hic_sym.control.faults import all_ok, ranges_ok_expr
from hic_sym.control.ranges import TANK_RANGES, check_range

__all__ = ["TankParams", "TANK_NAMES", "N_TANK", "N_TANK_STATE", "smooth_step", "tank_scaling_expr",
           "tank_gate_expr", "governed_power_expr", "tank_flows_expr", "tank_budget_expr",
           "capped_scaling_expr", "tank_inputs_expr", "tank_update_expr",
           "rate_limit_draw_expr", "TankLink", "OFF_FRACTION", "ON_FRACTION", "FULL_FRACTION"]

# tank, E_t0, E_t_max, E_t_min, tank_refill: the ``tank`` input, packed
TANK_NAMES = tuple(TANK_RANGES)
N_TANK = len(TANK_NAMES)
# (E_t, W_out, W_in): the tank's energy, the energy it delivered and what refilled it
N_TANK_STATE = 3
OFF_FRACTION = 0.1  # gamma = 0 at E_t_min + 0.1 (E_t_max - E_t_min)
ON_FRACTION = 0.3  # gamma = 1 from E_t_min + 0.3 (E_t_max - E_t_min)
FULL_FRACTION = 0.1  # no refill at E_t_max; full refill below E_t_max - 0.1 (E_t_max - E_t_min)


@dataclass(frozen=True)
class TankParams:
    """The tank's parameters (ranges: ``control.ranges.TANK_RANGES``), validated: a ValueError names
    the field and the value; E_t_min < E_t_max and E_t_min <= E_t0 <= E_t_max.

    The defaults (the tank off unless ``tank`` = 1): 0.3 J, full at the start, no refill; with the
    paper's gains the HIC study's draw leaves gamma at 1 and a contact loss empties the tank
    (docs/passivity.md has the measured table, and why a
    refill lengthens the travel after a loss)."""

    tank: float = 0.0
    E_t0: float = 0.3
    E_t_max: float = 0.3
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


def smooth_step(u, lo=0):
    """s(u) = u^2 (3 - 2 u) on u clipped to [lo, 1] (lo 0 or 1): 0 at 0, 1 at 1 (exactly), C^1 in
    between; 1 exactly for lo = 1 (a NaN u is dropped by the clip: fmax and fmin return the
    other)."""
    u = ca.fmin(ca.fmax(u, lo), 1)
    return u * u * (3 - 2 * u)


def tank_scaling_expr(E_t, tank):
    """gamma: 1 with the tank off (tank[0] = 0: the clip's lower end 1 - tank[0] = 1, so s(1) = 1
    exactly, whatever the band, one operation where a select costs four in the tick), else the
    smooth step from 0 at E_off to 1 at E_on."""
    lo, span = tank[3], tank[2] - tank[3]
    return smooth_step((E_t - (lo + OFF_FRACTION * span)) / ((ON_FRACTION - OFF_FRACTION) * span),
                       1 - tank[0])


def tank_gate_expr(E_t, tank):
    """beta: the refill's gate, 1 below E_full, 0 at E_t_max and above."""
    return smooth_step((tank[2] - E_t) / (FULL_FRACTION * (tank[2] - tank[3])))


def governed_power_expr(model, q, dq, A, b_g):
    """P_np = dq^T M(q) A^-1 b_g: the power the governed actions' torque M A^-1 b_g delivers at the
    joints, unscaled, from the law's DLS matrix A and their part b_g of its right-hand side."""
    return ca.dot(ca.mtimes(model.M(q), dq), spd_solve(A, b_g))


def tank_budget_expr(E_t, tank, dt):
    """The step's budget (W), a 2-vector: P_max = max(E_t - E_t_min, 0) / dt, the most the governed
    actions may deliver over a step of dt (s) that starts with the tank at E_t (J), so that the step
    cannot take it below E_t_min; and P_in_max = max(E_t_max - E_t, 0) / dt, the most that may
    refill it, so that the step cannot take it above E_t_max."""
    return ca.vertcat(ca.fmax(E_t - tank[3], 0), ca.fmax(tank[2] - E_t, 0)) * (1 / dt)


def capped_scaling_expr(gamma, power, budget, on):
    """gamma, lowered where the governed actions would deliver more than the step's ``budget``
    (``tank_budget_expr``): gamma P_np <= P_max with the tank on (gamma' = P_max / P_np there, P_np
    > 0 since gamma P_np > P_max >= 0); gamma itself (0 + gamma, exact) where the cap does not act
    and with the tank off. The division is taken only where it is selected (if_else's branches are
    selected, not blended: a 0/0 elsewhere does not leak)."""
    return ca.if_else(on * (gamma * power > budget) > 0, budget / power, gamma)


@dataclass(frozen=True)
class TankLink:
    """What the tank hands the law: ``gamma``, the scaling of the governed actions; ``budget`` (W;
    None: no cap), the step's (P_max, P_in_max) (``tank_budget_expr``), and ``on``, the ``tank``
    input's first entry: the law then caps ``gamma`` (``capped_scaling_expr``). The law hands back
    its power terms and the gamma it applied (``control.law.LawTerms``), which the flows read."""

    gamma: ca.SX
    budget: ca.SX | None = None
    on: ca.SX | float = 0.0


def tank_flows_expr(terms, applied, budget, E_t, tank):
    """(out, in): the power the tank delivers (>= 0) and the power that refills it (>= 0), with the
    tank on; 0 with it off. ``terms``: the law's ``gamma`` (as applied), ``power`` (P_np) and
    ``dissipation`` (P_d) (a ``control.law.LawTerms``); ``applied``: the share of the law's torque
    that reaches the arm (1 / the torque limit's factor, 0 under the safe torque); ``budget``: the
    link's (P_max, P_in_max), or None."""
    delivered = terms.gamma * terms.power * applied
    on = tank[0]
    positive = ca.fmax(delivered, 0)
    # max(-delivered, 0) = max(delivered, 0) - delivered, exactly (one of the two is 0): one fmax,
    # a library call on a Cortex-M4F, fewer
    out = on * positive
    back = on * tank_gate_expr(E_t, tank) * (tank[4] * terms.dissipation + (positive - delivered))
    # no step refills the tank past E_t_max (0 with the tank off: min(0, >= 0))
    if budget is not None:
        back = ca.fmin(back, budget[1])
    return out, back


def tank_inputs_expr(tk: dict, E_state, started):
    """(ok, tank, E_t): the tank's inputs valid, packed, and the tank's energy this tick (E_t0 at
    the first tick, else the state's, clipped into [E_t_min, E_t_max]). Valid: tank and tank_refill
    in their ranges, E_t_min >= 0, E_t_max <= 1e9, E_t_min < E_t_max and E_t_min <= E_t0 <= E_t_max,
    which decide exactly as TANK_RANGES and TankParams' relations (the other bounds of E_t0, E_t_max
    and E_t_min follow from these; a NaN fails a comparison), in five comparisons where the table
    and the relations take nine."""
    r = {k: TANK_RANGES[k] for k in ("tank", "tank_refill")}
    lo, hi, e0 = tk["E_t_min"], tk["E_t_max"], tk["E_t0"]
    ok = (all_ok(ranges_ok_expr(r, tk)) * (lo >= TANK_RANGES["E_t_min"].lo)
          * (hi <= TANK_RANGES["E_t_max"].hi)
          * (lo < hi) * (lo <= e0) * (e0 <= hi))
    return ok, ca.vertcat(*[tk[k] for k in TANK_NAMES]), ca.fmin(
        ca.fmax(ca.if_else(started, E_state, e0), lo), hi)


def rate_limit_draw_expr(layer, link: TankLink, E_t, tank, dq):
    """What the device tick's rate limit costs the tank (SR-18), as a function of its ``beta``,
    ``dtau`` and ``tau_prev`` (tau_rl = tau_prev + beta dtau, dtau = tau_law - tau_prev, N m; the
    lag tau_rl - tau_law = (beta - 1) dtau, exactly 0 where the limit does not act), returning
    (P_lag, overdrawn). ``layer`` is the tick's ``law.SafetyLayer``, ``link`` its ``TankLink``,
    ``E_t`` the tank's energy this tick (J), ``tank`` its packed parameters, ``dq`` the joint
    rates (rad/s).

    P_lag = max(min((tau_rl - tau_law) . dq, tau_rl . dq), 0) with the tank on (0 off) is the
    power the arm gets besides the law's where the rate limit holds a torque the law lowers (gamma
    falling as the tank empties, a contact lost), and no more than the held torque itself
    delivers: a torque that brakes the arm (tau_rl . dq <= 0) costs nothing, whatever braking the
    limit withholds, and a negative lag power (the limit withholding a torque that would drive the
    arm) is not credited. ``overdrawn`` is 1 where P_lag > 0 and the governed actions' draw
    (``tank_flows_expr``) plus P_lag is above the tick's budget P_max (``tank_budget_expr``): the
    tank cannot pay for the torque the rate limit holds, and the tick latches (the safe torque,
    which takes energy out, rather than a torque the tank does not cover). Requiring P_lag > 0
    keeps a capped gamma's rounding (its budget delivered to the last bit) from latching on its
    own; with the tank off, out and P_lag are 0 and 0 > P_max >= 0 is false."""
    out = tank_flows_expr(layer.law, layer.applied, link.budget, E_t, tank)[0]

    def draw(beta, dtau, tau_prev):
        d = ca.dot(dtau, dq)
        lag, held = (beta - 1) * d, ca.dot(tau_prev, dq) + beta * d  # lag . dq, tau_rl . dq
        # the smaller, where positive (a NaN lag comes with a NaN held, from d: no draw)
        least = ca.if_else(lag < held, lag, held)
        pos = least > 0
        power = ca.if_else(pos, tank[0] * least, 0)
        return power, pos * (out + power > link.budget[0])
    return draw


def tank_update_expr(layer, link: TankLink, E_t, tank, dt, hold, ok, lag_power=0):
    """The device tick's E_t after one tick (``layer`` its ``law.SafetyLayer``): explicit Euler
    over dt of the tank's flows (``tank_flows_expr``, the closed loop's) and of the rate limit's
    ``lag_power`` (``rate_limit_draw_expr``), none where ``hold`` (the safe torque: the governed
    actions deliver nothing), held in [E_t_min, E_t_max] (E_t itself with the tank off: its flows
    are 0); 0 where the tank's parameters are not valid (``ok`` 0: the tick latches; the state
    stays finite and in its range)."""
    out, back = tank_flows_expr(layer.law, layer.applied, link.budget, E_t, tank)
    E_next = ca.fmin(ca.fmax(E_t + ca.if_else(hold, 0, dt * (back - (out + lag_power))), tank[3]),
                     tank[2])
    return ca.if_else(ok, E_next, 0)
