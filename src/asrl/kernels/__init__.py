"""The kernels a model runs, chosen once: numpy and closed-form versions of its hot steps.

Every method is written once, in torch, each step's reference beside the loss it computes:
the surrogate's gradients and the policy step in ``asrl.trust_region``, the KL's Fisher-vector
products in ``asrl.fisher``, the critic's fit in ``asrl.algos.on_policy``, PPO's and A2C's
minibatch steps in ``asrl.algos.ppo`` and ``asrl.algos.a2c``, ACER's step in ``asrl.algos.acer``.
For the small networks of classic control torch's per-call cost dominates, so where the networks
allow it the same arithmetic runs here instead:

- ``numpy_mlp``: tanh and ReLU MLPs in numpy: forward, backward, Adam, RMSprop; the rollout's
  sampling network (``MLPSnapshot``), the critic's fit (``NumpyCriticTrainer``); their tanh is
  ``fast_tanh.tanh32``, a rational approximation within 3.3e-7, 3x faster than ``np.tanh``;
- ``compiled_critic``: that fit's every minibatch step in one compiled call, the numpy loop's
  arithmetic to the bit, calling numpy's own BLAS (``blas``) where it can be found;
- ``numpy_losses``: PPO's and A2C's losses with their gradients at the network outputs
  (categorical logits, or a Gaussian's mean and log std);
- ``numpy_steps``: PPO's and A2C's minibatch steps (``NumpyPPOStep``, ``NumpyA2CStep``); for a
  categorical policy PPO's whole update and A2C's step each in one compiled call
  (``compiled_pg``: within float32 rounding, its ``exp`` and ``log`` libm's);
- ``numpy_acer``: ACER's training step (``NumpyACERStep``);
- ``numpy_fisher``: the Fisher-vector products of TRPO's and ASR's conjugate gradient, the
  closed forms below with all K vectors in each layer's one matrix product (each product one
  compiled call, ``compiled_fisher``, where ``blas`` finds numpy's BLAS: the same to the bit);
- ``numpy_policy``: the trust-region family's whole policy step (``NumpyPolicyBatch``: the
  surrogate gradients, the products above, the conjugate gradient, whose whole recursion is one
  compiled call with the compiled products, and the line search); its tanh is ``tanh32`` too;
- ``pairwise``: numpy's pairwise float32 sums, to the bit, for the compiled kernels;
- ``fused``: a whole rollout of a built-in classic-control env in one compiled call;
- ``closed_form``: Fisher-vector products and the K surrogate gradients of a tanh or ReLU MLP
  policy, layer by layer in torch, without double backward.

The compiled kernels are cached by numba beside their files. numba keys a cached kernel by its
own file's contents only, and ``compiled_fisher`` and ``compiled_pg`` call ``compiled_critic``'s
products: after editing ``compiled_critic``, ``make clean`` drops the caches (a fresh checkout
has none).

``Kernels.select`` decides, once per model (``Algorithm.__init__``), from the config's ``fast``
switch, the device and the networks (``NetSpec``); the methods call ``model.kernels`` and pass
no flag. ``fast=False`` runs torch autograd throughout, the reference. The versions agree up to
float32 rounding (and tanh32's 3.3e-7): ``tests/test_numpy_mlp.py``, ``tests/test_numpy_losses.py``,
``tests/test_trust_region.py`` and the methods' tests state the tolerances (1e-5 relative on
gradients, 2e-5 on a whole PPO or A2C update).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

import numpy as np
import torch
from torch import nn

from asrl import fisher, trust_region
from asrl.distributions import Distribution
from asrl.envs.core import MultiRewardVecEnv
from asrl.kernels import fused
from asrl.kernels.closed_form import mlp_policy_fvp, mlp_surrogate_gradients
from asrl.kernels.numpy_fisher import NumpyMLPFisher
from asrl.kernels.numpy_mlp import MLPSnapshot
from asrl.kernels.numpy_policy import NumpyPolicyBatch
from asrl.nets import NetSpec, mlp_parts

T = TypeVar("T")
FisherProduct = Callable[[torch.Tensor], torch.Tensor]


class NumpyVersion(Protocol):
    """A numpy implementation of a step (the class ``Kernels.choose`` may return)."""

    @classmethod
    def applies(cls, spec: NetSpec) -> bool: ...


@dataclass(frozen=True)
class Kernels:
    """The implementations one model uses (``Kernels.select`` chooses them)."""

    spec: NetSpec
    """The networks' description (trunk, activation, action kind)."""
    device: torch.device
    numpy: bool
    """Tanh or ReLU MLPs on the CPU: sampling, the critic's fit, PPO's / A2C's minibatch
    steps and ACER's step run in numpy (``numpy_mlp``, ``numpy_steps``, ``numpy_acer``)."""
    closed_form: bool
    """Plain MLP policies (tanh or ReLU): Fisher products and surrogate gradients in closed
    form (``closed_form``)."""
    gauss_newton: bool
    """Another categorical network (the NatureCNN): Fisher products in the Gauss-Newton form."""

    @classmethod
    def select(cls, fast: bool, device: torch.device, spec: NetSpec) -> Kernels:
        """The one decision: ``fast`` (the config's switch) off gives torch autograd
        throughout; on, each kernel applies where the networks and the device allow it."""
        mlp = fast and spec.trunk == "mlp" and spec.activation in ("tanh", "relu")
        return cls(spec, device, numpy=mlp and device.type == "cpu", closed_form=mlp,
                   gauss_newton=fast and not mlp and spec.actions == "categorical")  # fmt: skip

    @property
    def name(self) -> str:
        """``numpy``, ``closed-form``, ``gauss-newton`` or ``torch`` (the fastest that applies)."""
        for name, on in (("numpy", self.numpy), ("closed-form", self.closed_form),
                         ("gauss-newton", self.gauss_newton)):  # fmt: skip
            if on:
                return name
        return "torch"

    def choose(self, reference: type[T], numpy_version: type[NumpyVersion]) -> type[T]:
        """The class of a step that has a numpy version: ``numpy_version`` where the numpy
        kernels apply to these networks (and the version takes their action kind), else the
        torch ``reference``; both take the same arguments and have the same methods."""
        if self.numpy and numpy_version.applies(self.spec):
            return numpy_version  # type: ignore[return-value]
        return reference

    # -- the rollout ---------------------------------------------------------------------------
    def fuses(self, env: MultiRewardVecEnv) -> bool:
        """Whole rollouts of ``env`` in one compiled call (``fused``): where the numpy kernels
        apply (a tanh or ReLU MLP policy on the CPU) and ``env`` is a built-in classic env with its
        compiled potentials only."""
        return self.numpy and fused.fuses(env)

    # -- the rollout's sampling network, the critic's values ------------------------------------
    def frozen_outputs(self, net: nn.Module) -> Callable[[np.ndarray], np.ndarray]:
        """``net``'s outputs (an actor's logits or Gaussian mean, a critic's values) for flat
        float32 observations (B, obs_dim), frozen at its current weights: numpy for a tanh or
        ReLU MLP on the CPU, else a torch forward pass."""
        if self.numpy:
            layers, activation = mlp_parts(net)
            return MLPSnapshot.of(layers, activation == "relu")
        device = self.device

        def outputs(obs: np.ndarray) -> np.ndarray:
            with torch.inference_mode():
                x = torch.as_tensor(obs, dtype=torch.float32, device=device)
                return net(x).float().cpu().numpy()  # type: ignore[no-any-return]

        return outputs

    # -- the trust-region family --------------------------------------------------------------
    def fisher_product(self, actor: nn.Module, obs: torch.Tensor, damping: float) -> FisherProduct:
        """``V -> (F + damping I) V`` for the K rows of V, F the policy's Fisher at its current
        weights on ``obs``: closed form for an MLP, Gauss-Newton for another categorical
        network, else the double-backward reference (``fisher.kl_fvp``); the closed form
        in numpy (``numpy_fisher``) where the numpy kernels apply."""
        if self.numpy:
            products = NumpyMLPFisher.of(actor, obs, damping)
            if products is not None:
                return products
        if self.closed_form:
            fvp = mlp_policy_fvp(actor, obs, damping)
            if fvp is not None:  # None only for a network with frozen parameters
                return fvp
        if self.gauss_newton:
            return fisher.gauss_newton_fvp(actor, obs, damping)
        return fisher.kl_fvp(actor, obs, damping)

    def surrogate_gradients(
        self, actor: Any, obs: torch.Tensor, actions: torch.Tensor, adv: torch.Tensor
    ) -> tuple[torch.Tensor, Distribution]:
        """G (K, P): the gradients of the K surrogates mean(pi/pi_old * A_k) at theta_old, and
        pi_old's distribution at ``obs`` (detached): closed form for an MLP, else one batched
        backward pass (``trust_region.surrogate_gradients``)."""
        if self.closed_form:
            g = mlp_surrogate_gradients(actor, obs, actions, adv)
            if g is not None:
                with torch.no_grad():
                    return g, actor.dist(obs).detach()
        return trust_region.surrogate_gradients(actor, obs, actions, adv)

    def policy_batch(
        self, actor: Any, obs: torch.Tensor, actions: torch.Tensor
    ) -> trust_region.PolicyBatch:
        """The policy at theta_old on an update's batch, which a trust-region step works on:
        in numpy (``numpy_policy``) for a tanh or ReLU MLP where the numpy kernels apply, else
        in torch with this object's Fisher products and gradients
        (``trust_region.TorchPolicyBatch``)."""
        if self.numpy:
            batch = NumpyPolicyBatch.of(actor, obs, actions)
            if batch is not None:
                return batch
        return trust_region.TorchPolicyBatch(actor, obs, actions, self)
