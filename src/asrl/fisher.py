"""The Fisher-vector products of a policy's KL, in torch: the references that
``asrl.kernels.Kernels.fisher_product`` falls back on, and the tests' yardstick for the closed
forms (``asrl.kernels.closed_form``, ``asrl.kernels.numpy_fisher``).

``kl_fvp`` is Pearlmutter's double backward for any policy; ``gauss_newton_fvp`` the
Gauss-Newton form for a categorical network of any architecture (the NatureCNN).
``tests/test_trust_region.py`` holds both to the explicit Fisher matrix of a tiny network.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import nn

from asrl.distributions import Categorical, Distribution
from asrl.nets import Policy


def flat_grad(
    out: torch.Tensor, params: Sequence[torch.Tensor], create_graph: bool = False
) -> torch.Tensor:
    """Gradient of a scalar ``out`` w.r.t. ``params`` as one flat vector."""
    grads = torch.autograd.grad(out, list(params), allow_unused=True, create_graph=create_graph)
    pairs = zip(grads, params, strict=True)
    return torch.cat([(torch.zeros_like(p) if g is None else g).reshape(-1) for g, p in pairs])


def kl_fvp(
    policy: Policy | nn.Module, obs: torch.Tensor, damping: float
) -> Callable[[torch.Tensor], torch.Tensor]:
    """Fisher-vector products ``(F + damping I) v`` of a policy at its current weights.

    F is the Hessian of mean KL(pi_old || pi_theta) at theta = theta_old, which equals the Fisher
    information matrix (categorical: E[J^T (diag p - p p^T) J], J the Jacobian of the logits;
    Gaussian: J_mu^T Sigma^-1 J_mu for the mean's parameters, 2 I for the log std). Computed by
    Pearlmutter's double-backward trick on the policy's ``dist``; the returned function takes V
    of shape (K, P) and does all K products in one batched backward pass.
    """
    params = [p for p in policy.parameters() if p.requires_grad]
    dist = policy_dist(policy, obs)
    kl = dist.detach().kl(dist).mean()
    g = flat_grad(kl, params, create_graph=True)

    def fvp(v: torch.Tensor) -> torch.Tensor:
        k = v.shape[0]
        gv = v @ g  # (K,)
        if k == 1:
            hv = torch.autograd.grad(gv[0], params, retain_graph=True)
            flat = torch.cat([h.reshape(-1) for h in hv])[None]
        else:
            eye = torch.eye(k, dtype=v.dtype, device=v.device)
            hv = torch.autograd.grad(
                gv, params, grad_outputs=eye, retain_graph=True, is_grads_batched=True
            )
            flat = torch.cat([h.reshape(k, -1) for h in hv], dim=1)
        return flat + damping * v

    return fvp


def policy_dist(policy: nn.Module, obs: torch.Tensor) -> Distribution:
    """``policy.dist(obs)`` for an ``asrl.nets`` actor; a bare network is taken to output the
    logits of a categorical policy."""
    dist = getattr(policy, "dist", None)
    if callable(dist):
        out: Distribution = dist(obs)
        return out
    return Categorical(torch.log_softmax(policy(obs), dim=-1))


def gauss_newton_fvp(
    policy: nn.Module, obs: torch.Tensor, damping: float
) -> Callable[[torch.Tensor], torch.Tensor]:
    """``kl_fvp``'s products for a categorical policy of any architecture, in the Gauss-Newton
    form ``(1/B) J' (diag p - p p') J v + damping v`` (J the Jacobian of the logits, p pi_old).

    J v comes from forward-mode AD (``torch.func.jvp``), J' u from one backward pass through the
    logits' graph, which is built once. For the NatureCNN this costs about 0.6 of the double
    backward per product and a third of its set-up (``benchmarks/pixel_bound.py``); the values
    are the same up to rounding (``tests/test_trust_region.py``: both against the explicit
    Fisher).
    """
    named = [(n, p) for n, p in policy.named_parameters() if p.requires_grad]
    params = [p for _, p in named]
    sizes = [p.numel() for p in params]
    logits = policy(obs)
    probs = torch.softmax(logits.detach(), dim=-1)
    primals = {n: p.detach() for n, p in named}

    def logits_at(weights: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.func.functional_call(policy, weights, (obs,))

    def fvp(v: torch.Tensor) -> torch.Tensor:
        rows = []
        for row in v:
            tangents = {n: t.view_as(p) for (n, p), t in zip(named, torch.split(row, sizes),
                                                             strict=True)}  # fmt: skip
            jv = torch.func.jvp(logits_at, (primals,), (tangents,))[1]
            u = probs * jv
            u = (u - probs * u.sum(-1, keepdim=True)) / obs.shape[0]
            g = torch.autograd.grad(logits, params, grad_outputs=u, retain_graph=True)
            rows.append(torch.cat([x.reshape(-1) for x in g]))
        return torch.stack(rows) + damping * v

    return fvp
