/* FMI 2.0 co-simulation interface over runtime.h: instance life cycle, value access through the
 * generated tables (value reference = slot; external = internal * scale + offset), doStep with time
 * kept as an integer count of integration steps, reset, and FMU state get/set/serialize.
 * Outputs that depend directly on inputs (MODEL_FEEDTHROUGH) are recomputed before they are read.
 * Every variable starts at its start value; a model with MODEL_OWN_DEFAULTS adds its own defaults.
 * Every failing call logs a message naming the instance and the problem.
 *
 * model_config.h may also set (both default 0):
 *   FIXED_COMMUNICATION_STEP  doStep takes exactly one integration step (a model that counts its
 *                             steps, canHandleVariableCommunicationStepSize=false);
 *   MODEL_CHECKS_INPUTS       input values are not range-checked when set: model_do_step checks
 *                             them and fails the step naming the input (declared min/max then
 *                             describe the model, e.g. its gears, and a bad value is a step error). */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "runtime.h"

#ifndef FIXED_COMMUNICATION_STEP
#define FIXED_COMMUNICATION_STEP 0
#endif
#ifndef MODEL_CHECKS_INPUTS
#define MODEL_CHECKS_INPUTS 0
#endif

enum Phase { INSTANTIATED, INITIALIZING, STEPPING, TERMINATED, FAILED };
enum Kind { KIND_FIXED = 0, KIND_TUNABLE = 1, KIND_INPUT = 2, KIND_OUTPUT = 3 };

#define STATE_MAGIC 0x45434f41u /* "ECOA" */

/* The arguments of the last fmi2SetupExperiment, kept to recognise a repeated identical call. */
typedef struct {
    int tolerance_defined;
    double tolerance;
    double start_time;
    int stop_time_defined;
    double stop_time;
} Experiment;

typedef struct {
    ModelState state;
    Experiment experiment;
    int phase;
    int logging_on;
    fmi2CallbackFunctions cb;
    char name[128];
} Instance;

typedef struct {
    unsigned magic;
    unsigned size;
    char guid[48];
    ModelState state;
    Experiment experiment;
    int phase;
} SavedState;

static void logf_(Instance *inst, fmi2Status status, const char *category, const char *fmt, ...) {
    char buf[512];
    va_list ap;
    if (!inst->cb.logger) return;
    if (status == fmi2OK && !inst->logging_on) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof(buf), fmt, ap);
    va_end(ap);
    inst->cb.logger(inst->cb.componentEnvironment, inst->name, status, category, "%s", buf);
}

static fmi2Status fail(Instance *inst, const char *fmt, const char *detail) {
    logf_(inst, fmi2Error, "logStatusError", fmt, detail);
    return fmi2Error;
}

/* Every variable at its start value, the rest of the state zeroed, then the model's own defaults. */
static void set_defaults(ModelState *s) {
    memset(s, 0, sizeof(*s));
    for (int k = 0; k < N_REAL; k++) s->r[k] = REAL_START[k];
    for (int k = 0; k < N_INTEGER; k++) s->i[k] = INTEGER_START[k];
    for (int k = 0; k < N_BOOLEAN; k++) s->b[k] = BOOLEAN_START[k];
#if MODEL_OWN_DEFAULTS
    model_set_defaults(s);
#endif
}

static double now(const Instance *inst) {
    return inst->experiment.start_time + (double)inst->state.steps * INTEGRATION_STEP;
}

/* ---- life cycle ---------------------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance *inst;
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    inst = (Instance *)functions->allocateMemory(1, sizeof(Instance));
    if (!inst) return NULL;
    memset(inst, 0, sizeof(*inst));
    inst->cb = *functions;
    inst->logging_on = loggingOn;
    snprintf(inst->name, sizeof(inst->name), "%s", instanceName ? instanceName : "instance");
    if (fmuType != fmi2CoSimulation) {
        logf_(inst, fmi2Error, "logStatusError", "%s supports co-simulation only", MODEL_IDENTIFIER);
        functions->freeMemory(inst);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        logf_(inst, fmi2Error, "logStatusError", "GUID mismatch: expected %s", MODEL_GUID);
        functions->freeMemory(inst);
        return NULL;
    }
    set_defaults(&inst->state);
    inst->phase = INSTANTIATED;
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (inst) inst->cb.freeMemory(inst);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories;
    (void)categories;
    ((Instance *)c)->logging_on = loggingOn;
    return fmi2OK;
}

static int same_experiment(const Experiment *a, const Experiment *b) {
    return a->tolerance_defined == b->tolerance_defined && a->stop_time_defined == b->stop_time_defined &&
           a->start_time == b->start_time && (!a->tolerance_defined || a->tolerance == b->tolerance) &&
           (!a->stop_time_defined || a->stop_time == b->stop_time);
}

/* FMI 2.0 allows this call only before fmi2EnterInitializationMode. In initialization mode we still
 * accept a repeat with the very same arguments: it cannot change the experiment the instance was
 * initialized for, while refusing it aborts a master that re-sends its setup (issue 17 reported
 * this of libcosim; libcosim 0.11.2 does not, tests/fmu/test_libcosim.py). The repeat is answered
 * fmi2Warning with a log message, so the master's log says its call sequence is off; a differing
 * setup, or any setup once stepping, is still an error. */
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Instance *inst = (Instance *)c;
    Experiment e;
    e.tolerance_defined = toleranceDefined ? 1 : 0;
    e.tolerance = tolerance;
    e.start_time = startTime;
    e.stop_time_defined = stopTimeDefined ? 1 : 0;
    e.stop_time = stopTime;
    if (inst->phase == INITIALIZING && same_experiment(&e, &inst->experiment)) {
        logf_(inst, fmi2Warning, "logStatusWarning", "fmi2SetupExperiment repeated in initialization mode with "
              "the same arguments (start time %g s): ignored", startTime);
        return fmi2Warning;
    }
    if (inst->phase == INITIALIZING)
        return fail(inst, "%s", "fmi2SetupExperiment in initialization mode with arguments that differ from the "
                    "first call");
    if (inst->phase != INSTANTIATED) return fail(inst, "%s", "fmi2SetupExperiment is only allowed after instantiation");
    inst->experiment = e;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (inst->phase != INSTANTIATED) return fail(inst, "%s", "fmi2EnterInitializationMode called twice");
    inst->phase = INITIALIZING;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *inst = (Instance *)c;
    char msg[256];
    if (inst->phase != INITIALIZING) return fail(inst, "%s", "fmi2ExitInitializationMode outside initialization");
    if (model_initialize(&inst->state, msg, sizeof(msg)) != 0) {
        inst->phase = FAILED;
        return fail(inst, "initialization failed: %s", msg);
    }
    inst->phase = STEPPING;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ((Instance *)c)->phase = TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *inst = (Instance *)c;
    set_defaults(&inst->state);
    memset(&inst->experiment, 0, sizeof(inst->experiment));
    inst->phase = INSTANTIATED;
    return fmi2OK;
}

/* ---- values -------------------------------------------------------------------------------------- */

static fmi2Status check_settable(Instance *inst, int kind, const char *name) {
    if (inst->phase == FAILED || inst->phase == TERMINATED)
        return fail(inst, "cannot set %s: the instance is terminated or failed", name);
    if (kind == KIND_OUTPUT) return fail(inst, "cannot set output %s", name);
    if (kind == KIND_FIXED && inst->phase == STEPPING)
        return fail(inst, "cannot set fixed parameter %s after initialization", name);
    return fmi2OK;
}

/* A value reference of a type with n variables (a signed compare: n may be 0, and -Wextra would call
 * `vr >= 0` always true). */
static int known(fmi2ValueReference vr, long long n) { return (long long)vr < n; }

/* Whether a set value is range-checked here (parameters always; inputs unless the model checks them). */
static int range_checked(int kind) {
    return !(MODEL_CHECKS_INPUTS && kind == KIND_INPUT);
}

/* Every output is an InitialUnknown, so in initialization mode a master may read it (libcosim does,
 * to pass the initial values along its connections) and must get what the start values set so far
 * give, not the outputs' defaults. They are computed on a copy: fmi2ExitInitializationMode still
 * initializes from the start values as they are then. NULL (and an error logged) when the start
 * values are inconsistent. Once initialized, direct-feedthrough outputs follow the inputs set since
 * the last read. */
static const ModelState *readable_state(Instance *inst, ModelState *scratch) {
    char msg[256];
    if (inst->phase == INITIALIZING) {
        *scratch = inst->state;
        if (model_initialize(scratch, msg, sizeof(msg)) != 0) {
            fail(inst, "the initial outputs cannot be computed: %s", msg);
            return NULL;
        }
        return scratch;
    }
#if MODEL_FEEDTHROUGH
    if (inst->phase == STEPPING) model_update_outputs(&inst->state);
#endif
    return &inst->state;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    Instance *inst = (Instance *)c;
    ModelState scratch;
    const ModelState *s = readable_state(inst, &scratch);
    if (!s) return fmi2Error;
    for (size_t k = 0; k < nvr; k++) {
        fmi2ValueReference j = vr[k];
        if (!known(j, N_REAL)) return fail(inst, "fmi2GetReal: %s", "unknown value reference");
        value[k] = s->r[j] * REAL_SCALE[j] + REAL_OFFSET[j];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    Instance *inst = (Instance *)c;
    for (size_t k = 0; k < nvr; k++) {
        fmi2ValueReference j = vr[k];
        double internal;
        if (!known(j, N_REAL)) return fail(inst, "fmi2SetReal: %s", "unknown value reference");
        if (check_settable(inst, REAL_KIND[j], REAL_NAME[j]) != fmi2OK) return fmi2Error;
        if (REAL_KIND[j] != KIND_INPUT && !isfinite(value[k]))
            return fail(inst, "non-finite value for %s", REAL_NAME[j]);
        if (range_checked(REAL_KIND[j]) && (value[k] < REAL_MIN[j] || value[k] > REAL_MAX[j])) {
            logf_(inst, fmi2Error, "logStatusError", "%s=%g is outside [%g, %g]", REAL_NAME[j], value[k],
                  REAL_MIN[j], REAL_MAX[j]);
            return fmi2Error;
        }
        internal = (value[k] - REAL_OFFSET[j]) / REAL_SCALE[j];
        inst->state.r[j] = internal;
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    Instance *inst = (Instance *)c;
    ModelState scratch;
    const ModelState *s = readable_state(inst, &scratch);
    if (!s) return fmi2Error;
    for (size_t k = 0; k < nvr; k++) {
        if (!known(vr[k], N_INTEGER)) return fail(inst, "fmi2GetInteger: %s", "unknown value reference");
        value[k] = s->i[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    Instance *inst = (Instance *)c;
    for (size_t k = 0; k < nvr; k++) {
        fmi2ValueReference j = vr[k];
        if (!known(j, N_INTEGER)) return fail(inst, "fmi2SetInteger: %s", "unknown value reference");
        if (check_settable(inst, INTEGER_KIND[j], INTEGER_NAME[j]) != fmi2OK) return fmi2Error;
        if (range_checked(INTEGER_KIND[j]) && (value[k] < INTEGER_MIN[j] || value[k] > INTEGER_MAX[j])) {
            logf_(inst, fmi2Error, "logStatusError", "%s=%d is outside [%d, %d]", INTEGER_NAME[j], value[k],
                  INTEGER_MIN[j], INTEGER_MAX[j]);
            return fmi2Error;
        }
        inst->state.i[j] = value[k];
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    Instance *inst = (Instance *)c;
    ModelState scratch;
    const ModelState *s = readable_state(inst, &scratch);
    if (!s) return fmi2Error;
    for (size_t k = 0; k < nvr; k++) {
        if (!known(vr[k], N_BOOLEAN)) return fail(inst, "fmi2GetBoolean: %s", "unknown value reference");
        value[k] = s->b[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    Instance *inst = (Instance *)c;
    for (size_t k = 0; k < nvr; k++) {
        fmi2ValueReference j = vr[k];
        if (!known(j, N_BOOLEAN)) return fail(inst, "fmi2SetBoolean: %s", "unknown value reference");
        if (check_settable(inst, BOOLEAN_KIND[j], BOOLEAN_NAME[j]) != fmi2OK) return fmi2Error;
        inst->state.b[j] = value[k] != fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)vr;
    (void)value;
    if (nvr == 0) return fmi2OK;
    return fail((Instance *)c, "%s", "the model has no String variables");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    (void)vr;
    (void)value;
    if (nvr == 0) return fmi2OK;
    return fail((Instance *)c, "%s", "the model has no String variables");
}

/* ---- FMU state ----------------------------------------------------------------------------------- */

#if CAN_GET_SET_STATE
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *inst = (Instance *)c;
    SavedState *saved = (SavedState *)*FMUstate;
    if (!saved) {
        saved = (SavedState *)inst->cb.allocateMemory(1, sizeof(SavedState));
        if (!saved) return fail(inst, "%s", "out of memory for the FMU state");
        *FMUstate = saved;
    }
    saved->magic = STATE_MAGIC;
    saved->size = (unsigned)sizeof(SavedState);
    snprintf(saved->guid, sizeof(saved->guid), "%s", MODEL_GUID);
    saved->state = inst->state;
    saved->experiment = inst->experiment;
    saved->phase = inst->phase;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    Instance *inst = (Instance *)c;
    const SavedState *saved = (const SavedState *)FMUstate;
    if (!saved || saved->magic != STATE_MAGIC || strcmp(saved->guid, MODEL_GUID) != 0)
        return fail(inst, "%s", "not an FMU state of this model");
    inst->state = saved->state;
    inst->experiment = saved->experiment;
    inst->phase = saved->phase;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *inst = (Instance *)c;
    if (FMUstate && *FMUstate) {
        inst->cb.freeMemory(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)c;
    (void)FMUstate;
    *size = sizeof(SavedState);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    if (size < sizeof(SavedState)) return fail((Instance *)c, "%s", "serialization buffer too small");
    memcpy(serializedState, FMUstate, sizeof(SavedState));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    Instance *inst = (Instance *)c;
    SavedState tmp;
    if (size != sizeof(SavedState)) return fail(inst, "%s", "serialized FMU state has the wrong size");
    memcpy(&tmp, serializedState, sizeof(tmp));
    if (tmp.magic != STATE_MAGIC || strncmp(tmp.guid, MODEL_GUID, sizeof(tmp.guid)) != 0)
        return fail(inst, "%s", "serialized FMU state is not of this model");
    if (!*FMUstate) {
        *FMUstate = inst->cb.allocateMemory(1, sizeof(SavedState));
        if (!*FMUstate) return fail(inst, "%s", "out of memory for the FMU state");
    }
    memcpy(*FMUstate, &tmp, sizeof(tmp));
    return fmi2OK;
}
#else
static fmi2Status no_state(fmi2Component c) {
    return fail((Instance *)c, "%s", "this FMU cannot get or set its state (canGetAndSetFMUstate=false)");
}
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return no_state(c); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)s; return no_state(c); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return no_state(c); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { (void)s; (void)n; return no_state(c); }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s; (void)b; (void)n; return no_state(c);
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)b; (void)n; (void)s; return no_state(c);
}
#endif

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return fail((Instance *)c, "%s", "directional derivatives are not provided");
}

/* ---- co-simulation ------------------------------------------------------------------------------- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return fail((Instance *)c, "%s", "input derivatives are not supported");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return fail((Instance *)c, "%s", "output derivatives are not supported");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Instance *inst = (Instance *)c;
    char msg[256];
    double n_real = communicationStepSize / INTEGRATION_STEP;
    long long n = (long long)floor(n_real + 0.5);
    double t = now(inst);
    int rc;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (inst->phase != STEPPING) return fail(inst, "%s", "fmi2DoStep outside step mode");
    if (FIXED_COMMUNICATION_STEP && (n != 1 || fabs(n_real - 1.0) > 1e-9)) {
        logf_(inst, fmi2Error, "logStatusError", "communication step %g s: this FMU steps at its fixed %g s "
              "only (what it holds is counted in those steps)", communicationStepSize, INTEGRATION_STEP);
        return fmi2Error;
    }
    if (n < 1 || fabs(n_real - (double)n) > 1e-6) {
        logf_(inst, fmi2Error, "logStatusError", "communication step %g s is not a positive multiple of the "
              "integration step %g s", communicationStepSize, INTEGRATION_STEP);
        return fmi2Error;
    }
    if (fabs(currentCommunicationPoint - t) > 1e-6 * INTEGRATION_STEP * (1.0 + fabs(t))) {
        logf_(inst, fmi2Error, "logStatusError", "communication point %.9g s does not match the FMU time %.9g s",
              currentCommunicationPoint, t);
        return fmi2Error;
    }
    rc = model_do_step(&inst->state, n, msg, sizeof(msg));
    if (rc < 0) return fail(inst, "%s", msg);
    if (rc > 0) {
        logf_(inst, fmi2Discard, "logStatusDiscard", "%s", msg);
        return fmi2Discard;
    }
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return fail((Instance *)c, "%s", "fmi2CancelStep: steps are synchronous");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    return fail((Instance *)c, "%s", "fmi2GetStatus: steps are synchronous");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *inst = (Instance *)c;
    if (s == fmi2LastSuccessfulTime) {
        *value = now(inst);
        return fmi2OK;
    }
    return fail(inst, "%s", "fmi2GetRealStatus: unsupported status kind");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    return fail((Instance *)c, "%s", "fmi2GetIntegerStatus: unsupported");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s; (void)value;
    return fail((Instance *)c, "%s", "fmi2GetBooleanStatus: unsupported");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    return fail((Instance *)c, "%s", "fmi2GetStringStatus: unsupported");
}
