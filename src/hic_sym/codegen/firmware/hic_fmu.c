/* hic_sym: the FMI 2.0 co-simulation wrapper around the generated device tick hic_tick (C99).
 *
 * One instance owns the tick's state xs (internal), the flat array of the tick's inputs (every input
 * and parameter of modelDescription.xml is one entry of it: its value reference is its position) and
 * the tick's outputs. Each fmi2DoStep whose communication step equals the parameter dt is one call of
 * hic_tick; any other step is refused (fmi2Error, logged): the tick's filter and rate limit are
 * designed for dt. Nothing is allocated after fmi2Instantiate except by fmi2GetFMUstate (a copy of the
 * state, freed by fmi2FreeFMUstate); fmi2DoStep allocates nothing.
 *
 * The sizes, value references, start values and the GUID come from hic_fmu_config.h, written by
 * hic_sym.codegen.fmu with the tick's sources. The FMI headers are the Modelica Association's FMI 2.0
 * headers (2-clause BSD licence) as fmpy ships them. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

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
  int initialized; /* fmi2ExitInitializationMode called: doStep allowed, dt fixed */
  int terminated;  /* fmi2Terminate called: doStep refused until fmi2Reset */
  HicState s;
  hic_real seq; /* F_seq as the tick reads it (modulo 2^16, as sim.device.Device.tick takes it) */
  const hic_real* arg[hic_tick_SZ_ARG];
  hic_real* res[hic_tick_SZ_RES];
  casadi_int iw[hic_tick_SZ_IW + 1];
  hic_real w[hic_tick_SZ_W + 1];
} HicInstance;

static void hic_log(const HicInstance* h, fmi2Status status, const char* category, const char* fmt, ...) {
  char msg[512];
  va_list ap;
  if (h == NULL || h->cb.logger == NULL || (status == fmi2OK && !h->logging)) return;
  char safe[2 * sizeof msg];
  size_t i, k = 0;
  va_start(ap, fmt);
  vsnprintf(msg, sizeof msg, fmt, ap);
  va_end(ap);
  /* the logger formats its message (fmpy's does): every % of ours (a caller's GUID or name may hold
   * one) is written %%, so the message is printed as it is and nothing is read from the stack */
  for (i = 0; msg[i] != '\0' && k + 2 < sizeof safe; ++i) {
    if (msg[i] == '%') safe[k++] = '%';
    safe[k++] = msg[i];
  }
  safe[k] = '\0';
  h->cb.logger(h->cb.componentEnvironment, h->name, status, category, safe);
}

static void hic_start(HicInstance* h) {
  int i;
  h->s.time = 0.0;
  for (i = 0; i < HIC_FMU_N_IN; ++i) h->s.in[i] = (hic_real)hic_fmu_start[i];
  for (i = 0; i < HIC_FMU_NXS; ++i) h->s.xs[i] = 0;
  for (i = 0; i < HIC_FMU_N_OUT; ++i) h->s.out[i] = 0;
  h->initialized = 0;
  h->terminated = 0;
}

/* every call on an instance needs one (FMI leaves a NULL component undefined: refused here) */
#define HIC_NEED(p) \
  do {              \
    if ((p) == NULL) return fmi2Error; \
  } while (0)

/* where each argument and result of hic_tick points: into in[], xs, out[] (fixed at instantiation) */
static void hic_wire(HicInstance* h) {
  int i;
  for (i = 0; i < hic_tick_SZ_ARG; ++i) h->arg[i] = NULL;
  for (i = 0; i < hic_tick_SZ_RES; ++i) h->res[i] = NULL;
  for (i = 0; i < HIC_FMU_N_IN_ARGS; ++i) h->arg[i] = h->s.in + hic_fmu_in_offset[i];
  h->arg[HIC_FMU_SEQ_ARG] = &h->seq;
  h->arg[HIC_FMU_XS_ARG] = h->s.xs;
  for (i = 0; i < HIC_FMU_N_OUT_ARGS; ++i) h->res[i] = h->s.out + hic_fmu_out_offset[i]; /* xs_next too */
}

FMI2_Export const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
FMI2_Export const char* fmi2GetVersion(void) { return fmi2Version; }

FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                                           const fmi2String categories[]) {
  (void)nCategories;
  (void)categories;
  HIC_NEED(c);
  ((HicInstance*)c)->logging = loggingOn ? 1 : 0;
  return fmi2OK;
}

FMI2_Export fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                          fmi2String fmuResourceLocation, const fmi2CallbackFunctions* functions,
                                          fmi2Boolean visible, fmi2Boolean loggingOn) {
  HicInstance* h;
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  (void)fmuResourceLocation;
  (void)visible;
  if (functions == NULL || functions->allocateMemory == NULL || functions->freeMemory == NULL) return NULL;
  h = (HicInstance*)functions->allocateMemory(1, sizeof(HicInstance));
  if (h == NULL) return NULL;
  h->cb = *functions;
  snprintf(h->name, HIC_NAME_LEN, "%s", instanceName ? instanceName : "hic_tick");
  h->logging = loggingOn ? 1 : 0;
  if (fmuType != fmi2CoSimulation) {
    hic_log(h, fmi2Error, "logStatusError", "this FMU is for co-simulation only (fmuType %d)", (int)fmuType);
  } else if (fmuGUID == NULL || strcmp(fmuGUID, HIC_FMU_GUID) != 0) {
    hic_log(h, fmi2Error, "logStatusError", "GUID %s is not this FMU's %s", fmuGUID ? fmuGUID : "(null)", HIC_FMU_GUID);
  } else if (hic_tick_work(&sz_arg, &sz_res, &sz_iw, &sz_w) != 0 || sz_arg > hic_tick_SZ_ARG ||
             sz_res > hic_tick_SZ_RES || sz_iw > hic_tick_SZ_IW || sz_w > hic_tick_SZ_W) {
    hic_log(h, fmi2Error, "logStatusError", "hic_tick's work sizes differ from its header");
  } else {
    hic_start(h);
    hic_wire(h);
    return h;
  }
  functions->freeMemory(h);
  return NULL;
}

FMI2_Export void fmi2FreeInstance(fmi2Component c) {
  HicInstance* h = (HicInstance*)c;
  if (h != NULL) h->cb.freeMemory(h);
}

FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                                           fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
  (void)toleranceDefined;
  (void)tolerance;
  (void)stopTimeDefined;
  (void)stopTime;
  HIC_NEED(c);
  ((HicInstance*)c)->s.time = startTime;
  return fmi2OK;
}

FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
  HIC_NEED(c);
  return fmi2OK;
}

FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
  HIC_NEED(c);
  ((HicInstance*)c)->initialized = 1;
  return fmi2OK;
}

FMI2_Export fmi2Status fmi2Terminate(fmi2Component c) {
  HIC_NEED(c);
  ((HicInstance*)c)->terminated = 1;
  return fmi2OK;
}

FMI2_Export fmi2Status fmi2Reset(fmi2Component c) {
  HIC_NEED(c);
  hic_start((HicInstance*)c); /* the start values, xs at zeros (unlatched), the outputs at zeros */
  return fmi2OK;
}

static fmi2Status hic_bad_vr(const HicInstance* h, const char* what, fmi2ValueReference vr) {
  hic_log(h, fmi2Error, "logStatusError", "%s: value reference %u is not one of this FMU's", what, (unsigned)vr);
  return fmi2Error;
}

FMI2_Export fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
  HicInstance* h = (HicInstance*)c;
  size_t i;
  HIC_NEED(c);
  if (nvr > 0 && (vr == NULL || value == NULL)) return fmi2Error;
  for (i = 0; i < nvr; ++i) {
    if (vr[i] < HIC_FMU_N_IN) {
      value[i] = (fmi2Real)h->s.in[vr[i]];
    } else if (vr[i] < HIC_FMU_VR_OUT + HIC_FMU_N_REAL_OUT) {
      value[i] = (fmi2Real)h->s.out[hic_fmu_out_var[vr[i] - HIC_FMU_VR_OUT]];
    } else {
      return hic_bad_vr(h, "fmi2GetReal", vr[i]);
    }
  }
  return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
  HicInstance* h = (HicInstance*)c;
  size_t i;
  HIC_NEED(c);
  if (nvr > 0 && (vr == NULL || value == NULL)) return fmi2Error;
  for (i = 0; i < nvr; ++i) {
    if (vr[i] != HIC_FMU_VR_FAULT) return hic_bad_vr(h, "fmi2GetInteger", vr[i]);
    value[i] = (fmi2Integer)h->s.out[hic_fmu_out_var[HIC_FMU_VR_FAULT - HIC_FMU_VR_OUT]];
  }
  return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
  HicInstance* h = (HicInstance*)c;
  size_t i;
  HIC_NEED(c);
  if (nvr > 0 && (vr == NULL || value == NULL)) return fmi2Error;
  for (i = 0; i < nvr; ++i) {
    if (vr[i] != HIC_FMU_VR_LATCHED) return hic_bad_vr(h, "fmi2GetBoolean", vr[i]);
    value[i] = h->s.out[hic_fmu_out_var[HIC_FMU_VR_LATCHED - HIC_FMU_VR_OUT]] != 0 ? fmi2True : fmi2False;
  }
  return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
  (void)value;
  return nvr ? hic_bad_vr((HicInstance*)c, "fmi2GetString", vr[0]) : fmi2OK;
}

/* any value is taken, in its range or not: the tick decides (an invalid one latches, SR-5) */
FMI2_Export fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
  HicInstance* h = (HicInstance*)c;
  size_t i;
  HIC_NEED(c);
  if (nvr > 0 && (vr == NULL || value == NULL)) return fmi2Error;
  for (i = 0; i < nvr; ++i) { /* every reference first: a refused call writes nothing */
    if (vr[i] >= HIC_FMU_N_IN) return hic_bad_vr(h, "fmi2SetReal (an input or a parameter)", vr[i]);
    if (vr[i] == HIC_FMU_VR_DT && h->initialized) {
      hic_log(h, fmi2Error, "logStatusError", "dt is a fixed parameter: set it before initialization");
      return fmi2Error;
    }
  }
  for (i = 0; i < nvr; ++i) h->s.in[vr[i]] = (hic_real)value[i];
  return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
  (void)value;
  return nvr ? hic_bad_vr((HicInstance*)c, "fmi2SetInteger", vr[0]) : fmi2OK;
}

FMI2_Export fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
  (void)value;
  return nvr ? hic_bad_vr((HicInstance*)c, "fmi2SetBoolean", vr[0]) : fmi2OK;
}

FMI2_Export fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
  (void)value;
  return nvr ? hic_bad_vr((HicInstance*)c, "fmi2SetString", vr[0]) : fmi2OK;
}

FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* FMUstate) {
  HicInstance* h = (HicInstance*)c;
  HicState* s;
  HIC_NEED(c);
  HIC_NEED(FMUstate);
  s = (HicState*)*FMUstate;
  if (s == NULL) s = (HicState*)h->cb.allocateMemory(1, sizeof(HicState));
  if (s == NULL) {
    hic_log(h, fmi2Error, "logStatusError", "fmi2GetFMUstate: out of memory");
    return fmi2Error;
  }
  *s = h->s;
  *FMUstate = s;
  return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
  HicInstance* h = (HicInstance*)c;
  HIC_NEED(c);
  if (FMUstate == NULL) {
    hic_log(h, fmi2Error, "logStatusError", "fmi2SetFMUstate: no state given");
    return fmi2Error;
  }
  h->s = *(const HicState*)FMUstate;
  return fmi2OK;
}

FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* FMUstate) {
  HicInstance* h = (HicInstance*)c;
  HIC_NEED(c);
  if (FMUstate != NULL && *FMUstate != NULL) {
    h->cb.freeMemory(*FMUstate);
    *FMUstate = NULL;
  }
  return fmi2OK;
}

static fmi2Status hic_unsupported(fmi2Component c, const char* what) {
  hic_log((HicInstance*)c, fmi2Error, "logStatusError", "%s is not supported by this FMU", what);
  return fmi2Error;
}

FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t* size) {
  (void)FMUstate;
  (void)size;
  return hic_unsupported(c, "fmi2SerializedFMUstateSize");
}

FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                             size_t size) {
  (void)FMUstate;
  (void)serializedState;
  (void)size;
  return hic_unsupported(c, "fmi2SerializeFMUstate");
}

FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                               fmi2FMUstate* FMUstate) {
  (void)serializedState;
  (void)size;
  (void)FMUstate;
  return hic_unsupported(c, "fmi2DeSerializeFMUstate");
}

FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                                    size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                                    const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
  (void)vUnknown_ref;
  (void)nUnknown;
  (void)vKnown_ref;
  (void)nKnown;
  (void)dvKnown;
  (void)dvUnknown;
  return hic_unsupported(c, "fmi2GetDirectionalDerivative");
}

FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                   const fmi2Integer order[], const fmi2Real value[]) {
  (void)vr;
  (void)nvr;
  (void)order;
  (void)value;
  return hic_unsupported(c, "fmi2SetRealInputDerivatives");
}

FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                    const fmi2Integer order[], fmi2Real value[]) {
  (void)vr;
  (void)nvr;
  (void)order;
  (void)value;
  return hic_unsupported(c, "fmi2GetRealOutputDerivatives");
}

/* one tick: dt must be the communication step, rounded as dt is (float32: to a float), within a
 * relative 1e-6 (a time grid's rounding: steps taken as differences of times near 1e4 s are off by
 * 2e-9 relative; 1e-6 of 1 ms is 1 ns) */
FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                                  fmi2Boolean noSetFMUStatePriorToCurrentCommunicationPoint) {
  HicInstance* h = (HicInstance*)c;
  double dt, seq;
  (void)noSetFMUStatePriorToCurrentCommunicationPoint;
  HIC_NEED(c);
  if (!h->initialized || h->terminated) {
    hic_log(h, fmi2Error, "logStatusError", "fmi2DoStep %s", h->terminated ? "after fmi2Terminate (fmi2Reset first)"
                                                                           : "before fmi2ExitInitializationMode");
    return fmi2Error;
  }
  dt = (double)h->s.in[HIC_FMU_VR_DT];
  seq = (double)h->s.in[HIC_FMU_VR_SEQ];
  /* a valid dt (in TICK_RANGES['dt']) must be the step; an invalid one reaches the tick, which latches (SR-5) */
  if (dt > HIC_FMU_DT_LO && dt <= HIC_FMU_DT_HI && !(fabs((double)(hic_real)communicationStepSize - dt) <= 1e-6 * dt)) {
    hic_log(h, fmi2Error, "logStatusError",
            "communicationStepSize %.17g s is not the tick's dt = %.17g s: each doStep is one tick", communicationStepSize, dt);
    return fmi2Error;
  }
  /* the sensor's counter modulo 2^16, a whole number only (anything else reaches the tick as it is) */
  if (isfinite(seq) && floor(seq) == seq) {
    seq = fmod(seq, HIC_FMU_SEQ_MODULUS);
    if (seq < 0.0) seq += HIC_FMU_SEQ_MODULUS;
  }
  h->seq = (hic_real)seq;
  if (hic_tick(h->arg, h->res, h->iw, h->w, 0) != 0) {
    hic_log(h, fmi2Error, "logStatusError", "hic_tick returned an error");
    return fmi2Error;
  }
  memcpy(h->s.xs, h->s.out + hic_fmu_out_offset[HIC_FMU_XS_RES], sizeof h->s.xs); /* the next tick's state */
  h->s.time = currentCommunicationPoint + communicationStepSize;
  return fmi2OK;
}

FMI2_Export fmi2Status fmi2CancelStep(fmi2Component c) { return hic_unsupported(c, "fmi2CancelStep"); }

FMI2_Export fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status* value) {
  (void)s;
  (void)value;
  return hic_unsupported(c, "fmi2GetStatus");
}

FMI2_Export fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real* value) {
  HicInstance* h = (HicInstance*)c;
  HIC_NEED(c);
  HIC_NEED(value);
  if (s == fmi2LastSuccessfulTime) {
    *value = h->s.time;
    return fmi2OK;
  }
  return hic_unsupported(c, "fmi2GetRealStatus (other than fmi2LastSuccessfulTime)");
}

FMI2_Export fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer* value) {
  (void)s;
  (void)value;
  return hic_unsupported(c, "fmi2GetIntegerStatus");
}

FMI2_Export fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean* value) {
  (void)s;
  (void)value;
  return hic_unsupported(c, "fmi2GetBooleanStatus");
}

FMI2_Export fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String* value) {
  (void)s;
  (void)value;
  return hic_unsupported(c, "fmi2GetStringStatus");
}
