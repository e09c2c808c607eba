/* hic_sym: a minimal Cortex-M4F start for the replay firmware: vector table, .data and .bss set
 * up, the FPU enabled, main() called. Memory map of QEMU's mps2-an386 (see mps2_an386.ld). */
extern unsigned long _estack, _sidata, _sdata, _edata, _sbss, _ebss;
int main(void);

static void fault_handler(void) {
  for (;;) {
  }
}

void Reset_Handler(void) {
  unsigned long *src = &_sidata, *dst = &_sdata;
  while (dst < &_edata) *dst++ = *src++;
  for (dst = &_sbss; dst < &_ebss;) *dst++ = 0;
  (*(volatile unsigned long *)0xE000ED88) |= 0xFUL << 20; /* CPACR: CP10, CP11 full access */
  __asm__ volatile("dsb\n isb");
  main();
  for (;;) {
  }
}

__attribute__((section(".isr_vector"), used)) void (*const hic_vectors[16])(void) = {
    (void (*)(void))(&_estack), Reset_Handler, fault_handler, fault_handler, fault_handler, fault_handler,
    fault_handler, 0, 0, 0, 0, fault_handler, fault_handler, 0, fault_handler, fault_handler,
};
