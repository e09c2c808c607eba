"""A generated double source rewritten for float32 (the device build)."""

from __future__ import annotations

__all__ = ["to_float32"]

def to_float32(src: str) -> str:
    """A generated double source rewritten for ``casadi_real`` = float with no hidden double:
    literals get the ``f`` suffix (those beyond float's range become FLT_MAX or FLT_MIN), and the
    math functions their float versions (sinf, cosf, sqrtf, fabsf, floorf, tanhf: a friction arm's
    Coulomb term), but for fmin and fmax, written inline with C99's values."""
    import re

    flt_max, flt_min = 3.4028234663852886e38, 1.1754943508222875e-38

    def lit(m):
        v = float(m.group(0))
        if abs(v) > flt_max:
            return "3.40282347e+38f"
        if 0 < abs(v) < flt_min:
            return "1.17549435e-38f"
        return m.group(0) + "f"

    src = src.replace("#define casadi_real double", "#define casadi_real float")
    src = re.sub(r"(?<![\w.])(\d+\.\d*(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)(?![\w.])", lit, src)
    # casadi_fmax / casadi_fmin: C99's fmaxf / fminf written inline (the library's, newlib's, tests
    # NaN through __fpclassifyf: a call and two classifications for each of the tick's ~34 uses); the
    # same values: a NaN argument gives the other, two NaN a NaN, else the larger (smaller), y on a tie
    for fn, op in (("fmax", ">"), ("fmin", "<")):
        src = src.replace(f"  return {fn}(x, y);", f"  return x != x ? y : (y != y ? x : (x {op} y ? x : y));")
    for fn in ("sin", "cos", "sqrt", "fabs", "fmin", "fmax", "floor", "tan", "tanh", "exp", "log", "pow", "atan2"):
        src = re.sub(rf"(?<![\w]){fn}\(", f"{fn}f(", src)
    return src

