"""The ECBF filter per call: generated C in its harness, from Python through ctypes, batched, the
CasADi reference, and a general-purpose Python QP stack (qpsolvers + OSQP) on the same QP."""

from __future__ import annotations

import re
import warnings

import numpy as np
import qpsolvers
import scipy.sparse as sp

from ecoassist.safety import EcbfFilter, write_ecbf_package
from ecoassist.safety.codegen import CLibrary, reference_states, run_harness
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.car_following import WorldState
from tests.benchmarks.conftest import best_of, table

N_BATCH = 10_000
N_OSQP = 300


def _osqp(x: np.ndarray, spec: VehicleSpec) -> np.ndarray:
    """The same QP in the scaled torque τ = T / (m r_w): min ½(τ − τ_a)² s.t. τ ≤ τ_ecbf, τ_min ≤ τ ≤ τ_max."""
    out = np.empty(len(x))
    P, G = sp.csc_matrix([[1.0]]), sp.csc_matrix([[1.0]])
    for i, (z, vh, vl, al, m, th, ta, tmin, tmax) in enumerate(x):
        s = m * spec.wheel_radius_m
        tau_ecbf = al + spec.resistance(vh, m, th) / m + 0.8 * (z - 2.0) + 2.0 * (vl - vh)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # OSQP warns on the infeasible ones
            tau = qpsolvers.solve_qp(P, np.array([-ta / s]), G, np.array([tau_ecbf]), lb=np.array([tmin / s]),
                                     ub=np.array([tmax / s]), solver="osqp", eps_abs=1e-10, eps_rel=1e-10,
                                     polish=False, verbose=False)
        out[i] = tmin if tau is None else tau[0] * s  # no solution: the filter's rule, brake at T_min
    return out


def test_bench_ecbf(paper_params, tmp_path):
    spec = VehicleSpec.from_parameters(paper_params)
    filt = EcbfFilter(spec)
    ref = EcbfFilter(spec, backend="casadi")
    qp_lib = CLibrary(filt.library_path, qp=True)
    x = reference_states(spec, N_BATCH, seed=1)

    # generated C in its standalone harness (gcc -O2, the documented command)
    write_ecbf_package(paper_params, tmp_path)
    proc = run_harness(tmp_path, reps=2000)
    assert proc.returncode == 0, proc.stdout
    harness = dict(re.findall(r"^(closed form|qrqp):.*?([\d.]+) ns/call$", proc.stdout, re.M))
    c_closed_ns, c_qp_ns = float(harness["closed form"]), float(harness["qrqp"])

    # from Python: one state per call, cycling through 200 states (free, active and infeasible steps)
    rows = [tuple(float(v) for v in r) for r in x[:200]]
    states = [WorldState(gap=r[0], speed=r[1], lead_speed=r[2], lead_accel_est=r[3], mass=r[4], grade=r[5])
              for r in rows]
    calls = [(st, r[6], r[7], r[8]) for st, r in zip(states, rows, strict=True)]

    def per_call(fn, items, repeat=100):
        return best_of(lambda: [fn(i) for _ in range(repeat) for i in items], 3) / (repeat * len(items)) * 1e9

    project_ns = per_call(lambda a: filt.project(*a), calls)
    ctypes_ns = per_call(filt._eval, rows)
    ctypes_qp_ns = per_call(qp_lib, rows)
    casadi_ns = per_call(ref._eval, rows, 10)

    # batched over 10,000 states
    batch_ns = best_of(lambda: filt.evaluate_inputs(x), 5) / N_BATCH * 1e9
    batch_qp_ns = best_of(lambda: qp_lib.batch(x), 3) / N_BATCH * 1e9
    casadi_batch_ns = best_of(lambda: ref.evaluate_inputs(x), 3) / N_BATCH * 1e9

    # the same QP through qpsolvers + OSQP: same answer, and how long
    sub = x[:N_OSQP]
    ours = filt.evaluate_inputs(sub)[:, 0]
    theirs = _osqp(sub, spec)
    err = float(np.max(np.abs(theirs - ours) / np.maximum(np.abs(ours), 1.0)))
    osqp_ns = best_of(lambda: _osqp(sub[:100], spec), 3) / 100 * 1e9
    np.testing.assert_array_equal(filt.evaluate_inputs(x), ref.evaluate_inputs(x))

    table("ECBF filter, per call (paper truck; 10,000 random states for batches)", [
        ("C closed form, harness (target <= 100 ns)", f"{c_closed_ns:9.1f} ns"),
        ("C qrqp, harness (target <= 2 us)", f"{c_qp_ns:9.1f} ns"),
        ("ctypes: EcbfFilter.project (target <= 5 us)", f"{project_ns:9.1f} ns"),
        ("ctypes: closed form call only", f"{ctypes_ns:9.1f} ns"),
        ("ctypes: qrqp call only", f"{ctypes_qp_ns:9.1f} ns"),
        ("batched C closed form, per state", f"{batch_ns:9.1f} ns"),
        ("batched C qrqp, per state", f"{batch_qp_ns:9.1f} ns"),
        ("CasADi Function (Python), per call", f"{casadi_ns:9.1f} ns"),
        ("CasADi Function map, per state", f"{casadi_batch_ns:9.1f} ns"),
        ("qpsolvers + OSQP, per call", f"{osqp_ns:9.1f} ns"),
        ("OSQP vs ours: max rel torque difference", f"{err:9.2e} (over {N_OSQP} states)"),
        ("speed ratio OSQP / C closed form (harness)", f"{osqp_ns / c_closed_ns:9.0f} x"),
        ("speed ratio OSQP / C qrqp (harness)", f"{osqp_ns / c_qp_ns:9.0f} x"),
        ("speed ratio OSQP / EcbfFilter.project", f"{osqp_ns / project_ns:9.0f} x"),
    ])
    assert err <= 1e-6
    # loose ceilings (10x the targets) so that a noisy machine does not fail the run; the figures are the result
    assert c_closed_ns < 1000 and c_qp_ns < 20_000 and project_ns < 50_000
