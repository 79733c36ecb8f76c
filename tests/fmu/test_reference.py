"""The FMU's generated C against a CasADi (CVODES) integration of the same symbolic model."""

from __future__ import annotations

import numpy as np

from ecoassist.plant import FmuPlant
from ecoassist.plant.reference import ReferencePlant
from ecoassist.world.cycles import load_cycle

# RK4 at 25 ms against CVODES at rtol 1e-10, over the first 300 s of FTP-75 with a tracking
# controller, shifts, launches, braking to standstill and a grade profile: measured 6.5e-4 m/s,
# 0.14 m of 2.0 km, fuel 1e-5 relative. RK4 is 4th order on smooth stretches, but the torque limits,
# shifts and standstill are kinks where one step is locally first order, hence these bounds.
SPEED_TOL_MPS = 1e-3
DISTANCE_TOL_REL = 2e-4
FUEL_TOL_REL = 1e-4


def _inputs(fmu: FmuPlant, ratios: np.ndarray, n: int) -> list[tuple[float, int, float]]:
    cyc = load_cycle("ftp75").resample(0.1)
    o = fmu.reset(vehicle_mass=7500.0)
    out = []
    for k in range(n):
        torque = 7500 * 0.498 * (1.5 * (cyc.speed_mps[k + 1] - o.vehicle_speed) + 0.3)
        gear = next((g for g in range(10, 0, -1) if o.vehicle_speed / 0.498 * ratios[g - 1] >= 115.0), 1)
        grade = 0.02 * np.sin(k / 400.0)
        out.append((torque, gear, grade))
        o = fmu.step(torque, gear, grade)
    return out


def test_fmu_matches_casadi_reference_integration(truck_fmu, paper_params):
    ref = ReferencePlant(paper_params)
    with FmuPlant(truck_fmu) as fmu:
        inputs = _inputs(fmu, ref.model.total_ratios(), 3000)
        fmu.reset(vehicle_mass=7500.0)
        ref.reset(vehicle_mass=7500.0)
        dv = dd = 0.0
        shifts = 0
        for torque, gear, grade in inputs:
            a, b = fmu.step(torque, gear, grade), ref.step(torque, gear, grade)
            assert a.gear == b.gear and a.shift_in_progress == b.shift_in_progress
            shifts += a.shift_in_progress
            dv = max(dv, abs(a.vehicle_speed - b.vehicle_speed))
            dd = max(dd, abs(a.distance - b.distance))
        assert shifts > 50
        assert dv < SPEED_TOL_MPS and dd < DISTANCE_TOL_REL * b.distance
        assert abs(a.fuel_mass - b.fuel_mass) < FUEL_TOL_REL * b.fuel_mass


def test_fmu_matches_reference_through_the_launch_gear_rule(truck_fmu, paper_params):
    """Slowing to a stop in 7th (the clutch opens below its lock speed), a launch attempt in 7th that
    moves nothing, a refused upshift, downshifts to 4th and the launch: FMU and reference agree on
    gears, flags, speed and torque."""
    ref = ReferencePlant(paper_params)
    with FmuPlant(truck_fmu) as fmu:
        o, plan, gear = fmu.reset(vehicle_mass=7500.0), [], 1
        while not (o.gear == 7 and o.vehicle_speed > 5.0):  # up through the gears at 1500 rpm
            if gear < 7 and o.engine_speed > 157.0 and not o.shift_in_progress:
                gear += 1
            plan.append((6000.0, gear))
            o = fmu.step(*plan[-1])
            assert len(plan) < 1000
        plan += [(-4000.0, 7)] * 120 + [(1e6, 7)] * 10 + [(1e6, 9)] * 2  # stop in 7th, try to launch, upshift
        plan += [(1e6, 6)] * 12 + [(1e6, 5)] * 12 + [(1e6, 4)] * 40  # down to the launch gear
        fmu.reset(vehicle_mass=7500.0)
        ref.reset(vehicle_mass=7500.0)
        opened = launched = refused = False
        for torque, gear in plan:
            a, b = fmu.step(torque, gear), ref.step(torque, gear)
            assert (a.gear, a.shift_in_progress, a.gear_refused) == (b.gear, b.shift_in_progress, b.gear_refused)
            assert abs(a.vehicle_speed - b.vehicle_speed) < SPEED_TOL_MPS
            assert abs(a.wheel_torque - b.wheel_torque) < 1.0
            opened |= a.gear == 7 and torque > 0 and a.wheel_torque == 0.0 and not a.shift_in_progress
            launched |= a.gear == 4 and a.vehicle_speed > 0.5
            refused |= a.gear_refused
        assert opened and launched and refused
