"""Actor and critic MLPs.

Actor: a shared torso, then
- a Gaussian head for the continuous part: mean (linear) and softplus std (>= min_std) of the raw,
  pre-squash proposal u. The action is tanh-squashed: the env gets tanh(u) scaled onto the Box
  bounds, and the critic sees tanh(u). Log-probabilities, KLs and importance ratios are those of
  the Gaussian over u (the tanh Jacobian does not depend on the parameters and cancels in π/μ).
  (A clipped Gaussian with a tanh-bounded mean was tried first: once the mean saturates at a bound
  its gradient vanishes and it stays there even when Q says otherwise.)
- one categorical head per Discrete part (logits concatenated); infeasible options get the logit
  MASKED_LOGIT before the softmax, i.e. probability exactly zero.
Critic: Q(s, a) from [obs, tanh(u), one-hot of every discrete part].
Hidden layers are Linear -> ELU (as acme's; on Pendulum-v1 ELU learnt clearly faster than ReLU or
SiLU in our runs). No LayerNorm on the input layer (acme's LayerNormMLP): with a few inputs it makes
the features nearly invariant to the input's scale (z = W x is normalised away), and the critic then
cannot learn e.g. -(u - d)^2 on a 2-dimensional input (d, u).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import nn
from torch.nn import functional as F

# float32-safe "minus infinity": exp() underflows to exactly 0, while differences of two masked logits
# stay finite (a true -inf would give inf - inf = nan in KL terms).
MASKED_LOGIT = -1e9


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int | None = None) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip((in_dim, *hidden[:-1]), hidden, strict=True):
        layers += [nn.Linear(a, b), nn.ELU(inplace=True)]
    if out_dim is not None:
        layers.append(nn.Linear(hidden[-1], out_dim))
    return nn.Sequential(*layers)


class PolicyParams(NamedTuple):
    mean: torch.Tensor  # [..., D] of the pre-tanh Gaussian
    std: torch.Tensor  # [..., D]
    logits: torch.Tensor  # [..., sum n_k], masked


def apply_mask(logits: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    return logits if mask is None else torch.where(mask, logits, torch.full_like(logits, MASKED_LOGIT))


class Actor(nn.Module):
    def __init__(self, obs_dim: int, cont_dim: int, disc_sizes: tuple[int, ...], hidden: tuple[int, ...],
                 init_std: float = 0.5, min_std: float = 1e-4) -> None:
        super().__init__()
        self.cont_dim, self.disc_sizes = cont_dim, tuple(disc_sizes)
        self.torso = mlp(obs_dim, hidden)
        # One linear layer for all heads: [mean (D) | std (D) | logits (sum n_k)]. Small output weights: the
        # first policy is near mean 0, std init_std and uniform categoricals, in every state.
        self.head = nn.Linear(hidden[-1], 2 * cont_dim + sum(self.disc_sizes))
        nn.init.uniform_(self.head.weight, -1e-3, 1e-3)
        nn.init.zeros_(self.head.bias)
        self.std_scale = init_std / math.log(2.0)  # softplus(0) = log 2
        self.min_std = min_std

    def forward(self, obs: torch.Tensor, mask: torch.Tensor | None = None) -> PolicyParams:
        out = self.head(self.torso(obs))
        d = self.cont_dim
        mean = out[..., :d]
        std = F.softplus(out[..., d : 2 * d]) * self.std_scale + self.min_std
        return PolicyParams(mean, std, apply_mask(out[..., 2 * d :], mask))


class Critic(nn.Module):
    def __init__(self, obs_dim: int, cont_dim: int, onehot_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.net = mlp(obs_dim + cont_dim + onehot_dim, hidden, 1)

    def forward(self, obs: torch.Tensor, cont: torch.Tensor, onehot: torch.Tensor) -> torch.Tensor:
        """obs [..., O], cont [..., D] (tanh-squashed, in [-1, 1]), onehot [..., sum n_k] -> Q [...]."""
        return self.net(torch.cat([obs, cont, onehot], dim=-1)).squeeze(-1)


def hard_update(target: nn.Module, source: nn.Module) -> None:
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters(), strict=True):
            t.copy_(s)
