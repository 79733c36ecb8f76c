"""The standalone C package of one filter: ecbf.c, ecbf.h, the harness ecbf_test.c with its reference
vectors, and README.md, written together into one folder."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ecoassist.io import write_all_atomic
from ecoassist.models.truck import brake_limit_nm
from ecoassist.safety.codegen.build import HARNESS_COMMAND
from ecoassist.safety.codegen.templates import harness_source, readme_source, row_descriptions, sources
from ecoassist.safety.design import PAPER_ECBF, EcbfDesign
from ecoassist.safety.qp import FilterEquations, braking_limit_mps2, evaluate


def reference_states(spec_or_params, n: int, seed: int = 0, lagged: bool = False) -> np.ndarray:
    """n random filter inputs (N_IN columns, one more `lagged`: the delivered torque) over the envelope, a mix
    of free, active and infeasible steps."""
    p = spec_or_params
    decel = braking_limit_mps2(p)
    v = p.vehicle if hasattr(p, "brakes") else p  # TruckParameters or VehicleSpec
    m_lo, m_hi, r_w = v.mass_min_kg, v.mass_max_kg, v.wheel_radius_m
    rng = np.random.default_rng(seed)
    v_h = rng.uniform(0.0, 25.0, n)
    mass = rng.uniform(m_lo, m_hi, n)
    t_min = -brake_limit_nm(mass, decel, r_w)
    t_max = rng.uniform(2e3, 6e4, n)
    x = np.column_stack([
        rng.uniform(0.0, 120.0, n), v_h, np.clip(v_h + rng.uniform(-15.0, 8.0, n), 0.0, None),
        rng.uniform(-5.0, 2.0, n), mass, rng.uniform(-0.08, 0.08, n),
        rng.uniform(1.1 * t_min, 1.1 * t_max), t_min, t_max,
    ])
    if not lagged:  # (drawn after the others: a lag-free filter's reference vectors stay as they were)
        return x
    return np.column_stack([x, rng.uniform(t_min, t_max)])


def write_ecbf_package(params, out_dir: Path, design: EcbfDesign = PAPER_ECBF, n_reference: int = 200,
                       seed: int = 0) -> dict:
    """Write ecbf.c, ecbf.h, ecbf_test.c and README.md of `design` on a parameter set (or a VehicleSpec of
    a foreign FMU) into out_dir. Everything is generated in memory first and each file written atomically."""
    eq = FilterEquations.of(params, design)
    src = sources(eq, params.name)
    inputs = reference_states(params, n_reference, seed, eq.lagged)
    harness = harness_source(inputs, evaluate(eq.closed_form, inputs), evaluate(eq.qp, inputs))
    out_dir = Path(out_dir)
    files = {
        "ecbf.h": src.h, "ecbf.c": src.c, "ecbf_test.c": harness,
        "README.md": readme_source(eq, params.name, n_reference),
    }
    write_all_atomic({out_dir / name: text for name, text in files.items()})  # the package whole, or not at all
    paths = {name: out_dir / name for name in files}
    return {
        "files": paths, "compile_command": HARNESS_COMMAND, "design": eq.as_dict(), "design_digest": eq.digest(),
        "rows": row_descriptions(eq), "source_sha256": src.sha256, "n_reference": n_reference,
    }
