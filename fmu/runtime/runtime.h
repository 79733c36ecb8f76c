/* The seam between the one FMI 2.0 co-simulation layer (fmi2_cosim.c) and a model's logic
 * (truck_runtime.c for the plant, scenario_runtime.c for the scenario, assistant_runtime.c for the
 * exported assistant). model_config.h is generated from the variable table; it names the model's own
 * state header (MODEL_STATE_HEADER, which defines MODEL_STATE_FIELDS), says whether outputs depend
 * directly on inputs, and sets the options fmi2_cosim.c lists. */
#ifndef ECOASSIST_RUNTIME_H
#define ECOASSIST_RUNTIME_H

#include "model_config.h"
#include MODEL_STATE_HEADER

/* Everything that makes up the FMU's state: copied whole by fmi2GetFMUstate. */
typedef struct {
    double r[N_REAL > 0 ? N_REAL : 1];  /* internal SI values, indexed by R_<key> */
    int i[N_INTEGER > 0 ? N_INTEGER : 1];
    int b[N_BOOLEAN > 0 ? N_BOOLEAN : 1];
    long long steps;       /* integration steps since initialization: time = start + steps * h */
    MODEL_STATE_FIELDS
} ModelState;

#ifndef MODEL_OWN_DEFAULTS
#define MODEL_OWN_DEFAULTS 0
#endif

#if MODEL_OWN_DEFAULTS
/* The model's own fields and any output that is not its start value, called after the runtime has
 * zeroed the state and set every variable to its start value (instantiation, fmi2Reset). */
void model_set_defaults(ModelState *s);
#endif

/* Called on leaving initialization mode; returns 0 or writes a message and returns -1. */
int model_initialize(ModelState *s, char *msg, int msg_len);

/* Advance n integration steps with the inputs held. Returns 0 (ok), 1 (discard: the state became
 * non-finite) or -1 (error: bad input); on non-zero a message is written. */
int model_do_step(ModelState *s, long long n, char *msg, int msg_len);

#if MODEL_FEEDTHROUGH
/* Outputs that depend directly on inputs (the modelDescription declares which): recomputed from the
 * current inputs before any output is read, once initialized. */
void model_update_outputs(ModelState *s);
#endif

#endif
