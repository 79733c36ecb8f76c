"""The assistant's C (assistant.h, assistant.c): observation, actor, action hold, gear mask, the
anti-chatter baseline (residual mode) and the call of the generated ECBF filter, one plant step per
`asst_step`. A pure function of an AssistantDesign; the same design gives the same bytes.

The C is a transcription of ecoassist/world/adapter.py, controllers.py (BaselineController),
vehicle/spec.py (the grids and limits) and agents/mpo/policy.py (the deterministic action), with the
same operations in the same order in double precision, so the baseline's gear and torque agree with
Python's bit for bit (both are IEEE double, gcc without FMA contraction). The actor: torch runs it in
float32; here the observation is rounded to float32 as the Python policy receives it, and the
weights (float32 values) are multiplied and summed in double. The C is then the exact network of
those weights up to double rounding, and torch's float32 result differs from it by its own rounding
(a few float32 ulps of the pre-activations), which no order of float operations in C would
reproduce (torch's blocked sums are not specified). The mean and the tanh are rounded to float32 as
the Python policy rounds them."""

from __future__ import annotations

import numpy as np

from ecoassist.deploy.design import AssistantDesign
from ecoassist.vehicle.spec import Grid1D

BIG_SINCE_SHIFT = 10**9  # BaselineController.reset's "no shift yet"


def _d(x: float) -> str:
    r = repr(float(x))
    if r in ("inf", "-inf", "nan"):
        raise ValueError(f"a non-finite constant {r} in the assistant's C")
    return r if any(c in r for c in ".e") else r + ".0"


def _array(name: str, values) -> str:
    vals = [_d(v) for v in np.asarray(values, dtype=np.float64).ravel()]
    lines = ",\n".join("  " + ", ".join(vals[i:i + 6]) for i in range(0, len(vals), 6))
    return f"static const double {name}[{len(vals)}] = {{\n{lines}\n}};\n"


def _grid1(name: str, g: Grid1D) -> str:
    return _array(f"{name}_V", g.values) + \
        f"static const Grid1 {name} = {{{_d(g.x0)}, {_d(g.dx)}, {len(g.values)}, {name}_V}};\n"


HEADER = """/* assistant.h: the EcoAssist assistant, one plant step at a time (generated; do not edit).
 * Inputs and outputs in SI units; see modelDescription.xml for each variable. */
#ifndef ASSISTANT_H
#define ASSISTANT_H

typedef struct {
    double radar_gap, lead_speed, lead_accel, ego_speed, ego_accel, a_des, mass, grade;
    int gear, lead_visible, shifting;
} AsstInputs;

typedef struct {
    double torque; /* wheel torque request after the ECBF [N m] */
    double proposed; /* the torque before the ECBF [N m] */
    double h;      /* barrier value [m], NaN without a lead in range */
    int gear;      /* gear request */
    int intervened, infeasible;
} AsstOutputs;

/* Everything the assistant remembers between steps (copied whole for FMU states). */
typedef struct {
    long long k;           /* plant steps since reset: the policy acts when k % agent_period == 0 */
    int started;           /* the baseline's timer has seen the first gear */
    long long since_shift; /* the baseline's dwell timer (plant steps since the last gear change) */
    int last_gear;
    double u;              /* the held decision: residual correction or plain torque fraction */
    int option;            /* the held gear option (0 short/down, 1 own/hold, 2 long/up) */
    double cmd_torque;     /* plain mode: the held command */
    int cmd_gear;
    double last_applied;   /* the last applied wheel torque (the observation's T_prev) */
} AsstState;

#define ASST_N_GEARS @N_GEARS@
#define ASST_AGENT_PERIOD @AGENT_PERIOD@
#define ASST_STEP_S @STEP_S@

void asst_reset(AsstState *s);
/* One plant step: the command for [t, t + step] from the inputs at t. Returns 0, or -1 with a message
 * when an input is unusable (non-finite, gear out of range, mass not positive). */
int asst_step(AsstState *s, int agent_period, const AsstInputs *in, AsstOutputs *out, char *msg, int msg_len);

#endif
"""

BODY = """/* assistant.c: the EcoAssist assistant (generated; do not edit). Policy @POLICY@, mode @MODE@,
 * vehicle '@VEHICLE@', @N_GEARS@ gears. C99 + libm. */
#include <math.h>
#include <stdio.h>

#include "assistant.h"
#include "ecbf.h"

#define RESIDUAL @RESIDUAL@
#define N_OBS @N_OBS@
#define N_HIDDEN_MAX @N_HIDDEN_MAX@
#define WHEEL_R @WHEEL_R@
#define ETA @ETA@
#define IDLE @IDLE@
#define GOVERNOR @GOVERNOR@
#define LAUNCH_GEAR_MAX @LAUNCH_GEAR_MAX@
#define RHO @RHO@
#define AREA @AREA@
#define CD @CD@
#define F_ROLL @F_ROLL@
#define GRAVITY @GRAVITY@
#define BRAKE_DECEL @BRAKE_DECEL@
#define MASS_MAX @MASS_MAX@
#define RADAR_RANGE @RADAR_RANGE@
#define RESIDUAL_SCALE @RESIDUAL_SCALE@
#define WORST_CASE_LEAD @WORST_CASE@
#define WORST_CASE_DECEL @WORST_CASE_DECEL@
#define SPEED_SCALE 25.0
#define ACCEL_SCALE 3.0
#define GRADE_SCALE 0.1
#define OBS_BOUND 10.0
#define INTERVENTION_TOL_NM 1e-6
#define BIG_SINCE_SHIFT @BIG@LL

typedef struct {
    double x0, dx;
    int n;
    const double *v;
} Grid1;

@RATIOS@
@FULL_LOAD@
#if RESIDUAL
static const int DWELL[3] = {@DWELLS@};
@MOTORING@
#define FUEL_X0 @FUEL_X0@
#define FUEL_DX @FUEL_DX@
#define FUEL_NX @FUEL_NX@
#define FUEL_Y0 @FUEL_Y0@
#define FUEL_DY @FUEL_DY@
#define FUEL_NY @FUEL_NY@
@FUEL@
#endif
/* the actor: torso layers (Linear -> ELU), then the head [mean | std | logits(3)]; row-major (out, in) */
@LAYERS@

/* ---- the vehicle (ecoassist/vehicle/spec.py) ---- */

static double grid1(const Grid1 *g, double x) {
    double s = (x - g->x0) / g->dx, f;
    int i;
    if (s <= 0.0) return g->v[0];
    if (s >= (double)(g->n - 1)) return g->v[g->n - 1];
    i = (int)s;
    f = s - (double)i;
    return g->v[i] + f * (g->v[i + 1] - g->v[i]);
}

#if RESIDUAL
static double fuel_map(double x, double y) {
    double sx = (x - FUEL_X0) / FUEL_DX, sy = (y - FUEL_Y0) / FUEL_DY, fx, fy, a, b, c, d;
    int i, j;
    if (0.0 > sx) sx = 0.0;
    if (FUEL_NX - 1.0 < sx) sx = FUEL_NX - 1.0;
    if (0.0 > sy) sy = 0.0;
    if (FUEL_NY - 1.0 < sy) sy = FUEL_NY - 1.0;
    i = (int)sx;
    if (i > FUEL_NX - 2) i = FUEL_NX - 2;
    j = (int)sy;
    if (j > FUEL_NY - 2) j = FUEL_NY - 2;
    fx = sx - (double)i;
    fy = sy - (double)j;
    a = FUEL[i * FUEL_NY + j];
    b = FUEL[i * FUEL_NY + j + 1];
    c = FUEL[(i + 1) * FUEL_NY + j];
    d = FUEL[(i + 1) * FUEL_NY + j + 1];
    return (1 - fx) * ((1 - fy) * a + fy * b) + fx * ((1 - fy) * c + fy * d);
}

static double resistance(double v, double mass, double grade) {
    double aero = 0.5 * RHO * AREA * CD * v * v;
    return aero + mass * GRAVITY * (F_ROLL * cos(grade) + sin(grade));
}

static double wheel_torque_for(double accel, double v, double mass, double grade) {
    return WHEEL_R * (mass * accel + resistance(v, mass, grade));
}
#endif

static double brake_limit(double mass) { return mass * BRAKE_DECEL * WHEEL_R; }

static int drives(double v, int gear) {
    double omega_sync = v / WHEEL_R * RATIO[gear - 1];
    return gear <= LAUNCH_GEAR_MAX || omega_sync >= IDLE;
}

static double max_traction(double v, int gear) {
    double omega;
    if (!drives(v, gear)) return 0.0;
    omega = v / WHEEL_R * RATIO[gear - 1];
    if (IDLE > omega) omega = IDLE;
    return grid1(&FULL_LOAD, omega) * RATIO[gear - 1] * ETA;
}

#if !RESIDUAL
static int gear_allowed(double v, int from, int to) {
    double omega;
    if (to < 1 || to > ASST_N_GEARS) return 0;
    omega = v / WHEEL_R * RATIO[to - 1];
    if (omega > GOVERNOR) return 0;
    return !(to > from && omega < IDLE);
}
#endif

static double clamp(double x, double lo, double hi) {
    if (lo > x) x = lo;
    if (hi < x) x = hi;
    return x;
}

static double bounded(double x) { return x > OBS_BOUND ? OBS_BOUND : x < -OBS_BOUND ? -OBS_BOUND : x; }

#if RESIDUAL
/* ---- the anti-chatter baseline (ecoassist/world/controllers.py BaselineController) ---- */

static int best_gear(double v, int current, double torque) {
    int best = current, most = current, g;
    double best_fuel = INFINITY, best_traction = -INFINITY;
    for (g = 1; g <= ASST_N_GEARS; ++g) {
        double ratio = RATIO[g - 1], omega_sync = v / WHEEL_R * ratio, omega, traction, t_e, t_low, fuel;
        int locked, drv;
        if (g != current && (omega_sync > GOVERNOR || (g > current && omega_sync < IDLE))) continue;
        locked = omega_sync >= IDLE;
        omega = locked ? omega_sync : IDLE;
        drv = locked || g <= LAUNCH_GEAR_MAX;
        traction = drv ? grid1(&FULL_LOAD, omega) * ratio * ETA : 0.0;
        if (traction > best_traction) {
            best_traction = traction;
            most = g;
        }
        if (torque > traction) continue;
        t_e = torque >= 0 ? torque / (ratio * ETA) : torque * ETA / ratio;
        t_low = locked ? grid1(&MOTORING, omega) : 0.0;
        if (t_e <= t_low || !drv) t_e = t_low;
        if (locked && t_e <= t_low) {
            fuel = 0.0;
        } else {
            fuel = fuel_map(omega, t_e);
            if (0.0 > fuel) fuel = 0.0;
        }
        if (fuel < best_fuel - 1e-12 || (fabs(fuel - best_fuel) <= 1e-12 && g == current)) {
            best = g;
            best_fuel = fuel;
        }
    }
    return best_fuel < INFINITY ? best : most;
}

/* the baseline's command under each option's dwell (BaselineController.commands) */
static void proposals(const AsstState *s, const AsstInputs *in, double torque[3], int gear[3]) {
    double t = wheel_torque_for(in->a_des, in->ego_speed, in->mass, in->grade), lo = -brake_limit(in->mass);
    int k, best = 0, searched = 0;
    for (k = 0; k < 3; ++k) {
        int g;
        if (in->shifting || s->since_shift < DWELL[k]) {
            g = in->gear;
        } else {
            if (!searched) {
                best = best_gear(in->ego_speed, in->gear, t);
                searched = 1;
            }
            g = best;
        }
        gear[k] = g;
        torque[k] = clamp(t, lo, max_traction(in->ego_speed, g));
    }
}
#endif

/* ---- the policy (ecoassist/world/adapter.py, agents/mpo/policy.py) ---- */

static void dense(int n_out, int n_in, const double *w, const double *b, const double *x, double *y, int elu) {
    int i, j;
    for (i = 0; i < n_out; ++i) {
        double acc = b[i];
        for (j = 0; j < n_in; ++j) acc += w[i * n_in + j] * x[j];
        y[i] = elu ? (acc > 0.0 ? acc : expm1(acc)) : acc;
    }
}

/* the deterministic action: u = tanh(mean) and the most likely allowed gear option (first on ties) */
static void actor(const float obs[N_OBS], const int mask[3], double *u, int *option) {
    double a[N_HIDDEN_MAX], b[N_HIDDEN_MAX], head[5], best = -INFINITY;
    int k;
    for (k = 0; k < N_OBS; ++k) a[k] = (double)obs[k];
@FORWARD@
    *u = (double)(float)tanh((double)(float)head[0]);
    *option = 1;
    for (k = 0; k < 3; ++k)
        if (mask[k] && head[2 + k] > best) {
            best = head[2 + k];
            *option = k;
        }
}

static void observe(const AsstState *s, const AsstInputs *in, double brake, const double base_t[3],
                    const int base_g[3], float obs[N_OBS]) {
    int vis = in->lead_visible;
    double v[N_OBS];
    int k;
    v[0] = in->ego_speed / SPEED_SCALE;
    v[1] = vis ? (in->lead_speed - in->ego_speed) / SPEED_SCALE : 0.0;
    v[2] = bounded(in->a_des / ACCEL_SCALE);
    v[3] = bounded(in->ego_accel / ACCEL_SCALE);
    v[4] = (vis ? in->radar_gap : RADAR_RANGE) / RADAR_RANGE;
    v[5] = (double)in->gear / (double)ASST_N_GEARS;
    v[6] = in->mass / MASS_MAX;
    v[7] = in->grade / GRADE_SCALE;
    v[8] = vis ? 1.0 : 0.0;
    v[9] = in->shifting ? 1.0 : 0.0;
    v[10] = bounded(s->last_applied / brake);
#if RESIDUAL
    {
        long long t = s->since_shift < DWELL[2] ? s->since_shift : DWELL[2];
        v[11] = bounded(base_t[1] / brake);
        v[12] = (double)(base_g[0] - in->gear);
        v[13] = (double)(base_g[1] - in->gear);
        v[14] = (double)(base_g[2] - in->gear);
        v[15] = (double)t / (double)(DWELL[2] > 1 ? DWELL[2] : 1);
    }
#else
    (void)base_t;
    (void)base_g;
#endif
    for (k = 0; k < N_OBS; ++k) obs[k] = (float)v[k];
}

/* ---- the step ---- */

void asst_reset(AsstState *s) {
    s->k = 0;
    s->started = 0;
    s->since_shift = BIG_SINCE_SHIFT;
    s->last_gear = 1;
    s->u = 0.0;
    s->option = 1;
    s->cmd_torque = 0.0;
    s->cmd_gear = 1;
    s->last_applied = 0.0;
}

static int refuse(char *msg, int msg_len, const char *name, double value) {
    snprintf(msg, (size_t)msg_len, "input %s = %g is not usable", name, value);
    return -1;
}

int asst_step(AsstState *s, int agent_period, const AsstInputs *in, AsstOutputs *out, char *msg, int msg_len) {
    double brake, base_t[3] = {0.0, 0.0, 0.0}, proposed, t_max, x[ECBF_N_IN], y[ECBF_N_OUT];
    int base_g[3] = {0, 0, 0}, gear;
    const double *r[8];
    static const char *names[8] = {"radar_gap", "lead_speed", "lead_accel", "ego_speed", "ego_accel", "a_des",
                                   "mass", "grade"};
    int k;
    r[0] = &in->radar_gap; r[1] = &in->lead_speed; r[2] = &in->lead_accel; r[3] = &in->ego_speed;
    r[4] = &in->ego_accel; r[5] = &in->a_des; r[6] = &in->mass; r[7] = &in->grade;
    for (k = 0; k < 8; ++k)
        if (!isfinite(*r[k])) return refuse(msg, msg_len, names[k], *r[k]);
    if (!(in->mass > 0.0)) return refuse(msg, msg_len, "mass", in->mass);
    if (in->gear < 1 || in->gear > ASST_N_GEARS) return refuse(msg, msg_len, "gear", (double)in->gear);
    if (agent_period < 1) return refuse(msg, msg_len, "agent_period", (double)agent_period);
    if (!s->started) { /* BaselineController.reset: the first state's gear, no shift yet */
        s->last_gear = in->gear;
        s->since_shift = BIG_SINCE_SHIFT;
        s->started = 1;
    }
    brake = brake_limit(in->mass);
#if RESIDUAL
    if (in->gear != s->last_gear) { /* the dwell timer ticks once per plant step */
        s->since_shift = 0;
        s->last_gear = in->gear;
    } else {
        s->since_shift += 1;
    }
    proposals(s, in, base_t, base_g);
#endif
    if (s->k % agent_period == 0) {
        float obs[N_OBS];
        int mask[3], option;
        double u;
#if RESIDUAL
        mask[0] = base_g[0] != base_g[1];
        mask[1] = 1;
        mask[2] = base_g[2] != base_g[1];
#else
        mask[0] = !in->shifting && gear_allowed(in->ego_speed, in->gear, in->gear - 1);
        mask[1] = 1;
        mask[2] = !in->shifting && gear_allowed(in->ego_speed, in->gear, in->gear + 1);
#endif
        observe(s, in, brake, base_t, base_g, obs);
        actor(obs, mask, &u, &option);
        u = clamp(u, -1.0, 1.0);
        s->u = u;
        s->option = mask[option] ? option : 1;
        s->cmd_torque = u * brake;
        s->cmd_gear = in->gear + (s->option - 1);
    }
    s->k += 1;
#if RESIDUAL
    gear = base_g[s->option];
    proposed = clamp(base_t[s->option] + s->u * RESIDUAL_SCALE * brake, -brake, max_traction(in->ego_speed, gear));
#else
    gear = s->cmd_gear;
    proposed = s->cmd_torque;
#endif
    out->gear = gear;
    out->proposed = proposed;
    if (in->lead_visible) { /* the ECBF (ecoassist/safety/filter.py EcbfFilter.project) */
        t_max = max_traction(in->ego_speed, in->gear);
        x[ECBF_IN_GAP_M] = in->radar_gap;
        x[ECBF_IN_SPEED_MPS] = in->ego_speed;
        x[ECBF_IN_LEAD_SPEED_MPS] = in->lead_speed;
        x[ECBF_IN_LEAD_ACCEL_MPS2] = WORST_CASE_LEAD ? (in->lead_speed > 0.0 ? -WORST_CASE_DECEL : 0.0)
                                                    : in->lead_accel;
        x[ECBF_IN_MASS_KG] = in->mass;
        x[ECBF_IN_GRADE_RAD] = in->grade;
        x[ECBF_IN_TORQUE_NM] = proposed;
        x[ECBF_IN_TORQUE_MIN_NM] = -brake;
        x[ECBF_IN_TORQUE_MAX_NM] = t_max;
        ecbf_filter(x, y);
        out->torque = y[ECBF_OUT_TORQUE_NM];
        out->h = y[ECBF_OUT_H_M];
        out->intervened = fabs(out->torque - proposed) > INTERVENTION_TOL_NM;
        out->infeasible = y[ECBF_OUT_INFEASIBLE] > 0.5;
    } else { /* nothing to protect: passed through */
        out->torque = proposed;
        out->h = NAN;
        out->intervened = 0;
        out->infeasible = 0;
    }
    s->last_applied = out->torque;
    return 0;
}
"""


def _forward(design: AssistantDesign) -> tuple[str, str, int]:
    """The layers' constants and the forward pass's C (ping-pong between buffers a and b)."""
    consts, lines = [], []
    layers = [*design.torso, design.head]
    bufs = ("a", "b")
    widest = design.n_obs
    for i, layer in enumerate(layers):
        n_out, n_in = layer.weight.shape
        widest = max(widest, n_out)
        consts.append(_array(f"W{i}", layer.weight) + _array(f"B{i}", layer.bias))
        src = bufs[i % 2]
        last = i == len(layers) - 1
        dst = "head" if last else bufs[(i + 1) % 2]
        lines.append(f"    dense({n_out}, {n_in}, W{i}, B{i}, {src}, {dst}, {0 if last else 1});")
    if layers[-1].weight.shape[0] != 5:
        raise ValueError("the actor's head must give [mean | std | 3 logits]")
    return "\n".join(consts), "\n".join(lines), widest


def sources(design: AssistantDesign) -> dict[str, str]:
    """assistant.h and assistant.c of a design."""
    spec = design.spec
    if design.mode not in ("plain", "residual"):
        raise ValueError(f"unknown policy mode {design.mode!r}")
    n_expected = 16 if design.mode == "residual" else 11
    if design.n_obs != n_expected:
        raise ValueError(f"the actor observes {design.n_obs} values; the {design.mode} mode gives {n_expected}")
    layers, forward, widest = _forward(design)
    fm = spec.fuel_map
    ratios = [spec.total_ratio(g) for g in range(1, spec.n_gears + 1)]
    worst = design.ecbf.lead_accel == "worst_case"
    subst = {
        "N_GEARS": str(spec.n_gears), "AGENT_PERIOD": str(design.agent_period), "STEP_S": _d(design.step_s),
        "POLICY": design.policy_sha256[:16] or "(unnamed)", "MODE": design.mode, "VEHICLE": spec.name,
        "RESIDUAL": "1" if design.mode == "residual" else "0", "N_OBS": str(design.n_obs),
        "N_HIDDEN_MAX": str(widest), "WHEEL_R": _d(spec.wheel_radius_m), "ETA": _d(spec.efficiency),
        "IDLE": _d(spec.idle_speed_radps), "GOVERNOR": _d(spec.governor_speed_radps),
        "LAUNCH_GEAR_MAX": str(spec.launch_gear_max), "RHO": _d(spec.air_density_kgpm3),
        "AREA": _d(spec.frontal_area_m2), "CD": _d(spec.drag_coefficient), "F_ROLL": _d(spec.rolling_resistance),
        "GRAVITY": _d(spec.gravity_mps2), "BRAKE_DECEL": _d(spec.brake_max_deceleration_mps2),
        "MASS_MAX": _d(spec.mass_max_kg), "RADAR_RANGE": _d(design.radar_range_m),
        "RESIDUAL_SCALE": _d(design.residual_scale), "WORST_CASE": "1" if worst else "0",
        "WORST_CASE_DECEL": _d(design.ecbf.worst_case_lead_decel_mps2), "BIG": str(BIG_SINCE_SHIFT),
        "DWELLS": ", ".join(str(int(d)) for d in design.dwell_steps), "RATIOS": _array("RATIO", ratios),
        "FULL_LOAD": _grid1("FULL_LOAD", spec.full_load), "MOTORING": _grid1("MOTORING", spec.motoring),
        "FUEL_X0": _d(fm.x0), "FUEL_DX": _d(fm.dx), "FUEL_NX": str(fm.nx), "FUEL_Y0": _d(fm.y0),
        "FUEL_DY": _d(fm.dy), "FUEL_NY": str(fm.ny), "FUEL": _array("FUEL", fm.values), "LAYERS": layers,
        "FORWARD": forward,
    }

    def fill(text: str) -> str:
        for k, v in subst.items():
            text = text.replace(f"@{k}@", v)
        if "@" in text.replace("@@", ""):
            left = text[text.index("@"):text.index("@") + 30]
            raise AssertionError(f"unfilled placeholder near {left!r}")
        return text

    return {"assistant.h": fill(HEADER), "assistant.c": fill(BODY)}
