"""The generated C (through ctypes) against the CasADi evaluation and against eq. 13-16 written by hand.

Tolerance: 1e-9 relative to max(|reference|, 1). C and CasADi evaluate the same expression graph in
double precision and agree bitwise here; the hand formula orders the operations differently, so it
agrees to rounding of its largest term (m r_w k1 h ~ 1e6 N·m, i.e. ~1e-10 N·m), which the floor of
1 N·m covers where the torque itself is near zero.
"""

from __future__ import annotations

import math
import struct
import subprocess

import numpy as np
import pytest

from ecoassist.safety import BrakingRow, EcbfDesign, EcbfFilter, StoppingRow, write_ecbf_package
from ecoassist.safety.codegen import HARNESS_COMMAND, CLibrary, reference_states, run_harness
from ecoassist.world.car_following import WorldState

N_STATES = 20_000
REL_TOL = 1e-9


def _rel(a: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return np.abs(a - ref) / np.maximum(np.abs(ref), 1.0)


def _resistance(spec, v, m, th):
    """F_r of eq. 9, by hand."""
    aero = 0.5 * spec.air_density_kgpm3 * spec.frontal_area_m2 * spec.drag_coefficient * v**2
    return aero + m * spec.gravity_mps2 * (spec.rolling_resistance * np.cos(th) + np.sin(th))


def hand_filter(x: np.ndarray, spec, k1=0.8, k2=2.0, z0=2.0, margin=0.0) -> tuple[np.ndarray, ...]:
    """Eq. 13-16 by hand: T <= m r_w (a_l + F_r/m + k1 (z - z0) + k2 (v_l - v_h) - margin), then the bounds."""
    z, vh, vl, al, m, th, ta, tmin, tmax = x.T
    f_r = _resistance(spec, vh, m, th)
    bound = -k1 * (z - z0) - k2 * (vl - vh) + margin
    t_ecbf = m * spec.wheel_radius_m * (al + f_r / m - bound)
    infeasible = t_ecbf < tmin
    torque = np.where(infeasible, tmin, np.clip(ta, tmin, np.minimum(tmax, t_ecbf)))
    return torque, z - z0, bound, infeasible


def with_braking_row(spec, on: bool) -> EcbfDesign:
    """The paper's design, with the braking-distance row at the vehicle's braking limit when `on`."""
    return EcbfDesign(braking=BrakingRow(spec.brake_max_deceleration_mps2) if on else None)


@pytest.fixture(scope="module")
def states(spec) -> np.ndarray:
    return reference_states(spec, N_STATES, seed=11)


def test_states_cover_free_active_and_infeasible_steps(ecbf_c, states):
    out = ecbf_c.evaluate_inputs(states)
    active = (np.abs(out[:, 0] - states[:, 6]) > 1e-6) & (out[:, 3] == 0)
    assert active.mean() > 0.1 and out[:, 3].mean() > 0.02 and (out[:, 0] == states[:, 6]).mean() > 0.2


@pytest.mark.parametrize("braking_row", [False, True], ids=["closed_form", "qrqp_two_rows"])
def test_c_matches_casadi(spec, states, braking_row):
    c = EcbfFilter(spec, with_braking_row(spec, braking_row)).evaluate_inputs(states)
    ref = EcbfFilter(spec, with_braking_row(spec, braking_row), backend="casadi").evaluate_inputs(states)
    assert _rel(c, ref).max() <= REL_TOL
    np.testing.assert_array_equal(c[:, 3], ref[:, 3])


def test_closed_form_and_qrqp_agree_and_match_the_hand_derivation(spec, ecbf_c, states):
    closed = ecbf_c.evaluate_inputs(states)
    qp = CLibrary(ecbf_c.library_path, qp=True).batch(states)  # the same library's qrqp entry
    assert _rel(qp, closed).max() <= REL_TOL
    torque, h, bound, infeasible = hand_filter(states, spec)
    assert _rel(closed[:, 0], torque).max() <= REL_TOL
    assert _rel(closed[:, 1], h).max() <= REL_TOL
    assert _rel(closed[:, 2], bound).max() <= REL_TOL
    np.testing.assert_array_equal(closed[:, 3] > 0.5, infeasible)


def test_the_braking_row_only_ever_lowers_the_torque(spec, ecbf_c, states):
    base = ecbf_c.evaluate_inputs(states)
    two = EcbfFilter(spec, EcbfDesign(braking=BrakingRow(3.0))).evaluate_inputs(states)
    feasible = two[:, 3] == 0
    assert np.all(two[feasible, 0] <= base[feasible, 0] + 1e-9 * np.maximum(np.abs(base[feasible, 0]), 1))
    assert np.any(two[feasible, 0] < base[feasible, 0] - 1.0)


def test_margin_and_worst_case_lead(spec, states):
    out = EcbfFilter(spec, EcbfDesign(margin_mps2=0.5)).evaluate_inputs(states)
    torque, _, bound, _ = hand_filter(states, spec, margin=0.5)
    assert _rel(out[:, 0], torque).max() <= REL_TOL and _rel(out[:, 2], bound).max() <= REL_TOL
    wc = EcbfFilter(spec, EcbfDesign(lead_accel="worst_case", worst_case_lead_decel_mps2=3.0))
    s = WorldState(speed=12.0, lead_speed=8.0, gap=25.0, mass=8000.0, grade=0.01, lead_accel_est=0.7)
    x = np.array([[25.0, 12.0, 8.0, -3.0, 8000.0, 0.01, 3e4, -2e4, 4e4]])
    assert wc.project(s, 3e4, -2e4, 4e4).torque_nm == pytest.approx(hand_filter(x, spec)[0][0], rel=1e-12)
    s.lead_speed = 0.0  # a stopped lead cannot brake
    x[0, 2], x[0, 3] = 0.0, 0.0
    assert wc.project(s, 3e4, -2e4, 4e4).torque_nm == pytest.approx(hand_filter(x, spec)[0][0], rel=1e-12)


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def satisfies_all(x: np.ndarray, spec, braking_row: bool, margin: float = 1e-6) -> np.ndarray:
    """T_a meets the ECBF row (and the braking-distance row, gain 1, at the brake limit) strictly, by hand."""
    z, vh, vl, al, m, th, ta, tmin, tmax = x.T
    f_r = _resistance(spec, vh, m, th)
    a_h = ta / (m * spec.wheel_radius_m) - f_r / m
    ok = (al - a_h >= -0.8 * (z - 2.0) - 2.0 * (vl - vh) + margin) & (ta > tmin) & (ta < tmax)
    if braking_row:
        c, a_b = np.maximum(vh - vl, 0.0), spec.brake_max_deceleration_mps2
        hb = z - 2.0 - c**2 / (2 * a_b)
        ok &= -(vh - vl) - c / a_b * (a_h - al) + hb >= margin
    return ok


@pytest.mark.parametrize("backend,braking_row", [("c", False), ("c", True), ("casadi", False), ("casadi", True)])
def test_a_safe_torque_passes_bitwise(spec, states, backend, braking_row):
    f = EcbfFilter(spec, with_braking_row(spec, braking_row), backend=backend)
    x = states[:2000]
    inside = satisfies_all(x, spec, braking_row)
    assert inside.sum() > 200
    out = f.evaluate_inputs(x)
    assert np.all(out[inside, 0] == x[inside, 6]) and not out[inside, 3].any()
    for row in x[inside][:200]:
        s = WorldState(gap=row[0], speed=row[1], lead_speed=row[2], lead_accel_est=row[3], mass=row[4], grade=row[5])
        o = f.project(s, float(row[6]), float(row[7]), float(row[8]))
        assert _bits(o.torque_nm) == _bits(float(row[6])) and not o.intervened and not o.infeasible


def test_project_fills_the_outcome_and_passes_through_without_a_lead(ecbf_c, spec):
    s = WorldState(speed=15.0, lead_speed=5.0, gap=20.0, mass=7500.0, lead_accel_est=-1.0)
    o = ecbf_c.project(s, 2e4, -spec.brake_limit_nm(7500.0), 3e4)
    assert o.intervened and o.h == pytest.approx(18.0) and o.bound == pytest.approx(-0.8 * 18 + 20)
    assert o.torque_nm < 0
    s.gap = 8.0  # closing 10 m/s at 6 m: more than the brakes can do
    o = ecbf_c.project(s, 2e4, -spec.brake_limit_nm(7500.0), 3e4)
    assert o.infeasible and o.torque_nm == -spec.brake_limit_nm(7500.0) and o.slack > 0
    s.lead_visible = False
    o = ecbf_c.project(s, 2e4, -spec.brake_limit_nm(7500.0), 3e4)
    assert o.torque_nm == 2e4 and not o.intervened and math.isnan(o.h)


def test_evaluate_batch_broadcasts(ecbf_c, spec):
    r = ecbf_c.evaluate_batch(np.linspace(3, 60, 50), 15.0, 5.0, 0.0, 7500.0, 0.0, 2e4, -spec.brake_limit_nm(7500.0),
                              3e4)
    assert r.torque_nm.shape == (50,) and r.intervened.any() and r.infeasible.any() and not r.infeasible[-1]


def test_the_library_is_cached_by_content(spec, ecbf_c):
    again = EcbfFilter(spec)
    assert again.library_path == ecbf_c.library_path and again.library_path.is_file()
    other = EcbfFilter(spec, EcbfDesign(gains=(1.0, 2.5)))
    assert other.library_path != ecbf_c.library_path
    assert ecbf_c.library_path.parent.parent.name == "ecbf" and ecbf_c.library_path.parents[2].name == "build"


# --- the standalone package --------------------------------------------------------------------------


def test_package_harness_compiles_with_werror_and_passes(paper_params, tmp_path):
    info = write_ecbf_package(paper_params, tmp_path)
    assert sorted(p.name for p in info["files"].values()) == ["README.md", "ecbf.c", "ecbf.h", "ecbf_test.c"]
    header = (tmp_path / "ecbf.h").read_text()
    for doc in ("ECBF_IN_GAP_M", "[m/s]", "[N m]", "ECBF_OUT_INFEASIBLE", "K_alpha = [0.8, 2]"):
        assert doc in header
    assert HARNESS_COMMAND.startswith("gcc -std=c99 -Wall -Wextra -Werror -O2 ecbf.c ecbf_test.c")
    # exactly the documented command, in the package directory
    build = subprocess.run(HARNESS_COMMAND, shell=True, cwd=tmp_path, capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    run = subprocess.run(["./ecbf_test", "20"], cwd=tmp_path, capture_output=True, text=True)
    assert run.returncode == 0 and "OK" in run.stdout, run.stdout
    assert "max rel error 0 over 200 states" in run.stdout and "ns/call" in run.stdout


def test_the_harness_catches_a_mismatch(paper_params, tmp_path):
    write_ecbf_package(paper_params, tmp_path, n_reference=20)
    src = (tmp_path / "ecbf_test.c").read_text()
    start = src.index("REF_CLOSED[20][5] = {\n  {") + len("REF_CLOSED[20][5] = {\n  {")
    end = src.index(",", start)
    (tmp_path / "ecbf_test.c").write_text(src[:start] + repr(float(src[start:end]) + 1.0) + src[end:])
    proc = run_harness(tmp_path, reps=1)
    assert proc.returncode == 1 and "MISMATCH" in proc.stdout


def test_codegen_cli_emits_the_filter_the_loop_runs(tmp_path, capsys):
    """`codegen-ecbf` (default: the paper config) writes the design `ecoassist run` runs, rows described."""
    from ecoassist.pipelines.assembly import make_filter, vehicle_of
    from ecoassist.pipelines.cli import DEFAULT_CONFIG, main
    from ecoassist.pipelines.config import load_experiment

    assert main(["codegen-ecbf", "-o", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "wrote" in out and "ecbf.c" in out and "harness: closed form" in out and "OK" in out
    cfg = load_experiment(DEFAULT_CONFIG)
    loop = make_filter(cfg.ecbf, vehicle_of(cfg)[0], cfg.plant.step_s)
    header = (tmp_path / "out" / "ecbf.h").read_text()
    assert f'#define ECBF_DESIGN "{loop.equations.digest()}"' in header
    assert len(loop.equations.rows) == 2 and "(2) stopping row" in header and "(3)" not in header
    assert "stopping row" in (tmp_path / "out" / "README.md").read_text()


def test_back_to_back_summary_and_manifest(spec, ecbf_c):
    from ecoassist.safety import back_to_back

    b = back_to_back(spec, n_states=2000)
    assert b["max_rel_error_c_vs_casadi"] <= REL_TOL and b["max_rel_error_qrqp_vs_closed_form"] <= REL_TOL
    assert b["infeasible_flags_equal"] and b["ecbf_code_sha256"] == ecbf_c.code_sha256
    m = ecbf_c.manifest()
    assert m["code_sha256"] == ecbf_c.code_sha256 and m["relative_degree"] == 2 and m["gains"] == [0.8, 2.0]
    assert EcbfFilter(spec, backend="casadi").code_sha256 == ecbf_c.code_sha256


def test_the_filter_pickles_for_worker_processes(spec, ecbf_c):
    import pickle

    design = EcbfDesign(lead_accel="worst_case", margin_mps2=0.2, stopping=StoppingRow(delay_s=0.1))
    f = pickle.loads(pickle.dumps(EcbfFilter(spec, design)))
    assert f.design == design and f.library_path.is_file()


@pytest.mark.parametrize("backend", ["c", "casadi"])
@pytest.mark.parametrize("column", range(8))  # every input but T_max, which may be +inf
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_input_fails_closed(spec, backend, column, bad):
    """NaN or ±inf in a state, the lead's acceleration, mass, grade, the proposal or the braking limit:
    the braking limit (0 when it is itself not finite), flagged infeasible, in the generated C and in
    CasADi, for the paper design and the default one (stopping row)."""
    t_min = -spec.brake_limit_nm(7500.0)
    x = np.array([[30.0, 15.0, 15.0, 0.0, 7500.0, 0.0, 5000.0, t_min, 20000.0]])
    for design in (EcbfDesign(), EcbfDesign(stopping=StoppingRow())):
        f = EcbfFilter(spec, design, backend=backend)
        assert f.evaluate_inputs(x)[0, 3] == 0.0  # the good state passes
        bad_x = x.copy()
        bad_x[0, column] = bad
        out = f.evaluate_inputs(bad_x)[0]
        assert out[3] == 1.0 and out[4] == np.inf
        assert out[0] == (t_min if column != 7 else 0.0)


def test_an_infinite_traction_limit_is_a_valid_input(spec):
    x = np.array([[30.0, 15.0, 15.0, 0.0, 7500.0, 0.0, 5000.0, -spec.brake_limit_nm(7500.0), np.inf]])
    for backend in ("c", "casadi"):
        out = EcbfFilter(spec, EcbfDesign(stopping=StoppingRow()), backend=backend).evaluate_inputs(x)[0]
        assert out[3] == 0.0 and out[0] <= 5000.0
