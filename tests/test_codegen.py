"""Generated C: compiled against interpreted, strict compilation, committed sources current,
and the loader's handling of stale, tampered or uncompilable code."""

import json
import re
import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import hic_sym
from hic_sym.codegen import build as codegen
from hic_sym.control.law import build_controller

REPO = Path(__file__).resolve().parents[1]


def _controller_args(rng):
    return {
        "q": rng.uniform(-1.5, 1.5, 3), "dq": rng.uniform(-2, 2, 3),
        "x_d": rng.uniform(0.1, 0.5, 2), "dx_d": rng.uniform(-1, 1, 2),
        "ddx_d": rng.uniform(-1, 1, 2),
        "F_d": rng.uniform(-40, 40, 2), "F_e": rng.uniform(-40, 40, 2),
        "S": rng.integers(0, 2, 2).astype(float), "W_v": rng.uniform(1e-3, 20, 3),
        "jla": float(rng.integers(0, 2)),
    }


def test_compiled_controller_matches_interpreted():
    compiled = hic_sym.controller("compiled")
    interpreted = hic_sym.controller("interpreted")
    assert compiled.class_name() == "External"
    assert (compiled.name_in() == interpreted.name_in()
            and compiled.name_out() == interpreted.name_out())
    rng = np.random.default_rng(21)
    for _ in range(50):
        args = _controller_args(rng)
        a, b = compiled.call(args), interpreted.call(args)
        for k in interpreted.name_out():
            # same operations in the same order, compiled without fast-math: they agree to rounding.
            # Outputs reach ~1e3 (tau at large errors), so 1e-12 is relative, with a 1e-12 floor.
            np.testing.assert_allclose(np.array(a[k]), np.array(b[k]), rtol=1e-12, atol=1e-12,
                                       err_msg=k)


def test_compiled_defaults_are_the_papers():
    f = hic_sym.controller("compiled")
    names = f.name_in()
    defaults = {names[i]: f.default_in(i) for i in range(f.n_in())}
    assert defaults["M_d"] == 5 and defaults["B_d"] == 200 and defaults["K_d"] == 3000
    assert defaults["W_e"] == 10 and defaults["W_c"] == 100 and defaults["W_v"] == 20
    # a call naming only the state and the references works, and equals the explicit call
    q, dq, x_d = [1.0, -1.0, -1.0], [0.1, 0.2, -0.3], [0.4, 0.15]
    short = f(q=q, dq=dq, x_d=x_d)["tau"]
    full = f(q=q, dq=dq, x_d=x_d, S=[1, 1], M_d=5, B_d=200, K_d=3000, W_e=10, W_c=100, W_v=20,
             M_z=5, B_z=200, K_z=3000, jla=1)["tau"]
    np.testing.assert_array_equal(np.array(short), np.array(full))


@pytest.mark.parametrize("name", ["hic", "ic"])
def test_compiled_horizon_matches_interpreted(name):
    a = hic_sym.simulate(name, backend="compiled")
    b = hic_sym.simulate(name, backend="interpreted")
    assert a.backend == "compiled" and b.backend == "interpreted"
    for k in ("q", "dq", "x", "F_e", "tau"):
        # 4000 steps of the same arithmetic; the run is well damped, so rounding does not grow
        # beyond ~1e-13 (relative). 1e-12 as the issue asks.
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=1e-12, atol=1e-12, err_msg=k)


def test_generated_c_compiles_strictly(tmp_path):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.fail("no C compiler on this machine; the generated code cannot be checked")
    for unit in codegen.UNITS:
        src = REPO / "generated" / f"{unit}.c"
        cmd = [cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-fPIC", "-shared",
               str(src),
               "-o", str(tmp_path / f"{unit}.so"), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr


def test_a_cpp_program_links_the_c_sources(tmp_path):
    """The headers declare every function (the hash getter included) as C for a C++ caller: a C++
    program calls the controller's and the hash getter, compiled by gcc as C and linked by g++."""
    cxx = shutil.which("g++") or shutil.which("c++")
    cc = shutil.which("cc") or shutil.which("gcc")
    if cxx is None or cc is None:
        pytest.skip("no C++ compiler on this machine")
    gen = REPO / "generated"
    obj = tmp_path / "hic_controller.o"
    proc = subprocess.run([cc, "-std=c99", "-c", str(gen / "hic_controller.c"), "-o", str(obj)],
                          capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stderr
    main = tmp_path / "main.cpp"
    main.write_text(
        '#include "hic_controller.h"\n#include <cstdio>\nint main() { std::printf("%s %d\\n", '
        "hic_controller_source_hash(), (int) hic_controller_n_in()); return 0; }\n")
    exe = tmp_path / "main"
    proc = subprocess.run([cxx, f"-I{gen}", str(main), str(obj), "-o", str(exe), "-lm"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    out = subprocess.run([str(exe)], capture_output=True, text=True).stdout.split()
    manifest = json.loads((gen / "manifest.json").read_text())
    assert out == [manifest["source_hash"], str(build_controller().n_in())]


def test_committed_sources_are_current(tmp_path):
    codegen.generate(codegen.BuildConfig(), tmp_path)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    committed = json.loads((REPO / "generated" / "manifest.json").read_text())
    assert committed == manifest, "generated/ is stale: run `python build.py` and commit generated/"
    for unit in codegen.UNITS:
        for ext in (".c", ".h"):
            fresh = (tmp_path / f"{unit}{ext}").read_bytes()
            assert fresh == (
                REPO / "generated" / f"{unit}{ext}").read_bytes(), f"{unit}{ext} is stale"


def test_symbols_carry_prefix():
    src = (REPO / "generated" / "hic_controller.c").read_text()
    assert "CASADI_SYMBOL_EXPORT int hic_controller(" in src
    assert "#define casadi_f0 CASADI_PREFIX(f0)" in src and "hic_controller__ ## ID" in src
    header = (REPO / "generated" / "hic_controller.h").read_text()
    assert "hic_controller_source_hash" in header


def test_code_does_not_grow_with_horizon(tmp_path):
    short = codegen.generate(codegen.BuildConfig(N=10), tmp_path / "a")
    long = codegen.generate(codegen.BuildConfig(N=40000), tmp_path / "b")
    la, lb = short["units"]["hic_closed_loop"]["lines"], long["units"]["hic_closed_loop"]["lines"]
    # mapaccum may split N into a few nested loops (its factorisation of N), never N copies
    assert lb < 2 * la


@pytest.fixture
def scratch_generated(tmp_path, monkeypatch):
    """A private copy of generated/ (sources and built libraries) that the loader uses."""
    dst = tmp_path / "generated"
    shutil.copytree(REPO / "generated", dst, ignore=shutil.ignore_patterns("cache"))
    monkeypatch.setenv("HIC_SYM_GENERATED", str(dst))
    return dst


def test_stale_manifest_is_regenerated_with_a_warning(scratch_generated):
    m = json.loads((scratch_generated / "manifest.json").read_text())
    m["source_hash"] = "0" * 64
    (scratch_generated / "manifest.json").write_text(json.dumps(m))
    with pytest.warns(codegen.StaleBuildWarning, match="stale"):
        f = codegen.load("hic_controller")
    ref = build_controller()
    args = {"q": [1.0, -1.0, -1.0], "dq": [0.0, 0.1, 0.0], "x_d": [0.42, 0.13]}
    np.testing.assert_allclose(np.array(f.call(args)["tau"]), np.array(ref.call(args)["tau"]),
                               rtol=1e-12)
    assert json.loads((scratch_generated / "manifest.json").read_text())["source_hash"] != "0" * 64


def test_edited_source_is_rebuilt_with_a_warning(scratch_generated):
    c = scratch_generated / "hic_controller.c"
    c.write_text(c.read_text() + "\n/* edited */\n")
    with pytest.warns(codegen.StaleBuildWarning, match="differs from the manifest"):
        codegen.load("hic_controller")


def test_library_with_wrong_embedded_hash_is_refused(scratch_generated):
    """A library whose stamp matches its source but which was compiled from other sources (here the
    same controller with another hash embedded) is refused: the loader reads the hash from the
    library itself."""
    codegen.build()
    lib = scratch_generated / "lib"
    src = (scratch_generated / "hic_controller.c").read_text()
    digest = json.loads((scratch_generated / "manifest.json").read_text())["source_hash"]
    other = "f" * 64
    assert src.count(digest) == 1
    forged = scratch_generated / "forged.c"
    forged.write_text(src.replace(digest, other))
    codegen.compile_unit(forged, lib / "forged.so")
    # the stamp still names the real source
    shutil.copy(lib / "forged.so", lib / "hic_controller.so")
    with pytest.raises(codegen.BuildError,
                       match=f"embeds hash {other[:12]}, expected {digest[:12]}"):
        codegen.load("hic_controller")


def test_library_without_the_hash_symbol_is_refused(scratch_generated):
    codegen.build()
    # replace the library by one built from the model unit: it embeds the same hash under another
    # name, so the controller's hash function is missing and the loader must refuse it
    lib = scratch_generated / "lib"
    shutil.copy(lib / "hic_model.so", lib / "hic_controller.so")
    with pytest.raises(codegen.BuildError, match="refusing"):
        codegen.load("hic_controller")


def test_no_compiler_falls_back_to_interpreted(scratch_generated, monkeypatch):
    shutil.rmtree(scratch_generated / "lib")
    monkeypatch.setenv("CC", "/nonexistent/cc")
    hic_sym.sim.library.clear_compiled()
    try:
        with pytest.warns(codegen.FallbackWarning, match="no C compiler"):
            f = hic_sym.controller("compiled")
        assert f.class_name() != "External"
    finally:
        hic_sym.sim.library.clear_compiled()


def test_cflags_override(monkeypatch):
    monkeypatch.setenv("HIC_SYM_CFLAGS", "-O1 -g")
    assert codegen.cflags() == ["-O1", "-g", "-std=c99", "-ffp-contract=off", "-fPIC", "-shared",
                                "-fvisibility=hidden",
                                "-DGCC_HASCLASSVISIBILITY"]


def test_interpreted_horizon_is_one_function():
    f = hic_sym.horizon_function(4000, backend="interpreted")
    assert isinstance(f, ca.Function) and f.size_out("s") == (6, 4001)


def test_changed_flags_recompile_with_a_warning(scratch_generated, monkeypatch):
    codegen.build()
    monkeypatch.setenv("HIC_SYM_CFLAGS", "-O1")
    with pytest.warns(codegen.StaleBuildWarning, match="compiled with flags"):
        codegen.load("hic_controller")
    stamp = json.loads((scratch_generated / "lib" / "hic_controller.json").read_text())
    assert stamp["cflags"][0] == "-O1"


def test_libraries_export_only_the_hic_api_and_keep_ieee_semantics():
    """The fixed flags hide CasADi's internal helpers (the PIC penalty, see codegen's docstring) and
    export the hic_* API; no flag relaxes IEEE semantics, which the NaN/Inf guards rely on (the
    safety tests exercise those guards on these same libraries)."""
    import shutil
    import subprocess

    flags = codegen.cflags()
    assert "-fvisibility=hidden" in flags and "-DGCC_HASCLASSVISIBILITY" in flags
    for bad in ("-ffast-math", "-ffinite-math-only", "-Ofast", "-fno-signed-zeros"):
        assert bad not in flags, bad
    if shutil.which("nm") is None:
        pytest.skip("no nm on this machine")
    for unit in codegen.UNITS:
        so = codegen.library(codegen.unit_function_names(unit)[0])
        names = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True,
                               text=True,
                               check=True).stdout.split()[2::3]
        assert names, unit
        assert all(n.startswith(("hic_", unit)) for n in names), (unit,
                [n for n in names if not n.startswith("hic_")])
        for helper in ("sq", "fmin", "fmax", "fabs"):
            assert f"{unit}_{helper}" not in names and f"{unit}__{helper}" not in names, (unit,
                    helper)


def _float32_tick_math(tmp_path):
    """The float32 tick's own sin, cos, fmin and fmax (``codegen.float32``), built on the host from
    the generated source, as a numpy function of float32 arrays."""
    import ctypes

    harness = tmp_path / "math.c"
    harness.write_text('#include "hic_tick_f32.c"\n'
                       "void math_eval(const float* x, const float* y, float* out, int n) { int "
                       "i;\n"
                       "  for (i = 0; i < n; ++i) { out[4 * i] = hic_sinf(x[i]); out[4 * i + 1] = "
                       "hic_cosf(x[i]);\n"
                       "    out[4 * i + 2] = hic_tick__fmin(x[i], y[i]); out[4 * i + 3] = "
                       "hic_tick__fmax(x[i], y[i]); } }\n")
    lib = tmp_path / "math.so"
    subprocess.run(["cc", "-std=c99", "-O2", "-fPIC", "-shared", f"-I{codegen.generated_dir()}",
                    str(harness), "-o",
                    str(lib), "-lm"], check=True)
    fn = ctypes.CDLL(str(lib)).math_eval
    ptr = ctypes.POINTER(ctypes.c_float)

    def run(x, y=None):
        x = np.ascontiguousarray(x, dtype=np.float32)
        y = np.ascontiguousarray(np.zeros_like(x) if y is None else y, dtype=np.float32)
        out = np.empty((x.size, 4), dtype=np.float32)
        fn(x.ctypes.data_as(ptr), y.ctypes.data_as(ptr), out.ctypes.data_as(ptr),
           ctypes.c_int(x.size))
        return out.T

    return run


def test_float32_tick_sin_cos_fmin_fmax(tmp_path):
    """The float32 tick's own sin and cos (``codegen.float32.TRIG``: the same bits on every
    target) against double: within 1.5 ulp for |x| <= 10 (the tick's angles and sums of three of
    them; Cephes' kernels measure 1.48), within 8e-8 absolute to |x| = 8192 (the reduction's
    error grows with |x| in ulps near the zeros, not in absolute terms); the sign of a zero kept,
    NaN for NaN and inf. Its fmin and fmax are C99's: a NaN argument gives the other, else the
    smaller (larger)."""
    run = _float32_tick_math(tmp_path)
    x = np.linspace(-10, 10, 400_001, dtype=np.float32)
    s, c, _, _ = run(x)
    for got, ref in ((s, np.sin(x.astype(float))), (c, np.cos(x.astype(float)))):
        ulps = np.abs(got - ref) / np.spacing(np.abs(ref.astype(np.float32))).astype(float)
        assert ulps.max() <= 1.5, ulps.max()
    x = np.random.default_rng(23).uniform(-8192, 8192, 200_000).astype(np.float32)
    s, c, _, _ = run(x)
    assert (np.abs(s - np.sin(x.astype(float))).max() <= 8e-8
            and np.abs(c - np.cos(x.astype(float))).max() <= 8e-8)
    s, c, _, _ = run(np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 1e30]))
    assert (s[0] == 0 and not np.signbit(s[0]) and s[1] == 0 and np.signbit(s[1])
            and c[0] == c[1] == 1)
    assert np.all(np.isnan(s[2:5])) and np.all(np.isnan(c[2:5]))
    assert abs(s[5] - np.sin(float(np.float32(1e30)))) < 1e-6  # beyond 8192: the C library's
    a = np.array([1.0, np.nan, 2.0, np.nan, -0.0])
    b = np.array([np.nan, 3.0, 1.0, np.nan, 0.0])
    _, _, lo, hi = run(a, b)
    np.testing.assert_array_equal(lo[:4], np.fmin(a, b)[:4])
    np.testing.assert_array_equal(hi[:4], np.fmax(a, b)[:4])
    assert lo[4] == 0 and hi[4] == 0  # -0 and 0: either is C99's (the tie gives y)


def test_the_device_tick_snippet_in_the_docs_has_the_ticks_sizes():
    """docs/simulate.md's C snippet of the device tick: its buffer sizes and argument positions are
    the tick's (its input and output entries, its state's size and position, those of xs_next and
    latched, for the paper's arm), so a caller sizing buffers from the page does not overflow
    them."""
    import re

    from hic_sym.control.tick import build_tick, state_size

    page = (Path(__file__).resolve().parents[1] / "docs" / "simulate.md").read_text()
    f = build_tick()
    m = re.search(r"static float in\[(\d+)\], out\[(\d+)\], xs\[(\d+)\], xs_next\[(\d+)\];", page)
    assert m, "the snippet's buffers"
    assert [int(v) for v in m.groups()] == [sum(f.nnz_in(i) for i in range(f.n_in())),
                                            sum(f.nnz_out(i) for i in range(f.n_out())),
                                            state_size(3), state_size(3)]
    assert f"arg[{f.index_in('xs')}] = xs; res[{f.index_out('xs_next')}] = xs_next" in page
    assert f"if (*res[{f.index_out('latched')}])" in page
    assert f"({state_size(3)} doubles or floats for the paper's arm" in page


def test_docs_c_interfaces_are_the_generated_ones():
    """docs/simulate.md prints each generated unit's C interface (inputs and outputs in order, with
    their sizes) as ``codegen.export.c_interface`` draws it from the Function: the page cannot
    drift."""
    from hic_sym.codegen.export import c_interface
    from hic_sym.control.law import build_controller
    from hic_sym.control.tick import build_tick

    page = (Path(__file__).resolve().parents[1] / "docs" / "simulate.md").read_text()
    for fn in (build_controller(), build_tick()):
        ins, outs = c_interface(fn)
        assert f"`{ins}`" in page and f"`{outs}`" in page, (
            f"docs/simulate.md's {fn.name()} interface is stale: run python -m hic_sym.docs_tables")




def test_march_native_keeps_every_bit(tmp_path):
    """A user may build the libraries for the machine (HIC_SYM_CFLAGS="-O3 -march=native"): other
    instructions, the same arithmetic. The closed loop's 4000 steps of the HIC scenario compiled
    with the fixed flags and -O3 alone, and with -march=native added, agree to the last bit in every
    output (-ffp-contract=off: no fused multiply-adds; nothing allows reassociation)."""
    from hic_sym.codegen.compiler import FIXED_CFLAGS, compile_unit
    from hic_sym.sim.runs import prepare

    # gcc's C99 default, not clang's: the bits must not depend on it
    assert "-ffp-contract=off" in FIXED_CFLAGS
    src = codegen.generated_dir() / "hic_closed_loop.c"
    portable, native = tmp_path / "portable.so", tmp_path / "native.so"
    compile_unit(src, portable, ["-O3", *FIXED_CFLAGS])
    try:
        compile_unit(src, native, ["-O3", "-march=native", *FIXED_CFLAGS])
    except codegen.BuildError as e:
        pytest.skip(f"{codegen.compiler()!r} does not take -march=native here: {e}")
    fa, fb = ca.external("hic_horizon", str(portable)), ca.external("hic_horizon", str(native))
    # the run's inputs, the noise (steps x 2 in the runtime's layout) as the Function's 2 x steps
    args = {}
    for k, v in prepare("hic", True, {}).args.items():
        v = np.asarray(v, dtype=float)
        args[k] = v.T if v.ndim == 2 and v.shape == fa.size_in(k)[::-1] else v
    a, b = fa.call(args), fb.call(args)
    for k in a:
        assert np.array_equal(np.asarray(a[k]), np.asarray(b[k])), k
    assert np.isfinite(np.asarray(a["s"])).all()


@pytest.mark.parametrize("field, value", [("ctrl", "paper"), ("plant", 3), ("N", True), ("N", 0),
                                          ("N", 2.5),
                                          ("uncertain_plant", "yes"), ("sampling", "bogus")])
def test_build_config_names_a_bad_field(field, value):
    with pytest.raises(ValueError, match=rf"^{field} must .*got {re.escape(repr(value))}"):
        codegen.BuildConfig(**{field: value})


def test_build_config_takes_numpy_whole_numbers():
    # a horizon length computed with numpy (T / h rounded) is a whole number: taken, stored as an
    # int
    c = codegen.BuildConfig(N=np.int64(10), uncertain_plant=np.bool_(True))
    assert c.N == 10 and type(c.N) is int and c.uncertain_plant is True
