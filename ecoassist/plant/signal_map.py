"""Signal maps: canonical signal -> FMU variable with a linear conversion (the meaning of an SSP
parameter mapping): canonical_SI = factor * fmu_value + offset.

A map is a YAML file:

    signals:
      vehicle_speed: {variable: v_veh, unit: km/h}          # factor 1/3.6 follows from the units
      wheel_torque_request: {variable: T_whl_req, unit: kN.m, factor: 1000}

Each canonical signal needs a variable of its own: two signals on one variable (or on two aliases
of one value reference) are refused. It is checked against the FMU's modelDescription when loaded:
the variable exists, its causality and type fit the signal, its declared unit is the map's, and the
factor and offset agree with the units where both are known.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import yaml
from fmpy.model_description import ModelDescription, ScalarVariable

from ecoassist.errors import SignalMapError
from ecoassist.models.units import conversion, lookup
from ecoassist.plant.signals import BY_NAME, SIGNALS, Signal

_CAUSALITY = {"input": ("input",), "output": ("output",), "parameter": ("parameter",)}
_ENTRY_KEYS = {"variable", "unit", "factor", "offset"}


@dataclass(frozen=True)
class Mapping:
    signal: str
    variable: str
    unit: str | None = None
    factor: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class SignalMap:
    entries: dict[str, Mapping]
    source: str

    @classmethod
    def load(cls, path: str | Path) -> SignalMap:
        path = Path(path)
        if not path.exists():
            raise SignalMapError(f"{path}: signal map not found")
        try:
            raw = yaml.safe_load(path.read_text(encoding="utf-8"))
        except yaml.YAMLError as exc:
            raise SignalMapError(f"{path}: not valid YAML: {' '.join(str(exc).split())}") from None
        except UnicodeDecodeError:
            raise SignalMapError(f"{path}: not a text file (not UTF-8); a signal map is YAML") from None
        except OSError as exc:
            raise SignalMapError(f"{path}: cannot read the signal map: {exc.strerror}") from None
        if not isinstance(raw, dict) or set(raw) - {"signals", "description"} or "signals" not in raw:
            raise SignalMapError(f"{path}: expected a mapping with a 'signals' key (and optionally 'description')")
        if not isinstance(raw["signals"], dict | None):
            raise SignalMapError(f"{path}: signals: expected a mapping of canonical signal -> FMU variable")
        entries: dict[str, Mapping] = {}
        for name, spec in (raw["signals"] or {}).items():
            where = f"{path}: signals.{name}"
            if name not in BY_NAME:
                raise SignalMapError(f"{where}: unknown canonical signal (known: {', '.join(BY_NAME)})")
            if isinstance(spec, str):
                spec = {"variable": spec}
            if not isinstance(spec, dict) or "variable" not in spec:
                raise SignalMapError(f"{where}: expected a variable name or {{variable, unit, factor, offset}}")
            extra = set(spec) - _ENTRY_KEYS
            if extra:
                raise SignalMapError(f"{where}: unknown key(s) {sorted(extra)}")
            entries[name] = _entry(where, name, spec)
        return cls(entries=entries, source=str(path))

    @classmethod
    def identity(cls, md: ModelDescription) -> SignalMap:
        """The map of an FMU whose variables carry the canonical names (our own FMUs)."""
        names = {v.name for v in md.modelVariables}
        entries = {
            s.name: Mapping(s.name, s.name, s.unit)
            for s in SIGNALS
            if s.name in names
        }
        return cls(entries=entries, source="<canonical names>")

    def resolve(self, md: ModelDescription, fmu_path: str | Path) -> dict[str, ScalarVariable]:
        """Check the map against a model description; returns canonical name -> FMU variable."""
        where = f"{fmu_path} with map {self.source}"
        by_name = {v.name: v for v in md.modelVariables}
        resolved: dict[str, ScalarVariable] = {}
        for sig in SIGNALS:
            m = self.entries.get(sig.name)
            if m is None:
                if sig.required:
                    raise SignalMapError(f"{where}: required signal {sig.name!r} is not mapped")
                continue
            var = by_name.get(m.variable)
            if var is None:
                raise SignalMapError(f"{where}: {sig.name} -> {m.variable!r}: no such variable in the FMU")
            _check_variable(where, sig, m, var)
            resolved[sig.name] = var
        # one variable, or aliases (variables sharing a type and value reference), are one value: two signals
        # on it are ambiguous (an input would be overwritten, an output read twice under two meanings)
        _refuse_shared(where, {n: (v.name, v.name) for n, v in resolved.items()})
        _refuse_shared(where, {n: ((v.type, v.valueReference), v.name) for n, v in resolved.items()})
        return resolved


def _refuse_shared(where: str, targets: dict[str, tuple[object, str]]) -> None:
    """Two canonical signals on one target (a variable, or one value reference) make the plant ambiguous.
    `targets`: signal -> (the target's identity, the variable's name)."""
    first: dict[object, tuple[str, str]] = {}
    for name, (key, var) in targets.items():
        if key in first:
            other, other_var = first[key]
            shown = (f"FMU variable {var!r}" if other_var == var else
                     f"FMU variables {other_var!r} and {var!r}, which share {key[0]} valueReference {key[1]}")
            raise SignalMapError(f"{where}: signals {other} and {name} both map to {shown}; each canonical signal "
                                 "needs a variable of its own")
        first[key] = (name, var)


def _entry(where: str, name: str, spec: dict) -> Mapping:
    sig = BY_NAME[name]
    unit = spec.get("unit")
    try:
        factor = float(spec["factor"]) if "factor" in spec else None
        offset = float(spec.get("offset", 0.0))
    except (TypeError, ValueError):
        raise SignalMapError(f"{where}: factor and offset must be numbers") from None
    if sig.type != "Real":
        if unit is not None or factor not in (None, 1.0) or offset != 0.0:
            raise SignalMapError(f"{where}: {sig.type} signals take no unit or conversion")
        return Mapping(name, str(spec["variable"]))
    if unit is not None and sig.unit is not None and lookup(unit) is not None:
        try:
            f_units, o_units = conversion(unit, sig.unit)
        except ValueError:
            raise SignalMapError(f"{where}: unit {unit!r} cannot express {name} in {sig.unit}") from None
        if factor is None:
            factor, offset = f_units, (offset if "offset" in spec else o_units)
        if not (math.isclose(factor, f_units, rel_tol=1e-9) and math.isclose(offset, o_units, abs_tol=1e-9)):
            raise SignalMapError(
                f"{where}: inconsistent units: {unit} -> {sig.unit} needs factor {f_units:.9g}, offset "
                f"{o_units:.9g}; the map gives factor {factor:.9g}, offset {offset:.9g}"
            )
    elif unit is not None and lookup(unit) is None and factor is None:
        raise SignalMapError(f"{where}: unit {unit!r} is not known; give its factor and offset to {sig.unit}")
    if factor is None:
        factor = 1.0
    if factor == 0.0 or not math.isfinite(factor) or not math.isfinite(offset):
        raise SignalMapError(f"{where}: factor must be finite and non-zero, offset finite")
    return Mapping(name, str(spec["variable"]), unit, factor, offset)


def _check_variable(where: str, sig: Signal, m: Mapping, var: ScalarVariable) -> None:
    label = f"{where}: {sig.name} -> {var.name}"
    if var.causality not in _CAUSALITY[sig.kind]:
        raise SignalMapError(f"{label}: causality is {var.causality!r}, {sig.kind!r} is needed")
    if sig.kind == "parameter" and var.variability not in ("tunable", "fixed"):
        raise SignalMapError(f"{label}: variability {var.variability!r} for a parameter")
    if var.type != sig.type:
        raise SignalMapError(f"{label}: type is {var.type}, {sig.type} is needed")
    if sig.type == "Real":
        declared = var.unit or (var.declaredType.unit if var.declaredType is not None else None)
        expected = m.unit if m.unit is not None else sig.unit
        if declared is not None and expected is not None and declared != expected:
            raise SignalMapError(f"{label}: the FMU declares unit {declared!r}, the map says {expected!r}")
