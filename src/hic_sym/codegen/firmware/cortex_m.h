/* hic_sym: what the target programs (replay.c, pil.c) need of the Cortex-M4F under QEMU's mps2-an386:
 * semihosting calls (bkpt 0xAB; QEMU -semihosting-config enable=on,target=native), SysTick as a
 * counter and its calibration against a loop of a known instruction count, and the exit. */
#ifndef HIC_CORTEX_M_H
#define HIC_CORTEX_M_H

static int semihost(int op, void *arg) {
  register int r0 __asm__("r0") = op;
  register void *r1 __asm__("r1") = arg;
  __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
  return r0;
}

#define SYST_CSR (*(volatile unsigned long *)0xE000E010)
#define SYST_RVR (*(volatile unsigned long *)0xE000E014)
#define SYST_CVR (*(volatile unsigned long *)0xE000E018)
static void ticks_start(void) { SYST_RVR = 0xFFFFFF; SYST_CVR = 0; SYST_CSR = 5; }
static unsigned long ticks_now(void) { return SYST_CVR; }

/* a delay loop of a known number of instructions (subs + bne per iteration): the SysTick counts of
 * 200000 instructions (SysTick counts down, 24 bits) */
static unsigned long calibrate(void) {
  unsigned long t0, t1;
  register unsigned long n __asm__("r0") = 100000;
  t0 = ticks_now();
  __asm__ volatile("1: subs %0, %0, #1\n bne 1b" : "+r"(n));
  t1 = ticks_now();
  return (t0 - t1) & 0xFFFFFF;
}

static void finish(int code) {
  /* SYS_EXIT; on AArch32 its argument is the reason itself: ADP_Stopped_ApplicationExit, or
   * ADP_Stopped_RunTimeErrorUnknown (0x20023) for a failure */
  semihost(0x18, (void *)(code == 0 ? 0x20026UL : 0x20023UL));
}

#endif
