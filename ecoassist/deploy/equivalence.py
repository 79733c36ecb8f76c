"""The exported assistant against the Python assistant it came from, in the same world on the same
plant (the Python policy behind our ECBF filter, the FMU behind none but its own):

- `run_pair`: one closed-loop episode each, compared column by column;
- `open_loop`: the Python assistant's episode with the FMU fed the same states at every step, so the
  two mappings are compared without the closed loop amplifying a difference.

Where they can differ: the Python actor computes in float32 torch, the C in double from the same
float32 weights and the same float32 observation, both rounding the action to float32 at the end.
One decision's u then differs by the float32 rounding of torch's sums, about eps32 = 6e-8 times the
sum of the magnitudes of the terms (a few units here): |du| <= 1e-5 (U_TOL) is that bound with a wide
margin; the torque differs by |du| times the torque scale (the brake limit, times the residual scale
in residual mode). Everything else (baseline, mask, hold, ECBF) is the same double arithmetic in the
same order and agrees bitwise. The gear option is the argmax of three logits: it can differ only at a
near tie (within ~1e-6), and a state that differs by rounding can cross a threshold (the gear mask's
idle or governor speed) one decision earlier; either changes the gear for a whole dwell. In closed
loop such a discrete divergence is an honest outcome of float32 against double, so `run_pair`
reports the first step where the gear requests part and compares the trajectory up to it; MPG and
collisions over the whole episode. The trajectory's tolerance integrates the torque bound: an error
of at most U_TOL x torque scale in every step accelerates the truck by at most that / (m r_w) more
or less, which over a time t moves its speed by that x t and its position by half that x t^2
(`closed_loop_tolerances`). The bound is loose against the drift measured; the open loop is the tight
test of the mapping."""


from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ecoassist.deploy.controller import FmuController
from ecoassist.world.car_following import CarFollowingWorld
from ecoassist.world.episode import EpisodeResult, run_episode

U_TOL = 1e-5  # one decision's |du|, float32 torch against double C (module docstring)
COMPARED = ("speed", "distance", "gear", "torque_applied", "fuel_mass", "h")
MPG_REL_TOL = 1e-3  # the brief's 0.1 %


@dataclass(frozen=True)
class Equivalence:
    steps_python: int
    steps_fmu: int
    max_abs_diff: dict[str, float]  # per compared column, up to the first divergence
    first_divergence_step: int | None  # where the gear requests first part (None: never)
    gear_mismatch_steps: int
    intervened_mismatch_steps: int
    collisions_python: int
    collisions_fmu: int
    mpg_python: float
    mpg_fmu: float

    @property
    def mpg_rel_diff(self) -> float:
        return abs(self.mpg_fmu - self.mpg_python) / abs(self.mpg_python) if self.mpg_python else float("inf")

    tolerances: dict[str, float]  # speed, distance, gear (closed_loop_tolerances)

    @property
    def passed(self) -> bool:
        """The trajectory within the tolerances up to any divergence, the same collisions, MPG within 0.1 %."""
        return (self.steps_python == self.steps_fmu and self.collisions_python == self.collisions_fmu
                and all(self.max_abs_diff[c] <= t for c, t in self.tolerances.items())
                and self.mpg_rel_diff <= MPG_REL_TOL)

    def to_json(self) -> dict:
        return {**asdict(self), "mpg_rel_diff": self.mpg_rel_diff, "passed": self.passed,
                "mpg_rel_tol": MPG_REL_TOL}


def closed_loop_tolerances(torque_scale_nm: float, mass_kg: float, wheel_radius_m: float,
                           duration_s: float) -> dict[str, float]:
    """Speed and distance bounds of a torque error <= U_TOL x torque scale held over duration_s."""
    accel = U_TOL * torque_scale_nm / (mass_kg * wheel_radius_m)
    return {"speed": accel * duration_s, "distance": 0.5 * accel * duration_s**2, "gear": 0.0}


def compare(py: EpisodeResult, fmu: EpisodeResult, torque_scale_nm: float, wheel_radius_m: float) -> Equivalence:
    n_all = min(len(py.trace["speed"]), len(fmu.trace["speed"]))
    parted = py.trace["gear_request"][:n_all] != fmu.trace["gear_request"][:n_all]
    first = int(np.argmax(parted)) if parted.any() else None
    n = n_all if first is None else first

    def diff(col: str) -> float:
        a, b = py.trace[col][:n].astype(float), fmu.trace[col][:n].astype(float)
        if np.any(np.isnan(a) != np.isnan(b)):  # h: NaN exactly when no lead is in range, in both
            return float("inf")
        d = np.abs(a - b)[~np.isnan(a)]
        return float(d.max()) if d.size else 0.0

    return Equivalence(
        steps_python=len(py.trace["speed"]), steps_fmu=len(fmu.trace["speed"]),
        max_abs_diff={c: diff(c) for c in COMPARED}, first_divergence_step=first,
        gear_mismatch_steps=int(np.count_nonzero(parted)),
        intervened_mismatch_steps=int(np.count_nonzero(py.trace["intervened"][:n_all]
                                                       != fmu.trace["intervened"][:n_all])),
        collisions_python=int(py.metrics["collisions"]), collisions_fmu=int(fmu.metrics["collisions"]),
        mpg_python=float(py.metrics["mpg"]), mpg_fmu=float(fmu.metrics["mpg"]),
        tolerances=closed_loop_tolerances(torque_scale_nm, py.scenario.mass_kg, wheel_radius_m,
                                          n * py.scenario.step_s),
    )


def torque_scale(adapter, mass_kg: float) -> float:
    """What u = 1 is worth in wheel torque: the brake limit (plain), times the residual scale (residual)."""
    brake = adapter.spec.brake_limit_nm(mass_kg)
    return brake * adapter.residual_scale if adapter.mode == "residual" else brake


def run_pair(plant, spec, reward, python_filter, python_controller, fmu_path: Path, scenario
             ) -> tuple[EpisodeResult, EpisodeResult, Equivalence]:
    """The Python assistant (a PolicyController behind `python_filter`) and the FMU, one episode each."""
    py = run_episode(CarFollowingWorld(plant, spec, reward, python_filter), python_controller, scenario)
    ctl = FmuController(fmu_path)
    try:
        fmu = run_episode(CarFollowingWorld(plant, spec, reward, ctl.reported_filter()), ctl, scenario)
    finally:
        ctl.close()
    scale = torque_scale(python_controller.adapter, scenario.mass_kg)
    return py, fmu, compare(py, fmu, scale, spec.wheel_radius_m)


@dataclass(frozen=True)
class OpenLoop:
    """The FMU shadowing the Python assistant: fed, step by step, the states the Python assistant saw."""

    steps: int
    max_abs_torque_diff_nm: float
    gear_mismatch_steps: int
    flag_mismatch_steps: int  # intervened or infeasible
    torque_scale_nm: float  # what u = 1 is worth at the episode's mass (brake limit, x residual scale)

    @property
    def passed(self) -> bool:
        return self.gear_mismatch_steps == 0 and self.flag_mismatch_steps == 0 and \
            self.max_abs_torque_diff_nm <= U_TOL * self.torque_scale_nm


class _Shadow:
    """Drives the world with the Python controller; steps the FMU on the same states alongside."""

    def __init__(self, python_controller, fmu: FmuController) -> None:
        self.python, self.fmu, self.name = python_controller, fmu, python_controller.name
        self.outputs: list = []

    def reset(self, state) -> None:
        self.python.reset(state)
        self.fmu.reset(state)
        self.outputs = []

    def act(self, s):
        self.fmu.act(s)
        self.outputs.append(self.fmu.last)
        return self.python.act(s)


def open_loop(plant, spec, reward, python_filter, python_controller, fmu_path: Path, scenario) -> OpenLoop:
    """The Python assistant's episode, with the FMU given the same inputs at every step: the two
    mappings compared without the closed loop amplifying a difference (a gear decision at a threshold
    that a 1e-9 difference in speed tips either way)."""
    ctl = FmuController(fmu_path)
    try:
        shadow = _Shadow(python_controller, ctl)
        py = run_episode(CarFollowingWorld(plant, spec, reward, python_filter), shadow, scenario)
    finally:
        ctl.close()
    t = py.trace
    n = len(t["speed"])
    torque = np.array([o.wheel_torque_request for o in shadow.outputs[:n]])
    gear = np.array([o.gear_request for o in shadow.outputs[:n]])
    flags = np.array([(o.intervened, o.infeasible) for o in shadow.outputs[:n]], dtype=bool).reshape(n, 2)
    py_flags = np.column_stack([t["intervened"], t["infeasible"]]).astype(bool)
    return OpenLoop(n, float(np.max(np.abs(torque - t["torque_applied"]))) if n else 0.0,
                    int(np.count_nonzero(gear != t["gear_request"])),
                    int(np.count_nonzero(np.any(flags != py_flags, axis=1))),
                    torque_scale(python_controller.adapter, scenario.mass_kg))
