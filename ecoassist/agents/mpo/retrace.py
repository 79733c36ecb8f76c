"""Retrace critic targets (Munos et al. 2016) over sequences of T steps.

Shapes: B sequences, T steps. For step t of a sequence, with target-network values
    Q_t = Q'(s_t, a_t),   V_{t+1} = E_{a ~ π'} Q'(s_{t+1}, a),   c_t = λ min(1, π'(a_t|s_t) / μ(a_t|s_t)),
the target obeys
    G_t = r_t + γ (1 - terminated_t) V_{t+1} + γ cont_t c_{t+1} (G_{t+1} - Q_{t+1}),
where cont_t = 0 at the last step of the window and wherever the episode ends (terminated or
truncated). So a terminal step is cut (G = r), a truncated one bootstraps from V of its final
observation, and the window's last step bootstraps from V. Equivalently
G_t = Q_t + sum_{k >= t} γ^{k-t} (prod_{i=t+1..k} c_i) δ_k with δ_k = r_k + γ (1 - terminated_k) V_{k+1} - Q_k,
the sum running to the window's end or the episode's end, whichever comes first.
Steps after an episode end inside a window belong to the next episode: `valid_steps` marks them out.
"""

from __future__ import annotations

import torch


def truncated_importance_weights(log_pi: torch.Tensor, log_mu: torch.Tensor, lam: float) -> torch.Tensor:
    """c = λ min(1, π/μ) [B, T], from log-probabilities of the actions taken."""
    return lam * torch.exp(torch.clamp(log_pi - log_mu, max=0.0))


def valid_steps(terminated: torch.Tensor, truncated: torch.Tensor) -> torch.Tensor:
    """1 for steps up to and including the window's first episode end, 0 after it: [B, T] float."""
    done = (terminated | truncated).float()
    alive = torch.cumprod(1.0 - done, dim=1)
    return torch.cat([torch.ones_like(alive[:, :1]), alive[:, :-1]], dim=1)


def retrace_targets(
    rewards: torch.Tensor,  # [B, T]
    q_taken: torch.Tensor,  # [B, T] Q'(s_t, a_t)
    v_next: torch.Tensor,  # [B, T] V(s_{t+1}), s_{t+1} being the step's next observation
    c: torch.Tensor,  # [B, T] truncated importance weights of (s_t, a_t)
    terminated: torch.Tensor,  # [B, T] bool
    truncated: torch.Tensor,  # [B, T] bool
    gamma: float,
) -> torch.Tensor:
    not_term = (~terminated).to(rewards.dtype)
    cont = (~(terminated | truncated)).to(rewards.dtype)
    one_step = rewards + gamma * not_term * v_next
    targets = torch.empty_like(rewards)
    g = one_step[:, -1]
    targets[:, -1] = g
    for t in range(rewards.shape[1] - 2, -1, -1):
        g = one_step[:, t] + gamma * cont[:, t] * c[:, t + 1] * (g - q_taken[:, t + 1])
        targets[:, t] = g
    return targets.detach()
