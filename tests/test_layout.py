"""The architecture as the tree states it (docs/ARCHITECTURE.md): every package is installed under the
one top-level name `ecoassist`, and no module imports a layer above its own."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# folder in the checkout -> the package it installs as
FOLDERS = {"ecoassist": "ecoassist", "models": "ecoassist.models", "fmu": "ecoassist.fmu",
           "pipelines": "ecoassist.pipelines"}
# Lower imports nothing above it. Parts of one rank do not import each other.
LAYERS = {"": 0, "errors": 0, "io": 1, "models": 2, "fmu": 3, "plant": 4, "vehicle": 5, "world": 6,
          "safety": 7, "agents": 7, "envs": 8, "bound": 8, "deploy": 8, "ssp": 8, "reporting": 9, "pipelines": 10}


def _modules() -> dict[str, Path]:
    mods = {}
    for folder, package in FOLDERS.items():
        for path in (REPO / folder).rglob("*.py"):
            rel = path.relative_to(REPO / folder).with_suffix("").parts
            if rel[-1] == "__init__":
                rel = rel[:-1]
            if not (folder == "ecoassist" and rel and rel[0] in FOLDERS.values()):
                mods[".".join((package, *rel))] = path
    return mods


def _part(module: str) -> str | None:
    """The layer a module belongs to: `ecoassist.world.env` -> 'world'; None outside the project."""
    parts = module.split(".")
    if parts[0] != "ecoassist":
        return None
    return parts[1] if len(parts) > 1 else ""


def _imports(path: Path) -> list[tuple[int, str]]:
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
        elif isinstance(node, ast.Import):
            found.extend((node.lineno, alias.name) for alias in node.names)
    return found


def test_no_module_imports_upward():
    upward = []
    for module, path in _modules().items():
        here = _part(module)
        assert here in LAYERS, f"{module}: the package {here!r} has no layer in tests/test_layout.py"
        for line, target in _imports(path):
            there = _part(target)
            if there is None or there == here:
                continue
            assert there in LAYERS, f"{path}:{line} imports {target}, of no known layer"
            if LAYERS[there] >= LAYERS[here]:
                upward.append(f"{path.relative_to(REPO)}:{line} ({here}) imports {target} ({there})")
    assert not upward, "imports against the layering:\n" + "\n".join(upward)


def test_the_package_list_is_the_tree():
    """pyproject lists packages explicitly (setuptools cannot find them under a remapped folder);
    a new folder with an __init__.py that is not listed would be missing from an installed wheel."""
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    on_disk = {m for m, p in _modules().items() if p.name == "__init__.py"}
    assert listed == on_disk


@pytest.mark.slow
def test_the_wheel_adds_only_ecoassist(tmp_path):
    """What `pip install` puts into a user's site-packages: one top-level name, with its data files.
    Built from a copy of the tracked files, as from a clean checkout (setuptools writes build/ in place)."""
    src = tmp_path / "src"
    for name in subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True,
                               check=True).stdout.splitlines():
        (src / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / name, src / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
                    "-w", str(tmp_path), str(src)], check=True, capture_output=True)
    (wheel,) = tmp_path.glob("ecoassist-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert {n.split("/")[0] for n in names if ".dist-info/" not in n} == {"ecoassist"}
    for data in ("ecoassist/models/params/paper.yaml", "ecoassist/models/data/PROVENANCE.md",
                 "ecoassist/fmu/runtime/fmi2_cosim.c", "ecoassist/pipelines/configs/paper.yaml",
                 "ecoassist/pipelines/policies/paper/seed0.pt", "ecoassist/models/signal_maps/oem_demo.yaml"):
        assert data in names, f"{data} is not in the wheel"
