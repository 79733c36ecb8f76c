/* The seam between the generic FMI 2.0 co-simulation layer (fmi2_cosim.c) and the plant's
 * discrete logic (truck_runtime.c). model_config.h is generated from the variable table. */
#ifndef ECOASSIST_RUNTIME_H
#define ECOASSIST_RUNTIME_H

#include "model_config.h"

/* Everything that makes up the FMU's state: copied whole by fmi2GetFMUstate. */
typedef struct {
    double r[N_REAL > 0 ? N_REAL : 1];  /* internal SI values, indexed by R_<key> */
    int i[N_INTEGER > 0 ? N_INTEGER : 1];
    int b[N_BOOLEAN > 0 ? N_BOOLEAN : 1];
    long long steps;       /* integration steps since initialization: time = start + steps * h */
    int gear;              /* engaged gear; the target gear while shifting */
    int shift_steps_left;  /* integration steps of traction interruption still to come */
    double x[N_STATES];    /* speed, distance, fuel mass[, lagged engine torque] */
} ModelState;

/* Set every variable to its start value. */
void model_set_defaults(ModelState *s);

/* Called on leaving initialization mode; returns 0 or writes a message and returns -1. */
int model_initialize(ModelState *s, char *msg, int msg_len);

/* Advance n integration steps with the inputs held. Returns 0 (ok), 1 (discard: the state became
 * non-finite) or -1 (error: bad input); on non-zero a message is written. */
int model_do_step(ModelState *s, long long n, char *msg, int msg_len);

#endif
