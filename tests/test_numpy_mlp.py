"""asrl.kernels.numpy_mlp and the choice of kernels (Kernels.select): numpy forward/backward against
torch autograd, NumpyAdam against torch.optim.Adam, NumpyRMSprop against torch.optim.RMSprop,
clip_global_norm against clip_grad_norm_, NumpyCriticTrainer against a torch minibatch loop,
NumpyJointOptimizer against a torch optimiser over two networks."""

from __future__ import annotations

import copy
import dataclasses
import io

import numpy as np
import pytest
import torch
from torch import nn

from asrl.kernels import Kernels
from asrl.kernels.numpy_mlp import MLPMirror, NumpyCriticTrainer, mlp_backward, mlp_forward
from asrl.kernels.numpy_optim import (
    NumpyAdam,
    NumpyJointOptimizer,
    NumpyRMSprop,
    clip_global_norm,
)
from asrl.kernels.numpy_steps import NumpyPPOStep
from asrl.nets import Critic, NetSpec, mlp_layers, plain_mlp

F64 = torch.float64
CPU = torch.device("cpu")


def random_tanh_mlp(sizes: list[int], seed: int, dtype=F64, relu: bool = False) -> nn.Sequential:
    g = torch.Generator().manual_seed(seed)
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU() if relu else nn.Tanh())
    net = nn.Sequential(*layers).to(dtype)
    with torch.no_grad():
        for prm in net.parameters():
            prm.copy_(torch.randn(prm.shape, generator=g, dtype=dtype) / np.sqrt(prm.shape[-1]))
    return net


def numpy_weights(net: nn.Module) -> tuple[list[np.ndarray], list[np.ndarray]]:
    lins = [m for m in net if isinstance(m, nn.Linear)]
    return (
        [m.weight.detach().numpy().T.copy() for m in lins],
        [m.bias.detach().numpy().copy() for m in lins],
    )


# --------------------------------------------------------------------------- forward / backward
@pytest.mark.parametrize("relu", [False, True])
@pytest.mark.parametrize(
    "sizes", [[3, 1], [2, 4], [3, 5, 1], [4, 8, 6, 3], [6, 16, 16, 2], [1, 3, 3, 3, 5]]
)
def test_mlp_backward_equals_autograd_mse(sizes: list[int], relu: bool) -> None:
    net = random_tanh_mlp(sizes, seed=len(sizes) * 10 + sizes[-1], relu=relu)
    rng = np.random.default_rng(sum(sizes))
    x = rng.normal(size=(13, sizes[0]))
    y = rng.normal(size=(13, sizes[-1]))
    ws, bs = numpy_weights(net)

    out, hs = mlp_forward(ws, bs, x, relu)
    xt = torch.from_numpy(x)
    ref_out = net(xt)
    np.testing.assert_allclose(out, ref_out.detach().numpy(), rtol=1e-13, atol=1e-13)
    assert len(hs) == len(sizes) - 2

    loss = torch.mean((ref_out - torch.from_numpy(y)) ** 2)  # over all rows and output heads
    loss.backward()
    err = out - y
    gw, gb = mlp_backward(ws, hs, x, err * (2.0 / err.size), relu)
    lins = [m for m in net if isinstance(m, nn.Linear)]
    assert len(gw) == len(gb) == len(lins)
    if relu and len(hs):  # some units off and some on: the derivative's both sides are seen
        assert 0 < np.mean(np.concatenate([h.ravel() for h in hs]) > 0) < 1
    for lin, dw, db in zip(lins, gw, gb, strict=True):
        assert dw.shape == tuple(lin.weight.shape[::-1]) and db.shape == tuple(lin.bias.shape)
        np.testing.assert_allclose(dw, lin.weight.grad.numpy().T, rtol=1e-11, atol=1e-13)
        np.testing.assert_allclose(db, lin.bias.grad.numpy(), rtol=1e-11, atol=1e-13)


def test_mlp_backward_arbitrary_output_gradient() -> None:
    # a non-MSE loss: L = sum(c * out) for a fixed c, so dL/dout = c
    net = random_tanh_mlp([3, 7, 4], seed=0)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(9, 3))
    c = rng.normal(size=(9, 4))
    ws, bs = numpy_weights(net)
    _, hs = mlp_forward(ws, bs, x)
    gw, gb = mlp_backward(ws, hs, x, c)
    (net(torch.from_numpy(x)) * torch.from_numpy(c)).sum().backward()
    lins = [m for m in net if isinstance(m, nn.Linear)]
    for lin, dw, db in zip(lins, gw, gb, strict=True):
        np.testing.assert_allclose(dw, lin.weight.grad.numpy().T, rtol=1e-11, atol=1e-13)
        np.testing.assert_allclose(db, lin.bias.grad.numpy(), rtol=1e-11, atol=1e-13)


def test_one_decision_chooses_the_kernels() -> None:
    """``Kernels.select``: from the config's switch, the device and the networks' spec."""
    tanh = NetSpec(3, 2, 1, hidden=(8, 8))
    k = Kernels.select(True, CPU, tanh)
    assert (k.numpy, k.closed_form, k.gauss_newton, k.name) == (True, True, False, "numpy")
    # off by the config switch: torch autograd throughout, the reference
    off = Kernels.select(False, CPU, tanh)
    assert (off.numpy, off.closed_form, off.gauss_newton, off.name) == (False, False, False,
                                                                        "torch")  # fmt: skip
    # off the CPU: the closed-form products (torch) still apply, the numpy kernels do not
    assert Kernels.select(True, torch.device("cuda"), tanh).name == "closed-form"
    # ReLU: the numpy kernels apply as for tanh
    assert Kernels.select(True, CPU, NetSpec(3, 2, 1, activation="relu")).name == "numpy"
    # no hidden layer: one Linear layer, numpy whatever the activation
    assert Kernels.select(True, CPU, NetSpec(3, 2, 1, hidden=(), activation="relu")).numpy
    # a CNN: Gauss-Newton products for a categorical policy, the reference for a Gaussian one
    cnn = NetSpec(36 * 36, 3, 1, trunk="cnn", obs_shape=(1, 36, 36))
    assert Kernels.select(True, CPU, cnn).name == "gauss-newton"
    assert Kernels.select(True, CPU, dataclasses.replace(cnn, actions="gaussian")).name == "torch"
    # a step's numpy version is chosen only where it takes the action kind
    assert k.choose(nn.Linear, NumpyPPOStep) is NumpyPPOStep
    gaussian = Kernels.select(True, CPU, dataclasses.replace(tanh, actions="gaussian"))
    assert gaussian.numpy and gaussian.choose(nn.Linear, NumpyPPOStep) is NumpyPPOStep
    assert not NumpyPPOStep.applies(dataclasses.replace(tanh, actions="beta"))
    assert off.choose(nn.Linear, NumpyCriticTrainer) is nn.Linear


def test_plain_mlp_recognises_the_networks_the_kernels_take() -> None:
    net = random_tanh_mlp([3, 4, 2], seed=0)
    assert plain_mlp(net) == ((net[0], net[2]), "tanh")
    assert mlp_layers(net) == [net[0], net[2]]
    relu = nn.Sequential(nn.Linear(2, 2), nn.ReLU(), nn.Linear(2, 1))
    assert plain_mlp(relu) == ((relu[0], relu[2]), "relu")
    # not a plain MLP: a bare layer, an activation alone, mixed activations, a CNN, a trailing
    # activation
    for other in (nn.Linear(2, 2), nn.Sequential(nn.Tanh()),
                  nn.Sequential(nn.Linear(2, 2), nn.Tanh(), nn.Linear(2, 2), nn.ReLU(),
                                nn.Linear(2, 1)),
                  nn.Sequential(nn.Conv2d(1, 2, 3), nn.ReLU(), nn.Linear(2, 2)),
                  nn.Sequential(nn.Linear(2, 2), nn.Tanh(), nn.Linear(2, 2),
                                nn.Tanh())):  # fmt: skip
        assert plain_mlp(other) is None
        with pytest.raises(ValueError, match="is not a plain MLP"):
            mlp_layers(other)
    # the networks asrl builds: through their ``net``
    critic = Critic(NetSpec(3, 2, 2, hidden=(8, 8)), torch.Generator().manual_seed(0))
    assert mlp_layers(critic) == [critic.net[0], critic.net[2], critic.net[4]]


# --------------------------------------------------------------------------- Adam
@pytest.mark.parametrize(
    ("lr", "betas", "eps"), [(1e-2, (0.9, 0.999), 1e-8), (3e-3, (0.5, 0.9), 1e-4)]
)
def test_numpy_adam_equals_torch_adam(lr: float, betas: tuple[float, float], eps: float) -> None:
    rng = np.random.default_rng(0)
    shapes = [(4, 3), (3,), (3, 2), (2,)]
    init = [rng.normal(size=s) for s in shapes]
    arrays = [a.copy() for a in init]
    tparams = [torch.tensor(a, dtype=F64, requires_grad=True) for a in init]
    opt = NumpyAdam(arrays, lr, betas=betas, eps=eps)
    topt = torch.optim.Adam(tparams, lr=lr, betas=betas, eps=eps)
    for step in range(12):
        # gradients of very different scales, including exact zeros
        grads = [rng.normal(size=s) * 10.0 ** rng.integers(-4, 3) for s in shapes]
        grads[1][0] = 0.0
        for tp, g in zip(tparams, grads, strict=True):
            tp.grad = torch.from_numpy(g.copy())
        topt.step()
        opt.step(grads)
        assert opt.t == step + 1
        for a, tp in zip(arrays, tparams, strict=True):
            np.testing.assert_allclose(a, tp.detach().numpy(), rtol=1e-12, atol=1e-12)
    # the optimiser updated the caller's arrays in place
    assert not np.allclose(arrays[0], init[0])
    # moments equal torch's exp_avg / exp_avg_sq
    for m, v, tp in zip(opt.m, opt.v, tparams, strict=True):
        st = topt.state[tp]
        np.testing.assert_allclose(m, st["exp_avg"].numpy(), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(v, st["exp_avg_sq"].numpy(), rtol=1e-12, atol=1e-15)


def test_numpy_adam_first_step_closed_form() -> None:
    # step 1: m = (1-b1) g, v = (1-b2) g^2, update = lr * g / (|g| + eps * ...) ~ lr * sign(g)
    p = np.array([1.0, -2.0, 0.0])
    g = np.array([3.0, -0.5, 0.0])
    opt = NumpyAdam([p], lr=0.1, eps=1e-8)
    opt.step([g])
    # torch rule: p -= lr/c1 * m / (sqrt(v)/c2 + eps) with c1 = 0.1, c2 = sqrt(0.001)
    expected = np.array([1.0, -2.0, 0.0]) - 0.1 * g / (np.abs(g) + 1e-8)
    np.testing.assert_allclose(p, expected, rtol=1e-14, atol=1e-15)


def test_numpy_adam_state_dict_round_trip() -> None:
    rng = np.random.default_rng(5)
    a = [rng.normal(size=(3, 2)), rng.normal(size=2)]
    b = [x.copy() for x in a]
    opt_a = NumpyAdam(a, 1e-2)
    for _ in range(3):
        opt_a.step([rng.normal(size=x.shape) for x in a])
    sd = opt_a.state_dict()
    buf = io.BytesIO()
    torch.save(sd, buf)
    buf.seek(0)
    sd_loaded = torch.load(buf)
    for x, y in zip(b, a, strict=True):
        x[...] = y
    opt_b = NumpyAdam(b, 1e-2)
    opt_b.load_state_dict(sd_loaded)
    assert opt_b.t == 3
    # the saved state is a copy: stepping opt_a afterwards does not change it
    future = [rng.normal(size=x.shape) for x in a]
    opt_a.step(future)
    assert torch.equal(sd["m"][0], sd_loaded["m"][0])
    opt_b.step(future)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


# --------------------------------------------------------------------------- critic trainer
class FixedPerms:
    """permutation(n): a fixed sequence of permutations, replayable."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.used: list[np.ndarray] = []

    def __call__(self, n: int) -> np.ndarray:
        p = self.rng.permutation(n)
        self.used.append(p)
        return p


def make_critic(seed: int, obs_dim: int = 4, heads: int = 3, activation: str = "tanh") -> Critic:
    spec = NetSpec(obs_dim=obs_dim, num_actions=2, num_heads=heads, hidden=(16, 8),
                   activation=activation)  # fmt: skip
    return Critic(spec, torch.Generator().manual_seed(seed))


def torch_reference_fit(critic: Critic, obs, ret, epochs, batch, perms, lr) -> list[float]:
    opt = torch.optim.Adam(critic.parameters(), lr=lr)
    n = obs.shape[0]
    mb = min(batch, n)
    losses = []
    it = iter(perms)
    for _ in range(epochs):
        perm = next(it)
        for start in range(0, n - mb + 1, mb):
            idx = torch.from_numpy(perm[start : start + mb])
            x, y = torch.from_numpy(obs)[idx], torch.from_numpy(ret)[idx]
            loss = nn.functional.mse_loss(critic(x), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
    return losses


def full_loss(critic: nn.Module, obs: np.ndarray, ret: np.ndarray) -> float:
    with torch.no_grad():
        return float(nn.functional.mse_loss(critic(torch.from_numpy(obs)), torch.from_numpy(ret)))


def assert_same_weights(a: nn.Module, b: nn.Module, atol: float) -> None:
    for (na, pa), (nb, pb) in zip(a.named_parameters(), b.named_parameters(), strict=True):
        assert na == nb
        np.testing.assert_allclose(pa.detach().numpy(), pb.detach().numpy(), rtol=0, atol=atol)


@pytest.mark.parametrize(("n", "batch", "epochs", "activation"),
                         [(50, 16, 3, "tanh"), (64, 64, 2, "tanh"), (10, 32, 4, "tanh"),
                          (50, 16, 3, "relu")])  # fmt: skip
def test_critic_trainer_fit_equals_torch_adam_loop(n: int, batch: int, epochs: int,
                                                   activation: str) -> None:  # fmt: skip
    rng = np.random.default_rng(n)
    obs = rng.normal(size=(n, 4)).astype(np.float32)
    ret = rng.normal(size=(n, 3)).astype(np.float32)
    critic = make_critic(0, activation=activation)
    loss0 = full_loss(critic, obs, ret)
    ref = copy.deepcopy(critic)
    before = [p.detach().clone() for p in critic.parameters()]
    layers = mlp_layers(critic)
    trainer = NumpyCriticTrainer(critic, lr=1e-3)
    perms = FixedPerms(1)
    loss = trainer.fit(obs, ret, epochs=epochs, batch=batch, permutation=perms)
    assert len(perms.used) == epochs
    ref_losses = torch_reference_fit(ref, obs, ret, epochs, batch, perms.used, 1e-3)
    mb = min(batch, n)
    assert len(ref_losses) == epochs * (n // mb)
    assert loss == pytest.approx(float(np.mean(ref_losses)), rel=1e-5, abs=1e-6)
    # fit pushed the numpy weights into the torch module, which now equals the torch loop
    assert any(not torch.equal(b, p) for b, p in zip(before, critic.parameters(), strict=True))
    assert_same_weights(critic, ref, atol=1e-5)
    for w, b, lin in zip(trainer.weights, trainer.biases, layers, strict=True):
        np.testing.assert_array_equal(w, lin.weight.detach().numpy().T)
        np.testing.assert_array_equal(b, lin.bias.detach().numpy())
    # it also trains: the loss on the data went down
    assert full_loss(critic, obs, ret) < loss0


def test_critic_trainer_state_dict_round_trip_resumes_identically() -> None:
    rng = np.random.default_rng(3)
    obs = rng.normal(size=(40, 4)).astype(np.float32)
    ret = rng.normal(size=(40, 3)).astype(np.float32)
    lr = 3e-3

    # run A: 2 epochs, checkpoint, 2 more epochs
    critic_a = make_critic(0)
    trainer_a = NumpyCriticTrainer(critic_a, lr)
    trainer_a.fit(obs, ret, epochs=2, batch=8, permutation=FixedPerms(10))
    buf = io.BytesIO()
    torch.save({"critic": critic_a.state_dict(), "vf_optim": trainer_a.state_dict()}, buf)
    perms_after = FixedPerms(11)
    loss_a = trainer_a.fit(obs, ret, epochs=2, batch=8, permutation=perms_after)

    # run B: a differently initialised critic whose trainer was built before the load
    critic_b = make_critic(99)
    trainer_b = NumpyCriticTrainer(critic_b, lr)
    buf.seek(0)
    ckpt = torch.load(buf)
    critic_b.load_state_dict(ckpt["critic"])
    trainer_b.load_state_dict(ckpt["vf_optim"])  # pulls the loaded torch weights in
    assert trainer_b.optim.t == 2 * (40 // 8)
    loss_b = trainer_b.fit(obs, ret, epochs=2, batch=8, permutation=FixedPerms(11))

    assert loss_a == loss_b
    for pa, pb in zip(critic_a.parameters(), critic_b.parameters(), strict=True):
        assert torch.equal(pa, pb)
    for ma, mb in zip(trainer_a.optim.m + trainer_a.optim.v, trainer_b.optim.m + trainer_b.optim.v,
                      strict=True):  # fmt: skip
        np.testing.assert_array_equal(ma, mb)

    # without the Adam state the continuation differs (the state matters)
    critic_c = make_critic(99)
    critic_c.load_state_dict(ckpt["critic"])
    trainer_c = NumpyCriticTrainer(critic_c, lr)
    trainer_c.fit(obs, ret, epochs=2, batch=8, permutation=FixedPerms(11))
    assert any(
        not torch.equal(pa, pc)
        for pa, pc in zip(critic_a.parameters(), critic_c.parameters(), strict=True)
    )


def test_critic_trainer_pull_and_push() -> None:
    critic = make_critic(0)
    trainer = NumpyCriticTrainer(critic, 1e-3)
    first = critic.net[0].weight
    # the numpy copy is a copy, not a view of the torch storage
    with torch.no_grad():
        first.add_(1.0)
    assert not np.array_equal(trainer.weights[0], first.detach().numpy().T)
    trainer.pull()
    np.testing.assert_array_equal(trainer.weights[0], first.detach().numpy().T)
    # push: set the head to W = 0.5, b = -1, so every head outputs 0.5 * sum(h) - 1
    trainer.weights[-1][...] = 0.5
    trainer.biases[-1][...] = -1.0
    trainer.push()
    x = torch.randn(5, 4, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        h = torch.tanh(critic.net[2](torch.tanh(critic.net[0](x))))
        val = critic(x)
    expected = (0.5 * h.sum(1, keepdim=True) - 1.0).expand(5, 3)
    torch.testing.assert_close(val, expected, rtol=1e-6, atol=1e-6)
    # the numpy arrays are still views of the optimiser's one parameter vector (in place)
    assert np.shares_memory(trainer.optim.params[0], trainer.weights[-1])
    assert np.shares_memory(trainer.optim.params[0], trainer.biases[0])


def test_adam_state_saved_per_layer_loads_into_one_vector() -> None:
    rng = np.random.default_rng(0)
    shapes = [(4, 3), (3,), (3, 1), (1,)]
    per_layer = NumpyAdam([rng.normal(size=s) for s in shapes], 1e-3)
    per_layer.step([rng.normal(size=s) for s in shapes])
    flat = NumpyAdam([np.zeros(sum(int(np.prod(s)) for s in shapes))], 1e-3)
    flat.load_state_dict(per_layer.state_dict())
    np.testing.assert_array_equal(flat.m[0], np.concatenate([m.ravel() for m in per_layer.m]))
    assert flat.t == 1
    with pytest.raises(ValueError, match="does not fit"):
        NumpyAdam([np.zeros(3)], 1e-3).load_state_dict(per_layer.state_dict())


# --------------------------------------------------------------------------- RMSprop, clipping
def test_numpy_rmsprop_equals_torch_rmsprop_with_changing_lr() -> None:
    rng = np.random.default_rng(1)
    shapes = [(5, 3), (3,)]
    init = [rng.normal(size=s) for s in shapes]
    arrays = [a.copy() for a in init]
    tparams = [torch.tensor(a, dtype=F64, requires_grad=True) for a in init]
    opt = NumpyRMSprop(arrays, lr=7e-4, alpha=0.99, eps=1e-5)
    topt = torch.optim.RMSprop(tparams, lr=7e-4, alpha=0.99, eps=1e-5)
    for step in range(10):
        lr = 7e-4 * (1 - step / 10)  # a linear schedule, set before each step
        opt.lr = lr
        for group in topt.param_groups:
            group["lr"] = lr
        grads = [rng.normal(size=s) * 10.0 ** rng.integers(-3, 2) for s in shapes]
        for tp, g in zip(tparams, grads, strict=True):
            tp.grad = torch.from_numpy(g.copy())
        topt.step()
        opt.step(grads)
        for a, tp in zip(arrays, tparams, strict=True):
            np.testing.assert_allclose(a, tp.detach().numpy(), rtol=1e-12, atol=1e-14)
    for s_, tp in zip(opt.s, tparams, strict=True):
        np.testing.assert_allclose(s_, topt.state[tp]["square_avg"].numpy(), rtol=1e-12)
    sd = opt.state_dict()
    other = NumpyRMSprop([a.copy() for a in arrays], lr=1.0)
    other.load_state_dict(sd)
    assert other.t == 10 and all(np.array_equal(x, y) for x, y in zip(other.s, opt.s, strict=True))


@pytest.mark.parametrize("scale", [1e-3, 1.0, 100.0])
def test_clip_global_norm_equals_torch(scale: float) -> None:
    rng = np.random.default_rng(2)
    grads = [rng.normal(size=(4, 3)) * scale, rng.normal(size=3) * scale]
    tparams = [torch.zeros(g.shape, dtype=F64, requires_grad=True) for g in grads]
    for tp, g in zip(tparams, grads, strict=True):
        tp.grad = torch.from_numpy(g.copy())
    ref_norm = float(torch.nn.utils.clip_grad_norm_(tparams, 0.5))
    norm = clip_global_norm(grads, 0.5)
    assert norm == pytest.approx(ref_norm, rel=1e-12)
    for g, tp in zip(grads, tparams, strict=True):
        np.testing.assert_allclose(g, tp.grad.numpy(), rtol=1e-12)
    if scale == 1e-3:  # below the bound: untouched (torch's coefficient is clamped to 1)
        assert norm < 0.5


def test_joint_optimizer_equals_torch_over_two_networks() -> None:
    nets = [random_tanh_mlp([3, 6, 2], seed=7), random_tanh_mlp([3, 5, 1], seed=8)]
    ref = copy.deepcopy(nets)
    twins = [MLPMirror(mlp_layers(n)) for n in nets]
    opt = NumpyJointOptimizer(twins, lambda ps: NumpyAdam(ps, 1e-2, eps=1e-5))
    # the twins' weights are now views of one flat vector, with the values kept
    assert all(np.shares_memory(w, opt.flat) for tw in twins for w in tw.weights)
    np.testing.assert_array_equal(twins[0].weights[0], ref[0][0].weight.detach().numpy().T)
    tparams = [p for n in ref for p in n.parameters()]
    topt = torch.optim.Adam(tparams, lr=1e-2, eps=1e-5)
    rng = np.random.default_rng(9)
    for _ in range(5):
        x = rng.normal(size=(11, 3))
        c = [rng.normal(size=(11, 2)), rng.normal(size=(11, 1))]
        for tw, ci, views in zip(twins, c, opt.grads, strict=True):
            _, hs = tw.forward(x)
            tw.backward_into(hs, x, ci, views)
        norm = opt.step(max_norm=0.5)
        topt.zero_grad()
        sum((n(torch.from_numpy(x)) * torch.from_numpy(ci)).sum()
            for n, ci in zip(ref, c, strict=True)).backward()  # fmt: skip
        ref_norm = float(torch.nn.utils.clip_grad_norm_(tparams, 0.5))
        topt.step()
        assert norm == pytest.approx(ref_norm, rel=1e-10)
    opt.push()
    for n, r in zip(nets, ref, strict=True):
        for a, b in zip(n.parameters(), r.parameters(), strict=True):
            np.testing.assert_allclose(a.detach().numpy(), b.detach().numpy(), atol=1e-12)


def test_the_config_switch_turns_every_accelerated_path_off() -> None:
    from asrl.algos import METHODS

    for method in ("trpo", "asr-selection", "ppo", "a2c", "acer"):
        spec = METHODS[method]
        on = spec.cls("CartPole", spec.config("paper", {}), seed=0)
        off = spec.cls("CartPole", spec.config("paper", {"fast": False}), seed=0)
        (optim_on,) = on._optimizers().values()
        (optim_off,) = off._optimizers().values()
        assert type(optim_on).__module__.startswith("asrl.kernels.numpy"), method
        assert optim_on.state_format == "numpy" and on.optim_format() == "numpy", method
        assert not type(optim_off).__module__.startswith("asrl.kernels"), method
        assert optim_off.state_format == "torch" and off.optim_format() == "torch", method
        assert on.kernels.name == "numpy" and off.kernels.name == "torch", method
