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


def hand_derivation(x: np.ndarray, spec, design: EcbfDesign, torque_lag_s: float = 0.0) -> np.ndarray:
    """Eq. 13-16 by hand for the design's gap row: a_l + F_r/m - T/(m r_w) >= -k1 (z - z0) - k2 (v_l - v_h)
    (+ margin), solved for T, then the minimal change of T_a within [T_min, T_max]; infeasible -> T_min.
    Columns of x: z, v_h, v_l, a_l, m, theta, T_a, T_min, T_max (and T_d with a lag).

    With a lag tau (the delivered torque T_d a state, dT_d/dt = (T - T_d)/tau, a_l held):
    a_h = T_d/(m r_w) - F_r/m, h^(2) = a_l - a_h, h^(3) = (rho A c_d v_h / m) a_h - (T - T_d)/(tau m r_w),
    and the row h^(3) >= -k1 h - k2 h^(1) - k3 h^(2) + margin, K_alpha placing the paper's poles and -1/tau."""
    z, vh, vl, al, m, th, ta, tmin, tmax = x.T[:9]
    z0, margin, r_w = design.z0_m, design.margin_mps2, spec.wheel_radius_m
    rho_cda = spec.air_density_kgpm3 * spec.frontal_area_m2 * spec.drag_coefficient
    fr = 0.5 * rho_cda * vh**2 + m * spec.gravity_mps2 * (spec.rolling_resistance * np.cos(th) + np.sin(th))
    if torque_lag_s == 0:
        k1, k2 = design.gains
        t_ecbf = r_w * (m * (al + k1 * (z - z0) + k2 * (vl - vh) - margin) + fr)
    else:
        p1, p2 = -np.roots([1.0, design.gains[1], design.gains[0]]).real  # the paper's pole magnitudes
        p3 = 1.0 / torque_lag_s
        k1, k2, k3 = p1 * p2 * p3, p1 * p2 + p1 * p3 + p2 * p3, p1 + p2 + p3  # (s + p1)(s + p2)(s + p3)
        td = x[:, 9]
        a_h = td / (m * r_w) - fr / m
        t_ecbf = td + torque_lag_s * m * r_w * (rho_cda * vh / m * a_h + k1 * (z - z0) + k2 * (vl - vh)
                                                 + k3 * (al - a_h) - margin)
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
    x = reference_states(spec, n_states, 1, filt.equations.lagged)
    # the hand derivation is the paper's single ECBF row: compare the generated C of that design
    c_torque = EcbfFilter(spec, design.gap_row_only()).evaluate_inputs(x)[:, 0]
    hand = hand_derivation(x, spec, design, filt.equations.torque_lag_s)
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
