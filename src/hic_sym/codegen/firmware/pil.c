/* hic_sym: the processor-in-the-loop server. hic_tick runs here, its state (xs) kept here from tick
 * to tick; the host runs the plant and, each tick, sends the tick's inputs and reads its outputs.
 *
 * The channel is the program's stdin and stdout, raw little-endian bytes (exact: no float printed):
 * on the target, semihosting SYS_READ / SYS_WRITE on ":tt" (QEMU -semihosting-config
 * enable=on,target=native: the QEMU process's own stdin and stdout); built for the host (without
 * -DHIC_TARGET), stdio. The protocol (codegen.pil's TickLink speaks the other end):
 *   target -> host, once: 9 uint32: magic 0x50434948 ("HICP"), version 1, sizeof(casadi_real),
 *     the inputs' total entries, the outputs' total entries, the index of the input xs, the index
 *     of the output xs_next, the SysTick counts of 200000 instructions and those of an empty timed
 *     region (the clock's own cost, in every tick's counts; both 0 on the host);
 *   host -> target, a tick: uint32 1, then every input entry (casadi_real, in hic_tick's order and
 *     layout; the entries of xs are ignored: the state is the target's own);
 *   target -> host, its answer: every output entry (casadi_real), then uint32 SysTick counts of
 *     the hic_tick call (0 on the host);
 *   host -> target, a libm probe: uint32 3, uint32 n (at most 256), n casadi_real; target -> host:
 *     the sine and the cosine of each (2 n casadi_real: sinf, cosf of the build's C library, or sin
 *     and cos for the double build), to compare the two C libraries on the run's angles;
 *   host -> target, the end: uint32 2; target -> host: uint32 0x454E4F44 ("DONE"), the stack's
 *     high-water mark below the stack pointer at the hic_tick call (bytes), the same from the top of
 *     the stack (bytes), the bytes painted (0 on the host), then the program exits.
 * The stack: everything between the end of .bss and 64 bytes below main's stack pointer is painted
 * with a pattern before the first tick; at the end the lowest word no longer holding it is the
 * deepest the stack reached over the whole run (hic_tick is the deepest call main makes).
 * With -DHIC_DOUBLE the double build (hic_tick.c) runs instead. */
#include <math.h>
#include <stdint.h>
#include <string.h>
#ifdef HIC_DOUBLE
#include "hic_tick.h"
#else
#include "hic_tick_f32.h"
#endif

#define HIC_PIL_MAGIC 0x50434948UL
#define HIC_PIL_DONE 0x454E4F44UL
#define HIC_PAINT 0xA5C3A5C3UL
/* The arm's sizes, generated from its tick (codegen.pil.tick_sizes: -DHIC_PIL_N_IN=... -DHIC_PIL_N_OUT=...):
 * the entries of every input together and of every output together; the server refuses to start
 * (exit 1) on a tick of other sizes. The outputs' buffer also holds a libm probe's 2 x 256 values. */
#if !defined(HIC_PIL_N_IN) || !defined(HIC_PIL_N_OUT)
#error "build with -DHIC_PIL_N_IN and -DHIC_PIL_N_OUT, the tick's sizes (codegen.pil.tick_sizes)"
#endif
#define HIC_PIL_PROBE 256
#define HIC_PIL_RES (HIC_PIL_N_OUT > 2 * HIC_PIL_PROBE ? HIC_PIL_N_OUT : 2 * HIC_PIL_PROBE)

#ifdef HIC_TARGET
#include "cortex_m.h"
extern unsigned long _ebss, _estack;
static int fd_in, fd_out;
static void channel_open(void) {
  long a_in[3] = {(long)":tt", 0, 3}, a_out[3] = {(long)":tt", 4, 3}; /* modes "r" and "w" */
  fd_in = semihost(0x01, a_in);
  fd_out = semihost(0x01, a_out);
}
static int read_all(void *buf, int n) { /* SYS_READ returns the bytes not read; a pipe may give fewer */
  char *p = (char *)buf;
  while (n > 0) {
    long a[3] = {fd_in, (long)p, n};
    int left = semihost(0x06, a);
    if (left < 0 || left >= n) return -1; /* end of input or an error */
    p += n - left;
    n = left;
  }
  return 0;
}
static void write_all(const void *buf, int n) {
  long a[3] = {fd_out, (long)buf, n};
  semihost(0x05, a);
}
static unsigned long stack_pointer(void) {
  unsigned long sp;
  __asm__ volatile("mov %0, sp" : "=r"(sp));
  return sp;
}
static __attribute__((noinline)) unsigned long paint_stack(void) { /* the words painted */
  unsigned long *p = &_ebss, *top = (unsigned long *)(stack_pointer() - 64), n = 0;
  for (; p < top; ++p, ++n) *p = HIC_PAINT;
  return n;
}
static unsigned long lowest_touched(void) {
  unsigned long *p = &_ebss;
  while (*p == HIC_PAINT) ++p;
  return (unsigned long)p;
}
#else
#include <stdio.h>
static void channel_open(void) {}
static int read_all(void *buf, int n) { return fread(buf, 1, (size_t)n, stdin) == (size_t)n ? 0 : -1; }
static void write_all(const void *buf, int n) {
  fwrite(buf, 1, (size_t)n, stdout);
  fflush(stdout);
}
static unsigned long ticks_now(void) { return 0; }
static void ticks_start(void) {}
static unsigned long calibrate(void) { return 0; }
static void finish(int code) { (void)code; }
#endif

static void write_u32(uint32_t v) { write_all(&v, (int)sizeof v); }

static int libm_probe(casadi_real *buf) { /* in place: n angles in, 2 n values out (buf holds HIC_PIL_RES) */
  uint32_t n;
  int i;
  if (read_all(&n, (int)sizeof n) != 0 || n > HIC_PIL_PROBE) return -1;
  if (read_all(buf, (int)n * (int)sizeof(casadi_real)) != 0) return -1;
  for (i = (int)n - 1; i >= 0; --i) {
    casadi_real a = buf[i];
#ifdef HIC_DOUBLE
    buf[2 * i] = sin(a);
    buf[2 * i + 1] = cos(a);
#else
    buf[2 * i] = sinf(a);
    buf[2 * i + 1] = cosf(a);
#endif
  }
  write_all(buf, 2 * (int)n * (int)sizeof(casadi_real));
  return 0;
}

static int index_of(const char *name, int in) {
  int i, n = (int)(in ? hic_tick_n_in() : hic_tick_n_out());
  for (i = 0; i < n; ++i)
    if (strcmp(in ? hic_tick_name_in(i) : hic_tick_name_out(i), name) == 0) return i;
  return -1;
}

static int entries(int i, int in) {
  const casadi_int *sp = in ? hic_tick_sparsity_in(i) : hic_tick_sparsity_out(i);
  return (int)(sp[0] * sp[1]);
}

int main(void) {
  /* the harness's buffers and the tick's argument tables static: the stack's high-water mark is
     then the tick's and the few words the harness's own calls need */
  static casadi_real in[HIC_PIL_N_IN], res_buf[HIC_PIL_RES], xs[HIC_PIL_N_IN];
  static const casadi_real *arg[hic_tick_SZ_ARG];
  static casadi_real *res[hic_tick_SZ_RES];
  int i, n_in = 0, n_out = 0, i_xs = index_of("xs", 1), o_xs = index_of("xs_next", 0), nxs;
  unsigned long painted = 0, sp_call = 0;
  uint32_t cmd;
  channel_open();
  ticks_start();
  for (i = 0; i < (int)hic_tick_n_in(); ++i) n_in += entries(i, 1);
  for (i = 0; i < (int)hic_tick_n_out(); ++i) n_out += entries(i, 0);
  if (i_xs < 0 || o_xs < 0 || n_in != HIC_PIL_N_IN || n_out != HIC_PIL_N_OUT) {
    finish(1);
    return 1;
  }
  for (i = 0, n_in = 0; i < (int)hic_tick_n_in(); ++i) {
    arg[i] = in + n_in;
    n_in += entries(i, 1);
  }
  for (i = 0, n_out = 0; i < (int)hic_tick_n_out(); ++i) {
    res[i] = res_buf + n_out;
    n_out += entries(i, 0);
  }
  nxs = entries(i_xs, 1);
  arg[i_xs] = xs; /* the state is the target's: zero at the start (the tick starts from it) */
  {
    uint32_t hello[9];
    unsigned long e0, e1;
    hello[0] = HIC_PIL_MAGIC;
    hello[1] = 1;
    hello[2] = (uint32_t)sizeof(casadi_real);
    hello[3] = (uint32_t)n_in;
    hello[4] = (uint32_t)n_out;
    hello[5] = (uint32_t)i_xs;
    hello[6] = (uint32_t)o_xs;
    hello[7] = (uint32_t)calibrate();
    e0 = ticks_now();
    e1 = ticks_now();
    hello[8] = (uint32_t)((e0 - e1) & 0xFFFFFF);
    write_all(hello, (int)sizeof hello);
  }
#ifdef HIC_TARGET
  painted = paint_stack();
  sp_call = stack_pointer();
#endif
  while (read_all(&cmd, (int)sizeof cmd) == 0 && (cmd == 1 || cmd == 3)) {
    unsigned long t0, t1;
    uint32_t counts;
    if (cmd == 3) {
      if (libm_probe(res_buf) != 0) break;
      continue;
    }
    if (read_all(in, n_in * (int)sizeof(casadi_real)) != 0) break;
    t0 = ticks_now();
    hic_tick(arg, res, 0, 0, 0);
    t1 = ticks_now();
    counts = (uint32_t)((t0 - t1) & 0xFFFFFF); /* SysTick counts down */
    memcpy(xs, res[o_xs], (size_t)nxs * sizeof(casadi_real)); /* xs_next, also sent below */
    write_all(res_buf, n_out * (int)sizeof(casadi_real));
    write_u32(counts);
  }
  {
    uint32_t done[4] = {HIC_PIL_DONE, 0, 0, 0};
#ifdef HIC_TARGET
    unsigned long low = lowest_touched();
    done[1] = (uint32_t)(sp_call - low);
    done[2] = (uint32_t)((unsigned long)&_estack - low);
    done[3] = (uint32_t)(painted * sizeof(unsigned long));
#endif
    (void)painted;
    (void)sp_call;
    write_all(done, (int)sizeof done);
  }
  finish(cmd == 2 ? 0 : 1);
  return cmd == 2 ? 0 : 1;
}
