"""Benchmarks: generated against interpreted code, and against what a user would write instead.

Every case returns the trajectory (or output) it computed, and is checked against a reference
computed by another path before it is timed; a wrong result raises, and only a missing peer or C
compiler is shown as skipped. ``hic-sym bench`` times all cases side by side in one run; the
pytest-benchmark files in ``benchmarks/`` reuse the same cases.

The modules, each importing only those above it:

- ``oracle``: the reference. ``NumpyController``, the law in numpy written from the paper's
  equations; the arm in Pinocchio (``pinocchio_model``); the reference runs built on them.
- ``timing``: ``measure`` and the duration format.
- ``loops``: the Python loops a user would write instead of ``simulate``.
- ``peers``: Pinocchio's ABA and MuJoCo's RK4 in Python loops (optional extra ``bench``).
- ``ops``: operation counts of the controller, the step and their parts.
- ``suite``: the cases (``Case``, ``cases``) and their checks.
- ``floor``: the C floor of ``simulate`` and the host's worst case for one tick.
- ``throughput``: the Monte Carlo sweep's runs per second, with and without Dask, the example
  Monte Carlo on two workers and the robust tuning's cost over N plants, each against the C floor.
- ``report``: ``run``, the table and the chart ``hic-sym bench`` writes.
"""

from hic_sym.bench.floor import c_floor, c_floor_table, missing_compiler, tick_timing_table
from hic_sym.bench.loops import loop_naive, loop_naive_c, loop_one_step, loop_one_step_c
from hic_sym.bench.ops import op_counts, op_counts_by_part
from hic_sym.bench.oracle import NumpyController, pinocchio_model, reference_run
from hic_sym.bench.peers import loop_mujoco, loop_pinocchio
from hic_sym.bench.report import BASE_CASE, USER_BASELINE, run
from hic_sym.bench.suite import Case, cases
from hic_sym.bench.throughput import (
                                     SWEEP_SPEC,
                                     monte_carlo,
                                     monte_carlo_table,
                                     robust_scaling,
                                     robust_scaling_table,
                                     sweep_throughput,
                                     sweep_throughput_table,
)
from hic_sym.bench.timing import measure

__all__ = ["Case", "cases", "measure", "run", "NumpyController", "pinocchio_model", "reference_run",
           "op_counts", "op_counts_by_part", "loop_one_step", "loop_one_step_c", "loop_naive",
           "loop_naive_c", "loop_pinocchio", "loop_mujoco", "c_floor", "c_floor_table",
           "missing_compiler", "tick_timing_table", "SWEEP_SPEC", "sweep_throughput",
           "sweep_throughput_table", "monte_carlo", "monte_carlo_table", "robust_scaling",
           "robust_scaling_table", "BASE_CASE", "USER_BASELINE"]
