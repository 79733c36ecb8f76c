from __future__ import annotations

import pytest
import yaml

from ecoassist.models.engine import RPM_TO_RADPS
from ecoassist.models.parameters import ParameterError, load_parameters
from ecoassist.models.truck import TruckModel


def test_paper_set_is_table_1_exactly():
    p = load_parameters("paper")
    v = p.vehicle
    assert (v.mass_min_kg, v.mass_max_kg, v.mass_kg) == (5000, 10000, 7500)
    assert (v.frontal_area_m2, v.drag_coefficient, v.wheel_radius_m, v.rolling_resistance) == (7.71, 0.08, 0.498, 0.015)
    assert p.sensor.radar_range_m == 350
    assert p.transmission.final_drive_ratio == 4.33 and p.n_gears == 10
    assert load_parameters("realistic").vehicle.drag_coefficient == 0.63


def _write(tmp_path, mutate):
    raw = yaml.safe_load(open("models/params/paper.yaml"))
    mutate(raw)
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(raw))
    return p


def test_unknown_key_is_named(tmp_path):
    p = _write(tmp_path, lambda r: r["vehicle"].update(colour="red"))
    with pytest.raises(ParameterError, match=r"bad\.yaml: vehicle\.colour: unknown key"):
        load_parameters(p)


def test_out_of_range_value_is_named(tmp_path):
    p = _write(tmp_path, lambda r: r["vehicle"].update(mass_kg=12000))
    with pytest.raises(ParameterError, match=r"bad\.yaml: vehicle: .*mass_kg=12000"):
        load_parameters(p)
    p = _write(tmp_path, lambda r: r["transmission"].update(efficiency=1.5))
    with pytest.raises(ParameterError, match=r"transmission\.efficiency"):
        load_parameters(p)


def test_unknown_set():
    with pytest.raises(ParameterError, match="unknown parameter set 'fast'"):
        load_parameters("fast")


def test_fuel_map_resampling_reproduces_the_measured_points():
    import numpy as np

    model = TruckModel.from_parameters(load_parameters("paper"))
    pts = np.loadtxt("models/data/engine/vecto_generic_175kW_fuelmap.csv", delimiter=",", skiprows=1)
    on_grid = pts[np.isin(pts[:, 1], model.maps.grid_torque_nm) & (pts[:, 2] > 0)]
    assert len(on_grid) > 10
    for rpm, nm, gph in on_grid:
        assert float(model.fuel_map(rpm * RPM_TO_RADPS, nm)) == pytest.approx(gph / 3600, rel=1e-12)
    # min BSFC of the map: 191 g/kWh at 1600 rpm, 956 N·m
    w = 1600 * RPM_TO_RADPS
    bsfc = float(model.fuel_map(w, 956.0)) * 3600 / (956.0 * w / 1000)
    assert bsfc == pytest.approx(191, abs=1.5)
