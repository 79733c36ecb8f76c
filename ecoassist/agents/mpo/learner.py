"""`MPOLearner`: the learning side of MPO. It owns the actor and critic networks, their target
copies, the dual variables (η and the α's), the three Adam optimizers and the E-step's random
generator, and turns one `SequenceBatch` into one update (`update`): critic on Retrace targets,
policy by the E- and M-step, duals, the periodic target copy. The loss is one pure function
(`_losses`) that `torch.compile` fuses whole (MPOConfig.compile).

Continuous part: a Gaussian over the raw proposal u; the critic sees tanh(u) (networks.py).
Hybrid E-step (default 'enumerate'): N continuous samples from the target policy, each paired with
every discrete joint option c (C = prod n_k candidates per sample), weighted by the target policy's
probability of c; the continuous M-step uses the weights summed over c, each categorical part the
weights summed onto its options. 'sample' mode instead draws N joint samples.

Freezing: `with learner.frozen("policy", "duals"): ...` holds those parts for the updates inside the
block, e.g. while the critic learns Q of a fixed starting policy (pipelines/warm_start.py). A frozen
part's optimizer still steps, with learning rate 0: its parameters stay exactly where they are while
its Adam moments go on following the gradients, exactly as if its learning rate had been set to 0
for the block. The losses are computed as ever, so the statistics still report, e.g., the KLs that
would pull a frozen policy. Under temperature_solve="exact" η is solved per batch, not learnt, and is
recorded even while the duals are frozen.
"""

from __future__ import annotations

import copy
import itertools
import math
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, Literal

import torch
from torch import nn

from ecoassist.agents.mpo import losses as L
from ecoassist.agents.mpo.config import MPOConfig
from ecoassist.agents.mpo.networks import Actor, Critic, PolicyParams, hard_update
from ecoassist.agents.mpo.replay import SequenceBatch
from ecoassist.agents.mpo.retrace import retrace_targets, truncated_importance_weights, valid_steps
from ecoassist.agents.mpo.spaces import ActionLayout

MAX_ENUMERATED = 256  # discrete joint options paired with each continuous sample in 'enumerate' mode
Part = Literal["policy", "critic", "duals"]  # what `frozen` can hold: the actor, the critic, η and the α's
NETWORKS = ("actor", "critic", "target_actor", "target_critic", "duals")  # checkpoint keys = attribute names
OPTIMIZERS = {"policy": "actor_opt", "critic": "critic_opt", "duals": "dual_opt"}


class MPOLearner:
    """The networks, duals and optimizers of an MPO agent for `layout` over observations of `obs_dim`.

        learner = MPOLearner(obs_dim, ActionLayout.from_space(action_space), MPOConfig(), device)
        stats = learner.update(batch)                     # one learner step
        with learner.frozen("policy", "duals"):           # critic-only updates (module docstring)
            ...
    """

    def __init__(self, obs_dim: int, layout: ActionLayout, config: MPOConfig, device: torch.device) -> None:
        self.config = cfg = config
        self.layout = lay = layout
        self.device = dev = device
        self.D, self.K, self.A = lay.cont_dim, len(lay.disc_sizes), lay.mask_dim

        with torch.random.fork_rng(devices=[]):  # seeded initialisation, global RNG left as it was
            torch.manual_seed(cfg.seed)
            self.actor = Actor(obs_dim, self.D, lay.disc_sizes, cfg.hidden_sizes, cfg.init_std, cfg.min_std)
            self.critic = Critic(obs_dim, self.D, self.A, cfg.hidden_sizes)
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

        self.generator = torch.Generator(device=dev)  # the E-step's samples
        self.generator.manual_seed(cfg.seed)
        self.steps = 0
        self.frozen_parts: tuple[Part, ...] = ()

    # ------------------------------------------------------------------ freezing and targets

    @contextmanager
    def frozen(self, *parts: Part) -> Iterator[None]:
        """Hold `parts` ("policy", "critic", "duals") where they are for the updates inside the block;
        their learning rates are restored when it ends (module docstring)."""
        unknown = sorted(set(parts) - set(OPTIMIZERS))
        if unknown:
            raise ValueError(f"cannot freeze {unknown[0]!r}: the parts are {', '.join(OPTIMIZERS)}")
        groups = [g for part in parts for g in getattr(self, OPTIMIZERS[part]).param_groups]
        lrs = [g["lr"] for g in groups]
        before = self.frozen_parts
        for g in groups:
            g["lr"] = 0.0
        self.frozen_parts = tuple(dict.fromkeys((*before, *parts)))
        try:
            yield
        finally:
            for g, lr in zip(groups, lrs, strict=True):
                g["lr"] = lr
            self.frozen_parts = before

    def sync_targets(self, critic: bool = True) -> None:
        """Copy the online actor (and the critic) into the target networks."""
        hard_update(self.target_actor, self.actor)
        if critic:
            hard_update(self.target_critic, self.critic)

    # ------------------------------------------------------------------ checkpoints

    def state_dict(self) -> dict[str, dict[str, Any]]:
        """{"networks": ..., "optimizers": ...} as the checkpoint format keeps them (NETWORKS, OPTIMIZERS)."""
        return {"networks": {name: getattr(self, name).state_dict() for name in NETWORKS},
                "optimizers": {name: getattr(self, name).state_dict() for name in OPTIMIZERS.values()}}

    def load_state_dict(self, networks: dict[str, Any], optimizers: dict[str, Any]) -> None:
        for name, sd in networks.items():
            getattr(self, name).load_state_dict(sd)
        for name, sd in optimizers.items():
            getattr(self, name).load_state_dict(sd)

    # ------------------------------------------------------------------ the update

    def update(self, batch: SequenceBatch, stats: bool = True) -> dict[str, float]:
        """One learner step on a batch of sequences: critic (Retrace), policy (E- and M-step), duals.
        Returns the step's statistics, or {} without `stats` (about 20 more tensor operations and a sync)."""
        cfg = self.config
        noise, uniform = self._e_step_noise(batch.obs.shape[0] * batch.obs.shape[1])
        demo = batch.demo if batch.demo is not None else torch.zeros(batch.obs.shape[0], dtype=torch.bool,
                                                                     device=self.device)
        bc_weight = cfg.bc_weight * cfg.bc_decay ** self.steps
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

        self.steps += 1
        if self.steps % cfg.target_update_period == 0:
            self.sync_targets()
        if values is None:
            return {}
        return dict(zip(self.stat_names(), values.tolist(), strict=True))

    def stat_names(self) -> list[str]:
        names = ["loss/critic", "loss/policy", "loss/dual", "loss/bc", "q/mean", "q/retrace_target",
                 "retrace/c_mean", "dual/temperature", "kl/q_over_eps"]
        if self.D:
            names += ["dual/alpha_mean", "dual/alpha_std", "kl/mean_over_eps", "kl/std_over_eps", "policy/std"]
        if self.K:
            names += ["dual/alpha_disc", "kl/disc_over_eps"]
        return names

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
        """The E-step's random numbers for s states, drawn from the learner's generator outside the
        (compilable) loss: standard normals [s, N, D] for the continuous samples and uniforms [s, N, K]
        for the discrete ones ('sample' mode; empty when enumerating)."""
        cfg, gen = self.config, self.generator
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

    def _losses(self, batch: SequenceBatch, noise: torch.Tensor, uniform: torch.Tensor, bc_weight: torch.Tensor,
                bc_on: bool, stats: bool) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
        """The learner step's total loss (critic + policy + duals), the exactly solved temperature (or None)
        and, with `stats`, the step's statistics [len(stat_names())]. Tensors in, tensors out, no host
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
