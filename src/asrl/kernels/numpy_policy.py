"""The trust-region policy step of a tanh or ReLU MLP policy in numpy (``asrl.kernels``): the
``PolicyBatch`` that TRPO, LSRH, ASR and the ensembles step on when the numpy kernels apply.

``asrl.trust_region.TorchPolicyBatch`` is the reference. On classic control's shapes (a 64 x 64
or 32 x 32 policy, 1,024 to 5,000 rows) each of its operations is a handful of small torch calls,
and their dispatch, not the arithmetic, is most of a TRPO update's policy step. Here the same
arithmetic is a few numpy products:

- one forward pass at theta_old on the whole batch keeps each layer's input and the
  activation's derivative (``NumpyMLPFisher``'s linearisation), and gives pi_old;
- the K surrogate gradients are one backward pass of the K columns' output gradients at once:
  categorical, d/d logits of mean_b A_bk log pi(a_b|s_b) = A_bk (onehot(a_b) - p_b) / B;
  Gaussian, A_bk (a_b - mu_b) / sigma^2 / B for the mean and mean_b A_bk (z_b^2 - 1) for the
  log std (z the standardised residual); the mean entropy's gradient likewise,
  -p (log p + H) / B at the logits, or 1 for each log std;
- the Fisher products are ``NumpyMLPFisher``'s, on every ``fvp_subsample``-th state (those
  rows of the same linearisation, ``NumpyMLPFisher.every``);
- the conjugate gradient is ``trust_region.conjugate_gradient`` on numpy arrays, its whole
  recursion one compiled call where the products are compiled (``FisherProducts.solve``);
- the line search's forward passes run on a flat float32 parameter vector in torch's order,
  and only the accepted weights are copied into the torch policy;
- in float32 a tanh layer's activation is ``fast_tanh.tanh32`` (within 3.3e-7 of tanh; numpy's
  own, within 6e-8, was ~3x slower and most of a forward pass on these shapes), here and in the
  linearisation.

All in the policy's dtype (float32 in training), as the torch path; ``tests/test_numpy_policy.py``
holds whole steps to the torch reference (weights within 1e-5 relative to their scale) and the
gradients to autograd.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from asrl import trust_region
from asrl.distributions import LOG_2PI_E
from asrl.kernels.closed_form import policy_mlp
from asrl.kernels.fast_tanh import bias_tanh32
from asrl.kernels.numpy_fisher import NumpyMLPFisher
from asrl.kernels.numpy_losses import log_softmax
from asrl.nets import Policy
from asrl.trust_region import TrustRegionSettings, line_search_stats, set_flat

FloatArray = np.ndarray


class NumpyPolicyBatch:
    """``asrl.trust_region.PolicyBatch`` for a tanh or ReLU MLP policy on the CPU, in numpy
    (``of`` returns None for another network)."""

    def __init__(
        self, actor: Policy, layers: list[nn.Linear], tanh: bool, log_std: nn.Parameter | None,
        obs: torch.Tensor, actions: torch.Tensor,
    ) -> None:  # fmt: skip
        self.actor, self.layers, self.tanh, self.log_std_param = actor, layers, tanh, log_std
        self.params = list(actor.parameters())  # torch's order: the log std first, if any
        self.obs_t = obs
        self.lin = NumpyMLPFisher(layers, tanh, obs, 0.0, log_std)
        self.dtype = dt = self.lin.dtype
        self.batch = b = self.lin.batch
        with torch.no_grad():
            self.theta_old = np.concatenate([p.detach().numpy().ravel() for p in self.params])
        self.theta_old = self.theta_old.astype(dt, copy=False)
        self.shapes = [(lin.weight.shape, lin.bias.shape) for lin in layers]
        self.x = np.ascontiguousarray(self.lin.hs[0][:, :-1])  # the flat observations
        self.gaussian = log_std is not None
        self.searched = False
        if self.gaussian:
            assert log_std is not None
            self.a = actions.detach().numpy().reshape(b, -1).astype(dt, copy=False)
            self.log_std = log_std.detach().numpy().astype(dt).copy()
            self.mean_old = self.lin.out
            self.logp_old = self._gauss_log_prob(self.mean_old, self.log_std)
        else:
            self.a = actions.detach().numpy().astype(np.int64, copy=False)
            self.logp_all_old = log_softmax(self.lin.out)
            self.logp_old = self.logp_all_old[np.arange(b), self.a]

    @classmethod
    def of(cls, actor: Policy, obs: torch.Tensor, actions: torch.Tensor) -> NumpyPolicyBatch | None:
        """The batch for ``actor`` on ``obs`` and ``actions`` (CPU tensors); None unless the
        actor is a tanh or ReLU MLP (``closed_form.policy_mlp``) on the CPU."""
        parts = policy_mlp(actor)
        if parts is None or obs.device.type != "cpu":
            return None
        return cls(actor, *parts, obs, actions)

    # -- arrays -------------------------------------------------------------------------------
    def array(self, x: np.ndarray) -> FloatArray:
        return np.ascontiguousarray(x, dtype=self.dtype)

    def to_numpy(self, x: FloatArray) -> np.ndarray:
        return np.asarray(x, dtype=np.float64)

    def concat(self, xs: list[FloatArray]) -> FloatArray:
        return np.concatenate(xs)

    # -- pi_old -------------------------------------------------------------------------------
    def _gauss_log_prob(self, mean: FloatArray, log_std: FloatArray) -> FloatArray:
        z = (self.a - mean) * np.exp(-log_std)
        c = log_std.sum() + self.dtype.type(0.5 * mean.shape[1] * np.log(2 * np.pi))
        return -0.5 * (z * z).sum(1) - c  # type: ignore[no-any-return]

    def log_prob(self) -> np.ndarray:
        return self.logp_old.astype(np.float64)

    def logits(self) -> FloatArray | None:
        """A categorical policy's logits at theta_old on the batch (B, A), as its forward pass
        computed them; None for a Gaussian one."""
        return None if self.gaussian else self.lin.out

    def _entropy_mean(self, logp_all: FloatArray | None, log_std: FloatArray | None) -> FloatArray:
        """The mean entropy of a categorical's log-probabilities (B, A), or of a Gaussian's log
        std (the same for every state)."""
        if logp_all is None:
            assert log_std is not None
            return log_std.sum() + self.dtype.type(0.5 * log_std.size * LOG_2PI_E)
        return -(np.exp(logp_all) * logp_all).sum(1).mean()  # type: ignore[no-any-return]

    def entropy(self) -> float:
        if self.gaussian:
            return float(self._entropy_mean(None, self.log_std))
        return float(self._entropy_mean(self.logp_all_old, None))

    # -- gradients at theta_old -----------------------------------------------------------------
    def gradients(self, adv: FloatArray, rows: np.ndarray | None = None) -> FloatArray:
        """(K, P) for the K columns of ``adv`` (B, K); over ``rows``: the other rows' output
        gradients are zero and the mean is over the rows taken."""
        adv = np.asarray(adv, dtype=self.dtype)
        if rows is None:
            w = adv / self.dtype.type(self.batch)
        else:
            w = adv * (rows / self.dtype.type(rows.sum())).astype(self.dtype)[:, None]
        if not self.gaussian:
            p = self.lin.probs
            assert p is not None
            d = -p
            d[np.arange(self.batch), self.a] += 1.0  # onehot(a) - p
            return self.lin.vjp(w[:, :, None] * d[:, None, :])
        inv_std = np.exp(-self.log_std)
        z = (self.a - self.mean_old) * inv_std
        g_mean = self.lin.vjp(w[:, :, None] * (z * inv_std)[:, None, :])
        g_std = w.T @ (z * z - 1.0)
        return np.concatenate([g_std, g_mean], axis=1)

    def entropy_gradient(self) -> FloatArray:
        if self.gaussian:
            g = np.zeros((1, self.lin.num_params), self.dtype)
            g[0, : self.log_std.size] = 1.0
            return g
        p = self.lin.probs
        assert p is not None
        h = -(p * self.logp_all_old).sum(1, keepdims=True)
        u = -p * (self.logp_all_old + h) / self.dtype.type(self.batch)
        return self.lin.vjp(u[:, None, :])

    def fisher(self, damping: float, subsample: int) -> Callable[[FloatArray], FloatArray]:
        """The products at theta_old, on every ``subsample``-th state: asked for before
        ``search``, which may move the policy."""
        if self.searched:
            raise RuntimeError("the Fisher products are pi_old's: ask for them before the search")
        lin = self.lin if subsample == 1 else self.lin.every(subsample)
        return FisherProducts(lin, damping)

    # -- the line search ------------------------------------------------------------------------
    def _outputs(self, theta: FloatArray) -> FloatArray:
        """The network's outputs on the batch at the flat parameters ``theta``."""
        at = self.log_std.size if self.gaussian else 0
        h = self.x
        for i, (ws, bs) in enumerate(self.shapes):
            nw, nb = int(np.prod(ws)), int(np.prod(bs))
            w = theta[at : at + nw].reshape(ws)
            bias = theta[at + nw : at + nw + nb]
            at += nw + nb
            z = h @ w.T
            if i == len(self.shapes) - 1:
                z += bias
                h = z
            elif self.tanh:
                h = bias_tanh32(z, np.ascontiguousarray(bias))
            else:
                z += bias
                h = np.maximum(z, 0.0, out=z)
        return h

    def _gain_kl(self, theta: FloatArray, adv: FloatArray, ent_coef: float) -> tuple[float, float]:
        out = self._outputs(theta)
        if self.gaussian:
            log_std = theta[: self.log_std.size]
            logp = self._gauss_log_prob(out, log_std)
            var_ratio = np.exp(2.0 * (self.log_std - log_std))
            diff = (self.mean_old - out) * np.exp(-log_std)
            kl = (log_std - self.log_std + 0.5 * (var_ratio + diff * diff) - 0.5).sum(1).mean()
            ent = self._entropy_mean(None, log_std)
        else:
            logp_all = log_softmax(out)
            logp = logp_all[np.arange(self.batch), self.a]
            old = self.logp_all_old
            kl = (np.exp(old) * (old - logp_all)).sum(1).mean()
            ent = self._entropy_mean(logp_all, None)
        gain = (np.exp(logp - self.logp_old) * adv).mean()
        if ent_coef:
            gain = gain + self.dtype.type(ent_coef) * ent
        return float(gain), float(kl)

    def search(self, fullstep: FloatArray, adv: FloatArray,
               cfg: TrustRegionSettings) -> dict[str, float]:  # fmt: skip
        self.searched = True
        adv = np.asarray(adv, dtype=self.dtype)
        base = adv.mean()  # the surrogate at theta_old: every ratio is 1
        if cfg.ent_coef:
            base = base + self.dtype.type(cfg.ent_coef) * self.dtype.type(self.entropy())
        base_f = float(base)
        fullstep = np.asarray(fullstep, dtype=self.dtype)
        accepted: list[FloatArray] = []

        def evaluate(frac: float) -> tuple[float, float]:
            theta = self.theta_old + self.dtype.type(frac) * fullstep
            accepted[:] = [theta]
            gain, kl = self._gain_kl(theta, adv, cfg.ent_coef)
            return gain - base_f, kl

        ls = trust_region.backtracking_line_search(
            evaluate,
            cfg.max_kl,
            cfg.line_search_kl_factor,
            cfg.line_search_backtracks,
            cfg.line_search_shrink,
        )
        if ls.accepted:
            set_flat(self.params, torch.from_numpy(accepted[0]))
        return line_search_stats(ls)


class FisherProducts:
    """``V -> (F + damping I) V`` of one linearisation, in the policy's dtype, with ``solve``:
    ``trust_region.conjugate_gradient`` takes the compiled recursion from it where there is
    one."""

    def __init__(self, lin: NumpyMLPFisher, damping: float) -> None:
        self.lin, self.damping = lin, damping

    def __call__(self, v: FloatArray) -> FloatArray:
        return self.lin.product(np.ascontiguousarray(v, dtype=self.lin.dtype), self.damping)

    def solve(self, rhs: FloatArray, iters: int, residual_tol: float) -> FloatArray | None:
        """The conjugate gradient's solution in one compiled call, or None (no compiled
        products, or ``rhs`` not in the policy's dtype)."""
        return self.lin.solve(rhs, iters, residual_tol, self.damping)
