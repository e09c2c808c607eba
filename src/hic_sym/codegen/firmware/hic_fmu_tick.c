/* hic_sym: the device tick hic_tick as the model of the FMI 2.0 wrapper hic_fmu.c (C99).
 *
 * The tick's state xs is internal, zeros at the start (unlatched; the filter starts at the first
 * reading, the torque ramps from 0). Each fmi2DoStep whose communication step equals the parameter dt
 * is one call of hic_tick; any other step is refused (fmi2Error, logged): the tick's filter and rate
 * limit are designed for dt. The tick's outputs (tau, F_f, fault, latched among them) are kept in
 * out[] from one step to the next. */
#include <math.h>
#include <string.h>

#include "hic_fmu.h"

const char* hic_model_check(void) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  if (hic_tick_work(&sz_arg, &sz_res, &sz_iw, &sz_w) != 0 || sz_arg > HIC_FMU_SZ_ARG || sz_res > HIC_FMU_SZ_RES ||
      sz_iw > HIC_FMU_SZ_IW || sz_w > HIC_FMU_SZ_W)
    return "hic_tick's work sizes differ from its header";
  return NULL;
}

void hic_model_start(HicInstance* h) {
  int i;
  for (i = 0; i < HIC_FMU_NXS; ++i) h->s.xs[i] = 0;
}

void hic_model_outputs(HicInstance* h) { (void)h; } /* the last tick's, in out[] */

/* where each argument and result of hic_tick points: into in[], xs, out[] (F_seq: the counter taken) */
static void hic_wire(HicInstance* h) {
  int i;
  for (i = 0; i < HIC_FMU_SZ_ARG; ++i) h->arg[i] = NULL;
  for (i = 0; i < HIC_FMU_SZ_RES; ++i) h->res[i] = NULL;
  for (i = 0; i < HIC_FMU_N_IN_ARGS; ++i) h->arg[i] = h->s.in + hic_fmu_in_offset[i];
  h->arg[HIC_FMU_SEQ_ARG] = &h->scratch[0];
  h->arg[HIC_FMU_XS_ARG] = h->s.xs;
  for (i = 0; i < HIC_FMU_N_OUT_ARGS; ++i) h->res[i] = h->s.out + hic_fmu_out_offset[i]; /* xs_next too */
}

/* one tick: dt must be the communication step, rounded as dt is (float32: to a float), within a
 * relative 1e-6 (a time grid's rounding: steps taken as differences of times near 1e4 s are off by
 * 2e-9 relative; 1e-6 of 1 ms is 1 ns) */
fmi2Status hic_model_step(HicInstance* h, double step) {
  double dt = (double)h->s.in[HIC_FMU_VR_DT], seq = (double)h->s.in[HIC_FMU_VR_SEQ];
  /* a valid dt (in TICK_RANGES['dt']) must be the step; an invalid one reaches the tick, which latches (SR-5) */
  if (dt > HIC_FMU_DT_LO && dt <= HIC_FMU_DT_HI && !(fabs((double)(hic_real)step - dt) <= 1e-6 * dt)) {
    hic_log(h, fmi2Error, "logStatusError",
            "communicationStepSize %.17g s is not the tick's dt = %.17g s: each doStep is one tick", step, dt);
    return fmi2Error;
  }
  /* the sensor's counter modulo 2^16, a whole number only (anything else reaches the tick as it is) */
  if (isfinite(seq) && floor(seq) == seq) {
    seq = fmod(seq, HIC_FMU_SEQ_MODULUS);
    if (seq < 0.0) seq += HIC_FMU_SEQ_MODULUS;
  }
  h->scratch[0] = (hic_real)seq;
  hic_wire(h);
  if (hic_tick(h->arg, h->res, h->iw, h->w, 0) != 0) {
    hic_log(h, fmi2Error, "logStatusError", "hic_tick returned an error");
    return fmi2Error;
  }
  memcpy(h->s.xs, h->s.out + hic_fmu_out_offset[HIC_FMU_XS_RES], sizeof h->s.xs); /* the next tick's state */
  return fmi2OK;
}
