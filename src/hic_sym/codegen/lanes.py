"""Many runs a core at once: a generated unit rewritten so that each ``casadi_real`` is a vector of
W doubles, a lane a run (struct of arrays), so that the compiler emits the machine's SIMD (AVX-512,
AVX2, NEON) for every operation of the closed loop, W runs in one call.

The rewrite (``lanes_source``) keeps CasADi's code as it is and changes the type: the arithmetic is
GCC's (and clang's) vector extension, lane by lane the same IEEE operations in the same order
(``-ffp-contract=off``: no fused multiply-add, as the scalar libraries); a comparison gives 0 or 1
per lane and a select chooses per lane without a branch (``VS``); fmin, fmax and fabs are lane
operations with C99's NaN rules. A run that diverges only fills its own lane with NaN: no lane reads
another. sin and cos are glibc's vector routines (libmvec, ``_ZGV*v_sin``: within 4 ulp of libm,
glibc's manual; measured in tests/test_lanes.py) where the machine and C library have them, else
libm's lane by lane (the same bits as the scalar path); sqrt and log are libm's lane by lane, which
the compiler vectorises (sqrt) or calls.

The libraries are built here, for this machine: ``-O3 -march=native`` and the width from the
instruction set the compiler reports for it (8 lanes with AVX-512, 4 with AVX, 2 otherwise), the
instruction set's macros hashed into the flags (``LaneTarget.isa``), so that a library compiled on
another machine is recompiled, not run (``$HIC_SYM_CFLAGS`` still sets the optimisation). The
committed ``generated/`` sources are not rewritten: they stay portable.
"""

from __future__ import annotations

import ctypes
import functools
import json
import re
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hic_sym.codegen.compiler import (
    FIXED_CFLAGS,
    atomic_write,
    compile_unit,
    compiler,
    sha256_hex,
    user_cflags,
)
from hic_sym.errors import BuildError

__all__ = ["LaneTarget", "lane_target", "lanes_source", "lane_cflags", "lanes_library",
           "LaneFunction", "REWRITE_VERSION", "HEADER"]

REWRITE_VERSION = 2
"""The rewrite's version, part of a lane source's stamp (a new rewrite regenerates the sources)."""

# the vector type, its lane operations and math functions, put before the rewritten source
HEADER = r"""
/* hic_sym: casadi_real is a vector of HIC_LANES doubles, a lane a run (codegen.lanes) */
typedef double hic_vd __attribute__((vector_size(8 * HIC_LANES)));
typedef long long hic_vl __attribute__((vector_size(8 * HIC_LANES)));
#define casadi_real hic_vd
static inline hic_vd VB(double x) { return (hic_vd){0} + x; }
static inline hic_vd VC(hic_vl m) { return __builtin_convertvector(-m, hic_vd); }
static inline hic_vd VS(hic_vd c, hic_vd x, hic_vd y) {
  hic_vl m = c != 0.;
  return (hic_vd)((m & (hic_vl)x) | (~m & (hic_vl)y));
}
static inline hic_vd V_fabs(hic_vd x) {
  return (hic_vd)((hic_vl)x & ~((hic_vl){0} + (long long)(1ULL << 63)));
}
static inline hic_vd V_fmax(hic_vd x, hic_vd y) { return VS(VC((x > y) | (y != y)), x, y); }
static inline hic_vd V_fmin(hic_vd x, hic_vd y) { return VS(VC((x < y) | (y != y)), x, y); }
#define HIC_LANEWISE(f) static inline hic_vd V_##f(hic_vd x) { hic_vd r; int l; \
  for (l = 0; l < HIC_LANES; ++l) r[l] = f(x[l]); return r; }
#if defined(HIC_LIBMVEC) && HIC_LANES == 8
#include <immintrin.h>
__m512d _ZGVeN8v_sin(__m512d);
__m512d _ZGVeN8v_cos(__m512d);
static inline hic_vd V_sin(hic_vd x) { return (hic_vd)_ZGVeN8v_sin((__m512d)x); }
static inline hic_vd V_cos(hic_vd x) { return (hic_vd)_ZGVeN8v_cos((__m512d)x); }
#elif defined(HIC_LIBMVEC) && HIC_LANES == 4
#include <immintrin.h>
__m256d _ZGVdN4v_sin(__m256d);
__m256d _ZGVdN4v_cos(__m256d);
static inline hic_vd V_sin(hic_vd x) { return (hic_vd)_ZGVdN4v_sin((__m256d)x); }
static inline hic_vd V_cos(hic_vd x) { return (hic_vd)_ZGVdN4v_cos((__m256d)x); }
#else
HIC_LANEWISE(sin)
HIC_LANEWISE(cos)
#endif
HIC_LANEWISE(sqrt)
HIC_LANEWISE(floor)
static inline hic_vd V_fmod(hic_vd x, hic_vd y) { hic_vd r; int l;
  for (l = 0; l < HIC_LANES; ++l) r[l] = fmod(x[l], y[l]); return r; }
HIC_LANEWISE(log)
HIC_LANEWISE(exp)
HIC_LANEWISE(tanh)
"""

# what the rewrite must leave no trace of (a construct it does not know: the compile would fail or,
# worse, a scalar branch on a vector)
_UNHANDLED = re.compile(r"\b(?:ceil|atan2|asin|acos|atan|pow|erf)\(|\bif \(a\d+\)")


def lanes_source(src: str) -> str:
    """The generated double source ``src`` with casadi_real a vector of HIC_LANES doubles (the
    module's docstring): constants broadcast, comparisons and negations 0/1 a lane, selects a lane
    at a time, the math functions the lane versions. Raises BuildError where the source uses a
    function the rewrite does not know."""
    bad = _UNHANDLED.search(src)
    if bad:
        raise BuildError(f"lanes: the source uses {bad.group(0)!r}, which the rewrite lacks")
    if "#include <math.h>" not in src:
        raise BuildError("lanes: the source does not include math.h")
    src = re.sub(r"static const casadi_real casadi_zeros\[(\d+)\] = \n  \{0\.\};",
                 r"static const casadi_real casadi_zeros[\1];", src)
    for f in ("fmax", "fmin"):
        src = src.replace(f"return {f}(x, y);", f"return V_{f}(x, y);")
    src = src.replace("return fabs(x);", "return V_fabs(x);")
    src = src.replace("*y++ = 0.;", "*y++ = VB(0.);").replace("*x++ = 0;", "*x++ = VB(0.);")
    src = re.sub(r"\b(sin|cos|sqrt|floor|fmod|log|exp|tanh)\(", r"V_\1(", src)
    src = re.sub(r"\((\w+)(<=|<|==|!=)(\w+)\)", r"VC(\1\2\3)", src)
    src = re.sub(r"\(!(\w+)\)", r"VC(\1==0.)", src)
    src = re.sub(r"\((\w+)\?(\w+):0\)", r"VS(\1,\2,VB(0.))", src)
    src = re.sub(r"\((\w+)\?(\w+):(\w+)\)", r"VS(\1,\2,\3)", src)
    src = re.sub(r"\? (arg\[\d+\]\[\d+\]) : 0;", r"? \1 : VB(0.);", src)
    src = re.sub(r"^(\s*(?:a|w)\d+\s*=\s*)(-?(?:[0-9][0-9.eE+\-]*|casadi_inf|casadi_nan))\s*;",
                 r"\1VB(\2);", src, flags=re.M)
    for m in list(re.finditer(r"_default_in\(casadi_int i\) \{", src))[::-1]:
        end = src.index("\n}\n", m.end())
        body = re.sub(r"(return )([^;]+);", r"\1VB(\2);", src[m.end():end])
        src = src[:m.end()] + body + src[end:]
    return src.replace("#include <math.h>", "#include <math.h>\n" + HEADER, 1)  # (after: as is)


@dataclass(frozen=True)
class LaneTarget:
    """The machine the lane libraries are built for.

    Attributes
    ----------
    width
        lanes (runs) a call: 8 with AVX-512, 4 with AVX, 2 otherwise.
    isa
        a digest of the instruction-set macros the compiler defines for ``-march=native`` (12 hex
        digits): part of the flags, so that another machine's library is recompiled.
    features
        the instruction-set extensions found (AVX512F, AVX2, FMA, NEON, ...).
    """

    width: int
    isa: str
    features: tuple[str, ...]


@functools.cache
def lane_target() -> LaneTarget:
    """This machine's ``LaneTarget``, from ``$CC -march=native -dM -E`` (a BuildError where the
    compiler cannot say)."""
    try:
        proc = subprocess.run([compiler(), "-march=native", "-dM", "-E", "-"], input="",
                              capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise BuildError(f"lanes: cannot ask the compiler for this machine's ISA: {exc}") from exc
    if proc.returncode != 0:
        raise BuildError(f"lanes: {compiler()} -march=native -dM -E failed: {proc.stderr.strip()}")
    macros = sorted(m for m in re.findall(r"#define (__\w+__) 1", proc.stdout)
                    if re.match(r"__(AVX|SSE|FMA|F16C|BMI|ARM_NEON|ARM_FEATURE|aarch64|x86_64)",
                                m))
    feats = tuple(m.strip("_") for m in macros)
    width = 8 if "AVX512F" in feats else 4 if "AVX" in feats else 2
    return LaneTarget(width, sha256_hex("\n".join(macros).encode())[:12], feats)


def lane_cflags(target: LaneTarget, vector_libm: bool) -> list[str]:
    """The flags of a lane library: ``$HIC_SYM_CFLAGS``, ``-march=native``, the width, the ISA's
    digest and (``vector_libm``) libmvec's sin and cos, then the fixed ones."""
    return [*user_cflags(), "-march=native", "-fno-math-errno", f"-DHIC_LANES={target.width}",
            f"-DHIC_ISA_{target.isa}", *(["-DHIC_LIBMVEC"] if vector_libm else []),
            *FIXED_CFLAGS]


def lanes_library(out_dir: Path, unit: str) -> Path:
    """The lane library of ``<unit>.c`` in ``out_dir`` (a current scalar source: the caller's, e.g.
    ``codegen.extra_library``'s folder): ``<unit>_lanes.c`` written from it if missing or stale
    (its stamp: the scalar source's SHA-256, REWRITE_VERSION and this module's own hash),
    compiled into ``lib/<unit>_lanes.so`` if missing or stale (its flags, the ISA's digest among
    them), with libmvec where it links, else libm lane by lane."""
    out_dir = Path(out_dir)
    scalar = (out_dir / f"{unit}.c").read_bytes()
    rewrite = sha256_hex(Path(__file__).read_bytes())[:12]  # this module: the rewrite itself
    stamp = f"/* hic_sym lanes v{REWRITE_VERSION} {rewrite} of {unit}.c {sha256_hex(scalar)} */\n"
    c_path, so_path = out_dir / f"{unit}_lanes.c", out_dir / "lib" / f"{unit}_lanes.so"
    if not c_path.is_file() or not c_path.read_text().startswith(stamp):
        atomic_write(c_path, (stamp + lanes_source(scalar.decode())).encode())
    target = lane_target()
    src_sha = sha256_hex(c_path.read_bytes())
    built = so_path.with_suffix(".json")
    if built.is_file():
        done = json.loads(built.read_text())
        if done.get("source_sha256") == src_sha and done.get("cflags") in (
                lane_cflags(target, True), lane_cflags(target, False)):
            return so_path
    try:
        compile_unit(c_path, so_path, lane_cflags(target, True), libs=["-lmvec"])
    except BuildError:  # no libmvec (another C library or machine): libm lane by lane
        compile_unit(c_path, so_path, lane_cflags(target, False))
    return so_path


def _aligned(count: int) -> np.ndarray:
    """``count`` doubles at a 64-byte boundary (a vector of 8 doubles' alignment): a memory
    alignment, not a packed state's offset."""
    raw = np.zeros(count + 8)
    skip = (-raw.ctypes.data % 64) // 8
    return raw[skip:skip + count]


class LaneFunction:
    """Call ``name`` of a lane library: W runs a call, each input and output an array of W rows
    (one a run). Not thread-safe: one instance a thread."""

    def __init__(self, so_path: str | Path, name: str, sizes_in: dict, sizes_out: dict,
                 width: int):
        """``sizes_in``, ``sizes_out``: the entries of each input and output, in order (the
        scalar Function's); ``width``: the library's lanes."""
        self.so_path, self.name, self.width = str(so_path), name, int(width)
        lib = ctypes.CDLL(self.so_path)
        self._lib = lib
        f = getattr(lib, name)
        f.restype, f.argtypes = ctypes.c_int, [ctypes.c_void_p] * 4 + [ctypes.c_int]
        self._f = f
        work = getattr(lib, f"{name}_work")
        sz = [ctypes.c_longlong() for _ in range(4)]
        work(*[ctypes.byref(s) for s in sz])
        n_arg, n_res, n_iw, n_w = (s.value for s in sz)
        W = self.width
        self.sizes_in, self.sizes_out = dict(sizes_in), dict(sizes_out)
        self._in = {k: _aligned(max(n, 1) * W) for k, n in self.sizes_in.items()}
        self._out = {k: _aligned(max(n, 1) * W) for k, n in self.sizes_out.items()}
        self._arg = (ctypes.c_void_p * max(n_arg, len(self._in)))(
            *[b.ctypes.data for b in self._in.values()])
        self._res = (ctypes.c_void_p * max(n_res, len(self._out)))(
            *[b.ctypes.data for b in self._out.values()])
        self._iw = np.zeros(max(n_iw, 1), dtype=np.int64)
        self._w = _aligned(max(n_w, 1) * W)

    def __call__(self, **inputs) -> dict[str, np.ndarray]:
        """Each input an array of shape (W, entries) (a row a run: the scalar Function's input
        flattened as ``CFunction`` takes it); returns each output as (W, entries), copied."""
        W = self.width
        for k, buf in self._in.items():
            v = np.asarray(inputs[k], dtype=float).reshape(W, -1)
            if v.shape[1] != self.sizes_in[k]:
                raise ValueError(f"{k}: {v.shape[1]} entries a run, expected {self.sizes_in[k]}")
            buf[:] = v.T.ravel()  # element-major: the W lanes of an entry side by side
        if self._f(self._arg, self._res, self._iw.ctypes.data, self._w.ctypes.data, 0):
            raise RuntimeError(f"{self.name} failed")
        return {k: b.reshape(-1, W).T.copy() for k, b in self._out.items()}
