"""The lag-aware ECBF on an FMU (issue 16): box_demo's brakes do not blend (engine.brake_blending: false),
so its wheel torque falls with the engine's 0.45 s lag; the filter of its spec is the relative-degree-3 one
and, behind a full-throttle adversary, keeps h = z − z0 ≥ 0 while the lead stops hard. On this FMU the
lag-free filter (the same spec without its lag) keeps h ≥ 0 too in these stops (and in a wider sweep of
lead speeds, decelerations and masses), so that is printed, not asserted. The blending default keeps
the release lag out of the spec of every other parameter set."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from ecoassist.fmu.builder import variant_fmu, variant_options
from ecoassist.models.parameters import load_parameters
from ecoassist.models.signal_maps import BOX_DEMO_MAP
from ecoassist.pipelines.assembly import make_filter
from ecoassist.pipelines.config import load_experiment
from ecoassist.plant import FmuPlant
from ecoassist.safety.qp import FilterEquations, modelled_lag_s
from ecoassist.vehicle.spec import NO_LAG, VehicleSpec
from ecoassist.world.car_following import CarFollowingWorld
from ecoassist.world.episode import run_episode
from ecoassist.world.scenario import LeadBrake, scenario
from tests.safety.test_lead_emergency_stop import FullThrottle

LEAD_MPS = 15.0
BRAKE_AT_S = 24.0  # the adversary has closed in to the filter's boundary by then
MASS_KG = 7200.0  # box_demo's heaviest: the longest stop


@pytest.fixture(scope="module")
def box():
    params, _ = variant_options("box_demo")
    return variant_fmu("box_demo").path, VehicleSpec.from_parameters(params), params


def test_only_box_demo_turns_blending_off(box):
    _, spec, params = box
    assert not params.engine.brake_blending and spec.torque_lag.release_time_constant_s == 0.45
    assert modelled_lag_s(params) == (0.45, 0.45)
    for name in ("paper", "realistic", "oem_demo"):
        p = load_parameters(name)
        assert p.engine.brake_blending, name
        assert VehicleSpec.from_parameters(p).torque_lag.release_time_constant_s == 0.0
        assert modelled_lag_s(p)[0] == 0.0


def _z_min(fmu: Path, spec: VehicleSpec, adversary_spec: VehicleSpec, cycle: Path, decel: float) -> tuple[float, int]:
    cfg = load_experiment("pipelines/configs/paper.yaml")
    with FmuPlant(fmu, BOX_DEMO_MAP) as plant:
        world = CarFollowingWorld(plant, spec, cfg.reward, make_filter(cfg.ecbf, spec, cfg.plant.step_s))
        sc = scenario("conscientious", cycle=str(cycle), step_s=cfg.plant.step_s, initial_gap_m=10.0, mass_kg=MASS_KG,
                      lead_brakes=(LeadBrake(time_s=BRAKE_AT_S, decel_mps2=decel),), end_s=BRAKE_AT_S + 10.0)
        r = run_episode(world, FullThrottle(adversary_spec), sc)
    assert r.trace["lead_speed"][-1] == 0.0  # the lead did stop inside the episode
    return float(r.metrics["z_min"]), int(r.metrics["collisions"])


@pytest.mark.parametrize("decel", [5.0, 8.0])
def test_the_rd3_filter_keeps_the_gap_on_the_lagging_fmu(box, tmp_path, decel):
    fmu, aware, _ = box
    design = load_experiment("pipelines/configs/paper.yaml").ecbf.design(aware, 0.1)
    z0 = design.z0_m
    assert FilterEquations.of(aware, design).gap_row.relative_degree == 3
    cycle = tmp_path / "lead.csv"  # the lead speeds up to LEAD_MPS in 1 s per m/s, then cruises
    cycle.write_text(f"time_s,speed_mps\n0,0\n{LEAD_MPS:g},{LEAD_MPS:g}\n200,{LEAD_MPS:g}\n")
    z_aware, hits = _z_min(fmu, aware, aware, cycle, decel)
    z_free, hits_free = _z_min(fmu, replace(aware, torque_lag=NO_LAG), aware, cycle, decel)
    print(f"\nlead stop at {decel} m/s2: min gap lag-aware {z_aware:.3f} m, lag-free {z_free:.3f} m "
          f"(collisions {hits}, {hits_free}; z0 = {z0} m)")
    assert hits == 0 and z_aware >= z0 - 0.01
    assert z_aware < z0 + 1.0  # from 10 m the adversary pressed close to the boundary: the case tests the filter
