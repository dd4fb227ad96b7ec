"""ENSEMBLE-L/M/R: K TRPO learners, one per reward column, acting through a voting policy.

DESIGN section 5's reading of the paper's ensembles (Brys et al. 2017 with TRPO base learners;
voting rules of Wiering and van Hasselt 2008). Every state's vote gives a preference p(a):

- linear: mu(a|s) = (1/K) sum_k pi_k(a|s);
- majority: p(a) = number of policies whose most probable action is a (a tie splits the vote);
- rank: each policy gives its actions Borda points m, m-1, ..., 1 from most to least probable
  (tied actions share the mean of their points), summed over policies;

and for majority and rank mu = softmax(p / tau). The experience comes from mu, so policy k's
surrogate weights its advantages A_k by the importance ratio pi_k(a|s) / mu(a|s), truncated at
``ratio_cap`` (the gradient of mean(min(rho, c) A_k log pi_k)), and each policy takes its own
TRPO step under its own KL bound.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from asrl.algos.on_policy import SeparateCritic, explained_variance
from asrl.algos.trpo_config import TrustRegionConfig
from asrl.nets import Actor, gumbel_sample
from asrl.rollout import Rollout
from asrl.trust_region import trust_region_step

VOTES = ("linear", "majority", "rank")


@dataclass(frozen=True)
class EnsembleConfig(TrustRegionConfig):
    """TRPO's hyperparameters for every member, plus the vote."""

    vote: str = "linear"
    """``linear`` (ENSEMBLE-L), ``majority`` (ENSEMBLE-M) or ``rank`` (ENSEMBLE-R)."""
    temperature: float = 1.0
    """tau of the Boltzmann distribution over majority votes or Borda points."""
    ratio_cap: float = 10.0
    """Truncation c of the importance ratios pi_k / mu."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.vote not in VOTES:
            raise ValueError(f"unknown vote {self.vote!r}; valid: {', '.join(VOTES)}")
        if not self.temperature > 0 or not self.ratio_cap > 0:
            raise ValueError("temperature and ratio_cap must be > 0")


def behaviour_policy(probs: torch.Tensor, vote: str, temperature: float = 1.0) -> torch.Tensor:
    """mu(.|s) (B, A) from the members' action distributions ``probs`` (K, B, A)."""
    if vote == "linear":
        return probs.mean(0)
    if vote == "majority":
        best = probs == probs.max(-1, keepdim=True).values
        prefs = (best / best.sum(-1, keepdim=True)).sum(0)
    elif vote == "rank":
        # 1-based ascending rank with ties averaged: 1 + #lower + (#equal - 1) / 2
        lower = (probs[..., None, :] < probs[..., :, None]).sum(-1)
        equal = (probs[..., None, :] == probs[..., :, None]).sum(-1)
        prefs = (1.0 + lower + (equal - 1) / 2.0).sum(0)
    else:
        raise ValueError(f"unknown vote {vote!r}; valid: {', '.join(VOTES)}")
    return torch.softmax(prefs.to(probs.dtype) / temperature, -1)


class Ensemble(SeparateCritic):
    """K TRPO policies, policy k trained on reward column k, acting through a vote.

    Example:
        >>> from asrl import Ensemble, EnsembleConfig
        >>> m = Ensemble("MountainCar", EnsembleConfig(vote="rank"), seed=0).learn(1024)
        >>> len(m.actors)
        4
    """

    config_cls: ClassVar[type] = EnsembleConfig
    method: ClassVar[str] = "ensemble"
    config: EnsembleConfig

    def _build(self) -> None:
        k = self.env.num_rewards
        single = dataclasses.replace(self.net_spec, num_heads=1)
        self.members: list[Actor] = [
            Actor(single, self._init_gen).to(self.device) for _ in range(k)
        ]
        self.actors = nn.ModuleList(self.members)  # one state dict for all of them
        _, self.critic = self._make_nets()
        self.vf_optim = self._make_vf_optim()

    def _modules(self) -> dict[str, torch.nn.Module]:
        return {"actors": self.actors, "critic": self.critic}

    def _mu(self, obs: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            probs = torch.stack([a.log_probs(obs).exp() for a in self.members])
        return behaviour_policy(probs, self.config.vote, self.config.temperature)

    def _sampler(self, num_steps: int | None = None) -> Any:
        num_actions = self.net_spec.num_actions

        def sample(obs: np.ndarray) -> np.ndarray:
            x = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
            mu = self._mu(x.reshape(obs.shape[0], -1)).cpu().numpy()
            u = self.action_rng.random((obs.shape[0], num_actions))
            return gumbel_sample(np.log(np.maximum(mu, 1e-30)), u)

        return sample

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        obs, single = self._check_obs(obs)
        x = torch.as_tensor(self.policy_input(obs[None] if single else obs), device=self.device)
        mu = self._mu(x.reshape(x.shape[0], -1)).cpu().numpy()
        if deterministic:
            a = np.argmax(mu, -1)
        else:
            a = gumbel_sample(np.log(np.maximum(mu, 1e-30)), self.predict_rng.random(mu.shape))
        return a[0] if single else a

    def _update(self, roll: Rollout) -> dict[str, Any]:
        cfg = self.config
        adv, ret, values = self._advantages(roll, roll.rewards, cfg.lam)
        if cfg.normalize_advantages:
            adv = (adv - adv.mean(0)) / (adv.std(0) + 1e-8)
        obs = self._tensor(roll.obs.reshape(roll.num_steps, -1))
        actions = self._tensor(roll.actions.reshape(-1), torch.int64)
        mu_a = self._mu(obs).gather(1, actions[:, None])[:, 0]
        stats: dict[str, Any] = {}
        for k, (name, actor) in enumerate(zip(self.env.reward_names, self.members, strict=True)):
            with torch.no_grad():
                pi_a = actor.log_probs(obs).gather(1, actions[:, None])[:, 0].exp()
            rho = torch.clamp(pi_a / mu_a, max=cfg.ratio_cap)
            step = trust_region_step(actor, obs, actions, rho * self._tensor(adv[:, k]), cfg)
            stats[f"train/kl/{name}"] = step["train/kl"]
            stats[f"train/skipped/{name}"] = step["train/skipped"]
            stats[f"train/mean_ratio/{name}"] = float(rho.mean())
            stats[f"weight/{name}"] = 1.0 / len(self.members)  # each member's share of the vote
        stats["train/kl"] = max(v for key, v in stats.items() if key.startswith("train/kl/"))
        stats["train/value_loss"] = self._fit_critic(roll.obs.reshape(roll.num_steps, -1), ret)
        stats["train/explained_variance"] = explained_variance(values[:, 0], ret[:, 0])
        return stats
