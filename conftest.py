"""Root pytest configuration: headless matplotlib for tests, benchmarks and executed notebooks
(the notebook kernels inherit the environment)."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
