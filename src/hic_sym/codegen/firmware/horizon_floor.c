/* hic_sym: the C floor of a closed-loop run. Calls the generated hic_horizon straight from C (linked
 * into this program, not through a shared library: no position-independent code, no Python), with
 * the inputs simulate() passes (read from a file of raw doubles, input by input, in the Function's
 * order and memory layout), and times HIC_FLOOR_REPEATS calls one by one (clock_gettime). Prints the
 * median and min in ns and a checksum of the final state (to compare with simulate's).
 * Another generated horizon whose first output ends with the final state (the metric horizon
 * hic_run_metrics: its s_end) is timed the same way with -DHIC_FLOOR_FN=hic_run_metrics
 * -DHIC_FLOOR_HEADER='"hic_metrics.h"'.
 * Build: cc -std=c99 -O3 -I generated horizon_floor.c generated/hic_closed_loop.c -lm */
#define _POSIX_C_SOURCE 199309L
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "host_clock.h"
#ifndef HIC_FLOOR_FN
#define HIC_FLOOR_FN hic_horizon
#define HIC_FLOOR_HEADER "hic_closed_loop.h"
#endif
#ifndef HIC_FLOOR_HEADER
#error "HIC_FLOOR_FN needs HIC_FLOOR_HEADER, the generated header that declares it"
#endif
#include HIC_FLOOR_HEADER
#define HIC_CAT2(a, b) a##b
#define HIC_CAT(a, b) HIC_CAT2(a, b)
#define FLOOR(suffix) HIC_CAT(HIC_FLOOR_FN, suffix)

#ifndef HIC_FLOOR_REPEATS
#define HIC_FLOOR_REPEATS 200
#endif


static int cmp_u64(const void *a, const void *b) {
  uint64_t x = *(const uint64_t *)a, y = *(const uint64_t *)b;
  return (x > y) - (x < y);
}

static casadi_int nnz(const casadi_int *sp) { return sp[0] * sp[1]; } /* dense, as the tests check */

int main(int argc, char **argv) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w, i, n_in = FLOOR(_n_in)(), n_out = FLOOR(_n_out)();
  const casadi_real **arg;
  casadi_real **res, *w;
  casadi_int *iw;
  static uint64_t t[HIC_FLOOR_REPEATS];
  FILE *f;
  int k;
  double check = 0;
  if (argc != 2) {
    fprintf(stderr, "usage: %s INPUTS.bin\n", argv[0]);
    return 2;
  }
  if (FLOOR(_work)(&sz_arg, &sz_res, &sz_iw, &sz_w)) return 3;
  arg = malloc(sizeof(*arg) * (size_t)sz_arg);
  res = malloc(sizeof(*res) * (size_t)sz_res);
  iw = malloc(sizeof(*iw) * (size_t)(sz_iw + 1));
  w = malloc(sizeof(*w) * (size_t)(sz_w + 1));
  f = fopen(argv[1], "rb");
  if (!f) return 4;
  for (i = 0; i < n_in; ++i) {
    casadi_int m = nnz(FLOOR(_sparsity_in)(i));
    casadi_real *buf = malloc(sizeof(*buf) * (size_t)(m + 1));
    if (fread(buf, sizeof(*buf), (size_t)m, f) != (size_t)m) return 5;
    arg[i] = buf;
  }
  fclose(f);
  for (i = 0; i < n_out; ++i) res[i] = malloc(sizeof(casadi_real) * (size_t)(nnz(FLOOR(_sparsity_out)(i)) + 1));
  for (k = 0; k < HIC_FLOOR_REPEATS; ++k) {
    uint64_t t0 = now_ns();
    if (HIC_FLOOR_FN(arg, res, iw, w, 0)) return 6;
    t[k] = now_ns() - t0;
  }
  {
    casadi_int m = nnz(FLOOR(_sparsity_out)(0));
    for (i = m - 6; i < m; ++i) check += res[0][i]; /* the final state, summed */
  }
  qsort(t, HIC_FLOOR_REPEATS, sizeof *t, cmp_u64);
  printf("median %llu\nmin %llu\ncheck %.17g\nOK\n", (unsigned long long)t[HIC_FLOOR_REPEATS / 2],
         (unsigned long long)t[0], check);
  return 0;
}
