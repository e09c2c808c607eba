"""Tune the gains on the device loop in seconds, then check them over the walls, delays and masses
it will meet.

One idea: ``tune(..., sampling="tick")`` runs IPOPT through the device tick (the 1 kHz ``hic_tick``
with its force filter, torque-rate limit and latch) on the scenario's one nominal wall and plant, so
what it hands back is checked afterwards over a declared range of walls, sensor delays and link
masses: the stability certificate (``stability_map``, the linearised loop at its rest points) and
200 device runs drawn from the range (``monte_carlo``). The verdicts printed are what they measure;
``tune(..., env=EnvironmentRange())`` tunes for the range itself (minutes, docs/tuning.md).
Run: ``python examples/tune_for_the_device.py``.
"""

import hic_sym
from hic_sym.studies.monte_carlo import monte_carlo

hic_sym.progress.set_quiet(True)  # no per-iteration lines on stderr
# from the paper's gains, only the joint weights free
r = hic_sym.tune("hic", sampling="tick", free=("W_v",))
print(f"tuned on the tick: {r.status} in {r.iterations} iterations ({r.seconds:.1f} s); "
      f"cost J {r.cost_before:.3g} -> {r.cost_after:.2g}")
for key, unit in (("tracking_mm", "mm"), ("force_err_N", "N"), ("excursion_deg", "deg"),
                  ("peak_torque_Nm", "N m")):
    print(f"  {key:15s} {r.metrics_before[key]:8.3g} -> {r.metrics_after[key]:.3g} {unit}")
print("  W_v = " + ", ".join(f"{w:.3g}" for w in r.overrides["W_v"]))
for w in r.warnings:
    print(f"  warning: {w['message']}")

env = hic_sym.EnvironmentRange(walls=(1e3, 1e5), delays=(0.0, 3.0), mass_spread=0.3)
for label, gains in (("paper's gains", {}), ("tuned gains", r.overrides)):
    m = hic_sym.stability_map("hic", env=env, simulate=False, **gains)
    mc = monte_carlo("hic", env=env, count=200, seed=7, **gains)
    ok = mc["runs"] - mc["diverged"] - mc["latched"]
    print(
        f"{label}: certificate {'holds' if m.holds else 'does NOT hold'} over {len(m.points)} "
        f"points (worst rho {m.worst.rho:.5f} at K_e {m.worst.K_e:g} N/m, delay "
        f"{m.worst.delay_ms:g} ms, "
        f"masses x{m.worst.mass_scale:g}); device runs: {mc['diverged']} of {mc['runs']} diverged, "
        f"{mc['latched']} latched"
          + (f", p95 tracking {mc['p95_tracking_mm']:.3g} mm, p95 force error "
             f"{mc['p95_force_err_N']:.3g} N over the {ok} others" if ok
                                        else ""))
