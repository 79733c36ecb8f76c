"""A second, independent master: libcosim runs the plant FMU to fmpy's results, and the runtime's
initialization edge cases that masters differ on (a repeated setup, outputs read in initialization).

The masters are compared for exact equality: both call the same binary with the same doubles in the
same order (libcosim's override and its connections copy values, and the FMU keeps time as a count
of its own steps, so the communication point's rounding never enters the arithmetic). Any difference
is a difference in what the master did, which is what these tests are for.
"""

from __future__ import annotations

import ctypes
import dataclasses
import shutil

import numpy as np
import pytest
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2OK,
    fmi2Warning,
)
from fmpy.logging import addLoggerProxy

from tests.fmu.cosim_harness import CoSimSystem, MasterFailed, run_fmpy, run_libcosim

pytest.importorskip("libcosimpy", reason="libcosimpy (the dev extra) is not installed: no second master to compare")

N = 300  # 30 s at the FMU's 0.1 s step
OUTPUTS = ("vehicle_speed", "distance", "fuel_mass", "gear", "shift_in_progress")


def _assert_same(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


@pytest.mark.parametrize(
    "torque, gears",
    [
        (np.full(N, 4000.0), np.ones(N, dtype=int)),  # the case: 30 s of 4 kN·m
        (np.linspace(0.0, 6000.0, N), 1 + np.minimum(np.arange(N) // 50, 5)),  # a ramp and upshifts
    ],
    ids=["constant", "ramped"],
)
def test_libcosim_runs_the_plant_with_start_values_to_fmpys_result(truck_fmu, tmp_path, torque, gears):
    system = CoSimSystem(
        fmus={"truck": truck_fmu}, step_size=0.1, n_steps=N,
        outputs=[f"truck.{o}" for o in OUTPUTS],
        start_values={"truck.vehicle_mass": 9000.0, "truck.initial_speed": 5.0, "truck.initial_gear": 2},
        inputs={"truck.wheel_torque_request": torque, "truck.gear_request": gears},
    )  # fmt: skip
    by_libcosim, by_fmpy = run_libcosim(system, tmp_path), run_fmpy(system)
    _assert_same(by_libcosim, by_fmpy)
    # the start values took effect (not two masters agreeing on the defaults)
    assert by_fmpy["truck.vehicle_speed"][0] == pytest.approx(5.0, abs=0.2)
    assert by_fmpy["truck.distance"][-1] > 100.0 and by_fmpy["truck.fuel_mass"][-1] > 10.0
    default_mass = run_fmpy(dataclasses.replace(system, start_values={"truck.initial_speed": 5.0}))
    assert not np.array_equal(default_mass["truck.distance"], by_fmpy["truck.distance"])


def test_libcosim_runs_the_oem_variant_to_fmpys_result(tmp_path):
    """The OEM stand-in (other names and units, 6 gears, no FMU state): nothing here is tied to our truck."""
    from ecoassist.fmu.builder import variant_fmu

    oem = variant_fmu("oem_demo").path
    system = CoSimSystem(
        fmus={"oem": oem}, step_size=0.1, n_steps=N,
        outputs=["oem.VehSpd", "oem.Odometer", "oem.FuelUsed", "oem.GearAct", "oem.ShiftActv"],
        start_values={"oem.VehMass": 9.0, "oem.initial_speed": 5.0, "oem.initial_gear": 2},
        inputs={"oem.TqWhlReq": np.linspace(0.0, 6.0, N), "oem.GearReq": 1 + np.minimum(np.arange(N) // 60, 4)},
    )  # fmt: skip
    by_libcosim, by_fmpy = run_libcosim(system, tmp_path), run_fmpy(system)
    _assert_same(by_libcosim, by_fmpy)
    assert by_fmpy["oem.VehSpd"][0] == pytest.approx(18.0, abs=1.0)  # km/h: the 5 m/s start value
    assert by_fmpy["oem.GearAct"].max() >= 4


def test_libcosim_runs_connected_fmus_to_fmpys_result(truck_fmu, tmp_path):
    """Two instances, the second driven by the first's realized wheel torque and gear (Real and Integer
    connections): the harness's connection semantics, which the plant + assistant system reuses."""
    system = CoSimSystem(
        fmus={"lead": truck_fmu, "follower": truck_fmu}, step_size=0.1, n_steps=N,
        outputs=["lead.wheel_torque", "follower.wheel_torque", "follower.vehicle_speed", "follower.gear",
                 "follower.fuel_mass"],
        connections=[("lead.wheel_torque", "follower.wheel_torque_request"), ("lead.gear", "follower.gear_request")],
        start_values={"lead.vehicle_mass": 9000.0, "lead.initial_gear": 2, "follower.initial_gear": 2},
        inputs={"lead.wheel_torque_request": np.linspace(0.0, 6000.0, N),
                "lead.gear_request": 2 + np.minimum(np.arange(N) // 60, 4)},
    )  # fmt: skip
    by_libcosim, by_fmpy = run_libcosim(system, tmp_path), run_fmpy(system)
    _assert_same(by_libcosim, by_fmpy)
    # Jacobi: over step k the follower is asked for the lead's wheel torque at t_k (realized while the
    # follower's limits do not bind, as in the first seconds of the ramp)
    lead, follower = by_fmpy["lead.wheel_torque"], by_fmpy["follower.wheel_torque"]
    np.testing.assert_array_equal(follower[1:20], lead[:19])
    assert follower[0] == 0.0 and by_fmpy["follower.vehicle_speed"][-1] > 5.0


def test_a_crash_inside_libcosim_fails_the_test_not_pytest(truck_fmu, tmp_path):
    # gear 0 is outside the FMU's range: it refuses the value and libcosim aborts the process
    system = CoSimSystem(
        fmus={"truck": truck_fmu}, step_size=0.1, n_steps=3, outputs=["truck.gear"],
        inputs={"truck.gear_request": [1, 0, 1]},
    )  # fmt: skip
    with pytest.raises(MasterFailed, match="gear_request=0 is outside"):
        run_libcosim(system, tmp_path)


# --- the runtime's initialization, called directly through fmpy -----------------------------------------


@pytest.fixture
def slave(truck_fmu):
    """The truck FMU instantiated through fmpy, its log messages collected in `slave.messages`."""
    md = read_model_description(str(truck_fmu))
    unzipped = extract(str(truck_fmu))
    messages: list[tuple[int, str]] = []
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(lambda _c, _n, status, _cat, msg: messages.append((status, msg.decode())))
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(ctypes.byref(cb))
    s = FMU2Slave(
        guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="truck"
    )
    s.instantiate(callbacks=cb)
    s.refs = {v.name: v.valueReference for v in md.modelVariables}
    s.messages = messages
    yield s
    s.freeInstance()
    shutil.rmtree(unzipped, ignore_errors=True)


def test_a_repeated_identical_setup_is_accepted_and_a_different_one_refused(slave):
    assert slave.setupExperiment(startTime=0.0, stopTime=30.0) == fmi2OK
    slave.enterInitializationMode()
    # the same arguments again: a warning with a message (fmpy raises only above fmi2Warning)
    assert slave.setupExperiment(startTime=0.0, stopTime=30.0) == fmi2Warning
    assert slave.messages[-1][0] == fmi2Warning and "repeated in initialization mode" in slave.messages[-1][1]
    for differing in [dict(startTime=1.0, stopTime=30.0), dict(startTime=0.0, stopTime=20.0),
                      dict(tolerance=1e-6, startTime=0.0, stopTime=30.0), dict(startTime=0.0)]:  # fmt: skip
        with pytest.raises(FMICallException):
            slave.setupExperiment(**differing)
        assert "differ from the first call" in slave.messages[-1][1]
    slave.exitInitializationMode()
    slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.1)  # the FMU's time still starts at 0
    with pytest.raises(FMICallException):  # once stepping, even the identical call is refused
        slave.setupExperiment(startTime=0.0, stopTime=30.0)


def test_the_other_state_machine_checks_still_hold(slave):
    with pytest.raises(FMICallException):
        slave.exitInitializationMode()  # not initializing
    slave.setupExperiment(startTime=0.0)
    slave.setupExperiment(startTime=0.0)  # before initialization a repeat is FMI's own self-transition
    slave.enterInitializationMode()
    with pytest.raises(FMICallException):
        slave.enterInitializationMode()
    with pytest.raises(FMICallException):
        slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.1)


def test_outputs_in_initialization_mode_are_the_start_values_initial_outputs(slave):
    r = slave.refs
    slave.setReal([r["initial_speed"]], [7.0])
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.setInteger([r["initial_gear"]], [3])  # still settable, and seen by the next read
    assert slave.getReal([r["vehicle_speed"]]) == [7.0]
    assert slave.getInteger([r["gear"]]) == [3]
    in_init = slave.getReal([r["engine_speed"], r["fuel_rate"]])
    assert in_init[0] > 0.0
    slave.exitInitializationMode()
    assert slave.getReal([r["engine_speed"], r["fuel_rate"]]) == in_init
    assert slave.getInteger([r["gear"]]) == [3]
