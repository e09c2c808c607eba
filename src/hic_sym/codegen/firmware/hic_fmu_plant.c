/* hic_sym: the arm's plant as the model of the FMI 2.0 wrapper hic_fmu.c (C99): its rigid-body
 * dynamics (and its joints' friction, if it has some) against the compliant wall, as the package's
 * device loop steps it between ticks (hic_sym.sim.device.run).
 *
 * The state xs is s = (q, dq), the parameters q0, dq0 at the start (and on every set before
 * initialization). Each fmi2DoStep of m h (a whole number m >= 1 of the parameter h) is m calls of
 * hic_plant_step: one classical RK4 step of h each, the input torque tau held over the step, the wall
 * (y_wall, K_e, B_e) acting at every stage. The outputs are read at the state: q, dq, and
 * hic_plant_sense's F_e (the force the hand exerts on the wall, what the tick's force sensor reads)
 * and x (the hand), with the wall's parameters as they are now. A non-finite input or parameter, a
 * negative K_e or B_e, or h outside (0, 1] s refuses the step (fmi2Error, logged), and so does a state that is no longer finite (the plant diverged):
 * either way the state stays where the step began. scratch[] holds the next state and the step's start. */
#include <math.h>
#include <string.h>

#include "hic_fmu.h"

const char* hic_model_check(void) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  if (hic_plant_sense_work(&sz_arg, &sz_res, &sz_iw, &sz_w) != 0 || sz_arg > HIC_FMU_SZ_ARG ||
      sz_res > HIC_FMU_SZ_RES || sz_iw > HIC_FMU_SZ_IW || sz_w > HIC_FMU_SZ_W)
    return "hic_plant_sense's work sizes differ from its header";
  if (hic_plant_step_work(&sz_arg, &sz_res, &sz_iw, &sz_w) != 0 || sz_arg > HIC_FMU_SZ_ARG ||
      sz_res > HIC_FMU_SZ_RES || sz_iw > HIC_FMU_SZ_IW || sz_w > HIC_FMU_SZ_W)
    return "hic_plant_step's work sizes differ from its header";
  return NULL;
}

void hic_model_start(HicInstance* h) {
  memcpy(h->s.xs, h->s.in + HIC_FMU_VR_S0, sizeof h->s.xs); /* s = (q0, dq0) */
}

static void hic_clear(HicInstance* h) {
  int i;
  for (i = 0; i < HIC_FMU_SZ_ARG; ++i) h->arg[i] = NULL;
  for (i = 0; i < HIC_FMU_SZ_RES; ++i) h->res[i] = NULL;
}

/* q, dq, F_e and x at the state, under the wall's parameters as they are (a master that takes the
 * wall away between steps reads no force from then on, as the device loop's sensor) */
void hic_model_outputs(HicInstance* h) {
  hic_clear(h);
  h->arg[0] = h->s.xs;
  h->arg[1] = h->s.in + HIC_FMU_VR_WALL;
  h->res[0] = h->s.out + HIC_FMU_OUT_F_E;
  h->res[1] = h->s.out + HIC_FMU_OUT_X; /* res[2], the plant's energy: not an output */
  memcpy(h->s.out, h->s.xs, sizeof h->s.xs);
  if (hic_plant_sense(h->arg, h->res, h->iw, h->w, 0) != 0) hic_log(h, fmi2Error, "logStatusError", "hic_plant_sense returned an error");
}

/* the inputs and parameters a step uses, each finite, the wall's K_e, B_e >= 0 and h in (0, HIC_FMU_H_HI] */
static int hic_valid(const HicInstance* h) {
  int i;
  for (i = 0; i < HIC_FMU_VR_S0; ++i) {
    double v = (double)h->s.in[i];
    const char* need = NULL;
    if (!isfinite(v)) {
      need = "a finite number";
    } else if ((i == HIC_FMU_VR_WALL + 1 || i == HIC_FMU_VR_WALL + 2) && v < 0.0) {
      need = "a number >= 0";
    } else if (i == HIC_FMU_VR_H && !(v > 0.0 && v <= HIC_FMU_H_HI)) {
      need = "a step in (0, 1] s";
    }
    if (need != NULL) {
      hic_log(h, fmi2Error, "logStatusError", "fmi2DoStep refused: %s = %.17g must be %s", hic_fmu_in_name[i], v, need);
      return 0;
    }
  }
  return 1;
}

/* m = step / h RK4 steps of h (within a relative 1e-6 of a whole number, as the tick takes dt) */
fmi2Status hic_model_step(HicInstance* h, double step) {
  double dt = (double)h->s.in[HIC_FMU_VR_H], m;
  long k, count;
  int i;
  if (!hic_valid(h)) return fmi2Error;
  m = floor(step / dt + 0.5);
  if (!(m >= 1.0 && m <= 1e9 && fabs(step - m * dt) <= 1e-6 * step)) {
    hic_log(h, fmi2Error, "logStatusError",
            "communicationStepSize %.17g s is not a whole number of the plant's steps h = %.17g s", step, dt);
    return fmi2Error;
  }
  count = (long)m;
  memcpy(h->scratch + HIC_FMU_NXS, h->s.xs, sizeof h->s.xs);
  for (k = 0; k < count; ++k) {
    hic_clear(h);
    h->arg[0] = h->s.xs;
    h->arg[1] = h->s.in + HIC_FMU_VR_TAU;
    h->arg[2] = h->s.in + HIC_FMU_VR_WALL;
    h->arg[3] = h->s.in + HIC_FMU_VR_H;
    h->res[0] = h->scratch;
    if (hic_plant_step(h->arg, h->res, h->iw, h->w, 0) != 0) {
      hic_log(h, fmi2Error, "logStatusError", "hic_plant_step returned an error");
      return fmi2Error;
    }
    for (i = 0; i < HIC_FMU_NXS; ++i) {
      if (!isfinite((double)h->scratch[i])) {
        hic_log(h, fmi2Error, "logStatusError",
                "the plant diverged: its state is not finite at t = %.17g s (h too coarse for the wall, or the torque too large)",
                h->s.time + (double)(k + 1) * dt);
        memcpy(h->s.xs, h->scratch + HIC_FMU_NXS, sizeof h->s.xs); /* back at the step's start */
        return fmi2Error;
      }
    }
    memcpy(h->s.xs, h->scratch, sizeof h->s.xs);
  }
  return fmi2OK;
}
