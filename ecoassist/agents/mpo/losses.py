"""MPO losses as pure functions: E-step temperature dual, decoupled Gaussian M-step, categorical M-step,
Lagrange multipliers (Abdolmaleki et al. 2018; hybrid action after Neunert et al. 2020).

Tensor shapes:
  S: states in the batch
  M: candidate actions per state in the E-step
  N: continuous samples per state (M = N * C when enumerating C discrete joint options, else M = N)
  D: continuous action dimensions
  K: discrete parts; n_k options of part k
  log_prior [S, M]: log of each candidate's probability mass under the target policy, summing to one
    over M: -log N for sampled candidates, -log N + log π_d(c | s) when each continuous sample is paired
    with every discrete joint option c (masked options then carry ~ -1e9, i.e. weight zero).
Non-parametric policy: q(m | s) ∝ prior(m | s) exp(Q(s, m) / η), with KL(q || π) ≤ ε on average.
Dual variables are stored raw and mapped by softplus (+ a floor); callers clamp the raw values.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch.nn import functional as F

DUAL_FLOOR = 1e-8
MIN_RAW_DUAL, MAX_RAW_DUAL = -18.0, 1e5  # clamp range of the raw (pre-softplus) dual parameters
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def softplus_dual(raw: torch.Tensor) -> torch.Tensor:
    return F.softplus(raw) + DUAL_FLOOR


def inverse_softplus(x: float) -> float:
    """raw with softplus(raw) = x (x > 0): x + log(1 - exp(-x)), stable for large and small x."""
    return x + math.log(-math.expm1(-x))


# ---------------------------------------------------------------- distributions


def normal_log_prob(x: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """Per-dimension log N(x; mean, std): [..., D]."""
    return -0.5 * ((x - mean) / std) ** 2 - std.log() - _LOG_SQRT_2PI


def gaussian_kl(mean_p: torch.Tensor, std_p: torch.Tensor, mean_q: torch.Tensor, std_q: torch.Tensor) -> torch.Tensor:
    """Per-dimension KL(N_p || N_q): [..., D]."""
    var_ratio = (std_p / std_q) ** 2
    return 0.5 * (var_ratio + ((mean_p - mean_q) / std_q) ** 2 - 1.0 - var_ratio.log())


def categorical_log_probs(logits: torch.Tensor, sizes: tuple[int, ...]) -> list[torch.Tensor]:
    """Concatenated (masked) logits [..., sum n_k] -> K tensors of log-probabilities [..., n_k]."""
    return [F.log_softmax(part, dim=-1) for part in torch.split(logits, list(sizes), dim=-1)]


def categorical_kl(logp: torch.Tensor, logq: torch.Tensor) -> torch.Tensor:
    """KL(p || q) over the last axis [...]; options with p = 0 (masked) contribute nothing."""
    p = logp.exp()
    return torch.where(p > 0, p * (logp - logq), torch.zeros_like(p)).sum(-1)


# ---------------------------------------------------------------- E-step


def e_step_weights(q: torch.Tensor, log_prior: torch.Tensor, temperature: torch.Tensor) -> torch.Tensor:
    """q(m | s) [S, M], normalised over M. No gradient flows into Q or η."""
    return torch.softmax(log_prior + q.detach() / temperature.detach(), dim=-1)


def nonparametric_kl(q: torch.Tensor, log_prior: torch.Tensor, temperature: torch.Tensor) -> torch.Tensor:
    """KL(q_η || prior) per state [S]: sum_m w_m (Q_m / η) - logsumexp_m(log prior_m + Q_m / η).
    Written without log(w / prior), which would be (-1e9) - (-1e9) for masked options."""
    z = log_prior + q / temperature
    w = torch.softmax(z, dim=-1)
    return (w * q / temperature).sum(-1) - torch.logsumexp(z, dim=-1)


def temperature_dual_loss(q: torch.Tensor, log_prior: torch.Tensor, temperature: torch.Tensor,
                          epsilon: float) -> torch.Tensor:
    """g(η) = η ε + η mean_s log sum_m prior_m exp(Q_m / η); convex in η, with g'(η) = ε - mean_s KL(q_η || π).
    Gradient only into η."""
    q = q.detach()
    return temperature * epsilon + temperature * torch.logsumexp(log_prior + q / temperature, dim=-1).mean()


def solve_temperature(q: torch.Tensor, log_prior: torch.Tensor, epsilon: float, iters: int = 40) -> torch.Tensor:
    """The exact one-dimensional dual solve: η with mean_s KL(q_η || π) = ε, by bisection on log η.
    KL falls monotonically as η grows. The bracket scales with the Q spread: at η = 1e3·spread q is
    within 1e-6 nats of the prior; at 1e-6·spread it is the argmax. If even the argmax's KL is below ε
    (Q nearly flat), the lower end is returned. Stays on the device (no host sync in the loop)."""
    q = q.detach()
    spread = (q.max(-1).values - q.min(-1).values).mean() + 1e-8
    lo, hi = (spread * 1e-6).log(), (spread * 1e3).log()
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        too_far = nonparametric_kl(q, log_prior, mid.exp()).mean() > epsilon  # η too small
        lo, hi = torch.where(too_far, mid, lo), torch.where(too_far, hi, mid)
    return hi.exp()


# ---------------------------------------------------------------- M-step


def lagrange_terms(kl: torch.Tensor, alpha: torch.Tensor, epsilon: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Penalty α·KL (gradient into the policy only) and dual loss α·(ε - KL) (gradient into α only).
    kl and alpha have the same shape (per dimension or per part); the terms are summed."""
    penalty = (alpha.detach() * kl).sum()
    dual = (alpha * (epsilon - kl.detach())).sum()
    return penalty, dual


class MStepTerms(NamedTuple):
    loss_policy: torch.Tensor  # cross-entropy + KL penalties (into the policy)
    loss_dual: torch.Tensor  # into the α's
    kl_a: torch.Tensor  # Gaussian: KL of the mean [D] or [1]; categorical: KL per part [K]
    kl_b: torch.Tensor  # Gaussian: KL of the covariance [D] or [1]; categorical: unused (empty)


def gaussian_m_step(
    samples: torch.Tensor,  # [S, N, D] raw samples from the target policy
    weights: torch.Tensor,  # [S, N] E-step weights (continuous marginal), summing to one over N
    online_mean: torch.Tensor,  # [S, D]
    online_std: torch.Tensor,  # [S, D]
    target_mean: torch.Tensor,  # [S, D]
    target_std: torch.Tensor,  # [S, D]
    alpha_mean: torch.Tensor,  # [D] if per_dim else [1]
    alpha_std: torch.Tensor,  # same
    epsilon_mean: float,
    epsilon_std: float,
    per_dim: bool = True,
) -> MStepTerms:
    """Decoupled fit of the Gaussian to q: the mean is fitted with the target's std, the std with the
    target's mean, each under its own KL bound (ε_μ, ε_σ)."""
    target_mean, target_std = target_mean.detach(), target_std.detach()
    w = weights.detach()
    s = samples.detach()
    logp_mean = normal_log_prob(s, online_mean[:, None], target_std[:, None]).sum(-1)  # [S, N]
    logp_std = normal_log_prob(s, target_mean[:, None], online_std[:, None]).sum(-1)
    cross_entropy = -(w * (logp_mean + logp_std)).sum(-1).mean()

    kl_mean = gaussian_kl(target_mean, target_std, online_mean, target_std)  # [S, D]
    kl_std = gaussian_kl(target_mean, target_std, target_mean, online_std)
    if not per_dim:
        kl_mean, kl_std = kl_mean.sum(-1, keepdim=True), kl_std.sum(-1, keepdim=True)
    kl_mean, kl_std = kl_mean.mean(0), kl_std.mean(0)
    pen_mean, dual_mean = lagrange_terms(kl_mean, alpha_mean, epsilon_mean)
    pen_std, dual_std = lagrange_terms(kl_std, alpha_std, epsilon_std)
    return MStepTerms(cross_entropy + pen_mean + pen_std, dual_mean + dual_std, kl_mean, kl_std)


def categorical_m_step(
    q_marginals: list[torch.Tensor],  # K x [S, n_k]: E-step weights summed onto each part's options
    online_logp: list[torch.Tensor],  # K x [S, n_k] masked log-probabilities
    target_logp: list[torch.Tensor],  # K x [S, n_k]
    alpha: torch.Tensor,  # [K]
    epsilon: float,
) -> MStepTerms:
    """Fit each categorical part to its marginal of q, under KL(π_target || π) ≤ ε_d per part.
    Masked options have q = 0 and π = 0; their terms vanish (0·(-1e9) = 0)."""
    cross_entropy = sum(-(qk.detach() * lp).sum(-1).mean() for qk, lp in zip(q_marginals, online_logp, strict=True))
    kl = torch.stack([categorical_kl(t.detach(), o).mean() for t, o in zip(target_logp, online_logp, strict=True)])
    penalty, dual = lagrange_terms(kl, alpha, epsilon)
    return MStepTerms(cross_entropy + penalty, dual, kl, kl.new_zeros(0))


# ---------------------------------------------------------------- critic


def critic_loss(q: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """½ mean squared error over the valid steps of the sequences: q, target, valid [B, T]."""
    err = (q - target.detach()) ** 2 * valid
    return 0.5 * err.sum() / valid.sum().clamp(min=1.0)


# ---------------------------------------------------------------- behaviour regulariser


def behaviour_cloning_loss(p, target_std: torch.Tensor, cont: torch.Tensor, disc: torch.Tensor,
                           disc_sizes: tuple[int, ...], weight: torch.Tensor | None = None) -> torch.Tensor:
    """Mean over demonstrated steps of ½((u − μ)/σ_target)² (the Gaussian's mean only) plus the
    cross-entropy of each categorical part: p holds the online params [N, T, ·] of the states,
    cont [N, T, D] the raw demonstrated continuous action, disc [N, T, K] its option indices.
    weight [N]: each sequence's weight in the mean (e.g. 1 for demonstrations, 0 for the rest);
    all zero gives 0."""
    step = (0.5 * ((cont - p.mean) / target_std.detach()) ** 2).sum(-1)  # [N, T]
    for k, lp in enumerate(categorical_log_probs(p.logits, disc_sizes)):
        step = step - lp.gather(-1, disc[..., k : k + 1]).squeeze(-1)
    if weight is None:
        return step.mean()
    return (step * weight[:, None]).sum() / (weight.sum() * step.shape[1]).clamp(min=1.0)
