"""FmuPlant.step against fmpy's high-level and bare low-level calls and a plain C loop, one run."""

from __future__ import annotations

import subprocess
import tempfile
import zipfile
from pathlib import Path

import fmpy
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave

from ecoassist.plant import FmuPlant
from ecoassist.world.cycles import load_cycle
from tests.benchmarks.conftest import best_of, table

N = 20_000
OUTS = ["vehicle_speed", "vehicle_acceleration", "distance", "engine_speed", "engine_torque", "engine_max_torque",
        "fuel_rate", "fuel_mass", "wheel_torque"]


def _c_loop_us(fmu: Path, md, vr) -> float:
    with tempfile.TemporaryDirectory() as d:
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(d)
        src = Path(d) / "sources"
        exe = Path(d) / "loop"
        sources = [str(src / f) for f in ("fmi2_cosim.c", "truck_runtime.c", "truck_casadi.c")]
        subprocess.run(["gcc", "-O3", "-fno-math-errno", "-I", str(src), str(Path(__file__).parent / "c/fmu_loop.c"),
                        *sources, "-o", str(exe), "-lm"], check=True)
        args = [md.guid, str(N * 5), str(vr["wheel_torque_request"]), str(vr["road_grade"])]
        args += [str(vr[n]) for n in OUTS] + [str(vr["gear"]), str(vr["shift_in_progress"]), str(vr["gear_refused"])]
        return min(float(subprocess.run([str(exe), *args], capture_output=True, text=True, check=True).stdout)
                   for _ in range(3))


def test_bench_fmu_plant_step(truck_fmu):
    md = read_model_description(str(truck_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    plant = FmuPlant(truck_fmu)

    def ours():
        plant.reset()
        for _ in range(N):
            plant.step(1500.0, 3, 0.0)

    # fmpy's high-level API on the same FMU
    unzip = fmpy.extract(str(truck_fmu))
    hi = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier)
    hi.instantiate()
    hi.setupExperiment(startTime=0.0)
    hi.enterInitializationMode()
    hi.exitInitializationMode()
    state = hi.getFMUstate()
    in_vr = [vr["wheel_torque_request"], vr["road_grade"]]
    out_vr = [vr[n] for n in OUTS]
    flag_vr = [vr["shift_in_progress"], vr["gear_refused"]]

    def high_level():
        hi.setFMUstate(state)
        t = 0.0
        for _ in range(N):
            hi.setReal(in_vr, [1500.0, 0.0])
            hi.doStep(t, 0.1)
            hi.getReal(out_vr)
            hi.getInteger([vr["gear"]])
            hi.getBoolean(flag_vr)
            t += 0.1

    # bare low-level fmpy calls on prepared buffers (what FmuPlant.step is measured against)
    c = hi.component
    vin, vals = plant._real_in_vr, plant._real_in
    vals[0], vals[1] = 1500.0, 0.0
    vout, outs = plant._real_out_vr, plant._real_out
    vint, ints = plant._int_out_vr, plant._int_out
    vb, bools = plant._bool_out_vr, plant._bool_out

    def low_level():
        hi.setFMUstate(state)
        for k in range(N):
            hi.fmi2SetReal(c, vin, 2, vals)
            hi.fmi2DoStep(c, k * 0.1, 0.1, 1)
            hi.fmi2GetReal(c, vout, 9, outs)
            hi.fmi2GetInteger(c, vint, 1, ints)
            hi.fmi2GetBoolean(c, vb, 2, bools)

    t_ours = best_of(ours) / N * 1e6
    t_hi = best_of(high_level) / N * 1e6
    t_lo = best_of(low_level) / N * 1e6
    t_c = _c_loop_us(truck_fmu, md, vr)

    cyc = load_cycle("ftp75").resample(0.1)
    n_ftp = len(cyc.time_s) - 1

    def episode():
        o = plant.reset()
        for k in range(n_ftp):
            o = plant.step(7500 * 0.498 * 2.0 * (cyc.speed_mps[k + 1] - o.vehicle_speed), 3)

    t_ep = best_of(episode, 3)
    table("FmuPlant.step (set inputs, doStep 0.1 s, get outputs), µs per step, best of 5", [
        ("FmuPlant.step", f"{t_ours:.2f} µs"),
        ("fmpy low-level calls (bare)", f"{t_lo:.2f} µs   ratio ours/bare = {t_ours / t_lo:.2f} (target <= 1.5)"),
        ("fmpy high-level setReal/doStep/getReal", f"{t_hi:.2f} µs   ratio ours/high = {t_ours / t_hi:.2f}"),
        ("plain C loop, same sources (the limit)", f"{t_c:.2f} µs   ratio ours/C = {t_ours / t_c:.1f}"),
        (f"FTP-75 episode, {n_ftp} steps", f"{t_ep:.3f} s (target < 0.2 s)"),
    ])
    plant.close()
    hi.terminate()
    hi.freeInstance()
    assert t_ours <= 1.5 * t_lo
    assert t_ep < 0.2
