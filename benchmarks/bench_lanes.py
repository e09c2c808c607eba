"""pytest-benchmark wrappers of issue 39's batch paths: 64 varied HIC runs, metrics only, on one
thread, through the lane library (the default) and the scalar one; each checks its result against
the other (1e-9 relative). Under the project's default options (--benchmark-disable) each runs
once; ``pytest benchmarks/bench_lanes.py --benchmark-enable`` times them (``hic-sym bench`` has the
1000-run table, ``bench.lanes.lane_rates_table``)."""

import pytest

from hic_sym.bench.lanes import varied_batch
from hic_sym.sim.batch import run_metrics_batch
from hic_sym.sim.simulate import prepare_batch

PREPS = prepare_batch("hic", True, {}, varied_batch(64), True, True)


@pytest.fixture(scope="module")
def reference():
    return run_metrics_batch(PREPS, 0.5, threads=1, lanes=False)


@pytest.mark.parametrize("lanes", [True, False], ids=["lanes", "scalar"])
def test_batch_of_64_on_one_thread(benchmark, reference, lanes):
    benchmark.group = "batch of 64 runs, metrics only, one thread"
    got = benchmark(run_metrics_batch, PREPS, 0.5, threads=1, lanes=lanes)
    for x, y in zip(got, reference, strict=True):
        assert x.diverged == y.diverged
        # the lanes' vector sin and cos differ from libm in the last bits (tests/test_lanes.py)
        assert x.tracking == pytest.approx(y.tracking, rel=1e-9)
        assert x.force_rms == pytest.approx(y.force_rms, rel=1e-9)
        assert x.peak_tau == pytest.approx(y.peak_tau, rel=1e-9)
