"""Networks: MLP trunks, the categorical actor and the multi-head critic (one head per reward).

Initialisation follows OpenAI Baselines (``a2c/utils.py: ortho_init``): orthogonal weights with
gain sqrt(2) in hidden layers, 0.01 in the policy head, 1.0 in the value heads; zero biases.
Every initialisation draws from an explicit ``torch.Generator`` (no global RNG).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU}


def _linear(in_dim: int, out_dim: int, gain: float, gen: torch.Generator) -> nn.Linear:
    """A Linear layer initialised only from ``gen``.

    torch's default initialisation runs inside ``fork_rng``, so the global RNG is left as it was
    (``skip_init`` would do the same but costs ~0.7 s on first use, in torch's meta-tensor path).
    """
    with torch.random.fork_rng(devices=[]):
        layer = nn.Linear(in_dim, out_dim)
    nn.init.orthogonal_(layer.weight, gain=gain, generator=gen)
    nn.init.zeros_(layer.bias)
    return layer


def mlp(
    in_dim: int,
    hidden: Sequence[int],
    out_dim: int,
    activation: str,
    out_gain: float,
    gen: torch.Generator,
) -> nn.Sequential:
    """Linear layers with ``activation`` between them; the last layer is linear."""
    if activation not in ACTIVATIONS:
        raise ValueError(f"unknown activation {activation!r}; valid: {sorted(ACTIVATIONS)}")
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers += [_linear(d, h, math.sqrt(2), gen), ACTIVATIONS[activation]()]
        d = h
    layers.append(_linear(d, out_dim, out_gain, gen))
    return nn.Sequential(*layers)


@dataclass(frozen=True)
class NetSpec:
    """Shapes of the networks, saved in checkpoints so a model can be rebuilt without its env."""

    obs_dim: int
    num_actions: int
    num_heads: int
    hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"


class Actor(nn.Module):
    """Categorical policy pi(a|s) = softmax(logits(s))."""

    def __init__(self, spec: NetSpec, gen: torch.Generator) -> None:
        super().__init__()
        self.spec = spec
        self.net = mlp(spec.obs_dim, spec.hidden, spec.num_actions, spec.activation, 0.01, gen)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Logits (B, A)."""
        return self.net(obs)

    def log_probs(self, obs: torch.Tensor) -> torch.Tensor:
        """log pi(.|s), (B, A)."""
        return torch.log_softmax(self.net(obs), dim=-1)

    def numpy_snapshot(self) -> NumpyMLP | None:
        """A numpy copy of the current weights, for fast action sampling during a rollout."""
        if self.spec.activation != "tanh":
            return None
        linears = [m for m in self.net if isinstance(m, nn.Linear)]
        return NumpyMLP(
            [m.weight.detach().cpu().numpy().T.copy() for m in linears],
            [m.bias.detach().cpu().numpy().copy() for m in linears],
        )


class Critic(nn.Module):
    """Multi-head value function: V(s) in R^K, one head per reward column."""

    def __init__(self, spec: NetSpec, gen: torch.Generator) -> None:
        super().__init__()
        self.spec = spec
        self.net = mlp(spec.obs_dim, spec.hidden, spec.num_heads, spec.activation, 1.0, gen)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Values (B, K)."""
        return self.net(obs)


class NumpyMLP:
    """Forward pass of a tanh MLP in numpy: ~3x cheaper than torch for a batch of 16 rows."""

    def __init__(self, weights: list[np.ndarray], biases: list[np.ndarray]) -> None:
        self.weights = weights
        self.biases = biases

    def __call__(self, x: np.ndarray) -> np.ndarray:
        h = x
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ w
            h += b
            if i < last:
                np.tanh(h, out=h)
        return h


def gumbel_sample(logits: np.ndarray, uniform: np.ndarray) -> np.ndarray:
    """Sample a ~ softmax(logits) row-wise by the Gumbel-max trick from uniforms in [0, 1).

    argmax(logits - log(-log U)) is distributed as softmax(logits) exactly.
    """
    u = np.clip(uniform, 1e-12, 1.0 - 1e-12)
    return np.argmax(logits - np.log(-np.log(u)), axis=-1)


def categorical_kl(logp_old: torch.Tensor, logp_new: torch.Tensor) -> torch.Tensor:
    """KL(pi_old || pi_new) per row from log-probabilities (B, A)."""
    return (logp_old.exp() * (logp_old - logp_new)).sum(-1)


def categorical_entropy(logp: torch.Tensor) -> torch.Tensor:
    """Entropy per row from log-probabilities (B, A)."""
    return -(logp.exp() * logp).sum(-1)
