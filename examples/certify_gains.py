"""Are these gains safe to put on the device? The stability certificate of the device loop.

One idea: ``stability_map`` linearises the sampled loop the device runs (the tick at 1 kHz, its
force filter, sensor delay, rate limit) at its rest points over a declared range of walls, delays
and link masses, and reports the spectral radius rho (stable iff rho < 1) at each. Here the paper's
gains against the range-tuned ones of examples/hic_range_tuned_gains.json.
Run: ``python examples/certify_gains.py``.
"""

from pathlib import Path

import hic_sym
from hic_sym.studies.tuning import load_overrides

here = Path(__file__).resolve().parent
env = hic_sym.EnvironmentRange(walls=(1e3, 1e5), delays=(0.0, 3.0), mass_spread=0.3)
candidates = {"the paper's gains": {}, "range-tuned gains": load_overrides(
    here / "hic_range_tuned_gains.json")}
for label, gains in candidates.items():
    # simulate=True also runs each point
    m = hic_sym.stability_map("hic", env=env, simulate=False, **gains)
    worst = m.worst
    print(f"{label}: {'holds' if m.holds else 'does NOT hold'} over {len(m.points)} points; "
          f"worst rho {worst.rho:.5f} at K_e {worst.K_e:g} N/m, delay {worst.delay_ms:g} ms, "
          f"masses x{worst.mass_scale:g}")
