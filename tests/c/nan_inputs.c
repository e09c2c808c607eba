/* Calls the generated controller from C with NaN and Inf inputs: the torque must be finite and the
 * fault code must carry bit 1 (invalid input). Then a valid call, which must be fault-free.
 * Build: cc -std=c99 -Wall -Wextra -Werror nan_inputs.c hic_controller.c -lm */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include "hic_controller.h"

#define MAX_IN 32
#define MAX_NNZ 8

static int run(double in[MAX_IN][MAX_NNZ], double tau[3], double *fault) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  if (hic_controller_work(&sz_arg, &sz_res, &sz_iw, &sz_w)) return 1;
  const casadi_real **arg = malloc(sizeof(*arg) * (size_t)sz_arg);
  casadi_real **res = malloc(sizeof(*res) * (size_t)sz_res);
  casadi_int *iw = malloc(sizeof(*iw) * (size_t)(sz_iw + 1));
  casadi_real *w = malloc(sizeof(*w) * (size_t)(sz_w + 1));
  static double outs[16][MAX_NNZ];
  casadi_int i;
  for (i = 0; i < hic_controller_n_in(); ++i) arg[i] = in[i];
  for (i = 0; i < hic_controller_n_out(); ++i) res[i] = outs[i];
  /* no work memory is needed (SZ_IW = SZ_W = 0): pass NULL then, as the README shows */
  int flag = hic_controller(arg, res, sz_iw ? iw : NULL, sz_w ? w : NULL, 0);
  for (i = 0; i < 3; ++i) tau[i] = outs[0][i];
  *fault = outs[6][0];
  free(arg); free(res); free(iw); free(w);
  return flag;
}

static void defaults(double in[MAX_IN][MAX_NNZ]) {
  casadi_int i, j;
  for (i = 0; i < hic_controller_n_in(); ++i)
    for (j = 0; j < MAX_NNZ; ++j) in[i][j] = hic_controller_default_in(i);
  /* state: q, dq, x_d (the rest of the state and references stay 0) */
  in[0][0] = 1.0; in[0][1] = -1.0; in[0][2] = -1.0;
  in[1][0] = 0.1; in[1][1] = 0.2; in[1][2] = -0.3;
  in[2][0] = 0.42; in[2][1] = 0.13;
}

int main(void) {
  static double in[MAX_IN][MAX_NNZ];
  double tau[3], fault;
  int failures = 0, k;
  if (hic_controller_n_in() > MAX_IN) return 2;

  defaults(in);
  if (run(in, tau, &fault)) return 3;
  printf("valid: tau = %g %g %g, fault = %g\n", tau[0], tau[1], tau[2], fault);
  if (fault != 0.0 || !isfinite(tau[0]) || !isfinite(tau[1]) || !isfinite(tau[2])) ++failures;

  /* NaN in q, Inf in dq, NaN in F_e, -Inf in x_d: each alone */
  for (k = 0; k < 4; ++k) {
    defaults(in);
    if (k == 0) in[0][1] = NAN;
    if (k == 1) in[1][2] = INFINITY;
    if (k == 2) in[6][1] = NAN;
    if (k == 3) in[2][0] = -INFINITY;
    if (run(in, tau, &fault)) return 3;
    printf("case %d: tau = %g %g %g, fault = %g\n", k, tau[0], tau[1], tau[2], fault);
    if (!isfinite(tau[0]) || !isfinite(tau[1]) || !isfinite(tau[2])) ++failures;
    if (((int)fault & 1) != 1) ++failures;
  }
  printf("%s\n", failures ? "FAIL" : "OK");
  return failures ? 1 : 0;
}
