"""The deterministic actor of a stable-baselines3 SAC agent, as weights only.

SB3's own `.zip` files unpickle (cloudpickle) what they hold when loaded, so they are never a policy
file of ours. `SacActor.from_sb3` copies the actor's mean path (the MLP `latent_pi`, the layer `mu`)
into a torch module of our own; `save` writes its state dict with the net's shape, its spaces and the
caller's `extra` (e.g. the plant fingerprint) in one torch file, and `read_sac_actor` rebuilds it from
such a file read with `weights_only` (a pickled file is refused, never run). What it computes is SB3's
deterministic `predict`: tanh of the mean, rescaled from [-1, 1] onto the action space's bounds.
Loading needs torch only, not stable-baselines3.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from torch import nn

from ecoassist.agents.mpo.checkpoint import read_format
from ecoassist.agents.mpo.spaces import space_from_dict, space_to_dict
from ecoassist.errors import CheckpointError
from ecoassist.io import write_atomic

SAC_ACTOR_FORMAT = "ecoassist.sb3-sac-actor/1"
ACTIVATIONS: dict[str, type[nn.Module]] = {"ReLU": nn.ReLU, "Tanh": nn.Tanh, "ELU": nn.ELU, "LeakyReLU": nn.LeakyReLU}


def _mlp(n_in: int, hidden: list[int], activation: str) -> nn.Sequential:
    """SB3's `create_mlp` layout (Linear, activation, ...), so its state dict keys are SB3's."""
    layers: list[nn.Module] = []
    for n_out in hidden:
        layers += [nn.Linear(n_in, n_out), ACTIVATIONS[activation]()]
        n_in = n_out
    return nn.Sequential(*layers)


class SacActor(nn.Module):
    """tanh(mu(latent_pi(obs))) rescaled onto the action bounds: SB3 SAC's deterministic action."""

    def __init__(self, observation_space: spaces.Box, action_space: spaces.Box, hidden_sizes: list[int],
                 activation: str = "ReLU") -> None:
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation {activation!r}: one of {', '.join(ACTIVATIONS)}")
        self.observation_space, self.action_space = observation_space, action_space
        self.hidden_sizes, self.activation = list(hidden_sizes), activation
        n_obs, n_act = int(np.prod(observation_space.shape)), int(np.prod(action_space.shape))
        self.latent_pi = _mlp(n_obs, self.hidden_sizes, activation)
        self.mu = nn.Linear(self.hidden_sizes[-1] if self.hidden_sizes else n_obs, n_act)
        self.register_buffer("low", torch.as_tensor(action_space.low, dtype=torch.float32).flatten())
        self.register_buffer("high", torch.as_tensor(action_space.high, dtype=torch.float32).flatten())

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        squashed = torch.tanh(self.mu(self.latent_pi(obs.flatten(1))))
        return self.low + 0.5 * (squashed + 1.0) * (self.high - self.low)

    def act(self, obs: np.ndarray, deterministic: bool = True, action_mask: np.ndarray | None = None) -> np.ndarray:
        """The action for one observation. Only the deterministic action is shipped (SB3's log-std head is
        not); `action_mask` is not seen by the actor (the env applies it, as it did in training)."""
        if not deterministic:
            raise ValueError("a shipped SAC actor acts deterministically only (its log-std head is not kept)")
        with torch.no_grad():
            x = torch.as_tensor(np.asarray(obs, dtype=np.float32)).reshape(1, -1)
            return self(x)[0].numpy().reshape(self.action_space.shape)

    @classmethod
    def from_sb3(cls, model: Any) -> SacActor:
        """The actor of a stable_baselines3.SAC `model` (a copy: later training does not change it)."""
        actor = model.actor
        if getattr(actor, "use_sde", False):
            raise ValueError("a SAC actor with gSDE is not supported (its mean path differs)")
        linears = [m for m in actor.latent_pi if isinstance(m, nn.Linear)]
        acts = {type(m).__name__ for m in actor.latent_pi if not isinstance(m, nn.Linear)}
        if len(acts) > 1 or not set(acts) <= set(ACTIVATIONS):
            raise ValueError(f"SAC actor with activations {sorted(acts)}: supported are {', '.join(ACTIVATIONS)}")
        out = cls(model.observation_space, model.action_space, [m.out_features for m in linears],
                  next(iter(acts), "ReLU"))
        own = {k: v for k, v in out.state_dict().items() if k not in ("low", "high")}
        theirs = {f"latent_pi.{k}": v for k, v in actor.latent_pi.state_dict().items()}
        theirs |= {f"mu.{k}": v for k, v in actor.mu.state_dict().items()}
        if own.keys() != theirs.keys():
            raise ValueError(f"SAC actor layout {sorted(theirs)} is not {sorted(own)}")
        out.load_state_dict({k: v.detach().cpu().clone() for k, v in theirs.items()}, strict=False)
        return out

    def state(self, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        return {"format": SAC_ACTOR_FORMAT, "hidden_sizes": self.hidden_sizes, "activation": self.activation,
                "observation_space": space_to_dict(self.observation_space),
                "action_space": space_to_dict(self.action_space),
                "weights": {k: v for k, v in self.state_dict().items() if k not in ("low", "high")},
                "extra": extra or {}}

    def save(self, path: str | Path, extra: dict[str, Any] | None = None) -> Path:
        """Write the actor atomically (plain containers and tensors: readable with weights_only)."""
        state = self.state(extra)
        return write_atomic(Path(path), lambda fh: torch.save(state, fh))


def read_sac_actor(path: str | Path) -> tuple[SacActor, dict[str, Any]]:
    """The actor of a file written by `SacActor.save`, and its `extra`; anything else (a pickle, an MPO
    checkpoint, a damaged file, weights that do not fit the recorded shape) is one CheckpointError."""
    path = Path(path)
    state = read_format(path, SAC_ACTOR_FORMAT, "SAC actor")
    try:
        obs, act = space_from_dict(state["observation_space"]), space_from_dict(state["action_space"])
        if not isinstance(obs, spaces.Box) or not isinstance(act, spaces.Box):
            raise TypeError("spaces are not Box")
        actor = SacActor(obs, act, [int(h) for h in state["hidden_sizes"]], str(state["activation"]))
        actor.load_state_dict(dict(state["weights"]), strict=False)
        missing = set(actor.state_dict()) - {"low", "high"} - set(state["weights"])
        if missing:
            raise KeyError(sorted(missing)[0])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{path}: malformed SAC actor ({type(exc).__name__}: {exc})") from None
    extra = state.get("extra")
    return actor.eval(), extra if isinstance(extra, dict) else {}
