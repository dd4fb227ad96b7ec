"""ENSEMBLE-L/M/R: the voting policy on hand-worked distributions, sampling, learning, resume."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from asrl import Ensemble, EnsembleConfig
from asrl.envs import make
from asrl.votes import behaviour_policy

# three members, one state, three actions
PROBS = np.array([[[0.6, 0.3, 0.1]], [[0.2, 0.5, 0.3]], [[0.5, 0.1, 0.4]]])


def softmax(x: list[float], tau: float = 1.0) -> list[float]:
    e = [math.exp(v / tau) for v in x]
    return [v / sum(e) for v in e]


def test_linear_vote_is_the_mean_distribution() -> None:
    mu = behaviour_policy(PROBS, "linear")
    assert mu[0].tolist() == pytest.approx([1.3 / 3, 0.9 / 3, 0.8 / 3])


def test_majority_vote_counts_most_probable_actions() -> None:
    # member 0 and 2 prefer action 0, member 1 action 1: votes (2, 1, 0)
    mu = behaviour_policy(PROBS, "majority", temperature=0.5)
    assert mu[0].tolist() == pytest.approx(softmax([2, 1, 0], 0.5))


def test_majority_vote_splits_ties() -> None:
    probs = np.array([[[0.4, 0.4, 0.2]], [[0.1, 0.2, 0.7]]])
    # member 0 is tied between actions 0 and 1: half a vote each; member 1 votes for 2
    mu = behaviour_policy(probs, "majority")
    assert mu[0].tolist() == pytest.approx(softmax([0.5, 0.5, 1.0]))


def test_rank_vote_gives_borda_points() -> None:
    # points m=3 for the best, 2, 1: member 0 (3, 2, 1), member 1 (1, 3, 2), member 2 (3, 1, 2)
    mu = behaviour_policy(PROBS, "rank")
    assert mu[0].tolist() == pytest.approx(softmax([7, 6, 5]))


def test_rank_vote_averages_tied_points() -> None:
    probs = np.array([[[0.4, 0.4, 0.2]], [[0.25, 0.25, 0.5]]])
    # member 0: actions 0 and 1 share points 3 and 2 -> 2.5 each, action 2 gets 1;
    # member 1: action 2 gets 3, actions 0 and 1 share 2 and 1 -> 1.5 each
    mu = behaviour_policy(probs, "rank", temperature=2.0)
    assert mu[0].tolist() == pytest.approx(softmax([4.0, 4.0, 4.0], 2.0))


@pytest.mark.parametrize("vote", ["linear", "majority", "rank"])
def test_mu_is_a_distribution(vote: str) -> None:
    logits = np.random.default_rng(0).standard_normal((4, 50, 5))
    probs = np.exp(logits) / np.exp(logits).sum(-1, keepdims=True)
    mu = behaviour_policy(probs, vote, 0.7)
    assert np.all(mu > 0)
    np.testing.assert_allclose(mu.sum(-1), np.ones(50), rtol=1e-12)


@pytest.mark.parametrize("vote", ["linear", "majority", "rank"])
def test_sampled_actions_follow_mu(vote: str) -> None:
    model = Ensemble(make("Acrobot", num_envs=4), EnsembleConfig(vote=vote, batch_size=64), seed=0)
    with torch.no_grad():  # members with distinct, far-from-uniform preferences
        for i, actor in enumerate(model.members):
            actor.net[-1].bias.copy_(torch.tensor([1.5, 0.0, -1.0]).roll(i))
    obs = np.zeros((20_000, 6), dtype=np.float32)
    mu = model._mu(obs[:1])[0]
    actions = model._sampler()(obs)
    freq = np.bincount(actions, minlength=3) / len(actions)
    sd = np.sqrt(mu * (1 - mu) / len(actions))
    assert np.all(np.abs(freq - mu) < 4 * sd), (freq, mu)


@pytest.mark.parametrize("vote", ["linear", "rank"])
def test_the_update_votes_on_the_logits_its_batches_computed(vote: str) -> None:
    """mu on the update's batch, from the members' batches at theta_old (no forward pass of
    its own on the numpy kernels), is the vote of the members frozen now; the torch batches
    give no logits, and the vote's own forward pass runs."""
    model = Ensemble(make("Acrobot", num_envs=4), EnsembleConfig(vote=vote, batch_size=64), seed=0)
    with torch.no_grad():
        for i, actor in enumerate(model.members):
            actor.net[-1].bias.copy_(torch.tensor([1.5, 0.0, -1.0]).roll(i))
    obs = np.random.default_rng(0).normal(size=(300, 6)).astype(np.float32)
    actions = torch.from_numpy(np.random.default_rng(1).integers(3, size=300))
    batches = [model.kernels.policy_batch(a, torch.from_numpy(obs), actions)
               for a in model.members]  # fmt: skip
    assert all(b.logits() is not None for b in batches)  # the numpy kernels
    got = model._batch_mu(batches, obs)
    np.testing.assert_allclose(got, model._mu(obs), rtol=1e-6, atol=1e-7)
    assert np.abs(got - 1 / 3).max() > 0.1  # far from uniform: the members' preferences show
    ref_cfg = EnsembleConfig(vote=vote, batch_size=64, fast=False)
    ref = Ensemble(make("Acrobot", num_envs=4), ref_cfg, seed=0)
    t_batches = [ref.kernels.policy_batch(a, torch.from_numpy(obs), actions) for a in ref.members]
    assert all(b.logits() is None for b in t_batches)  # torch: the vote's own forward pass
    np.testing.assert_allclose(ref._batch_mu(t_batches, obs), ref._mu(obs), rtol=0, atol=0)


@pytest.mark.slow
def test_ensemble_learns_cartpole() -> None:
    cfg = EnsembleConfig.preset("tuned", vote="linear")
    model = Ensemble("CartPole", cfg, seed=0).learn(40_960)
    returns = np.array([r[2] for r in model.logger.episode_rows])
    assert returns[-20:].mean() > 3 * returns[:20].mean(), returns[-20:]


def test_ensemble_resumes_exactly(tmp_path) -> None:
    cfg = EnsembleConfig(vote="rank", batch_size=512)
    whole = Ensemble("MountainCar", cfg, seed=3).learn(2048)
    part = Ensemble("MountainCar", cfg, seed=3).learn(1024)
    part.save(tmp_path / "e.pt")
    resumed = Ensemble.load(tmp_path / "e.pt").learn(1024, reset_num_timesteps=False)
    for a, b in zip(whole.actors.parameters(), resumed.actors.parameters(), strict=True):
        assert torch.equal(a, b)


def test_config_errors() -> None:
    with pytest.raises(ValueError, match="unknown vote 'borda'"):
        EnsembleConfig(vote="borda")
    with pytest.raises(ValueError, match="temperature"):
        EnsembleConfig(temperature=0.0)
