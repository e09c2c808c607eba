/* hic_sym: the FMI 2.0 co-simulation wrapper's instance (C99), shared by the wrapper hic_fmu.c and the
 * model it wraps: hic_fmu_tick.c (the device tick hic_tick) or hic_fmu_plant.c (the arm and its wall,
 * hic_plant_sense and hic_plant_step).
 *
 * Every input and parameter of modelDescription.xml is one entry of in[] (its value reference is its
 * position); the model's internal state is xs; the outputs live in out[] (output variable k, value
 * reference HIC_FMU_VR_OUT + k, is out[hic_fmu_out_var[k]]). The sizes, the tables and the GUID come
 * from hic_fmu_config.h, written by hic_sym.codegen.fmu with the model's generated sources. */
#ifndef HIC_FMU_H
#define HIC_FMU_H

#include "fmi2Functions.h"
#include "hic_fmu_config.h"

#define HIC_NAME_LEN 128

typedef struct {
  double time;
  hic_real in[HIC_FMU_N_IN];
  hic_real xs[HIC_FMU_NXS];
  hic_real out[HIC_FMU_N_OUT];
} HicState;

typedef struct {
  fmi2CallbackFunctions cb;
  char name[HIC_NAME_LEN];
  int logging;
  int initialized; /* fmi2ExitInitializationMode called: doStep allowed, fixed parameters fixed */
  int terminated;  /* fmi2Terminate called: doStep refused until fmi2Reset */
  HicState s;
  hic_real scratch[HIC_FMU_N_SCRATCH]; /* the model's own (the tick's counter, the plant's next state) */
  const hic_real* arg[HIC_FMU_SZ_ARG];
  hic_real* res[HIC_FMU_SZ_RES];
  casadi_int iw[HIC_FMU_SZ_IW + 1];
  hic_real w[HIC_FMU_SZ_W + 1];
} HicInstance;

/* a message to the importer's logger (an fmi2OK one only with logging on); every % of it is printed */
void hic_log(const HicInstance* h, fmi2Status status, const char* category, const char* fmt, ...);

/* what the model file defines */
const char* hic_model_check(void);                 /* NULL, or why the generated work sizes do not fit */
void hic_model_start(HicInstance* h);              /* xs from the start values in in[] (also on a set before initialization) */
void hic_model_outputs(HicInstance* h);            /* out[] up to date before an output is read */
fmi2Status hic_model_step(HicInstance* h, double step); /* one fmi2DoStep of the communication step */

#endif
