"""Networks: MLP or NatureCNN trunks, the actors (categorical for discrete actions, diagonal
Gaussian for continuous ones) and the multi-head critic (one head per reward).

The actor follows the action space (``action_kind``): a ``Discrete`` space gets ``Actor``
(softmax over logits), a ``Box`` gets ``GaussianActor`` (mean from the trunk, a state-independent
log std starting at 0, as Baselines' and SB3's). Both have ``dist(obs)``, the action
distribution of ``asrl.distributions``, which is all the methods use.

The trunk follows the observation space (``trunk_for``): images (uint8 boxes of shape (H, W),
(C, H, W) or (H, W, C)) get the NatureCNN of Mnih et al. 2015 (convolutions 32x8x8 stride 4,
64x4x4 stride 2, 64x3x3 stride 1, then 512 units, ReLU; inputs scaled by 1/255), everything else
an MLP on the flattened observation. Every network takes flattened observations (B, obs_dim) and
reshapes them itself, so the algorithms never need to know which trunk they train.

Initialisation follows OpenAI Baselines (``a2c/utils.py: ortho_init``): orthogonal weights with
gain sqrt(2) in hidden layers, 0.01 in the policy head (the logits, or the Gaussian's mean),
1.0 in the value heads; zero biases.
Every initialisation draws from an explicit ``torch.Generator`` (no global RNG).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from gymnasium import spaces
from torch import nn

from asrl.distributions import (
    Categorical,
    DiagGaussian,
    categorical_entropy,
    categorical_kl,
)

__all__ = ["Actor", "Critic", "GaussianActor", "NetSpec", "Policy", "QNet", "action_kind",
           "actor_for", "categorical_entropy", "categorical_kl", "gumbel_noise", "gumbel_sample",
           "mlp_layers", "plain_mlp", "trunk_for"]  # fmt: skip

ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU}
ACTIVATION_NAMES: dict[type[nn.Module], str] = {v: k for k, v in ACTIVATIONS.items()}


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


def plain_mlp(net: nn.Module) -> tuple[tuple[nn.Linear, ...], str] | None:
    """The Linear layers and the activation of ``Linear (act Linear)*`` with one activation
    type (Tanh or ReLU), or None for any other network (a CNN, mixed activations, ...)."""
    if not isinstance(net, nn.Sequential) or len(net) % 2 == 0:
        return None
    layers, acts = list(net)[0::2], list(net)[1::2]
    if not all(type(m) is nn.Linear for m in layers):
        return None
    kinds = {type(m) for m in acts}
    if len(kinds) > 1 or not kinds <= set(ACTIVATION_NAMES):
        return None
    activation = ACTIVATION_NAMES[kinds.pop()] if kinds else "none"
    return tuple(m for m in layers if isinstance(m, nn.Linear)), activation


def mlp_parts(module: nn.Module) -> tuple[list[nn.Linear], str]:
    """The Linear layers and the activation (``tanh``, ``relu`` or ``none``) of an
    ``asrl.nets`` network (or a bare Sequential) that is a plain MLP; a ValueError for any other
    (the kernel selection never hands one over)."""
    found = plain_mlp(getattr(module, "net", module))
    if found is None:
        raise ValueError(f"{type(module).__name__} is not a plain MLP")
    return list(found[0]), found[1]


def mlp_layers(module: nn.Module) -> list[nn.Linear]:
    """The Linear layers of a plain MLP (``mlp_parts``)."""
    return mlp_parts(module)[0]


@dataclass(frozen=True)
class NetSpec:
    """Shapes of the networks, saved in checkpoints so a model can be rebuilt without its env."""

    obs_dim: int
    num_actions: int
    """The number of actions (categorical) or the action vector's length (Gaussian)."""
    num_heads: int
    hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    trunk: str = "mlp"
    """``mlp`` or ``cnn`` (NatureCNN), from ``trunk_for(observation space)``."""
    obs_shape: tuple[int, ...] = ()
    """The observation's shape (the CNN reshapes flattened inputs to it)."""
    actions: str = "categorical"
    """``categorical`` or ``gaussian``, from ``action_kind(action space)``."""


def action_kind(space: object) -> str:
    """``categorical`` for a ``Discrete`` action space, ``gaussian`` for a 1-D ``Box`` of finite
    or infinite bounds; a clear error for anything else."""
    if isinstance(space, spaces.Discrete):
        return "categorical"
    if isinstance(space, spaces.Box) and len(space.shape) == 1 and space.shape[0] >= 1:
        if not np.issubdtype(space.dtype, np.floating):
            raise ValueError(f"a Box action space of dtype {space.dtype} is not supported "
                             "(continuous actions must be floats)")  # fmt: skip
        return "gaussian"
    raise ValueError(
        f"action space {space} is not supported: asrl's policies are categorical (Discrete) or "
        "diagonal Gaussian (a 1-D Box)"
    )


NATURE_CNN_MIN_SIDE = 36
"""The smallest image side NatureCNN takes: 8x8 stride 4, 4x4 stride 2, then 3x3."""


def trunk_for(space: object) -> str:
    """``cnn`` for image observations (a uint8 box of 2 or 3 dimensions, each side >= 36 except
    a channel axis: NatureCNN's three convolutions need 36 pixels), else ``mlp``."""
    shape = tuple(getattr(space, "shape", None) or ())
    if getattr(space, "dtype", None) != np.uint8 or len(shape) not in (2, 3):
        return "mlp"
    sides = sorted(shape)[-2:]
    return "cnn" if min(sides) >= NATURE_CNN_MIN_SIDE else "mlp"


def image_layout(shape: tuple[int, ...]) -> tuple[int, int, int, bool]:
    """(channels, height, width, channels_last) of an image observation shape."""
    if len(shape) == 2:
        return 1, shape[0], shape[1], False
    if shape[-1] <= 4 and shape[0] > 4:  # (H, W, C), as Gymnasium's image envs
        return shape[2], shape[0], shape[1], True
    return shape[0], shape[1], shape[2], False


def _conv(c_in: int, c_out: int, k: int, s: int, gen: torch.Generator) -> nn.Conv2d:
    with torch.random.fork_rng(devices=[]):
        layer = nn.Conv2d(c_in, c_out, k, s)
    nn.init.orthogonal_(layer.weight, gain=math.sqrt(2), generator=gen)
    assert layer.bias is not None
    nn.init.zeros_(layer.bias)
    return layer


def nature_cnn(shape: tuple[int, ...], out_dim: int, out_gain: float,
               gen: torch.Generator) -> nn.Sequential:  # fmt: skip
    """NatureCNN (Mnih et al. 2015) and a linear head, on (B, C, H, W) inputs in [0, 1]."""
    c, h, w, _ = image_layout(shape)
    convs = [_conv(c, 32, 8, 4, gen), nn.ReLU(), _conv(32, 64, 4, 2, gen), nn.ReLU(),
             _conv(64, 64, 3, 1, gen), nn.ReLU(), nn.Flatten()]  # fmt: skip
    with torch.no_grad():
        flat = nn.Sequential(*convs)(torch.zeros(1, c, h, w)).shape[1]
    return nn.Sequential(*convs, _linear(flat, 512, math.sqrt(2), gen), nn.ReLU(),
                         _linear(512, out_dim, out_gain, gen))  # fmt: skip


class _Net(nn.Module):
    """A trunk and a linear head; flattened observations in, (B, out) out."""

    spec: NetSpec
    net: nn.Sequential
    _image: tuple[int, int, int, bool] | None

    def _build(self, spec: NetSpec, out_dim: int, out_gain: float, gen: torch.Generator) -> None:
        self.spec = spec
        if spec.trunk == "cnn":
            self.net = nature_cnn(spec.obs_shape, out_dim, out_gain, gen)
            c, h, w, last = image_layout(spec.obs_shape)
            self._image = (c, h, w, last)
        elif spec.trunk == "mlp":
            self.net = mlp(spec.obs_dim, spec.hidden, out_dim, spec.activation, out_gain, gen)
            self._image = None
        else:
            raise ValueError(f"unknown trunk {spec.trunk!r}; valid: mlp, cnn")

    def _inputs(self, obs: torch.Tensor) -> torch.Tensor:
        if self._image is None:
            return obs
        c, h, w, last = self._image
        x = obs.reshape(obs.shape[0], h, w, c).permute(0, 3, 1, 2) if last else obs.reshape(
            obs.shape[0], c, h, w)  # fmt: skip
        # channels-last layout: oneDNN's convolutions take about half the time of a backward
        # pass in it on this CPU (benchmarks/pixel_bound.py); the values are the same
        return x.contiguous(memory_format=torch.channels_last) * (1.0 / 255.0)


class Actor(_Net):
    """Categorical policy pi(a|s) = softmax(logits(s))."""

    def __init__(self, spec: NetSpec, gen: torch.Generator) -> None:
        super().__init__()
        self._build(spec, spec.num_actions, 0.01, gen)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Logits (B, A)."""
        return self.net(self._inputs(obs))

    def log_probs(self, obs: torch.Tensor) -> torch.Tensor:
        """log pi(.|s), (B, A)."""
        return torch.log_softmax(self(obs), dim=-1)

    def dist(self, obs: torch.Tensor) -> Categorical:
        return Categorical(self.log_probs(obs))


class GaussianActor(_Net):
    """Diagonal Gaussian policy N(mean(s), diag(exp(log_std)^2)), ``log_std`` one parameter per
    action dimension (not a function of the state), initialised to ``log_std_init``."""

    def __init__(self, spec: NetSpec, gen: torch.Generator, log_std_init: float = 0.0) -> None:
        super().__init__()
        self._build(spec, spec.num_actions, 0.01, gen)
        self.log_std = nn.Parameter(torch.full((spec.num_actions,), float(log_std_init)))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """The mean (B, A)."""
        return self.net(self._inputs(obs))

    def dist(self, obs: torch.Tensor) -> DiagGaussian:
        return DiagGaussian(self(obs), self.log_std)


Policy = Actor | GaussianActor


def actor_for(spec: NetSpec, gen: torch.Generator, log_std_init: float = 0.0) -> Policy:
    """The actor of ``spec.actions`` (``log_std_init``: the Gaussian's initial log std)."""
    if spec.actions == "categorical":
        return Actor(spec, gen)
    if spec.actions == "gaussian":
        return GaussianActor(spec, gen, log_std_init)
    raise ValueError(f"unknown action distribution {spec.actions!r}; valid: categorical, gaussian")


class QNet(_Net):
    """Action values Q(s, .) in R^A, one output per action (ACER's critic)."""

    def __init__(self, spec: NetSpec, gen: torch.Generator) -> None:
        super().__init__()
        self._build(spec, spec.num_actions, 1.0, gen)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Q-values (B, A)."""
        return self.net(self._inputs(obs))


class Critic(_Net):
    """Multi-head value function: V(s) in R^K, one head per reward column."""

    def __init__(self, spec: NetSpec, gen: torch.Generator) -> None:
        super().__init__()
        self._build(spec, spec.num_heads, 1.0, gen)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Values (B, K)."""
        return self.net(self._inputs(obs))


def gumbel_sample(logits: np.ndarray, uniform: np.ndarray) -> np.ndarray:
    """Sample a ~ softmax(logits) row-wise by the Gumbel-max trick from uniforms in [0, 1).

    argmax(logits - log(-log U)) is distributed as softmax(logits) exactly.
    """
    return np.argmax(logits + gumbel_noise(uniform), axis=-1)


def gumbel_noise(uniform: np.ndarray) -> np.ndarray:
    """-log(-log U) of uniforms in [0, 1) (clipped to [1e-12, 1 - 1e-12])."""
    u = np.clip(uniform, 1e-12, 1.0 - 1e-12)
    return -np.log(-np.log(u))
