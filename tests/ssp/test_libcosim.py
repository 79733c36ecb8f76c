"""A third-party master runs the package on its own: libcosim (libcosimpy) reads the SSD, the parameter
set and the connections, and drives the three FMUs through ARTEMIS Urban. Its fixed-step algorithm
passes values on after every component has stepped (a step of delay per link), so its episode is near
ours, not equal: the run must reach the end, without a collision, within 5 % of our MPG."""

from __future__ import annotations

import numpy as np
import pytest

from ecoassist.ssp.libcosim_run import run_libcosim
from ecoassist.ssp.master import run_ssp
from ecoassist.ssp.system import STOP_ON
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.metrics import mpg

pytest.importorskip("libcosimpy")


def test_libcosim_runs_the_package_to_the_end(system, paper_params):
    ours = run_ssp(system[1], stop_on=STOP_ON)
    theirs = run_libcosim(system[1], len(ours.time_s), 0.1)
    assert theirs["steps"] == len(ours.time_s) == 9930 and not theirs["stopped"]
    rho = VehicleSpec.from_parameters(paper_params).fuel_density_kgpl
    m_ours = mpg(ours.columns["Plant.distance"][-1], ours.columns["Plant.fuel_mass"][-1], rho)
    m_theirs = mpg(theirs["distance"], theirs["fuel_mass"], rho)
    assert m_theirs == pytest.approx(m_ours, rel=0.05) and m_theirs != m_ours  # near, not equal: Jacobi


def test_libcosim_and_fmpy_run_plant_assistant_and_scenario_to_the_same_result(system, scenario_fmus, truck_fmu,
                                                                               tmp_path):
    """The second, independent master: libcosim and fmpy, under one fixed-step (Jacobi) semantics
    (tests/fmu/cosim_harness.py), run the plant, the exported assistant and the scenario FMUs, connected
    as the package connects them, to the same bits over the first 90 s of the distracted driver's
    approach (the assistant's policy, baseline and ECBF all act)."""
    from ecoassist.ssp.system import CONNECTIONS, episode_parameters
    from tests.fmu.cosim_harness import CoSimSystem, run_fmpy
    from tests.fmu.cosim_harness import run_libcosim as run_harness

    cfg, scenario_fmu = scenario_fmus["distracted"]
    n = 900
    cosim = CoSimSystem(
        fmus={"Plant": truck_fmu, "Assistant": system[0], "Scenario": scenario_fmu}, step_size=0.1, n_steps=n,
        connections=[(f"{k.start_element}.{k.start_connector}", f"{k.end_element}.{k.end_connector}")
                     for k in CONNECTIONS],
        start_values=episode_parameters(cfg),
        outputs=["Plant.vehicle_speed", "Plant.distance", "Plant.fuel_mass", "Plant.gear", "Assistant.h",
                 "Assistant.wheel_torque_request", "Assistant.intervened", "Scenario.radar_gap"],
    )  # fmt: skip
    by_libcosim, by_fmpy = run_harness(cosim, tmp_path), run_fmpy(cosim)
    for name in by_fmpy:
        np.testing.assert_array_equal(by_libcosim[name], by_fmpy[name], err_msg=name)
    assert by_fmpy["Plant.distance"][-1] > 300.0 and len(set(by_fmpy["Plant.gear"])) > 3  # it drove and shifted
