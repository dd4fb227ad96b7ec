"""The optional accelerator: numpy kernels and closed-form products for plain MLPs.

Every method is written once, in torch (its file under ``asrl/algos``). For the networks of
classic control (a few small Linear layers) torch's per-call cost dominates, so where a network
allows it the same arithmetic runs here instead:

- ``mlp``: tanh MLPs in numpy: the rollout's action sampling (``NumpyMLP``), the TRPO family's
  critic fitting (``NumpyCriticTrainer``: forward, backward and Adam), PPO's and A2C's whole
  minibatch steps (``NumpyJointOptimizer`` with ``NumpyAdam`` / ``NumpyRMSprop``);
- ``pg_grads``: PPO's and A2C's loss gradients at the network outputs, in closed form;
- ``ppo`` and ``a2c``: their numpy update bodies, step for step the torch ones;
- ``asrl.trust_region.MLPLinearization``: Fisher-vector products and the K surrogate gradients
  of a tanh or ReLU MLP policy layer by layer in torch, without double backward.

Which applies is decided in one place, ``kernels(net, device, enabled)``, once per network when
a model is built; ``enabled`` is the config's ``fast`` field (True by default; False runs torch
autograd throughout, the reference). The numpy path equals the torch path up to float32 rounding:
``tests/test_fast_mlp.py``, ``tests/test_pg_grads.py`` and the methods' tests state the
tolerances (1e-5 relative on gradients, 2e-5 on a whole PPO or A2C update).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

ACTIVATION_NAMES: dict[type[nn.Module], str] = {nn.Tanh: "tanh", nn.ReLU: "relu"}


@dataclass(frozen=True)
class Kernels:
    """What the accelerator can do for one network."""

    layers: tuple[nn.Linear, ...]
    """The MLP's Linear layers, input to output."""
    activation: str
    """``tanh`` or ``relu`` (``none`` for a single Linear layer)."""
    numpy: bool
    """The numpy kernels apply: a tanh MLP (or one Linear layer) on the CPU."""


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


def kernels(module: nn.Module, device: torch.device, enabled: bool = True) -> Kernels | None:
    """The accelerator's reach for ``module`` (an ``asrl.nets`` network, or a bare Sequential)
    on ``device``; None when it is off or the network is not a plain MLP."""
    if not enabled:
        return None
    found = plain_mlp(getattr(module, "net", module))
    if found is None:
        return None
    layers, activation = found
    numpy = device.type == "cpu" and activation in ("tanh", "none")
    return Kernels(layers, activation, numpy)


def numpy_layers(
    module: nn.Module, device: torch.device, enabled: bool = True
) -> list[nn.Linear] | None:
    """The Linear layers of ``module`` when the numpy kernels apply to it, else None."""
    k = kernels(module, device, enabled)
    return list(k.layers) if k is not None and k.numpy else None
