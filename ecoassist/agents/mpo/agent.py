"""`MPOAgent`: MPO with Retrace critic targets for Box, Discrete and hybrid Tuple/Dict action spaces,
as one value the pipelines hold: the composition of

- `policy` (MPOPolicy, policy.py): acting, what an evaluation or a deployed policy needs;
- `learner` (MPOLearner, learner.py): networks, targets, duals, optimizers, the update; it can
  freeze parts (`learner.frozen`);
- `replay` and `demos` (SequenceReplay): the agent's own steps and demonstrations kept apart, mixed
  into every batch (`sample_batch`);
- the training loop's counters (env_steps, episodes, update_debt), driven by `learn` (training.py);

and its checkpoint: all of the above, one file (`save`, `load`; format in checkpoint.py).
"""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from ecoassist.agents.mpo import training
from ecoassist.agents.mpo.checkpoint import CHECKPOINT_FORMAT, check_spaces, read_checkpoint
from ecoassist.agents.mpo.config import MPOConfig
from ecoassist.agents.mpo.learner import MPOLearner
from ecoassist.agents.mpo.policy import MPOPolicy
from ecoassist.agents.mpo.replay import SequenceBatch, SequenceReplay
from ecoassist.agents.mpo.spaces import ActionLayout, space_from_dict, space_to_dict
from ecoassist.errors import CheckpointError
from ecoassist.io import write_atomic


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


class MPOAgent:
    """MPO agent for a Box observation space and a Box, Discrete, or Tuple/Dict (one Box, any number of
    Discrete) action space.

        agent = MPOAgent(env.observation_space, env.action_space, MPOConfig())
        agent.learn(env, 50_000, callback=None, log_dir="runs/x/tb")   # acting + learning
        action = agent.act(obs, deterministic=True, action_mask=info.get("action_mask"))
        stats = agent.update(agent.sample_batch())                     # one learner step on its own
        agent.save("ckpt.pt", include_replay=False); agent = MPOAgent.load("ckpt.pt")
    """

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space,
                 config: MPOConfig | None = None) -> None:
        if not isinstance(observation_space, spaces.Box):
            raise ValueError(f"observation space must be a Box, got {observation_space!r}")
        self.config = cfg = config or MPOConfig()
        self.observation_space, self.action_space = observation_space, action_space
        self.layout = lay = ActionLayout.from_space(action_space)
        self.obs_dim = int(np.prod(observation_space.shape))
        self.device = resolve_device(cfg.device)
        self.learner = MPOLearner(self.obs_dim, lay, cfg, self.device)
        self.rng = np.random.default_rng(cfg.seed)  # exploration and replay sampling
        self.policy = MPOPolicy(self.learner.actor, observation_space, lay, self.rng, self.device)
        self.env_steps = self.episodes = 0
        self.update_debt = 0.0  # updates owed at updates_per_step, carried from step to step
        dims = (self.obs_dim, lay.cont_dim, len(lay.disc_sizes), lay.mask_dim, cfg.retrace_steps)
        self.replay = SequenceReplay(cfg.replay_capacity, *dims)
        # demonstrations (e.g. a baseline's driving), kept apart and mixed into every batch (demo_ratio)
        self.demos = SequenceReplay(cfg.replay_capacity, *dims)

    @property
    def learner_steps(self) -> int:
        return self.learner.steps

    def seed(self, seed: int) -> None:
        """Reseed the agent's own generators (acting, replay sampling, E-step samples)."""
        self.rng.bit_generator.state = np.random.PCG64(seed).state  # in place: the policy shares it
        self.learner.generator.manual_seed(seed)

    def act(self, obs: Any, deterministic: bool = False, action_mask: Any = None) -> Any:
        """An action in the env's own format (MPOPolicy.act)."""
        return self.policy.act(obs, deterministic, action_mask)

    def sample_batch(self) -> SequenceBatch:
        """num_sequences windows: a demo_ratio share from the demonstrations (while there are any), in
        the spirit of RLPD (Ball et al. 2023), the rest from the agent's own replay."""
        cfg = self.config
        n_demo = round(cfg.demo_ratio * cfg.num_sequences) if self.demos.can_sample() else 0
        if n_demo == 0:
            return self.replay.sample(cfg.num_sequences, self.rng, self.device)
        if n_demo >= cfg.num_sequences or not self.replay.can_sample():
            batch = self.demos.sample(cfg.num_sequences, self.rng, self.device)
            return batch._replace(demo=torch.ones(cfg.num_sequences, dtype=torch.bool, device=self.device))
        own = self.replay.sample(cfg.num_sequences - n_demo, self.rng, self.device)[:-1]
        demo = self.demos.sample(n_demo, self.rng, self.device)[:-1]
        is_demo = torch.arange(cfg.num_sequences, device=self.device) >= cfg.num_sequences - n_demo
        return SequenceBatch(*(torch.cat(pair) for pair in zip(own, demo, strict=True)), demo=is_demo)

    def update(self, batch: SequenceBatch, stats: bool = True) -> dict[str, float]:
        """One learner step (MPOLearner.update)."""
        return self.learner.update(batch, stats)

    def learn(self, env: gym.Env, total_steps: int, callback: training.Callback | None = None,
              **options: Any) -> MPOAgent:
        """`total_steps` more env steps, acting and learning: training.learn, which lists the options."""
        return training.learn(self, env, total_steps, callback, **options)

    def evaluate(self, env: gym.Env, episodes: int = 10, seed: int | None = None,
                 deterministic: bool = True) -> list[float]:
        """Undiscounted return of each of `episodes` episodes (training.evaluate of the policy)."""
        return training.evaluate(self.policy, env, episodes, seed, deterministic)

    # ------------------------------------------------------------------ checkpoints

    def state_dict(self, include_replay: bool = False, include_demos: bool = True,
                   extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """Everything needed to resume, as tensors and primitive containers (torch.load(weights_only=True)).
        The demonstrations are part of the training state (a resumed run keeps mixing them in). `extra`:
        the caller's own state (tensors and primitives too), kept as it is under "extra"."""
        np_state = np.random.get_state()
        return {
            "format": CHECKPOINT_FORMAT,
            "config": self.config.to_dict(),
            "observation_space": space_to_dict(self.observation_space),
            "action_space": space_to_dict(self.action_space),
            **self.learner.state_dict(),  # "networks", "optimizers"
            "counters": {"env_steps": self.env_steps, "learner_steps": self.learner.steps, "episodes": self.episodes,
                         "update_debt": self.update_debt},
            "rng": {
                "agent_numpy": self.rng.bit_generator.state,
                "agent_torch": self.learner.generator.get_state(),
                "torch": torch.get_rng_state(),
                "torch_cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
                "numpy": [np_state[0], torch.from_numpy(np_state[1].astype(np.int64)), *np_state[2:]],
                "python": random.getstate(),
            },
            "replay": self.replay.state_dict() if include_replay else None,
            "demos": self.demos.state_dict() if include_demos and len(self.demos) else None,
            "extra": extra,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"not an MPO checkpoint (format {state.get('format')!r}, expected {CHECKPOINT_FORMAT!r})")
        self.learner.load_state_dict(state["networks"], state["optimizers"])
        c = state["counters"]
        self.env_steps, self.learner.steps, self.episodes = c["env_steps"], c["learner_steps"], c["episodes"]
        self.update_debt = float(c["update_debt"])
        r = state["rng"]
        self.rng.bit_generator.state = r["agent_numpy"]
        self.learner.generator.set_state(r["agent_torch"])
        torch.set_rng_state(r["torch"])
        if r["torch_cuda"] and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(r["torch_cuda"])
        n = r["numpy"]
        np.random.set_state((n[0], n[1].numpy().astype(np.uint32), *n[2:]))
        py = r["python"]
        random.setstate((py[0], tuple(py[1]), py[2]))
        if state.get("replay") is not None:
            self.replay.load_state_dict(state["replay"])
        if state.get("demos") is not None:
            self.demos.load_state_dict(state["demos"])

    def save(self, path: str | Path, include_replay: bool = False, include_demos: bool = True,
             extra: dict[str, Any] | None = None) -> Path:
        """Write a checkpoint atomically (temp file in the same directory, then os.replace)."""
        state = self.state_dict(include_replay, include_demos, extra)
        return write_atomic(Path(path), lambda fh: torch.save(state, fh))

    @classmethod
    def load(cls, path: str | Path, device: str | None = None, *, observation_space: spaces.Space | None = None,
             action_space: spaces.Space | None = None) -> MPOAgent:
        """An agent from a checkpoint, ready to act or to `learn` on (counters, optimizers, RNGs restored;
        the replay too if it was saved, else it starts empty). Restores the global RNG states as well.
        Given the env's spaces, a checkpoint made for others is refused (CheckpointError naming the file)."""
        return cls.from_checkpoint(read_checkpoint(path), path, device, observation_space=observation_space,
                                   action_space=action_space)

    @classmethod
    def from_checkpoint(cls, state: dict[str, Any], path: str | Path, device: str | None = None, *,
                        observation_space: spaces.Space | None = None,
                        action_space: spaces.Space | None = None) -> MPOAgent:
        """`load` of a state already read (checkpoint.read_checkpoint); `path` names it in errors."""
        path = Path(path)
        check_spaces(path, state, observation_space, action_space)
        try:
            cfg = dict(state["config"])
            if device is not None:
                cfg["device"] = device
            agent = cls(space_from_dict(state["observation_space"]), space_from_dict(state["action_space"]),
                        MPOConfig(**cfg))
            agent.load_state_dict(state)
        except (KeyError, TypeError, ValueError, RuntimeError, IndexError, AttributeError) as exc:
            first = (str(exc).splitlines() or [""])[0][:160]
            raise CheckpointError(f"{path}: malformed checkpoint ({type(exc).__name__}: {first})") from None
        return agent
