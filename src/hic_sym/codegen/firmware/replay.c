/* hic_sym: replay a recorded sequence of controller ticks through hic_tick and print each tick's
 * torque, fault bits and latch, as the bit patterns of the floats (exact, no printf of floats).
 * Built for the host (stdio) or, with -DHIC_TARGET, for a Cortex-M4F under QEMU (semihosting, and
 * the cycles of each tick from SysTick). With -DHIC_DOUBLE it runs the double build instead; with
 * -DHIC_TANK the energy tank is on (tank = 1, E_t0 = HIC_TANK_E_T0 of the default E_t_max = 0.3 J:
 * its scaling is 0.5 at the start and acts over the replay). */
#include <math.h>
#include <stdint.h>
#include <string.h>
#ifdef HIC_DOUBLE
#include "hic_tick.h"
#else
#include "hic_tick_f32.h"
#endif
#include "hic_tick_replay.h"
#include "tick_io.h"
#ifndef HIC_TANK_E_T0
#define HIC_TANK_E_T0 0.06f
#endif

#ifndef HIC_TARGET
#include <stdio.h>
static void out(const char *s) { fputs(s, stdout); }
static unsigned long ticks_now(void) { return 0; }
static void ticks_start(void) {}
static void finish(int code) { (void)code; }
static unsigned long calibrate(void) { return 0; }
#else
#include "cortex_m.h"
static void out(const char *s) { semihost(0x04, (void *)s); } /* SYS_WRITE0 */
#endif

static void hex(char *dst, unsigned long v) {
  static const char digits[] = "0123456789abcdef";
  int i;
  for (i = 0; i < 8; ++i) dst[i] = digits[(v >> (28 - 4 * i)) & 0xF];
  dst[8] = 0;
}

static void out_real(casadi_real x) {
  char buf[20];
#ifdef HIC_DOUBLE
  float f = (float)x; /* the host double build is printed rounded to float, for the same format */
#else
  float f = x;
#endif
  uint32_t bits;
  memcpy(&bits, &f, sizeof bits);
  hex(buf, bits);
  out(buf);
  out(" ");
}

static void out_uint(unsigned long v) {
  char buf[12];
  hex(buf, v);
  out(buf);
  out(" ");
}

int main(void) {
  static casadi_real in[HIC_REPLAY_N_IN_TOTAL];
  static casadi_real res_buf[HIC_REPLAY_N_OUT_TOTAL];
  static casadi_real xs[HIC_REPLAY_NXS], xs_next[HIC_REPLAY_NXS];
  const casadi_real *arg[hic_tick_SZ_ARG];
  casadi_real *res[hic_tick_SZ_RES];
  int i, k;
  unsigned long calib;
  ticks_start();
  calib = calibrate();
  out("calib ");
  out_uint(calib);
  out("\n");
  /* every input from its default (the paper's gains), then the replayed entries each tick */
  hic_tick_io(in, arg, res_buf, res, xs, xs_next);
#ifdef HIC_TANK
  in[HIC_REPLAY_TANK_OFFSET] = 1;
  in[HIC_REPLAY_E_T0_OFFSET] = HIC_TANK_E_T0;
#endif
  for (k = 0; k < HIC_REPLAY_TICKS; ++k) {
    unsigned long t0, t1;
    for (i = 0; i < HIC_REPLAY_FIELDS; ++i) in[hic_replay_offset[i]] = (casadi_real)hic_replay[k][i];
    t0 = ticks_now();
    hic_tick(arg, res, 0, 0, 0);
    t1 = ticks_now();
    memcpy(xs, xs_next, sizeof xs);
    out("tick ");
    for (i = 0; i < HIC_REPLAY_NTAU; ++i) out_real(res[0][i]);
    out_real(res[HIC_REPLAY_FAULT_OUTPUT][0]);
    out_real(res[HIC_REPLAY_LATCHED_OUTPUT][0]);
    out_uint((t0 - t1) & 0xFFFFFF);
    out("\n");
  }
  out("OK\n");
  finish(0);
  return 0;
}
