"""The safety layer's predicates and its fault bits, as expressions (SX).

The checks the controller's safety layer (``control.law.safety_layer_expr``) and the device tick
(``control.tick``) apply to their inputs and results: a value in its range, a result finite, a
torque scaled into its limit; and the fault bits both report, one table each (docs/safety.md
numbers the requirements). They stand apart from the law so that the tick, the metrics and the CLI
read them without it.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from hic_sym.control.ranges import REAL_MAX, in_range

__all__ = ["FAULT_INVALID_INPUT", "FAULT_TORQUE_SATURATED", "FAULT_FORCE_LIMIT",
           "FAULT_JOINT_LIMIT", "FAULT_NEAR_SINGULARITY", "FAULT_BITS", "decode_fault",
           "finite_expr", "ranges_ok_expr", "LIMIT_MARGIN", "all_ok", "scale_to_limit",
           "FAULT_STALE_SENSOR", "FAULT_RATE_LIMITED", "FAULT_OVER_SPEED",
           "FAULT_REFERENCE_GOVERNED", "FAULT_JOINT_IMPLAUSIBLE", "FAULT_UNEXPLAINED_TORQUE",
           "FAULT_TANK_OVERDRAWN", "TICK_FAULT_BITS"]

FAULT_INVALID_INPUT = 1
FAULT_TORQUE_SATURATED = 2
FAULT_FORCE_LIMIT = 4
FAULT_JOINT_LIMIT = 8
FAULT_NEAR_SINGULARITY = 16
FAULT_BITS = {
    FAULT_INVALID_INPUT: "invalid input or result (NaN, Inf, or a gain outside its range); "
                         "safe torque applied",
    FAULT_TORQUE_SATURATED: "torque scaled down to tau_max",
    FAULT_FORCE_LIMIT: "|F_e| > F_max; desired force set to 0",
    FAULT_JOINT_LIMIT: "a joint outside [q_min, q_max]",
    FAULT_NEAR_SINGULARITY: "manipulability w < w_0",
}

FAULT_STALE_SENSOR = 32
FAULT_RATE_LIMITED = 64
FAULT_OVER_SPEED = 128
FAULT_REFERENCE_GOVERNED = 256
FAULT_JOINT_IMPLAUSIBLE = 512
FAULT_UNEXPLAINED_TORQUE = 1024
FAULT_TANK_OVERDRAWN = 2048
TICK_FAULT_BITS = {
    **FAULT_BITS,
    FAULT_INVALID_INPUT: "the safe torque held: an invalid input or result (NaN, Inf, a value "
                         "outside its range), or a fault that latches (32, 128, 512, 1024, "
                         "2048), until a rising edge of reset on valid inputs",
    FAULT_STALE_SENSOR: "the force sensor's counter stalled for k_stale ticks (latched)",
    FAULT_RATE_LIMITED: "the torque's change cut by the rate limit dtau_max",
    FAULT_OVER_SPEED: "the hand faster than v_max (latched)",
    FAULT_REFERENCE_GOVERNED: "the reference projected into the reach or slowed to v_ref_max",
    FAULT_JOINT_IMPLAUSIBLE: "the joint sensor's q and dq disagree beyond q_tol (latched)",
    FAULT_UNEXPLAINED_TORQUE: "the momentum observer's residual beyond r_max: a torque neither "
                              "the model nor the force sensor explains (latched)",
    FAULT_TANK_OVERDRAWN: "the energy tank cannot pay for the torque the rate limit holds "
                          "(latched)",
}
"""The device tick's fault bits (``control.tick``): the law's (``FAULT_BITS``) and its own."""


def decode_fault(fault, bits: dict | None = None) -> list[str]:
    """The descriptions of the bits set in a fault value, from ``bits`` (bit to text; None: the
    law's ``FAULT_BITS``; the device tick's are ``control.faults.TICK_FAULT_BITS``); a bit set that
    the table does not hold is listed as such (``"bit 2048: not a bit of this table ..."``).

    Parameters
    ----------
    fault : int, float or array of one entry
        The fault output of the controller or the tick (a ``Device.tick`` output's ``fault``, of
        shape (1,), as it is): a whole number >= 0, else a ValueError naming it.
    bits : dict or None
        Bit to text."""
    try:
        v = np.asarray(fault, dtype=float).ravel()
    except (TypeError, ValueError):
        v = np.array([math.nan])
    if v.size != 1 or not (np.isfinite(v[0]) and v[0] >= 0 and v[0] == np.floor(v[0])):
        raise ValueError(f"fault must be one whole number >= 0, got {fault!r}")
    f, table = int(v[0]), FAULT_BITS if bits is None else bits
    known = [text for bit, text in table.items() if f & bit]
    # a bit the table does not hold is said, not dropped (the law's table lacks the tick's own)
    rest = f & ~sum(table)
    return known + [f"bit {1 << k}: not a bit of this table (the device tick's are "
                    f"control.faults.TICK_FAULT_BITS)" for k in range(rest.bit_length())
                    if rest >> k & 1]



def finite_expr(*values):
    """1 if every entry is finite. One sum and one comparison: a NaN or an infinity in any entry
    makes the sum non-finite (Inf - Inf is NaN); a sum that overflows only errs on the safe side.
    REAL_MAX is DBL_MAX, and FLT_MAX in the float32 source (its literals are rewritten)."""
    total = sum(ca.sum1(ca.vec(v)) for v in values)
    return ca.fabs(total) <= REAL_MAX


def ranges_ok_expr(table: dict, values: dict) -> dict:
    """For each field of ``table`` (a ``hic_sym.control.ranges`` table), 1 if every entry of
    ``values[name]`` is in its range: the same predicate ``ControllerGains`` and
    ``check_tick_params`` apply."""
    out = {}
    for name, r in table.items():
        v = values[name]
        ok = 1
        for i in range(v.numel()):
            ok = ok * in_range(r, v[i], ca.floor)
        out[name] = ok
    return out


LIMIT_MARGIN = 1 - 2.0 ** -20
"""Where the limit acts it scales to tau_max (1 - 2^-20): the rounding of the two divisions and the
product (1.5 ulp, 9e-8 relative in float32) then cannot carry a joint above tau_max (SR-2)."""


def all_ok(checks: dict):
    """1 if every check of ``ranges_ok_expr``'s result is 1: their product."""
    out = 1
    for v in checks.values():
        out = out * v
    return out


def scale_to_limit(tau, tau_max):
    """The torque scaled into the limit, direction kept: (tau / s, s), s = max(1, max_i
    ``|tau_i|`` / tau_max_i / (1 - 2^-20)) (SR-2). A division by the overshoot, not a product with
    its reciprocal: for a torque far beyond the limit the reciprocal would be a denormal in float32
    and lose the precision that keeps the result within the limit (a division's result stays normal;
    an overshoot beyond float's range gives an infinite s and zero torque). tau_max > 0 always (the
    build's default replaces an invalid one); within the limit s is 1 and tau unchanged, bit for
    bit."""
    s = ca.fmax(1, ca.mmax(ca.fabs(tau) / tau_max) * (1 / LIMIT_MARGIN))
    return tau / s, s
