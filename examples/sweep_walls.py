"""A sweep: the HIC scenario against walls from soft to stiff, many runs in one batch.

One idea: ``simulate_batch`` runs many variants of one scenario through the compiled full-horizon
Function, a chunk at a time on threads (for thousands of runs on a cluster, ``hic-sym sweep`` with a
TOML spec). Here the wall's stiffness K_e on a log grid, on the device loop (the 1 kHz tick).
Run: ``python examples/sweep_walls.py``.
"""

import numpy as np

import hic_sym

walls = np.logspace(3, 5, 5)  # N/m: a soft cushion to a stiff table
wall = hic_sym.scenario("hic").wall
batch = [{"wall": hic_sym.WallParams(y_wall=wall.y_wall, K_e=float(k))} for k in walls]
for gains_label, gains in (("paper", {}), ("stiffer impedance",
                                           {"K_d": (6000.0, 6000.0), "B_d": (300.0, 300.0)})):
    runs = hic_sym.simulate_batch("hic", batch, metrics=True, on_divergence="keep",
                                  sampling="tick", **gains)
    for k, m in zip(walls, runs):
        state = (f"diverged ({m.diverged})" if m.diverged
                 else f"force error {m.force_rms:.3g} N, tracking {1e3 * m.tracking:.3g} mm")
        print(f"{gains_label:18s} K_e {k:8.3g} N/m: {state}")
