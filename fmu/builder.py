"""Symbolic model -> generated C -> compiled binary -> FMI 2.0 co-simulation .fmu.

The build is reproducible: the GUID is a hash of the model's sources, the parameter set, its data
files and the variable table, and the zip has fixed timestamps, so the same inputs give the same
.fmu bytes on the same compiler.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import fmpy

from ecoassist.errors import EcoAssistError
from ecoassist.io import check_writable, write_atomic
from ecoassist.models import truck as truck_module
from ecoassist.models.parameters import TruckParameters
from ecoassist.models.truck import PARAM_NAMES, TruckModel
from ecoassist.models.units import UNITS
from ecoassist.models.variables import Variable, truck_variables

FMU_DIR = Path(__file__).resolve().parent
RUNTIME_DIR = FMU_DIR / "runtime"
BUILD_DIR = FMU_DIR / "build"
RUNTIME_SOURCES = ("fmi2_cosim.c", "truck_runtime.c")
RUNTIME_HEADERS = ("runtime.h", "truck_state.h")
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
GENERATED_SOURCES = ("truck_casadi.c",)
KIND = {"fixed": 0, "tunable": 1, "input": 2, "output": 3}
ZIP_DATE = (2020, 1, 1, 0, 0, 0)
# the plant's and the scenario's compile flags (a model can pass its own to package_fmu)
CFLAGS = ("-O3", "-fno-math-errno", "-std=c99", "-Wall")
VERSION = "0.1.0"


class BuildError(EcoAssistError, RuntimeError):
    """The FMU could not be built; the message says which step failed."""


@dataclass(frozen=True)
class FmuOptions:
    """What distinguishes a variant FMU from the built-in one (same physics, another face)."""

    model_identifier: str = "EcoAssistTruck"
    model_name: str = "EcoAssist truck"
    can_get_and_set_state: bool = True
    description: str = "Longitudinal truck with 10-speed AMT (EcoAssist built-in plant)"
    renames: dict[str, tuple[str, str | None, float, float]] = field(default_factory=dict)
    # declare the parameter set's mass range as the vehicle_mass parameter's min/max (an OEM FMU's
    # loading range, which `ecoassist init` reads); off, the wide 1-60 t bounds of any truck
    declare_mass_range: bool = False


def fmu_variables(params: TruckParameters, options: FmuOptions) -> list[Variable]:
    """The variable table of an FMU of these options: the truck's, renamed, with its declared bounds."""
    from dataclasses import replace

    from ecoassist.models.variables import rename

    variables = truck_variables(params)
    if options.declare_mass_range:
        v = params.vehicle
        variables = [replace(x, min=v.mass_min_kg, max=v.mass_max_kg) if x.name == "vehicle_mass"
                     else x for x in variables]
    return rename(variables, options.renames)


@dataclass(frozen=True)
class BuildResult:
    path: Path
    guid: str
    sha256: str


def _kind(v: Variable) -> int:
    return KIND[v.variability] if v.causality == "parameter" else KIND[v.causality]


def guid_of(d: str) -> str:
    """An FMU GUID from the hex sha256 of everything that shapes the FMU (the same inputs, the same GUID)."""
    return f"{{{d[:8]}-{d[8:12]}-{d[12:16]}-{d[16:20]}-{d[20:32]}}}"


def compute_guid(params: TruckParameters, variables: list[Variable], options: FmuOptions) -> str:
    h = hashlib.sha256()
    h.update(params.digest().encode())
    # everything that shapes the FMU: the model package, the builder and the runtime
    models_dir = Path(truck_module.__file__).parent
    for path in sorted(models_dir.glob("*.py")) + [Path(__file__)]:
        h.update(path.read_bytes())
    for name in RUNTIME_SOURCES + RUNTIME_HEADERS:
        h.update((RUNTIME_DIR / name).read_bytes())
    h.update(ca.__version__.encode())
    h.update(repr([v.__dict__ for v in variables]).encode())
    h.update(repr(options).encode())
    return guid_of(h.hexdigest())


# --- C generation --------------------------------------------------------------------------------------


def _c_array(ctype: str, name: str, values: list, fmt=repr) -> str:
    body = ", ".join(fmt(x) for x in values) if values else "0"
    return f"static const {ctype} {name}[] = {{{body}}};\n"


def _c_double(x: float) -> str:
    if x == float("inf"):
        return "HUGE_VAL"
    if x == float("-inf"):
        return "-HUGE_VAL"
    return repr(float(x))


def variable_tables_c(variables: list[Variable]) -> str:
    """The C tables fmi2_cosim.c reads (start values, scales, ranges, kinds, names), for any variable table."""
    reals = [v for v in variables if v.type == "Real"]
    ints = [v for v in variables if v.type == "Integer"]
    bools = [v for v in variables if v.type == "Boolean"]

    def start_internal(v: Variable) -> float:
        s = 0.0 if v.start is None else float(v.start)
        return (s - v.offset) / v.scale

    text = _c_array("double", "REAL_START", [start_internal(v) for v in reals], _c_double)
    text += _c_array("double", "REAL_SCALE", [v.scale for v in reals], _c_double)
    text += _c_array("double", "REAL_OFFSET", [v.offset for v in reals], _c_double)
    text += _c_array("double", "REAL_MIN", [-float("inf") if v.min is None else v.min for v in reals], _c_double)
    text += _c_array("double", "REAL_MAX", [float("inf") if v.max is None else v.max for v in reals], _c_double)
    text += _c_array("int", "REAL_KIND", [_kind(v) for v in reals], str)
    text += _c_array("char *const", "REAL_NAME", [v.name for v in reals], lambda s: f'"{s}"')
    text += _c_array("int", "INTEGER_START", [int(v.start or 0) for v in ints], str)
    text += _c_array("int", "INTEGER_MIN", [int(v.min) if v.min is not None else -2147483647 for v in ints], str)
    text += _c_array("int", "INTEGER_MAX", [int(v.max) if v.max is not None else 2147483647 for v in ints], str)
    text += _c_array("int", "INTEGER_KIND", [_kind(v) for v in ints], str)
    text += _c_array("char *const", "INTEGER_NAME", [v.name for v in ints], lambda s: f'"{s}"')
    text += _c_array("int", "BOOLEAN_START", [int(bool(v.start)) for v in bools], str)
    text += _c_array("int", "BOOLEAN_KIND", [_kind(v) for v in bools], str)
    text += _c_array("char *const", "BOOLEAN_NAME", [v.name for v in bools], lambda s: f'"{s}"')
    return text


def variable_slots_c(variables: list[Variable]) -> list[str]:
    """The counts and the slot of every variable by type (N_REAL, R_<key>, ...), as #define lines."""
    kinds = (("R", "Real"), ("I", "Integer"), ("B", "Boolean"))
    lines = [f"#define N_{kind.upper()} {sum(v.type == kind for v in variables)}" for _, kind in kinds]
    for prefix, kind in kinds:
        group = [v for v in variables if v.type == kind]
        lines += [f"#define {prefix}_{v.internal_key} {k}" for k, v in enumerate(group)]
    return lines


def model_config_header(
    params: TruckParameters, variables: list[Variable], options: FmuOptions, guid: str
) -> str:
    reals = [v for v in variables if v.type == "Real"]
    ints = [v for v in variables if v.type == "Integer"]
    bools = [v for v in variables if v.type == "Boolean"]
    keys = [v.internal_key for v in reals]
    lines = [
        "/* Generated by fmu/builder.py from models/variables.py: do not edit. */",
        "#ifndef MODEL_CONFIG_H",
        "#define MODEL_CONFIG_H",
        "#include <math.h>",
        f'#define MODEL_IDENTIFIER "{options.model_identifier}"',
        f'#define MODEL_GUID "{guid}"',
        f"#define N_REAL {len(reals)}",
        f"#define N_INTEGER {len(ints)}",
        f"#define N_BOOLEAN {len(bools)}",
        f"#define N_GEARS {params.n_gears}",
        f"#define N_MODEL_PARAMS {len(PARAM_NAMES)}",
        f"#define N_STATES {len(TruckModel.from_parameters(params).state_names)}",
        f"#define INTEGRATION_STEP {params.simulation.integration_step_s!r}",
        f"#define CAN_GET_SET_STATE {int(options.can_get_and_set_state)}",
        '#define MODEL_STATE_HEADER "truck_state.h"',
        "#define MODEL_FEEDTHROUGH 0",  # outputs change only in doStep and initialization
    ]
    for prefix, group in (("R", reals), ("I", ints), ("B", bools)):
        lines += [f"#define {prefix}_{v.internal_key} {k}" for k, v in enumerate(group)]
    slots = ", ".join(str(keys.index(n)) for n in PARAM_NAMES)
    lines.append(f"#define MODEL_PARAM_SLOTS {{{slots}}}")
    # gear ratios must be consecutive slots for the runtime's indexing
    first = keys.index("gear_ratio_1")
    assert keys[first : first + params.n_gears] == [f"gear_ratio_{i + 1}" for i in range(params.n_gears)]
    text = "\n".join(lines) + "\n"

    text += variable_tables_c(variables)
    text += "#endif\n"
    return text


def generate_casadi_code(model: TruckModel, directory: Path) -> None:
    cg = ca.CodeGenerator("truck_casadi.c", {"with_header": True})
    for f in (model.rk4_step, model.outputs, model.gear_check):
        cg.add(f)
    cg.generate(str(directory) + os.sep)


# --- modelDescription.xml ---------------------------------------------------------------------------


def _fmt(x) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    return repr(float(x))


def model_description_xml(
    params: TruckParameters, variables: list[Variable], options: FmuOptions, guid: str
) -> bytes:
    return fmi2_model_description(
        variables, guid=guid, model_identifier=options.model_identifier, model_name=options.model_name,
        description=f"{options.description}; parameter set '{params.name}'",
        source_files=RUNTIME_SOURCES + GENERATED_SOURCES, can_get_and_set_state=options.can_get_and_set_state,
        stop_time_s=100.0, step_size_s=max(0.1, params.simulation.integration_step_s),
        # the truck's outputs are its state after the last doStep: no input reaches them directly
        output_dependencies={v.name: () for v in variables if v.causality == "output"},
    )


def fmi2_model_description(
    variables: list[Variable],
    *,
    guid: str,
    model_identifier: str,
    model_name: str,
    description: str,
    source_files: tuple[str, ...],
    can_get_and_set_state: bool,
    stop_time_s: float | None,
    step_size_s: float,
    output_dependencies: dict[str, tuple[str, ...]] | None = None,
    variable_step: bool = True,
) -> bytes:
    """The modelDescription.xml of an FMI 2.0 co-simulation FMU over fmi2_cosim.c, for any variable
    table. `output_dependencies` names, per output, the inputs it depends on directly (empty: none);
    an output it does not name depends on all of them (the standard's default). `variable_step`
    False declares a model built with FIXED_COMMUNICATION_STEP; no `stop_time_s`, no stopTime."""
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "2.0",
            "modelName": model_name,
            "guid": guid,
            "description": description,
            "generationTool": f"EcoAssist {VERSION} (CasADi {ca.__version__})",
            "variableNamingConvention": "flat",
            "numberOfEventIndicators": "0",
        },
    )
    cs = ET.SubElement(
        root,
        "CoSimulation",
        {
            "modelIdentifier": model_identifier,
            "needsExecutionTool": "false",
            "canHandleVariableCommunicationStepSize": _fmt(variable_step),
            "canInterpolateInputs": "false",
            "maxOutputDerivativeOrder": "0",
            "canRunAsynchronuously": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canNotUseMemoryManagementFunctions": "false",
            "canGetAndSetFMUstate": _fmt(can_get_and_set_state),
            "canSerializeFMUstate": _fmt(can_get_and_set_state),
            "providesDirectionalDerivative": "false",
        },
    )
    files = ET.SubElement(cs, "SourceFiles")
    for name in source_files:
        ET.SubElement(files, "File", {"name": name})
    units = sorted({v.unit for v in variables if v.unit})
    ud = ET.SubElement(root, "UnitDefinitions")
    for u in units:
        unit = UNITS.get(u)
        if unit is None:
            raise BuildError(f"variable unit {u!r} is not in models/units.py")
        el = ET.SubElement(ud, "Unit", {"name": u})
        attrs = {k: str(e) for k, e in unit.exponents}
        if unit.factor != 1.0:
            attrs["factor"] = repr(unit.factor)
        if unit.offset != 0.0:
            attrs["offset"] = repr(unit.offset)
        ET.SubElement(el, "BaseUnit", attrs)
    experiment = {"startTime": "0.0", "stepSize": repr(float(step_size_s))}
    if stop_time_s is not None:
        experiment = {"startTime": "0.0", "stopTime": repr(float(stop_time_s)), "stepSize": repr(float(step_size_s))}
    ET.SubElement(root, "DefaultExperiment", experiment)
    mv = ET.SubElement(root, "ModelVariables")
    counters = {"Real": 0, "Integer": 0, "Boolean": 0}
    outputs = []
    index_of: dict[str, int] = {}
    for index, v in enumerate(variables, start=1):
        index_of[v.name] = index
        vr = counters[v.type]
        counters[v.type] += 1
        attrs = {
            "name": v.name,
            "valueReference": str(vr),
            "description": v.description,
            "causality": v.causality,
            "variability": v.variability,
        }
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        tattrs: dict[str, str] = {}
        if v.type == "Real" and v.unit:
            tattrs["unit"] = v.unit
        if v.type != "Boolean":
            if v.min is not None:
                tattrs["min"] = _fmt(int(v.min) if v.type == "Integer" else v.min)
            if v.max is not None:
                tattrs["max"] = _fmt(int(v.max) if v.type == "Integer" else v.max)
        if v.causality in ("parameter", "input"):
            start = v.start
            tattrs["start"] = _fmt(int(start) if v.type == "Integer" else bool(start) if v.type == "Boolean"
                                   else float(start))
        if v.causality == "output":
            outputs.append(v)
        ET.SubElement(sv, v.type, tattrs)
    ms = ET.SubElement(root, "ModelStructure")
    out_el = ET.SubElement(ms, "Outputs")
    deps = output_dependencies or {}
    for v in outputs:
        attrs = {"index": str(index_of[v.name])}
        if v.name in deps:
            attrs["dependencies"] = " ".join(str(index_of[d]) for d in deps[v.name])
        ET.SubElement(out_el, "Unknown", attrs)
    init_el = ET.SubElement(ms, "InitialUnknowns")
    for v in outputs:
        ET.SubElement(init_el, "Unknown", {"index": str(index_of[v.name])})
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


# --- compile and package ----------------------------------------------------------------------------


def fmi_include_dir() -> Path:
    return Path(fmpy.__file__).resolve().parent / "c-code"


def gcc_command(sources: tuple[str, ...], out_so: str, cflags: tuple[str, ...] = CFLAGS, gcc: str = "gcc",
                include: str | None = None) -> list[str]:
    """The compile command of an FMU's binary (also what a report shows of it)."""
    return [
        # hidden visibility: only the fmi2 API is exported, so the model code is called directly (no PLT)
        gcc, "-shared", "-fPIC", *cflags, "-fvisibility=hidden",
        *(("-I", include) if include is not None else ()),
        *sources, "-o", out_so, "-lm",
    ]  # fmt: skip


def compile_binary(
    sources_dir: Path, out_so: Path, sources: tuple[str, ...] = RUNTIME_SOURCES + GENERATED_SOURCES,
    cflags: tuple[str, ...] = CFLAGS,
) -> None:
    gcc = shutil.which("gcc") or shutil.which("cc")
    if gcc is None:
        raise BuildError("no C compiler found (gcc or cc on PATH)")
    out_so.parent.mkdir(parents=True, exist_ok=True)
    cmd = gcc_command(tuple(str(sources_dir / s) for s in sources), str(out_so), cflags, gcc, str(sources_dir))
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"gcc failed ({proc.returncode}):\n{proc.stderr.strip()}")


def _zip_dir(src: Path, out: Path) -> None:
    """Zip deterministically, written atomically (a temp file beside `out`, then a rename)."""

    def write(fh) -> None:
        with zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED) as zf:
            for path in sorted(p for p in src.rglob("*") if p.is_file()):
                info = zipfile.ZipInfo(path.relative_to(src).as_posix(), ZIP_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, path.read_bytes())

    write_atomic(out, write)


def platform_dir() -> str:
    return fmpy.platform  # e.g. linux64


def package_fmu(
    out: Path,
    *,
    model_identifier: str,
    runtime_files: tuple[str, ...],
    generate: Callable[[Path], None],
    c_sources: tuple[str, ...],
    model_description: bytes,
    cflags: tuple[str, ...] = CFLAGS,
) -> None:
    """The one way an FMU of ours is made: runtime files from fmu/runtime/ and the FMI headers into
    sources/, `generate(sources)` adds the model's generated files, gcc builds the binary, and the tree
    is zipped deterministically into `out` (atomically)."""
    with tempfile.TemporaryDirectory(prefix="ecoassist-fmu-") as tmpdir:
        root = Path(tmpdir) / "fmu"
        src = root / "sources"
        src.mkdir(parents=True)
        for name in runtime_files:
            shutil.copy(RUNTIME_DIR / name, src / name)
        for name in FMI_HEADERS:
            shutil.copy(fmi_include_dir() / name, src / name)
        generate(src)
        (root / "modelDescription.xml").write_bytes(model_description)
        compile_binary(src, root / "binaries" / platform_dir() / f"{model_identifier}.so", c_sources, cflags)
        _zip_dir(root, out)


def build_fmu(
    params: TruckParameters,
    out: Path,
    options: FmuOptions | None = None,
    variables: list[Variable] | None = None,
) -> BuildResult:
    """Build the truck FMU of a parameter set into `out` (written atomically)."""
    options = options or FmuOptions()
    model = TruckModel.from_parameters(params)
    variables = variables or fmu_variables(params, options)
    guid = compute_guid(params, variables, options)
    check_writable(out)  # before the compile, not after it

    def generate(src: Path) -> None:
        generate_casadi_code(model, src)
        (src / "model_config.h").write_text(model_config_header(params, variables, options, guid))

    package_fmu(out, model_identifier=options.model_identifier, runtime_files=RUNTIME_SOURCES + RUNTIME_HEADERS,
                generate=generate, c_sources=RUNTIME_SOURCES + GENERATED_SOURCES,
                model_description=model_description_xml(params, variables, options, guid))
    sha = hashlib.sha256(out.read_bytes()).hexdigest()
    return BuildResult(path=out, guid=guid, sha256=sha)


def default_fmu_path(params: TruckParameters) -> Path:
    return BUILD_DIR / f"truck_{params.name}.fmu"


def fmu_guid(path: Path) -> str | None:
    """The GUID in an existing .fmu's modelDescription, or None if unreadable."""
    import re

    try:
        with zipfile.ZipFile(path) as zf:
            head = zf.read("modelDescription.xml")[:4096].decode("utf-8", "replace")
    except (OSError, KeyError, zipfile.BadZipFile):
        return None
    m = re.search(r'guid="([^"]+)"', head)
    return m.group(1) if m else None


def ensure_fmu(params: TruckParameters, out: Path | None = None, options: FmuOptions | None = None) -> BuildResult:
    """Build unless `out` already holds the FMU of exactly this model, parameter set and runtime."""
    options = options or FmuOptions()
    out = out or default_fmu_path(params)
    guid = compute_guid(params, fmu_variables(params, options), options)
    if out.exists() and fmu_guid(out) == guid:
        return BuildResult(path=out, guid=guid, sha256=hashlib.sha256(out.read_bytes()).hexdigest())
    return build_fmu(params, out, options)


def variant_options(name: str) -> tuple[TruckParameters, FmuOptions]:
    """Parameter set and FMU options of a variant in models/variants.py."""
    from ecoassist.models.parameters import load_parameters
    from ecoassist.models.variants import VARIANTS

    if name not in VARIANTS:
        raise BuildError(f"unknown variant {name!r}; variants: {', '.join(VARIANTS)}")
    v = VARIANTS[name]
    return load_parameters(v.params), FmuOptions(
        model_identifier=v.model_identifier,
        model_name=v.model_name,
        description=v.description,
        can_get_and_set_state=v.can_get_and_set_state,
        renames=v.renames,
        declare_mass_range=v.declares_mass_range,
    )


def variant_fmu(name: str) -> BuildResult:
    """A variant's FMU at fmu/build/<name>.fmu, built unless it is there already."""
    params, options = variant_options(name)
    return ensure_fmu(params, BUILD_DIR / f"{name}.fmu", options)
