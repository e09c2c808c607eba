"""Simulate the paper's four scenarios (IC and HIC, JLA on and off) and print what each reaches.

One idea: ``hic_sym.simulate`` runs a whole closed loop (plant, controller, wall, references) as
one compiled CasADi Function; ``metrics=True`` returns the run's figures instead of its logs.
Run: ``python examples/simulate_paper.py``.
"""

import hic_sym

for name, jla in (("ic", False), ("ic", True), ("hic", False), ("hic", True)):
    m = hic_sym.simulate(name, jla=jla, metrics=True)
    if m.diverged:
        raise SystemExit(f"{name} (JLA {jla}) diverged: {m.diverged}")
    force = "none (no force axis)" if m.scenario.S == (1.0, 1.0) else f"{m.force_rms:.3g} N"
    print(f"{m.scenario.label:9s} tracking {1e3 * m.tracking:.3g} mm, force error {force}, "
          f"excursion {m.excursion:.3g} deg, peak torque {m.peak_tau:.3g} N m")

# the logs, for one of them: the hand's path against the reference, every h = 1 ms
r = hic_sym.simulate("hic")
print(f"hic_jla logs: {r.t.size} samples over {r.t[-1]:g} s; last hand position {r.x[-1]} m")
