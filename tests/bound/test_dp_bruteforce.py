"""On a short synthetic cycle the DP's schedule is the optimum that brute-force enumeration of every
option sequence finds (same option set, same model, exact states, no grid)."""

import numpy as np
import pytest

from ecoassist.bound.dp import DpSettings, build_stages, rollout, solve, stage_options, terminal_value
from ecoassist.bound.powertrain import ArrayPowertrain
from ecoassist.bound.problem import LeadOnStages, demand_function, torque_limit_function
from ecoassist.models.truck import TruckModel
from ecoassist.safety.design import BrakingRow, EcbfDesign
from ecoassist.safety.qp import FilterEquations
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.scenario import lead_trajectory, scenario

LAM = 2.0
V0, GEAR0 = 5.0, 3


@pytest.fixture(scope="module")
def problem(paper_params, tmp_path_factory):
    # the truck starts at 5 m/s in 3rd gear (the engine near its governor) 12 m behind a lead that
    # speeds up from 5 to 7 m/s: it must choose when and into which gear to upshift, and trade fuel
    # against tracking, with the ECBF rows active
    path = tmp_path_factory.mktemp("cycle") / "pull_away_mps.csv"
    path.write_text("time_s,speed_mps\n" + "".join(f"{t},{min(5.0 + 0.5 * t, 7.0):.1f}\n" for t in range(0, 9)))
    sc = scenario("conscientious", cycle=str(path), initial_gap_m=12.0)
    settings = DpSettings(n_speed=41, n_gap=41, speed_halfwidth_mps=3.0, gap_log_halfwidth=0.8,
                          offsets_mps2=(-0.4, 0.0, 0.3))
    model = TruckModel.from_parameters(paper_params)
    spec = VehicleSpec.from_parameters(paper_params)
    pt = ArrayPowertrain.of(model, sc.mass_kg)
    lead = LeadOnStages.of(lead_trajectory(sc), settings.stage_s)
    n = 8  # 7 stages (3.5 s): the enumeration grows about eightfold per stage
    lead = LeadOnStages(lead.position_m[:n], lead.speed_mps[:n], lead.accel_mps2[:n], lead.steps_per_stage)
    eq = FilterEquations.of(paper_params, EcbfDesign(braking=BrakingRow(3.5)))
    demand = demand_function(sc, lead)
    limit = torque_limit_function(eq.closed_form, spec, sc, lead)
    k = np.arange(lead.n_stages + 1)
    st = build_stages(settings, lead.n_stages, np.diff(lead.position_m), V0 + 0.2 * k, 12.0 + 0 * k,
                      demand, limit, 0.2, spec.shift_time_s)
    return pt, st, settings, sc, demand, limit


def brute_force(pt, st, settings, demand, limit, z0_m):
    """The least total cost over every sequence of (gear request, offset) from (V0, GEAR0)."""
    offsets = np.asarray(settings.offsets_mps2)
    v, z = np.full(1, V0), np.full(1, z0_m)
    gear, phase, cost = np.full(1, GEAR0 - 1), np.zeros(1, int), np.zeros(1)
    for k in range(st.n_stages):
        a_des, t_hi = demand(k, v, z), limit(k, v, z)
        # z enters the options only through z_next = z + advance - v_mid dt: evaluate at z = 0, shift after
        args = (v, np.zeros(1), a_des[:, None], t_hi[:, None], offsets, st.lead_advance_m[k], st.dt)
        eng, dis = stage_options(pt, *args, engaged=True), stage_options(pt, *args, engaged=False)
        kids = []  # (option set, gear index per child, state index, next phase)
        idx = np.arange(len(v))
        stay = phase == 0
        kids.append((eng, gear[stay], idx[stay], 0))
        kids.append((dis, gear[~stay], idx[~stay], 0))  # the second stage of a shift
        for g2 in range(pt.n_gears):
            ok = stay & pt.shift_allowed(v, gear, np.full(len(v), g2))
            kids.append((dis, np.full(ok.sum(), g2), idx[ok], 1))
        nv, nz, ng, nph, nc = [], [], [], [], []
        for o, g, i, ph in kids:
            if len(i) == 0:
                continue
            z_next = o.z_next[g, i, 0] + z[i, None]
            c = cost[i, None] + o.fuel_g[g, i, 0] + LAM * o.err[g, i, 0] ** 2 * st.dt + 1e6 * (z_next <= 0)
            nv.append(o.v_next[g, i, 0].ravel())
            nz.append(z_next.ravel())
            ng.append(np.repeat(g, len(offsets)))
            nph.append(np.full(c.size, ph))
            nc.append(c.ravel())
        v, z, gear, phase, cost = (np.concatenate(a) for a in (nv, nz, ng, nph, nc))
    z_ref_end = np.exp(st.y_mid[-1]) - st.gap_offset_m
    total = cost + st.fuel_per_m * (z - z_ref_end)
    return float(total.min()), len(total)


def test_dp_matches_brute_force(problem):
    pt, st, settings, sc, demand, limit = problem
    best, n_sequences = brute_force(pt, st, settings, demand, limit, sc.initial_gap_m)
    assert n_sequences > 10_000  # the enumeration really branches (gears x offsets x 7 stages)
    sol = solve(pt, st, settings, [LAM])
    r = rollout(pt, st, settings, sol, 0, V0, sc.initial_gap_m, GEAR0, demand, limit)
    z_ref_end = np.exp(st.y_mid[-1]) - st.gap_offset_m
    dp_cost = r.fuel_g + LAM * r.a_rms**2 * st.n_stages * st.dt + st.fuel_per_m * (r.gap[-1] - z_ref_end)
    assert dp_cost >= best - 1e-9  # nothing beats the enumeration's optimum (a check of both)
    assert dp_cost <= best + 1e-3 * abs(best) + 1e-6, (dp_cost, best)
    assert r.shifts >= 1  # the optimum upshifts: the shift logic is exercised
    i_v = int(round((V0 - st.v_lo[0]) / st.dv))
    assert abs(st.v_grid(0, settings.n_speed)[i_v] - V0) < 1e-9
    v0 = sol.values[0, GEAR0 - 1, 0, i_v, (settings.n_gap - 1) // 2, 0]  # the backward pass's value there
    assert abs(v0 - best) <= 0.02 * abs(best) + 1e-3, (v0, best)


def test_terminal_value_prices_distance(problem):
    pt, st, settings, *_ = problem
    tv = terminal_value(st, pt.n_gears, settings.n_speed, settings.n_gap)
    z = st.z_grid(st.n_stages, settings.n_gap)
    assert np.all(np.diff(tv[0, 0, 0]) > 0) and np.all(np.diff(z) > 0)  # a larger final gap costs more
