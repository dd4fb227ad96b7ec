"""The diagonal Gaussian's closed forms against torch.distributions and autograd, and its
closed-form Fisher-vector product against the explicit Fisher matrix of a tiny network."""

from __future__ import annotations

import torch
from torch import nn
from torch.distributions import Independent, Normal, kl_divergence

from asrl.distributions import (
    gaussian_entropy,
    gaussian_fvp_closed_form,
    gaussian_kl,
    gaussian_log_prob,
)
from asrl.kernels.closed_form import MLPLinearization

F64 = torch.float64


def _dist(mean: torch.Tensor, log_std: torch.Tensor) -> Independent:
    return Independent(Normal(mean, torch.exp(log_std).expand_as(mean)), 1)


def test_log_prob_kl_and_entropy_match_torch_distributions() -> None:
    g = torch.Generator().manual_seed(0)
    mean, mean2 = (
        torch.randn(7, 3, generator=g, dtype=F64),
        torch.randn(7, 3, generator=g, dtype=F64),
    )
    log_std, log_std2 = (
        torch.randn(3, generator=g, dtype=F64),
        torch.randn(3, generator=g, dtype=F64),
    )
    a = torch.randn(7, 3, generator=g, dtype=F64)
    ref = _dist(mean, log_std)
    torch.testing.assert_close(gaussian_log_prob(mean, log_std, a), ref.log_prob(a))
    torch.testing.assert_close(gaussian_entropy(log_std, 7), ref.entropy())
    torch.testing.assert_close(gaussian_kl(mean, log_std, mean2, log_std2),
                               kl_divergence(ref, _dist(mean2, log_std2)))  # fmt: skip
    assert torch.all(gaussian_kl(mean, log_std, mean, log_std).abs() < 1e-12)


class TinyGaussian(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        g = torch.Generator().manual_seed(1)
        self.net = nn.Sequential(nn.Linear(3, 5), nn.Tanh(), nn.Linear(5, 2)).to(F64)
        with torch.no_grad():
            for p in self.net.parameters():
                p.copy_(torch.randn(p.shape, generator=g, dtype=F64))
        self.log_std = nn.Parameter(torch.tensor([0.3, -0.5], dtype=F64))


def _explicit_fisher(pol: TinyGaussian, obs: torch.Tensor) -> torch.Tensor:
    """E_s[ E_a[ grad log pi grad log pi^T ] ] in closed form per state: J^T Sigma^-1 J for the
    mean's parameters, 2 I for log_std, computed from the explicit Jacobian."""
    params = list(pol.net.parameters())
    p_mean = sum(p.numel() for p in params)
    a = pol.log_std.numel()
    fisher = torch.zeros(p_mean + a, p_mean + a, dtype=F64)
    inv_var = torch.exp(-2 * pol.log_std.detach())
    for s in obs:
        out = pol.net(s[None])[0]
        j = torch.stack([torch.cat([g.reshape(-1) for g in torch.autograd.grad(
            out[i], params, retain_graph=True)]) for i in range(a)])  # (A, P_mean)  # fmt: skip
        fisher[:p_mean, :p_mean] += j.T @ torch.diag(inv_var) @ j
    fisher /= obs.shape[0]
    fisher[p_mean:, p_mean:] = 2.0 * torch.eye(a, dtype=F64)
    return fisher


def _kl_hessian(pol: TinyGaussian, obs: torch.Tensor) -> torch.Tensor:
    """The Hessian of mean KL(pi_old || pi_theta) at theta_old, by autograd (a second truth)."""
    params = [*pol.net.parameters(), pol.log_std]
    with torch.no_grad():
        m_old, s_old = pol.net(obs), pol.log_std.clone()
    kl = gaussian_kl(m_old, s_old, pol.net(obs), pol.log_std).mean()
    grads = torch.cat([g.reshape(-1) for g in torch.autograd.grad(kl, params, create_graph=True)])
    rows = [torch.cat([h.reshape(-1) for h in torch.autograd.grad(gi, params, retain_graph=True)])
            for gi in grads]  # fmt: skip
    return torch.stack(rows)


def test_closed_form_fvp_equals_the_explicit_fisher_and_the_kl_hessian() -> None:
    pol = TinyGaussian()
    obs = torch.randn(6, 3, generator=torch.Generator().manual_seed(2), dtype=F64)
    fisher = _explicit_fisher(pol, obs)
    torch.testing.assert_close(fisher, _kl_hessian(pol, obs), rtol=0, atol=1e-10)
    p_mean = sum(p.numel() for p in pol.net.parameters())
    # the mean network's products layer by layer (asrl.kernels.closed_form, tested against
    # autograd for the categorical policy); the Gaussian adds Sigma^-1 and the log-std block
    lin = MLPLinearization([pol.net[0], pol.net[2]], True, obs)
    damping = 0.1
    fvp = gaussian_fvp_closed_form(lin.jvp, lin.vjp, pol.log_std, p_mean, obs.shape[0], damping)
    v = torch.randn(4, p_mean + 2, generator=torch.Generator().manual_seed(3), dtype=F64)
    ref = v @ (fisher + damping * torch.eye(p_mean + 2, dtype=F64))
    torch.testing.assert_close(fvp(v), ref, rtol=1e-10, atol=1e-10)


def test_a_detached_gaussian_keeps_its_log_std_when_the_policy_moves() -> None:
    """pi_old of a line search: the actor's log std is a parameter the search moves in place,
    and a detached view of it would move too (the KL to pi_old would lose its log-std terms)."""
    from asrl.nets import GaussianActor, NetSpec

    actor = GaussianActor(NetSpec(3, 2, 1, actions="gaussian"), torch.Generator().manual_seed(0))
    obs = torch.randn(5, 3, generator=torch.Generator().manual_seed(1))
    old = actor.dist(obs).detach()
    with torch.no_grad():
        actor.log_std.add_(0.5)
    new = actor.dist(obs)
    assert torch.equal(old.log_std, new.log_std - 0.5)
    want = kl_divergence(_dist(old.mean, old.log_std), _dist(new.mean, new.log_std))
    torch.testing.assert_close(old.kl(new), want)
