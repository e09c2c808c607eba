"""Export the tick with tuned gains as C, call it from a C main, and check it against Python.

One idea: ``export_c`` writes self-contained C99 with the gains compiled in as defaults
(``hic_tick_default_vec``); a C program fills every input from them, sets the state, and calls
``hic_tick`` once. Its torque equals the CasADi tick's with the same inputs to 1e-12 N m.
Run: ``python examples/export_and_call_from_c.py`` (needs gcc).
"""

import subprocess
import tempfile
from pathlib import Path

import numpy as np

from hic_sym.codegen.export import export_c
from hic_sym.control.tick import build_tick
from hic_sym.sim.scenarios import scenario
from hic_sym.studies.tuning import load_overrides

gains = load_overrides(Path(__file__).resolve().parent / "hic_range_tuned_gains.json")
MAIN = r"""#include <stdio.h>
#include "hic_tick.h"
int main(void) {
  static casadi_real in[128], out[64], q[3] = {1.0, -1.0, -1.0}, F_e[2] = {0.0, -25.0};
  const casadi_real* arg[hic_tick_SZ_ARG]; casadi_real* res[hic_tick_SZ_RES];
  casadi_int i, k = 0;
  for (i = 0; i < hic_tick_n_in(); ++i) {
    arg[i] = in + k; hic_tick_default_vec(i, in + k); k += hic_tick_sparsity_in(i)[0];
  }
  for (i = 0; i < 3; ++i) ((casadi_real*)arg[0])[i] = q[i];
  for (i = 0; i < 2; ++i) ((casadi_real*)arg[6])[i] = F_e[i];
  for (i = k = 0; i < hic_tick_n_out(); ++i) { res[i] = out + k; k += hic_tick_sparsity_out(i)[0]; }
  if (hic_tick(arg, res, 0, 0, 0)) return 1;
  printf("%.17g %.17g %.17g\n", res[0][0], res[0][1], res[0][2]);
  return 0;
}
"""
with tempfile.TemporaryDirectory() as tmp:
    out = Path(tmp)
    export_c(out, gains=gains, scenario=scenario("hic"), origin="hic_range_tuned_gains.json")
    (out / "main.c").write_text(MAIN)
    cmd = "gcc -std=c99 -O2 -Wall -Werror main.c hic_tick.c -o main -lm".split()
    subprocess.run(cmd, cwd=out, check=True)
    tau_c = np.array(subprocess.run([str(out / "main")], capture_output=True, text=True,
                                    check=True).stdout.split(), float)

tick = build_tick()  # the same tick in CasADi, the same inputs by name
tau_py = np.array(tick(q=[1.0, -1.0, -1.0], F_e=[0.0, -25.0], S=[1.0, 0.0], **gains)["tau"]).ravel()
print(f"C tick torque {tau_c} N m; CasADi {tau_py} N m")
assert np.allclose(tau_c, tau_py, rtol=0, atol=1e-12), "the C export and the CasADi tick disagree"
