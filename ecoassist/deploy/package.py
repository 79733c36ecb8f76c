"""Writing the assistant FMU: its generated sources (sources/), compiled by gcc as C99 with every
warning an error into binaries/<platform>/, the modelDescription, zipped deterministically and
written atomically."""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from ecoassist.deploy import c_fmi, c_model
from ecoassist.deploy.design import AssistantDesign
from ecoassist.deploy.interface import Variable, variables
from ecoassist.deploy.model_description import MODEL_IDENTIFIER, SOURCE_FILES, model_description_xml
from ecoassist.errors import EcoAssistError
from ecoassist.fmu.builder import FMI_HEADERS, _zip_dir, fmi_include_dir, platform_dir
from ecoassist.safety.codegen import sources as ecbf_sources
from ecoassist.safety.qp import FilterEquations

# the brief's flags; -ffp-contract=off keeps gcc from fusing a*b+c, so the baseline's double arithmetic
# is Python's; hidden visibility exports only the fmi2 API
CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-ffp-contract=off")
LINK_FLAGS = ("-shared", "-fPIC", "-fvisibility=hidden")


class ExportError(EcoAssistError):
    """The assistant could not be exported (no compiler, the C does not compile, a bad policy)."""


@dataclass(frozen=True)
class ExportResult:
    path: Path
    guid: str
    sha256: str
    compile_command: str


def interface_of(design: AssistantDesign) -> tuple[Variable, ...]:
    return variables(design.agent_period, design.spec.mass_kg, design.radar_range_m, design.spec.n_gears)


def generated_sources(design: AssistantDesign) -> tuple[dict[str, str], str]:
    """({file name: text} of sources/ without the FMI headers, the GUID)."""
    model = c_model.sources(design)
    ecbf = ecbf_sources(FilterEquations.of(design.spec, design.ecbf), design.spec.name)
    table = interface_of(design)
    h = hashlib.sha256()
    for part in (design.digest(), model["assistant.h"], model["assistant.c"], ecbf.sha256, c_fmi.TEMPLATE,
                 repr(table), " ".join(CFLAGS), ca.__version__):
        h.update(part.encode())
        h.update(b"\0")
    d = h.hexdigest()
    guid = f"{{{d[:8]}-{d[8:12]}-{d[12:16]}-{d[16:20]}-{d[20:32]}}}"
    files = {**model, "ecbf.c": ecbf.c, "ecbf.h": ecbf.h, "fmi2_assistant.c": c_fmi.source(table, guid)}
    return files, guid


def compile_command(sources_dir: Path, out_so: Path) -> list[str]:
    gcc = shutil.which("gcc") or shutil.which("cc")
    if gcc is None:
        raise ExportError("no C compiler (gcc or cc on PATH) to build the assistant FMU")
    return [gcc, *CFLAGS, *LINK_FLAGS, "-I", str(sources_dir), *(str(sources_dir / f) for f in SOURCE_FILES),
            "-o", str(out_so), "-lm"]


def export_fmu(design: AssistantDesign, out: Path, description: str = "") -> ExportResult:
    """Generate, compile and package the assistant of `design` as `out` (an .fmu, written atomically)."""
    out = Path(out)
    files, guid = generated_sources(design)
    table = interface_of(design)
    desc = description or (f"EcoAssist assistant ({design.mode} policy {design.policy_sha256[:16]}) for "
                           f"'{design.spec.name}', {design.spec.n_gears} gears")
    with tempfile.TemporaryDirectory(prefix="ecoassist-assistant-") as tmp:
        root = Path(tmp) / "fmu"
        src = root / "sources"
        src.mkdir(parents=True)
        for name, text in files.items():
            (src / name).write_text(text)
        for name in FMI_HEADERS:
            shutil.copy(fmi_include_dir() / name, src / name)
        (root / "modelDescription.xml").write_bytes(model_description_xml(table, guid, design.step_s, desc))
        so = root / "binaries" / platform_dir() / f"{MODEL_IDENTIFIER}.so"
        so.parent.mkdir(parents=True)
        cmd = compile_command(src, so)
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise ExportError(f"{out}: gcc failed on the generated assistant ({proc.returncode}):\n"
                              f"{proc.stderr.strip()[:4000]}")
        out.parent.mkdir(parents=True, exist_ok=True)
        _zip_dir(root, out)
    shown = " ".join(["gcc", *CFLAGS, *LINK_FLAGS, *SOURCE_FILES, "-o", f"{MODEL_IDENTIFIER}.so", "-lm"])
    return ExportResult(out, guid, hashlib.sha256(out.read_bytes()).hexdigest(), shown)
