"""ASR's column scalings: closed forms, and on constructed batches a pure-noise column must not
get a weight comparable to an informative one; the diagnostics on cases with known answers."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from asrl.advantage_scaling import batch_halves, scale_columns, snr_weights
from asrl.algos.asr import ASR, ASRConfig, asr_step, half_gradients, min_fisher_cosine
from asrl.kernels import Kernels
from asrl.nets import Actor, NetSpec


def test_scalings_in_closed_form() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(100, 3)) * [0.01, 2.0, 5.0] + [1.0, -3.0, 0.0]
    c = a - a.mean(0)
    np.testing.assert_allclose(scale_columns(a, "column"), c / (c.std(0) + 1e-8))
    np.testing.assert_allclose(scale_columns(a, "snr"), c / (c.std(0) + 1e-8))
    np.testing.assert_allclose(scale_columns(a, "joint"), c / (np.sqrt((c**2).mean()) + 1e-8))
    floored = scale_columns(a, "floor", 0.1)
    std = c.std(0)
    np.testing.assert_allclose(floored[:, 0], c[:, 0] / (0.1 * std[2] + 1e-8))  # not amplified
    np.testing.assert_allclose(floored[:, 1:], c[:, 1:] / (std[1:] + 1e-8))  # as `column`
    assert floored[:, 0].std() == pytest.approx(std[0] / (0.1 * std[2]), rel=1e-6)
    with pytest.raises(ValueError, match="unknown advantage_norm 'x'"):
        scale_columns(a, "x")


def test_snr_weights_and_halves() -> None:
    g = np.array([[1.0, 2.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    h = np.array([[2.0, 4.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])
    np.testing.assert_allclose(snr_weights(g, h), [1.0, 0.0, 0.0])  # agree, orthogonal, opposed
    np.testing.assert_allclose(snr_weights(np.zeros((2, 3)), np.zeros((2, 3))), [1.0, 1.0])
    m = batch_halves(3, 4)  # index t * 4 + n: envs 0 and 1
    assert m.tolist() == [True, True, False, False] * 3
    assert batch_halves(4, 1).tolist() == [True, True, False, False]


def test_min_fisher_cosine_of_known_directions() -> None:
    z = np.array([[1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 2.0]])
    f = np.diag([1.0, 1.0, 4.0])
    b = z @ f @ z.T
    assert min_fisher_cosine(b) == pytest.approx(0.0)  # z_3 is F-orthogonal to both
    assert min_fisher_cosine(b[:2, :2]) == pytest.approx(1 / np.sqrt(2))
    assert np.isnan(min_fisher_cosine(b[:1, :1]))


def _weights(mode: str, noise_std: float, seed: int, t: int, n: int = 8) -> np.ndarray:
    """ASR-shrinking's weights (noise, informative) on a constructed batch: column 1 rewards the
    action that matches the sign of obs[0] (plus noise), column 0 is independent noise."""
    spec = NetSpec(obs_dim=4, num_actions=2, num_heads=1)
    kernels = Kernels.select(True, torch.device("cpu"), spec)
    rng = np.random.default_rng(seed)
    b = t * n
    obs = rng.normal(size=(b, 4)).astype(np.float32)
    actor = Actor(spec, torch.Generator().manual_seed(seed))
    with torch.no_grad():
        p1 = torch.softmax(actor(torch.as_tensor(obs)), -1)[:, 1].numpy()
    act = (rng.random(b) < p1).astype(np.int64)
    informative = 5.0 * np.where(act == (obs[:, 0] > 0), 1.0, -1.0) + rng.normal(0, 5.0, b)
    raw = np.stack([rng.normal(0, noise_std, b), informative], 1)
    batch = kernels.policy_batch(actor, torch.as_tensor(obs), torch.as_tensor(act))
    adv = scale_columns(raw, mode, 0.1)
    if mode == "snr":
        adv = adv * snr_weights(*half_gradients(batch, adv, batch_halves(t, n)))
    cfg = ASRConfig(strategy="shrinking", max_kl=0.01)
    _, w = asr_step(batch, adv, cfg, ("noise", "signal"))
    assert w is not None
    return w


def test_a_tiny_noise_column_is_not_amplified_by_floor_or_snr() -> None:
    """MountainCar's original column late in training: raw std 1% of the informative one."""
    ratio = {m: [(w := _weights(m, 0.05, s, t=16))[0] / w[1] for s in range(6)]
             for m in ("column", "floor", "snr")}  # fmt: skip
    assert max(ratio["column"]) > 0.2, ratio  # the problem: noise blown up to full strength
    assert max(ratio["floor"]) < 0.05, ratio
    assert np.median(ratio["snr"]) < 0.05 and np.mean(ratio["snr"]) < np.mean(ratio["column"])


def test_a_loud_noise_column_is_damped_by_snr() -> None:
    """Noise as large as the signal: only the gradient's consistency tells them apart."""
    ratio = {m: [(w := _weights(m, 7.0, s, t=32))[0] / w[1] for s in range(6)]
             for m in ("column", "snr")}  # fmt: skip
    assert np.mean(ratio["snr"]) < 0.5 * np.mean(ratio["column"]), ratio


@pytest.mark.parametrize("mode", ["floor", "snr"])
def test_asr_logs_the_diagnostics(mode) -> None:  # noqa: ANN001
    cfg = ASRConfig(strategy="selection", advantage_norm=mode, batch_size=512, num_envs=8)
    model = ASR("MountainCar", cfg, seed=0).learn(1024)
    row = model.logger.update_rows[-1]
    names = model.env.reward_names
    assert all(row[f"adv_std/{n}"] > 0 for n in names)
    assert -1.0 <= row["asr/min_fisher_cosine"] <= 1.0 + 1e-6
    if mode == "snr":
        assert all(0.0 <= row[f"snr/{n}"] <= 1.0 for n in names)
    with pytest.raises(ValueError, match="advantage_floor must be in"):
        ASRConfig(advantage_floor=0.0)
