"""The tick's supervisor of its sensors and its reference (docs/safety.md), as expressions (SX)
the tick (``control.tick``) composes: the force sensor's watchdog (SR-6: its counter must advance)
and low-pass filter, the reference governor (SR-12: x_d into the arm's reach, at most v_ref_max a
second), the joint sensor's plausibility (SR-13: q's steps against dq's) and the momentum observer
(SR-17: an external torque that neither the model nor the force sensor explains)."""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np

from hic_sym.arm.model import ArmModel, arm_model
from hic_sym.arm.params import ArmParams
from hic_sym.control.faults import all_ok, ranges_ok_expr
from hic_sym.control.gain_spec import GAIN_RANGES
from hic_sym.control.law import beyond_limits_expr
from hic_sym.control.ranges import GAIN_MAX, INPUT_MAX, INPUT_RANGES, SEQ_MODULUS, TICK_RANGES

__all__ = ["T_PLAUSIBLE", "REACH_MARGIN", "plausibility_expr", "reference_governor_expr",
           "watchdog_expr", "force_filter_expr", "momentum_observer_expr", "inertia_floor",
           "damping_cap_expr", "FLOOR_SAMPLES", "FLOOR_MARGIN", "inertia_ceiling",
           "limit_brake_expr"]

T_PLAUSIBLE = 0.1
"""The plausibility sum's time constant (s): it forgets a step of q against dq within about 0.1
s."""
REACH_MARGIN = 0.02
"""The reference governor keeps x_d within (1 - REACH_MARGIN) of the arm's reach from its base: the
stretched arm is singular."""

def plausibility_expr(q, dq, q_pred_prev, e_prev, started, joints_ok, dt, dt_ok, q_tol, tol_ok,
                      dt_fallback):
    """SR-13, the joint sensor's plausibility: (q_pred, e_q, implausible). Each tick, q's step
    against dq's trapezoid, q - (q_prev + dt (dq_prev + dq) / 2), is added to a leaky sum e_q (e_q
    forgets at 1 - dt / T_PLAUSIBLE a tick); ``|e_q|`` above q_tol on a joint is implausible. A
    sensor frozen while the joint moves at dq adds dt dq a tick (e_q reaches dq T_PLAUSIBLE: caught
    where ``|dq|`` > q_tol / T_PLAUSIBLE, 0.05 rad/s at the defaults); a step of q beyond q_tol in
    one tick is caught at once. ``started`` 0 or an invalid q or dq (the tick latches on it): no
    judgement, e_q kept (0 in the zero and the reset state). q_pred = q + dt dq / 2, the next tick's
    starting point; e_q is clipped to +-1e9 (its range). ``dt_fallback``: the period judged with
    where dt is invalid (``dt_ok`` 0: the tick latches)."""
    h = ca.if_else(dt_ok, dt, dt_fallback)
    lam = ca.fmax(0, 1 - h / T_PLAUSIBLE)
    half = 0.5 * h * dq
    e = ca.fmin(ca.fmax(lam * e_prev + (q - half - q_pred_prev), -INPUT_MAX), INPUT_MAX)
    judged = started * joints_ok
    e = ca.if_else(judged, e, e_prev)
    q_pred = ca.if_else(joints_ok, q + half, q_pred_prev)
    implausible = judged * tol_ok * (ca.mmax(ca.fabs(e)) > q_tol)
    return q_pred, e, implausible


def reference_governor_expr(params: ArmParams, x_d, dx_d, ddx_d, x_prev, x_hand, resume, v_ref_max,
                            dt, tick_ok,
                            step_fallback):
    """SR-12, the reference governor: (x_g, dx_g, ddx_g, governed).

    x_d is projected radially onto the annulus the arm reaches from its base (its outer radius (1 -
    REACH_MARGIN) times the links' sum; its inner, where one link is longer than the others
    together, as much above), then moved at most v_ref_max dt from the tick's start point: the last
    tick's governed point ``x_prev`` where ``resume`` is 1 (a running, unlatched tick), else the
    hand ``x_hand`` (the first tick, and the first after a latch: the law never starts from a jump).
    Where it acts (``governed`` 1: projected, slowed, or dx_d faster than v_ref_max) the law's
    feed-forward velocity is the governed point's own where it moves (its step over dt), else 0, and
    its feed-forward acceleration 0; elsewhere x_d, dx_d and ddx_d exactly. Joint limits are not
    part of the reach: the limit barrier and bit 8 see them. (An invalid q latches the tick, and
    the next starts from the hand again: x_g is finite there, unspecified.)

    Parameters
    ----------
    params : ArmParams
        The arm (its lengths and base, m).
    x_d, dx_d, ddx_d : casadi.SX
        The reference (m, m/s, m/s^2).
    x_prev, x_hand : casadi.SX
        The last governed point and the hand's position now (m).
    resume : casadi.SX
        1 to move on from ``x_prev``, 0 to start from ``x_hand``.
    v_ref_max : casadi.SX
        The governor's speed (m/s).
    dt : casadi.SX
        The tick period (s).
    tick_ok : casadi.SX
        0 where a tick parameter is invalid (the tick latches): ``step_fallback`` then.
    step_fallback : float
        The step (m) a tick with invalid parameters moves at most: the defaults' v_ref_max dt."""
    lengths = list(params.lengths)
    r_out = (1 - REACH_MARGIN) * sum(lengths)
    r_in = max(0.0, 2 * max(lengths) - sum(lengths))
    r_in = r_in + REACH_MARGIN * sum(lengths) if r_in > 0 else 0.0
    base = ca.DM(params.base)
    x_p, outside = _into_reach(x_d, base, r_out, r_in)
    lim = ca.if_else(tick_ok, v_ref_max * dt, step_fallback)
    x_start = ca.if_else(resume, x_prev, x_hand)
    move = x_p - x_start
    dist2 = ca.sumsqr(move)
    slowed = dist2 > lim * lim
    k = lim / ca.sqrt(dist2)  # (dist2 > lim^2 > 0 where it is used)
    x_g = ca.if_else(slowed, x_start + move * k, x_p)
    if r_in > 0:  # a straight step may cut across the hole around the base: back onto its rim
        x_g = _into_reach(x_g, base, r_out, r_in)[0]
    # (an invalid v_ref_max latches the tick: what it makes of dx_d never reaches the arm)
    fast = ca.sumsqr(dx_d) > v_ref_max * v_ref_max
    governed = (outside + slowed + fast) > 0
    dx_g = ca.if_else(slowed, move * (k / dt), ca.if_else(governed, ca.DM.zeros(2), dx_d))
    return x_g, dx_g, ca.if_else(governed, ca.DM.zeros(2), ddx_d), governed


def _into_reach(x, base, r_out: float, r_in: float):
    """(x projected radially into the annulus r_in <= ``|x - base|`` <= r_out, 1 where it moved)."""
    d = x - base
    rr = ca.sumsqr(d)
    r = ca.sqrt(rr)
    outside = rr > r_out * r_out
    x_p = ca.if_else(outside, base + d * (r_out / r), x)  # (r > r_out > 0 where it is taken)
    if r_in > 0:  # the hole around the base: onto its rim (x on the base: along x)
        inside = rr < r_in * r_in
        rim = ca.if_else(r > 0, d * (r_in / ca.fmax(r, 1e-30)), ca.DM([r_in, 0.0]))
        x_p = ca.if_else(inside, base + rim, x_p)
        outside = outside + inside
    return x_p, outside


def watchdog_expr(F_seq, seq_prev, stale_count, started, seq_ok, k_stale, in_k):
    """SR-6, the watchdog: (advanced, stale_count next, stale). An advance is a step forward of the
    counter modulo 2^16 (1 .. 2^15 - 1: both are whole numbers in 0..65535), and only an advance
    moves seq_prev, so that a counter toggling between two values (a stuck double buffer) or running
    back is no new reading; nor is an invalid F_seq. An invalid k_stale (``in_k`` 0) is a fault of
    its own, not a stale sensor."""
    step = F_seq - seq_prev + SEQ_MODULUS * (F_seq < seq_prev)
    advanced = seq_ok * (step >= 1) * (step < SEQ_MODULUS // 2)
    stale_next = ca.if_else(started * (1 - advanced), ca.fmin(stale_count + 1, SEQ_MODULUS - 1), 0)
    return advanced, stale_next, (stale_next >= k_stale) * in_k


def force_filter_expr(F_e, F_f_prev, started, tick_ok, dt, f_c):
    """The force's low-pass filter: (F_f, the force the law sees, the force the limit judges). A
    non-finite or out-of-range reading leaves the filter where it was and reaches the law, which
    flags it; the force limit (bit 4) judges the raw reading where it is valid, so that a step is
    seen on its own tick, not after the filter's lag."""
    a = ca.if_else(tick_ok, dt / (dt + 1 / (2 * math.pi * ca.if_else(f_c > 0, f_c, 1))), 1)
    F_ok = ranges_ok_expr({"F_e": INPUT_RANGES["F_e"]}, {"F_e": F_e})["F_e"]
    F_f = ca.if_else(started, F_f_prev + a * (F_e - F_f_prev), F_e)
    F_f = ca.if_else(F_ok, F_f, F_f_prev)
    return F_f, ca.if_else(F_ok, F_f, F_e), ca.if_else(F_ok, F_e, F_f)


def momentum_observer_expr(model: ArmModel, st: dict, tau_prev, F_raw, p_hat_prev, resume,
                           tp: dict):
    """SR-17, the generalized-momentum observer (De Luca and Haddadin): (p_hat, r, collided).

    The residual r estimates the joint torque acting on the arm that neither the model nor the
    force sensor explains: a collision on a link, a joint sensor that reads wrong while torque is
    applied, a force reading the arm's motion contradicts (an offset in free space). With p = M(q)
    dq and its model rate rho = tau_prev - J(q)^T F_e + ``momentum_rate(q, dq)`` (tau_prev the
    torque applied over the last tick), the observer's estimate of p steps implicitly, p_hat =
    p_hat_prev + dt (rho + r), r = K_O (p - p_hat): r = K_O (p - p_hat_prev - dt rho) / (1 + K_O
    dt), a first-order low-pass of the external torque with time constant 1 / K_O, stable for every
    K_O dt >= 0 (no relation to dt to check). ``collided`` where max_i ``|r_i|`` - r_rel
    ``|rho_i|`` > r_max (r_rel: the model's and the sensor's relative error). Judged on a tick with
    ``resume`` and a valid reading ``st["F_e"]`` and valid dt, K_O, r_max and r_rel; elsewhere r =
    0 and p_hat = p (the observer restarts from the momentum: on the first tick, and on the first
    after a latch, which an invalid input always sets); K_O = 0 is off.

    Parameters
    ----------
    model : ArmModel
        The controller's model (its momentum, momentum_rate and J).
    st : dict
        The tick's state and reference inputs (``control.law.state_symbols``): q (rad), dq (rad/s),
        F_e (N).
    tau_prev : casadi.SX
        The last tick's torque (N m).
    F_raw : casadi.SX
        The force reading the law judges (N, the raw reading where valid).
    p_hat_prev : casadi.SX
        The last tick's estimate of p (kg m^2/s, the state's ``p_hat``).
    resume : casadi.SX
        1 on a tick with a valid q and dq after an unlatched started one.
    tp : dict
        The tick parameters (``control.tick.TICK_PARAMS``): dt (s), K_O (1/s), r_max (N m),
        r_rel."""
    names = ("dt", "K_O", "r_max", "r_rel")
    dt, K_O, r_max, r_rel = (tp[k] for k in names)
    judged = resume * all_ok(ranges_ok_expr({"F_e": INPUT_RANGES["F_e"]}, st)) * all_ok(
        ranges_ok_expr({k: TICK_RANGES[k] for k in names}, tp))
    q, dq = st["q"], st["dq"]
    p = model.momentum(q, dq)
    rho = tau_prev - ca.mtimes(model.J(q).T, F_raw) + model.momentum_rate(q, dq)
    pred = p_hat_prev + dt * rho
    # p_hat = pred + a (p - pred), a = K_O dt / (1 + K_O dt), and r = K_O (p - p_hat) = K_O (1 - a)
    # (p - pred); not judged or K_O = 0: p_hat = p (the restart; pred may be anything there)
    on = judged * (K_O > 0)
    k_dt = K_O * dt
    a = k_dt / (1 + k_dt)
    e = p - pred
    r = (K_O * (1 - a)) * e
    # p_hat within the state's range (a p beyond it, |dq| near 1e9, leaves a residual that latches)
    p_hat = ca.fmin(ca.fmax(ca.if_else(on, pred + a * e, p), -GAIN_MAX), GAIN_MAX)
    return p_hat, r, on * (ca.mmax(ca.fabs(r) - r_rel * ca.fabs(rho)) > r_max)


FLOOR_SAMPLES = 4096
"""The joint configurations (seeded, each joint over a whole turn) the inertia floor is the
smallest eigenvalue of M over."""
FLOOR_MARGIN = 0.95
"""The floor is this share of the smallest eigenvalue found, a margin for the samples missing the
true minimum (tests/test_supervisor.py holds the floor below a fine grid's)."""


@functools.cache
def inertia_floor(params: ArmParams) -> float:
    """A lower bound of M(q)'s smallest eigenvalue over every configuration (kg m^2): FLOOR_MARGIN
    times the smallest over FLOOR_SAMPLES seeded configurations, each joint over a whole turn (the
    arm may leave its limits); docs/safety.md (SR-3) has the paper's arm's."""
    model = arm_model(params)
    q = np.random.default_rng(0).uniform(-math.pi, math.pi, (params.n, FLOOR_SAMPLES))
    Ms = np.array(model.M.map(FLOOR_SAMPLES)(q)).reshape(params.n, FLOOR_SAMPLES, params.n)
    return FLOOR_MARGIN * float(np.linalg.eigvalsh(Ms.transpose(1, 0, 2)).min())


def damping_cap_expr(params: ArmParams, dt):
    """SR-3: the largest damping (N m s/rad) the safe torque -D dq applies over a tick of ``dt`` s,
    ``inertia_floor`` / dt: held over a tick, a damping D takes each of the arm's modes from dq to
    (1 - D dt / lambda) dq, lambda an eigenvalue of M; at the cap no mode's rate reverses, so the
    latched arm slows without the chatter a stronger D gives (docs/safety.md, SR-3)."""
    return inertia_floor(params) / dt



@functools.cache
def inertia_ceiling(params: ArmParams) -> tuple[tuple[float, ...], float]:
    """Each joint's largest inertia M_ii(q) over the FLOOR_SAMPLES configurations (kg m^2), and
    rho, the largest eigenvalue of M(q)^-1 diag(those) over them divided by FLOOR_MARGIN (a margin
    for the samples missing the true maximum): a damping B diag(M_ii) is at most rho B on the arm's
    modes. docs/safety.md (SR-19) has the paper's arm's."""
    model = arm_model(params)
    q = np.random.default_rng(0).uniform(-math.pi, math.pi, (params.n, FLOOR_SAMPLES))
    Ms = np.array(model.M.map(FLOOR_SAMPLES)(q)).reshape(params.n, FLOOR_SAMPLES, params.n)
    Ms = Ms.transpose(1, 0, 2)
    top = np.einsum("kii->ki", Ms).max(axis=0)
    rho = max(float(np.linalg.eigvals(np.linalg.solve(M, np.diag(top))).real.max()) for M in Ms)
    return tuple(float(m) for m in top), rho / FLOOR_MARGIN


def limit_brake_expr(params: ArmParams, g: dict, q, dq, D, D_cap, plausible):
    """SR-19: the safe torque's brake on a joint past its limit, -M_ii,max B dq_i (N m): the limit
    barrier's damping ``B_jl`` (1/s) in the joint's largest inertia (``inertia_ceiling``), so
    that a latched arm that coasts past a limit is stopped there as the law's barrier stops it. A
    damper: it never pushes a joint (no energy into the arm). B is B_jl at most (D_cap - D) /
    (rho floor): with SR-3's damping ``D`` (N m s/rad) it stays within SR-3's cap ``D_cap`` on
    every mode of the arm (held over a tick, no mode's rate reversed; ``floor``, SR-3's inertia
    floor, is D_cap dt). 0 where q or dq is invalid, the joint sensor implausible (``plausible``
    0: a frozen dq is no rate) or B_jl invalid. ``g``: the gains' symbols; ``q``, ``dq`` the joint
    sensor (rad, rad/s)."""
    top, rho = inertia_ceiling(params)
    B = g["B_jl"]
    joints = all_ok(ranges_ok_expr({k: INPUT_RANGES[k] for k in ("q", "dq")}, {"q": q, "dq": dq}))
    ok = ranges_ok_expr(GAIN_RANGES, g)["B_jl"] * joints * plausible
    B = ca.fmin(B, (D_cap - D) * (1 / (rho * inertia_floor(params))))  # the headroom under it
    beyond = beyond_limits_expr(params, q)
    return ca.if_else(ok, -ca.DM(top) * (B * ((beyond != 0) * dq)), ca.DM.zeros(params.n))
