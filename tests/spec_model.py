"""A small Python model of the safety specification (docs/safety.md), written from the requirement
table and the ranges in ``hic_sym.control.ranges``, not from the generated C: which ticks must
latch, which fault bits must be set, what the state must carry, and the torque where the
specification fixes it (the safe torque while latched; the rate and torque limits otherwise).

It models the paper's arm (no gravity: the safe torque is -D_safe dq) with the law's own result
finite, which the tests ensure by drawing states and valid gains where the law is well conditioned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from hic_sym.arm.params import ArmParams
from hic_sym.control.gain_spec import GAIN_RANGES
from hic_sym.control.ranges import (
    INPUT_RANGES,
    SEQ_MODULUS,
    STATE_RANGES,
    TANK_RANGES,
    TICK_INPUT_RANGES,
    TICK_RANGES,
)
from hic_sym.control.supervisor import inertia_ceiling, inertia_floor

N = 3
# the specification's bound on M's eigenvalues for the paper's arm (SR-3's damping cap), held to a
# grid by tests/test_supervisor.py
INERTIA_FLOOR = inertia_floor(ArmParams.paper())
DEFAULT_TAU_MAX = np.array([40.0] * N)  # the build's defaults: the fallbacks of SR-2 and SR-3
DEFAULT_D_SAFE = 3.0  # (the gain table's default since issue 38; tests/test_supervisor.py holds it)
# SR-19's brake: each joint's largest inertia and the bound rho on the arm's modes (held to a grid
# by tests/test_supervisor.py)
INERTIA_CEILING, RHO = inertia_ceiling(ArmParams.paper())


def _one(value) -> float:
    return float(np.asarray(value, dtype=float).ravel()[0])


def _entries(value) -> list[float]:
    return [float(v) for v in np.atleast_1d(np.asarray(value, dtype=float))]


def accepts(r, value) -> bool:
    """The requirement's own reading of a range: lo <= v <= hi (lo < v if open), whole if
    integer."""
    v = _one(value)
    if math.isnan(v):
        return False
    low_ok = v > r.lo if r.lo_open else v >= r.lo
    return bool(low_ok and v <= r.hi and (not r.integer
                                          or (math.isfinite(v) and v == math.floor(v))))


def gains_valid(gains: dict) -> bool:
    return all(accepts(GAIN_RANGES[k], v) for k in GAIN_RANGES for v in _entries(gains[k]))


def tick_params_valid(tp: dict) -> bool:
    return (all(accepts(TICK_RANGES[k], tp[k]) for k in TICK_RANGES)
            and _one(tp["f_c"]) < 0.5 / _one(tp["dt"]))


def tank_params_valid(tp: dict) -> bool:
    """The energy tank's parameters: the table, E_t_min < E_t_max and E_t_min <= E_t0 <= E_t_max."""
    if not all(accepts(TANK_RANGES[k], tp[k]) for k in TANK_RANGES):
        return False
    lo, hi, e0 = _one(tp["E_t_min"]), _one(tp["E_t_max"]), _one(tp["E_t0"])
    return lo < hi and lo <= e0 <= hi


def split_state(xs) -> dict:
    xs = np.asarray(xs, dtype=float)
    return {"F_f": xs[0:2], "tau_prev": xs[2:2 + N], "E_t": float(xs[2 + N]),
            "latch": float(xs[3 + N]),
            "seq_prev": float(xs[4 + N]), "stale_count": float(xs[5 + N]),
            "started": float(xs[6 + N]),
            "reset_prev": float(xs[7 + N]), "x_g": xs[8 + N:10 + N],
            "q_pred": xs[10 + N:10 + 2 * N],
            "e_q": xs[10 + 2 * N:10 + 3 * N], "ticks_on": float(xs[10 + 3 * N]),
            "F_i": xs[11 + 3 * N:13 + 3 * N], "p_hat": xs[13 + 3 * N:13 + 4 * N]}


LENGTHS = (0.25, 0.25, 0.1)  # the paper's arm (Table I)


def hand(q) -> np.ndarray:
    """The hand's position of the planar 3R arm, written out (m), its base at the origin."""
    th = np.cumsum(np.asarray(q, dtype=float))
    return np.array([sum(l * math.cos(t) for l, t in zip(LENGTHS, th)),
                     sum(l * math.sin(t) for l, t in zip(LENGTHS, th))])


# SR-12: the governor's outer radius (the paper's arm has no inner hole)
REACH = 0.98 * sum(LENGTHS)


def governor(inputs: dict, s: dict, tick_ok: bool):
    """SR-12: (x_g next, governed, the margin to the governor's thresholds). A valid reference is
    projected onto |x| <= REACH, then moved from the start point (the last x_g on a running
    unlatched tick, else the hand; unspecified, None, where q is invalid there) by at most v_ref_max
    dt (the defaults' where a tick parameter is invalid); governed where projected, slowed, or
    |dx_d| > v_ref_max. An invalid reference: x_g kept, not governed."""
    ref = [np.asarray(inputs[k], dtype=float) for k in ("x_d", "dx_d", "ddx_d")]
    if not all(accepts(INPUT_RANGES[k], v) for k, r in zip(("x_d", "dx_d", "ddx_d"), ref)
               for v in r):
        return np.asarray(s["x_g"], dtype=float), False, math.inf
    x_d, dx_d = ref[0], ref[1]
    r = float(np.linalg.norm(x_d))
    x_p = x_d * (REACH / r) if r > REACH else x_d
    q_ok = all(accepts(INPUT_RANGES["q"], v) for v in _entries(inputs["q"]))
    if s["started"] and s["latch"] == 0:
        start = np.asarray(s["x_g"], dtype=float)
    elif q_ok:
        start = hand(inputs["q"])
    else:  # no hand to start from: the tick latches on the q; this tick's x_g is unspecified
        return None, None, math.inf
    lim = _one(inputs["v_ref_max"]) * _one(inputs["dt"]) if tick_ok else 0.25e-3
    dist = float(np.linalg.norm(x_p - start))
    slowed = dist > lim
    x_g = start + (x_p - start) * (lim / dist) if slowed else x_p
    v_ref = _one(inputs["v_ref_max"])
    speed = float(np.linalg.norm(dx_d))
    fast = speed * speed > v_ref * v_ref
    margins = [abs(r - REACH) / REACH, abs(dist - lim) / max(abs(lim), 1e-300)]
    if math.isfinite(v_ref) and v_ref != 0:
        margins.append(abs(speed - abs(v_ref)) / abs(v_ref))
    return x_g, bool(r > REACH or slowed or fast), min(margins)


def hand_speed(q, dq) -> float:
    """|J(q) dq| of the planar 3R arm (m/s): SR-11's speed, from ``jacobian_T``."""
    v = jacobian_T(q).T @ np.asarray(dq, dtype=float)
    return math.hypot(v[0], v[1])


def state_valid(xs) -> bool:
    parts = split_state(xs)
    return all(accepts(STATE_RANGES[k], v) for k in STATE_RANGES for v in _entries(parts[k]))


def safe_damping(gains: dict) -> tuple[float, float]:
    """SR-3's damping D = min(D_safe, the cap) and the cap, the inertia floor / dt (N m s/rad; the
    default D_safe if the input is invalid, the default dt of 1 ms if dt is)."""
    D = _one(gains["D_safe"]) if accepts(GAIN_RANGES["D_safe"], gains["D_safe"]) else DEFAULT_D_SAFE
    dt = _one(gains["dt"]) if accepts(TICK_RANGES["dt"], gains["dt"]) else 1e-3
    cap = INERTIA_FLOOR / dt
    return min(D, cap), cap


def limit_brake(q, dq, gains: dict) -> np.ndarray:
    """SR-19: -M_ii,max B dq_i on a joint past its limit, B = min(B_jl, (cap - D) / (rho floor))
    (SR-3's damping D and its cap, ``safe_damping``), where every joint angle and rate is valid and
    B_jl is valid; else 0 (the caller passes dq = 0 for an implausible joint sensor)."""
    P = ArmParams.paper()
    q, dq = np.asarray(q, dtype=float), np.asarray(dq, dtype=float)
    if not (all(accepts(INPUT_RANGES["q"], v) for v in q)
            and all(accepts(INPUT_RANGES["dq"], v) for v in dq)
            and accepts(GAIN_RANGES["B_jl"], gains["B_jl"])):
        return np.zeros(N)
    D, cap = safe_damping(gains)
    B = min(_one(gains["B_jl"]), (cap - D) / (RHO * INERTIA_FLOOR))
    past = (q - np.clip(q, P.q_min, P.q_max)) != 0
    return -np.asarray(INERTIA_CEILING) * (B * (past * dq))


def safe_torque(dq, gains: dict, scaled: bool = True, q=None) -> np.ndarray:
    """SR-3: -D dq, D = min(D_safe, the arm's inertia floor / dt) (the default D_safe if the input
    is invalid, the default dt of 1 ms if dt is), each entry where dq's entry is valid (else 0),
    plus SR-19's brake at ``q`` (``limit_brake``; None: the inputs' q), scaled into tau_max
    (``limit``: an invalid entry the most restrictive), direction kept."""
    D, _ = safe_damping(gains)
    dq = np.asarray(dq, dtype=float)
    # each entry where its input is valid
    valid = np.array([accepts(INPUT_RANGES["dq"], v) for v in dq])
    tau = limit_brake(gains["q"] if q is None else q, dq, gains) - np.where(
        valid, D * np.where(valid, dq, 0.0), 0.0)
    if not scaled:
        return tau
    tmax = limit(gains)
    # an overshoot beyond the range: an infinite divisor, zero torque
    with np.errstate(over="ignore"):
        over = max(1.0, float(np.max(np.abs(tau) / tmax)) * (1 / (1 - 2.0 ** -20)))
    return tau / over  # SR-2: the limit acts at tau_max (1 - 2^-20)


def limit(gains: dict) -> np.ndarray:
    """SR-2: each valid entry of tau_max, an invalid one the most restrictive value (the smallest
    valid entry or the build's default for that joint, whichever is smaller)."""
    tm = _entries(gains["tau_max"])
    ok = [accepts(GAIN_RANGES["tau_max"], v) for v in tm]
    smallest = min([v for v, k in zip(tm, ok) if k], default=np.inf)
    return np.array([v if k else min(smallest, d) for v, k, d in zip(tm, ok, DEFAULT_TAU_MAX)])


@dataclass
class Expected:
    """What the specification requires of one tick."""

    latched: bool
    invalid: bool  # an invalid input this tick (SR-3), the watchdog's fault included
    stale: bool
    latch: float
    seq_prev: float
    stale_count: float
    reset_prev: float
    safe_tau: np.ndarray | None  # the torque required on a latched tick
    tau_prev: np.ndarray  # the torque the rate limit starts from
    over_speed: bool = False  # SR-11
    speed_margin: float = math.inf  # |hand speed - v_max| / v_max: how far from the boundary
    implausible: bool = False  # SR-13
    e_q: np.ndarray | None = None  # the plausibility sum the state must carry
    plausible_margin: float = math.inf  # | max |e_q| - q_tol | / q_tol
    ticks_on: float = 0.0  # SR-14: the soft start's counter the state must carry
    F_i: np.ndarray | None = None  # SR-16: the force integral the state must carry
    x_g: np.ndarray | None = None  # SR-12: the governed point the state must carry
    governed: bool = False
    governor_margin: float = math.inf  # the relative distance to the governor's nearest threshold
    collided: bool = False  # SR-17
    p_hat: np.ndarray | None = None  # the observer's estimate the state must carry (None: any)
    observer_margin: float = math.inf  # the residual's distance to its threshold over its error
    E_kept: float | None = None  # SR-18: the tank's energy an overdrawn tick keeps (None: any)


def tick(inputs: dict, xs) -> Expected:
    """The specification's reading of one tick, given every input and the prior state."""
    ok_state = state_valid(xs)
    s = split_state(xs) if ok_state else {"F_f": np.zeros(2), "tau_prev": np.zeros(N), "E_t": 0.0,
                                          "latch": 1.0,
                                          "seq_prev": 0.0, "stale_count": 0.0, "started": 0.0,
                                          "reset_prev": 1.0,
                                          "x_g": np.zeros(2), "q_pred": np.zeros(N),
                                          "e_q": np.zeros(N), "ticks_on": 0.0,
                                          "F_i": np.zeros(2), "p_hat": np.zeros(N)}
    seq, reset = _one(inputs["F_seq"]), _one(inputs["reset"])
    seq_ok = accepts(TICK_INPUT_RANGES["F_seq"], seq)
    reset_ok = accepts(TICK_INPUT_RANGES["reset"], reset)
    finite_state = all(accepts(INPUT_RANGES[k], v) for k in INPUT_RANGES
                       for v in _entries(inputs[k]))
    # SR-6: an advance is a step forward modulo 2^16 (1 .. 2^15 - 1); only an advance (or the first
    # reading) moves seq_prev; no advance for k_stale ticks is stale
    advanced = seq_ok and 1 <= (seq - s["seq_prev"]) % SEQ_MODULUS < SEQ_MODULUS // 2
    count = 0.0 if (not s["started"] or advanced) else min(s["stale_count"] + 1, SEQ_MODULUS - 1)
    stale = accepts(TICK_RANGES["k_stale"], inputs["k_stale"]) and count >= _one(inputs["k_stale"])
    # SR-11: the hand faster than a valid v_max (judged where q and dq are valid)
    v_ok = accepts(TICK_RANGES["v_max"], inputs["v_max"])
    joints_ok = all(accepts(INPUT_RANGES[k], v) for k in ("q", "dq") for v in _entries(inputs[k]))
    speed = hand_speed(inputs["q"], inputs["dq"]) if joints_ok else 0.0
    over_speed = v_ok and joints_ok and speed > _one(inputs["v_max"])
    margin = abs(
        speed - _one(inputs["v_max"])) / _one(inputs["v_max"]) if v_ok and joints_ok else math.inf
    e_q, implausible, p_margin = plausibility(inputs, s, joints_ok)
    x_g, governed, g_margin = governor(inputs, s, tick_params_valid(inputs))
    p_hat, collided, o_margin = observer(inputs, s, joints_ok)
    invalid = (not (gains_valid(inputs) and tick_params_valid(inputs) and tank_params_valid(inputs)
                    and finite_state
                    and ok_state and seq_ok and reset_ok)) or stale or over_speed or implausible \
        or collided
    rising = reset_ok and reset == 1 and s["reset_prev"] == 0
    latched = invalid or (s["latch"] == 1 and not rising)
    return Expected(
        latched=latched, invalid=invalid, stale=stale, latch=float(latched),
        seq_prev=seq if (advanced or (seq_ok and not s["started"])) else s["seq_prev"],
        stale_count=count,
        reset_prev=reset if reset_ok else 1.0,
        # SR-13: an implausible joint sensor's dq is no rate to damp
        safe_tau=(safe_torque(np.zeros(N) if implausible else inputs["dq"], inputs) if latched
                  else None),
        tau_prev=np.asarray(s["tau_prev"]), over_speed=over_speed, speed_margin=margin,
        implausible=implausible, e_q=e_q, plausible_margin=p_margin, x_g=x_g, governed=governed,
        governor_margin=g_margin, collided=collided, p_hat=p_hat, observer_margin=o_margin,
        ticks_on=0.0 if latched else min(abs(s["ticks_on"]) + 1, 2.0 ** 24),
        F_i=np.zeros(2) if latched or rising else force_integral(inputs, s))


def tank_energy(inputs: dict, xs) -> float:
    """The tank's energy the tick reads (J): E_t0 at the first tick, else the state's, clipped into
    [E_t_min, E_t_max]."""
    s = split_state(xs)
    return min(max(s["E_t"] if s["started"] else _one(inputs["E_t0"]), _one(inputs["E_t_min"])),
               _one(inputs["E_t_max"]))


def lag_power(tau_prev, tau_law, dq, step: float) -> float:
    """SR-18's charge (W) from SR-9's rate-limited torque tau_rl, the step from ``tau_prev`` towards
    ``tau_law`` scaled to ``step`` (N m) at most on its largest entry: max(min((tau_rl - tau_law) .
    dq, tau_rl . dq), 0)."""
    prev, law, dq = (np.asarray(v, dtype=float) for v in (tau_prev, tau_law, dq))
    dtau = law - prev
    tau_rl = prev + min(1.0, step / max(float(np.abs(dtau).max()), 1e-30)) * dtau
    return max(min(float((tau_rl - law) @ dq), float(tau_rl @ dq)), 0.0)


def overdrawn(inputs: dict, xs, exp: Expected) -> Expected:
    """SR-18: the tick that reports bit 2048 (the tank cannot pay for the torque the rate limit
    holds). The model cannot tell the law's torque, so it does not predict the bit; it requires what
    the bit needs (the tank's parameters valid, the tank on, a tick that would otherwise run the
    law) and reads the tick as latched: the safe torque, the soft start's counter and the force
    integral 0, and the tank's energy kept as the tick read it (E_t0 at the first tick, else the
    state's, clipped into [E_t_min, E_t_max])."""
    assert tank_params_valid(inputs) and _one(inputs["tank"]) == 1 and not exp.latched, exp
    return replace(exp, latched=True, latch=1.0, ticks_on=0.0, F_i=np.zeros(2),
                   E_kept=tank_energy(inputs, xs),
                   safe_tau=safe_torque(np.zeros(N) if exp.implausible else inputs["dq"], inputs))


T_PLAUSIBLE = 0.1  # s: the plausibility sum's time constant (SR-13)


def plausibility(inputs: dict, s: dict, joints_ok: bool):
    """SR-13: (e_q next, implausible, the margin to the tolerance). Each started tick with valid q
    and dq, e_q = (1 - dt / T) e_q + q - dt dq / 2 - q_pred (the last tick's q + dt dq / 2), clipped
    to +-1e9; implausible where a valid q_tol is below max
    |e_q|; dt the default 1 ms where invalid."""
    if not (s["started"] and joints_ok):
        return np.asarray(s["e_q"], dtype=float), False, math.inf
    dt = _one(inputs["dt"]) if accepts(TICK_RANGES["dt"], inputs["dt"]) else 1e-3
    lam = max(0.0, 1 - dt / T_PLAUSIBLE)
    q, dq = np.asarray(inputs["q"], dtype=float), np.asarray(inputs["dq"], dtype=float)
    e = np.clip(lam * np.asarray(s["e_q"]) + (q - 0.5 * dt * dq - np.asarray(s["q_pred"])), -1e9,
                1e9)
    if not accepts(TICK_RANGES["q_tol"], inputs["q_tol"]):
        return e, False, math.inf
    tol = _one(inputs["q_tol"])
    worst = float(np.max(np.abs(e)))
    return e, worst > tol, abs(worst - tol) / tol


def soft_start(inputs: dict, s: dict) -> float:
    """SR-14: the factor on F_d (and, as s + 1e-3 (1 - s), on K_z) on this tick: the smoothstep of
    u = min((k + 1) dt / (t_soft + dt), 1), k the state's count (0 in the zero state); 1 where
    t_soft is 0."""
    k = abs(s["ticks_on"])  # (read as its magnitude)
    t_soft = _one(inputs.get("t_soft", 0.0))
    if not t_soft > 0:
        return 1.0
    dt = _one(inputs["dt"])
    u = min((k + 1) * dt / (t_soft + dt), 1.0)
    return u * u * (3 - 2 * u)


def force_integral(inputs: dict, s: dict) -> np.ndarray:
    """SR-16, on an unlatched tick without a reset edge: (1 - S) clip(F_i + dt K_I (F_soft - F_f),
    +-F_i_max), F_soft = s F_d + (1 - s) F_fb (SR-14; F_fb the force fed back, SR-15), F_f this
    tick's filtered force (the first tick's: the reading); 0 with K_I = 0, whatever the state."""
    K_I = _one(inputs.get("K_I", 0.0))
    dt, f_c = _one(inputs["dt"]), _one(inputs["f_c"])
    if not dt * K_I > 0:  # (in double: a float32 step that underflows is not modelled; the
        return np.zeros(2)  # stateful test draws K_I 0, 7 or 1e4)
    F_e = np.asarray(inputs["F_e"], dtype=float)
    if s["started"]:
        a = dt / (dt + 1 / (2 * math.pi * f_c))
        F_f = np.asarray(s["F_f"]) + a * (F_e - np.asarray(s["F_f"]))
    else:
        F_f = F_e
    prev = np.asarray(s["F_i"], dtype=float)
    lim = _one(inputs.get("F_i_max", 10.0))
    S = np.asarray(inputs["S"], dtype=float)
    F_fb = F_f - _one(inputs.get("F_axes_only", 0.0)) * (S * F_f)
    soft = soft_start(inputs, s)
    F_soft = np.asarray(inputs["F_d"], dtype=float) * soft + F_fb * (1 - soft)
    return (1 - S) * np.clip(prev + dt * K_I * (F_soft - F_f), -lim, lim)


MASSES, COMS, INERTIAS = (3.0, 2.0, 1.0), (0.125, 0.125, 0.05), (0.0625, 0.0417, 0.0033)
"""The paper's arm (Table I): the links' masses (kg), centres of mass (m) and inertias (kg m^2)."""


def kinetic_energy(q, dq) -> float:
    """T of the planar 3R arm written out from its links' centres of mass and inertias (J)."""
    th, w = np.cumsum(np.asarray(q, float)), np.cumsum(np.asarray(dq, float))
    T, v = 0.0, np.zeros(2)
    for k in range(N):
        vk = v + COMS[k] * w[k] * np.array([-math.sin(th[k]), math.cos(th[k])])
        T += 0.5 * MASSES[k] * float(vk @ vk) + 0.5 * INERTIAS[k] * w[k] ** 2
        v = v + LENGTHS[k] * w[k] * np.array([-math.sin(th[k]), math.cos(th[k])])
    return T


def _gradient(f, x, h):
    x = np.asarray(x, float)
    return np.array([(f(x + h * e) - f(x - h * e)) / (2 * h) for e in np.eye(N)])


def jacobian_T(q) -> np.ndarray:
    """J(q)^T of the hand (3 x 2), written out."""
    th = np.cumsum(np.asarray(q, dtype=float))
    J = np.zeros((2, N))
    for i in range(N):
        J[0, i] = -sum(LENGTHS[a] * math.sin(th[a]) for a in range(i, N))
        J[1, i] = sum(LENGTHS[a] * math.cos(th[a]) for a in range(i, N))
    return J.T


def momentum(q, dq) -> np.ndarray:
    """p = dT/ddq (kg m^2/s): central differences of ``kinetic_energy``, exact but for rounding (T
    is quadratic in dq)."""
    scale = 1.0 + float(np.max(np.abs(np.asarray(dq, dtype=float))))
    return _gradient(lambda v: kinetic_energy(q, v), dq, 1e-3 * scale)


def observer(inputs: dict, s: dict, joints_ok: bool):
    """SR-17: (p_hat next or None where unspecified, collided, the margin to the threshold over the
    builds' error). p = dT/ddq and dT/dq by central differences of ``kinetic_energy`` (exact for p,
    T being quadratic in dq), rho = tau_prev - J^T F_e + dT/dq; judged on a tick with valid q, dq,
    F_e and observer parameters after an unlatched started one, with K_O > 0: p_hat = pred + a (p
    - pred), pred = p_hat_prev + dt rho, a = K_O dt / (1 + K_O dt), r = K_O (1 - a) (p - pred),
    collided where max(``|r|`` - r_rel ``|rho|``) > r_max; otherwise (and where the reading is
    invalid) p_hat = p; clipped to +-1e9."""
    if not joints_ok:
        return None, False, math.inf
    q, dq = np.asarray(inputs["q"], dtype=float), np.asarray(inputs["dq"], dtype=float)
    scale = 1.0 + float(np.max(np.abs(dq)))
    p = momentum(q, dq)
    params = [_one(inputs[k]) for k in ("dt", "K_O", "r_max", "r_rel")]
    ok = all(accepts(TICK_RANGES[k], v) for k, v in zip(("dt", "K_O", "r_max", "r_rel"), params))
    F = np.asarray(inputs["F_e"], dtype=float)
    ok = ok and all(accepts(INPUT_RANGES["F_e"], v) for v in F)
    dt, K_O, r_max, r_rel = params
    if not (ok and s["started"] and s["latch"] == 0 and K_O > 0):
        return np.clip(p, -1e9, 1e9), False, math.inf
    dT = _gradient(lambda v: kinetic_energy(v, dq), q, 1e-6)
    rho = np.asarray(s["tau_prev"], dtype=float) - jacobian_T(q) @ F + dT
    pred = np.asarray(s["p_hat"], dtype=float) + dt * rho
    a = K_O * dt / (1 + K_O * dt)
    e = p - pred
    r = K_O * (1 - a) * e
    m = float(np.max(np.abs(r) - r_rel * np.abs(rho)))
    # the builds' error: float32's 6e-8 relative on every term of e and rho (and the differences'
    # own, 1e-9 of T's scale), times the gains that carry it into r
    err = 1e-6 * (K_O * (np.abs(p) + np.abs(pred) + dt * np.abs(rho)).max()
                  + (1 + r_rel) * np.abs(rho).max()) + 1e-6 * scale ** 2
    return np.clip(pred + a * e, -1e9, 1e9), m > r_max, abs(m - r_max) / (err + 1e-12)
