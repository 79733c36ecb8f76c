"""The assistant FMU's modelDescription.xml, from the interface table (interface.py)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

from ecoassist import __version__
from ecoassist.deploy.interface import Variable
from ecoassist.models.units import UNITS

MODEL_IDENTIFIER = "ecoassist_assistant"
SOURCE_FILES = ("fmi2_assistant.c", "assistant.c", "ecbf.c")


def _fmt(v: Variable) -> str:
    if v.type == "Boolean":
        return "true" if v.start else "false"
    if v.type == "Integer":
        return str(int(v.start))
    return repr(float(v.start))


def model_description_xml(table: tuple[Variable, ...], guid: str, step_s: float, description: str) -> bytes:
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": "EcoAssist assistant", "guid": guid, "description": description,
        "generationTool": f"EcoAssist {__version__}", "variableNamingConvention": "flat",
        "numberOfEventIndicators": "0",
    })
    cs = ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": MODEL_IDENTIFIER, "needsExecutionTool": "false",
        # the action hold and the baseline's dwell are counted in plant steps
        "canHandleVariableCommunicationStepSize": "false", "canInterpolateInputs": "false",
        "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canNotUseMemoryManagementFunctions": "false",
        "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true", "providesDirectionalDerivative": "false",
    })
    files = ET.SubElement(cs, "SourceFiles")
    for name in SOURCE_FILES:
        ET.SubElement(files, "File", {"name": name})
    ud = ET.SubElement(root, "UnitDefinitions")
    for u in sorted({v.unit for v in table if v.unit}):
        unit = UNITS[u]
        el = ET.SubElement(ud, "Unit", {"name": u})
        attrs = {k: str(e) for k, e in unit.exponents} or ({"rad": "1"} if u == "rad" else {})
        if unit.factor != 1.0:
            attrs["factor"] = repr(unit.factor)
        ET.SubElement(el, "BaseUnit", attrs)
    ET.SubElement(root, "DefaultExperiment", {"startTime": "0.0", "stepSize": repr(float(step_s))})
    mv = ET.SubElement(root, "ModelVariables")
    counters = {"Real": 0, "Integer": 0, "Boolean": 0}
    outputs = []
    for index, v in enumerate(table, start=1):
        vr = counters[v.type]
        counters[v.type] += 1
        variability = "fixed" if v.causality == "parameter" else "discrete" if v.type != "Real" or \
            v.causality == "output" else "continuous"
        attrs = {"name": v.name, "valueReference": str(vr), "description": v.description,
                 "causality": v.causality, "variability": variability}
        if v.causality == "parameter":
            attrs["initial"] = "exact"
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        t_attrs = {"unit": v.unit} if v.type == "Real" and v.unit else {}
        if v.causality != "output":
            t_attrs["start"] = _fmt(v)
        if v.min is not None:
            t_attrs["min"] = str(v.min)
        if v.max is not None:
            t_attrs["max"] = str(v.max)
        ET.SubElement(sv, v.type, t_attrs)
        if v.causality == "output":
            outputs.append(index)
    ms = ET.SubElement(root, "ModelStructure")
    out_el = ET.SubElement(ms, "Outputs")
    for i in outputs:  # outputs change in doStep only (the command for the step): no input reaches them directly
        ET.SubElement(out_el, "Unknown", {"index": str(i), "dependencies": ""})
    init_el = ET.SubElement(ms, "InitialUnknowns")
    for i in outputs:
        ET.SubElement(init_el, "Unknown", {"index": str(i)})
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"
