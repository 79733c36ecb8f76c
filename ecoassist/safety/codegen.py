"""The ECBF filter as standalone C: CasADi generates the closed form and the qrqp path, a small
hand-written API wraps them (ecbf.h), and a harness checks the C against reference vectors computed
here in Python and times it.

The same C runs in our loop: `compiled_library` builds it once into a shared library, cached by the
sha256 of the sources and the compile command under fmu/build/ecbf/<hash>/, and `CLibrary` calls it
through ctypes.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from ecoassist import __version__
from ecoassist.io import write_all_atomic, write_text_atomic
from ecoassist.models.truck import brake_limit_nm
from ecoassist.safety.derivation import SafetyError
from ecoassist.safety.qp import IN_NAMES, N_IN, N_OUT, OUT_NAMES, FilterDesign

BUILD_DIR = Path(__file__).resolve().parents[2] / "fmu" / "build" / "ecbf"
CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")
HARNESS_COMMAND = "gcc -std=c99 -Wall -Wextra -Werror -O2 ecbf.c ecbf_test.c -o ecbf_test -lm"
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


def casadi_source(design: FilterDesign) -> str:
    """CasADi's C for the closed form, the qrqp path and its fallback (one translation unit)."""
    cg = ca.CodeGenerator("ecbf_casadi.c", {"with_header": False})
    for f in (design.closed_form, design.qp, design.fallback):
        cg.add(f)
    return cg.dump()


def row_descriptions(design: FilterDesign) -> list[str]:
    """One line per row the filter enforces, in the order of the rows (plain text for C comments and Markdown)."""
    e = design.ecbf
    k = ", ".join(f"{g:g}" for g in e.gains)
    lines = [f"ECBF row (paper eq. 13-16): a_l + F_r(v_h, m, theta)/m - T/(m r_w) >= -k1 (z - z0) - k2 (v_l - v_h)"
             f" + margin, h = z - z0, K_alpha = [{k}]"]
    if design.braking_row:
        lines.append(f"braking-distance row: h_b = z - z0 - max(v_h - v_l, 0)^2 / (2 * {design.braking_decel_mps2:g})"
                     f", dh_b/dt >= -{design.braking_gain:g} h_b (safe against a lead that holds its speed)")
    if design.stopping_row:
        lines.append(
            f"stopping row: h_s = z - z0 - {design.delay_s:g} v_h + v_l^2 / (2 a_L) - v_h^2 / (2 a_b), "
            f"dh_s/dt >= -{design.stopping_gain:g} h_s with the lead braking at its worst"
            f" (a_l = -{design.lead_decel_mps2:g}),"
            f" a_b = {design.brake_decel_mps2:g} + g (f cos(theta) + sin(theta)) - margin,"
            f" a_L = max({design.lead_decel_mps2:g}, a_b): from h_s >= 0 the truck can stop behind a lead"
            f" braking at up to {design.lead_decel_mps2:g} m/s^2")
    return lines


def header_source(design: FilterDesign, params_name: str) -> str:
    e = design.ecbf
    k = ", ".join(f"{g:g}" for g in e.gains)
    poles = ", ".join(f"-{p:.6g}" for p in e.poles)
    veh = ", ".join(f"{n} = {v:g}" for n, v in design.vehicle)
    rows = "\n".join(f" *   ({i + 1}) {line}" for i, line in enumerate(row_descriptions(design)))
    ins = "\n".join(f" *   in[{i}]  {_macro('ecbf_in_' + n):<24} {_IN_DOC[n]}" for i, n in enumerate(IN_NAMES))
    outs = "\n".join(f" *   out[{i}] {_macro('ecbf_out_' + n):<24} {_OUT_DOC[n]}" for i, n in enumerate(OUT_NAMES))
    idx = "\n".join(
        [f"#define {_macro('ecbf_in_' + n)} {i}" for i, n in enumerate(IN_NAMES)]
        + [f"#define {_macro('ecbf_out_' + n)} {i}" for i, n in enumerate(OUT_NAMES)]
    )
    return f"""/* ecbf.h: exponential control barrier function (ECBF) safety filter for a truck following a lead.
 * Generated by EcoAssist {__version__} with CasADi {ca.__version__} for the parameter set '{params_name}'
 * (design {design.digest()[:16]}). Do not edit; regenerate with `ecoassist codegen-ecbf`.
 *
 *   T* = argmin 1/2 (T - T_a)^2  s.t.  every row below, T_min <= T <= T_max
{rows}
 *   F_r = 1/2 rho A c_d v_h^2 + m g f cos(theta) + m g sin(theta)
 *
 * (Hailemichael et al., eq. 13-16; h = z - z0 has relative degree 2, derived from the symbolic model.)
 * Constants: z0 = {design.z0:g} m, K_alpha = [{k}] (poles {poles} 1/s), margin = {design.margin_mps2:g} m/s^2;
 * {veh}.
 * Both entry points enforce every row: ecbf_filter in closed form (exact), ecbf_filter_qp with qrqp.
 * When no torque in [T_min, T_max] satisfies the rows, both return T* = T_min and flag the step; a
 * non-finite input (NaN or inf, except T_max = +inf) fails closed the same way (T* = 0 if T_min itself
 * is not finite). The outputs h and bound are those of row (1).
 * The guarantee h >= 0 holds from states with h >= 0 and (v_l - v_h) + {e.poles[0]:.6g} h >= 0 while the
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

#define ECBF_N_IN {N_IN}
#define ECBF_N_OUT {N_OUT}
{idx}
#define ECBF_DESIGN "{design.digest()}"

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


def c_source(design: FilterDesign, params_name: str) -> str:
    """ecbf.c: CasADi's code (its unused `mem`/`iw` parameters silenced) and the hand-written API."""
    return f"""/* ecbf.c: ECBF safety filter for the parameter set '{params_name}' (see ecbf.h). Generated by EcoAssist.
 * CasADi's code first (its unused `mem` parameters silenced), then the API of ecbf.h. */
#include "ecbf.h"

#if defined(__GNUC__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif
{casadi_source(design)}
#if defined(__GNUC__)
#pragma GCC diagnostic pop
#endif

/* --- the API of ecbf.h over CasADi's calling convention ------------------------------------------ */

{_work_arrays("ECBF_CF", design.closed_form)}
{_work_arrays("ECBF_QP", design.qp)}
{_work_arrays("ECBF_FB", design.fallback)}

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


# --- reference vectors and the harness ----------------------------------------------------------------


def reference_states(spec_or_params, n: int, seed: int = 0) -> np.ndarray:
    """n random filter inputs (N_IN columns) over the envelope, a mix of free, active and infeasible steps."""
    p = spec_or_params
    if hasattr(p, "brakes"):  # TruckParameters
        decel, m_lo, m_hi, r_w = (p.brakes.max_deceleration_mps2, p.vehicle.mass_min_kg, p.vehicle.mass_max_kg,
                                  p.vehicle.wheel_radius_m)
    else:  # VehicleSpec
        decel, m_lo, m_hi, r_w = p.brake_max_deceleration_mps2, p.mass_min_kg, p.mass_max_kg, p.wheel_radius_m
    rng = np.random.default_rng(seed)
    v_h = rng.uniform(0.0, 25.0, n)
    mass = rng.uniform(m_lo, m_hi, n)
    t_min = -brake_limit_nm(mass, decel, r_w)
    t_max = rng.uniform(2e3, 6e4, n)
    return np.column_stack([
        rng.uniform(0.0, 120.0, n), v_h, np.clip(v_h + rng.uniform(-15.0, 8.0, n), 0.0, None),
        rng.uniform(-5.0, 2.0, n), mass, rng.uniform(-0.08, 0.08, n),
        rng.uniform(1.1 * t_min, 1.1 * t_max), t_min, t_max,
    ])


def evaluate(f: ca.Function, inputs: np.ndarray) -> np.ndarray:
    """A CasADi filter Function over the rows of `inputs` (n × N_IN) -> n × N_OUT."""
    inputs = np.atleast_2d(np.asarray(inputs, dtype=float))
    return np.asarray(f.map(inputs.shape[0])(inputs.T)).T.reshape(inputs.shape[0], N_OUT)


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


def readme_source(design: FilterDesign, params_name: str, n_ref: int) -> str:
    e = design.ecbf
    poles = ", ".join(f"-{p:.6g}" for p in e.poles)
    rows = "\n".join(f"{i + 1}. {line}" for i, line in enumerate(row_descriptions(design)))
    return f"""# ECBF safety filter, parameter set `{params_name}` (generated)

Files: `ecbf.h` (API, inputs and outputs with units, the constants), `ecbf.c` (CasADi-generated code
plus a small API), `ecbf_test.c` (a harness with {n_ref} reference states computed by the CasADi model
in Python).

    {HARNESS_COMMAND} && ./ecbf_test

The harness prints the largest relative deviation from the reference and ns per call for both
entry points, and exits 1 on a mismatch (tolerance {HARNESS_REL_TOL:g}). C99, libm only, no allocation,
re-entrant.

The filter enforces {len(design.rows)} row(s):

{rows}

- `ecbf_filter(in, out)`: the QP in closed form (exact): each row bounds T, T* = T_a clipped to the
  intersection with [T_min, T_max]; T* = T_min and `infeasible` = 1 when the intersection is empty.
- `ecbf_filter_qp(in, out)`: the same QP by qrqp (the general path for several inputs).
- `ecbf_filter_batch`, `ecbf_filter_qp_batch`: n states, row-major.
- A non-finite input (NaN, inf; T_max may be +inf) fails closed: T* = T_min, `infeasible` = 1,
  `slack` = inf (T* = 0 if T_min itself is not finite).

Design: z0 = {design.z0:g} m, K_alpha = {list(e.gains)} (poles {poles} 1/s), margin {design.margin_mps2:g} m/s^2,
relative degree {e.relative_degree} of h = z - z0 (computed from the model).
The guarantee h >= 0 needs, at the start, h >= 0 and (v_l - v_h) + {e.poles[0]:.6g} * h >= 0, and enough
braking authority along the way; call it at the plant's communication rate.
Design hash: `{design.digest()}`.
"""


@dataclass(frozen=True)
class EcbfSources:
    c: str
    h: str

    @property
    def sha256(self) -> str:
        return hashlib.sha256((self.c + "\0" + self.h + "\0" + " ".join(CFLAGS)).encode()).hexdigest()


def sources(design: FilterDesign, params_name: str) -> EcbfSources:
    return EcbfSources(c=c_source(design, params_name), h=header_source(design, params_name))


def write_ecbf_package(
    params,
    out_dir: Path,
    gains: tuple[float, ...] | None = (0.8, 2.0),
    z0: float = 2.0,
    poles: tuple[float, ...] | None = None,
    margin_mps2: float = 0.0,
    braking_row: bool = False,
    n_reference: int = 200,
    seed: int = 0,
    braking_decel_mps2: float | None = None,
    design: FilterDesign | None = None,
) -> dict:
    """Write ecbf.c, ecbf.h, ecbf_test.c and README.md for a parameter set (or a VehicleSpec of a foreign
    FMU) into out_dir: the filter `design` (e.g. `EcbfFilter.design`, what the loop runs), or one made of
    the keywords. Everything is generated in memory first and each file written atomically.
    """
    if design is None:
        decel = braking_decel_mps2 or (params.brakes.max_deceleration_mps2 if hasattr(params, "brakes")
                                       else params.brake_max_deceleration_mps2)
        design = FilterDesign.of(params, gains=None if poles is not None else gains, poles=poles, z0=z0,
                                 margin_mps2=margin_mps2, braking_row=braking_row, braking_decel_mps2=decel)
    src = sources(design, params.name)
    inputs = reference_states(params, n_reference, seed)
    harness = harness_source(inputs, evaluate(design.closed_form, inputs), evaluate(design.qp, inputs))
    out_dir = Path(out_dir)
    files = {
        "ecbf.h": src.h, "ecbf.c": src.c, "ecbf_test.c": harness,
        "README.md": readme_source(design, params.name, n_reference),
    }
    write_all_atomic({out_dir / name: text for name, text in files.items()})  # the package whole, or not at all
    paths = {name: out_dir / name for name in files}
    return {
        "files": paths, "compile_command": HARNESS_COMMAND, "design": design.as_dict(),
        "design_digest": design.digest(), "source_sha256": src.sha256, "n_reference": n_reference,
    }


def run_harness(package_dir: Path, reps: int | None = None) -> subprocess.CompletedProcess:
    """Compile the harness with the documented command (in a temp dir) and run it."""
    gcc = _gcc()
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("ecbf.c", "ecbf.h", "ecbf_test.c"):
            shutil.copy(Path(package_dir) / name, tmp)
        cmd = [gcc, *CFLAGS, "ecbf.c", "ecbf_test.c", "-o", "ecbf_test", "-lm"]
        build = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True)
        if build.returncode != 0:
            raise SafetyError(f"{package_dir}: the harness does not compile:\n{build.stderr.strip()}")
        args = [str(Path(tmp) / "ecbf_test")] + ([str(reps)] if reps else [])
        return subprocess.run(args, cwd=tmp, capture_output=True, text=True)


# --- the shared library for the loop --------------------------------------------------------------


def _gcc() -> str:
    gcc = shutil.which("gcc") or shutil.which("cc")
    if gcc is None:
        raise SafetyError("no C compiler (gcc or cc on PATH) for the ECBF filter; use backend='casadi'")
    return gcc


def compiled_library(src: EcbfSources, build_dir: Path | None = None) -> Path:
    """libecbf.so for these sources, compiled once and cached under build_dir/<sha256[:16]>/."""
    d = Path(build_dir or BUILD_DIR) / src.sha256[:16]
    lib = d / "libecbf.so"
    if lib.exists():
        return lib
    d.mkdir(parents=True, exist_ok=True)
    write_text_atomic(d / "ecbf.h", src.h)
    write_text_atomic(d / "ecbf.c", src.c)
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".libecbf.", suffix=".so")
    os.close(fd)
    try:
        cmd = [_gcc(), *CFLAGS, "-fPIC", "-shared", str(d / "ecbf.c"), "-o", tmp, "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise SafetyError(f"{d / 'ecbf.c'}: gcc failed ({proc.returncode}):\n{proc.stderr.strip()}")
        os.replace(tmp, lib)  # atomic: concurrent builders of the same sources agree on the result
    finally:
        Path(tmp).unlink(missing_ok=True)
    return lib


_DOUBLE_P = ctypes.POINTER(ctypes.c_double)


class CLibrary:
    """The generated C through ctypes: one state (preallocated buffers, no numpy) or a batch.

    One instance is not thread-safe (it reuses its buffers); the C itself is re-entrant.
    """

    def __init__(self, path: Path, qp: bool = False) -> None:
        self.path = Path(path)
        self._lib = ctypes.CDLL(str(self.path))
        one = self._lib.ecbf_filter_qp if qp else self._lib.ecbf_filter
        batch = self._lib.ecbf_filter_qp_batch if qp else self._lib.ecbf_filter_batch
        one.restype = batch.restype = ctypes.c_int
        one.argtypes = None  # called only with the two buffers below; skipping argument checks saves 0.3 µs
        batch.argtypes = (ctypes.c_long, _DOUBLE_P, _DOUBLE_P)
        self._one, self._batch = one, batch
        self._in = (ctypes.c_double * N_IN)()
        self._out = (ctypes.c_double * N_OUT)()

    def __call__(self, values: tuple[float, ...]) -> list[float]:
        """One state: N_IN floats -> N_OUT floats."""
        self._in[:] = values
        self._one(self._in, self._out)
        return self._out[:]

    def batch(self, inputs: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(inputs, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != N_IN:
            raise ValueError(f"inputs must be n x {N_IN}, got {x.shape}")
        out = np.empty((x.shape[0], N_OUT))
        self._batch(x.shape[0], x.ctypes.data_as(_DOUBLE_P), out.ctypes.data_as(_DOUBLE_P))
        return out

