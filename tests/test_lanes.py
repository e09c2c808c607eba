"""Issue 39's lanes (``codegen.lanes``): the metric horizons rewritten so that each casadi_real is a
vector of W doubles, a run a lane. The default batch path (``run_metrics_batch``, so
``simulate_batch(..., metrics=True)``) against the scalar one, run by run on every metric; glibc's
vector sin and cos against libm; the rewrite's and the call's refusals."""

from __future__ import annotations

import dataclasses
import math
import subprocess

import numpy as np
import pytest

from hic_sym.arm.params import ArmParams
from hic_sym.codegen import lanes
from hic_sym.codegen.compiler import compiler
from hic_sym.errors import BuildError
from hic_sym.sim.batch import metrics_lanes, run_metrics_batch
from hic_sym.sim.environment import WallParams
from hic_sym.sim.metrics import METRIC_NAMES
from hic_sym.sim.simulate import prepare_batch
from hic_sym.sim.step_size import StepSizeWarning

PAPER = ArmParams.paper()
FIELDS = ("tracking", "force_rms", "position_rms", "excursion", "peak_tau", "effort_rms",
          "limits_rms", "contact_lost_s")


def _varied(n: int, seed: int) -> list[dict]:
    """n runs of the HIC study with drawn walls, W_v and plant masses (within 20 % of the paper's,
    seeded), one run in 50 on a
    wall so stiff that the 1 ms RK4 step diverges (K_e = 1e10 N/m)."""
    rng = np.random.default_rng(seed)
    runs = []
    for i in range(n):
        K = 1e10 if i % 50 == 7 else float(10 ** rng.uniform(3, 5))
        runs.append({"wall": WallParams(K_e=K, B_e=float(rng.uniform(10, 100))),
                     "W_v": [float(v) for v in rng.uniform(0.5, 2.0, 3)],
                     "plant": dataclasses.replace(PAPER, masses=tuple(
                         float(m) for m in rng.uniform(0.8, 1.2, 3) * np.asarray(PAPER.masses)))})
    return runs


def _agree(a, b) -> float:
    """The largest relative difference over every metric of two lists of RunMetrics (NaN alike:
    0), after checking that the divergence (its step and check) agrees and, where none, the fault
    words, the contact losses and the end states."""
    worst = 0.0
    for x, y in zip(a, b, strict=True):
        assert x.diverged == y.diverged, (x.diverged, y.diverged)  # the step and the check
        if x.diverged is not None:  # (what the horizon accumulates past its divergence is noise)
            continue
        assert x.faults == y.faults and x.contact_losses == y.contact_losses, (x, y)
        for f in FIELDS:
            u, v = getattr(x, f), getattr(y, f)
            assert math.isnan(u) == math.isnan(v), (f, u, v)
            if not math.isnan(v):
                worst = max(worst, abs(u - v) / max(abs(v), 1e-300))
        # the end state to 1e-9 of its own scale (a rate near 0 carries the rounding of the rest)
        np.testing.assert_allclose(x.s_end, y.s_end, rtol=1e-9,
                                   atol=1e-9 * max(1.0, float(np.abs(y.s_end).max())))
    return worst


@pytest.mark.parametrize("sampling, n", [("zoh", 1000), ("tick", 64)])
def test_the_lane_batch_equals_the_scalar_batch_run_by_run(sampling, n):
    """The issue's bar: the batched results equal the scalar ones to 1e-9 relative on every metric
    for 1000 varied runs (walls, W_v, plant masses; the device loop's on 64), diverged runs flagged
    alike (the divergence's step and check), 3 threads over the lanes' calls. Why not 0: glibc's
    vector sin and cos differ from libm's in the last bits (test below); measured 5e-13."""
    common = {"sampling": "tick"} if sampling == "tick" else {}
    with pytest.warns(StepSizeWarning):  # the stiff walls: the package says the step is too long
        preps = prepare_batch("hic", True, common, _varied(n, 39), True, True)
    fast = run_metrics_batch(preps, 0.5, threads=3, raise_on_divergence=False)
    slow = run_metrics_batch(preps, 0.5, threads=1, lanes=False, raise_on_divergence=False)
    # most stiff walls diverge on the closed loop (12 of the 20 of the 1000 measured; the device
    # loop latches on its one and is held by the safe torque)
    assert sum(m.diverged is not None for m in slow) >= (n // 100 if sampling == "zoh" else 0)
    assert _agree(fast, slow) <= 1e-9


def test_the_default_batch_path_is_the_lanes():
    """``run_metrics_batch`` calls the lane library by default (its ``lanes`` True): the library is
    built for this machine, its flags holding the width and the ISA's digest."""
    import inspect

    assert inspect.signature(run_metrics_batch).parameters["lanes"].default is True
    preps = prepare_batch("hic", True, {}, _varied(3, 1), True, True)  # (no stiff wall: i < 7)
    so, sizes_in, sizes_out = metrics_lanes(preps[0].config)
    t = lanes.lane_target()
    assert so.is_file() and sizes_out["metrics"] == len(METRIC_NAMES)
    stamp = (so.with_suffix(".json")).read_text()
    assert f"-DHIC_LANES={t.width}" in stamp and f"-DHIC_ISA_{t.isa}" in stamp
    assert t.width == (8 if "AVX512F" in t.features else 4 if "AVX" in t.features else 2)


def _vector_trig(tmp_path, x: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """V_sin and V_cos of ``x`` through HEADER with libmvec (None where it does not link)."""
    W = lanes.lane_target().width
    src = tmp_path / "trig.c"
    src.write_text("#include <math.h>\n#include <stdio.h>\n#define casadi_real double\n"
                   + lanes.HEADER.replace("#define casadi_real hic_vd", "") + r"""
int main(void) {
  hic_vd x, s, c; int l; double v;
  while (1) {
    for (l = 0; l < HIC_LANES; ++l) { if (scanf("%lf", &v) != 1) return 0; x[l] = v; }
    s = V_sin(x); c = V_cos(x);
    for (l = 0; l < HIC_LANES; ++l) printf("%a %a\n", s[l], c[l]);
  }
}
""")
    exe = tmp_path / "trig"
    cc = subprocess.run([compiler(), "-std=c99", "-O2", "-march=native", f"-DHIC_LANES={W}",
                         "-DHIC_LIBMVEC", str(src), "-o", str(exe), "-lmvec", "-lm"],
                        capture_output=True, text=True)
    if cc.returncode != 0:
        return None
    x = np.concatenate([x, np.zeros(-len(x) % W)])
    out = subprocess.run([str(exe)], input="\n".join(repr(float(v)) for v in x),
                         capture_output=True, text=True, check=True).stdout.split()
    vals = np.array([float.fromhex(v) for v in out]).reshape(-1, 2)
    return vals[:, 0], vals[:, 1]


def test_glibcs_vector_sin_and_cos_are_within_4_ulp_of_libm(tmp_path):
    """The lanes' sin and cos (libmvec, where it links): within glibc's documented 4 ulp of libm's
    on 20,000 seeded angles over +-20 rad (the arm's joint angles and their sums; measured: 3 ulp at
    most, 62 % of the angles differing),
    the reason the lane and scalar batches agree to 1e-9 and not to the last bit."""
    x = np.random.default_rng(39).uniform(-20.0, 20.0, 20_000)
    got = _vector_trig(tmp_path, x)
    if got is None:
        pytest.skip("libmvec does not link here: the lanes use libm's sin and cos, lane by lane")
    s, c = (v[:len(x)] for v in got)
    for mine, ref in ((s, np.sin(x)), (c, np.cos(x))):
        ulp = np.abs(mine - ref) / np.spacing(np.abs(ref))
        assert ulp.max() <= 4.0, ulp.max()


def test_the_rewrite_refuses_what_it_does_not_know():
    """A generated source that calls a function the lanes lack (atan2, pow, ...) or branches on a
    value is refused by name, not compiled into scalar code on a vector."""
    with pytest.raises(BuildError, match="atan2"):
        lanes.lanes_source("#include <math.h>\n  a1=atan2(a2,a3);\n")
    with pytest.raises(BuildError, match="math.h"):
        lanes.lanes_source("  a1=(a2+a3);\n")


def test_a_lane_call_names_an_input_of_the_wrong_size():
    """LaneFunction refuses an input whose rows do not hold the scalar Function's entries, naming
    it."""
    preps = prepare_batch("hic", True, {}, _varied(2, 2), True, True)  # (no stiff wall: i < 7)
    so, sizes_in, sizes_out = metrics_lanes(preps[0].config)
    W = lanes.lane_target().width
    fn = lanes.LaneFunction(so, "hic_run_metrics", sizes_in, sizes_out, W)
    args = {k: np.zeros((W, n)) for k, n in sizes_in.items()}
    args["s0"] = np.zeros((W, sizes_in["s0"] + 1))
    with pytest.raises(ValueError, match="s0: 7 entries a run, expected 6"):
        fn(**args)
