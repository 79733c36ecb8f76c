/* The car-following scenario as a co-simulation model: the lead vehicle on its drive cycle (the
 * trajectory on the plant step, generated from ecoassist/world/scenario.py into scenario_data.h), the
 * radar (range, low-passed lead acceleration), the road grade and the driver's IDM
 * (ecoassist/world/driver.py). Its outputs depend directly on the ego inputs: the world computes the
 * radar picture and the driver's demand from the truck's state at the same instant
 * (ecoassist/world/car_following.py), so they are recomputed whenever an input changes, and doStep
 * commits the radar filter and the collision latch at the current step before advancing.
 * Every expression follows the Python one operation by operation, so the results agree bit for bit. */
#include <math.h>
#include <stdio.h>

#include "runtime.h"
#include "scenario_data.h"

typedef struct {
    double gap, lead_position, lead_speed, accel_est, grade, a_des;
    int visible, collided;
} Picture;

static double grade_at(const ModelState *s, double d) {
    int k;
    if (N_GRADE_POINTS == 0) return s->r[R_grade];
    if (d <= GRADE_DISTANCE[0]) return GRADE_VALUE[0];
    for (k = 0; k + 1 < N_GRADE_POINTS; k++) {
        double d0 = GRADE_DISTANCE[k], d1 = GRADE_DISTANCE[k + 1], g0 = GRADE_VALUE[k], g1 = GRADE_VALUE[k + 1];
        if (d <= d1) return g0 + (g1 - g0) * (d - d0) / (d1 - d0);
    }
    return GRADE_VALUE[N_GRADE_POINTS - 1];
}

/* Python's `x ** 2` calls libm's pow, which is not always x * x (glibc's pow is within an ulp, not
 * correctly rounded); gcc folds pow(x, 2.0) into x * x, so the call goes through a pointer it cannot see. */
static double (*volatile libm_pow)(double, double) = pow;

/* idm_acceleration of ecoassist/world/driver.py */
static double idm(const ModelState *s, double v, double v_rel, double gap, int visible) {
    double a_max = s->r[R_idm_a_max], z0 = s->r[R_idm_z0];
    double free_road = a_max * (1.0 - libm_pow(v / s->r[R_idm_v0], s->r[R_idm_delta]));
    double z_app, z_star, a;
    if (!visible) return free_road;
    z_app = gap < s->r[R_idm_approach_gap] ? v_rel * v / (2.0 * sqrt(a_max * s->r[R_idm_b])) : 0.0;
    z_star = z0 + s->r[R_idm_tau] * v - z_app;
    if (!(z_star > z0)) z_star = z0;
    if (!(gap > 1e-3)) gap = 1e-3;
    a = free_road - a_max * libm_pow(z_star / gap, 2.0);
    return a > -MAX_DEMANDED_DECEL ? a : -MAX_DEMANDED_DECEL;
}

/* The radar picture and the driver's demand at step k for the current inputs. */
static Picture picture(const ModelState *s, long long k) {
    Picture p;
    long long j = k < N_LEAD - 1 ? k : N_LEAD - 1; /* the lead holds its last sample past the cycle's end */
    double v = s->r[R_ego_speed], dt = INTEGRATION_STEP;
    p.lead_position = s->r[R_initial_gap] + LEAD_OFFSET[j];
    p.gap = p.lead_position - s->r[R_ego_distance];
    p.lead_speed = LEAD_SPEED[j];
    p.visible = p.gap <= s->r[R_radar_range];
    if (k == 0 || !p.visible) {
        p.accel_est = 0.0;
    } else { /* first-order low-pass of the radar's speed difference */
        double alpha = dt / (s->r[R_lead_accel_filter_time] + dt);
        p.accel_est = s->accel_est + alpha * ((p.lead_speed - s->lead_speed_prev) / dt - s->accel_est);
    }
    p.grade = grade_at(s, s->r[R_ego_distance]);
    p.a_des = idm(s, v, p.visible ? p.lead_speed - v : 0.0, p.gap, p.visible);
    p.collided = s->collided || p.gap <= 0.0;
    return p;
}

static void show(ModelState *s, const Picture *p) {
    s->r[R_radar_gap] = p->gap;
    s->r[R_lead_position] = p->lead_position;
    s->r[R_lead_speed] = p->lead_speed;
    s->r[R_lead_accel] = p->accel_est;
    s->r[R_road_grade] = p->grade;
    s->r[R_a_des] = p->a_des;
    s->b[B_lead_visible] = p->visible;
    s->b[B_collided] = p->collided;
}

static void commit(ModelState *s, const Picture *p) {
    s->lead_speed_prev = p->lead_speed;
    s->accel_est = p->accel_est;
    s->collided = p->collided;
}

int model_initialize(ModelState *s, char *msg, int msg_len) {
    Picture p;
    if (!(s->r[R_idm_v0] > 0.0) || !(s->r[R_idm_a_max] > 0.0) || !(s->r[R_idm_b] > 0.0)) {
        snprintf(msg, msg_len, "idm_v0, idm_a_max and idm_b must be > 0 (got %g, %g, %g)", s->r[R_idm_v0],
                 s->r[R_idm_a_max], s->r[R_idm_b]);
        return -1;
    }
    s->steps = 0;
    s->collided = 0;
    s->accel_est = 0.0;
    s->lead_speed_prev = 0.0;
    p = picture(s, 0);
    show(s, &p);
    return 0;
}

void model_update_outputs(ModelState *s) {
    Picture p = picture(s, s->steps);
    show(s, &p);
}

int model_do_step(ModelState *s, long long n, char *msg, int msg_len) {
    Picture p;
    if (!isfinite(s->r[R_ego_distance]) || !isfinite(s->r[R_ego_speed])) {
        snprintf(msg, msg_len, "non-finite input: ego_distance=%g, ego_speed=%g", s->r[R_ego_distance],
                 s->r[R_ego_speed]);
        return -1;
    }
    /* the inputs hold over the step: each plant step inside it is committed with them */
    for (long long k = 0; k < n; k++) {
        p = picture(s, s->steps);
        commit(s, &p);
        s->steps++;
    }
    p = picture(s, s->steps);
    show(s, &p);
    return 0;
}
