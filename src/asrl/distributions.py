"""The diagonal Gaussian policy's math, beside the categorical one (``nets.categorical_kl`` /
``categorical_entropy``): log-probabilities, KL and entropy in closed form, and its Fisher-vector
products (pure functions; ``tests/test_distributions.py`` checks them against
``torch.distributions`` and an explicit Fisher matrix).

The policy is N(mu_theta(s), diag(sigma^2)) with a state-independent ``log_std`` (Baselines' and
SB3's default). Its Fisher information for one state, in the parameters (theta, log_std), is
block diagonal: J_mu^T diag(1 / sigma^2) J_mu for the mean's parameters (J_mu: the Jacobian of
the mean) and 2 I for ``log_std``; the cross terms vanish. First step of continuous actions: the
nets, the sampler and the methods do not use it yet.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

LOG_2PI_E = math.log(2 * math.pi * math.e)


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
