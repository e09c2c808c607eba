"""The package's run metrics, defined once per sample: what ``studies.analysis`` reduces over a
run's logs (numpy) and what the horizon accumulates in its ``mapaccum`` state (CasADi SX,
``sim.horizon.build_horizon(..., metrics=True)``), the same expressions evaluated on either.

Per sample k (t_k = k h, the logs at the step's start, the last at t = N h):

- ``e_sq``: ``|S (x - x_d)|^2`` on the position-controlled axes (S = 1), m^2;
- ``f_sq``: ``|(I - S)(F_e - F_d)|^2`` on the force-controlled axes (S = 0), N^2;
- ``window``: t_k >= t_settle (the RMS metrics' samples);
- ``excess``: the largest angle by which a joint is beyond one of its limits, 0 within them (rad);
- ``tau_abs``: ``max_i |tau_i|`` (N m); ``tau_sq``: ``|tau|^2`` (sum over the joints, (N m)^2);
- ``limits_sq``: the squared excess beyond the joint limits summed over the joints, per joint
  max(0, q_min - q, q - q_max) = q - clip(q, q_min, q_max) (rad^2);
- ``bits``: the fault bits set (``control.faults.TICK_FAULT_BITS``: the law's and the device
  tick's);
- ``contact``: the wall pushes (F_e,y != 0).

The reductions (``ACCUMULATORS``): the running max of e_sq (its root is the tracking metric,
``TRACKING_METRIC``), the sums of e_sq, f_sq, tau_sq and limits_sq over the window and its sample
count (their means, ``window_means``, are the tuning cost's terms; their roots the force metric,
``FORCE_METRIC``, the position RMS, the effort RMS and the joint-limit RMS), the max excess, the max
``|tau|``, the OR of the bits, the time out of contact and the number of contact losses from
t_settle, and the first sample of each divergence check (``DIVERGENCE_CHECKS``). ``finalize`` turns
them into ``METRIC_NAMES``.

A max is NaN when a sample of it is, as numpy's max of the logs is: C's fmax drops a NaN, so the
accumulators also sum the max's non-negative samples (e_sq, ``|q_i|``, ``|tau_i|``), a sum that is
NaN exactly when one of them was. The fault bits are peeled off by comparisons, not floor and fmod.
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np

from hic_sym.arm.params import finite_number
from hic_sym.control.faults import finite_expr
from hic_sym.control.tick import TICK_FAULT_BITS

__all__ = ["T_SETTLE", "check_t_settle", "settle_time", "METRIC_NAMES", "METRIC_UNITS",
           "WINDOW_TERMS", "ACCUMULATORS", "DIVERGENCE_CHECKS", "METRIC_LOGS", "sample_terms",
           "initial", "update", "accumulate", "window_means", "outputs", "finalize", "reduce_logs"]

T_SETTLE = 0.5
"""s: where the force metric starts. Every run starts out of balance with its force reference: the
hand reaches the wall at rest with F_e = 0 while F_d,y = -30 N, and with the paper's gains the force
overshoots while the hand sinks in (docs/conventions.md gives the peak). 0.5 s is past that first
peak and ten time constants 2 M_d / B_d = 50 ms of the force loop, so the metric measures how the
desired force is followed once in contact, not the landing. The tuning cost starts at the same
time (``tune(t_settle=0.5)``)."""

METRIC_NAMES = ("tracking", "force_rms", "position_rms", "excursion", "peak_tau", "faults",
                "contact_lost_s",
                "contact_losses", "diverged_step", "diverged_check", "effort_rms", "limits_rms")
METRIC_UNITS = {"tracking": "m", "force_rms": "N", "position_rms": "m", "excursion": "deg",
                "peak_tau": "N m",
                "faults": "bits", "contact_lost_s": "s", "contact_losses": "-",
                "diverged_step": "step",
                "diverged_check": "index into DIVERGENCE_CHECKS, -1 none", "effort_rms": "N m",
                "limits_rms": "deg"}
WINDOW_TERMS = ("e_sq", "f_sq", "tau_sq", "limits_sq")
"""The per-sample terms averaged over the window t >= t_settle (``window_means``, in this order)."""
DIVERGENCE_CHECKS = ("nonfinite", "energy", "depth")
# the law's and the device tick's (its rate limit, its watchdog)
_BITS = tuple(sorted(TICK_FAULT_BITS))
ACCUMULATORS = ("e_max", "e_sum", "f_sum", "tau_sum", "limits_sum", "count", "excess", "tau",
                "e_all", "q_all", "tau_all",
                *(f"bit{b}" for b in _BITS), "lost", "losses", "contact_prev", "E0",
                *(f"first_{c}" for c in DIVERGENCE_CHECKS))
METRIC_LOGS = ("x", "x_d", "F_e", "F_d", "tau", "fault", "E")  # the logs the accumulators read
_DEG = 180.0 / math.pi


def check_t_settle(t_settle, T: float) -> float:
    """t_settle (s) as a float, or a one-line ValueError: the metrics and the tuning cost average
    from t_settle to the run's end T, so it must be finite and in [0, T) (at or past T there is no
    sample to average). The one validator of t_settle (the metrics, ``tune``)."""
    v = finite_number("t_settle", t_settle)
    if not 0.0 <= v < T:
        raise ValueError(
            f"t_settle must be in [0, T) = [0, {T:g}) s, the window the metrics average over, "
            f"got {t_settle!r}")
    return v


def settle_time(t_settle, T: float, metrics: bool) -> float:
    """``simulate``'s t_settle (s): None is ``T_SETTLE``, checked (``check_t_settle``) only where
    the metrics read it, so that a run shorter than ``T_SETTLE`` without metrics runs; a given value
    is checked either way."""
    if t_settle is None:
        if metrics:
            try:
                check_t_settle(T_SETTLE, T)
            except ValueError:
                raise ValueError(
                    f"t_settle (not given: the default {T_SETTLE:g} s) must be "
                    f"in [0, T) = [0, {T:g}) s, "
                    "the window the metrics average over: pass a "
                    "t_settle below T, or a longer T") from None
        return T_SETTLE
    return check_t_settle(t_settle, T)


def _symbolic(*a) -> bool:
    return any(isinstance(v, (ca.SX, ca.MX)) for v in a)


def _where(c, a, b):
    return ca.if_else(c, a, b) if _symbolic(c, a, b) else np.where(c, a, b)


def _isnan(v):
    """1 where v is NaN (``v != v`` would do, but CasADi simplifies it to 0)."""
    return ca.logic_not(v <= math.inf)


def _max(*values):
    """The largest of ``values``: numpy's (NaN if one is NaN), or for SX a chain of comparisons
    (inline in the generated C, where fmax is a call into libm a step), which drops a NaN: the
    accumulators then carry a sum of the same non-negative values (``*_all``), NaN exactly when one
    was, and ``finalize`` makes the max NaN from it."""
    if not _symbolic(*values):
        return functools.reduce(np.maximum, values)
    return functools.reduce(lambda m, v: ca.if_else(v > m, v, m), values)


def _root(v):
    """sqrt(v), the same value bit for bit (NaN stays NaN), with a finite derivative at v = 0
    (sqrt's is inf there): a horizon's reverse sweep multiplies the zero seed of a metric the cost
    does not read by it (``studies.cost``), and 0 * inf would be a NaN gradient, e.g. with no joint
    past a limit."""
    zero = v == 0.0
    return ca.if_else(zero, 0.0, ca.sqrt(ca.if_else(zero, 1.0, v)))


def _bits(f, bits) -> dict:
    """Which of ``bits`` (fault bits, ``control.faults.TICK_FAULT_BITS``) are set in f, an
    integer-valued double of those bits alone, by bit (1.0 or 0.0): the highest first peeled off by
    comparisons (no libm call a step)."""
    out = {}
    for b in sorted(bits, reverse=True):
        on = f >= b
        out[b] = on * 1.0
        f = f - b * on
    return out


def _entry(v, i):
    """Entry i of a sample: v[i] of an SX column, column i of a (samples, dim) array."""
    return v[i] if _symbolic(v) else np.asarray(v)[..., i]


def sample_terms(x, x_d, F_e, F_d, tau, q, fault, S, q_min, q_max, bits=_BITS) -> dict:
    """The per-sample terms (see the module's docstring) of one sample (SX columns) or of every
    sample at once ((samples, dim) arrays, one entry per sample); ``bits``: the fault bits the loop
    can set (all of ``control.faults.TICK_FAULT_BITS`` unless told: a horizon without the device
    tick sets the law's alone, and the others are then not peeled off a step)."""
    e_sq = f_sq = 0.0
    for i in range(2):
        pos = _entry(S, i) == 1.0
        e_sq = e_sq + _where(pos, (_entry(x, i) - _entry(x_d, i)) ** 2, 0.0)
        f_sq = f_sq + _where(_entry(S, i) == 0.0, (_entry(F_e, i) - _entry(F_d, i)) ** 2, 0.0)
    n = len(q_min)
    qs = [_entry(q, i) for i in range(n)]
    # per joint, the larger of q_min - q and q - q_max (q_min < q_max: at most one is positive; NaN
    # for a NaN q), then 0 within the limits: the angle beyond one (a comparison, no libm call a
    # sample)
    beyond = [_where(lo - v > v - hi, lo - v, v - hi) for v, lo, hi in zip(qs, q_min, q_max)]
    out = [_where(b < 0.0, 0.0, b) for b in beyond]
    tau_abs = [abs(_entry(tau, i)) for i in range(n)]
    return {"e_sq": e_sq, "f_sq": f_sq, "excess": _max(0.0, *out), "excess_parts": out,
            "tau_abs": _max(0.0, *tau_abs), "tau_parts": tau_abs,
            "tau_sq": sum(_entry(tau, i) ** 2 for i in range(n)),
            "limits_sq": sum(v ** 2 for v in out),
            "bits": _bits(_entry(fault, 0), bits), "contact": _entry(F_e, 1) != 0.0,
            "y": _entry(x, 1),
            "q_all": sum(abs(v) for v in qs), "tau_all": sum(tau_abs)}


def initial(contact0=0.0, E0=0.0) -> list:
    """The accumulators before the first sample (``ACCUMULATORS`` order): the contact and the
    plant's energy at the start given (sample 0 then counts no loss and no energy growth)."""
    start = {"E0": E0, "contact_prev": contact0}
    return [start.get(k, math.inf if k.startswith("first_") else 0.0) for k in ACCUMULATORS]


def update(acc, k, h, terms: dict, s, E, wall, t_settle, bounds):
    """The accumulators (an SX column, ``ACCUMULATORS`` order) after sample k (t = k h) with its
    ``sample_terms``, the state s = (q, dq), the plant's energy E, the ``wall`` input (y_wall, K_e,
    B_e, t_loss), t_settle and bounds = (E_max, p_max) (inf: not checked); an SX column."""
    a = dict(zip(ACCUMULATORS, ca.vertsplit(acc)))
    t = k * h
    w = t >= t_settle
    c, prev, E0 = terms["contact"], a["contact_prev"], a["E0"]
    checks = {"nonfinite": ca.logic_not(finite_expr(s)), "energy": E - E0 > bounds[0],
              "depth": (wall[1] > 0) * (t < wall[3]) * (wall[0] - terms["y"] > bounds[1])}
    new = {"e_max": _max(a["e_max"], terms["e_sq"]), "e_sum": a["e_sum"]
           + ca.if_else(w, terms["e_sq"], 0.0),
           "f_sum": a["f_sum"] + ca.if_else(w, terms["f_sq"], 0.0), "count": a["count"] + w,
           "tau_sum": a["tau_sum"] + ca.if_else(w, terms["tau_sq"], 0.0),
           "limits_sum": a["limits_sum"] + ca.if_else(w, terms["limits_sq"], 0.0),
           # the running maxima over the sample's parts (all >= 0, as the maxima are from the start)
           "excess": _max(a["excess"], *terms["excess_parts"]),
           "tau": _max(a["tau"], *terms["tau_parts"]),
           "e_all": a["e_all"] + terms["e_sq"], "q_all": a["q_all"] + terms["q_all"],
           "tau_all": a["tau_all"] + terms["tau_all"],
           # the OR of 0/1 flags; a bit the loop cannot set stays as it was (0)
           **{f"bit{b}": (a[f"bit{b}"] + terms["bits"][b] > 0) if b in terms["bits"]
              else a[f"bit{b}"] for b in _BITS},
           "lost": a["lost"] + w * (1 - c), "losses": a["losses"] + w * prev * (1 - c),
           "contact_prev": c, "E0": E0,
           **{f"first_{name}": ca.if_else(checks[name] * (a[f"first_{name}"] > k), k,
                                          a[f"first_{name}"])
              for name in DIVERGENCE_CHECKS}}  # the first k it trips (inf: not yet)
    return ca.vertcat(*[new[k_] for k_ in ACCUMULATORS])


def accumulate(acc, k, h, logs: dict, s, S, wall, q_min, q_max, t_settle, bounds, bits=_BITS):
    """``update`` after sample k (t = k h) from the sample's logs by name (``METRIC_LOGS``), the
    state s = (q, dq), the selection S, the ``wall`` input, the joint limits (rad), t_settle, bounds
    and the fault bits the loop can set (``sample_terms``): what a horizon
    (``horizon.build_horizon``, ``device_horizon.build_device_horizon``) calls a sample."""
    terms = sample_terms(logs["x"], logs["x_d"], logs["F_e"], logs["F_d"], logs["tau"],
                         s[:len(q_min)], logs["fault"],
                         S, q_min, q_max, bits)
    return update(acc, k, h, terms, s, logs["E"], wall, t_settle, bounds)


def window_means(acc) -> dict:
    """The means over the window t >= t_settle of ``WINDOW_TERMS`` from the accumulators after the
    last sample (SX; by name): e_sq (m^2), f_sq (N^2), tau_sq ((N m)^2), limits_sq (rad^2); 0, not
    NaN, for an axis set that is empty (nothing summed). The RMS metrics are their roots; the tuning
    cost's terms are they (``studies.cost``)."""
    a = dict(zip(ACCUMULATORS, ca.vertsplit(acc)))
    return {k: a[s] / a["count"] for k, s in zip(WINDOW_TERMS,
                                                 ("e_sum", "f_sum", "tau_sum", "limits_sum"))}


def finalize(acc, h, S):
    """``METRIC_NAMES`` (an SX column) from the accumulators after the last sample (SX): the
    tracking metric sqrt(max e_sq) (m; NaN without a position-controlled axis), the force metric and
    the position RMS from t_settle (N, m; NaN without such an axis), the worst excursion (deg), the
    peak ``|tau|`` (N m), the OR of the fault bits, the time out of contact and the losses of
    contact from t_settle (s, count), the first diverging step and which check (-1, -1: none), the
    RMS of ``|tau|`` and of the joint-limit excess from t_settle (N m, deg)."""
    a = dict(zip(ACCUMULATORS, ca.vertsplit(acc)))
    npos = (S[0] == 1.0) + (S[1] == 1.0)
    nforce = (S[0] == 0.0) + (S[1] == 0.0)
    first = math.inf
    for name in DIVERGENCE_CHECKS:
        first = ca.fmin(first, a[f"first_{name}"])
    check = -1.0
    for i in reversed(range(len(DIVERGENCE_CHECKS))):  # the earliest check wins a tie
        check = ca.if_else(a[f"first_{DIVERGENCE_CHECKS[i]}"] == first, i, check)
    # NaN where a sample of a max was (its sum of non-negative values is NaN)
    def nan_if(poison, v):
        return ca.if_else(_isnan(poison), math.nan, v)

    mean = window_means(acc)
    out = {"tracking": ca.if_else(npos > 0, nan_if(a["e_all"], _root(a["e_max"])), math.nan),
           "force_rms": ca.if_else(nforce > 0, _root(mean["f_sq"]), math.nan),
           "position_rms": ca.if_else(npos > 0, _root(mean["e_sq"]), math.nan),
           "excursion": nan_if(a["q_all"], a["excess"] * _DEG),
           "peak_tau": nan_if(a["tau_all"], a["tau"]),
           "faults": sum(b * a[f"bit{b}"] for b in _BITS), "contact_lost_s": h * a["lost"],
           "contact_losses": a["losses"], "diverged_step": ca.if_else(first < math.inf, first,
            -1.0),
           "diverged_check": ca.if_else(first < math.inf, check, -1.0),
           "effort_rms": _root(mean["tau_sq"]), "limits_rms": _DEG * _root(mean["limits_sq"])}
    return ca.vertcat(*[out[k] for k in METRIC_NAMES])


def outputs(acc, h, S) -> tuple:
    """A metric horizon's ``metrics`` (``finalize``) and ``window`` (``window_means`` in
    ``WINDOW_TERMS`` order) columns from the accumulators after the last sample (SX)."""
    means = window_means(acc)
    return finalize(acc, h, S), ca.vertcat(*[means[k] for k in WINDOW_TERMS])


def reduce_logs(terms: dict, t: np.ndarray, t_settle: float) -> dict:
    """The log-based reductions of ``sample_terms`` over a run's samples (arrays), as numpy: the
    tracking metric (m), the force metric and the position RMS from t_settle (N, m), the worst
    excursion (deg), the peak ``|tau|`` (N m), the OR of the fault bits, the time out of contact and
    the number of contact losses from t_settle, the RMS of ``|tau|`` and of the joint-limit excess
    from t_settle (N m, deg). What ``analysis`` reports; the accumulators are held to it."""
    w = t >= t_settle
    c = np.asarray(terms["contact"], dtype=float)
    prev = np.concatenate([c[:1], c[:-1]])
    dt = t[1] - t[0] if len(t) > 1 else 0.0
    return {"tracking": float(np.sqrt(np.max(terms["e_sq"]))),
            "force_rms": float(np.sqrt(np.mean(terms["f_sq"][w]))),
            "position_rms": float(np.sqrt(np.mean(terms["e_sq"][w]))),
            "excursion": float(max(np.max(terms["excess"]), 0.0) * _DEG),
            "peak_tau": float(np.max(terms["tau_abs"])),
            "faults": int(sum(b * int(np.max(v)) for b, v in terms["bits"].items())),
            "contact_lost_s": float(dt * np.sum(w * (1 - c))),
            "contact_losses": int(np.sum(w * prev * (1 - c))),
            "effort_rms": float(np.sqrt(np.mean(terms["tau_sq"][w]))),
            "limits_rms": float(_DEG * np.sqrt(np.mean(terms["limits_sq"][w])))}
