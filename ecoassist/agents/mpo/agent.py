"""`MPOAgent`: MPO with Retrace critic targets for Box, Discrete and hybrid Tuple/Dict action spaces.

Acting (`act`, used by `learn`) and learning (`update(batch)`) are separate: `update` takes a
`SequenceBatch` (e.g. from `agent.replay.sample(...)` or `agent.sample_batch()`) and returns stats.

Continuous part: a Gaussian over the raw proposal u; the env gets tanh(u) scaled onto the Box bounds
(tanh-squashed; see networks.py). Replay keeps u itself, the policy's proposal before squashing.
Hybrid E-step (default 'enumerate'): N continuous samples from the target policy, each paired with
every discrete joint option c (C = prod n_k candidates per sample), weighted by the target policy's
probability of c; the continuous M-step uses the weights summed over c, each categorical part the
weights summed onto its options. 'sample' mode instead draws N joint samples.
"""

from __future__ import annotations

import copy
import itertools
import math
import random
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from torch import nn
from tqdm.auto import tqdm

from ecoassist.agents.mpo import losses as L
from ecoassist.agents.mpo.checkpoint import CHECKPOINT_FORMAT, check_spaces, read_checkpoint
from ecoassist.agents.mpo.config import MPOConfig
from ecoassist.agents.mpo.networks import Actor, Critic, PolicyParams, hard_update
from ecoassist.agents.mpo.replay import SequenceBatch, SequenceReplay
from ecoassist.agents.mpo.retrace import retrace_targets, truncated_importance_weights, valid_steps
from ecoassist.agents.mpo.spaces import ActionLayout, space_from_dict, space_to_dict
from ecoassist.errors import CheckpointError
from ecoassist.io import write_atomic

MAX_ENUMERATED = 256  # discrete joint options paired with each continuous sample in 'enumerate' mode
Callback = Callable[[dict[str, Any]], bool | None]


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def episode_seed(seed: int, episode: int, stream: int = 0) -> int:
    """The env seed of `episode` of a run seeded `seed`: independent streams for different seeds (a
    plain seed + episode would make seed 0's episode 2 seed 2's episode 0) and for other `stream`s."""
    return int(np.random.SeedSequence((seed, stream, episode)).generate_state(1)[0])


def _log_softmax_np(z: np.ndarray) -> np.ndarray:
    z = z - z.max()
    return z - np.log(np.exp(z).sum())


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
        self.device = dev = resolve_device(cfg.device)
        self.D, self.K, self.A = lay.cont_dim, len(lay.disc_sizes), lay.mask_dim

        with torch.random.fork_rng(devices=[]):  # seeded initialisation, global RNG left as it was
            torch.manual_seed(cfg.seed)
            self.actor = Actor(self.obs_dim, self.D, lay.disc_sizes, cfg.hidden_sizes, cfg.init_std, cfg.min_std)
            self.critic = Critic(self.obs_dim, self.D, self.A, cfg.hidden_sizes)
        self.actor, self.critic = self.actor.to(dev), self.critic.to(dev)
        self.target_actor = copy.deepcopy(self.actor).requires_grad_(False)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)

        n_alpha = (self.D if cfg.per_dim_kl else 1) if self.D else 0

        def dual(n: int, value: float) -> nn.Parameter:
            return nn.Parameter(torch.full((n,), L.inverse_softplus(value), device=dev))

        self.duals = nn.ParameterDict({
            "temperature": dual(1, cfg.init_temperature),
            "alpha_mean": dual(n_alpha, cfg.init_alpha_continuous),
            "alpha_std": dual(n_alpha, cfg.init_alpha_stddev or cfg.init_alpha_continuous),
            "alpha_disc": dual(self.K, cfg.init_alpha_discrete),
        })
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr, fused=True)
        self.dual_opt = torch.optim.Adam([p for p in self.duals.values() if p.numel()], lr=cfg.dual_lr)
        # The loss as one fused graph (forward and backward): per-operator dispatch, not arithmetic, is what
        # a small MLP's update costs on a CPU. Compiled on the first update (tens of seconds, needs a C compiler).
        self._loss_fn = torch.compile(self._losses, dynamic=False) if cfg.compile else self._losses

        # Every discrete joint option, as indices [C, K] and concatenated one-hots [C, A].
        n_combos = math.prod(lay.disc_sizes)
        if cfg.discrete_e_step == "enumerate" and n_combos > MAX_ENUMERATED:
            raise ValueError(f"{n_combos} discrete joint options are too many to enumerate in the E-step "
                             f"(at most {MAX_ENUMERATED}): use discrete_e_step='sample'")
        combos = list(itertools.product(*(range(n) for n in lay.disc_sizes))) if n_combos <= MAX_ENUMERATED else []
        self._combos = torch.tensor(combos, dtype=torch.long, device=dev).reshape(len(combos), self.K)
        self._combo_onehot = self._onehot(self._combos)

        self.np_rng = np.random.default_rng(cfg.seed)
        self.torch_gen = torch.Generator(device=dev)
        self.torch_gen.manual_seed(cfg.seed)
        self.env_steps = self.learner_steps = self.episodes = 0
        self._update_debt = 0.0
        self.replay = SequenceReplay(cfg.replay_capacity, self.obs_dim, self.D, self.K, self.A, cfg.retrace_steps)
        # demonstrations (e.g. a baseline's driving), kept apart and mixed into every batch (demo_ratio)
        self.demos = SequenceReplay(cfg.replay_capacity, self.obs_dim, self.D, self.K, self.A, cfg.retrace_steps)

    # ------------------------------------------------------------------ acting

    def seed(self, seed: int) -> None:
        """Reseed the agent's own generators (acting, replay sampling, E-step samples)."""
        self.np_rng = np.random.default_rng(seed)
        self.torch_gen.manual_seed(seed)

    def _policy_np(self, obs: Any, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        with torch.inference_mode():
            o = torch.as_tensor(np.asarray(obs, np.float32).reshape(1, -1), device=self.device)
            m = None if mask is None else torch.as_tensor(mask.reshape(1, -1), device=self.device)
            p = self.actor(o, m)
            out = torch.cat([p.mean, p.std, p.logits], dim=-1)[0].cpu().numpy()
        d = self.D
        return out[:d].astype(np.float64), out[d : 2 * d].astype(np.float64), out[2 * d :].astype(np.float64)

    def propose(self, obs: Any, mask: np.ndarray | None = None,
                deterministic: bool = False) -> tuple[np.ndarray, np.ndarray, float]:
        """The policy's proposal in the agent's own terms: (raw u (D,), option indices (K,), log μ(u, d | s)).
        `mask` is the flat bool mask over all discrete options (see ActionLayout.normalize_mask)."""
        mean, std, logits = self._policy_np(obs, mask)
        if deterministic:
            u = mean
        else:
            u = mean + std * self.np_rng.standard_normal(self.D)
        logp = float(np.sum(-0.5 * ((u - mean) / std) ** 2 - np.log(std) - 0.5 * math.log(2 * math.pi)))
        disc = np.zeros(self.K, np.int64)
        start = 0
        for k, n in enumerate(self.layout.disc_sizes):
            lp = _log_softmax_np(logits[start : start + n])
            if deterministic:
                j = int(np.argmax(lp))
            else:  # Gumbel-max; masked options (log p ~ -1e9) are never drawn
                j = int(np.argmax(lp - np.log(-np.log(self.np_rng.random(n)))))
            disc[k], logp = j, logp + float(lp[j])
            start += n
        return u.astype(np.float32), disc, logp

    def act(self, obs: Any, deterministic: bool = False, action_mask: Any = None) -> Any:
        """An action in the env's own format. `action_mask`: boolean mask of the Discrete part(s)."""
        u, disc, _ = self.propose(obs, self.layout.normalize_mask(action_mask), deterministic)
        return self.layout.to_env(np.tanh(u), disc)

    # ------------------------------------------------------------------ learning

    def _onehot(self, idx: torch.Tensor) -> torch.Tensor:
        """Option indices [..., K] -> concatenated one-hots [..., A] (float)."""
        parts = [nn.functional.one_hot(idx[..., k], n) for k, n in enumerate(self.layout.disc_sizes)]
        if not parts:
            return torch.zeros(*idx.shape[:-1], 0, device=idx.device)
        return torch.cat(parts, dim=-1).float()

    def _log_prob(self, p: PolicyParams, cont: torch.Tensor, disc: torch.Tensor) -> torch.Tensor:
        """log π(u, d | s) [...] for params [..., ·], raw u [..., D], indices [..., K]."""
        logp = L.normal_log_prob(cont, p.mean, p.std).sum(-1)
        for k, lp in enumerate(L.categorical_log_probs(p.logits, self.layout.disc_sizes)):
            logp = logp + lp.gather(-1, disc[..., k : k + 1]).squeeze(-1)
        return logp

    def _e_step_noise(self, s: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The E-step's random numbers for s states, drawn from the agent's generator outside the
        (compilable) loss: standard normals [s, N, D] for the continuous samples and uniforms [s, N, K]
        for the discrete ones ('sample' mode; empty when enumerating)."""
        cfg, gen = self.config, self.torch_gen
        enumerate_discrete = self.K > 0 and cfg.discrete_e_step == "enumerate"
        n = 1 if enumerate_discrete and not self.D else cfg.num_samples
        noise = torch.randn(s, n, self.D, generator=gen, device=self.device)
        k = 0 if enumerate_discrete else self.K
        return noise, torch.rand(s, n, k, generator=gen, device=self.device)

    def _candidates(self, obs: torch.Tensor, tp: PolicyParams, noise: torch.Tensor, uniform: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, int]:
        """E-step candidates for states obs [S, O] under target params tp, from `_e_step_noise`.
        Returns Q [S, M], log_prior [S, M], raw continuous samples [S, N, D], candidate one-hots
        [S or 1, M, A], and N (M = N * C)."""
        S, n = obs.shape[0], noise.shape[1]
        u = tp.mean[:, None] + tp.std[:, None] * noise  # [S, N, D]
        log_n = math.log(n)
        if self.K > 0 and self.config.discrete_e_step == "enumerate":
            c = self._combos.shape[0]
            log_pc = torch.zeros(S, c, device=self.device)
            for k, lp in enumerate(L.categorical_log_probs(tp.logits, self.layout.disc_sizes)):
                log_pc = log_pc + lp[:, self._combos[:, k]]
            log_prior = (log_pc[:, None, :] - log_n).expand(S, n, c).reshape(S, n * c)
            cont = torch.tanh(u)[:, :, None].expand(S, n, c, self.D).reshape(S, n * c, self.D)
            onehot = self._combo_onehot[None, None].expand(1, n, c, self.A).reshape(1, n * c, self.A)
        else:
            if self.K:  # N joint samples: each part drawn independently from the target policy (inverse CDF)
                # (u scaled by the CDF's own total: a rounding shortfall never picks a masked last option)
                cdfs = [lp.exp().cumsum(-1)[:, None, :]
                        for lp in L.categorical_log_probs(tp.logits, self.layout.disc_sizes)]
                idx = torch.stack([(cdf <= uniform[..., k : k + 1] * cdf[..., -1:]).sum(-1)
                                   for k, cdf in enumerate(cdfs)], dim=-1)
                onehot = self._onehot(idx)  # [S, N, A]
            else:
                onehot = torch.zeros(1, n, 0, device=self.device)
            log_prior = torch.full((S, n), -log_n, device=self.device)
            cont = torch.tanh(u)
        m = cont.shape[1]
        q = self.target_critic(obs[:, None].expand(S, m, obs.shape[-1]), cont, onehot.expand(S, m, self.A))
        return q, log_prior, u, onehot, n

    def sample_batch(self) -> SequenceBatch:
        """num_sequences windows: a demo_ratio share from the demonstrations (while there are any), in
        the spirit of RLPD (Ball et al. 2023), the rest from the agent's own replay."""
        cfg = self.config
        n_demo = round(cfg.demo_ratio * cfg.num_sequences) if self.demos.can_sample() else 0
        if n_demo == 0:
            return self.replay.sample(cfg.num_sequences, self.np_rng, self.device)
        if n_demo >= cfg.num_sequences or not self.replay.can_sample():
            batch = self.demos.sample(cfg.num_sequences, self.np_rng, self.device)
            return batch._replace(demo=torch.ones(cfg.num_sequences, dtype=torch.bool, device=self.device))
        own = self.replay.sample(cfg.num_sequences - n_demo, self.np_rng, self.device)[:-1]
        demo = self.demos.sample(n_demo, self.np_rng, self.device)[:-1]
        is_demo = torch.arange(cfg.num_sequences, device=self.device) >= cfg.num_sequences - n_demo
        return SequenceBatch(*(torch.cat(pair) for pair in zip(own, demo, strict=True)), demo=is_demo)

    def update(self, batch: SequenceBatch, stats: bool = True) -> dict[str, float]:
        """One learner step on a batch of sequences: critic (Retrace), policy (E- and M-step), duals.
        Returns the step's statistics, or {} without `stats` (about 20 more tensor operations and a sync)."""
        cfg = self.config
        noise, uniform = self._e_step_noise(batch.obs.shape[0] * batch.obs.shape[1])
        demo = batch.demo if batch.demo is not None else torch.zeros(batch.obs.shape[0], dtype=torch.bool,
                                                                     device=self.device)
        bc_weight = cfg.bc_weight * cfg.bc_decay ** self.learner_steps
        args = (batch._replace(demo=demo), noise, uniform, torch.tensor(bc_weight, device=self.device),
                bc_weight > 1e-6, stats)
        try:
            loss, eta, values = self._loss_fn(*args)
        except torch._dynamo.exc.BackendCompilerFailed as e:  # e.g. no C compiler: same update, unfused
            warnings.warn(f"torch.compile failed, learning without it: {str(e).splitlines()[0]}", stacklevel=2)
            self._loss_fn = self._losses
            loss, eta, values = self._loss_fn(*args)

        for opt in (self.actor_opt, self.critic_opt, self.dual_opt):
            opt.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.max_grad_norm is not None:
            nn.utils.clip_grad_norm_(self.actor.parameters(), cfg.max_grad_norm)
            nn.utils.clip_grad_norm_(self.critic.parameters(), cfg.max_grad_norm)
        self.actor_opt.step()
        self.critic_opt.step()
        self.dual_opt.step()
        with torch.no_grad():
            if eta is not None:
                self.duals["temperature"].copy_(eta + torch.log(-torch.expm1(-eta)))  # inverse softplus
            for p in self.duals.values():
                p.clamp_(L.MIN_RAW_DUAL, L.MAX_RAW_DUAL)

        self.learner_steps += 1
        if self.learner_steps % cfg.target_update_period == 0:
            hard_update(self.target_actor, self.actor)
            hard_update(self.target_critic, self.critic)
        if values is None:
            return {}
        return dict(zip(self._stat_names(), values.tolist(), strict=True))

    def _stat_names(self) -> list[str]:
        names = ["loss/critic", "loss/policy", "loss/dual", "loss/bc", "q/mean", "q/retrace_target",
                 "retrace/c_mean", "dual/temperature", "kl/q_over_eps"]
        if self.D:
            names += ["dual/alpha_mean", "dual/alpha_std", "kl/mean_over_eps", "kl/std_over_eps", "policy/std"]
        if self.K:
            names += ["dual/alpha_disc", "kl/disc_over_eps"]
        return names

    def _losses(self, batch: SequenceBatch, noise: torch.Tensor, uniform: torch.Tensor, bc_weight: torch.Tensor,
                bc_on: bool, stats: bool) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
        """The learner step's total loss (critic + policy + duals), the exactly solved temperature (or None)
        and, with `stats`, the step's statistics [len(_stat_names())]. Tensors in, tensors out, no host
        sync and no side effect: `torch.compile` fuses it whole (MPOConfig.compile)."""
        cfg, lay = self.config, self.layout
        b, t1, o = batch.obs.shape
        t = t1 - 1
        obs = batch.obs.float()
        flat_obs = obs.reshape(b * t1, o)
        flat_mask = batch.masks.reshape(b * t1, self.A) if self.A else None
        cont_taken = torch.tanh(batch.cont)
        onehot_taken = self._onehot(batch.disc)

        eta = None
        with torch.no_grad():
            tp = self.target_actor(flat_obs, flat_mask)
            q, log_prior, samples, cand_onehot, n = self._candidates(flat_obs, tp, noise, uniform)
            v = (log_prior.exp() * q).sum(-1).reshape(b, t1)  # V(s) = E_π' Q'(s, ·)
            q_taken_target = self.target_critic(obs[:, :t], cont_taken, onehot_taken)
            tp_seq = PolicyParams(*(x.reshape(b, t1, -1)[:, :t] for x in tp))
            c = truncated_importance_weights(self._log_prob(tp_seq, batch.cont, batch.disc), batch.log_mu,
                                             cfg.retrace_lambda)
            targets = retrace_targets(batch.rewards, q_taken_target, v[:, 1:], c, batch.terminated,
                                      batch.truncated, cfg.gamma)
            valid = valid_steps(batch.terminated, batch.truncated)
            if cfg.temperature_solve == "exact":
                eta = L.solve_temperature(q, log_prior, cfg.epsilon)
        temperature = eta if eta is not None else L.softplus_dual(self.duals["temperature"])
        weights = L.e_step_weights(q, log_prior, temperature)  # [S, M]

        loss_critic = L.critic_loss(self.critic(obs[:, :t], cont_taken, onehot_taken), targets, valid)

        op = self.actor(flat_obs, flat_mask)
        zero = obs.new_zeros(())
        loss_policy, loss_dual = zero, zero
        kl_mean = kl_std = kl_disc = obs.new_zeros(0)
        if self.D:
            w_cont = weights.reshape(weights.shape[0], n, -1).sum(-1)  # continuous marginal [S, N]
            g = L.gaussian_m_step(samples, w_cont, op.mean, op.std, tp.mean, tp.std,
                                  L.softplus_dual(self.duals["alpha_mean"]), L.softplus_dual(self.duals["alpha_std"]),
                                  cfg.epsilon_mean, cfg.epsilon_stddev, cfg.per_dim_kl)
            loss_policy, loss_dual = loss_policy + g.loss_policy, loss_dual + g.loss_dual
            kl_mean, kl_std = g.kl_a, g.kl_b
        if self.K:
            marg = torch.einsum("sm,sma->sa", weights, cand_onehot.expand(weights.shape[0], -1, -1))
            cat = L.categorical_m_step(list(torch.split(marg, list(lay.disc_sizes), dim=-1)),
                                       L.categorical_log_probs(op.logits, lay.disc_sizes),
                                       L.categorical_log_probs(tp.logits, lay.disc_sizes),
                                       L.softplus_dual(self.duals["alpha_disc"]), cfg.epsilon_discrete)
            loss_policy, loss_dual = loss_policy + cat.loss_policy, loss_dual + cat.loss_dual
            kl_disc = cat.kl_a
        if cfg.temperature_solve == "gradient":
            loss_dual = loss_dual + L.temperature_dual_loss(q, log_prior, temperature, cfg.epsilon)
        loss_bc = zero
        if bc_on:
            # TD3+BC-style pull towards the demonstrated actions, decaying: it holds the policy near what
            # works while the critic learns. The Gaussian's mean only (the target's std), so σ is not shrunk.
            # Over the batch's demonstration sequences (weight 0 for the agent's own; none: no pull).
            seq = PolicyParams(*(x.reshape(b, t1, -1)[:, :t] for x in op))
            loss_bc = L.behaviour_cloning_loss(seq, tp_seq.std, batch.cont, batch.disc, lay.disc_sizes,
                                               weight=batch.demo.float())
            loss_policy = loss_policy + bc_weight * loss_bc
        loss = loss_critic + loss_policy + loss_dual
        if not stats:
            return loss, eta, None
        with torch.no_grad():
            kl_q = L.nonparametric_kl(q, log_prior, temperature.detach()).mean()
            values = [loss_critic, loss_policy, loss_dual, loss_bc, q.mean(), (targets * valid).sum() / valid.sum(),
                      c.mean(), temperature.detach().squeeze(), kl_q / cfg.epsilon]
            if self.D:
                values += [L.softplus_dual(self.duals["alpha_mean"]).mean(),
                           L.softplus_dual(self.duals["alpha_std"]).mean(), kl_mean.mean() / cfg.epsilon_mean,
                           kl_std.mean() / cfg.epsilon_stddev, op.std.mean()]
            if self.K:
                values += [L.softplus_dual(self.duals["alpha_disc"]).mean(), kl_disc.mean() / cfg.epsilon_discrete]
            return loss, eta, torch.stack([v.detach().float().reshape(()) for v in values])

    def learn(self, env: gym.Env, total_steps: int, callback: Callback | None = None, *,
              log_dir: str | Path | None = None, progress: bool = True, log_interval: int = 100,
              checkpoint_path: str | Path | None = None, checkpoint_interval: int = 0,
              checkpoint_replay: bool = False, checkpoint_extra: Callable[[], dict] | None = None) -> MPOAgent:
        """Run `total_steps` more env steps, learning as configured. Step counters continue across calls
        (and across save/load). Every episode is reset with episode_seed(config.seed, episodes): every seed
        has its own scenario stream, a function of the episode counter alone, so a resumed run continues it
        exactly. Each call starts a fresh episode; one left unfinished by the previous call ends there in
        the replay (truncated), so no sequence runs from it into the next.
        callback(info) is called at every episode end with a dict (agent, episode, episode_return,
        episode_length, env_steps, learner_steps, stats); returning False stops training.
        With checkpoint_path, a checkpoint is written every checkpoint_interval env steps (0: only at the end),
        after the step's episode end if it has one (so its counters never replay a finished episode), with
        `checkpoint_extra()` as its `extra` (e.g. the caller's own training state)."""
        from torch.utils.tensorboard import SummaryWriter

        cfg, lay = self.config, self.layout
        # purge_step: what a run killed after its last checkpoint logged beyond it is hidden, not doubled
        writer = SummaryWriter(str(log_dir), purge_step=self.env_steps or None) if log_dir is not None else None
        bar = tqdm(total=total_steps, disable=not progress, desc="MPO", unit="step", dynamic_ncols=True)
        self.replay.cut()
        obs, info = env.reset(seed=episode_seed(cfg.seed, self.episodes))

        def save() -> None:
            self.save(checkpoint_path, include_replay=checkpoint_replay,  # type: ignore[arg-type]
                      extra=checkpoint_extra() if checkpoint_extra is not None else None)

        mask = lay.normalize_mask(info.get("action_mask"))
        ep_return, ep_len, stats = 0.0, 0, {}
        try:
            for _ in range(total_steps):
                u, disc, logp = self.propose(obs, mask)
                action = lay.to_env(np.tanh(u), disc)
                next_obs, reward, terminated, truncated, info = env.step(action)
                next_mask = lay.normalize_mask(info.get("action_mask"))
                self.replay.add(np.asarray(obs, np.float32).ravel(), u, disc, logp, float(reward), bool(terminated),
                                bool(truncated), mask, np.asarray(next_obs, np.float32).ravel(), next_mask)
                self.env_steps += 1
                ep_return += float(reward)
                ep_len += 1
                if self.env_steps > cfg.learning_starts and (self.replay.can_sample() or self.demos.can_sample()):
                    self._update_debt += cfg.updates_per_step
                    while self._update_debt >= 1.0:
                        self._update_debt -= 1.0
                        logged = (self.learner_steps + 1) % log_interval == 0 or not stats
                        step_stats = self.update(self.sample_batch(), stats=logged)
                        if logged:
                            stats = step_stats
                            if writer is not None:
                                for k, v in stats.items():
                                    writer.add_scalar(k, v, self.env_steps)
                bar.update(1)
                if terminated or truncated:
                    self.episodes += 1
                    if writer is not None:
                        writer.add_scalar("episode/return", ep_return, self.env_steps)
                        writer.add_scalar("episode/length", ep_len, self.env_steps)
                    bar.set_postfix(ep=self.episodes, ret=f"{ep_return:.1f}", refresh=False)
                    keep_going = callback({"agent": self, "episode": self.episodes, "episode_return": ep_return,
                                           "episode_length": ep_len, "env_steps": self.env_steps,
                                           "learner_steps": self.learner_steps, "stats": stats}) if callback else None
                    if keep_going is False:
                        break
                    obs, info = env.reset(seed=episode_seed(cfg.seed, self.episodes))
                    mask = lay.normalize_mask(info.get("action_mask"))
                    ep_return, ep_len = 0.0, 0
                else:
                    obs, mask = next_obs, next_mask
                if checkpoint_path is not None and checkpoint_interval and self.env_steps % checkpoint_interval == 0:
                    save()
        finally:
            bar.close()
            if writer is not None:
                writer.close()
        if checkpoint_path is not None:
            save()
        return self

    def evaluate(self, env: gym.Env, episodes: int = 10, seed: int | None = None,
                 deterministic: bool = True) -> list[float]:
        """Undiscounted return of each of `episodes` episodes (no learning, nothing stored)."""
        returns = []
        for i in range(episodes):
            obs, info = env.reset(seed=None if seed is None else seed + i)
            total, done = 0.0, False
            while not done:
                obs, r, term, trunc, info = env.step(self.act(obs, deterministic, info.get("action_mask")))
                total += float(r)
                done = term or trunc
            returns.append(total)
        return returns

    # ------------------------------------------------------------------ checkpoints

    def state_dict(self, include_replay: bool = False, include_demos: bool = True,
                   extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """Everything needed to resume, as tensors and primitive containers (torch.load(weights_only=True)).
        The demonstrations are part of the training state (a resumed run keeps mixing them in). `extra`:
        the caller's own state (tensors and primitives too), kept as it is under "extra"."""
        np_state = np.random.get_state()
        state: dict[str, Any] = {
            "format": CHECKPOINT_FORMAT,
            "config": self.config.to_dict(),
            "observation_space": space_to_dict(self.observation_space),
            "action_space": space_to_dict(self.action_space),
            "networks": {name: getattr(self, name).state_dict()
                         for name in ("actor", "critic", "target_actor", "target_critic", "duals")},
            "optimizers": {name: getattr(self, name).state_dict() for name in ("actor_opt", "critic_opt", "dual_opt")},
            "counters": {"env_steps": self.env_steps, "learner_steps": self.learner_steps, "episodes": self.episodes,
                         "update_debt": self._update_debt},
            "rng": {
                "agent_numpy": self.np_rng.bit_generator.state,
                "agent_torch": self.torch_gen.get_state(),
                "torch": torch.get_rng_state(),
                "torch_cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
                "numpy": [np_state[0], torch.from_numpy(np_state[1].astype(np.int64)), *np_state[2:]],
                "python": random.getstate(),
            },
            "replay": self.replay.state_dict() if include_replay else None,
            "demos": self.demos.state_dict() if include_demos and len(self.demos) else None,
            "extra": extra,
        }
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"not an MPO checkpoint (format {state.get('format')!r}, expected {CHECKPOINT_FORMAT!r})")
        for name, sd in state["networks"].items():
            getattr(self, name).load_state_dict(sd)
        for name, sd in state["optimizers"].items():
            getattr(self, name).load_state_dict(sd)
        c = state["counters"]
        self.env_steps, self.learner_steps, self.episodes = c["env_steps"], c["learner_steps"], c["episodes"]
        self._update_debt = float(c["update_debt"])
        r = state["rng"]
        self.np_rng.bit_generator.state = r["agent_numpy"]
        self.torch_gen.set_state(r["agent_torch"])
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
