"""`ecoassist train --agent sb3-sac`: a stable-baselines3 SAC peer of our MPO on the same task.

Same as `ecoassist train` (pipelines/train.py) for the MPO: the experiment's env (the registered env's
class, `EcoAssistEnv`, with its `BoxAction`, assembled from the config so that a foreign plant works
too), its reward, ECBF filter, training cycle and randomization, agent period, budget in agent steps,
each episode's scenario (`episode_seed(seed, episode)`, the MPO's stream), the per-episode log and the
validation protocol (the `Validator`: the policy with the best mean validation reward, without a
collision, on the same randomized episodes, is kept). Different: the agent is SB3's SAC with its
defaults except `SAC_SETTINGS`' adapted ones, it starts from scratch (no cloning, no demonstrations),
and by default on the paper's plain action (`--sb3-action residual`: on the residual one).

Files (beside the MPO's in one run directory; `sb3_sac_residual_seed<k>` for the residual action, the
controller sb3_residual_ecbf): policies/sb3_sac_seed<k>.pt (the actor, weights only,
`ecoassist/agents/sb3_actor.py`, with the plant fingerprint and the validation record),
checkpoints/sb3_sac_seed<k>.pt (the whole learner, its replay and the run's training state, also as
plain tensors and containers: read with weights_only like every checkpoint of ours; `--resume`
continues from it, redoing the episode it cut), train/sb3_sac_seed<k>/{episodes.csv,summary.json}.
"""

from __future__ import annotations

import json
import time
from contextlib import ExitStack
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from ecoassist.errors import CheckpointError
from ecoassist.io import remove_stale_temps, write_atomic, write_json_atomic, write_text_atomic
from ecoassist.pipelines.assembly import make_env, make_filter, plant_fingerprint, plant_setup, with_tuned_baseline
from ecoassist.pipelines.config import ExperimentConfig, dump_config
from ecoassist.pipelines.provenance import manifest, sha256_file
from ecoassist.pipelines.train import TrainingLog, Validator, logged_rows, plain_record, resumable_config

SB3_AGENT = "sb3-sac"
RUN_FORMAT = "ecoassist.sb3-sac-run/1"
SB3Action = Literal["plain", "residual"]


@dataclass(frozen=True)
class SacSettings:
    """SB3 SAC's hyperparameters: its defaults (stable-baselines3 2.x), two adapted to be our MPO's.
    gamma 0.95 (SB3: 0.99): the task's discount as paper.yaml gives it to the MPO (README, "Training:
    what we found"); the two agents then optimize the same objective. hidden_sizes 2x64 (SB3: 2x256):
    the MPO's nets, so neither has more capacity, and 40 000 updates fit a seed's wall time on the
    shared 2-core CPU. One update per agent step, as SB3's default: 39 900 updates, against the MPO's
    39 000 over the same 40 000 steps."""

    learning_rate: float = 3e-4
    buffer_size: int = 1_000_000  # more than the budget: nothing is forgotten, as in the MPO's replay
    learning_starts: int = 100
    batch_size: int = 256
    tau: float = 0.005
    gamma: float = 0.95
    train_freq: int = 1
    gradient_steps: int = 1
    ent_coef: str = "auto"
    target_entropy: str = "auto"  # -dim(action) = -2
    hidden_sizes: tuple[int, ...] = (64, 64)

    def sb3_kwargs(self) -> dict[str, Any]:
        kw = asdict(self)
        kw["policy_kwargs"] = {"net_arch": list(kw.pop("hidden_sizes"))}
        return kw


SAC_SETTINGS = SacSettings()


def paths(run_dir: Path, seed: int, action: SB3Action = "plain") -> dict[str, Path]:
    from ecoassist.pipelines.campaign import PEER_OF_ACTION
    from ecoassist.pipelines.evaluate import policy_path

    policy = policy_path(run_dir, seed, PEER_OF_ACTION[action])  # where evaluation looks for it
    name = policy.stem
    return {"policy": policy, "checkpoint": run_dir / "checkpoints" / f"{name}.pt",
            "log": run_dir / "train" / name / "episodes.csv", "summary": run_dir / "train" / name / "summary.json"}


def sb3_config(cfg: ExperimentConfig, action: SB3Action = "plain") -> ExperimentConfig:
    """The experiment as the SAC peer trains on it: plain, the paper's torque and gear steps from scratch
    (no warm start: SAC has no cloning or demonstrations); residual, the config's residual action."""
    t = cfg.training
    policy = t.policy.model_copy(update={"mode": action})
    return cfg.model_copy(update={"training": t.model_copy(update={
        "policy": policy, "warm_start": t.warm_start.model_copy(update={"enabled": False})})})


class EpisodeSeeds(gym.Wrapper):
    """Every reset seeded with episode_seed(seed, episodes logged so far): the MPO's scenario stream
    (pipelines' TrainingLog counts the episodes), whoever calls reset (SB3's VecEnv auto-resets)."""

    def __init__(self, env: gym.Env, seed: int, log: TrainingLog) -> None:
        super().__init__(env)
        self.seed, self.log = seed, log

    def reset(self, **kwargs):
        from ecoassist.agents.mpo.training import episode_seed

        return self.env.reset(seed=episode_seed(self.seed, self.log.episodes), options=kwargs.get("options"))


class _Snapshot:
    """The SAC actor at one step, as the Validator drives and keeps a policy: act (hybrid actions through
    BoxPolicy), env_steps, save (the weights-only actor file)."""

    def __init__(self, model: Any) -> None:
        from ecoassist.agents.sb3_actor import SacActor
        from ecoassist.envs.box_action import BoxPolicy

        self.actor = SacActor.from_sb3(model)
        self._policy = BoxPolicy(self.actor)
        self.observation_space = self.actor.observation_space
        self.env_steps = int(model.num_timesteps)

    def act(self, obs, deterministic: bool = True, action_mask=None):
        return self._policy.act(obs, deterministic, action_mask)

    def save(self, path: Path, include_demos: bool = False, extra: dict | None = None) -> Path:
        return self.actor.save(path, extra)


class SacValidator(Validator):
    """The MPO's Validator (same episodes, score and rule), reading back the SAC actor file."""

    def recorded_validation(self) -> dict | None:
        from ecoassist.agents.sb3_actor import read_sac_actor

        return read_sac_actor(self.path)[1].get("validation")


# -- the learner's state as plain tensors -----------------------------------------------------------

_REPLAY = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def learner_state(model: Any) -> dict[str, Any]:
    import torch

    buf, n = model.replay_buffer, model.replay_buffer.size()
    return {"params": model.get_parameters(), "log_ent_coef": model.log_ent_coef.detach().clone(),
            "counters": {"num_timesteps": int(model.num_timesteps), "n_updates": int(model._n_updates),
                         "episode_num": int(model._episode_num)},
            "replay": {**{k: torch.from_numpy(np.ascontiguousarray(getattr(buf, k)[:n])) for k in _REPLAY},
                       "pos": int(buf.pos), "full": bool(buf.full)},
            "rng": {"torch": torch.get_rng_state(), "numpy": _numpy_rng()}}


def _numpy_rng() -> dict[str, Any]:
    import torch

    name, keys, pos, has_gauss, cached = np.random.get_state()
    return {"name": name, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
            "has_gauss": int(has_gauss), "cached": float(cached)}


def load_learner_state(model: Any, state: dict[str, Any]) -> None:
    import torch

    model.set_parameters(state["params"], exact_match=True)
    with torch.no_grad():
        model.log_ent_coef.copy_(state["log_ent_coef"])
    c = state["counters"]
    model.num_timesteps, model._n_updates, model._episode_num = c["num_timesteps"], c["n_updates"], c["episode_num"]
    buf, rep = model.replay_buffer, state["replay"]
    n = rep["observations"].shape[0]
    if n > buf.buffer_size:
        raise CheckpointError(f"replay of {n} steps does not fit the buffer of {buf.buffer_size}")
    for k in _REPLAY:
        getattr(buf, k)[:n] = rep[k].numpy()
    buf.pos, buf.full = rep["pos"], rep["full"]
    r = state["rng"]
    torch.set_rng_state(r["torch"])
    np.random.set_state((r["numpy"]["name"], r["numpy"]["keys"].numpy().astype(np.uint32), r["numpy"]["pos"],
                         r["numpy"]["has_gauss"], r["numpy"]["cached"]))


def read_run_checkpoint(path: Path) -> dict[str, Any]:
    from ecoassist.agents.mpo.checkpoint import read_format

    return read_format(path, RUN_FORMAT, "SB3 SAC checkpoint", ("learner", "settings", "training", "plant"))


# -- the run --------------------------------------------------------------------------------------

def train_sac(cfg: ExperimentConfig, run_dir: Path, seed: int | None = None, total_steps: int | None = None,
              resume: bool = False, action: SB3Action = "plain", progress: bool = True) -> dict:
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    from ecoassist.envs.box_action import BoxAction

    torch.set_num_threads(1)  # as the MPO's training: one thread on the shared CPU (pipelines/train.py)
    seed = cfg.training.seed if seed is None else seed
    total = cfg.training.total_steps if total_steps is None else total_steps
    cfg = sb3_config(cfg, action)
    p = paths(run_dir, seed, action)

    # -- checks: nothing is written until they have passed
    state = training = None
    if resume:
        cfg = resumable_config(cfg, run_dir)
        if p["checkpoint"].exists():
            state = read_run_checkpoint(p["checkpoint"])
            if state["settings"] != plain_record(asdict(SAC_SETTINGS)):
                raise CheckpointError(f"{p['checkpoint']}: made with other SAC settings: train afresh without --resume")
            if state["plant"] != plant_fingerprint(plant_setup(cfg).spec):
                raise CheckpointError(f"{p['checkpoint']}: trained on another plant: train afresh without --resume")
            training = state["training"]
            logged_rows(p["log"], training["log"]["episodes"])
        else:
            print(f"no checkpoint for seed {seed} yet ({p['checkpoint']}): training it from the start")
    setup = plant_setup(cfg)
    with ExitStack() as stack:
        plant = stack.enter_context(setup.open(instance_name=f"sb3-train-seed{seed}"))
        if cfg.training.policy.mode == "residual":
            cfg = with_tuned_baseline(cfg, setup, run_dir)
        world_env = make_env(cfg, plant, setup.spec, make_filter(cfg.ecbf, setup.spec, setup.step_s))
        world_env.reset(seed=0)  # the training cycle, drivers and randomization, checked now
        validator = None
        if cfg.training.validate_every:
            vplant = stack.enter_context(setup.open(instance_name="validation"))
            validator = SacValidator(cfg, setup, vplant, p["policy"], lambda: save_checkpoint())
            if training is not None and training["validator"] is not None:
                validator.load_state_dict(training["validator"])

        # -- the run directory, from here on
        config_text = dump_config(cfg)
        if not (run_dir / "config.yaml").exists() or (run_dir / "config.yaml").read_text() != config_text:
            write_text_atomic(run_dir / "config.yaml", config_text)
        for path in (p["checkpoint"], p["policy"]):
            remove_stale_temps(path)
        log = TrainingLog(world_env, p["log"], training["log"]["episodes"] if training else 0)
        log.phase = SB3_AGENT
        stack.callback(log.close)
        env = EpisodeSeeds(BoxAction(log), seed, log)
        model = SAC("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **SAC_SETTINGS.sb3_kwargs())
        resumes = list(training["resumes"]) if training else []
        wall_before = float(training["wall_time_s"]) if training else 0.0
        t0 = time.perf_counter()

        def save_checkpoint() -> None:
            ckpt = {"format": RUN_FORMAT, "learner": learner_state(model),
                    "settings": plain_record(asdict(SAC_SETTINGS)),
                    "plant": plant_fingerprint(setup.spec),
                    "training": {"log": log.training_state(),
                                 "validator": validator.state_dict() if validator is not None else None,
                                 "wall_time_s": wall_before + time.perf_counter() - t0, "resumes": resumes}}
            write_atomic(p["checkpoint"], lambda fh: torch.save(ckpt, fh))

        if training is not None:
            load_learner_state(model, state["learner"])  # type: ignore[index]
            log.load_training_state(training["log"])
            resumes.append({"at_step": int(model.num_timesteps)})
            print(f"resuming SAC seed {seed} from {p['checkpoint']} at step {model.num_timesteps}, episode "
                  f"{log.episodes}", flush=True)
            if validator is not None and not validator.policy_is_kept(_Snapshot(model), p["checkpoint"]):
                validator.keep(_Snapshot(model))
        elif validator is not None:
            validator(_Snapshot(model))  # the untrained actor is a candidate too, as the MPO's start is

        every, interval = cfg.training.validate_every, cfg.training.checkpoint_every

        class AtStepEnd(BaseCallback):
            # on_rollout_end: after the step's transition is stored (train_freq 1: every agent step)
            def _on_step(self) -> bool:
                return True

            def _on_rollout_end(self) -> None:
                if validator is not None and self.locals["dones"][0] and log.episodes % every == 0:
                    validator(_Snapshot(model))
                if interval and model.num_timesteps % interval == 0:
                    save_checkpoint()

        if model.num_timesteps < total:
            model.learn(total - model.num_timesteps, callback=AtStepEnd(), reset_num_timesteps=False,
                        progress_bar=False)
        if validator is not None:
            validator(_Snapshot(model))
        save_checkpoint()
        if validator is None or validator.kept is None:
            _Snapshot(model).save(p["policy"], extra={"plant": plant_fingerprint(setup.spec)})
        wall = wall_before + time.perf_counter() - t0
    summary = {
        "agent": SB3_AGENT, "action": action, "seed": seed, "total_steps": int(model.num_timesteps),
        "learner_steps": int(model._n_updates), "agent_period": cfg.training.agent_period, "wall_time_s": wall,
        "settings": plain_record(asdict(SAC_SETTINGS)),
        "validation": validator.history if validator is not None else None,
        "episodes": log.episodes, "collisions": log.collisions, "resumed": resumes, "policy": str(p["policy"]),
        "policy_sha256": sha256_file(p["policy"]),
    }
    write_json_atomic(p["summary"], summary)
    write_json_atomic(run_dir / "manifest.json", manifest(cfg, setup, {"run": run_dir.name}))
    if progress:
        print(json.dumps({k: v for k, v in summary.items() if k != "validation"}, indent=2))
    return summary


def train_sac_seeds(cfg: ExperimentConfig, run_dir: Path, seeds: list[int], total_steps: int | None = None,
                    resume: bool = False, action: SB3Action = "plain") -> list[dict]:
    """The seeds one after another (one process: SB3's learner is single-threaded here)."""
    return [train_sac(cfg, run_dir, s, total_steps, resume, action) for s in seeds]
