"""Retrace targets against a brute-force evaluation of the definition, and its special cases."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ecoassist.agents.mpo.retrace import retrace_targets, truncated_importance_weights, valid_steps


def brute_force_retrace(r, q, v, c, term, trunc, gamma):
    """G_t = Q_t + sum_{k>=t} γ^{k-t} (prod_{i=t+1..k} c_i) δ_k, δ_k = r_k + γ (1 - term_k) V_{k+1} - Q_k,
    the sum stopping after the first episode end at or after t, or at the window's end."""
    b, t_len = r.shape
    out = np.zeros((b, t_len))
    for i in range(b):
        for t in range(t_len):
            total, trace = q[i, t], 1.0
            for k in range(t, t_len):
                if k > t:
                    trace *= c[i, k]
                delta = r[i, k] + gamma * (0.0 if term[i, k] else v[i, k]) - q[i, k]
                total += gamma ** (k - t) * trace * delta
                if term[i, k] or trunc[i, k]:
                    break
            out[i, t] = total
    return out


def _random_batch(seed, b=6, t=15, p_term=0.1, p_trunc=0.1):
    rng = np.random.default_rng(seed)
    r, q, v = rng.normal(size=(b, t)), rng.normal(size=(b, t)), rng.normal(size=(b, t))
    log_pi, log_mu = rng.normal(size=(b, t)), rng.normal(size=(b, t))
    term, trunc = rng.random((b, t)) < p_term, rng.random((b, t)) < p_trunc
    return r, q, v, log_pi, log_mu, term, trunc


def _t(x):
    return torch.as_tensor(x, dtype=torch.float64 if x.dtype != bool else torch.bool)


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("lam", [1.0, 0.9])
def test_retrace_equals_brute_force(seed, lam):
    gamma = 0.97
    r, q, v, log_pi, log_mu, term, trunc = _random_batch(seed)
    c = truncated_importance_weights(_t(log_pi), _t(log_mu), lam)
    c_np = lam * np.minimum(1.0, np.exp(log_pi - log_mu))
    np.testing.assert_allclose(c.numpy(), c_np, rtol=1e-12)
    got = retrace_targets(_t(r), _t(q), _t(v), c, _t(term), _t(trunc), gamma).numpy()
    want = brute_force_retrace(r, q, v, c_np, term, trunc, gamma)
    valid = valid_steps(_t(term), _t(trunc)).numpy().astype(bool)
    # Every step equals the definition (steps after an episode end start their own truncated sum).
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)
    assert valid[:, 0].all() and (~valid).any()


def test_on_policy_lambda_one_is_n_step_td():
    """π = μ and λ = 1 give c = 1; the corrections γ^k (V_k - Q_k) have zero mean under π and vanish
    exactly when V(s) = Q(s, a_taken) (a one-point policy), leaving the n-step TD target."""
    gamma, rng = 0.99, np.random.default_rng(0)
    b, t = 4, 15
    r, q = rng.normal(size=(b, t)), rng.normal(size=(b, t))
    v_final = rng.normal(size=b)
    v = np.concatenate([q[:, 1:], v_final[:, None]], axis=1)  # V(s_{t+1}) = Q(s_{t+1}, a_{t+1})
    log_p = rng.normal(size=(b, t))
    c = truncated_importance_weights(_t(log_p), _t(log_p), 1.0)
    assert torch.all(c == 1.0)
    no = np.zeros((b, t), bool)
    got = retrace_targets(_t(r), _t(q), _t(v), c, _t(no), _t(no), gamma).numpy()
    for k in range(t):
        n = t - k
        n_step = sum(gamma**j * r[:, k + j] for j in range(n)) + gamma**n * v_final
        np.testing.assert_allclose(got[:, k], n_step, rtol=1e-10)


def test_on_policy_expectation_is_n_step_td_in_expectation():
    """A two-action bandit chain, π = μ uniform, λ = 1: averaged over sampled actions the Retrace target
    equals the expected n-step return (the V - Q corrections cancel in expectation)."""
    gamma, t, b = 0.9, 6, 200_000
    rng = np.random.default_rng(1)
    q_table = np.array([1.0, -2.0])  # Q(s, a) for either action in every state
    v = q_table.mean()
    a = rng.integers(0, 2, size=(b, t))
    r = np.where(a == 0, 0.5, -0.5) + rng.normal(scale=0.1, size=(b, t))
    no = np.zeros((b, t), bool)
    c = torch.ones(b, t, dtype=torch.float64)
    got = retrace_targets(_t(r), _t(q_table[a]), _t(np.full((b, t), v)), c, _t(no), _t(no), gamma).numpy()
    n_step = (r * gamma ** np.arange(t)).sum(1) + gamma**t * v
    assert got[:, 0].mean() == pytest.approx(n_step.mean(), abs=0.01)
    assert np.abs(got[:, 0] - n_step).max() > 0.1  # per sample they differ: the test is not trivial


def test_terminal_cuts_and_truncation_bootstraps():
    gamma = 0.5
    r = torch.tensor([[1.0, 2.0, 3.0]], dtype=torch.float64)
    q = torch.zeros(1, 3, dtype=torch.float64)
    v = torch.tensor([[10.0, 20.0, 30.0]], dtype=torch.float64)
    c = torch.ones(1, 3, dtype=torch.float64)
    f = torch.zeros(1, 3, dtype=torch.bool)
    term = f.clone()
    term[0, 1] = True
    g = retrace_targets(r, q, v, c, term, f, gamma)
    assert g[0, 1] == 2.0  # terminal: reward only
    assert g[0, 0] == 1.0 + gamma * 10.0 + gamma * (2.0 - 0.0)  # = r0 + γ V1 + γ c1 (G1 - Q1)
    trunc = f.clone()
    trunc[0, 1] = True
    g = retrace_targets(r, q, v, c, f, trunc, gamma)
    assert g[0, 1] == 2.0 + gamma * 20.0  # truncated: bootstrap from V of the final observation
    assert g[0, 2] == 3.0 + gamma * 30.0  # the next episode's step, its own target
    assert valid_steps(f, trunc).tolist() == [[1.0, 1.0, 0.0]]
