from __future__ import annotations

from pathlib import Path

import pytest

from ecoassist.fmu.builder import ensure_fmu
from ecoassist.models.parameters import load_parameters


@pytest.fixture(scope="session")
def paper_params():
    return load_parameters("paper")


@pytest.fixture(scope="session")
def truck_fmu(paper_params) -> Path:
    """The built-in truck FMU (paper parameters), built once per session (or reused if current)."""
    return ensure_fmu(paper_params).path


@pytest.fixture
def plant(truck_fmu):
    from ecoassist.plant import FmuPlant

    p = FmuPlant(truck_fmu)
    yield p
    p.close()
