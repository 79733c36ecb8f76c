"""The exported assistant FMU per plant step against the Python assistant it came from (the shipped
paper policy: PolicyController.act + EcbfFilter.project), on the states of one ARTEMIS Urban episode,
side by side in one run: the FMU from a plain C loop (its doStep and the value calls of a step) and
from Python through fmpy's ctypes bindings (what FmuController pays)."""

from __future__ import annotations

import dataclasses
import subprocess
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import torch
from fmpy import read_model_description

from ecoassist.deploy.controller import FmuController
from ecoassist.deploy.package import CFLAGS, SOURCE_FILES
from ecoassist.pipelines.assembly import load_policy, make_adapter, make_filter, plant_setup
from ecoassist.pipelines.config import load_experiment
from ecoassist.pipelines.export_controller import assistant_design
from ecoassist.world.car_following import CarFollowingWorld
from ecoassist.world.controllers import PolicyController
from ecoassist.world.episode import run_episode
from ecoassist.world.scenario import scenario
from tests.benchmarks.conftest import best_of, table

SHIPPED = Path(__file__).resolve().parents[2] / "pipelines" / "policies" / "paper"
TARGET = 10.0  # the issue's: the FMU at least 10x faster per step


class _Recorder:
    """Drives with the Python assistant and keeps a copy of every state it saw."""

    def __init__(self, controller) -> None:
        self.controller, self.name, self.states = controller, controller.name, []

    def reset(self, s) -> None:
        self.controller.reset(s)
        self.states = []

    def act(self, s):
        self.states.append(dataclasses.replace(s))
        return self.controller.act(s)


def _c_loop_ns(fmu: Path, rows: np.ndarray) -> float:
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    names = ["radar_gap", "lead_speed", "lead_accel", "ego_speed", "ego_accel", "a_des", "mass", "grade", "gear",
             "lead_visible", "shifting", "wheel_torque_request", "wheel_torque_proposed", "h", "gear_request",
             "intervened", "infeasible"]
    with tempfile.TemporaryDirectory() as d:
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(d)
        src, exe, data = Path(d) / "sources", Path(d) / "loop", Path(d) / "inputs.bin"
        rows.astype(np.float64).tofile(data)
        sources = [str(src / f) for f in SOURCE_FILES]
        subprocess.run(["gcc", *CFLAGS, "-I", str(src), str(Path(__file__).parent / "c" / "assistant_loop.c"),
                        *sources, "-o", str(exe), "-lm"], check=True)
        args = [md.guid, str(data), str(len(rows)), "5", *(str(vr[n]) for n in names)]
        return float(subprocess.run([str(exe), *args], capture_output=True, text=True, check=True).stdout)


def test_bench_assistant_fmu_against_python(tmp_path):
    torch.set_num_threads(1)
    cfg = load_experiment(SHIPPED / "config.yaml")
    setup = plant_setup(cfg)
    spec = setup.spec
    from ecoassist.deploy.package import export_fmu

    fmu = export_fmu(assistant_design(SHIPPED / "seed0.pt", cfg), tmp_path / "assistant.fmu").path
    policy = load_policy(SHIPPED / "seed0.pt", cfg, spec)
    flt = make_filter(cfg.ecbf, spec, setup.step_s)
    rec = _Recorder(PolicyController(policy, make_adapter(cfg, spec), "rl_ecbf"))
    plant = setup.open()
    try:
        run_episode(CarFollowingWorld(plant, spec, cfg.reward, flt), rec,
                    scenario("conscientious", cycle="artemis_urban", step_s=0.1, mass_kg=7500.0, initial_gap_m=20.0))
    finally:
        plant.close()
    states = rec.states
    n = len(states)

    python = PolicyController(policy, make_adapter(cfg, spec), "rl_ecbf")

    def python_steps():
        python.reset(states[0])
        for s in states:
            cmd = python.act(s)
            flt.project(s, cmd.torque_nm, -spec.brake_limit_nm(s.mass), spec.max_traction_nm(s.speed, s.gear))

    ctl = FmuController(fmu)

    def fmu_steps():
        ctl.reset(states[0])
        for s in states:
            ctl.act(s)

    py_us = best_of(python_steps, 3) / n * 1e6
    fmu_us = best_of(fmu_steps, 3) / n * 1e6
    ctl.close()
    rows = np.array([(s.gap, s.lead_speed, s.lead_accel_est, s.speed, s.accel, s.a_des, s.mass, s.grade, s.gear,
                      s.lead_visible, s.shift_in_progress) for s in states], dtype=np.float64)
    c_us = _c_loop_ns(fmu, rows) / 1e3
    table(f"assistant per plant step, {n} states of ARTEMIS Urban (shipped policy seed0, agent period "
          f"{cfg.training.agent_period})", [
        ("Python: PolicyController.act + EcbfFilter.project", f"{py_us:8.2f} us"),
        ("assistant FMU from Python (fmpy ctypes: set, doStep, get)", f"{fmu_us:8.2f} us"),
        ("assistant FMU from a C loop (set, doStep, get)", f"{c_us:8.3f} us"),
        ("ratio Python / FMU from C", f"{py_us / c_us:8.0f} x (target >= {TARGET:g} x)"),
        ("ratio Python / FMU from Python", f"{py_us / fmu_us:8.1f} x"),
    ])
    assert py_us / c_us >= TARGET
