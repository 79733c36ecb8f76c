"""Warm start of the MPO agent from the model-based baseline (a deviation from the paper, stated in
the config and the report). Plain mode: behaviour cloning of the anti-chatter baseline's torque and
gear choices in the training world; residual mode: none needed (the residual policy starts at the
baseline). Then, in both, the baseline's driving is kept as demonstrations in a replay of their own
(sampled into every batch, agent.config.demo_ratio), and a critic-only phase learns Q of the
starting policy, exploring, before MPO moves the actor. The learning parts are
ecoassist/agents/behaviour_cloning.py; this module gathers the baseline's driving and runs the phases.

Why: from a random policy, MPO on this task falls into a local optimum within a CPU budget. The
accel-tracking reward is a narrow ridge in the torque action, so early policies track worse than
standing still, which the fuel term then rewards: after tens of thousands of steps, with several
settings, the policy stood still. Starting from a policy that already drives, MPO's KL-bounded
improvements start where the reward is informative. The agent still learns only from rewards; the
baseline's map knowledge enters through the starting point and the demos.

What is cloned: the baseline's torque (the mean only: the Gaussian's std stays at its exploring
initial value unless `fit_std`; fitting it gave a std near zero, a critic that never saw the action
vary, and a collapse after the warm start), and as the gear label the direction to its fuel-optimal
feasible gear (`best_gear`) wherever that shift is allowed. Not its dwell-held gear: the dwell is a
timer the policy cannot see, so cloning the held gear makes shifting look random, and the
deterministic clone never shifted.
"""

from __future__ import annotations

import math

import numpy as np

from ecoassist.agents.behaviour_cloning import Demonstrations, add_demonstrations, behaviour_clone
from ecoassist.agents.mpo import MPOAgent
from ecoassist.agents.mpo.training import episode_seed
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.adapter import gear_mask
from ecoassist.world.controllers import BaselineController
from ecoassist.world.env import EcoAssistEnv

CLONE_STREAM = 1  # the warm start's scenario stream, apart from training's (stream 0)


def _option(delta: int, mask: np.ndarray) -> int:
    """Gear option (0 down, 1 hold, 2 up) of a gear step, hold where the step is not allowed."""
    return 1 + delta if mask[1 + delta] else 1


def baseline_demonstrations(env, baseline: BaselineController | None, n_steps: int, seed: int = 0) -> Demonstrations:
    """The baseline driving the env's randomized world for n_steps agent steps (`env` may be wrapped,
    e.g. by the training log). Plain mode: `baseline` acts once per agent step, so it counts its dwell
    in agent steps; the gear label is the step towards its fuel-optimal gear (module docstring).
    Residual mode (`baseline` None): the action 'no correction, the baseline's gear'."""
    base: EcoAssistEnv = env.unwrapped
    spec = base.vehicle
    rows: list[tuple] = []
    obs, info = env.reset(seed=seed)
    if baseline is not None:
        baseline.reset(base.world.state)
    for _ in range(n_steps):
        s, mask = base.world.state, info["action_mask"]
        if baseline is None:
            u, option = 0.0, 1
            label = option
        else:
            cmd = baseline.act(s)
            wanted = s.gear if s.shift_in_progress else baseline.best_gear(
                s.speed, s.gear, spec.wheel_torque_for(s.a_des, s.speed, s.mass, s.grade))
            u = math.atanh(float(np.clip(cmd.torque_nm / spec.brake_limit_nm(s.mass), -0.995, 0.995)))
            option = _option(int(np.sign(cmd.gear - s.gear)), gear_mask(s, spec))
            label = _option(int(np.sign(wanted - s.gear)), mask)
        next_obs, r, term, trunc, info = env.step((np.array([math.tanh(u)], dtype=np.float32), option))
        rows.append((obs, [u], option, label, mask, r, term, trunc, next_obs, info["action_mask"]))
        obs = next_obs
        if term or trunc:
            obs, info = env.reset()
            if baseline is not None:
                baseline.reset(base.world.state)
    cols = list(zip(*rows, strict=True))
    types = (np.float32, np.float32, np.int64, np.int64, bool, np.float32, bool, bool, np.float32, bool)
    return Demonstrations(*(np.asarray(c, dtype=t) for c, t in zip(cols, types, strict=True)))


def _set_phase(env, phase: str) -> None:
    """Tell the training log (if `env` is one) which phase its episodes belong to."""
    if hasattr(env, "phase"):
        env.phase = phase


def warm_start(agent: MPOAgent, env, spec: VehicleSpec, dwell_s: float, clone_steps: int, critic_steps: int,
               seed: int = 0, progress: bool = True, clone_epochs: int = 150, fit_std: bool = False,
               keep_demos: bool = True) -> dict:
    """The warm start's phases (module docstring) on `agent` in `env`; the record of what was done."""
    base: EcoAssistEnv = env.unwrapped
    residual = base.adapter.mode == "residual"
    record: dict = {"clone_steps": clone_steps, "clone_epochs": 0 if residual else clone_epochs,
                    "critic_steps": critic_steps, "dwell_s": dwell_s, "fit_std": fit_std, "demos": 0}
    if clone_steps:
        baseline = None if residual else BaselineController(
            spec, dwell_s, base.world.plant.info.step_size_s * base.agent_period)
        _set_phase(env, "clone")
        demos = baseline_demonstrations(env, baseline, clone_steps, episode_seed(seed, 0, CLONE_STREAM))
        if not residual:
            record["bc_loss"] = behaviour_clone(agent.learner, demos, epochs=clone_epochs, seed=seed, fit_std=fit_std)
        if keep_demos:
            add_demonstrations(agent.demos, demos)
            record["demos"] = len(demos.obs)
    # critic only: learn Q of the starting policy first. The duals are frozen with the actor: with the
    # actor still, every KL is 0 < ε, so the α's would fall to their floor and the first MPO steps
    # would be unconstrained.
    with agent.learner.frozen("policy", "duals"):
        _set_phase(env, "critic")
        try:
            agent.learn(env, critic_steps, progress=progress)
        finally:
            _set_phase(env, "mpo")
    return record
