"""A generated double source rewritten for float32 (the device build)."""

from __future__ import annotations

import re

__all__ = ["to_float32", "TRIG", "WHOLE", "share_sincos", "fuse_selects", "whole_tests"]


def to_float32(src: str, rewrite: bool = True) -> str:
    """A generated double source rewritten for ``casadi_real`` = float with no hidden double:
    literals get the ``f`` suffix (those beyond float's range become FLT_MAX or FLT_MIN), and the
    math functions their float versions (sqrtf, fabsf, floorf, tanhf: a friction arm's Coulomb
    term), but for fmin and fmax, written inline with C99's values, and sin and cos, the package's
    own (``TRIG``: the same bits on every target, where the libraries' differ in the last bit).
    ``rewrite`` (True): the three bit-exact rewrites that save the Cortex-M4F's instructions, a
    sine and a cosine of one angle computed together (``share_sincos``), an if-else's two selects
    and sum as one select (``fuse_selects``) and a test of a whole number without a call of
    floorf (``whole_tests``); False the source without them (the tests' reference, which they
    equal bit for bit)."""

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
    if rewrite:
        src = share_sincos(fuse_selects(src))  # (fuse first: it reads plain assignments)
        src = whole_tests(src)
    extra = TRIG + (WHOLE if "hic_is_whole(" in src else "")
    return src.replace("#include <math.h>\n", "#include <math.h>\n" + extra, 1)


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
static void hic_sincosf(float x, float *s, float *c) {
  float a = x < 0.0f ? -x : x, y, r, z, ps, pc;
  int ss = x < 0.0f ? -1 : 1, cs = 1, j;
  if (!(a <= 8192.0f)) { *s = sinf(x); *c = cosf(x); return; }
  if (a == 0.0f) { *s = x; *c = 1.0f; return; }  /* sin(-0) = -0 */
  j = (int)(1.27323954473516f * a);
  y = (float)j;
  if (j & 1) { j += 1; y += 1.0f; }
  j &= 7;
  if (j > 3) { ss = -ss; cs = -cs; j -= 4; }
  if (j > 1) cs = -cs;
  r = ((a - y * 0.78515625f) - y * 2.4187564849853515625e-4f) - y * 3.77489497744594108e-8f;
  z = r * r;
  pc = ((2.443315711809948e-5f * z - 1.388731625493765e-3f) * z + 4.166664568298827e-2f) * z * z;
  pc = (pc - 0.5f * z) + 1.0f;
  ps = ((-1.9515295891e-4f * z + 8.3321608736e-3f) * z - 1.6666654611e-1f) * z * r;
  ps = ps + r;
  if (j == 1 || j == 2) { *s = ss < 0 ? -pc : pc; *c = cs < 0 ? -ps : ps; }
  else { *s = ss < 0 ? -ps : ps; *c = cs < 0 ? -pc : pc; }
}
static inline float hic_sinf(float x) { float s, c; hic_sincosf(x, &s, &c); return s; }
static inline float hic_cosf(float x) { float s, c; hic_sincosf(x, &s, &c); return c; }
"""



WHOLE = """
/* hic_sym: floorf(x) == x (x a whole number) without a call of newlib's floorf: within +-2^23 x is
   whole where its truncation is (the cast to int is exact there), beyond it every float is whole,
   an infinity too (floorf(inf) == inf), and a NaN is not. */
static inline float hic_is_whole(float x) {
  int whole = (x < 8388608.0f && x > -8388608.0f) ? (float)(int)x == x : x == x;
  return whole ? 1.0f : 0.0f;
}
"""


def whole_tests(src: str) -> str:
    """The generated float32 source with CasADi's test of a whole number, ``b=floorf(a);
    b=(b==a);`` (the counters', the reset's and the flags'), as ``b=hic_is_whole(a);`` (``WHOLE``):
    the same 0 or 1 for every float, NaN, infinities and signed zeros included, without the
    library's floorf (a call on a Cortex-M4F, which has no rounding instruction)."""
    return re.sub(r"^  (a\d+)=floorf\((a\d+)\);\n  \1=\(\1==\2\);$", r"  \1=hic_is_whole(\2);",
                  src, flags=re.M)


_ASSIGN = re.compile(r"^  (a\d+)=(.*);$")
_VAR = re.compile(r"\ba\d+\b")
_TRIG_CALL = re.compile(r"^  (a\d+)=hic_(sin|cos)f\((a\d+)\);$")


def share_sincos(src: str) -> str:
    """The generated float32 source with each pair of ``hic_sinf(a)`` and ``hic_cosf(a)`` of the
    same value of ``a`` (in CasADi's straight-line code: no assignment to ``a`` between them) as one
    ``hic_sincosf`` at the first, whose result the second reads: the same bits (one implementation,
    ``TRIG``), one range reduction instead of two (about 50 of the float32 tick's instructions a
    pair on the Cortex-M4F)."""
    lines = src.split("\n")
    version, first, pairs = {}, {}, 0
    for i, line in enumerate(lines):
        m = _TRIG_CALL.match(line)
        if m:
            tgt, fn, arg = m.groups()
            key = (arg, version.get(arg))
            if key in first and first[key][1] != fn:
                j, fn0, tgt0 = first.pop(key)
                s, c = f"hic_s{pairs}", f"hic_c{pairs}"
                lines[j] = (f"  casadi_real {s}, {c}; hic_sincosf({arg}, &{s}, &{c}); "
                            f"{tgt0}={s if fn0 == 'sin' else c};")
                lines[i] = f"  {tgt}={s if fn == 'sin' else c};"
                pairs += 1
            else:
                first[key] = (i, fn, tgt)
        m = _ASSIGN.match(line)
        if m:
            version[m.group(1)] = version.get(m.group(1), 0) + 1
    return "\n".join(lines)


def _dataflow(lines: list[str]):
    """CasADi's straight-line code as data flow: (defs, uses, history). ``defs`` maps (variable,
    version) to (line, its right-hand side, the (variable, version) it reads); ``uses`` counts the
    reads of each (variable, version) on every line; ``history`` lists each variable's (line,
    version) assignments in order."""
    version, defs, uses, history = {}, {}, {}, {}
    for i, line in enumerate(lines):
        m = _ASSIGN.match(line)
        reads = _VAR.findall(m.group(2) if m else line)
        seen = [(v, version[v]) for v in reads if v in version]
        for key in seen:
            uses[key] = uses.get(key, 0) + 1
        if m:
            tgt = m.group(1)
            version[tgt] = version.get(tgt, 0) + 1
            defs[tgt, version[tgt]] = (i, m.group(2), seen)
            history.setdefault(tgt, []).append((i, version[tgt]))
    return defs, uses, history


def fuse_selects(src: str) -> str:
    """The generated float32 source with CasADi's if-else, ``p=(c?a:0); n=(!c); q=(n?b:0);
    s=(p+q);`` (two selects, a negation and a sum, each select read once), as one select of the
    sum's own terms, ``(c?(a+0.f):(0.f+b))`` in the sum's order: the same bits for every value (the
    sum with +0 kept, which turns a -0 into +0 as the sum did; a NaN c selects a, as c? did and !c
    did not), about 70 of the float32 tick's instructions fewer on the Cortex-M4F. Where c or a
    value is overwritten before one of the selects, the later select takes the other's result (its
    value where its condition, the complement, holds)."""
    lines = src.split("\n")
    defs, uses, history = _dataflow(lines)

    def visible(v, k, line):  # the value (v, k) is v's latest before ``line``
        before = [kk for i, kk in history.get(v, []) if i < line]
        return bool(before) and max(before) == k

    def select(key):  # (line, condition, value) of ``key`` = (c?a:0), else None
        d = defs.get(key)
        m = d and re.fullmatch(r"\((a\d+)\?(a\d+):0\)", d[1])
        return (d[0], *d[2]) if m and len(d[2]) == 2 else None

    def negation(of, key):  # ``key`` = (!of)
        d = defs.get(key)
        return bool(d) and re.fullmatch(r"\(!(a\d+)\)", d[1]) is not None and d[2] == [of]

    out = list(lines)
    for (s, _), (i_sum, rhs, reads) in sorted(defs.items(), key=lambda kv: kv[1][0]):
        if not re.fullmatch(r"\((a\d+)\+(a\d+)\)", rhs) or len(reads) != 2:
            continue
        (p, q), sel = reads, [select(reads[0]), select(reads[1])]
        if None in sel or uses.get(p) != 1 or uses.get(q) != 1:
            continue
        if negation(sel[0][1], sel[1][1]):
            c, first_true = sel[0][1], True  # p is the c branch
        elif negation(sel[1][1], sel[0][1]):
            c, first_true = sel[1][1], False
        else:
            continue

        def term(v, first):
            return f"({v}+0.f)" if first else f"(0.f+{v})"

        a, b = (sel[0][2], sel[1][2]) if first_true else (sel[1][2], sel[0][2])
        for tgt, (line, _, _) in zip((p, q), sel):
            if all(visible(v, k, line) for v, k in (c, a, b)):  # both selects become dead
                out[line] = (f"  {tgt[0]}=({c[0]}?{term(a[0], first_true)}:"
                             f"{term(b[0], not first_true)});")
                break
        else:  # the later select, from its own condition and the earlier one's result
            (x1, _), (x2, line2) = sorted(zip((p, q), (sel[0][0], sel[1][0])),
                                              key=lambda t: t[1])
            if not visible(*x1, line2):
                continue
            second = sel[0] if line2 == sel[0][0] else sel[1]
            tgt, own_first = x2, x2 == p
            out[line2] = (f"  {x2[0]}=({second[1][0]}?{term(second[2][0], own_first)}:"
                          f"{term(x1[0], not own_first)});")
        out[i_sum] = f"  {s}={tgt[0]};" if s != tgt[0] else ""
    return "\n".join(out)
