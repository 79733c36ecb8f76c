"""The assistant's FMI 2.0 co-simulation layer (fmi2_assistant.c) over assistant.h: instance life
cycle, value access by the interface table's value references, doStep at the fixed communication
step, reset and FMU states. Its value references come from ecoassist/deploy/interface.py, so the C
and the modelDescription are written from one table.

Like the plant's runtime (fmu/runtime/fmi2_cosim.c), every failing call logs one message naming the
instance and the problem, and time is kept as a count of steps. One difference, for masters such as
libcosim that set up the experiment again after entering initialization mode: a repeated
fmi2SetupExperiment before the first step is accepted (its start time replaces the first one) and
logged, instead of failing the instance; after the first step it is an error."""

from __future__ import annotations

from ecoassist.deploy.interface import Variable, value_references

_FIELDS = {  # variable -> the C expression that holds it
    "radar_gap": "inst->in.radar_gap", "lead_speed": "inst->in.lead_speed", "lead_accel": "inst->in.lead_accel",
    "ego_speed": "inst->in.ego_speed", "ego_accel": "inst->in.ego_accel", "a_des": "inst->in.a_des",
    "mass": "inst->in.mass", "grade": "inst->in.grade", "wheel_torque_request": "inst->out.torque",
    "h": "inst->out.h", "wheel_torque_proposed": "inst->out.proposed", "gear": "inst->in.gear",
    "gear_request": "inst->out.gear",
    "agent_period": "inst->agent_period", "lead_visible": "inst->in.lead_visible", "shifting": "inst->in.shifting",
    "intervened": "inst->out.intervened", "infeasible": "inst->out.infeasible",
}

TEMPLATE = r"""/* fmi2_assistant.c: FMI 2.0 co-simulation layer of the EcoAssist assistant (generated; do not edit). */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "assistant.h"

#define MODEL_GUID "@GUID@"
#define STATE_MAGIC 0x41535354u /* "ASST" */

enum Phase { INSTANTIATED, INITIALIZING, STEPPING, TERMINATED, FAILED };

typedef struct {
    AsstState state;
    AsstInputs in;
    AsstOutputs out;
    int agent_period;
    long long steps;
    double start_time;
    int phase;
} Core;

typedef struct {
    Core core;
    int logging_on;
    fmi2CallbackFunctions cb;
    char name[128];
} Instance;

typedef struct {
    unsigned magic;
    unsigned size;
    char guid[48];
    Core core;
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

static fmi2Status fail(Instance *inst, const char *what) {
    logf_(inst, fmi2Error, "logStatusError", "%s", what);
    return fmi2Error;
}

static void set_defaults(Core *c) {
    memset(c, 0, sizeof(*c));
    asst_reset(&c->state);
@DEFAULTS@
    c->out.torque = 0.0;
    c->out.h = NAN;
    c->out.proposed = 0.0;
    c->out.gear = c->in.gear;
    c->phase = INSTANTIATED;
}

static double now(const Core *c) { return c->start_time + (double)c->steps * ASST_STEP_S; }

/* ---- life cycle ---- */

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
    snprintf(inst->name, sizeof(inst->name), "%s", instanceName ? instanceName : "assistant");
    if (fmuType != fmi2CoSimulation) {
        fail(inst, "the assistant supports co-simulation only");
        functions->freeMemory(inst);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        fail(inst, "GUID mismatch: expected " MODEL_GUID);
        functions->freeMemory(inst);
        return NULL;
    }
    set_defaults(&inst->core);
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

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Instance *inst = (Instance *)c;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (inst->core.phase == INITIALIZING || (inst->core.phase == STEPPING && inst->core.steps == 0)) {
        logf_(inst, fmi2OK, "logEvents", "fmi2SetupExperiment again before the first step: start time %g s "
              "replaces %g s", startTime, inst->core.start_time);
    } else if (inst->core.phase != INSTANTIATED) {
        return fail(inst, "fmi2SetupExperiment after the first step");
    }
    inst->core.start_time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (inst->core.phase != INSTANTIATED) return fail(inst, "fmi2EnterInitializationMode called twice");
    inst->core.phase = INITIALIZING;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (inst->core.phase != INITIALIZING) return fail(inst, "fmi2ExitInitializationMode outside initialization");
    if (inst->core.agent_period < 1) {
        inst->core.phase = FAILED;
        return fail(inst, "agent_period must be >= 1");
    }
    inst->core.out.gear = inst->core.in.gear;
    inst->core.phase = STEPPING;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ((Instance *)c)->core.phase = TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    set_defaults(&((Instance *)c)->core);
    return fmi2OK;
}

/* ---- values ---- */

static fmi2Status settable(Instance *inst, int parameter, const char *name) {
    char buf[160];
    if (inst->core.phase == FAILED || inst->core.phase == TERMINATED) {
        snprintf(buf, sizeof(buf), "cannot set %s: the instance is terminated or failed", name);
        return fail(inst, buf);
    }
    if (parameter && inst->core.phase == STEPPING) {
        snprintf(buf, sizeof(buf), "cannot set the fixed parameter %s after initialization", name);
        return fail(inst, buf);
    }
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    Instance *inst = (Instance *)c;
    size_t k;
    for (k = 0; k < nvr; k++) {
        switch (vr[k]) {
@GET_REAL@
        default: return fail(inst, "fmi2GetReal: unknown value reference");
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    Instance *inst = (Instance *)c;
    size_t k;
    for (k = 0; k < nvr; k++) {
        switch (vr[k]) {
@SET_REAL@
        default: return fail(inst, "fmi2SetReal: unknown value reference or not an input");
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    Instance *inst = (Instance *)c;
    size_t k;
    for (k = 0; k < nvr; k++) {
        switch (vr[k]) {
@GET_INTEGER@
        default: return fail(inst, "fmi2GetInteger: unknown value reference");
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    Instance *inst = (Instance *)c;
    size_t k;
    for (k = 0; k < nvr; k++) {
        switch (vr[k]) {
@SET_INTEGER@
        default: return fail(inst, "fmi2SetInteger: unknown value reference or not settable");
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    Instance *inst = (Instance *)c;
    size_t k;
    for (k = 0; k < nvr; k++) {
        switch (vr[k]) {
@GET_BOOLEAN@
        default: return fail(inst, "fmi2GetBoolean: unknown value reference");
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    Instance *inst = (Instance *)c;
    size_t k;
    for (k = 0; k < nvr; k++) {
        switch (vr[k]) {
@SET_BOOLEAN@
        default: return fail(inst, "fmi2SetBoolean: unknown value reference or not an input");
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)vr;
    (void)value;
    if (nvr == 0) return fmi2OK;
    return fail((Instance *)c, "the assistant has no String variables");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    (void)vr;
    (void)value;
    if (nvr == 0) return fmi2OK;
    return fail((Instance *)c, "the assistant has no String variables");
}

/* ---- FMU state ---- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *inst = (Instance *)c;
    SavedState *saved = (SavedState *)*FMUstate;
    if (!saved) {
        saved = (SavedState *)inst->cb.allocateMemory(1, sizeof(SavedState));
        if (!saved) return fail(inst, "out of memory for the FMU state");
        *FMUstate = saved;
    }
    saved->magic = STATE_MAGIC;
    saved->size = (unsigned)sizeof(SavedState);
    snprintf(saved->guid, sizeof(saved->guid), "%s", MODEL_GUID);
    saved->core = inst->core;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    Instance *inst = (Instance *)c;
    const SavedState *saved = (const SavedState *)FMUstate;
    if (!saved || saved->magic != STATE_MAGIC || strcmp(saved->guid, MODEL_GUID) != 0)
        return fail(inst, "not an FMU state of this model");
    inst->core = saved->core;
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
    if (size < sizeof(SavedState)) return fail((Instance *)c, "serialization buffer too small");
    memcpy(serializedState, FMUstate, sizeof(SavedState));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    Instance *inst = (Instance *)c;
    SavedState tmp;
    if (size != sizeof(SavedState)) return fail(inst, "serialized FMU state has the wrong size");
    memcpy(&tmp, serializedState, sizeof(tmp));
    if (tmp.magic != STATE_MAGIC || strncmp(tmp.guid, MODEL_GUID, sizeof(tmp.guid)) != 0)
        return fail(inst, "serialized FMU state is not of this model");
    if (!*FMUstate) {
        *FMUstate = inst->cb.allocateMemory(1, sizeof(SavedState));
        if (!*FMUstate) return fail(inst, "out of memory for the FMU state");
    }
    memcpy(*FMUstate, &tmp, sizeof(tmp));
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return fail((Instance *)c, "directional derivatives are not provided");
}

/* ---- co-simulation ---- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return fail((Instance *)c, "input derivatives are not supported");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return fail((Instance *)c, "output derivatives are not supported");
}

/* The outputs after doStep(t, h) are the command for [t, t + h], computed from the inputs at t. */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Instance *inst = (Instance *)c;
    Core *core = &inst->core;
    char msg[256];
    double t = now(core);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (core->phase != STEPPING) return fail(inst, "fmi2DoStep outside step mode");
    if (fabs(communicationStepSize - ASST_STEP_S) > 1e-9 * ASST_STEP_S) {
        logf_(inst, fmi2Error, "logStatusError", "communication step %g s: the assistant steps at the plant's "
              "%g s (its hold and dwell are counted in those steps)", communicationStepSize, ASST_STEP_S);
        return fmi2Error;
    }
    if (fabs(currentCommunicationPoint - t) > 1e-6 * ASST_STEP_S * (1.0 + fabs(t))) {
        logf_(inst, fmi2Error, "logStatusError", "communication point %.9g s does not match the FMU time %.9g s",
              currentCommunicationPoint, t);
        return fmi2Error;
    }
    if (asst_step(&core->state, core->agent_period, &core->in, &core->out, msg, (int)sizeof(msg)) != 0) {
        logf_(inst, fmi2Error, "logStatusError", "at t = %.9g s: %s", t, msg);
        return fmi2Error;
    }
    core->steps += 1;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { return fail((Instance *)c, "fmi2CancelStep: steps are synchronous"); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    return fail((Instance *)c, "fmi2GetStatus: steps are synchronous");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *inst = (Instance *)c;
    if (s == fmi2LastSuccessfulTime) {
        *value = now(&inst->core);
        return fmi2OK;
    }
    return fail(inst, "fmi2GetRealStatus: unsupported status kind");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    return fail((Instance *)c, "fmi2GetIntegerStatus: unsupported");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s; (void)value;
    return fail((Instance *)c, "fmi2GetBooleanStatus: unsupported");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    return fail((Instance *)c, "fmi2GetStringStatus: unsupported");
}
"""


def _start_literal(v: Variable) -> str:
    if v.type == "Real":
        return repr(float(v.start))
    return str(int(v.start))


def source(table: tuple[Variable, ...], guid: str) -> str:
    """fmi2_assistant.c for this interface and GUID."""
    vr = value_references(table)
    get = {"Real": [], "Integer": [], "Boolean": []}
    put = {"Real": [], "Integer": [], "Boolean": []}
    defaults = []
    for v in table:
        field = _FIELDS[v.name]
        c_expr = field.replace("inst->", "c->").replace("c->core.", "c->")
        core_field = field.replace("inst->", "inst->core.")
        if v.type == "Boolean":
            get[v.type].append(f"        case {vr[v.name]}: value[k] = {core_field} ? fmi2True : fmi2False; break;")
        else:
            get[v.type].append(f"        case {vr[v.name]}: value[k] = {core_field}; break;")
        if v.causality in ("input", "parameter"):
            defaults.append(f"    {c_expr} = {_start_literal(v)};")
            check = f"if (settable(inst, {int(v.causality == 'parameter')}, \"{v.name}\") != fmi2OK) return fmi2Error; "
            conv = "value[k] != fmi2False" if v.type == "Boolean" else "value[k]"
            put[v.type].append(f"        case {vr[v.name]}: {check}{core_field} = {conv}; break;")
    text = TEMPLATE.replace("@GUID@", guid).replace("@DEFAULTS@", "\n".join(defaults))
    for t in ("Real", "Integer", "Boolean"):
        text = text.replace(f"@GET_{t.upper()}@", "\n".join(get[t])).replace(f"@SET_{t.upper()}@", "\n".join(put[t]))
    return text
