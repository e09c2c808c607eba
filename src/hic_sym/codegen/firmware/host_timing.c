/* hic_sym: the host's worst case for one hic_tick. Times HIC_TIMING_TICKS ticks (default 10^6), each
 * on its own with clock_gettime(CLOCK_MONOTONIC), the state carried from tick to tick:
 *  - even ticks replay generated/hic_tick_replay.h in a loop (a recorded closed-loop run);
 *  - odd ticks are random: the recorded entries perturbed (q, dq by up to +-1 rad, +-5 rad/s, the
 *    rest by up to +-50 %), and one tick in eight with NaN, +Inf or -Inf in one entry of any input
 *    (the gains, tick parameters and the state included), one in four with reset = 1.
 * The inputs are restored after each random tick. Prints the median, p99.9 and max in ns for the
 * recorded, random and all ticks, the clock's own overhead (an empty timed region), and the count of
 * ticks whose torque was not finite (must be 0). Builds against either build (-DHIC_DOUBLE for the
 * double one). A fixed-seed generator (xorshift64): the same inputs every run.
 * Build: cc -std=c99 -O3 -DHIC_DOUBLE -I generated host_timing.c generated/hic_tick.c -lm */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "host_clock.h"
#ifdef HIC_DOUBLE
#include "hic_tick.h"
#else
#include "hic_tick_f32.h"
#endif
#include "hic_tick_replay.h"
#include "tick_io.h"

#ifndef HIC_TIMING_TICKS
#define HIC_TIMING_TICKS 1000000
#endif

static uint64_t rng_state = 0x9E3779B97F4A7C15ULL;
static uint64_t next_u64(void) {
  rng_state ^= rng_state << 13;
  rng_state ^= rng_state >> 7;
  rng_state ^= rng_state << 17;
  return rng_state;
}
static double uniform(void) { return (double)(next_u64() >> 11) * (1.0 / 9007199254740992.0); } /* [0, 1) */


static int cmp_u32(const void *a, const void *b) {
  uint32_t x = *(const uint32_t *)a, y = *(const uint32_t *)b;
  return (x > y) - (x < y);
}

static void report(const char *what, uint32_t *t, size_t n) {
  qsort(t, n, sizeof *t, cmp_u32);
  size_t i999 = (size_t)((double)n * 0.999);
  if (i999 >= n) i999 = n - 1;
  printf("%s %zu %u %u %u\n", what, n, (unsigned)t[n / 2], (unsigned)t[i999], (unsigned)t[n - 1]);
}

static uint32_t all_t[HIC_TIMING_TICKS], rec_t[HIC_TIMING_TICKS / 2 + 1], rnd_t[HIC_TIMING_TICKS / 2 + 1],
    clock_t_[HIC_TIMING_TICKS / 10 + 1];

int main(void) {
  static casadi_real in[HIC_REPLAY_N_IN_TOTAL], saved[HIC_REPLAY_N_IN_TOTAL];
  static casadi_real res_buf[HIC_REPLAY_N_OUT_TOTAL];
  static casadi_real xs[HIC_REPLAY_NXS], xs_next[HIC_REPLAY_NXS];
  const casadi_real *arg[hic_tick_SZ_ARG];
  casadi_real *res[hic_tick_SZ_RES];
  int i;
  long k;
  size_t n_rec = 0, n_rnd = 0, not_finite = 0, faulted = 0;
  casadi_real seq = 0;
  hic_tick_io(in, arg, res_buf, res, xs, xs_next);
  for (k = 0; k < HIC_TIMING_TICKS / 10; ++k) { /* the clock's own cost */
    uint64_t t0 = now_ns(), t1 = now_ns();
    clock_t_[k] = (uint32_t)(t1 - t0);
  }
  for (k = 0; k < HIC_TIMING_TICKS; ++k) {
    int random_tick = (int)(k & 1);
    const float *row = hic_replay[(k / 2) % HIC_REPLAY_TICKS];
    uint64_t t0, t1;
    for (i = 0; i < HIC_REPLAY_FIELDS; ++i) in[hic_replay_offset[i]] = (casadi_real)row[i];
    seq = (seq >= 65535) ? 0 : seq + 1; /* the sensor counter advances every tick, modulo 2^16 */
    in[hic_replay_offset[HIC_REPLAY_FIELDS - 3]] = seq;
    in[hic_replay_offset[HIC_REPLAY_FIELDS - 2]] = 0; /* no reset */
    if (random_tick) {
      memcpy(saved, in, sizeof in);
      for (i = 0; i < 3; ++i) in[i] += (casadi_real)(2.0 * uniform() - 1.0);
      for (i = 3; i < 6; ++i) in[i] += (casadi_real)(10.0 * uniform() - 5.0);
      for (i = 6; i < HIC_REPLAY_FIELDS - 3; ++i)
        in[hic_replay_offset[i]] *= (casadi_real)(0.5 + uniform());
      if ((next_u64() & 3) == 0) in[hic_replay_offset[HIC_REPLAY_FIELDS - 2]] = 1; /* reset */
      if ((next_u64() & 7) == 0) {
        static const double bad[3] = {NAN, INFINITY, -INFINITY};
        size_t entry = (size_t)(next_u64() % (HIC_REPLAY_N_IN_TOTAL + HIC_REPLAY_NXS));
        casadi_real v = (casadi_real)bad[next_u64() % 3];
        if (entry < HIC_REPLAY_N_IN_TOTAL) in[entry] = v; else xs[entry - HIC_REPLAY_N_IN_TOTAL] = v;
      }
    }
    t0 = now_ns();
    hic_tick(arg, res, 0, 0, 0);
    t1 = now_ns();
    all_t[k] = (uint32_t)(t1 - t0);
    if (random_tick) {
      rnd_t[n_rnd++] = all_t[k];
      memcpy(in, saved, sizeof in);
    } else {
      rec_t[n_rec++] = all_t[k];
    }
    for (i = 0; i < HIC_REPLAY_NTAU; ++i) not_finite += !isfinite(res[0][i]);
    faulted += ((int)res[HIC_REPLAY_FAULT_OUTPUT][0] & 1) != 0;
    for (i = 0; i < HIC_REPLAY_NXS; ++i) not_finite += !isfinite(xs_next[i]);
    memcpy(xs, xs_next, sizeof xs);
  }
  printf("real %d\n", (int)sizeof(casadi_real));
  report("recorded", rec_t, n_rec);
  report("random", rnd_t, n_rnd);
  report("all", all_t, (size_t)HIC_TIMING_TICKS);
  report("clock", clock_t_, (size_t)(HIC_TIMING_TICKS / 10));
  printf("invalid %zu\n", faulted);
  printf("not_finite %zu\n", not_finite);
  printf("%s\n", not_finite == 0 ? "OK" : "FAIL");
  return not_finite == 0 ? 0 : 1;
}
