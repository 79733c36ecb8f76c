"""The SSP 1.0 package: writing one (`SystemStructure.ssd`, the FMUs under `resources/`, the start values in
`resources/parameters.ssv`) and reading one back into plain values for the master.

Connectors are written from each FMU's modelDescription (type, unit), so the SSD cannot disagree with
the FMUs it names. The parameter set is bound at the system level with hierarchical names
(`Plant.vehicle_mass`), as SSP 1.0 defines them; it may also set the start value of an input
(`Assistant.mass`, a constant of the episode).
"""

from __future__ import annotations

import io
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from fmpy import read_model_description

from ecoassist.errors import EcoAssistError
from ecoassist.io import write_atomic
from ecoassist.models.units import UNITS

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)
SSD_NAME = "SystemStructure.ssd"
SSV_NAME = "resources/parameters.ssv"
FMU_TYPE = "application/x-fmu-sharedlibrary"
ZIP_DATE = (2020, 1, 1, 0, 0, 0)
_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


class SspError(EcoAssistError):
    """An SSP package that cannot be written or read; the message names the file and the problem."""


@dataclass(frozen=True)
class Connector:
    name: str
    kind: str  # input, output, parameter
    type: str  # Real, Integer, Boolean
    unit: str | None = None


@dataclass(frozen=True)
class Component:
    name: str
    source: str  # the FMU inside the package, e.g. resources/plant.fmu
    connectors: tuple[Connector, ...]


@dataclass(frozen=True)
class Connection:
    start_element: str
    start_connector: str
    end_element: str
    end_connector: str


@dataclass(frozen=True)
class UnitDef:
    """A unit of the SSD's Units: SI base-unit exponents and the affine map si = factor * value + offset."""

    exponents: tuple[tuple[str, int], ...]
    factor: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class SystemStructure:
    name: str
    components: tuple[Component, ...]  # in the SSD's element order: the master's Gauss-Seidel order
    connections: tuple[Connection, ...]
    parameters: dict[str, float | int | bool]  # hierarchical name -> value
    start_s: float
    stop_s: float | None
    units: dict[str, UnitDef] = field(default_factory=dict)


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _fmt(value: float | int | bool) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value) if isinstance(value, int) else repr(float(value))


def _base_unit_attrs(exponents: dict[str, int], factor: float, offset: float) -> dict[str, str]:
    attrs = {k: str(e) for k, e in exponents.items() if e}
    if factor != 1.0:
        attrs["factor"] = repr(factor)
    if offset != 0.0:
        attrs["offset"] = repr(offset)
    return attrs


def _known_unit(name: str) -> dict[str, str]:
    unit = UNITS.get(name)
    if unit is None:
        raise SspError(f"unit {name!r} is neither defined by the FMU nor in models/units.py")
    return _base_unit_attrs(dict(unit.exponents), unit.factor, unit.offset)


def _connectors(fmu: Path, parameters: set[str]) -> tuple[tuple[Connector, ...], dict[str, dict[str, str]]]:
    """The connectors of an FMU (its inputs, outputs and the parameters named) and their units' base units."""
    md = read_model_description(str(fmu), validate=False)
    conns = []
    for v in md.modelVariables:
        kind = v.causality if v.causality in ("input", "output") else "parameter" if v.name in parameters else None
        if kind is not None:
            conns.append(Connector(v.name, kind, v.type, v.unit if v.type == "Real" else None))
    units = {u.name: _base_unit_attrs({k: getattr(u.baseUnit, k) for k in _BASE_UNITS}, u.baseUnit.factor,
                                      u.baseUnit.offset)
             for u in md.unitDefinitions if u.baseUnit is not None}
    return tuple(conns), units


# a component: its name and its FMU, or (before one exists) its name and its connectors
ComponentSpec = tuple[str, Path] | tuple[str, tuple[Connector, ...]]


def _source(comp_name: str, what: Path | tuple[Connector, ...]) -> str:
    return f"resources/{what.name}" if isinstance(what, Path) else f"resources/{comp_name.lower()}.fmu"


def system_structure_xml(name: str, components: list[ComponentSpec], connections: list[Connection],
                         parameters: dict[str, float | int | bool], stop_s: float, description: str = "") -> bytes:
    """The SSD text for components in Gauss-Seidel order, connected as given, with the parameter set
    bound at the system level. A component given by its connectors only is written with the source its
    FMU will have (resources/<name>.fmu); the package then needs a stand-in for it to run."""
    per_component = {n: {p.split(".", 1)[1] for p in parameters if p.split(".", 1)[0] == n} for n, _ in components}
    unknown = [p for p in parameters if p.split(".", 1)[0] not in per_component]
    if unknown:
        raise SspError(f"{name}: parameters of no component: {', '.join(unknown)}")
    root = ET.Element(_q("ssd", "SystemStructureDescription"),
                      {"version": "1.0", "name": name, "generationTool": "EcoAssist"})
    system = ET.SubElement(root, _q("ssd", "System"), {"name": name, "description": description})
    # a System is an element: its ParameterBindings come before its Elements (the XSD's sequence)
    bindings = ET.SubElement(system, _q("ssd", "ParameterBindings"))
    ET.SubElement(bindings, _q("ssd", "ParameterBinding"), {"source": SSV_NAME})
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    all_units: dict = {}
    known: dict[tuple[str, str], Connector] = {}
    for comp_name, what in components:
        if isinstance(what, Path):
            conns, units = _connectors(what, per_component[comp_name])
        else:
            conns, units = what, {c.unit: _known_unit(c.unit) for c in what if c.unit}
        missing = per_component[comp_name] - {c.name for c in conns if c.kind in ("parameter", "input")}
        if missing:
            raise SspError(f"{what}: no parameter or input named {', '.join(sorted(missing))} for {comp_name}")
        el = ET.SubElement(elements, _q("ssd", "Component"),
                           {"name": comp_name, "type": FMU_TYPE, "source": _source(comp_name, what)})
        cel = ET.SubElement(el, _q("ssd", "Connectors"))
        for c in conns:
            known[(comp_name, c.name)] = c
            ce = ET.SubElement(cel, _q("ssd", "Connector"), {"name": c.name, "kind": c.kind})
            ET.SubElement(ce, _q("ssc", c.type), {"unit": c.unit} if c.unit else {})
            if c.unit:
                all_units[c.unit] = units[c.unit] if c.unit in units else _known_unit(c.unit)
    cons = ET.SubElement(system, _q("ssd", "Connections"))
    for k in connections:
        a, b = known.get((k.start_element, k.start_connector)), known.get((k.end_element, k.end_connector))
        if a is None or b is None or a.kind != "output" or b.kind != "input" or a.type != b.type:
            raise SspError(f"{name}: connection {k.start_element}.{k.start_connector} -> {k.end_element}."
                           f"{k.end_connector} is not from an output to an input of the same type")
        ET.SubElement(cons, _q("ssd", "Connection"), {
            "startElement": k.start_element, "startConnector": k.start_connector,
            "endElement": k.end_element, "endConnector": k.end_connector})
    if all_units:
        uel = ET.SubElement(root, _q("ssd", "Units"))
        for uname in sorted(all_units):
            u = ET.SubElement(uel, _q("ssc", "Unit"), {"name": uname})
            ET.SubElement(u, _q("ssc", "BaseUnit"), all_units[uname])
    ET.SubElement(root, _q("ssd", "DefaultExperiment"), {"startTime": "0.0", "stopTime": repr(float(stop_s))})
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def parameter_values_xml(name: str, parameters: dict[str, float | int | bool]) -> bytes:
    root = ET.Element(_q("ssv", "ParameterSet"), {"version": "1.0", "name": name})
    params = ET.SubElement(root, _q("ssv", "Parameters"))
    for pname, value in parameters.items():
        p = ET.SubElement(params, _q("ssv", "Parameter"), {"name": pname})
        kind = "Boolean" if isinstance(value, bool) else "Integer" if isinstance(value, int) else "Real"
        ET.SubElement(p, _q("ssv", kind), {"value": _fmt(value)})
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def write_ssp(out: Path, name: str, components: list[ComponentSpec], connections: list[Connection],
              parameters: dict[str, float | int | bool], stop_s: float, description: str = "") -> None:
    """The .ssp zip (deterministic, written atomically): SystemStructure.ssd, resources/*.fmu and the SSV."""
    files = {SSD_NAME: system_structure_xml(name, components, connections, parameters, stop_s, description),
             SSV_NAME: parameter_values_xml(name, parameters)}
    sources = [_source(n, w) for n, w in components]
    if len(set(sources)) != len(sources):
        raise SspError(f"{out}: two components would be stored as the same file ({', '.join(sources)}); rename one")
    for comp_name, what in components:
        if isinstance(what, Path):
            files[_source(comp_name, what)] = what.read_bytes()

    def write(fh) -> None:
        with zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED) as zf:
            for arc in sorted(files):
                info = zipfile.ZipInfo(arc, ZIP_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, files[arc])

    write_atomic(out, write)


# --- reading ------------------------------------------------------------------------------------------


def _value(el: ET.Element, where: str) -> float | int | bool:
    kind = el.tag.split("}")[-1]
    text = el.get("value")
    try:
        if kind == "Real":
            return float(text)
        if kind == "Integer":
            return int(text)
        if kind == "Boolean":
            if text not in ("true", "false", "1", "0"):
                raise ValueError(text)
            return text in ("true", "1")
    except (TypeError, ValueError):
        raise SspError(f"{where}: {kind} value {text!r} is not one") from None
    raise SspError(f"{where}: parameter type {kind} is not supported (Real, Integer, Boolean)")


def _parse(data: bytes, where: str) -> ET.Element:
    try:
        return ET.fromstring(data)
    except ET.ParseError as e:
        raise SspError(f"{where}: not XML ({e})") from None


def _parameter_set(root: ET.Element, where: str) -> dict[str, float | int | bool]:
    out = {}
    for p in root.findall("ssv:Parameters/ssv:Parameter", NS):
        children = list(p)
        if not children or not p.get("name"):
            raise SspError(f"{where}: a parameter without a name or a value")
        out[p.get("name")] = _value(children[0], f"{where}: {p.get('name')}")
    return out


def read_ssp(path: Path) -> tuple[SystemStructure, zipfile.ZipFile]:
    """The system of a flat SSP (FMU components in one system) and the open archive it came from."""
    try:
        zf = zipfile.ZipFile(path)
        ssd = zf.read(SSD_NAME)
    except (OSError, zipfile.BadZipFile, KeyError) as e:
        raise SspError(f"{path}: not an SSP package with {SSD_NAME} ({e})") from None
    root = _parse(ssd, f"{path}:{SSD_NAME}")
    if root.tag != _q("ssd", "SystemStructureDescription") or root.get("version") != "1.0":
        raise SspError(f"{path}: {SSD_NAME} is not an SSP 1.0 SystemStructureDescription")
    system = root.find("ssd:System", NS)
    if system is None:
        raise SspError(f"{path}: {SSD_NAME} has no System")
    components = []
    for el in system.findall("ssd:Elements/*", NS):
        if el.tag != _q("ssd", "Component") or el.get("type", FMU_TYPE) != FMU_TYPE:
            raise SspError(f"{path}: element {el.get('name')!r} is not an FMU component (nested systems and "
                           "signal dictionaries are not supported)")
        conns = tuple(
            Connector(c.get("name"), c.get("kind"), next(iter(c)).tag.split("}")[-1] if len(c) else "Real",
                      next(iter(c)).get("unit") if len(c) else None)
            for c in el.findall("ssd:Connectors/ssd:Connector", NS))
        components.append(Component(el.get("name"), el.get("source"), conns))
    connections = tuple(Connection(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
                                   c.get("endConnector")) for c in system.findall("ssd:Connections/ssd:Connection", NS))
    parameters: dict[str, float | int | bool] = {}
    for b in system.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        prefix = b.get("prefix", "")
        if b.get("source"):
            src = b.get("source")
            try:
                values = _parameter_set(_parse(zf.read(src), f"{path}:{src}"), f"{path}:{src}")
            except KeyError:
                raise SspError(f"{path}: the parameter binding's source {src} is not in the package") from None
        else:
            ps = b.find("ssd:ParameterValues/ssv:ParameterSet", NS)
            values = {} if ps is None else _parameter_set(ps, f"{path}:{SSD_NAME}")
        parameters.update({prefix + k: v for k, v in values.items()})  # later bindings take priority
    units = {}
    for u in root.findall("ssd:Units/ssc:Unit", NS):
        b = u.find("ssc:BaseUnit", NS)
        attrs = {} if b is None else dict(b.attrib)
        try:
            units[u.get("name")] = UnitDef(
                tuple(sorted((k, int(attrs[k])) for k in _BASE_UNITS if int(attrs.get(k, 0)))),
                float(attrs.get("factor", 1.0)), float(attrs.get("offset", 0.0)))
        except ValueError:
            raise SspError(f"{path}: unit {u.get('name')!r} has a malformed BaseUnit") from None
    exp = root.find("ssd:DefaultExperiment", NS)
    start = float(exp.get("startTime", 0.0)) if exp is not None else 0.0
    stop = float(exp.get("stopTime")) if exp is not None and exp.get("stopTime") else None
    return SystemStructure(system.get("name", root.get("name")), tuple(components), connections, parameters,
                           start, stop, units), zf


def validate_ssd(path: Path) -> list[str]:
    """The SSP 1.0 XSD's complaints about the package's SSD and SSV files ([] when valid), against the
    schema files fmpy ships (fmpy/ssp/schema)."""
    import fmpy
    from lxml import etree

    schema_dir = Path(fmpy.__file__).parent / "ssp" / "schema"
    errors = []
    with zipfile.ZipFile(path) as zf:
        for arc, xsd in ((SSD_NAME, "SystemStructureDescription.xsd"),
                         *((n, "SystemStructureParameterValues.xsd") for n in zf.namelist() if n.endswith(".ssv"))):
            schema = etree.XMLSchema(file=str(schema_dir / xsd))
            doc = etree.parse(io.BytesIO(zf.read(arc)))
            if not schema.validate(doc):
                errors += [f"{arc}:{e.line}: {e.message}" for e in schema.error_log]
    return errors

