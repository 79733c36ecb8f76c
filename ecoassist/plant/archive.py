"""Opening an .fmu safely: the zip is checked before anything is extracted, and the model
description must be FMI 2.0 co-simulation with a binary for this platform."""

from __future__ import annotations

import hashlib
import shutil
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import fmpy
from fmpy.model_description import ModelDescription, read_model_description

from ecoassist.errors import FmuError


@dataclass(frozen=True)
class OpenedFmu:
    path: Path
    unzipdir: Path
    model_description: ModelDescription
    sha256: str

    @property
    def guid(self) -> str:
        return self.model_description.guid

    def close(self) -> None:
        """Remove the extraction directory."""
        shutil.rmtree(self.unzipdir, ignore_errors=True)

    def __enter__(self) -> OpenedFmu:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _check_members(path: Path, zf: zipfile.ZipFile) -> None:
    for info in zf.infolist():
        name = info.filename
        p = PurePosixPath(name)
        if name.startswith("/") or "\\" in name or ":" in name or ".." in p.parts:
            raise FmuError(f"{path}: unsafe member {name!r} in the archive (refused before extraction)")
        if (info.external_attr >> 16) & 0o170000 == 0o120000:
            raise FmuError(f"{path}: member {name!r} is a symbolic link (refused before extraction)")


def _fmi_version(path: Path, zf: zipfile.ZipFile) -> str:
    import xml.etree.ElementTree as ET

    if "modelDescription.xml" not in zf.namelist():
        raise FmuError(f"{path}: no modelDescription.xml in the archive")
    try:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    except ET.ParseError as exc:
        raise FmuError(f"{path}: modelDescription.xml is not valid XML: {exc}") from None
    version = root.get("fmiVersion")
    if version is None:
        raise FmuError(f"{path}: modelDescription.xml has no fmiVersion")
    return version


def open_fmu(path: str | Path, workdir: Path | None = None) -> OpenedFmu:
    """Check and extract an FMU; raises FmuError naming the file and the problem. The caller closes
    the result (it removes the extraction directory); on any error nothing is left behind."""
    path = Path(path)
    if not path.is_file():
        raise FmuError(f"{path}: file not found" if not path.exists() else f"{path}: not a file")
    if not zipfile.is_zipfile(path):
        raise FmuError(f"{path}: not an FMU (not a zip archive)")
    unzipdir = Path(tempfile.mkdtemp(prefix="ecoassist-", dir=workdir))
    try:
        return _extract(path, unzipdir)
    except BaseException:
        shutil.rmtree(unzipdir, ignore_errors=True)
        raise


def _extract(path: Path, unzipdir: Path) -> OpenedFmu:
    try:
        with zipfile.ZipFile(path) as zf:
            _check_members(path, zf)
            version = _fmi_version(path, zf)
            if not version.startswith("2."):
                raise FmuError(f"{path}: FMI {version} is not supported; an FMI 2.0 co-simulation FMU is needed")
            zf.extractall(unzipdir)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError) as exc:
        raise FmuError(f"{path}: damaged zip archive: {exc}") from None
    try:
        md = read_model_description(str(unzipdir), validate=True)
    except Exception as exc:  # fmpy raises plain Exceptions with the schema problem
        raise FmuError(f"{path}: invalid modelDescription.xml: {' '.join(str(exc).split())}") from None
    if md.coSimulation is None:
        kinds = "model exchange" if md.modelExchange is not None else "no interface"
        raise FmuError(f"{path}: the FMU offers {kinds} only; co-simulation is needed")
    binary = unzipdir / "binaries" / fmpy.platform / (md.coSimulation.modelIdentifier + fmpy.sharedLibraryExtension)
    if not binary.exists():
        raise FmuError(
            f"{path}: no binary for platform {fmpy.platform} "
            f"(expected binaries/{fmpy.platform}/{binary.name}; rebuild with `fmpy compile` if sources are included)"
        )
    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    return OpenedFmu(path=path, unzipdir=unzipdir, model_description=md, sha256=sha)
