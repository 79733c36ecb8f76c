/* The truck's own state beside the variable slots (included by runtime.h). */
#ifndef ECOASSIST_TRUCK_STATE_H
#define ECOASSIST_TRUCK_STATE_H

#define MODEL_STATE_FIELDS                                                             \
    int gear;              /* engaged gear; the target gear while shifting */         \
    int shift_steps_left;  /* integration steps of traction interruption still to come */ \
    double x[N_STATES];    /* speed, distance, fuel mass[, lagged engine torque] */

#endif
