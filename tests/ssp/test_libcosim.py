"""A third-party master runs the package on its own: libcosim (libcosimpy) reads the SSD, the parameter
set and the connections, and drives the three FMUs through ARTEMIS Urban. Its fixed-step algorithm
passes values on after every component has stepped (a step of delay per link), so its episode is near
ours, not equal: the run must reach the end, without a collision, within 5 % of our MPG."""

from __future__ import annotations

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
