"""The ECBF stage of a run: the standalone C package, the back-to-back verification (generated C
against CasADi and against the paper's hand derivation, eq. 13-16) and the feasibility map."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ecoassist.io import write_json_atomic
from ecoassist.pipelines.assembly import PlantSetup, vehicle_of
from ecoassist.pipelines.config import ExperimentConfig
from ecoassist.safety.design import EcbfDesign

TOLERANCE = 1e-9  # relative to max(|T|, 1 N·m): the same arithmetic in C and CasADi, up to rounding


def hand_derivation(x: np.ndarray, spec, design: EcbfDesign) -> np.ndarray:
    """Eq. 13-16 by hand for the design's gap row: a_l + F_r/m - T/(m r_w) >= -k1 (z - z0) - k2 (v_l - v_h)
    (+ margin), solved for T, then the minimal change of T_a within [T_min, T_max]; infeasible -> T_min.
    Columns of x: z, v_h, v_l, a_l, m, theta, T_a, T_min, T_max."""
    z, vh, vl, al, m, th, ta, tmin, tmax = x.T
    (k1, k2), z0, margin = design.gains, design.z0_m, design.margin_mps2
    fr = 0.5 * spec.air_density_kgpm3 * spec.frontal_area_m2 * spec.drag_coefficient * vh**2 + m * spec.gravity_mps2 * (
        spec.rolling_resistance * np.cos(th) + np.sin(th))
    t_ecbf = spec.wheel_radius_m * (m * (al + k1 * (z - z0) + k2 * (vl - vh) - margin) + fr)
    t = np.minimum(np.minimum(ta, t_ecbf), tmax)
    return np.where(t_ecbf < tmin, tmin, np.maximum(t, tmin))


def ecbf_artifacts(cfg: ExperimentConfig, setup: PlantSetup, out_dir: Path, n_states: int = 10_000) -> dict:
    from ecoassist.safety import EcbfFilter, back_to_back, feasibility_map, write_ecbf_package
    from ecoassist.safety.codegen import reference_states

    spec = setup.spec
    design = cfg.ecbf.design(spec, cfg.plant.step_s)  # what the loop runs, even where the config disables it
    filt = EcbfFilter(spec, design)
    package = write_ecbf_package(setup.params or spec, out_dir / "c", design)
    b2b = back_to_back(spec, n_states, design=design)
    x = reference_states(spec, n_states, 1)
    # the hand derivation is the paper's single ECBF row: compare the generated C of that design
    c_torque = EcbfFilter(spec, design.gap_row_only()).evaluate_inputs(x)[:, 0]
    hand = hand_derivation(x, spec, design)
    err_hand = float(np.max(np.abs(c_torque - hand) / np.maximum(np.abs(hand), 1.0)))
    summary = {
        "n_states": n_states,
        "max_rel_err_c_vs_casadi": b2b["max_rel_error_c_vs_casadi"],
        "max_rel_err_c_vs_hand": err_hand,
        "max_rel_err_qrqp_vs_closed_form": b2b.get("max_rel_error_qrqp_vs_closed_form"),
        "tolerance": TOLERANCE,
        "qrqp_tolerance": 1e-6,
        "infeasible_flags_equal": b2b["infeasible_flags_equal"],
        "share_intervened": b2b["share_intervened"],
        "share_infeasible": b2b["share_infeasible"],
        "ecbf_code_sha256": filt.code_sha256,
    }
    summary["passed"] = bool(
        summary["max_rel_err_c_vs_casadi"] <= TOLERANCE and err_hand <= TOLERANCE and summary["infeasible_flags_equal"]
    )
    write_json_atomic(out_dir / "backtoback.json", summary)
    print(f"  C vs CasADi {summary['max_rel_err_c_vs_casadi']:.2e}, C vs hand eq. 13-16 {err_hand:.2e} "
          f"on {n_states} states (tolerance {TOLERANCE:g}): {'PASS' if summary['passed'] else 'FAIL'}")
    feas = feasibility_map(spec, out_dir, design)
    print(f"  C package in {out_dir / 'c'}; feasibility map in {out_dir}")
    return filt.manifest() | {"package": {k: str(v) for k, v in package.get("files", {}).items()},
                              "feasibility": feas.get("summary", {})}


def codegen_ecbf(cfg: ExperimentConfig, out_dir: Path) -> int:
    """`ecoassist codegen-ecbf`: the C package of exactly the filter the config's loop runs (its ecbf
    section on its plant's nominal model), then its harness built and run when gcc is present."""
    import shutil

    from ecoassist.io import check_writable
    from ecoassist.safety import write_ecbf_package
    from ecoassist.safety.codegen import HARNESS_COMMAND, run_harness

    spec, params = vehicle_of(cfg)
    check_writable(out_dir, directory=True)
    info = write_ecbf_package(params or spec, out_dir, cfg.ecbf.design(spec, cfg.plant.step_s))
    print(f"ECBF filter of config '{cfg.name}' for '{spec.name}' (design {info['design_digest'][:16]}), "
          f"{len(info['rows'])} row(s):")
    for i, line in enumerate(info["rows"]):
        print(f"  ({i + 1}) {line}")
    for path in info["files"].values():
        print(f"  wrote {path}")
    print(f"  check: cd {out_dir} && {HARNESS_COMMAND} && ./ecbf_test")
    if shutil.which("gcc") is None:
        print("  (gcc not found: harness not run)")
        return 0
    proc = run_harness(out_dir)
    print("  harness: " + proc.stdout.strip().replace("\n", "\n           "))
    return 0 if proc.returncode == 0 else 1
