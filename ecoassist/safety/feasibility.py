"""Where the ECBF can be met with the brakes: the share of states over the operating envelope in which
no torque in [T_min, T_max] satisfies the filter's rows (the filter then brakes at T_min and flags the
step). The map evaluates the filter of the design it is given, every row of it.

Each row bounds the torque from above, so a state is infeasible exactly when even T_min falls short of
some row: for the gap row a_l + F_r/m − T/(m r_w) ≥ −k1 h − k2 ḣ + margin, when the relative
deceleration it demands exceeds the brakes plus the driving resistance.
States: gap z, closing speed c = v_h − v_l, own speed v_h (v_l = v_h − c within the speed range), mass,
grade, and the lead's acceleration a_l. Each map cell is one (z, c); its value is the infeasible share
over the speeds v_h for which the state exists.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ecoassist.io import write_bytes_atomic, write_json_atomic, write_text_atomic
from ecoassist.safety.design import PAPER_ECBF, EcbfDesign
from ecoassist.safety.filter import EcbfFilter


@dataclass(frozen=True)
class Envelope:
    gap_m: tuple[float, float] = (0.0, 350.0)
    closing_mps: tuple[float, float] = (-10.0, 25.0)
    speed_mps: tuple[float, float] = (0.0, 25.0)
    masses_kg: tuple[float, ...] | None = None  # None: the vehicle's lightest, nominal and heaviest
    grades_rad: tuple[float, ...] = (-0.05, 0.0, 0.05)
    lead_accels_mps2: tuple[float, ...] = (0.0, -3.0)
    # 2 m x 0.25 m/s cells: fine enough that the grade's effect on the edge is not lost to aliasing
    n_gap: int = 176
    n_closing: int = 141
    n_speed: int = 26
    report_closing_mps: tuple[float, ...] = (5.0, 10.0, 15.0, 20.0, 25.0)


def infeasible_share(filt: EcbfFilter, env: Envelope, mass: float, grade: float, lead_accel: float,
                     brake_limit_nm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(share[n_closing, n_gap], infeasible count, valid count) for one mass, grade and a_l.

    a_l is put into the row as given (the radar mode's meaning), whatever the filter's lead mode. A filter
    whose model has the actuator's lag is asked with the actuator delivering the torque that holds the
    speed (cruising into the situation).
    """
    z = np.linspace(*env.gap_m, env.n_gap)
    c = np.linspace(*env.closing_mps, env.n_closing)
    v = np.linspace(*env.speed_mps, env.n_speed)
    cc, zz, vv = np.meshgrid(c, z, v, indexing="ij")
    vl = vv - cc
    valid = (vl >= env.speed_mps[0]) & (vl <= env.speed_mps[1])
    n = int(valid.sum())
    inputs = np.column_stack([
        zz[valid], vv[valid], vl[valid], np.full(n, lead_accel), np.full(n, mass), np.full(n, grade),
        np.full(n, -brake_limit_nm), np.full(n, -brake_limit_nm), np.full(n, np.inf),
    ])
    if filt.equations.lagged:
        k = filt.equations.vehicle_dict
        road = 0.5 * k["air_density"] * k["frontal_area"] * k["drag_coefficient"] * inputs[:, 1] ** 2 + mass * k[
            "gravity"] * (k["rolling_resistance"] * np.cos(grade) + np.sin(grade))
        inputs = np.column_stack([inputs, k["wheel_radius"] * road])
    infeasible = np.zeros(valid.shape)
    infeasible[valid] = filt.evaluate_inputs(inputs)[:, 3]
    count = infeasible.sum(axis=2)
    total = valid.sum(axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(total > 0, count / total, np.nan)
    return share, count, total


def _min_feasible_gap(z: np.ndarray, c: np.ndarray, count: np.ndarray, closing: float) -> float | None:
    """The smallest grid gap from which every larger gap is feasible at this closing speed (None: none)."""
    i = int(np.argmin(np.abs(c - closing)))
    bad = np.flatnonzero(count[i] > 0)
    if bad.size == 0:
        return float(z[0])
    return float(z[bad[-1] + 1]) if bad[-1] + 1 < z.size else None


STOPPING_EDGE_LEAD_SPEEDS = (10.0, 20.0)  # m/s: the lead speeds whose stopping-row edge each panel draws


def stopping_edge_gap(spec, design: EcbfDesign, closing: np.ndarray, lead_speed: float, grade: float) -> np.ndarray:
    """The gap where the design's stopping row's barrier is zero (derivation.stopping_barrier), for a lead
    speed: z = z0 + τ v_h + v_h² / (2 a_b) − v_l² / (2 a_L), v_h = v_l + closing; NaN where v_h < 0."""
    s, z0 = design.stopping, design.z0_m
    a_b = spec.brake_max_deceleration_mps2 + spec.gravity_mps2 * (
        spec.rolling_resistance * np.cos(grade) + np.sin(grade)) - design.margin_mps2
    a_lead = max(s.lead_decel_mps2, a_b)
    v_h = lead_speed + closing
    z = z0 + s.delay_s * v_h + v_h**2 / (2 * a_b) - lead_speed**2 / (2 * a_lead)
    return np.where(v_h >= 0, np.maximum(z, z0), np.nan)


def _figure_png(env: Envelope, shares: dict, lead_accel: float, pole: float, design: EcbfDesign, brake: float,
                spec) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    z = np.linspace(*env.gap_m, env.n_gap)
    c = np.linspace(*env.closing_mps, env.n_closing)
    rows, cols = len(env.grades_rad), len(env.masses_kg)
    # zoom on the gaps where anything is infeasible (beyond: all feasible)
    worst = max(z[np.flatnonzero(np.nan_to_num(s).max(axis=0) > 0)].max(initial=0.0) for s in shares.values())
    z_max = float(min(env.gap_m[1], max(20.0, 10.0 * np.ceil(1.5 * worst / 10.0))))
    z0 = design.z0_m
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.9 * rows), sharex=True, sharey=True, squeeze=False)
    im = None
    for i, grade in enumerate(env.grades_rad):
        for j, mass in enumerate(env.masses_kg):
            ax = axes[i, j]
            im = ax.pcolormesh(z, c, shares[(mass, grade)], vmin=0.0, vmax=1.0, cmap="Reds", shading="nearest")
            zz = np.linspace(z0, env.gap_m[1], 200)
            ax.plot(zz, np.minimum(pole * (zz - z0), env.closing_mps[1]), "k--", lw=1.0,
                    label=r"guarantee edge $\dot h + p_1 h = 0$")
            ax.plot(zz, np.sqrt(2.0 * brake * (zz - z0)).clip(max=env.closing_mps[1]), "b-", lw=1.0,
                    label=f"braking distance at {brake:g} m/s²")
            if design.stopping is not None:  # the stopping row admits the states right of its edge
                for v_l, style in zip(STOPPING_EDGE_LEAD_SPEEDS, ("g-.", "g:"), strict=True):
                    ax.plot(stopping_edge_gap(spec, design, c, v_l, grade), c, style, lw=1.2,
                            label=f"stopping row edge, lead at {v_l:g} m/s")
            ax.set_xlim(env.gap_m[0], z_max)
            ax.set_title(f"m = {mass / 1000:g} t, grade = {grade * 100:g} %", fontsize=9)
            if i == rows - 1:
                ax.set_xlabel("gap z [m]")
            if j == 0:
                ax.set_ylabel("closing speed v_h − v_l [m/s]")
    axes[0, 0].legend(fontsize=7, loc="lower right")
    fig.colorbar(im, ax=axes, shrink=0.8, label="infeasible share over v_h")
    fig.suptitle(f"ECBF rows infeasible within the braking limit, lead acceleration {lead_accel:g} m/s² "
                 f"(all feasible beyond {z_max:g} m)")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def feasibility_map(
    spec,
    out_dir: Path,
    design: EcbfDesign = PAPER_ECBF,
    envelope: Envelope | None = None,
    backend: str = "c",
    figures: bool = True,
) -> dict:
    """The infeasible share of the filter of `design` (all its rows) over the envelope, written to out_dir
    (atomically):

    - feasibility.csv: one row per (mass, grade, a_l, gap, closing speed) cell;
    - feasibility.json: the flat summary (for the report's key/value table);
    - feasibility_detail.json: the same per mass and grade, with the smallest feasible gap per closing speed;
    - feasibility.png (the first lead acceleration, a level lead by default), feasibility_al<a_l>.png (the others).

    Returns {"paths", "summary", "detail"}. "In the guaranteed set" means h ≥ 0 and ḣ + p₁h ≥ 0 (the gap
    row's). With a stopping row, the figures draw its edge.
    """
    env = envelope or Envelope()
    if env.masses_kg is None:
        env = replace(env, masses_kg=(spec.mass_min_kg, spec.mass_kg, spec.mass_max_kg))
    filt = EcbfFilter(spec, design, backend)
    z0, b, s = design.z0_m, design.braking, design.stopping
    out_dir = Path(out_dir)
    pole = filt.fastest_pole
    brake = spec.brake_max_deceleration_mps2
    z = np.linspace(*env.gap_m, env.n_gap)
    c = np.linspace(*env.closing_mps, env.n_closing)
    cc, zz = np.meshgrid(c, z, indexing="ij")
    guaranteed = (zz - z0 >= 0) & (-cc + pole * (zz - z0) >= 0)
    mid_mass = env.masses_kg[len(env.masses_kg) // 2]
    flat_grade = min(env.grades_rad, key=abs)

    rows: list[tuple] = []
    summary: dict = {
        "gains K_alpha": ", ".join(f"{k:g}" for k in filt.gap_row.gains), "z0_m": z0,
        "margin_mps2": design.margin_mps2, "fastest_pole_per_s": round(pole, 6), "brake_decel_mps2": brake,
        **({"braking row": f"braking distance at {b.decel_mps2:g} m/s²"} if b is not None else {}),
        **({"stopping row": f"safe against lead braking up to {s.lead_decel_mps2:g} m/s², "
                                      f"delay {filt.equations.stopping_delay_s:g} s"}
           if s is not None else {}),
        "envelope": (f"gap {env.gap_m[0]:g}-{env.gap_m[1]:g} m, closing {env.closing_mps[0]:g}-{env.closing_mps[1]:g}"
                     f" m/s, speed {env.speed_mps[0]:g}-{env.speed_mps[1]:g} m/s, mass "
                     f"{', '.join(f'{m / 1000:g}' for m in env.masses_kg)} t, grade "
                     f"{', '.join(f'{g * 100:g}' for g in env.grades_rad)} %"),
    }
    detail: dict = {"summary": summary, "by_lead_accel": {}, "envelope": {k: getattr(env, k) for k in
                                                                            env.__dataclass_fields__}}
    paths: dict[str, Path] = {}
    for n, a_l in enumerate(env.lead_accels_mps2):
        shares, tot_inf, tot_all, g_inf, g_all = {}, 0.0, 0, 0.0, 0
        per_panel = {}
        for mass in env.masses_kg:
            for grade in env.grades_rad:
                share, count, total = infeasible_share(filt, env, mass, grade, a_l, spec.brake_limit_nm(mass))
                shares[(mass, grade)] = share
                tot_inf += count.sum()
                tot_all += int(total.sum())
                g_inf += count[guaranteed].sum()
                g_all += int(total[guaranteed].sum())
                per_panel[f"m={mass:g},grade={grade:g}"] = {
                    "infeasible_share": float(count.sum() / max(total.sum(), 1)),
                    "min_feasible_gap_m": {f"{cr:g}": _min_feasible_gap(z, c, count, cr)
                                           for cr in env.report_closing_mps},
                }
                for i in range(env.n_closing):
                    for j in range(env.n_gap):
                        if total[i, j]:
                            rows.append((mass, grade, a_l, z[j], c[i], int(total[i, j]), int(count[i, j]),
                                         float(share[i, j])))
        tag = f"a_l = {a_l:g} m/s²"
        summary[f"infeasible share ({tag})"] = round(float(tot_inf / max(tot_all, 1)), 6)
        summary[f"infeasible share in the guaranteed set ({tag})"] = round(float(g_inf / max(g_all, 1)), 6)
        gaps = per_panel[f"m={mid_mass:g},grade={flat_grade:g}"]["min_feasible_gap_m"]
        summary[f"smallest feasible gap m ({tag}, {mid_mass / 1000:g} t, grade {flat_grade * 100:g} %)"] = (
            ", ".join(f"{g if g is not None else '-'} at {cr} m/s" for cr, g in gaps.items()))
        detail["by_lead_accel"][f"{a_l:g}"] = {
            "infeasible_share": float(tot_inf / max(tot_all, 1)),
            "infeasible_share_in_guaranteed_set": float(g_inf / max(g_all, 1)),
            "states": tot_all,
            "by_mass_grade": per_panel,
        }
        if figures:
            name = "feasibility.png" if n == 0 else f"feasibility_al{a_l:g}.png"
            png = _figure_png(env, shares, a_l, pole, design, brake, spec)
            paths[name] = write_bytes_atomic(out_dir / name, png)
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(("mass_kg", "grade_rad", "lead_accel_mps2", "gap_m", "closing_speed_mps", "n_states", "n_infeasible",
                "infeasible_share"))
    w.writerows(rows)
    paths["feasibility.csv"] = write_text_atomic(out_dir / "feasibility.csv", buf.getvalue())
    paths["feasibility_detail.json"] = write_json_atomic(out_dir / "feasibility_detail.json", detail)
    paths["feasibility.json"] = write_json_atomic(out_dir / "feasibility.json", summary)
    return {"paths": paths, "summary": summary, "detail": detail}
