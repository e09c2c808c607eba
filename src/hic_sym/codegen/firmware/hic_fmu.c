/* hic_sym: the FMI 2.0 co-simulation wrapper around a generated model (C99): the device tick
 * (hic_fmu_tick.c) or the arm's plant (hic_fmu_plant.c), whichever is compiled with it.
 *
 * One instance owns the model's internal state xs, the flat array of its inputs and parameters
 * (hic_fmu.h) and its outputs. The wrapper does what FMI asks of every model: instantiation (the GUID
 * checked, the importer's memory callbacks), the call sequence, the value references, the fixed
 * parameters, saving and restoring the state, reset; the model file does the step (fmi2DoStep is
 * hic_model_step) and the outputs. Nothing is allocated after fmi2Instantiate except by
 * fmi2GetFMUstate (a copy of the state, freed by fmi2FreeFMUstate); fmi2DoStep allocates nothing.
 *
 * The sizes, value references, start values and the GUID come from hic_fmu_config.h, written by
 * hic_sym.codegen.fmu with the model's sources. The FMI headers are the Modelica Association's FMI 2.0
 * headers (2-clause BSD licence) as fmpy ships them. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#define HIC_FMU_TABLES /* hic_fmu_config.h's tables are defined here, declared for the model file */
#include "hic_fmu.h"

/* a message to the importer's logger: the logger formats its message (fmpy's does), so every % of
 * ours (a caller's GUID or name may hold one) is written %%: it is printed as it is and nothing is
 * read from the stack */
void hic_log(const HicInstance* h, fmi2Status status, const char* category, const char* fmt, ...) {
  char msg[512];
  va_list ap;
  if (h == NULL || h->cb.logger == NULL || (status == fmi2OK && !h->logging)) return;
  char safe[2 * sizeof msg];
  size_t i, k = 0;
  va_start(ap, fmt);
  vsnprintf(msg, sizeof msg, fmt, ap);
  va_end(ap);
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
  for (i = 0; i < HIC_FMU_N_OUT; ++i) h->s.out[i] = 0;
  hic_model_start(h);
  h->initialized = 0;
  h->terminated = 0;
}

/* every call on an instance needs one (FMI leaves a NULL component undefined: refused here) */
#define HIC_NEED(p) \
  do {              \
    if ((p) == NULL) return fmi2Error; \
  } while (0)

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
  const char* why;
  (void)fmuResourceLocation;
  (void)visible;
  if (functions == NULL || functions->allocateMemory == NULL || functions->freeMemory == NULL) return NULL;
  h = (HicInstance*)functions->allocateMemory(1, sizeof(HicInstance));
  if (h == NULL) return NULL;
  h->cb = *functions;
  snprintf(h->name, HIC_NAME_LEN, "%s", instanceName ? instanceName : HIC_FMU_MODEL);
  h->logging = loggingOn ? 1 : 0;
  if (fmuType != fmi2CoSimulation) {
    hic_log(h, fmi2Error, "logStatusError", "this FMU is for co-simulation only (fmuType %d)", (int)fmuType);
  } else if (fmuGUID == NULL || strcmp(fmuGUID, HIC_FMU_GUID) != 0) {
    hic_log(h, fmi2Error, "logStatusError", "GUID %s is not this FMU's %s", fmuGUID ? fmuGUID : "(null)", HIC_FMU_GUID);
  } else if ((why = hic_model_check()) != NULL) {
    hic_log(h, fmi2Error, "logStatusError", "%s", why);
  } else {
    hic_start(h);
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
  hic_start((HicInstance*)c); /* the start values, the model's start state, the outputs at zeros */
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
  for (i = 0; i < nvr; ++i) { /* every reference first: a refused call reads nothing */
    if (vr[i] >= HIC_FMU_VR_OUT + HIC_FMU_N_REAL_OUT) return hic_bad_vr(h, "fmi2GetReal", vr[i]);
  }
  hic_model_outputs(h);
  for (i = 0; i < nvr; ++i) {
    if (vr[i] < HIC_FMU_N_IN) {
      value[i] = (fmi2Real)h->s.in[vr[i]];
    } else {
      value[i] = (fmi2Real)h->s.out[hic_fmu_out_var[vr[i] - HIC_FMU_VR_OUT]];
    }
  }
  return fmi2OK;
}

/* the Integer and Boolean outputs: the tick's fault bits and latch (HIC_FMU_VR_FAULT, HIC_FMU_VR_LATCHED);
 * a model without them (the plant) refuses every reference. hic_get_flag checks the references
 * against the one it serves (want; -1 for none) and reads that output into *flag. */
#ifdef HIC_FMU_VR_FAULT
#define HIC_WANT_FAULT ((long)HIC_FMU_VR_FAULT)
#else
#define HIC_WANT_FAULT (-1L)
#endif
#ifdef HIC_FMU_VR_LATCHED
#define HIC_WANT_LATCHED ((long)HIC_FMU_VR_LATCHED)
#else
#define HIC_WANT_LATCHED (-1L)
#endif
static fmi2Status hic_get_flag(fmi2Component c, const char* what, long want, const fmi2ValueReference vr[],
                               size_t nvr, const void* value, double* flag) {
  HicInstance* h = (HicInstance*)c;
  size_t i;
  HIC_NEED(c);
  if (nvr > 0 && (vr == NULL || value == NULL)) return fmi2Error;
  for (i = 0; i < nvr; ++i) {
    if (want < 0 || vr[i] != (fmi2ValueReference)want) return hic_bad_vr(h, what, vr[i]);
  }
  *flag = want < 0 ? 0.0 : (double)h->s.out[hic_fmu_out_var[want - (long)HIC_FMU_VR_OUT]];
  return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
  double flag = 0.0;
  size_t i;
  fmi2Status st = hic_get_flag(c, "fmi2GetInteger", HIC_WANT_FAULT, vr, nvr, value, &flag);
  for (i = 0; st == fmi2OK && i < nvr; ++i) value[i] = (fmi2Integer)flag;
  return st;
}

FMI2_Export fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
  double flag = 0.0;
  size_t i;
  fmi2Status st = hic_get_flag(c, "fmi2GetBoolean", HIC_WANT_LATCHED, vr, nvr, value, &flag);
  for (i = 0; st == fmi2OK && i < nvr; ++i) value[i] = flag != 0 ? fmi2True : fmi2False;
  return st;
}

FMI2_Export fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
  (void)value;
  return nvr ? hic_bad_vr((HicInstance*)c, "fmi2GetString", vr[0]) : fmi2OK;
}

/* any value is taken, in its range or not: the model decides (the tick latches on an invalid one, SR-5;
 * the plant refuses its step); a fixed parameter only before initialization. Before initialization the
 * model's state follows the start values (the plant's q0, dq0). */
FMI2_Export fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
  HicInstance* h = (HicInstance*)c;
  size_t i;
  HIC_NEED(c);
  if (nvr > 0 && (vr == NULL || value == NULL)) return fmi2Error;
  for (i = 0; i < nvr; ++i) { /* every reference first: a refused call writes nothing */
    if (vr[i] >= HIC_FMU_N_IN) return hic_bad_vr(h, "fmi2SetReal (an input or a parameter)", vr[i]);
    if (hic_fmu_fixed[vr[i]] && h->initialized) {
      hic_log(h, fmi2Error, "logStatusError", "%s is a fixed parameter: set it before initialization",
              hic_fmu_in_name[vr[i]]);
      return fmi2Error;
    }
  }
  for (i = 0; i < nvr; ++i) {
    double v = value[i];
#ifdef HIC_FMU_VR_SEQ
    /* the sensor's counter modulo 2^16 in double, before the build's type rounds it (a float32
       build would otherwise read a live counter beyond 2^24 as frozen); a whole number only
       (anything else reaches the tick as it is, which refuses it) */
    if (vr[i] == HIC_FMU_VR_SEQ && isfinite(v) && floor(v) == v) {
      v = fmod(v, HIC_FMU_SEQ_MODULUS);
      if (v < 0.0) v += HIC_FMU_SEQ_MODULUS;
    }
#endif
    h->s.in[vr[i]] = (hic_real)v;
  }
  if (!h->initialized) hic_model_start(h);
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
  (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
  return hic_unsupported(c, "fmi2GetDirectionalDerivative");
}

FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                   const fmi2Integer order[], const fmi2Real value[]) {
  (void)vr, (void)nvr, (void)order, (void)value; /* unsupported: the arguments unused */
  return hic_unsupported(c, "fmi2SetRealInputDerivatives");
}

FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                    const fmi2Integer order[], fmi2Real value[]) {
  (void)vr, (void)nvr, (void)order, (void)value; /* unsupported: the arguments unused */
  return hic_unsupported(c, "fmi2GetRealOutputDerivatives");
}

/* one step of the model (hic_model_step: the tick refuses a step other than dt, the plant one that is
 * not a whole number of its steps h) */
FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                                  fmi2Boolean noSetFMUStatePriorToCurrentCommunicationPoint) {
  HicInstance* h = (HicInstance*)c;
  fmi2Status status;
  (void)noSetFMUStatePriorToCurrentCommunicationPoint;
  HIC_NEED(c);
  if (!h->initialized || h->terminated) {
    hic_log(h, fmi2Error, "logStatusError", "fmi2DoStep %s", h->terminated ? "after fmi2Terminate (fmi2Reset first)"
                                                                           : "before fmi2ExitInitializationMode");
    return fmi2Error;
  }
  status = hic_model_step(h, communicationStepSize);
  if (status == fmi2OK) h->s.time = currentCommunicationPoint + communicationStepSize;
  return status;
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
