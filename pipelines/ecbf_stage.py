"""The ECBF stage of a run: the standalone C package, the back-to-back verification (generated C
against CasADi and against the paper's hand derivation, eq. 13-16) and the feasibility map."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ecoassist.io import write_json_atomic
from ecoassist.pipelines.assembly import PlantSetup, ecbf_margin, filter_options, make_filter, vehicle_of
from ecoassist.pipelines.config import ExperimentConfig

TOLERANCE = 1e-9  # relative to max(|T|, 1 N·m): the same arithmetic in C and CasADi, up to rounding


def hand_derivation(x: np.ndarray, spec, gains: tuple[float, float], z0: float, margin: float = 0.0) -> np.ndarray:
    """Eq. 13-16 by hand: a_l + F_r/m - T/(m r_w) >= -k1 (z - z0) - k2 (v_l - v_h) (+ margin), solved for T,
    then the minimal change of T_a within [T_min, T_max]; infeasible -> T_min. Columns of x:
    z, v_h, v_l, a_l, m, theta, T_a, T_min, T_max."""
    z, vh, vl, al, m, th, ta, tmin, tmax = x.T
    k1, k2 = gains
    fr = 0.5 * spec.air_density_kgpm3 * spec.frontal_area_m2 * spec.drag_coefficient * vh**2 + m * spec.gravity_mps2 * (
        spec.rolling_resistance * np.cos(th) + np.sin(th))
    t_ecbf = spec.wheel_radius_m * (m * (al + k1 * (z - z0) + k2 * (vl - vh) - margin) + fr)
    t = np.minimum(np.minimum(ta, t_ecbf), tmax)
    return np.where(t_ecbf < tmin, tmin, np.maximum(t, tmin))


def ecbf_artifacts(cfg: ExperimentConfig, setup: PlantSetup, out_dir: Path, n_states: int = 10_000) -> dict:
    from ecoassist.safety import back_to_back, feasibility_map, write_ecbf_package
    from ecoassist.safety.codegen import reference_states

    e = cfg.ecbf.model_copy(update={"enabled": True})
    spec = setup.spec
    margin = ecbf_margin(e, spec)
    filt = make_filter(e, spec, cfg.plant.step_s)
    package = write_ecbf_package(setup.params or spec, out_dir / "c", design=filt.design)  # what the loop runs
    b2b = back_to_back(spec, n_states, **filter_options(e, spec, cfg.plant.step_s))
    x = reference_states(spec, n_states, 1)
    # the hand derivation is the paper's single ECBF row: compare the generated C of that design
    single = make_filter(e.model_copy(update={"braking_row": False, "stopping_row": False}), spec, cfg.plant.step_s)
    c_torque = single.evaluate_inputs(x)[:, 0]
    hand = hand_derivation(x, spec, e.gains, e.z0_m, margin)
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
    d = filt.design
    feas = feasibility_map(spec, out_dir, gains=e.gains, z0=e.z0_m, margin=margin,
                           stopping=(d.lead_decel_mps2, d.delay_s) if d.stopping_row else None)
    print(f"  C package in {out_dir / 'c'}; feasibility map in {out_dir}")
    return filt.manifest() | {"package": {k: str(v) for k, v in package.get("files", {}).items()},
                              "feasibility": feas.get("summary", {})}


def codegen_ecbf(cfg: ExperimentConfig, out_dir: Path) -> int:
    """`ecoassist codegen-ecbf`: the C package of exactly the filter the config's loop runs (its ecbf
    section on its plant's nominal model), then its harness built and run when gcc is present."""
    import shutil

    from ecoassist.io import check_writable
    from ecoassist.safety import EcbfFilter, write_ecbf_package
    from ecoassist.safety.codegen import HARNESS_COMMAND, row_descriptions, run_harness

    spec, params = vehicle_of(cfg)
    design = EcbfFilter(spec, backend="casadi", **filter_options(cfg.ecbf, spec, cfg.plant.step_s)).design
    check_writable(out_dir, directory=True)
    info = write_ecbf_package(params or spec, out_dir, design=design)
    print(f"ECBF filter of config '{cfg.name}' for '{spec.name}' (design {info['design_digest'][:16]}), "
          f"{len(design.rows)} row(s):")
    for i, line in enumerate(row_descriptions(design)):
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
