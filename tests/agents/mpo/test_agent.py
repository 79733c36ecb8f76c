"""MPOAgent (its policy, learner and loop): action formats, masks, config validation, replay windows,
checkpoints."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from pydantic import ValidationError

from ecoassist.agents.mpo import MPOAgent, MPOConfig, SequenceReplay
from ecoassist.agents.mpo import losses as L
from tests.agents.mpo.toy_envs import ShiftEnv

SMALL = {"hidden_sizes": (32, 32), "batch_size": 32, "retrace_steps": 7, "num_samples": 8, "learning_starts": 50,
         "device": "cpu"}
OBS = spaces.Box(-1.0, 1.0, (3,), np.float32)


def small(**kw) -> MPOConfig:
    return MPOConfig(**{**SMALL, **kw})


# ------------------------------------------------------------------ config


def test_paper_preset_and_training_default():
    p = MPOConfig.paper()
    assert (p.actor_lr, p.critic_lr, p.epsilon, p.epsilon_mean, p.epsilon_stddev, p.epsilon_discrete) == (
        1e-5, 1e-5, 0.1, 0.1, 1e-3, 0.1)
    assert (p.init_alpha_continuous, p.init_alpha_discrete, p.gamma, p.retrace_steps, p.hidden_sizes) == (
        10.0, 10.0, 0.99, 15, (256, 256, 256))
    assert (p.batch_size, p.num_samples, p.num_sequences) == (256, 20, 16)
    assert MPOConfig().actor_lr == 3e-4


@pytest.mark.parametrize(("field", "value"), [
    ("actor_lr", -1.0), ("epsilon_stddev", 0.0), ("gamma", 1.5), ("retrace_lambda", 2.0), ("num_samples", 0),
    ("hidden_sizes", (256, 0)), ("device", "tpu"), ("temperature_solve", "newton"), ("batch_size", 8),
    ("no_such_option", 1),
])
def test_bad_config_value_names_the_field(field, value):
    with pytest.raises(ValidationError, match=field):
        MPOConfig(**{field: value})


def test_config_is_frozen():
    with pytest.raises(ValidationError):
        MPOConfig().actor_lr = 1.0  # type: ignore[misc]


# ------------------------------------------------------------------ action formats


@pytest.mark.parametrize("space", [
    spaces.Box(np.array([-2.0, 0.0], np.float32), np.array([2.0, 10.0], np.float32)),
    spaces.Discrete(4, start=1),
    spaces.Tuple((spaces.Box(-1.0, 1.0, (2,), np.float32), spaces.Discrete(3))),
    spaces.Tuple((spaces.Discrete(2), spaces.Box(-1.0, 1.0, (1,), np.float32), spaces.Discrete(3))),
    spaces.Dict({"torque": spaces.Box(-5.0, 5.0, (1,), np.float32), "gear": spaces.Discrete(3)}),
    spaces.Dict({"torque": spaces.Box(-1.0, 1.0, (1,), np.float32), "a": spaces.Discrete(2), "b": spaces.Discrete(5)}),
])
@pytest.mark.parametrize("deterministic", [False, True])
def test_act_returns_env_format(space, deterministic):
    agent = MPOAgent(OBS, space, small())
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = agent.act(rng.uniform(-1, 1, 3).astype(np.float32), deterministic=deterministic)
        assert space.contains(a), a
        if isinstance(space, spaces.Discrete):
            assert type(a) is int
        if isinstance(space, spaces.Tuple):
            assert isinstance(a, tuple)
            for x, s in zip(a, space, strict=True):
                assert type(x) is int if isinstance(s, spaces.Discrete) else x.shape == s.shape


def test_unsupported_spaces_are_refused():
    with pytest.raises(ValueError, match="at most one Box"):
        MPOAgent(OBS, spaces.Tuple((spaces.Box(-1, 1, (1,)), spaces.Box(-1, 1, (1,)))), small())
    with pytest.raises(ValueError, match="finite bounds"):
        MPOAgent(OBS, spaces.Box(-np.inf, np.inf, (1,)), small())
    with pytest.raises(ValueError, match="observation"):
        MPOAgent(spaces.Discrete(3), spaces.Discrete(2), small())


# ------------------------------------------------------------------ masks


def _biased_hybrid_agent(bias_option: int) -> MPOAgent:
    space = spaces.Tuple((spaces.Box(-1.0, 1.0, (1,), np.float32), spaces.Discrete(3)))
    agent = MPOAgent(OBS, space, small())
    with torch.no_grad():  # make the unmasked policy almost surely pick `bias_option`
        agent.learner.actor.head.bias[2 + bias_option] = 20.0
    return agent


def test_masked_option_never_acted():
    agent = _biased_hybrid_agent(0)
    obs = np.zeros(3, np.float32)
    assert all(agent.act(obs)[1] == 0 for _ in range(20))  # the bias works
    mask = np.array([False, True, True])
    chosen = {agent.act(obs, action_mask=mask)[1] for _ in range(300)}
    assert chosen == {1, 2}  # never the masked one; both allowed ones occur
    assert agent.act(obs, deterministic=True, action_mask=np.array([False, False, True]))[1] == 2


def test_masked_option_has_zero_probability_in_the_policy():
    agent = _biased_hybrid_agent(0)
    obs = torch.zeros(4, 3)
    mask = torch.tensor([[False, True, True]] * 4)
    p = agent.learner.actor(obs, mask)
    probs = L.categorical_log_probs(p.logits, (3,))[0].exp()
    assert torch.all(probs[:, 0] == 0.0)
    torch.testing.assert_close(probs.sum(-1), torch.ones(4))


@pytest.mark.parametrize("mode", ["enumerate", "sample"])
def test_masked_options_get_zero_e_step_weight(mode):
    agent = MPOAgent(OBS, spaces.Tuple((spaces.Box(-1.0, 1.0, (1,), np.float32), spaces.Discrete(3))),
                     small(discrete_e_step=mode))
    with torch.no_grad():
        agent.learner.critic.net[-1].bias.fill_(0.0)
        agent.learner.critic.net[-1].weight.mul_(0.0)
        agent.learner.target_critic.net[-1].weight.mul_(0.0)
    obs = torch.randn(16, 3)
    mask = torch.ones(16, 3, dtype=torch.bool)
    mask[:8, 0] = False
    mask[8:, 2] = False
    tp = agent.learner.target_actor(obs, mask)
    q, log_prior, _, onehot, n = agent.learner._candidates(obs, tp, *agent.learner._e_step_noise(16))
    q = q + 100.0 * onehot.expand(16, -1, -1)[..., 0]  # Q loves the (sometimes masked) option 0
    w = L.e_step_weights(q, log_prior, torch.tensor(1.0))
    marg = torch.einsum("sm,sma->sa", w, onehot.expand(16, -1, -1))
    assert torch.all(marg[:8, 0] == 0.0) and torch.all(marg[8:, 2] == 0.0)
    assert torch.all(marg[8:, 0] > 0.99)
    torch.testing.assert_close(w.sum(-1), torch.ones(16))


def test_multi_discrete_mask_forms():
    space = spaces.Dict({"u": spaces.Box(-1, 1, (1,), np.float32), "a": spaces.Discrete(2), "b": spaces.Discrete(3)})
    agent = MPOAgent(OBS, space, small())
    flat = np.array([True, False, False, True, False])
    obs = np.zeros(3, np.float32)
    for mask in (flat, [flat[:2], flat[2:]], {"a": flat[:2], "b": flat[2:]}):
        for _ in range(30):
            a = agent.act(obs, action_mask=mask)
            assert a["a"] == 0 and a["b"] == 1
    with pytest.raises(ValueError, match="forbids every option"):
        agent.act(obs, action_mask=np.array([False, False, True, True, True]))
    with pytest.raises(ValueError, match="entries"):
        agent.act(obs, action_mask=np.array([True, True]))


# ------------------------------------------------------------------ replay


def test_replay_windows_are_consecutive_and_never_cross_the_write_head():
    rb = SequenceReplay(capacity=10, obs_dim=1, cont_dim=1, n_disc=1, mask_dim=2, seq_len=4)
    for i in range(23):  # the ring wraps twice
        rb.add(np.array([i]), np.array([0.0]), np.array([0]), 0.0, float(i), False, False, None,
               np.array([i + 1]), None)
    rng = np.random.default_rng(0)
    b = rb.sample(500, rng)
    assert b.obs.shape == (500, 5, 1) and b.rewards.shape == (500, 4)
    r = b.rewards.numpy()
    assert np.all(np.diff(r, axis=1) == 1.0)  # consecutive steps
    assert r.min() == 13 and r.max() == 22  # only the 10 stored steps, oldest to newest
    np.testing.assert_array_equal(b.obs[:, 1:, 0].numpy(), r + 1)  # next obs of each step
    state = rb.state_dict()
    rb2 = SequenceReplay(10, 1, 1, 1, 2, 4)
    rb2.load_state_dict(state)  # stored oldest first: the same windows for the same draws
    np.testing.assert_array_equal(rb2.sample(50, np.random.default_rng(1)).rewards.numpy(),
                                  rb.sample(50, np.random.default_rng(1)).rewards.numpy())
    assert sorted(rb2.data["reward"][: rb2.size].tolist()) == list(range(13, 23))


def test_learn_stores_proposed_action_and_behaviour_log_prob():
    env = ShiftEnv()
    agent = MPOAgent(env.observation_space, env.action_space, small(learning_starts=10**6))
    agent.learn(env, 60, progress=False)
    d = agent.replay.data
    n = agent.replay.size
    assert n == 60
    assert np.abs(d["cont"][:n]).max() > 0  # raw proposals kept (they may lie outside [-1, 1])
    with torch.no_grad():
        p = agent.learner.actor(torch.from_numpy(d["obs"][:n]), torch.from_numpy(d["mask"][:n]))
        logp = agent.learner._log_prob(p, torch.from_numpy(d["cont"][:n]), torch.from_numpy(d["disc"][:n]))
    np.testing.assert_allclose(logp.numpy(), d["log_mu"][:n], rtol=1e-4, atol=1e-4)
    # the proposed gear respected the mask in force at that step
    assert np.all(d["mask"][np.arange(n), d["disc"][:n, 0]])


# ------------------------------------------------------------------ checkpoints


def _trained_agent(tmp_path, env):
    agent = MPOAgent(env.observation_space, env.action_space, small())
    agent.learn(env, 120, progress=False)
    assert agent.learner_steps > 0
    path = agent.save(tmp_path / "ckpt.pt", include_replay=True)
    return agent, path


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "toy", "CartPole-v1"])
def test_save_load_identical_actions(tmp_path, env_id):
    env = ShiftEnv() if env_id == "toy" else gym.make(env_id)
    agent, path = _trained_agent(tmp_path, env)
    state = torch.load(path, weights_only=True)  # loadable without pickled objects
    assert state["counters"]["learner_steps"] == agent.learner_steps
    assert not list(tmp_path.glob(".*tmp"))  # atomic write left no temp file
    loaded = MPOAgent.load(path)
    assert (loaded.env_steps, loaded.learner_steps, loaded.episodes) == (agent.env_steps, agent.learner_steps,
                                                                         agent.episodes)
    obs = [env.observation_space.sample() for _ in range(10)]
    for o in obs:
        assert _same(agent.act(o, deterministic=True), loaded.act(o, deterministic=True))
    # stochastic: the same RNG state after loading, and the same after reseeding both
    for seed in (None, 7):
        if seed is not None:
            agent.seed(seed)
            loaded.seed(seed)
        acts = [agent.act(o) for o in obs]
        assert all(_same(a, loaded.act(o)) for a, o in zip(acts, obs, strict=True))
        assert not all(_same(a, agent.act(o)) for a, o in zip(acts, obs, strict=True))  # they are random
    # same learner step on the same batch (same torch generator, optimizer state, duals)
    agent.seed(11)
    loaded.seed(11)
    batch = agent.sample_batch()
    loaded_batch = loaded.sample_batch()
    torch.testing.assert_close(batch.obs, loaded_batch.obs)
    assert agent.update(batch) == pytest.approx(loaded.update(loaded_batch), rel=1e-5, abs=1e-6)


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple):
        return all(_same(x, y) for x, y in zip(a, b, strict=True))
    return bool(np.all(np.asarray(a) == np.asarray(b)))


def test_save_without_replay_resumes_with_empty_replay(tmp_path):
    env = gym.make("Pendulum-v1")
    agent = MPOAgent(env.observation_space, env.action_space, small())
    agent.learn(env, 80, progress=False)
    loaded = MPOAgent.load(agent.save(tmp_path / "a.pt"))
    assert len(loaded.replay) == 0 and loaded.env_steps == 80
    assert math.isclose(loaded.update_debt, agent.update_debt)


def test_load_rejects_foreign_file(tmp_path):
    torch.save({"format": "something else"}, tmp_path / "x.pt")
    agent = MPOAgent(OBS, spaces.Discrete(2), small())
    with pytest.raises(ValueError, match="not an MPO checkpoint"):
        agent.load_state_dict(torch.load(tmp_path / "x.pt", weights_only=True))


def test_enumeration_limit_and_sample_mode():
    space = spaces.Tuple((spaces.Box(-1, 1, (1,), np.float32), *(spaces.Discrete(7) for _ in range(3))))
    with pytest.raises(ValueError, match="discrete_e_step='sample'"):
        MPOAgent(OBS, space, small())
    agent = MPOAgent(OBS, space, small(discrete_e_step="sample"))
    assert space.contains(agent.act(np.zeros(3, np.float32)))


@pytest.mark.parametrize("mode", ["enumerate", "sample"])
def test_pure_discrete_update_modes(mode):
    env = gym.make("CartPole-v1")
    agent = MPOAgent(env.observation_space, env.action_space, small(discrete_e_step=mode, learning_starts=30))
    agent.learn(env, 40, progress=False)
    assert agent.learner_steps == 10
    stats = agent.update(agent.sample_batch())
    assert all(math.isfinite(v) for v in stats.values()) and "kl/disc_over_eps" in stats


# ------------------------------------------------------------------ scenario streams and demonstrations


class _SeedRecorder(gym.Wrapper):
    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.seeds: list[int | None] = []

    def reset(self, *, seed=None, options=None):
        self.seeds.append(seed)
        return self.env.reset(seed=seed, options=options)


def test_seeds_have_independent_scenario_streams_across_calls_and_resume(tmp_path):
    """A plain seed + episode made seed 0's episode 2 seed 2's episode 0 (issue 11). Every episode is
    seeded by its number, so a resumed run draws the scenarios an uninterrupted one would (issue 13)."""
    from ecoassist.agents.mpo.training import episode_seed

    starts = {}
    for seed in (0, 1, 2):
        env = _SeedRecorder(gym.make("Pendulum-v1", max_episode_steps=20))
        agent = MPOAgent(env.observation_space, env.action_space, small(seed=seed, learning_starts=10**9))
        agent.learn(env, 40, progress=False)  # episodes 0 and 1
        agent = MPOAgent.load(agent.save(tmp_path / f"s{seed}.pt"))
        agent.learn(env, 40, progress=False)  # resumed at episode 2
        starts[seed] = env.seeds
    assert starts[0] == [episode_seed(0, k) for k in (0, 1, 2, 2, 3, 4)]  # episode 2 began before the save
    everything = {s for v in starts.values() for s in v}
    assert len(everything) == 3 * 5


def test_an_unfinished_episode_is_cut_in_the_replay_at_the_next_call():
    """learn() starts a fresh episode: the one the last call left unfinished ends (truncated) in the
    replay, so no Retrace window runs from it into the next episode's first step."""
    env = gym.make("Pendulum-v1", max_episode_steps=50)
    agent = MPOAgent(env.observation_space, env.action_space, small(learning_starts=10**9))
    agent.learn(env, 30, progress=False)
    assert not agent.replay.data["truncated"][29]
    agent.learn(env, 10, progress=False)
    assert agent.replay.data["truncated"][29] and not agent.replay.data["terminated"][29]
    assert not agent.replay.data["truncated"][:29].any()


def test_demonstrations_are_mixed_into_every_batch():
    env = ShiftEnv()
    agent = MPOAgent(env.observation_space, env.action_space, small(demo_ratio=0.25, batch_size=64, bc_weight=1.0))
    agent.learn(env, 100, progress=False)
    for i in range(60):  # demonstrations marked by a reward no env step gives
        agent.demos.add(np.zeros(agent.obs_dim, np.float32), np.zeros(1, np.float32), np.array([1]), 1e4, 123.0,
                        False, i % 30 == 29, None, np.zeros(agent.obs_dim, np.float32), None)
    batch = agent.sample_batch()
    n = agent.config.num_sequences
    from_demos = (batch.rewards == 123.0).all(-1)
    assert batch.obs.shape[0] == n and int(from_demos.sum()) == round(0.25 * n)
    assert torch.equal(batch.demo, from_demos)
    stats = agent.update(batch)  # log μ = 1e4 (deterministic behaviour): the traces are cut, stats finite
    assert all(math.isfinite(v) for v in stats.values()) and stats["loss/bc"] > 0  # the regulariser acts
    state = agent.state_dict()
    assert state["demos"]["size"] == 60 and agent.state_dict(include_demos=False)["demos"] is None


# ------------------------------------------------------------------ compiled learner


def _filled_shift_agent(**kw) -> MPOAgent:
    env = ShiftEnv()
    agent = MPOAgent(env.observation_space, env.action_space,
                     small(demo_ratio=0.25, batch_size=64, bc_weight=1.0, learning_starts=10**9, **kw))
    agent.learn(env, 200, progress=False)
    for i in range(60):
        agent.demos.add(np.zeros(agent.obs_dim, np.float32), np.zeros(1, np.float32), np.array([1]), 1e4, 1.0,
                        False, i % 30 == 29, None, np.zeros(agent.obs_dim, np.float32), None)
    return agent


@pytest.mark.parametrize("mode", ["enumerate", "sample"])
def test_compiled_update_matches_eager(mode):
    """torch.compile fuses the loss; it must compute the same update (float32 reassociation aside)."""
    eager, fused = _filled_shift_agent(discrete_e_step=mode), _filled_shift_agent(discrete_e_step=mode, compile=True)
    for step in range(3):
        batch = eager.sample_batch()
        assert all(torch.equal(a, b) for a, b in zip(batch, fused.sample_batch(), strict=True))
        s_eager, s_fused = eager.update(batch, stats=step != 1), fused.update(batch, stats=step != 1)
        assert s_eager.keys() == s_fused.keys()
        for k in s_eager:
            assert s_fused[k] == pytest.approx(s_eager[k], rel=1e-4, abs=1e-5), k
    for a, b in zip(eager.learner.actor.parameters(), fused.learner.actor.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
    for a, b in zip(eager.learner.critic.parameters(), fused.learner.critic.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


def test_sampled_e_step_options_follow_the_target_policy():
    """'sample' mode draws options by inverse CDF from uniforms: frequencies match the probabilities,
    masked options are never drawn."""
    agent = MPOAgent(OBS, spaces.Tuple((spaces.Box(-1.0, 1.0, (1,), np.float32), spaces.Discrete(4))),
                     small(discrete_e_step="sample", num_samples=4000))
    with torch.no_grad():
        agent.learner.target_actor.head.bias[2:].copy_(torch.tensor([0.0, 1.0, 2.0, 5.0]))
    obs = torch.zeros(2, 3)
    mask = torch.tensor([[True, True, True, False], [True, True, True, True]])
    tp = agent.learner.target_actor(obs, mask)
    _, _, _, onehot, _ = agent.learner._candidates(obs, tp, *agent.learner._e_step_noise(2))
    freq = onehot.float().mean(1)
    probs = torch.softmax(tp.logits, -1)
    assert torch.all(freq[0, 3] == 0.0)
    torch.testing.assert_close(freq, probs, atol=0.03, rtol=0.0)
