"""References for the Fisher-vector product tests (``test_trust_region``, ``test_numpy_fisher``):
small float64 MLPs with standard normal weights, and a categorical policy's Fisher matrix and
mean-KL Hessian computed by autograd, entry by entry."""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

F64 = torch.float64


def random_mlp(dims: list[int], seed: int, activation: type[nn.Module] = nn.Tanh) -> nn.Sequential:
    """``Linear, act, ..., Linear`` through ``dims``, float64, every parameter N(0, 1)."""
    g = torch.Generator().manual_seed(seed)
    layers: list[nn.Module] = []
    for i in range(len(dims) - 1):
        layers.append(nn.Linear(dims[i], dims[i + 1]))
        if i < len(dims) - 2:
            layers.append(activation())
    net = nn.Sequential(*layers).to(F64)
    with torch.no_grad():
        for prm in net.parameters():
            prm.copy_(torch.randn(prm.shape, generator=g, dtype=F64))
    return net


def _logits_of(net: nn.Module, obs: torch.Tensor) -> tuple[Callable, torch.Tensor]:
    """The logits as a function of the trainable parameters, flat (frozen ones held), and the
    current flat parameters."""
    names = [n for n, prm in net.named_parameters() if prm.requires_grad]
    params = [prm for prm in net.parameters() if prm.requires_grad]
    frozen = {n: prm.detach() for n, prm in net.named_parameters() if not prm.requires_grad}
    shapes = [prm.shape for prm in params]
    sizes = [prm.numel() for prm in params]

    def logits_of(theta: torch.Tensor) -> torch.Tensor:
        parts = torch.split(theta, sizes)
        d = {n: t.reshape(s) for n, t, s in zip(names, parts, shapes, strict=True)}
        return torch.func.functional_call(net, {**d, **frozen}, (obs,))

    return logits_of, torch.cat([prm.detach().reshape(-1) for prm in params])


def categorical_fisher(net: nn.Module, obs: torch.Tensor) -> torch.Tensor:
    """F = mean_s J' (diag p - p p') J over the trainable parameters, J the logits' Jacobian."""
    logits_of, theta0 = _logits_of(net, obs)
    with torch.no_grad():
        p = torch.softmax(logits_of(theta0), -1)
    jac = torch.autograd.functional.jacobian(logits_of, theta0)  # (B, A, P)
    m = torch.diag_embed(p) - p[:, :, None] * p[:, None, :]  # (B, A, A)
    return torch.einsum("bap,bac,bcq->pq", jac, m, jac) / obs.shape[0]


def kl_hessian(net: nn.Module, obs: torch.Tensor) -> torch.Tensor:
    """The Hessian of mean_s KL(pi_old(.|s) || pi_theta(.|s)) at theta_old (the current
    parameters): equal to the Fisher matrix there."""
    logits_of, theta0 = _logits_of(net, obs)
    with torch.no_grad():
        p_old = torch.softmax(logits_of(theta0), -1)

    def mean_kl(theta: torch.Tensor) -> torch.Tensor:
        logq = torch.log_softmax(logits_of(theta), -1)
        return (p_old * (torch.log(p_old) - logq)).sum(-1).mean()

    return torch.autograd.functional.hessian(mean_kl, theta0)


def explicit_fisher_and_kl_hessian(
    net: nn.Module, obs: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``categorical_fisher`` and ``kl_hessian``: two independent references."""
    return categorical_fisher(net, obs), kl_hessian(net, obs)
