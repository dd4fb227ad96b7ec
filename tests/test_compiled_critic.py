"""The critic's fit in one compiled call (``asrl.kernels.compiled_critic``) against the numpy
loop it replaces, to the bit: the same products through the same BLAS routine, the same
elementwise passes, the same Adam scalars and shuffles. (``tests/test_numpy_mlp.py`` holds the
trainer, which runs the compiled fit by default, to torch's Adam loop within float32 rounding.)"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from asrl.jit import numba
from asrl.kernels import blas, compiled_critic
from asrl.kernels.numpy_mlp import NumpyCriticTrainer
from asrl.nets import Critic, NetSpec
from blas_marks import LIB, needs_blas


def numpy_links_bundled_openblas() -> bool:
    deps = np.show_config(mode="dicts")["Build Dependencies"]  # type: ignore[index]
    return bool(deps["blas"]["name"] == "scipy-openblas")


def test_numpys_bundled_openblas_is_found_where_numpy_links_it() -> None:
    assert (LIB is not None) == numpy_links_bundled_openblas()
    if LIB is not None:
        assert min(LIB.sgemm, LIB.sgemv, LIB.sdot) > 0


@numba.njit(cache=False)
def _call_matmul(g: int, v: int, d: int, ta: int, tb: int, a: np.ndarray, b: np.ndarray,
                 c: np.ndarray, m: int, n: int, k: int) -> None:  # fmt: skip
    compiled_critic.matmul(g, v, d, ta, tb, m, n, k, a.ctypes.data, a.shape[1], b.ctypes.data,
                            b.shape[1], c.ctypes.data)  # fmt: skip


@needs_blas
@pytest.mark.parametrize(("m", "n", "k"), [(128, 64, 64), (128, 1, 64), (1, 64, 128), (1, 1, 9),
                                           (7, 3, 1), (1, 5, 1)])  # fmt: skip
@pytest.mark.parametrize(("ta", "tb"), [(False, False), (True, False), (False, True)])
def test_matmul_is_numpys_to_the_bit(m: int, n: int, k: int, ta: bool, tb: bool) -> None:
    assert LIB is not None
    rng = np.random.default_rng(m * 100 + n * 10 + k)
    a = rng.normal(size=(k, m) if ta else (m, k)).astype(np.float32)
    b = rng.normal(size=(n, k) if tb else (k, n)).astype(np.float32)
    expect = np.empty((m, n), np.float32)
    np.matmul(a.T if ta else a, b.T if tb else b, out=expect)
    got = np.full((m, n), np.nan, np.float32)
    codes = (blas.TRANS if ta else blas.NO_TRANS, blas.TRANS if tb else blas.NO_TRANS)
    _call_matmul(LIB.sgemm, LIB.sgemv, LIB.sdot, *codes, a, b, got, m, n, k)
    np.testing.assert_array_equal(got, expect)


def make_critic(obs_dim: int, heads: int, hidden: tuple[int, ...], activation: str,
                dtype: torch.dtype = torch.float32) -> Critic:  # fmt: skip
    spec = NetSpec(obs_dim=obs_dim, num_actions=2, num_heads=heads, hidden=hidden,
                   activation=activation)  # fmt: skip
    return Critic(spec, torch.Generator().manual_seed(0)).to(dtype)


def fits(compiled: bool, obs: np.ndarray, ret: np.ndarray, hidden: tuple[int, ...],
         activation: str, epochs: int, batch: int, rounds: int = 3,
         dtype: torch.dtype = torch.float32) -> tuple[NumpyCriticTrainer, list[float]]:  # fmt: skip
    critic = make_critic(obs.shape[1], ret.shape[1], hidden, activation, dtype)
    trainer = NumpyCriticTrainer(critic, 1e-3, 1e-8, compiled=compiled)
    perms = np.random.default_rng(5)
    losses = [trainer.fit(obs, ret, epochs, batch, perms.permutation) for _ in range(rounds)]
    return trainer, losses


CASES = [  # obs_dim, heads, hidden, activation, rows, minibatch, epochs
    (2, 1, (64, 64), "tanh", 2048, 128, 3),  # MountainCar's zoo shapes
    (4, 1, (64, 64), "tanh", 1024, 512, 4),  # CartPole's
    (6, 3, (64, 64), "tanh", 512, 64, 2),  # a critic with a head per reward column
    (4, 3, (32,), "relu", 300, 64, 3),
    (3, 2, (16, 8, 4), "relu", 200, 200, 2),
    (1, 1, (8, 1), "tanh", 90, 1, 2),  # the 1-wide products: dot and matrix-vector
    (5, 1, (8,), "tanh", 33, 10, 2),  # rows not a multiple of the minibatch
]


@needs_blas
@pytest.mark.parametrize(
    ("obs_dim", "heads", "hidden", "activation", "n", "batch", "epochs"), CASES
)
def test_the_compiled_fit_is_the_numpy_loop_to_the_bit(
    obs_dim: int, heads: int, hidden: tuple[int, ...], activation: str, n: int, batch: int,
    epochs: int,
) -> None:  # fmt: skip
    rng = np.random.default_rng(n)
    obs = rng.normal(size=(n, obs_dim)).astype(np.float32)
    ret = (10 * rng.normal(size=(n, heads))).astype(np.float32)
    fast, fast_losses = fits(True, obs, ret, hidden, activation, epochs, batch)
    slow, slow_losses = fits(False, obs, ret, hidden, activation, epochs, batch)
    assert fast.blas is not None and slow.blas is None
    assert fast_losses == slow_losses
    assert fast.optim.t == slow.optim.t == 3 * epochs * ((n - min(batch, n)) // min(batch, n) + 1)
    for a, b in zip(fast.optim.params + fast.optim.m + fast.optim.v,
                    slow.optim.params + slow.optim.m + slow.optim.v, strict=True):  # fmt: skip
        np.testing.assert_array_equal(a, b)
    # the fit moved the weights, and pushed them into the torch module
    init = make_critic(obs_dim, heads, hidden, activation)
    for lin, w, lin0 in zip(fast.twin.layers, fast.twin.weights, compiled_critic_layers(init),
                            strict=True):  # fmt: skip
        np.testing.assert_array_equal(lin.weight.detach().numpy().T, w)
        assert not np.array_equal(lin0.weight.detach().numpy().T, w)


def compiled_critic_layers(critic: Critic) -> list[torch.nn.Linear]:
    return [m for m in critic.modules() if isinstance(m, torch.nn.Linear)]


def test_a_float64_critic_or_strided_inputs_take_the_numpy_loop() -> None:
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(64, 4))
    ret = rng.normal(size=(64, 1))
    trainer, _ = fits(True, obs, ret, (8,), "tanh", 2, 16, dtype=torch.float64)
    assert trainer.blas is None  # float64 weights: never compiled
    # float32 weights, but the returns a strided view: the numpy loop, the same result
    obs32 = obs.astype(np.float32)
    wide = np.repeat(ret.astype(np.float32), 2, axis=1)
    strided, strided_losses = fits(True, obs32, wide[:, :1], (8,), "tanh", 2, 16)
    plain, plain_losses = fits(False, obs32, np.ascontiguousarray(wide[:, :1]), (8,), "tanh", 2, 16)
    assert strided_losses == plain_losses
    np.testing.assert_array_equal(strided.optim.params[0], plain.optim.params[0])


@needs_blas
def test_shapes_that_do_not_fit_the_critic_are_refused_by_name() -> None:
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(64, 4)).astype(np.float32)
    trainer = NumpyCriticTrainer(make_critic(4, 3, (8,), "tanh"), 1e-3)
    perm = np.random.default_rng(0).permutation
    with pytest.raises(ValueError, match=r"gives 3 values a state; got .* returns \(64, 1\)"):
        trainer.fit(obs, np.zeros((64, 1), np.float32), 1, 16, perm)
    with pytest.raises(ValueError, match=r"takes observations of 4 .* observations \(64, 5\)"):
        trainer.fit(np.zeros((64, 5), np.float32), np.zeros((64, 3), np.float32), 1, 16, perm)
    before = trainer.optim.params[0].copy()
    # no epochs: nothing trained, as the numpy loop
    assert trainer.fit(obs, np.zeros((64, 3), np.float32), 0, 16, perm) == 0.0
    np.testing.assert_array_equal(trainer.optim.params[0], before)
