"""Export the tick with tuned gains as C, call it from a C main, and check it against Python.

One idea: ``export_c`` writes C99 with the gains compiled in as defaults (``hic_tick_default_vec``);
a C main fills every input from them, sets a state (the hand at rest on its reference, pressing 5 N
short of F_d; the rate limit open) and calls ``hic_tick`` once: within 1e-12 N m of CasADi's tick.
Run: ``python examples/export_and_call_from_c.py`` (needs gcc).
"""

import subprocess
import tempfile
from pathlib import Path

import numpy as np

from hic_sym import ArmModel, ArmParams
from hic_sym.codegen.export import export_c
from hic_sym.control.tick import build_tick
from hic_sym.sim.scenarios import scenario
from hic_sym.studies.tuning import load_overrides

gains = load_overrides(Path(__file__).resolve().parent / "hic_range_tuned_gains.json")
q = list(scenario("hic").q0)
state = {"q": q, "x_d": np.array(ArmModel(ArmParams.paper()).fk(q)).ravel().tolist(),
         "F_d": [0.0, -30.0], "F_e": [0.0, -25.0], "dtau_max": [1e6]}
MAIN = r"""#include <stdio.h>
#include <string.h>
#include "hic_tick.h"
int main(void) { static casadi_real in[128], out[64]; casadi_int i, k = 0;
  const casadi_real* arg[hic_tick_SZ_ARG]; casadi_real* res[hic_tick_SZ_RES];
  for (i = 0; i < hic_tick_n_in(); ++i) {
    arg[i] = in + k; hic_tick_default_vec(i, in + k);
%s    k += hic_tick_sparsity_in(i)[0];
  }
  for (i = k = 0; i < hic_tick_n_out(); ++i) { res[i] = out + k; k += hic_tick_sparsity_out(i)[0]; }
  if (hic_tick(arg, res, 0, 0, 0)) return 1;
  return printf("%%.17g %%.17g %%.17g\n", res[0][0], res[0][1], res[0][2]) < 0;
}
""" % "".join(f'    if (!strcmp(hic_tick_name_in(i), "{k}")) {{ const casadi_real v[] = '
              f'{{{", ".join(repr(float(x)) for x in v)}}}; memcpy(in + k, v, sizeof v); }}\n'
              for k, v in state.items())
with tempfile.TemporaryDirectory() as tmp:
    out = Path(tmp)
    export_c(out, gains=gains, scenario=scenario("hic"), origin="hic_range_tuned_gains.json")
    (out / "main.c").write_text(MAIN)
    subprocess.run("gcc -std=c99 -O2 -Wall -Werror main.c hic_tick.c -o main -lm".split(), cwd=out,
                   check=True)
    tau_c = np.array(subprocess.check_output([str(out / "main")], text=True).split(), float)
tau_py = np.array(build_tick()(S=[1.0, 0.0], **state, **gains)["tau"]).ravel()  # by name
print(f"C tick torque {tau_c} N m; CasADi {tau_py} N m")
assert np.allclose(tau_c, tau_py, rtol=0, atol=1e-12), "the C export and the CasADi tick disagree"
