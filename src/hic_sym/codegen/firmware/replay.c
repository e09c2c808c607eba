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
#else
static int semihost(int op, void *arg) {
  register int r0 __asm__("r0") = op;
  register void *r1 __asm__("r1") = arg;
  __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
  return r0;
}
static void out(const char *s) { semihost(0x04, (void *)s); } /* SYS_WRITE0 */
#define SYST_CSR (*(volatile unsigned long *)0xE000E010)
#define SYST_RVR (*(volatile unsigned long *)0xE000E014)
#define SYST_CVR (*(volatile unsigned long *)0xE000E018)
static void ticks_start(void) { SYST_RVR = 0xFFFFFF; SYST_CVR = 0; SYST_CSR = 5; }
static unsigned long ticks_now(void) { return SYST_CVR; }
static void finish(int code) {
  /* SYS_EXIT; on AArch32 its argument is the reason itself: ADP_Stopped_ApplicationExit, or
   * ADP_Stopped_RunTimeErrorUnknown (0x20023) for a failure */
  semihost(0x18, (void *)(code == 0 ? 0x20026UL : 0x20023UL));
}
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

/* a delay loop of a known number of instructions (subs + bne per iteration), for calibration */
static unsigned long calibrate(void) {
#ifdef HIC_TARGET
  unsigned long t0, t1;
  register unsigned long n __asm__("r0") = 100000;
  t0 = ticks_now();
  __asm__ volatile("1: subs %0, %0, #1\n bne 1b" : "+r"(n));
  t1 = ticks_now();
  return (t0 - t1) & 0xFFFFFF; /* SysTick counts down: counts for 200000 instructions */
#else
  return 0;
#endif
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
