"""A generated double source rewritten for float32 (the device build)."""

from __future__ import annotations

__all__ = ["to_float32", "TRIG"]

def to_float32(src: str) -> str:
    """A generated double source rewritten for ``casadi_real`` = float with no hidden double:
    literals get the ``f`` suffix (those beyond float's range become FLT_MAX or FLT_MIN), and the
    math functions their float versions (sqrtf, fabsf, floorf, tanhf: a friction arm's Coulomb
    term), but for fmin and fmax, written inline with C99's values, and sin and cos, the package's
    own (``TRIG``: the same bits on every target, where the libraries' differ in the last bit)."""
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
    # NaN through __fpclassifyf: a call and two classifications for each of the tick's ~60 uses);
    # the same values: a NaN argument gives the other, two NaN a NaN (x), else the larger
    # (smaller), y on a tie; one comparison where x wins, two otherwise (isgreater is false for a
    # NaN x, and then y != y tells whether y is the NaN); both quiet comparisons (isgreater and
    # isless, C99's, raise no invalid-operation flag on a quiet NaN, as an ordered > would: an FPU
    # whose invalid-operation interrupt is enabled is not woken by a NaN input)
    for fn, op in (("fmax", "isgreater"), ("fmin", "isless")):
        src = src.replace(f"  return {fn}(x, y);", f"  return ({op}(x, y) || y != y) ? x : y;")
    for fn in ("sin", "cos", "sqrt", "fabs", "fmin", "fmax", "floor", "tan", "tanh", "exp", "log",
               "pow", "atan2"):
        src = re.sub(rf"(?<![\w]){fn}\(", f"{fn}f(", src)
    # sinf and cosf: the package's own (TRIG), so that every target computes the same bits
    for fn in ("sin", "cos"):
        src = re.sub(rf"(?<![\w]){fn}f\(", f"hic_{fn}f(", src)
    return src.replace("#include <math.h>\n", "#include <math.h>\n" + TRIG, 1)


# Inserted after <math.h>. Float only (-Wdouble-promotion, -Wconversion clean); the library's sinf
# and cosf beyond |x| = 8192, where the three-part reduction loses its exactness, and for NaN and
# inf.
TRIG = """
/* hic_sym: sin and cos of the float32 tick, written here so that every target computes the same
   bits (glibc's and newlib's sinf and cosf differ in the last bit). The reduction by pi/4 in three
   parts (Cody and Waite) and the minimax polynomials on [-pi/4, pi/4] of Cephes' sinf and cosf
   (S. L. Moshier's Cephes Math Library, as SciPy distributes it, BSD-3-Clause): within 1.5 ulp of
   sin and cos for |x| <= 10 (the tick's angles, and sums of three), within 8e-8 of them for |x| <=
   8192 (tests/test_codegen.py); for |x| > 8192, NaN and inf, the C library's. */
static float hic_trig(float x, int cosine) {
  float a = x < 0.0f ? -x : x, y, r, z, p;
  int sign = (!cosine && x < 0.0f) ? -1 : 1, j;
  if (!(a <= 8192.0f)) return cosine ? cosf(x) : sinf(x);
  if (a == 0.0f) return cosine ? 1.0f : x;  /* sin(-0) = -0 */
  j = (int)(1.27323954473516f * a);
  y = (float)j;
  if (j & 1) { j += 1; y += 1.0f; }
  j &= 7;
  if (j > 3) { sign = -sign; j -= 4; }
  if (cosine && j > 1) sign = -sign;
  r = ((a - y * 0.78515625f) - y * 2.4187564849853515625e-4f) - y * 3.77489497744594108e-8f;
  z = r * r;
  if ((j == 1 || j == 2) != (cosine != 0)) {
    p = ((2.443315711809948e-5f * z - 1.388731625493765e-3f) * z + 4.166664568298827e-2f) * z * z;
    p = (p - 0.5f * z) + 1.0f;
  } else {
    p = ((-1.9515295891e-4f * z + 8.3321608736e-3f) * z - 1.6666654611e-1f) * z * r;
    p = p + r;
  }
  return sign < 0 ? -p : p;
}
static float hic_sinf(float x) { return hic_trig(x, 0); }
static float hic_cosf(float x) { return hic_trig(x, 1); }
"""

