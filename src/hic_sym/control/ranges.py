"""The one table of valid ranges: every tick parameter, the tick's own inputs and the entries of its
state ``xs`` (the gains' ranges are in their records, ``control.gain_spec``).

Both sides decide from this table and nothing else: ``ControllerGains`` and
``control.tick.check_tick_params`` (a ``ValueError`` naming the field and the value) and the
generated C (fault bit 1, through ``in_range`` on the symbols: the safety specification,
docs/safety.md, SR-5). The predicate ``in_range`` is written once, for Python numbers and for CasADi
symbols alike (a product of comparisons: a NaN fails every comparison, an infinity the finite
bound).

Every bound is a number that float32 represents exactly (``f32_below``: 1e-3 is stored as the
largest float32 not above it, 0.00099999993108212948), so the float32 build, whose inputs are
floats, decides exactly as the double one for every float: a rounded bound would let a float within
half an ulp of it fall on different sides in the two builds. Values beyond float's range are outside
every range here.

This module imports nothing of the package: it is parameters, below the symbols.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Range", "f32_below", "POSITIVE", "NON_NEGATIVE", "BINARY", "ranges_table",
           "INPUT_RANGES", "INPUT_MAX", "Q_MAX", "TICK_RANGES", "TICK_INPUT_RANGES", "STATE_RANGES",
           "STATE_FIELDS", "TANK_RANGES", "in_range", "check_range", "REAL_MAX", "SEQ_MODULUS",
           "K_STALE_MAX", "GAIN_MAX"]

REAL_MAX = 1.7976931348623157e308
"""The largest double: 'finite' means within +-REAL_MAX (the float32 source's literal becomes
FLT_MAX)."""
GAIN_MAX = 1e9
"""The upper bound of every continuous gain (exact in float32)."""
INPUT_MAX = 1e9
"""The bound on every entry of the state and the references (rad, rad/s, m, m/s, m/s^2, N): far
beyond any arm, and far enough inside float32 that nothing the law computes from them overflows
(but the joint angles, ``Q_MAX``)."""
Q_MAX = 64.0
"""The bound on the joint angles (rad, about 10 turns): far beyond a rehabilitation arm's, and where
the float32 tick still decides as the double one does (beyond it, the joint sensor's plausibility
sum, SR-13, carries q's rounding up to a false latch: docs/safety.md has the measurements,
``tests/test_safety_spec.py::test_float32_decides_as_double_on_valid_joint_angles`` the test)."""
SEQ_MODULUS = 65536
"""The force sensor's sequence counter counts modulo 2^16: 0 .. 65535, exact in float32."""
K_STALE_MAX = 1000
"""The longest watchdog window, in ticks (1 s at 1 kHz)."""


def f32_below(v: float) -> float:
    """The largest float32 at or below v (an exact double): a bound typed as v is then accepted by
    both builds (float32's nearest value to 1e-3 is above 1e-3)."""
    f = np.float32(v)
    return float(f if float(f) <= v else np.nextafter(f, np.float32(-np.inf)))


@dataclass(frozen=True)
class Range:
    """The valid values of one field: ``lo <= v <= hi`` (``lo < v`` when ``lo_open``), whole numbers
    only when ``integer``. Units in ``unit``; ``meaning`` says what the field is."""

    lo: float
    hi: float
    unit: str = ""
    lo_open: bool = False
    integer: bool = False
    meaning: str = ""

    def describe(self) -> str:
        """The range as text: ``(0, 1e+09]``, ``{0, 1}``, ``whole numbers in [1, 1000]``."""
        if self.integer and self.lo == 0 and self.hi == 1:
            return "{0, 1}"
        if self.lo == -REAL_MAX and self.hi == REAL_MAX:
            return "finite"
        text = f"{'(' if self.lo_open else '['}{self.lo:.6g}, {self.hi:.6g}]"
        return f"whole numbers in {text}" if self.integer else text


def in_range(r: Range, v, floor=None):
    """1 where ``v`` is in ``r``, else 0, for a Python number (``floor`` None) or a CasADi
    expression (``floor`` = ``casadi.floor``): the same comparisons on both. A NaN fails them
    all."""
    # {0, 1}: v (1 - v) = 0, one comparison, no floor (a call on a Cortex-M4): the product is 0
    # only at 0 and 1 (elsewhere its magnitude is at least min(|v|, |1 - v|) / 2 ... above any
    # underflow to 0, or an infinity), a NaN fails
    if r.integer and r.lo == 0 and r.hi == 1:
        return v * (1 - v) == 0
    # [a, b], b - a >= 2: (v - a) (b - v) >= 0, one comparison. The sign of the product is exact:
    # each difference has the sign of the exact one (0 only at a bound), and one factor is at least
    # (b - a) / 2 >= 1 in magnitude, so that the product of a non-zero pair never underflows to 0;
    # an overflow keeps the sign; a NaN or an infinity fails
    if r.lo == 0 and not r.lo_open and not r.integer and r.hi - r.lo >= 2:
        return (v - r.lo) * (r.hi - v) >= 0
    # [-b, b]: |v| <= b, one comparison (NaN fails it)
    if r.lo == -r.hi and not r.lo_open and not r.integer:
        return abs(v) <= r.hi
    ok = ((v > r.lo) if r.lo_open else (v >= r.lo)) * (v <= r.hi)
    if r.integer:
        if floor is None:
            ok = ok * (math.isfinite(v) and math.floor(v) == v)
        else:
            ok = ok * (floor(v) == v)
    return ok


def check_range(name: str, r: Range, value, index: int | None = None) -> float:
    """``value`` as a float, or ``ValueError`` naming the field (and entry) and the value."""
    label = name if index is None else f"{name}[{index}]"
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{label} must be a number, got {value!r}") from None
    if not in_range(r, v):
        unit = f" {r.unit}" if r.unit else ""
        raise ValueError(f"{label} must be in {r.describe()}{unit}, got {value!r}")
    return v


# the common kinds of range, as keyword sets of Range
POSITIVE = dict(lo=0.0, hi=GAIN_MAX, lo_open=True)
NON_NEGATIVE = dict(lo=0.0, hi=GAIN_MAX)
BINARY = dict(lo=0.0, hi=1.0, integer=True)
_FINITE = dict(lo=-REAL_MAX, hi=REAL_MAX)

TANK_RANGES = {
    "tank": Range(**BINARY, meaning="1 the energy tank governs the non-passive "
                                    "actions, 0 off (control.tank)"),
    "E_t0": Range(**NON_NEGATIVE, unit="J",
                  meaning="the tank's energy at t = 0 (E_t_min <= E_t0 <= E_t_max)"),
    "E_t_max": Range(**POSITIVE, unit="J", meaning="the tank's upper bound: no refill at it"),
    "E_t_min": Range(**NON_NEGATIVE, unit="J",
                     meaning="the tank's lower bound (< E_t_max); the scaling reaches 0 at "
                             "E_t_min + 10 % of the band, above it"),
    "tank_refill": Range(lo=0.0, hi=1.0,
                         meaning="the fraction of the damping's dissipated "
                                 "power that refills the tank"),
}
"""The energy tank's parameters (``control.tank``): closed-loop inputs, packed in this order."""

_INPUT = dict(lo=-INPUT_MAX, hi=INPUT_MAX)
INPUT_RANGES = {
    "q": Range(lo=-Q_MAX, hi=Q_MAX, unit="rad", meaning="joint angles"),
    "dq": Range(**_INPUT, unit="rad/s", meaning="joint rates"),
    "x_d": Range(**_INPUT, unit="m", meaning="desired hand position"),
    "dx_d": Range(**_INPUT, unit="m/s", meaning="desired hand velocity"),
    "ddx_d": Range(**_INPUT, unit="m/s^2", meaning="desired hand acceleration"),
    "F_d": Range(**_INPUT, unit="N", meaning="desired contact force"),
    "F_e": Range(**_INPUT, unit="N",
                 meaning="measured contact force (the hand on the environment)"),
}
"""The controller's state and reference inputs, each entry alike."""

TICK_RANGES = {
    "dt": Range(lo=0.0, hi=1.0, lo_open=True, unit="s", meaning="tick period"),
    "f_c": Range(lo=0.0, hi=GAIN_MAX, lo_open=True, unit="Hz",
                 meaning="force filter cutoff; also f_c < 0.5 / dt (Nyquist)"),
    "dtau_max": Range(lo=0.0, hi=GAIN_MAX, lo_open=True, unit="N m/s", meaning="torque-rate limit"),
    "k_stale": Range(lo=1.0, hi=float(K_STALE_MAX), integer=True, unit="ticks",
                     meaning="watchdog: ticks without a new force reading before a fault"),
    "v_max": Range(lo=0.0, hi=GAIN_MAX, lo_open=True, unit="m/s",
                   meaning="the hand's speed limit: a hand faster than it latches (bit 128)"),
    "v_ref_max": Range(lo=0.0, hi=GAIN_MAX, lo_open=True, unit="m/s",
                       meaning="the reference governor's speed: x_d moves at "
                               "most v_ref_max dt a tick"),
    "q_tol": Range(lo=0.0, hi=GAIN_MAX, lo_open=True, unit="rad",
                   meaning="joint sensor plausibility: the leaky sum of q's steps against dq's "
                           "beyond it latches (bit 512)"),
    "t_soft": Range(lo=0.0, hi=1000.0, unit="s",
                    meaning="soft start: F_d and K_z ramp in over t_soft after the start or a "
                            "latch (0 off; control.shaping)"),
    "F_axes_only": Range(**BINARY, meaning="1: the law's force feedback (1 - S) F_f, on the "
                                           "force-controlled axes only; 0 the paper's, F_f"),
    "K_I": Range(**NON_NEGATIVE, unit="1/s",
                 meaning="the force error's integral gain on the force axes (0 off)"),
    "F_i_max": Range(**NON_NEGATIVE, unit="N",
                     meaning="the force integral's bound on each axis (anti-windup)"),
    "K_O": Range(**NON_NEGATIVE, unit="1/s",
                 meaning="the momentum observer's gain (0 off): its residual follows an external "
                         "torque with time constant 1 / K_O"),
    "r_max": Range(lo=0.0, hi=GAIN_MAX, lo_open=True, unit="N m",
                   meaning="the observer's residual beyond it on a joint latches (bit 1024)"),
    "r_rel": Range(**NON_NEGATIVE,
                   meaning="the observer's threshold grows by r_rel times the torque the model "
                           "explains on that joint (the model's and the sensor's relative error)"),
}
"""The tick's parameters (besides the relation f_c < 0.5 / dt, checked by both sides as a
division)."""

TICK_INPUT_RANGES = {
    "F_seq": Range(lo=0.0, hi=float(SEQ_MODULUS - 1), integer=True,
                   meaning="the force reading's sequence counter, modulo 2^16"),
    "reset": Range(**BINARY,
                   meaning="the operator's reset: the latch clears on a rising edge 0 -> 1"),
}

STATE_FIELDS = ("F_f", "tau_prev", "E_t", "latch", "seq_prev", "stale_count", "started",
                "reset_prev", "x_g",
                "q_pred", "e_q", "ticks_on", "F_i", "p_hat")
"""The entries of the tick's state ``xs``, in order (F_f, x_g and F_i have 2 entries, tau_prev,
q_pred, e_q and p_hat n, the rest 1)."""
STATE_RANGES = {
    "F_f": Range(**_INPUT, unit="N", meaning="the filtered force"),
    "tau_prev": Range(lo=-GAIN_MAX, hi=GAIN_MAX, unit="N m", meaning="the last tick's torque"),
    "E_t": Range(**NON_NEGATIVE, unit="J",
                 meaning="the energy tank's energy (E_t0 at the first tick; control.tank)"),
    "latch": Range(**BINARY, meaning="1 latched"),
    "seq_prev": Range(lo=0.0, hi=float(SEQ_MODULUS - 1), integer=True, meaning="the last F_seq"),
    "stale_count": Range(lo=0.0, hi=float(SEQ_MODULUS - 1), integer=True, unit="ticks",
                         meaning="ticks without a new reading (saturates at 65535)"),
    "started": Range(**BINARY, meaning="1 after the first tick"),
    "reset_prev": Range(**BINARY, meaning="the last tick's reset (for the rising edge)"),
    "x_g": Range(**_INPUT, unit="m", meaning="the governed reference the law saw last tick"),
    # q + dt dq / 2 of valid entries (|q|, |dq| <= 1e9, dt <= 1): within 1.5e9; 2e9 is exact in
    # float32
    "q_pred": Range(lo=-2e9, hi=2e9, unit="rad",
                    meaning="the last tick's q + dt dq / 2 (plausibility)"),
    "e_q": Range(**_INPUT, unit="rad",
                 meaning="the leaky sum of q's steps against dq's "
                         "(plausibility; clipped to +-1e9)"),
    # a count (whole and >= 0 by construction; a fraction or a sign from a corrupted state only
    # shifts the ramp, whose factor stays in (0, 1]: no floor, which is a call on a Cortex-M4, and
    # one comparison, |k| <= 2^24)
    "ticks_on": Range(lo=-2.0 ** 24, hi=2.0 ** 24, unit="ticks",
                      meaning="the soft start's ticks since the start or the last latch (stops at "
                              "2^24; read as its magnitude)"),
    "F_i": Range(**_INPUT, unit="N",
                 meaning="the force integral (within +-F_i_max; 0 while latched or K_I = 0)"),
    "p_hat": Range(lo=-GAIN_MAX, hi=GAIN_MAX, unit="kg m^2/s",
                   meaning="the momentum observer's estimate of M(q) dq (clipped to +-1e9)"),
}


def ranges_table(table: dict) -> str:
    """A table of ranges as docs/safety.md prints it: a row a field (its valid values, unit and what
    it is), in the table's order; the page holds each table's generated form
    (tests/test_safety_spec.py)."""
    rows = ["| field | valid values | unit | what it is |", "| --- | --- | --- | --- |"]
    rows += [f"| `{k}` | {r.describe()} | {r.unit} | {r.meaning} |" for k, r in table.items()]
    return "\n".join(rows)
