"""The ECBF filter in the loop: `EcbfFilter.project` (the world's SafetyFilter protocol) at every
plant step, and a batched evaluation over many states.

The lead's acceleration a_l enters the row as a measured disturbance:
- "radar": the world's radar-based estimate (`WorldState.lead_accel_est`, a first-order low-pass of
  the lead's speed difference, 0.5 s); it lags a sudden brake application by about its time constant.
- "worst_case": the lead is assumed to brake at the design's `worst_case_lead_decel_mps2` whenever it moves
  (a_l = −a_l,max for v_l > 0, 0 at standstill): conservative, no estimate needed.

Without a lead in radar range the filter has nothing to protect and passes the torque through.

With an actuator lag in its model (FilterEquations.lagged) the rows need the torque the actuator
delivers now, which a black-box FMU need not expose: an observer inside the filter follows it from the
torques the filter itself applied and the identified lag (ActuatorLag.follow, exact for a first-order lag
and a held request), reset whenever the world restarts (step 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import casadi as ca
import numpy as np

from ecoassist.errors import EcoAssistError
from ecoassist.safety.codegen.build import compiled_library
from ecoassist.safety.codegen.loader import CLibrary
from ecoassist.safety.codegen.package import reference_states
from ecoassist.safety.codegen.templates import sources
from ecoassist.safety.derivation import SafetyError
from ecoassist.safety.design import PAPER_ECBF, EcbfDesign
from ecoassist.safety.qp import N_IN, FilterEquations, evaluate
from ecoassist.world.car_following import FilterOutcome, WorldState

Backend = Literal["c", "casadi"]
# A step counts as an intervention when the applied torque differs from the proposal by more than this.
INTERVENTION_TOL_NM = 1e-6
# the filter's inputs, in the C API's order (qp.N_IN)
INPUT_NAMES = ("gap", "speed", "lead_speed", "lead_accel", "mass", "grade", "proposed torque", "torque_min",
               "torque_max", "delivered torque")


class NonFiniteInputError(EcoAssistError):
    """A NaN or infinite input to the filter: refused, since no constraint holds for it."""


def _refuse_non_finite(state: WorldState, values: tuple[float, ...], names: tuple[str, ...]) -> None:
    """The slow path of the per-step test `math.isfinite(sum(values))`: which input, and refuse it."""
    for name, v in zip(names, values, strict=True):
        if not math.isfinite(v):
            where = "the controller's proposal (a policy with NaN or infinite weights?)" if name == "proposed torque" \
                else "the world state"
            raise NonFiniteInputError(
                f"ECBF filter: non-finite input {name} = {v} at t={state.time_s:.3f} s (step {state.step}), from "
                f"{where}; refused rather than passed on to the plant"
            )


class CasadiReference:
    """The filter's CasADi Function evaluated in Python: the reference the generated C is held to."""

    def __init__(self, f: ca.Function) -> None:
        self.f = f

    def __call__(self, values: tuple[float, ...]) -> list[float]:
        return np.asarray(self.f(ca.DM(values))).ravel().tolist()

    def batch(self, inputs: np.ndarray) -> np.ndarray:
        return evaluate(self.f, inputs)


@dataclass(frozen=True)
class BatchResult:
    torque_nm: np.ndarray
    h_m: np.ndarray
    bound_mps2: np.ndarray
    intervened: np.ndarray
    infeasible: np.ndarray
    slack: np.ndarray


class EcbfFilter:
    """T* = argmin ½(T − T_a)² s.t. the design's rows and T_min ≤ T ≤ T_max, in C (default) or CasADi."""

    def __init__(self, spec_or_params, design: EcbfDesign = PAPER_ECBF, backend: Backend = "c",
                 build_dir: Path | None = None, step_s: float = 0.1) -> None:
        if backend not in ("c", "casadi"):
            raise SafetyError(f"backend must be 'c' or 'casadi', got {backend!r}")
        self._args = (spec_or_params, design, backend, build_dir, step_s)
        self.design = design
        self.equations = FilterEquations.of(spec_or_params, design)
        self.gap_row = self.equations.gap_row  # derives and checks the model, the relative degree and the gains
        self.backend = backend
        src = sources(self.equations, getattr(spec_or_params, "name", "custom"))
        self.code_sha256 = src.sha256  # of the generated C (both backends evaluate the same Functions)
        self.library_path = compiled_library(src, build_dir) if backend == "c" else None
        self._eval: CLibrary | CasadiReference = (
            CLibrary(self.library_path, qp=False, n_in=len(self.equations.in_names)) if self.library_path is not None
            else CasadiReference(self.equations.default_function)
        )
        # the loop reads these at every step
        self._worst_case = design.lead_accel == "worst_case"
        self._worst_case_decel = design.worst_case_lead_decel_mps2
        # the observer of the delivered torque (a lagged model only)
        self._lag = spec_or_params.torque_lag if self.equations.lagged else None
        self._step_s = step_s
        self._delivered = 0.0
        if self._lag is None:  # no observer to step: the loop calls the projection itself
            self.project = self._project  # type: ignore[method-assign]

    # -- the loop -----------------------------------------------------------------------------------

    def project(self, state: WorldState, torque_nm: float, torque_min: float, torque_max: float) -> FilterOutcome:
        """The projection with the delivered-torque observer stepped (a lagged model; __init__ binds
        `_project` here for a lag-free one)."""
        if state.step == 0:  # the world restarted: the actuator at rest
            self._delivered = 0.0
        out = self._project(state, torque_nm, torque_min, torque_max)
        # the torque applied now is what the actuator follows over the step
        self._delivered = self._lag.follow(self._delivered, out.torque_nm, self._step_s)
        return out

    def _project(self, state: WorldState, torque_nm: float, torque_min: float, torque_max: float) -> FilterOutcome:
        if not state.lead_visible:
            if not math.isfinite(torque_nm):  # passed through: the torque is all there is to check
                _refuse_non_finite(state, (torque_nm,), INPUT_NAMES[6:7])
            return FilterOutcome(torque_nm)
        v_l = state.lead_speed
        if self._worst_case:
            a_l = -self._worst_case_decel if v_l > 0.0 else 0.0
        else:
            a_l = state.lead_accel_est
        x = (state.gap, state.speed, v_l, a_l, state.mass, state.grade, torque_nm, torque_min, torque_max)
        if self._lag is not None:
            x = (*x, self._delivered)
        if not math.isfinite(sum(x)):
            _refuse_non_finite(state, x, INPUT_NAMES[: len(x)])
        t, h, bound, infeasible, slack = self._eval(x)
        return FilterOutcome(t, h, bound, abs(t - torque_nm) > INTERVENTION_TOL_NM, infeasible > 0.5, slack)

    # -- many states ------------------------------------------------------------------------------

    def lead_accel_used(self, lead_speed: np.ndarray, lead_accel_est: np.ndarray) -> np.ndarray:
        """The a_l the filter puts into the row, from the radar estimate or the worst-case bound."""
        if self._worst_case:
            return np.where(np.asarray(lead_speed) > 0.0, -self._worst_case_decel, 0.0)
        return np.asarray(lead_accel_est, dtype=float)

    def inputs(self, gap, speed, lead_speed, lead_accel_est, mass, grade, torque, torque_min, torque_max) -> np.ndarray:
        """The n × N_IN input matrix of the C API (arguments broadcast against each other)."""
        a_l = self.lead_accel_used(lead_speed, lead_accel_est)
        cols = np.broadcast_arrays(*(np.asarray(c, dtype=float) for c in (
            gap, speed, lead_speed, a_l, mass, grade, torque, torque_min, torque_max)))
        x = np.column_stack([c.ravel() for c in cols])
        assert x.shape[1] == N_IN
        if self.equations.lagged:  # the batch has no history: the actuator taken as settled at the proposal
            x = np.column_stack([x, x[:, 6]])
        return x

    def evaluate_batch(self, gap, speed, lead_speed, lead_accel_est, mass, grade, torque, torque_min,
                       torque_max) -> BatchResult:
        """The filter over many states (numpy arrays, broadcast); all with a lead in range."""
        x = self.inputs(gap, speed, lead_speed, lead_accel_est, mass, grade, torque, torque_min, torque_max)
        out = self._eval.batch(x)
        t = out[:, 0]
        return BatchResult(t, out[:, 1], out[:, 2], np.abs(t - x[:, 6]) > INTERVENTION_TOL_NM, out[:, 3] > 0.5,
                           out[:, 4])

    def evaluate_inputs(self, inputs: np.ndarray) -> np.ndarray:
        """Raw n × N_IN -> n × N_OUT through the backend (a_l taken as given)."""
        return self._eval.batch(inputs)

    # -- the guarantee ----------------------------------------------------------------------------

    def in_guaranteed_set(self, gap: float, speed: float, lead_speed: float, tol: float = 0.0,
                          delivered_torque: float | None = None, mass: float | None = None, grade: float = 0.0,
                          lead_accel: float = 0.0) -> bool:
        """h ≥ 0 and ḣ + p_1 h ≥ 0 (p_1 the paper's fastest pole): from here the ECBF keeps h ≥ 0 while the row
        stays feasible (see derivation.Ecbf.in_guaranteed_set). With a lag the chain is factored with the
        paper's poles first and the actuator's last, so the set is the paper's and, in addition, the paper's
        row holding at the delivered torque (ν_2 ≥ 0; it needs the torque, the mass and the grade)."""
        if not self.equations.lagged:
            return self.gap_row.in_guaranteed_set([gap, speed, lead_speed], tol=tol)
        if delivered_torque is None or mass is None:
            raise SafetyError("the lagged filter's guaranteed set needs the delivered torque and the mass")
        nu = self.gap_row.guarantee_values([gap, speed, lead_speed, delivered_torque], [mass, grade],
                                           poles=self._chain_poles, d=lead_accel)
        return bool(np.all(nu >= -tol))

    @property
    def _chain_poles(self) -> tuple[float, ...]:
        """The paper's poles (of the design's gains, fastest first), then the actuator's, if any."""
        paper = self.equations.paper_poles
        return (*paper, 1.0 / self.equations.torque_lag_s) if self.equations.lagged else paper

    @property
    def fastest_pole(self) -> float:
        """p_1 of the guaranteed set's ḣ + p_1 h ≥ 0: the fastest of the paper's poles (with a lag too: see
        in_guaranteed_set)."""
        return self.equations.paper_poles[0]

    def __reduce__(self):
        # ctypes handles do not pickle: a worker process rebuilds the filter (the library is cached)
        return EcbfFilter, self._args

    def manifest(self) -> dict:
        """What a run records about its filter (the report's "ECBF code sha256", gains, z0)."""
        d, e = self.design, self.gap_row
        return {
            "code_sha256": self.code_sha256, "design_sha256": self.equations.digest(), "gains": list(e.gains),
            "poles": [-p for p in e.poles], "z0_m": d.z0_m, "margin_mps2": d.margin_mps2,
            "lead_accel": d.lead_accel, "worst_case_lead_decel_mps2": d.worst_case_lead_decel_mps2,
            "braking_row": d.braking is not None, "stopping_row": d.stopping is not None,
            **({"lead_decel_max_mps2": d.stopping.lead_decel_mps2, "delay_s": d.stopping.delay_s}
               if d.stopping is not None else {}),
            "relative_degree": e.relative_degree, "backend": self.backend,
            **({"torque_lag_s": self.equations.torque_lag_s, "engine_lag_s": self.equations.engine_lag_s,
                "stopping_delay_s": self.equations.stopping_delay_s}
               if self.equations.lagged or self.equations.engine_lag_s > 0 else {}),
            "library": str(self.library_path) if self.library_path else None,
        }

    def __repr__(self) -> str:
        return f"EcbfFilter({self.design!r}, backend={self.backend!r})"


def back_to_back(spec, n_states: int = 10_000, seed: int = 0, design: EcbfDesign = PAPER_ECBF) -> dict:
    """The generated C (ctypes) against the CasADi evaluation, and the closed form against qrqp, on random
    states: a flat dict for the report (ecbf/backtoback.json). Errors relative to max(|reference|, 1)."""
    c = EcbfFilter(spec, design)
    ref = EcbfFilter(spec, design, backend="casadi")
    x = reference_states(spec, n_states, seed, c.equations.lagged)
    out_c, out_ref = c.evaluate_inputs(x), ref.evaluate_inputs(x)
    rel = lambda a, b: float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1.0)))  # noqa: E731
    out = {
        "states": n_states, "seed": seed, "ecbf_code_sha256": c.code_sha256,
        "max_rel_error_c_vs_casadi": rel(out_c, out_ref),
        "infeasible_flags_equal": bool(np.array_equal(out_c[:, 3], out_ref[:, 3])),
        "share_intervened": float(np.mean(np.abs(out_c[:, 0] - x[:, 6]) > INTERVENTION_TOL_NM)),
        "share_infeasible": float(np.mean(out_c[:, 3])),
    }
    if c.design.braking is None:  # one row: both paths solve the same QP
        qp = CLibrary(c.library_path, qp=True, n_in=x.shape[1]).batch(x)
        out["max_rel_error_qrqp_vs_closed_form"] = rel(qp[:, 0], out_c[:, 0])
    return out
