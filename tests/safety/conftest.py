from __future__ import annotations

import pytest

from ecoassist.safety import EcbfFilter
from ecoassist.vehicle.spec import VehicleSpec


@pytest.fixture(scope="session")
def spec(paper_params) -> VehicleSpec:
    return VehicleSpec.from_parameters(paper_params)


@pytest.fixture(scope="session")
def ecbf_c(spec) -> EcbfFilter:
    """The paper's filter (K_α = [0.8, 2], z0 = 2 m, radar a_l) through the generated C."""
    return EcbfFilter(spec)


@pytest.fixture(scope="session")
def ecbf_casadi(spec) -> EcbfFilter:
    return EcbfFilter(spec, backend="casadi")
