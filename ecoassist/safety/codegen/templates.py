"""The text of the standalone C package for one filter: ecbf.h (the API, with the rows and constants
spelled out), ecbf.c (CasADi's code for the closed form and the qrqp path, wrapped by a small
hand-written API), the harness ecbf_test.c (reference vectors computed in Python) and README.md.
Pure functions of the filter's equations: the same design gives the same bytes."""

from __future__ import annotations

import casadi as ca
import numpy as np

from ecoassist import __version__
from ecoassist.safety.codegen.build import HARNESS_COMMAND, EcbfSources
from ecoassist.safety.qp import N_OUT, OUT_NAMES, FilterEquations

# The harness accepts the C when every output is within this of the Python reference, relative to
# max(|reference|, 1): both evaluate the same expression graph in double precision, so they agree to
# a few ulps; the floor of 1 keeps near-zero outputs (h at the boundary) from inflating the ratio.
HARNESS_REL_TOL = 1e-9

_IN_DOC = {
    "gap_m": "z, gap to the lead (radar) [m]",
    "speed_mps": "v_h, own speed [m/s]",
    "lead_speed_mps": "v_l, lead speed (radar) [m/s]",
    "lead_accel_mps2": "a_l, lead acceleration: radar estimate or worst-case bound [m/s^2]",
    "mass_kg": "m, vehicle mass [kg]",
    "grade_rad": "theta, road grade (uphill > 0) [rad]",
    "torque_nm": "T_a, proposed wheel torque (traction > 0, braking < 0) [N m]",
    "torque_min_nm": "T_min, braking limit (negative) [N m]",
    "torque_max_nm": "T_max, full-load traction in the current gear [N m]",
    "delivered_torque_nm": "T_d, the wheel torque the lagging actuator delivers now (observer estimate) [N m]",
}
_OUT_DOC = {
    "torque_nm": "T*, safe wheel torque to apply [N m]",
    "h_m": "h = z - z0, barrier value [m]",
    "bound_mps2": "-K_alpha eta_b + margin, the ECBF row's right-hand side [m/s^2]",
    "infeasible": "1 when no torque in [T_min, T_max] meets the rows, or an input is not finite (then T* = T_min), "
                  "else 0",
    "slack": "the rows' violation at T_min when infeasible (inf for a non-finite input), else 0",
}


def _macro(name: str) -> str:
    return name.upper()


def casadi_source(eq: FilterEquations) -> str:
    """CasADi's C for the closed form, the qrqp path and its fallback (one translation unit)."""
    cg = ca.CodeGenerator("ecbf_casadi.c", {"with_header": False})
    for f in (eq.closed_form, eq.qp, eq.fallback):
        cg.add(f)
    return cg.dump()


def row_descriptions(eq: FilterEquations) -> list[str]:
    """One line per row the filter enforces, in the order of the rows (plain text for C comments and Markdown)."""
    e = eq.gap_row
    k = ", ".join(f"{g:g}" for g in e.gains)
    if eq.lagged:
        lines = [f"ECBF row, the delivered torque a state, dT_d/dt = (T - T_d) / {eq.torque_lag_s:g}"
                 f": h^(3) >= -k1 h - k2 h^(1) - k3 h^(2) + margin, h = z - z0 (relative degree {e.relative_degree}),"
                 f" K_alpha = [{k}] (the paper's poles and -1/tau), a_l held over the step"]
    else:
        lines = [f"ECBF row (paper eq. 13-16): a_l + F_r(v_h, m, theta)/m - T/(m r_w) >= -k1 (z - z0) - k2 (v_l - v_h)"
                 f" + margin, h = z - z0, K_alpha = [{k}]"]
    b, s = eq.design.braking, eq.design.stopping
    if b is not None:
        lines.append(f"braking-distance row: h_b = z - z0 - max(v_h - v_l, 0)^2 / (2 * {b.decel_mps2:g})"
                     f", dh_b/dt >= -{b.gain:g} h_b (safe against a lead that holds its speed)")
    if s is not None:
        lines.append(
            f"stopping row: h_s = z - z0 - {eq.stopping_delay_s:g} v_h + v_l^2 / (2 a_L) - v_h^2 / (2 a_b), "
            f"dh_s/dt >= -{s.gain:g} h_s with the lead braking at its worst"
            f" (a_l = -{s.lead_decel_mps2:g}),"
            f" a_b = {eq.brake_decel_mps2:g} + g (f cos(theta) + sin(theta)) - margin,"
            f" a_L = max({s.lead_decel_mps2:g}, a_b): from h_s >= 0 the truck can stop behind a lead"
            f" braking at up to {s.lead_decel_mps2:g} m/s^2")
    return lines


def _start_condition(eq: FilterEquations, times: str) -> str:
    """The guaranteed set's conditions beyond h >= 0 (derivation.Ecbf.in_guaranteed_set). With a lag the chain
    is factored with the paper's poles first (EcbfFilter.in_guaranteed_set): the paper's set, and its row
    holding at the delivered torque."""
    if not eq.lagged:
        return f"(v_l - v_h) + {eq.gap_row.poles[0]:.6g}{times} h >= 0"
    p1, p2 = eq.paper_poles
    return (f"(v_l - v_h) + {p1:.6g}{times} h >= 0 and h'' + {p1 + p2:.6g}{times} h' + {p1 * p2:.6g}{times} h >= 0"
            f" (h'' = a_l - a_h at the delivered torque T_d)")


def header_source(eq: FilterEquations, params_name: str) -> str:
    e = eq.gap_row
    k = ", ".join(f"{g:g}" for g in e.gains)
    poles = ", ".join(f"-{p:.6g}" for p in e.poles)
    veh = ", ".join(f"{n} = {v:g}" for n, v in eq.vehicle)
    rows = "\n".join(f" *   ({i + 1}) {line}" for i, line in enumerate(row_descriptions(eq)))
    names, rd = eq.in_names, e.relative_degree
    ins = "\n".join(f" *   in[{i}]  {_macro('ecbf_in_' + n):<24} {_IN_DOC[n]}" for i, n in enumerate(names))
    outs = "\n".join(f" *   out[{i}] {_macro('ecbf_out_' + n):<24} {_OUT_DOC[n]}" for i, n in enumerate(OUT_NAMES))
    idx = "\n".join(
        [f"#define {_macro('ecbf_in_' + n)} {i}" for i, n in enumerate(names)]
        + [f"#define {_macro('ecbf_out_' + n)} {i}" for i, n in enumerate(OUT_NAMES)]
    )
    return f"""/* ecbf.h: exponential control barrier function (ECBF) safety filter for a truck following a lead.
 * Generated by EcoAssist {__version__} with CasADi {ca.__version__} for the parameter set '{params_name}'
 * (design {eq.digest()[:16]}). Do not edit; regenerate with `ecoassist codegen-ecbf`.
 *
 *   T* = argmin 1/2 (T - T_a)^2  s.t.  every row below, T_min <= T <= T_max
{rows}
 *   F_r = 1/2 rho A c_d v_h^2 + m g f cos(theta) + m g sin(theta)
 *
 * (Hailemichael et al., eq. 13-16; h = z - z0 has relative degree {rd}, derived from the symbolic model.)
 * Constants: z0 = {eq.design.z0_m:g} m, K_alpha = [{k}] (poles {poles} 1/s), margin = {eq.design.margin_mps2:g} m/s^2;
 * {veh}.
 * Both entry points enforce every row: ecbf_filter in closed form (exact), ecbf_filter_qp with qrqp.
 * When no torque in [T_min, T_max] satisfies the rows, both return T* = T_min and flag the step; a
 * non-finite input (NaN or inf, except T_max = +inf) fails closed the same way (T* = 0 if T_min itself
 * is not finite). The outputs h and bound are those of row (1).
 * The guarantee h >= 0 holds from states with h >= 0 and {_start_condition(eq, "")} while the
 * rows stay feasible (braking authority); a sampled controller meets it up to its sampling error.
 *
 * Inputs, in[ECBF_N_IN] (SI units):
{ins}
 * Outputs, out[ECBF_N_OUT]:
{outs}
 * All functions return 0. They are re-entrant (no static state), allocate nothing and need only libm.
 */
#ifndef ECBF_H
#define ECBF_H

#ifdef __cplusplus
extern "C" {{
#endif

#define ECBF_N_IN {len(names)}
#define ECBF_N_OUT {N_OUT}
{idx}
#define ECBF_DESIGN "{eq.digest()}"

/* One state: the exact closed form of the QP (one input, every row). */
int ecbf_filter(const double in[ECBF_N_IN], double out[ECBF_N_OUT]);
/* One state: the general path (qrqp active-set QP over all rows). */
int ecbf_filter_qp(const double in[ECBF_N_IN], double out[ECBF_N_OUT]);
/* n states, row-major: in[n][ECBF_N_IN] -> out[n][ECBF_N_OUT]. */
int ecbf_filter_batch(long n, const double *in, double *out);
int ecbf_filter_qp_batch(long n, const double *in, double *out);

#ifdef __cplusplus
}}
#endif

#endif /* ECBF_H */
"""


def _work_arrays(prefix: str, f: ca.Function) -> str:
    sizes = {"ARG": f.sz_arg(), "RES": f.sz_res(), "IW": f.sz_iw(), "W": f.sz_w()}
    return "\n".join(f"#define {prefix}_SZ_{k} {max(int(v), 1)}" for k, v in sizes.items())


def _call(prefix: str, fn: str) -> str:
    return (
        f"  const casadi_real *arg[{prefix}_SZ_ARG] = {{in}};\n"
        f"  casadi_real *res[{prefix}_SZ_RES] = {{out}};\n"
        f"  casadi_int iw[{prefix}_SZ_IW];\n"
        f"  casadi_real w[{prefix}_SZ_W];\n"
        f"  return {fn}(arg, res, iw, w, 0);\n"
    )


def c_source(eq: FilterEquations, params_name: str) -> str:
    """ecbf.c: CasADi's code (its unused `mem`/`iw` parameters silenced) and the hand-written API."""
    return f"""/* ecbf.c: ECBF safety filter for the parameter set '{params_name}' (see ecbf.h). Generated by EcoAssist.
 * CasADi's code first (its unused `mem` parameters silenced), then the API of ecbf.h. */
#include "ecbf.h"

#if defined(__GNUC__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif
{casadi_source(eq)}
#if defined(__GNUC__)
#pragma GCC diagnostic pop
#endif

/* --- the API of ecbf.h over CasADi's calling convention ------------------------------------------ */

{_work_arrays("ECBF_CF", eq.closed_form)}
{_work_arrays("ECBF_QP", eq.qp)}
{_work_arrays("ECBF_FB", eq.fallback)}

int ecbf_filter(const double in[ECBF_N_IN], double out[ECBF_N_OUT]) {{
{_call("ECBF_CF", "ecbf_closed_form")}}}

static int ecbf_fallback(const double in[ECBF_N_IN], double out[ECBF_N_OUT]) {{
{_call("ECBF_FB", "ecbf_qp_fallback")}}}

static int ecbf_qp_call(const double in[ECBF_N_IN], double out[ECBF_N_OUT]) {{
{_call("ECBF_QP", "ecbf_qp")}}}

int ecbf_filter_qp(const double in[ECBF_N_IN], double out[ECBF_N_OUT]) {{
  /* qrqp stops without outputs when it finds no search direction (an infeasible QP): brake */
  if (ecbf_qp_call(in, out) != 0) return ecbf_fallback(in, out);
  return 0;
}}

int ecbf_filter_batch(long n, const double *in, double *out) {{
  long i;
  for (i = 0; i < n; ++i) ecbf_filter(in + i * ECBF_N_IN, out + i * ECBF_N_OUT);
  return 0;
}}

int ecbf_filter_qp_batch(long n, const double *in, double *out) {{
  long i;
  for (i = 0; i < n; ++i) ecbf_filter_qp(in + i * ECBF_N_IN, out + i * ECBF_N_OUT);
  return 0;
}}
"""


def _c_matrix(name: str, a: np.ndarray) -> str:
    rows = ",\n".join("  {" + ", ".join(repr(float(x)) for x in row) + "}" for row in a)
    return f"static const double {name}[{a.shape[0]}][{a.shape[1]}] = {{\n{rows}\n}};\n"


def harness_source(inputs: np.ndarray, ref_closed: np.ndarray, ref_qp: np.ndarray) -> str:
    n = inputs.shape[0]
    return f"""/* ecbf_test.c: checks ecbf.c against {n} reference states computed by the CasADi model in Python,
 * then times both entry points. Build and run:
 *   {HARNESS_COMMAND} && ./ecbf_test
 * Exit status 0 when every output agrees to {HARNESS_REL_TOL:g} relative to max(|reference|, 1), else 1. */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "ecbf.h"

#define N_REF {n}
#define REL_TOL {HARNESS_REL_TOL!r}

{_c_matrix("REF_IN", inputs)}
{_c_matrix("REF_CLOSED", ref_closed)}
{_c_matrix("REF_QP", ref_qp)}
typedef int (*ecbf_fn)(const double *in, double *out);

static double now_s(void) {{
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}}

static double max_rel_error(ecbf_fn fn, const double ref[N_REF][ECBF_N_OUT]) {{
  double out[ECBF_N_OUT], worst = 0.0;
  int i, j;
  for (i = 0; i < N_REF; ++i) {{
    fn(REF_IN[i], out);
    for (j = 0; j < ECBF_N_OUT; ++j) {{
      double e = fabs(out[j] - ref[i][j]) / fmax(fabs(ref[i][j]), 1.0);
      if (!(e <= worst)) worst = e; /* NaN counts as a mismatch */
    }}
  }}
  return worst;
}}

static volatile double sink;

static double ns_per_call(ecbf_fn fn, long reps) {{
  double out[ECBF_N_OUT], best = 1e300, acc = 0.0;
  int trial, i;
  long r;
  for (trial = 0; trial < 3; ++trial) {{
    double t0 = now_s(), dt;
    for (r = 0; r < reps; ++r)
      for (i = 0; i < N_REF; ++i) {{
        fn(REF_IN[i], out);
        acc += out[0];
      }}
    dt = (now_s() - t0) / ((double)reps * N_REF) * 1e9;
    if (dt < best) best = dt;
  }}
  sink = acc;
  return best;
}}

int main(int argc, char **argv) {{
  long reps = argc > 1 ? atol(argv[1]) : 2000;
  double e_cf = max_rel_error(ecbf_filter, REF_CLOSED);
  double e_qp = max_rel_error(ecbf_filter_qp, REF_QP);
  double t_cf = ns_per_call(ecbf_filter, reps * 10);
  double t_qp = ns_per_call(ecbf_filter_qp, reps);
  printf("closed form: max rel error %.3g over %d states, %.2f ns/call\\n", e_cf, N_REF, t_cf);
  printf("qrqp:        max rel error %.3g over %d states, %.2f ns/call\\n", e_qp, N_REF, t_qp);
  if (e_cf > REL_TOL || e_qp > REL_TOL) {{
    printf("MISMATCH: tolerance %g\\n", REL_TOL);
    return 1;
  }}
  printf("OK\\n");
  return 0;
}}
"""


def readme_source(eq: FilterEquations, params_name: str, n_ref: int) -> str:
    e, d = eq.gap_row, eq.design
    poles = ", ".join(f"-{p:.6g}" for p in e.poles)
    rows = "\n".join(f"{i + 1}. {line}" for i, line in enumerate(row_descriptions(eq)))
    return f"""# ECBF safety filter, parameter set `{params_name}` (generated)

Files: `ecbf.h` (API, inputs and outputs with units, the constants), `ecbf.c` (CasADi-generated code
plus a small API), `ecbf_test.c` (a harness with {n_ref} reference states computed by the CasADi model
in Python).

    {HARNESS_COMMAND} && ./ecbf_test

The harness prints the largest relative deviation from the reference and ns per call for both
entry points, and exits 1 on a mismatch (tolerance {HARNESS_REL_TOL:g}). C99, libm only, no allocation,
re-entrant.

The filter enforces {len(eq.rows)} row(s):

{rows}

- `ecbf_filter(in, out)`: the QP in closed form (exact): each row bounds T, T* = T_a clipped to the
  intersection with [T_min, T_max]; T* = T_min and `infeasible` = 1 when the intersection is empty.
- `ecbf_filter_qp(in, out)`: the same QP by qrqp (the general path for several inputs).
- `ecbf_filter_batch`, `ecbf_filter_qp_batch`: n states, row-major.
- A non-finite input (NaN, inf; T_max may be +inf) fails closed: T* = T_min, `infeasible` = 1,
  `slack` = inf (T* = 0 if T_min itself is not finite).

Design: z0 = {d.z0_m:g} m, K_alpha = {list(e.gains)} (poles {poles} 1/s), margin {d.margin_mps2:g} m/s^2,
relative degree {e.relative_degree} of h = z - z0 (computed from the model).
The guarantee h >= 0 needs, at the start, h >= 0 and {_start_condition(eq, " *")}, and enough
braking authority along the way; call it at the plant's communication rate.
Design hash: `{eq.digest()}`.
"""


def sources(eq: FilterEquations, params_name: str) -> EcbfSources:
    return EcbfSources(c=c_source(eq, params_name), h=header_source(eq, params_name))


