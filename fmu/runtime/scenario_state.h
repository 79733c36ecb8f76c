/* The scenario's own state beside the variable slots (included by runtime.h): what the radar and the
 * collision latch carry from one step to the next. */
#ifndef ECOASSIST_SCENARIO_STATE_H
#define ECOASSIST_SCENARIO_STATE_H

#define MODEL_STATE_FIELDS                                                           \
    double lead_speed_prev; /* the lead's speed at the last committed step */        \
    double accel_est;       /* the radar's low-passed lead acceleration there */     \
    int collided;           /* the gap reached 0 at a committed step */

#endif
