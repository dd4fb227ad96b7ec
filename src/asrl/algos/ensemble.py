"""ENSEMBLE-L/M/R: K TRPO learners, one per reward column, acting through a voting policy.

Our reading of the paper's ensembles, which it names but does not specify: Brys et al. 2017's
ensembles of shaped learners, with TRPO base learners and the voting rules of Wiering and van
Hasselt 2008. Every state's vote gives a preference p(a):

- linear: mu(a|s) = (1/K) sum_k pi_k(a|s);
- majority: p(a) = number of policies whose most probable action is a (a tie splits the vote);
- rank: each policy gives its actions Borda points m, m-1, ..., 1 from most to least probable
  (tied actions share the mean of their points), summed over policies;

and for majority and rank mu = softmax(p / tau). The experience comes from mu, so policy k's
surrogate weights its advantages A_k by the importance ratio pi_k(a|s) / mu(a|s), truncated at
``ratio_cap`` (the gradient of mean(min(rho, c) A_k log pi_k)), and each policy takes its own
TRPO step under its own KL bound.

Continuous actions (Gaussian members): only the linear vote applies, and mu is the mixture
(1/K) sum_k N(a | mean_k(s), Sigma_k), whose density is exact (a log-sum-exp of the members'
log-densities); an action is drawn by picking a member uniformly, then sampling its Gaussian.
``predict(deterministic=True)`` returns the mixture's mean, (1/K) sum_k mean_k(s). Majority and
rank votes count each policy's most probable action, which needs a finite action set.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from asrl.algos.acting import PolicySampler
from asrl.algos.on_policy import TrustRegionAlgorithm, explained_variance
from asrl.algos.trpo_config import TrustRegionConfig
from asrl.distributions import DiagGaussian
from asrl.kernels.numpy_mlp import VoteSnapshot, member_probs
from asrl.logger import FINITE, FINITE_UNLESS_SKIPPED, Schema, schema
from asrl.nets import GaussianActor, Policy, actor_for, gumbel_sample
from asrl.rollout import Rollout, clip_actions
from asrl.trust_region import PolicyBatch, trust_region_step
from asrl.votes import VOTES, behaviour_policy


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
        for name in ("temperature", "ratio_cap"):
            if not getattr(self, name) > 0:
                raise ValueError(f"EnsembleConfig.{name} must be > 0, got {getattr(self, name)}")


class Ensemble(TrustRegionAlgorithm):
    """K TRPO policies, policy k trained on reward column k, acting through a vote.

    Example:
        >>> from asrl import Ensemble, EnsembleConfig
        >>> m = Ensemble("MountainCar", EnsembleConfig(vote="rank"), seed=0).learn(1024)
        >>> len(m.actors)
        4
    """

    config_cls: ClassVar[type] = EnsembleConfig
    method: ClassVar[str] = "ensemble"
    multi_reward: ClassVar[bool] = True
    config: EnsembleConfig

    def _build(self) -> None:
        k = self.env.num_rewards
        self.gaussian = self.net_spec.actions == "gaussian"
        if self.gaussian and self.config.vote != "linear":
            raise ValueError(
                f"ENSEMBLE with vote={self.config.vote!r} takes discrete actions only: its votes "
                "count each policy's most probable action, which needs a finite action set; "
                "use vote='linear' (ENSEMBLE-L, a mixture of the Gaussians) for continuous actions"
            )
        single = dataclasses.replace(self.net_spec, num_heads=1)
        self.members: list[Policy] = [
            actor_for(single, self._init_gen, self.config.log_std_init).to(self.device)
            for _ in range(k)
        ]
        self.actors = nn.ModuleList(self.members)  # one state dict for all of them
        _, self.critic = self._make_nets()
        self.vf_optim = self._make_vf_optim()

    def _modules(self) -> dict[str, torch.nn.Module]:
        return {"actors": self.actors, "critic": self.critic}

    def stat_keys(self) -> Schema:
        per_member = (
            (f"train/kl/{n}", f"train/skipped/{n}", f"train/mean_ratio/{n}",
             (f"weight/{n}", FINITE_UNLESS_SKIPPED)) for n in self.env.reward_names
        )  # fmt: skip
        return schema(*(key for keys in per_member for key in keys), "train/kl",
                      ("train/value_loss", FINITE), "train/explained_variance")  # fmt: skip

    def _outputs(self) -> list[Callable[[np.ndarray], np.ndarray]]:
        """Each member's outputs (logits, or the Gaussian's mean) for flat float32
        observations, frozen at its current weights (``Kernels.frozen_outputs``: numpy for an
        MLP on the CPU)."""
        return [self.kernels.frozen_outputs(a) for a in self.members]

    def _vote(self) -> VoteSnapshot:
        """The members frozen at their current weights, with the vote."""
        return VoteSnapshot(self._outputs(), self.config.vote, self.config.temperature)

    def _mu(self, obs: np.ndarray) -> np.ndarray:
        """mu(.|s) (B, A) of flat float32 observations."""
        return self._vote().mu(obs)

    def _batch_mu(self, batches: list[PolicyBatch], obs: np.ndarray) -> np.ndarray:
        """mu(.|s) on the update's batch: the vote of the logits the members' batches computed
        (the numpy kernels': the same numbers as the rollout's snapshots give), else of a
        forward pass of the members frozen now."""
        logits = [b.logits() for b in batches]
        if any(z is None for z in logits):
            return self._mu(obs)
        probs = member_probs([z for z in logits if z is not None])
        return behaviour_policy(probs, self.config.vote, self.config.temperature)

    def _members_gaussian(self, obs: torch.Tensor) -> list[DiagGaussian]:
        with torch.no_grad():
            return [a.dist(obs).detach() for a in self.members if isinstance(a, GaussianActor)]

    def _mixture_log_prob(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """log mu(a|s) of the Gaussian mixture, (B,)."""
        logps = torch.stack([d.log_prob(actions) for d in self._members_gaussian(obs)])
        return torch.logsumexp(logps, 0) - math.log(len(self.members))

    def _sampler(self, num_steps: int | None = None) -> Any:
        """Actions from mu, the members frozen for the rollout: the categorical vote sampled by
        the Gumbel-max trick (a ``PolicySampler`` of the vote's log-probabilities, which the
        compiled classic-control rollout takes whole), or the Gaussian mixture (a member picked
        uniformly per state, then its Gaussian sampled, unclipped)."""
        if not self.gaussian:
            spec = self.net_spec
            return PolicySampler(self._vote(), self.action_rng, spec.num_actions, None,
                                 self.env.num_envs, num_steps)  # fmt: skip
        outputs, stds = self._outputs(), self._stds()

        def sample(obs: np.ndarray) -> np.ndarray:
            x = obs.reshape(obs.shape[0], -1).astype(np.float32, copy=False)
            return self._mixture_draw(x, self.action_rng, outputs, stds)

        return sample

    def _stds(self) -> np.ndarray:
        """The Gaussian members' stds, exp(log_std), float64 (K, A)."""
        return np.stack([np.exp(a.log_std.detach().cpu().numpy().astype(np.float64))
                         for a in self.members if isinstance(a, GaussianActor)])  # fmt: skip

    @staticmethod
    def _mixture_draw(x: np.ndarray, rng: np.random.Generator, outputs: list[Any],
                      stds: np.ndarray) -> np.ndarray:  # fmt: skip
        means = np.stack([f(x) for f in outputs])  # (K, B, A)
        b = x.shape[0]
        pick = rng.integers(len(outputs), size=b)
        noise = rng.standard_normal((b, means.shape[-1]))
        return (means[pick, np.arange(b)] + stds[pick] * noise).astype(np.float32)

    def act(self, obs: Any, deterministic: bool = True) -> np.ndarray:
        obs, single = self._check_obs(obs)
        x = self.policy_input(obs[None] if single else obs)
        x = x.reshape(x.shape[0], -1)
        outputs = self._outputs()
        if self.gaussian:
            if deterministic:
                a = np.stack([f(x) for f in outputs]).mean(0).astype(np.float32)
            else:
                a = self._mixture_draw(x, self.predict_rng, outputs, self._stds())
            a = clip_actions(self.env.single_action_space, a)
            return a[0] if single else a
        mu = VoteSnapshot(outputs, self.config.vote, self.config.temperature).mu(x)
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
        obs = self._tensor(self._flat_obs(roll))
        actions = self._actions(roll)
        # every member at theta_old on the batch, before any of them steps
        batches = [self.kernels.policy_batch(actor, obs, actions) for actor in self.members]
        if self.gaussian:
            log_mu_a = self._mixture_log_prob(obs, actions).cpu().double().numpy()
        else:
            mu = self._batch_mu(batches, self._flat_obs(roll))
            mu_a = mu[np.arange(mu.shape[0]), self._flat_actions(roll)].astype(np.float64)
        stats: dict[str, Any] = {}
        for k, (name, batch) in enumerate(zip(self.env.reward_names, batches, strict=True)):
            logp_a = batch.log_prob()
            if self.gaussian:  # pi_k / mu as exp of a difference: no underflow of either density
                rho = np.minimum(np.exp(logp_a - log_mu_a), cfg.ratio_cap)
            else:
                rho = np.minimum(np.exp(logp_a) / mu_a, cfg.ratio_cap)
            step = trust_region_step(batch, rho * adv[:, k], cfg)
            stats[f"train/kl/{name}"] = step["train/kl"]
            stats[f"train/skipped/{name}"] = step["train/skipped"]
            stats[f"train/mean_ratio/{name}"] = float(rho.mean())
            stats[f"weight/{name}"] = 1.0 / len(self.members)  # each member's share of the vote
        stats["train/kl"] = max(v for key, v in stats.items() if key.startswith("train/kl/"))
        stats["train/value_loss"] = self._fit_critic(self._flat_obs(roll), ret)
        stats["train/explained_variance"] = explained_variance(values[:, 0], ret[:, 0])
        return stats
