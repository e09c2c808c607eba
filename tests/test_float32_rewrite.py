"""The float32 tick's instruction-saving rewrites (``codegen.float32``: a sine and a cosine of one
angle computed together, an if-else's two selects and sum as one select, floorf(x) == x inline)
change no bit: the
generated ``hic_tick_f32.c`` against the same source without them (``to_float32(...,
rewrite=False)``), both compiled on the host, over seeded inputs of every kind (in range, out of
range, NaN, infinities, signed zeros), every output compared bit for bit."""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest

from hic_sym.codegen import build as codegen
from hic_sym.codegen.compiler import FIXED_CFLAGS
from hic_sym.codegen.float32 import WHOLE, fuse_selects, share_sincos, to_float32, whole_tests
from hic_sym.codegen.runtime import CFunction

SPECIAL = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, 1e30, -1e30, 1e-40, 1.0, -1.0])


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """(the generated float32 tick, the same source without the rewrites), host builds."""
    gen = codegen.generated_dir()
    codegen.library_f32("hic_tick")  # generated and current
    tmp = tmp_path_factory.mktemp("f32")
    plain = tmp / "hic_tick_plain.c"
    plain.write_text(to_float32((gen / "hic_tick.c").read_text(), rewrite=False))
    libs = []
    for src, name in ((gen / "hic_tick_f32.c", "rewritten"), (plain, "plain")):
        so = tmp / f"{name}.so"
        subprocess.run(["cc", "-O2", *FIXED_CFLAGS, str(src), "-o", str(so), "-lm"], check=True)
        libs.append(CFunction(so, "hic_tick", real=np.float32))
    return libs


def test_the_rewrites_act_on_the_tick():
    """The checks below compare something: the generated source holds the rewrites (three shared
    sine-cosine pairs, one a joint; fused selects), the plain one none."""
    src = (codegen.generated_dir() / "hic_tick_f32.c").read_text()
    assert src.count("hic_sincosf(a") == 3 and not re.search(r"=hic_(sin|cos)f\(", src)
    assert src.count("+0.f)") >= 20
    plain = to_float32((codegen.generated_dir() / "hic_tick.c").read_text(), rewrite=False)
    assert "hic_sincosf(a" not in plain and "+0.f)" not in plain
    assert src.count("=hic_is_whole(a") == 4 and "floorf(a" not in src  # the four whole-tests
    assert "hic_is_whole" not in plain and plain.count("=floorf(a") == 4


def test_the_whole_number_test_is_floorfs_on_every_kind_of_float(tmp_path):
    """``hic_is_whole(x)`` (``WHOLE``) against the C library's floorf(x) == x, on the host: the
    special values (signed zeros, infinities, NaN, the largest float, denormals, the edges of the
    cast at +-2^23 and +-2^31) and 2^22 seeded bit patterns, compiled with the target's warnings;
    and the rewrite takes exactly CasADi's two-line pattern."""
    prog = tmp_path / "whole.c"
    prog.write_text("#include <math.h>\n#include <stdio.h>\n#include <string.h>\n"
                    "#include <stdint.h>\n" + WHOLE + r"""
static int differs(float x) { return hic_is_whole(x) != (floorf(x) == x ? 1.0f : 0.0f); }
int main(void) {
  const float special[] = {0.0f, -0.0f, INFINITY, -INFINITY, NAN, 3.40282347e+38f,
    -3.40282347e+38f, 1e-45f, -1e-45f, 1.17549435e-38f, 0.5f, -0.5f, 1.5f, -1.5f, 8388608.0f,
    -8388608.0f, 8388607.5f, -8388607.5f, 8388609.0f, 16777216.0f, 2147483648.0f,
    -2147483648.0f, 4294967296.0f, 65535.0f, 65536.0f, 1.0f, -1.0f, 0.99999994f};
  long bad = 0;
  uint32_t s = 2612u;
  for (size_t i = 0; i < sizeof special / sizeof special[0]; i++) bad += differs(special[i]);
  for (long i = 0; i < (1L << 22); i++) {
    float x;
    s = s * 1664525u + 1013904223u;
    memcpy(&x, &s, sizeof x);
    bad += differs(x);
  }
  printf("%ld\n", bad);
  return 0;
}
""")
    exe = tmp_path / "whole"
    subprocess.run(["cc", "-std=c99", "-O2", "-fno-math-errno", "-Wall", "-Wextra", "-Werror",
                    "-Wdouble-promotion", "-Wconversion", str(prog), "-o", str(exe), "-lm"],
                   check=True)
    assert subprocess.run([str(exe)], capture_output=True, text=True,
                          check=True).stdout.strip() == "0"
    src = "  a1=floorf(a0);\n  a1=(a1==a0);\n  a2=floorf(a0);\n  a3=(a2==a1);"
    assert whole_tests(src) == "  a1=hic_is_whole(a0);\n  a2=floorf(a0);\n  a3=(a2==a1);"


def test_fuse_selects_keeps_what_it_cannot_prove():
    """A select read twice, a condition that is not the other's negation, or a value overwritten
    before both selects and not the later one's is left alone; the textbook case is fused."""
    given = "  a0=1.f;\n  a2=2.f;\n  a4=3.f;\n  a5=4.f;\n"  # (the values read, assigned)
    fused = fuse_selects(given + "  a1=(a0?a2:0);\n  a3=(!a0);\n  a3=(a3?a4:0);\n  a1=(a1+a3);")
    assert fused.split("\n")[4:] == ["  a1=(a0?(a2+0.f):(0.f+a4));", "  a3=(!a0);",
                                     "  a3=(a3?a4:0);", ""]
    # the condition overwritten by its negation (CasADi's usual order): fused at the first
    reused = fuse_selects(given + "  a1=(a0?a2:0);\n  a0=(!a0);\n  a0=(a0?a4:0);\n  a1=(a1+a0);")
    assert reused.split("\n")[4:] == ["  a1=(a0?(a2+0.f):(0.f+a4));", "  a0=(!a0);",
                                      "  a0=(a0?a4:0);", ""]
    # a value written after the first select, which overwrites its own: the later one sums
    late = fuse_selects(given + "  a1=6.f;\n  a1=(a0?a1:0);\n  a3=(!a0);\n  a4=5.f;\n"
                        "  a4=(a3?a4:0);\n  a1=(a1+a4);")
    assert late.split("\n")[8:] == ["  a4=(a3?(0.f+a4):(a1+0.f));", "  a1=a4;"]
    twice = given + "  a1=(a0?a2:0);\n  a3=(!a0);\n  a3=(a3?a4:0);\n  a5=(a1*a1);\n  a1=(a1+a3);"
    assert fuse_selects(twice) == twice
    other = given + "  a1=(a0?a2:0);\n  a3=(!a5);\n  a3=(a3?a4:0);\n  a1=(a1+a3);"
    assert fuse_selects(other) == other
    src = "  a1=hic_sinf(a0);\n  a0=(a0+a1);\n  a2=hic_cosf(a0);"  # a0 changed between: no pair
    assert share_sincos(src) == src


START = {"q": np.array([1.0472, -1.0472, -1.0472]), "x_d": np.array([0.38, 0.07])}
"""Near the paper's start: the law regular, the reference within the governor's step of the hand
(where ``q`` and ``x_d`` are drawn close to it)."""
MEASURED = ("x_d", "dx_d", "ddx_d", "F_d", "F_e")


def _inputs(f: CFunction, rng, wild: float) -> dict:
    """Every input drawn around its default (``START`` for q and x_d). ``wild`` < 1: the
    references and the force reading (``MEASURED``) moved by a normal draw of sigma ``wild``, the
    rest at their defaults (the arm at rest at ``START``), so that the law runs unlatched; ``wild``
    >= 1: every entry scaled by a factor within 1 -+ ``wild`` (its sign flipped too) and moved by a
    normal draw of sigma ``wild``, about one entry in twelve a special value (NaN, an infinity, a
    signed zero, far out of range, a denormal), a third at their defaults."""
    args = {}
    for k, default in f.inputs.items():
        base = START.get(k, np.array(default, dtype=float))  # (a copy: the buffer is the library's)
        if wild < 1:
            args[k] = base + rng.normal(0, wild, base.shape) if k in MEASURED else base
            continue
        v = base * rng.uniform(1 - wild, 1 + wild, base.shape) + rng.normal(0, wild, base.shape)
        v = np.where(rng.random(base.shape) < 1 / 12, rng.choice(SPECIAL, base.shape), v)
        args[k] = np.where(rng.random(base.shape) < 1 / 3, base, v)
    return args


@pytest.mark.parametrize("wild", [0.01, 0.3, 100.0])
def test_the_rewritten_tick_equals_the_plain_one_bit_for_bit(pair, wild):
    """Runs of 100 ticks, the state carried (``xs_next`` into ``xs``, the counter advancing), every
    other input drawn each tick: close to the defaults (the law unlatched), farther, and wild (most
    ticks latched, every special value)."""
    rewritten, plain = pair
    rng = np.random.default_rng(2612)
    latched = []
    for _ in range(20):
        xs = np.zeros(plain.inputs["xs"].size)
        for k in range(100):
            args = {**_inputs(plain, rng, wild), "xs": xs, "F_seq": float(k + 1), "reset": 0.0}
            a, b = rewritten(copy=True, **args), plain(copy=True, **args)
            for name in b:
                x, y = np.asarray(a[name], np.float32), np.asarray(b[name], np.float32)
                assert np.array_equal(x.view(np.uint32), y.view(np.uint32)), (name, k, args)
            xs = np.asarray(b["xs_next"], dtype=float)
            latched.append(bool(b["latched"][0]))
    # the comparison covers the law's own path (unlatched ticks) where the draws are close
    assert wild > 1 or np.mean(latched) < 0.5, np.mean(latched)
