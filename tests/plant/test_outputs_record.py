"""The plant-outputs record: its fields are the signal table's outputs in the table's order, and a plant
fills each field from the FMU variable mapped to that signal (read here independently, by value
reference), whichever way it builds the record."""

from __future__ import annotations

from typing import get_type_hints

import pytest

from ecoassist.fmu.builder import variant_fmu
from ecoassist.models.signal_maps import OEM_DEMO_MAP
from ecoassist.plant import FmuPlant, PlantOutputs
from ecoassist.plant.signals import SIGNALS

INPUTS = [(4000.0 if k < 120 else -3000.0, 1 + min(k // 30, 3)) for k in range(160)]


def test_the_record_is_the_tables_outputs_in_the_tables_order():
    outputs = [s for s in SIGNALS if s.kind == "output"]
    assert PlantOutputs._fields == tuple(s.name for s in outputs)
    python_type = {"Real": float, "Integer": int, "Boolean": bool}
    hints = get_type_hints(PlantOutputs)
    for s in outputs:
        assert hints[s.name] == (python_type[s.type] | None if s.absent == "none" else python_type[s.type]), s.name


def test_as_dict_leaves_out_absent_outputs_only():
    o = PlantOutputs(*range(len(PlantOutputs._fields)))._replace(engine_torque=None, gear_refused=False)
    d = o.as_dict()
    assert list(d) == [n for n in PlantOutputs._fields if n != "engine_torque"] and d["gear_refused"] is False


def _fmu_values(plant: FmuPlant) -> dict[str, float | int | bool]:
    """Every mapped output, read by its own variable's value reference, in canonical units."""
    fmu, values = plant._fmu, {}
    for name in PlantOutputs._fields:
        var = plant._vars.get(name)
        if var is None:
            continue
        get = {"Real": fmu.getReal, "Integer": fmu.getInteger, "Boolean": fmu.getBoolean}[var.type]
        raw = get([var.valueReference])[0]
        m = plant.signal_map.entries[name]
        if var.type == "Real":
            values[name] = raw * m.factor + m.offset
        else:
            values[name] = int(raw) if var.type == "Integer" else bool(raw)
    return values


@pytest.fixture(scope="module")
def oem_fmu():
    return variant_fmu("oem_demo").path


@pytest.mark.parametrize("which", ["truck", "oem"])
def test_each_field_holds_the_variable_mapped_to_its_signal(which, truck_fmu, oem_fmu):
    """The truck's record is its output buffers as they are; the OEM's is converted field by field."""
    fmu, smap = (truck_fmu, None) if which == "truck" else (oem_fmu, OEM_DEMO_MAP)
    with FmuPlant(fmu, smap) as plant:
        plant.reset(vehicle_mass=7500.0)
        seen = set()
        for torque, gear in INPUTS:
            o = plant.step(torque, gear)
            fmu_values = _fmu_values(plant)
            assert set(fmu_values) == set(PlantOutputs._fields)
            for name, value in fmu_values.items():
                assert getattr(o, name) == value and type(getattr(o, name)) is type(value), name
            seen.add((o.gear, o.shift_in_progress))
        assert len(seen) > 4  # several gears, shifting and not


def test_a_plant_without_some_outputs_fills_the_others_as_one_with_all(truck_fmu, tmp_path):
    """Leaving optional outputs unmapped changes only those fields (derived, False or None)."""
    m = tmp_path / "partial.yaml"
    left_out = {"distance", "engine_max_torque", "gear_refused"}
    m.write_text("signals:\n" + "".join(f"  {s.name}: {s.name}\n" for s in SIGNALS if s.name not in left_out))
    with FmuPlant(truck_fmu) as full, FmuPlant(truck_fmu, m) as part:
        for plant in (full, part):
            plant.reset(vehicle_mass=7500.0)
        for torque, gear in INPUTS:
            a, b = full.step(torque, gear), part.step(torque, gear)
            assert a._replace(distance=None, engine_max_torque=None, gear_refused=None) == b._replace(
                distance=None, engine_max_torque=None, gear_refused=None)
            assert b.engine_max_torque is None and b.gear_refused is False
            assert b.distance == pytest.approx(a.distance, rel=0.01, abs=0.05)
