"""`MPOPolicy`: the acting side of MPO, what an evaluation or a deployed policy needs. It turns the
actor network's output for one observation into an action: a sample for exploration, or the
deterministic action (the Gaussian's mean, each discrete part's most likely option), with the
options an action mask forbids never chosen. The env gets tanh(u) scaled onto its Box bounds
(tanh-squashed; see networks.py); `propose` returns u itself, the proposal the replay keeps."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from ecoassist.agents.mpo.networks import Actor
from ecoassist.agents.mpo.spaces import ActionLayout


def _log_softmax_np(z: np.ndarray) -> np.ndarray:
    z = z - z.max()
    return z - np.log(np.exp(z).sum())


class MPOPolicy:
    """Acting with `network` (the learner's online actor, shared, not copied) for `observation_space`
    and `layout`'s action space; exploration noise comes from `rng`.

        policy.act(obs, deterministic=True, action_mask=info.get("action_mask"))   # the env's action
        u, options, log_mu = policy.propose(obs, mask)                              # the agent's own terms
    """

    def __init__(self, network: Actor, observation_space: spaces.Box, layout: ActionLayout,
                 rng: np.random.Generator, device: torch.device) -> None:
        self.network, self.observation_space, self.layout = network, observation_space, layout
        self.rng, self.device = rng, device

    def _params_np(self, obs: Any, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        with torch.inference_mode():
            o = torch.as_tensor(np.asarray(obs, np.float32).reshape(1, -1), device=self.device)
            m = None if mask is None else torch.as_tensor(mask.reshape(1, -1), device=self.device)
            p = self.network(o, m)
            out = torch.cat([p.mean, p.std, p.logits], dim=-1)[0].cpu().numpy()
        d = self.layout.cont_dim
        return out[:d].astype(np.float64), out[d : 2 * d].astype(np.float64), out[2 * d :].astype(np.float64)

    def propose(self, obs: Any, mask: np.ndarray | None = None,
                deterministic: bool = False) -> tuple[np.ndarray, np.ndarray, float]:
        """The policy's proposal in the agent's own terms: (raw u (D,), option indices (K,), log μ(u, d | s)).
        `mask` is the flat bool mask over all discrete options (see ActionLayout.normalize_mask)."""
        mean, std, logits = self._params_np(obs, mask)
        if deterministic:
            u = mean
        else:
            u = mean + std * self.rng.standard_normal(self.layout.cont_dim)
        logp = float(np.sum(-0.5 * ((u - mean) / std) ** 2 - np.log(std) - 0.5 * math.log(2 * math.pi)))
        disc = np.zeros(len(self.layout.disc_sizes), np.int64)
        start = 0
        for k, n in enumerate(self.layout.disc_sizes):
            lp = _log_softmax_np(logits[start : start + n])
            if deterministic:
                j = int(np.argmax(lp))
            else:  # Gumbel-max; masked options (log p ~ -1e9) are never drawn
                j = int(np.argmax(lp - np.log(-np.log(self.rng.random(n)))))
            disc[k], logp = j, logp + float(lp[j])
            start += n
        return u.astype(np.float32), disc, logp

    def to_env(self, u: np.ndarray, disc: np.ndarray) -> Any:
        """The env's action for a proposal (raw u squashed onto the Box bounds, the options as the env's)."""
        return self.layout.to_env(np.tanh(u), disc)

    def act(self, obs: Any, deterministic: bool = False, action_mask: Any = None) -> Any:
        """An action in the env's own format. `action_mask`: boolean mask of the Discrete part(s)."""
        u, disc, _ = self.propose(obs, self.layout.normalize_mask(action_mask), deterministic)
        return self.to_env(u, disc)
