/* hic_sym: the host programs' monotonic clock (horizon_floor.c, host_timing.c), in ns.
 * Include after <stdint.h> and <time.h>. */
#ifndef HIC_HOST_CLOCK_H
#define HIC_HOST_CLOCK_H

static uint64_t now_ns(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (uint64_t)ts.tv_sec * 1000000000ULL + (uint64_t)ts.tv_nsec;
}

#endif
