"""The stability certificate's time (issue 35: ``hic-sym stability`` on a 60-point grid within 10
s): the map of the README's stage-tuned gains over the default range, 60 points, each linearized at
4 operating points and simulated once on the device loop. Under the project's default options
(--benchmark-disable) it runs once and checks its result; ``pytest benchmarks/bench_stability.py
--benchmark-enable`` times it."""

from pathlib import Path

from hic_sym.studies.stability import stability_map
from hic_sym.studies.tuning import load_overrides

GAINS = load_overrides(Path(__file__).resolve().parents[1] / "tests" / "data"
                       / "stage_tuned_gains.json")


def test_bench_stability_map(benchmark):
    stability_map("hic", True, **GAINS)  # warm: the compiled device horizon built or loaded once
    benchmark.group = "stability"
    m = benchmark(lambda: stability_map("hic", True, **GAINS))
    assert len(m.points) == 60 and not m.holds
    assert m.agreement()["disagreed"] == 0
