"""Sequence replay: steps kept in a ring, sampled as (overlapping) windows of T consecutive steps.

Each step holds: obs, the agent's PROPOSED action (the raw Gaussian sample u, before the tanh, and
the discrete indices: what the policy output, not what a safety filter or the env applied), its
behaviour log-probability log μ(a|s), reward, terminated, truncated, the action mask in force when it
acted, next obs and the next step's mask. A window may run over an episode end; the learner cuts it
there (retrace.valid_steps). Windows never run across the ring's write position.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch


class SequenceBatch(NamedTuple):
    """One learner batch: B sequences of T steps, T + 1 states (s_0 and each step's next obs)."""

    obs: torch.Tensor  # [B, T+1, O]
    masks: torch.Tensor  # [B, T+1, A] bool, the mask of each of those states
    cont: torch.Tensor  # [B, T, D] raw proposed continuous action
    disc: torch.Tensor  # [B, T, K] long, proposed option indices
    log_mu: torch.Tensor  # [B, T] behaviour log-probability of the proposed action
    rewards: torch.Tensor  # [B, T]
    terminated: torch.Tensor  # [B, T] bool
    truncated: torch.Tensor  # [B, T] bool
    demo: torch.Tensor | None = None  # [B] bool: the sequence is a demonstration (agent.demos); None: none is


_FIELDS = ("obs", "cont", "disc", "log_mu", "reward", "terminated", "truncated", "mask", "next_obs", "next_mask")


class SequenceReplay:
    def __init__(self, capacity: int, obs_dim: int, cont_dim: int, n_disc: int, mask_dim: int, seq_len: int) -> None:
        self.capacity, self.seq_len = capacity, seq_len
        self.size = self.pos = 0
        # np.zeros is lazily committed by the OS: an unused capacity costs no memory.
        self.data: dict[str, np.ndarray] = {
            "obs": np.zeros((capacity, obs_dim), np.float32),
            "cont": np.zeros((capacity, cont_dim), np.float32),
            "disc": np.zeros((capacity, n_disc), np.int64),
            "log_mu": np.zeros(capacity, np.float32),
            "reward": np.zeros(capacity, np.float32),
            "terminated": np.zeros(capacity, bool),
            "truncated": np.zeros(capacity, bool),
            "mask": np.ones((capacity, mask_dim), bool),
            "next_obs": np.zeros((capacity, obs_dim), np.float32),
            "next_mask": np.ones((capacity, mask_dim), bool),
        }

    def __len__(self) -> int:
        return self.size

    def add(self, obs: np.ndarray, cont: np.ndarray, disc: np.ndarray, log_mu: float, reward: float,
            terminated: bool, truncated: bool, mask: np.ndarray | None, next_obs: np.ndarray,
            next_mask: np.ndarray | None) -> None:
        i, d = self.pos, self.data
        d["obs"][i] = obs
        d["cont"][i] = cont
        d["disc"][i] = disc
        d["log_mu"][i] = log_mu
        d["reward"][i] = reward
        d["terminated"][i] = terminated
        d["truncated"][i] = truncated
        d["mask"][i] = True if mask is None else mask
        d["next_obs"][i] = next_obs
        d["next_mask"][i] = True if next_mask is None else next_mask
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def cut(self) -> None:
        """End the newest step's episode there (truncated) if it was left unfinished, so that no window
        runs from it into the next step stored, which starts another episode."""
        if self.size:
            i = (self.pos - 1) % self.capacity
            self.data["truncated"][i] |= not self.data["terminated"][i]

    def can_sample(self) -> bool:
        return self.size >= self.seq_len

    def sample_indices(self, num_sequences: int, rng: np.random.Generator) -> np.ndarray:
        """[B, T] ring indices of windows that hold T consecutive stored steps (oldest to newest)."""
        if not self.can_sample():
            raise ValueError(f"replay holds {self.size} steps, fewer than one sequence ({self.seq_len})")
        oldest = self.pos if self.size == self.capacity else 0
        starts = oldest + rng.integers(0, self.size - self.seq_len + 1, size=num_sequences)
        return (starts[:, None] + np.arange(self.seq_len)[None, :]) % self.capacity

    def sample(self, num_sequences: int, rng: np.random.Generator, device: torch.device | str = "cpu") -> SequenceBatch:
        idx = self.sample_indices(num_sequences, rng)
        d = self.data
        obs = np.concatenate([d["obs"][idx[:, :1]], d["next_obs"][idx]], axis=1)
        masks = np.concatenate([d["mask"][idx[:, :1]], d["next_mask"][idx]], axis=1)

        def t(x: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(x).to(device, non_blocking=True)

        return SequenceBatch(t(obs), t(masks), t(d["cont"][idx]), t(d["disc"][idx]), t(d["log_mu"][idx]),
                             t(d["reward"][idx]), t(d["terminated"][idx]), t(d["truncated"][idx]))

    # Checkpointing: plain tensors and ints only.
    def state_dict(self) -> dict[str, Any]:
        order = (np.arange(self.size) + (self.pos if self.size == self.capacity else 0)) % self.capacity
        return {"size": self.size, "data": {k: torch.from_numpy(self.data[k][order].copy()) for k in _FIELDS}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = min(int(state["size"]), self.capacity)
        for k in _FIELDS:
            self.data[k][:n] = state["data"][k][-n:].numpy() if n else self.data[k][:0]
        self.size, self.pos = n, n % self.capacity
