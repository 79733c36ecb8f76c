"""The bound's array powertrain is the symbolic truck's (models/truck.py), point for point."""

import numpy as np

from ecoassist.bound.powertrain import ArrayPowertrain
from ecoassist.models.parameters import load_parameters
from ecoassist.models.truck import TruckModel, param_values


def test_array_powertrain_matches_casadi_model():
    model = TruckModel.from_parameters(load_parameters("paper"))
    pt = ArrayPowertrain.of(model, 7500.0, 0.01)
    rng = np.random.default_rng(0)
    n = 400
    v = rng.uniform(0, 30, n)
    g = rng.integers(0, pt.n_gears, n)
    torque = rng.uniform(-40000, 30000, n)
    engaged = rng.uniform(size=n) < 0.7
    p = param_values(model.params, 7500.0)
    for k in range(n):
        u = [torque[k], 0.01, pt.ratios[g[k]], float(engaged[k]), float(g[k] + 1 <= pt.launch_gear_max)]
        y = np.asarray(model.outputs([v[k], 0, 0], u, p)).ravel()
        fuel = pt.fuel_rate(v[k:k + 1], g[k:k + 1], torque[k:k + 1], bool(engaged[k]))[0]
        assert abs(fuel - y[4]) < 1e-9, (k, fuel, y[4])
        t_max = pt.max_traction(v[k:k + 1], g[k:k + 1])[0]
        drives = pt.max_traction(np.array([v[k]]), np.array([g[k]]))[0] > 0
        assert abs(t_max - (y[3] * pt.ratios[g[k]] * pt.eta if drives else 0.0)) < 1e-6
        if engaged[k] and torque[k] <= t_max and torque[k] >= -pt.brake_limit_nm:
            assert abs(y[5] - torque[k]) < 1e-6  # a request within the limits is delivered
    a = pt.accel_of_torque(v, torque)
    assert np.allclose(pt.torque_of_accel(v, a), torque)
