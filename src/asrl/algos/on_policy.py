"""``OnPolicyAlgorithm``: the methods that learn from each rollout alone with a state-value
critic V(s) (one head per reward column): TRPO, LSRH, ASR, the ensembles
(``TrustRegionAlgorithm``), PPO and A2C (``JointActorCritic``).

What they share sits here: the critic's values of a rollout (bootstrapping from V(final obs) at
time limits), GAE advantages, and the critic's fit (``TorchCriticTrainer``, the reference; the
kernels' numpy version where it applies). The loop, acting and persistence are ``Algorithm``'s.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
import torch

from asrl.algos.base import Algorithm
from asrl.algos.trpo_config import TrustRegionConfig
from asrl.kernels.numpy_mlp import NumpyCriticTrainer
from asrl.nets import Critic, Policy, actor_for
from asrl.rollout import Rollout, gae, next_state_values


class OnPolicyAlgorithm(Algorithm):
    """An ``Algorithm`` with an actor, a V critic and GAE; ``_make_nets`` builds both."""

    actor: Policy
    critic: Critic

    def _make_nets(self) -> tuple[Policy, Critic]:
        actor = actor_for(self.net_spec, self._init_gen, self.config.log_std_init).to(self.device)
        critic = Critic(self.net_spec, self._init_gen).to(self.device)
        return actor, critic

    def _modules(self) -> dict[str, torch.nn.Module]:
        return {"actor": self.actor, "critic": self.critic}

    # -- values and advantages ----------------------------------------------------------------
    def _values(self, roll: Rollout) -> tuple[np.ndarray, np.ndarray]:
        """Critic values of the rollout's states and of the true next states, (T, N, H) each."""
        t, n = roll.actions.shape[:2]
        keys = list(roll.final_obs)
        batch = [roll.obs.reshape(t * n, -1), roll.next_obs.reshape(n, -1)]
        if keys:
            batch.append(np.stack([roll.final_obs[k] for k in keys]).reshape(len(keys), -1))
        x = np.concatenate(batch).astype(np.float32, copy=False)
        v = self.kernels.frozen_outputs(self.critic)(x).astype(np.float64)
        values = v[: t * n].reshape(t, n, -1)
        last = v[t * n : t * n + n]
        final = np.zeros_like(values)
        for j, (ti, ni) in enumerate(keys):
            final[ti, ni] = v[t * n + n + j]
        done = roll.terminated | roll.truncated
        return values, next_state_values(values, last, final, done)

    def _advantages(
        self, roll: Rollout, rewards: np.ndarray, lam: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """GAE(lambda) of ``rewards`` (T, N, H) with the critic (lambda 1: the n-step return);
        returns (adv, returns, values), (B, H) each."""
        values, next_values = self._values(roll)
        trunc = roll.truncated
        term = roll.terminated if self.config.bootstrap_truncated else roll.terminated | trunc
        adv, ret = gae(rewards, values, next_values, term, trunc, self.config.gamma, lam)
        h = rewards.shape[-1]
        return adv.reshape(-1, h), ret.reshape(-1, h), values.reshape(-1, h)


class TrustRegionAlgorithm(OnPolicyAlgorithm):
    """The trust-region family (TRPO, LSRH, ASR, the ensembles): after the policy's step, the
    critic is fitted on its own by Adam (``vf_optim``: the kernels' critic trainer)."""

    config: TrustRegionConfig
    vf_optim: TorchCriticTrainer

    def _optimizers(self) -> dict[str, Any]:
        return {"vf_optim": self.vf_optim}

    def _make_vf_optim(self) -> TorchCriticTrainer:
        """The critic's trainer: ``TorchCriticTrainer`` or its numpy version, as the kernels
        choose."""
        cfg = self.config
        trainer = self.kernels.choose(TorchCriticTrainer, NumpyCriticTrainer)
        return trainer(self.critic, cfg.vf_stepsize, cfg.vf_eps)

    def _fit_critic(self, obs: np.ndarray, returns: np.ndarray) -> float:
        """Adam (``self.vf_optim``, from ``_make_vf_optim``) on the squared error of every
        head, ``vf_iters`` epochs of ``vf_batch``; the mean loss over the minibatches."""
        cfg = self.config
        obs = obs.reshape(obs.shape[0], -1).astype(np.float32, copy=False)
        returns = returns.astype(np.float32, copy=False)
        return float(self.vf_optim.fit(obs, returns, cfg.vf_iters, cfg.vf_batch,
                                       self.shuffle_rng.permutation))  # fmt: skip


class TorchCriticTrainer:
    """The critic's Adam and its minibatch loop in torch, the reference
    (``asrl.kernels.numpy_mlp.NumpyCriticTrainer`` is the same in numpy). Its state is the
    Adam's, as a checkpoint stores it."""

    state_format: ClassVar[str] = "torch"

    def __init__(self, critic: Critic, lr: float, eps: float) -> None:
        self.critic = critic
        self.optim = torch.optim.Adam(critic.parameters(), lr=lr, eps=eps)

    def fit(
        self, obs: np.ndarray, returns: np.ndarray, epochs: int, batch: int,
        permutation: Callable[[int], np.ndarray],
    ) -> float:  # fmt: skip
        """Minimise the mean squared error over ``epochs`` shuffled passes of whole minibatches
        (Baselines' ``iterbatches(include_final_partial_batch=False)``)."""
        device = next(self.critic.parameters()).device
        x = torch.as_tensor(obs, dtype=torch.float32, device=device)
        y = torch.as_tensor(returns, dtype=torch.float32, device=device)
        n = x.shape[0]
        mb = min(batch, n)
        total, count = 0.0, 0
        for _ in range(epochs):
            perm = torch.as_tensor(permutation(n), device=device)
            for start in range(0, n - mb + 1, mb):
                idx = perm[start : start + mb]
                loss = (self.critic(x[idx]) - y[idx]).pow(2).mean()
                self.optim.zero_grad(set_to_none=True)
                loss.backward()
                self.optim.step()
                total += float(loss.detach())
                count += 1
        return total / max(count, 1)

    def state_dict(self) -> dict[str, Any]:
        return self.optim.state_dict()

    def load_state_dict(self, sd: dict[str, Any]) -> None:
        self.optim.load_state_dict(sd)


class JointActorCritic(OnPolicyAlgorithm):
    """Actor and critic trained together by one optimiser, on the original reward (PPO, A2C).

    A subclass names its step twice: ``reference_step`` (torch, beside its loss) and
    ``numpy_step`` (``asrl.kernels.numpy_steps``); the kernels choose one in ``_build``, and
    the step owns the optimiser.
    """

    reference_step: ClassVar[type]
    numpy_step: ClassVar[type]
    step: Any

    def _num_heads(self) -> int:
        return 1

    def _build(self) -> None:
        self.actor, self.critic = self._make_nets()
        step: type = self.kernels.choose(self.reference_step, self.numpy_step)
        self.step = step(self.actor, self.critic, self.config)

    def _optimizers(self) -> dict[str, Any]:
        return {"optim": self.step}

    def _joint_params(self) -> list[torch.nn.Parameter]:
        return [*self.actor.parameters(), *self.critic.parameters()]


def explained_variance(pred: np.ndarray, target: np.ndarray) -> float:
    """1 - Var[target - pred] / Var[target] (nan when the target is constant)."""
    var = float(np.var(target))
    return float("nan") if var == 0 else 1.0 - float(np.var(target - pred)) / var
