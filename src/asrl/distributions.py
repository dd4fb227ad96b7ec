"""The policies' action distributions: categorical (discrete actions) and diagonal Gaussian
(continuous actions), as pure functions and as two small classes with one interface.

``Categorical`` and ``DiagGaussian`` are what an actor's ``dist(obs)`` returns (``asrl.nets``);
every method is written against their interface (``log_prob``, ``entropy``, ``kl``, ``detach``,
``mode``), so the trust-region step, ASR's gradients and PPO's and A2C's losses are one code
path for both kinds of action. ``tests/test_distributions.py`` checks the closed forms against
``torch.distributions`` and an explicit Fisher matrix.

The Gaussian policy is N(mu_theta(s), diag(sigma^2)) with a state-independent ``log_std``
(Baselines' and SB3's default). Its Fisher information for one state, in the parameters
(theta, log_std), is block diagonal: J_mu^T diag(1 / sigma^2) J_mu for the mean's parameters
(J_mu: the Jacobian of the mean) and 2 I for ``log_std``; the cross terms vanish.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch

LOG_2PI_E = math.log(2 * math.pi * math.e)


def categorical_kl(logp_old: torch.Tensor, logp_new: torch.Tensor) -> torch.Tensor:
    """KL(pi_old || pi_new) per row from log-probabilities (B, A)."""
    return (logp_old.exp() * (logp_old - logp_new)).sum(-1)


def categorical_entropy(logp: torch.Tensor) -> torch.Tensor:
    """Entropy per row from log-probabilities (B, A)."""
    return -(logp.exp() * logp).sum(-1)


def gaussian_log_prob(mean: torch.Tensor, log_std: torch.Tensor,
                      actions: torch.Tensor) -> torch.Tensor:  # fmt: skip
    """log N(a | mean, diag(exp(log_std)^2)) per row: (B,) from (B, A), (A,) and (B, A)."""
    z = (actions - mean) * torch.exp(-log_std)
    return -0.5 * (z * z).sum(-1) - log_std.sum(-1) - 0.5 * mean.shape[-1] * math.log(2 * math.pi)


def gaussian_kl(mean_old: torch.Tensor, log_std_old: torch.Tensor, mean: torch.Tensor,
                log_std: torch.Tensor) -> torch.Tensor:  # fmt: skip
    """KL(N_old || N) per row: sum_i log(s_i / s_old_i) + (s_old_i^2 + (m_old_i - m_i)^2)
    / (2 s_i^2) - 1/2."""
    var_ratio = torch.exp(2 * (log_std_old - log_std))
    diff = (mean_old - mean) * torch.exp(-log_std)
    return (log_std - log_std_old + 0.5 * (var_ratio + diff * diff) - 0.5).sum(-1)


def gaussian_entropy(log_std: torch.Tensor, batch: int) -> torch.Tensor:
    """Entropy per row, (batch,): sum_i log_std_i + A/2 log(2 pi e) (the same for every state)."""
    h = log_std.sum(-1) + 0.5 * log_std.shape[-1] * LOG_2PI_E
    return h.expand(batch)


def gaussian_fvp_closed_form(
    mean_jvp: Callable[[torch.Tensor], torch.Tensor],
    mean_vjp: Callable[[torch.Tensor], torch.Tensor],
    log_std: torch.Tensor, num_mean_params: int, batch: int, damping: float,
) -> Callable[[torch.Tensor], torch.Tensor]:  # fmt: skip
    """(F + damping I) V for the rows of V (K, P_mean + A), F the batch-mean Fisher.

    ``mean_jvp(V_mean)`` gives J_mu v for each row, (K, B, A); ``mean_vjp(U)`` gives J_mu^T u
    summed over the batch, (K, P_mean). The mean part is (1/B) J^T diag(1/sigma^2) J v, the
    log-std part 2 v.
    """
    inv_var = torch.exp(-2 * log_std.detach())

    def fvp(v: torch.Tensor) -> torch.Tensor:
        v_mean, v_std = v[:, :num_mean_params], v[:, num_mean_params:]
        u = mean_jvp(v_mean) * inv_var / batch
        return torch.cat([mean_vjp(u), 2.0 * v_std], dim=1) + damping * v

    return fvp


# --------------------------------------------------------------------------- the two classes


@dataclass(frozen=True)
class Categorical:
    """pi(.|s) over a finite action set, from log-probabilities ``logp`` (B, A); actions are
    int64 indices (B,)."""

    logp: torch.Tensor

    def log_prob(self, actions: torch.Tensor) -> torch.Tensor:
        """log pi(a|s) per row, (B,)."""
        return self.logp.gather(1, actions[:, None])[:, 0]

    def entropy(self) -> torch.Tensor:
        return categorical_entropy(self.logp)

    def kl(self, other: Distribution) -> torch.Tensor:
        """KL(self || other) per row, (B,)."""
        assert isinstance(other, Categorical)
        return categorical_kl(self.logp, other.logp)

    def detach(self) -> Categorical:
        return Categorical(self.logp.detach())

    def mode(self) -> torch.Tensor:
        """The most probable action, (B,)."""
        return self.logp.argmax(-1)


@dataclass(frozen=True)
class DiagGaussian:
    """N(mean, diag(exp(log_std)^2)) per row: ``mean`` (B, A), ``log_std`` (A,) shared by every
    state; actions are float vectors (B, A)."""

    mean: torch.Tensor
    log_std: torch.Tensor

    def log_prob(self, actions: torch.Tensor) -> torch.Tensor:
        return gaussian_log_prob(self.mean, self.log_std, actions)

    def entropy(self) -> torch.Tensor:
        return gaussian_entropy(self.log_std, self.mean.shape[0])

    def kl(self, other: Distribution) -> torch.Tensor:
        assert isinstance(other, DiagGaussian)
        return gaussian_kl(self.mean, self.log_std, other.mean, other.log_std)

    def detach(self) -> DiagGaussian:
        """A copy outside the graph. The log std is cloned: it is the policy's parameter itself,
        which a line search then moves in place, and a detached view would move with it (the
        old policy's KL would lose its log-std terms)."""
        return DiagGaussian(self.mean.detach(), self.log_std.detach().clone())

    def mode(self) -> torch.Tensor:
        """The mean, (B, A)."""
        return self.mean


Distribution = Categorical | DiagGaussian
