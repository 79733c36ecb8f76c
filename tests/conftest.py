from __future__ import annotations

import tempfile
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


@pytest.fixture
def private_tmp(tmp_path, monkeypatch) -> Path:
    """A private temp dir (TMPDIR and tempfile's) that must be empty again at the end: whatever a test
    opens (an extracted FMU, a build) must clean up after itself."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    yield tmp
    assert list(tmp.iterdir()) == [], "a temporary directory was left behind"
