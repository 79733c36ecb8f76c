"""E-step and M-step losses on toy batches."""

from __future__ import annotations

import math

import pytest
import torch

from ecoassist.agents.mpo import losses as L
from ecoassist.agents.mpo.networks import MASKED_LOGIT


def _toy_e_step(seed: int = 0, s: int = 64, m: int = 20, masked: bool = True):
    g = torch.Generator().manual_seed(seed)
    q = 5.0 * torch.randn(s, m, generator=g)
    logits = torch.randn(s, m, generator=g)
    if masked:  # forbid a quarter of the candidates
        logits = torch.where(torch.rand(s, m, generator=g) < 0.25, torch.full_like(logits, MASKED_LOGIT), logits)
        logits[:, 0] = 0.0  # keep one allowed per state
    return q, torch.log_softmax(logits, dim=-1)


def _kl_direct(w: torch.Tensor, log_prior: torch.Tensor) -> torch.Tensor:
    """KL(q || prior) summed over the allowed candidates only (brute force)."""
    allowed = log_prior > -1e6
    return torch.where(allowed & (w > 0), w * (w.log() - log_prior), torch.zeros_like(w)).sum(-1)


def test_e_step_weights_normalised_and_zero_on_masked():
    q, log_prior = _toy_e_step()
    w = L.e_step_weights(q, log_prior, torch.tensor(2.0))
    torch.testing.assert_close(w.sum(-1), torch.ones(q.shape[0]))
    assert torch.all(w[log_prior < -1e6] == 0.0)
    assert torch.all(w >= 0)


def test_nonparametric_kl_matches_direct_formula():
    q, log_prior = _toy_e_step()
    eta = torch.tensor(1.5)
    w = L.e_step_weights(q, log_prior, eta)
    torch.testing.assert_close(L.nonparametric_kl(q, log_prior, eta), _kl_direct(w, log_prior), atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize("eps", [0.01, 0.1, 1.0])
def test_exact_dual_solve_meets_kl_bound(eps):
    q, log_prior = _toy_e_step(seed=1)
    eta = L.solve_temperature(q, log_prior, eps)
    w = L.e_step_weights(q, log_prior, eta)
    kl = _kl_direct(w, log_prior).mean().item()
    assert kl == pytest.approx(eps, rel=1e-3)
    # and it is the minimiser of the convex dual g(η): g'(η) = ε - KL = 0
    eta_var = eta.clone().requires_grad_(True)
    L.temperature_dual_loss(q, log_prior, eta_var, eps).backward()
    assert abs(eta_var.grad.item()) < 1e-3 * (1.0 + q.abs().mean().item())


def test_exact_dual_solve_flat_q_keeps_prior():
    q = torch.zeros(8, 10)
    log_prior = torch.full((8, 10), -math.log(10))
    eta = L.solve_temperature(q, log_prior, 0.1)
    torch.testing.assert_close(L.e_step_weights(q, log_prior, eta), log_prior.exp())


def test_gradient_dual_converges_to_kl_bound():
    q, log_prior = _toy_e_step(seed=2)
    eps = 0.1
    raw = torch.nn.Parameter(torch.tensor([L.inverse_softplus(10.0)]))
    opt = torch.optim.Adam([raw], lr=0.05)
    for _ in range(1500):
        opt.zero_grad()
        L.temperature_dual_loss(q, log_prior, L.softplus_dual(raw), eps).backward()
        opt.step()
    w = L.e_step_weights(q, log_prior, L.softplus_dual(raw))
    assert _kl_direct(w, log_prior).mean().item() == pytest.approx(eps, rel=0.05)


def test_gaussian_kl_closed_form_against_monte_carlo():
    torch.manual_seed(0)
    mp, sp, mq, sq = torch.tensor([0.3]), torch.tensor([0.5]), torch.tensor([-0.1]), torch.tensor([0.8])
    x = mp + sp * torch.randn(400_000, 1)
    mc = (L.normal_log_prob(x, mp, sp) - L.normal_log_prob(x, mq, sq)).mean()
    assert L.gaussian_kl(mp, sp, mq, sq).item() == pytest.approx(mc.item(), abs=5e-3)


def test_masked_categorical_kl_is_kl_over_allowed_options():
    mask = torch.tensor([[True, False, True], [True, True, False]])
    a, b = torch.randn(2, 3), torch.randn(2, 3)
    lp = torch.log_softmax(torch.where(mask, a, torch.full_like(a, MASKED_LOGIT)), -1)
    lq = torch.log_softmax(torch.where(mask, b, torch.full_like(b, MASKED_LOGIT)), -1)
    assert torch.all(lp.exp()[~mask] == 0.0)
    expected = torch.stack([
        torch.nn.functional.kl_div(torch.log_softmax(b[i, mask[i]], -1), torch.log_softmax(a[i, mask[i]], -1),
                                   log_target=True, reduction="sum") for i in range(2)])
    torch.testing.assert_close(L.categorical_kl(lp, lq), expected)


def _run_m_step(per_dim: bool, steps: int = 600):
    """A Gaussian and a categorical per state fitted to an E-step that wants to move far away: without
    the KL constraints the fit would move the mean ~1.5 and shrink the std ~5x."""
    torch.manual_seed(0)
    s, n, d, k = 32, 64, 2, 4
    eps_mean, eps_std, eps_disc = 0.1, 0.01, 0.1
    t_mean, t_std = torch.zeros(s, d), torch.full((s, d), 0.5)
    t_logits = torch.zeros(s, k)
    samples = t_mean[:, None] + t_std[:, None] * torch.randn(s, n, d)
    q = -((samples - 1.5) ** 2).sum(-1) * 20.0  # sharply prefers actions near 1.5
    log_prior = torch.full((s, n), -math.log(n))
    w = L.e_step_weights(q, log_prior, L.solve_temperature(q, log_prior, 1.0))  # a far target
    q_disc = torch.zeros(s, k)
    q_disc[:, 3] = 1.0  # the E-step puts everything on option 3

    mean_raw = torch.zeros(s, d, requires_grad=True)
    std_raw = torch.full((s, d), math.log(0.5), requires_grad=True)
    logits = torch.zeros(s, k, requires_grad=True)
    n_alpha = d if per_dim else 1
    duals = [torch.nn.Parameter(torch.full((n,), L.inverse_softplus(1.0))) for n in (n_alpha, n_alpha, 1)]
    opt = torch.optim.Adam([mean_raw, std_raw, logits], lr=0.01)
    dual_opt = torch.optim.Adam(duals, lr=0.05)
    for _ in range(steps):
        g = L.gaussian_m_step(samples, w, mean_raw, std_raw.exp(), t_mean, t_std, L.softplus_dual(duals[0]),
                              L.softplus_dual(duals[1]), eps_mean, eps_std, per_dim)
        c = L.categorical_m_step([q_disc], [torch.log_softmax(logits, -1)], [torch.log_softmax(t_logits, -1)],
                                 L.softplus_dual(duals[2]), eps_disc)
        opt.zero_grad()
        dual_opt.zero_grad()
        (g.loss_policy + g.loss_dual + c.loss_policy + c.loss_dual).backward()
        opt.step()
        dual_opt.step()
    return g.kl_a, g.kl_b, c.kl_a, (eps_mean, eps_std, eps_disc), mean_raw.detach()


@pytest.mark.parametrize("per_dim", [True, False])
def test_m_step_kls_stay_near_their_bounds(per_dim):
    kl_mean, kl_std, kl_disc, (e_m, e_s, e_d), mean = _run_m_step(per_dim)
    # constraints active (the target is far) and met within the slack of a dual ascent
    for kl, eps in ((kl_mean, e_m), (kl_std, e_s), (kl_disc, e_d)):
        assert torch.all(kl > 0.7 * eps), (kl, eps)
        assert torch.all(kl < 1.3 * eps), (kl, eps)
    # the unconstrained solution is far beyond the bound: KL of the mean move alone would be ~ 18
    assert mean.mean().item() < 0.5
