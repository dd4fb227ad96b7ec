"""asrl.rollout.gae and next_state_values against hand-worked numbers and closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from asrl.rollout import gae, next_state_values

GAMMA = 0.5
LAM = 0.5

# --------------------------------------------------------------------------- hand-worked case
# T=3 steps, N=2 envs, gamma = lam = 0.5 (so gamma*lam = 0.25). Arrays are indexed [t, n].
#
# env 0 terminates at t=1; a new episode starts at t=2.
#   r = [1, 2, 3], V = [2, 4, 1], next_values = [4 (=V[1]), 100 (garbage: terminated), 2 (=V(last))]
#   delta_0 = 1 + 0.5*4 - 2 = 1
#   delta_1 = 2 + 0.5*0 - 4 = -2          (termination bootstraps with 0, the 100 is ignored)
#   delta_2 = 3 + 0.5*2 - 1 = 3
#   A_2 = 3
#   A_1 = -2 + 0.25*0*A_2 = -2            (no carry across the boundary)
#   A_0 = 1 + 0.25*(-2) = 0.5
#   returns = A + V = [2.5, 2, 4]
#
# env 1 is truncated at t=1 with V(final obs) = 6; a new episode starts at t=2.
#   r = [4, 0, 2], V = [4, 2, 8], next_values = [2 (=V[1]), 6 (=V(final obs)), 4 (=V(last))]
#   delta_0 = 4 + 0.5*2 - 4 = 1
#   delta_1 = 0 + 0.5*6 - 2 = 1           (truncation bootstraps with V(final obs) = 6)
#   delta_2 = 2 + 0.5*4 - 8 = -4
#   A_2 = -4
#   A_1 = 1 + 0.25*0*A_2 = 1              (no carry across the boundary)
#   A_0 = 1 + 0.25*1 = 1.25
#   returns = [5.25, 3, 4]
R = np.array([[1.0, 4.0], [2.0, 0.0], [3.0, 2.0]])
V = np.array([[2.0, 4.0], [4.0, 2.0], [1.0, 8.0]])
NV = np.array([[4.0, 2.0], [100.0, 6.0], [2.0, 4.0]])
TERM = np.array([[False, False], [True, False], [False, False]])
TRUNC = np.array([[False, False], [False, True], [False, False]])
ADV = np.array([[0.5, 1.25], [-2.0, 1.0], [3.0, -4.0]])
RET = np.array([[2.5, 5.25], [2.0, 3.0], [4.0, 4.0]])


def test_gae_hand_worked() -> None:
    adv, ret = gae(R, V, NV, TERM, TRUNC, GAMMA, LAM)
    np.testing.assert_allclose(adv, ADV, rtol=0, atol=1e-15)
    np.testing.assert_allclose(ret, RET, rtol=0, atol=1e-15)
    assert adv.dtype == np.float64 and ret.dtype == np.float64


def test_gae_hand_worked_float32_inputs_give_float64() -> None:
    adv, ret = gae(
        R.astype(np.float32), V.astype(np.float32), NV.astype(np.float32), TERM, TRUNC, GAMMA, LAM
    )
    assert adv.dtype == np.float64 and ret.dtype == np.float64
    np.testing.assert_allclose(adv, ADV, atol=1e-6)


def test_gae_truncation_bootstraps_with_next_values_termination_with_zero() -> None:
    base, _ = gae(R, V, NV, TERM, TRUNC, GAMMA, LAM)
    # Changing V(final obs) at the truncation by +8 moves delta_1 by gamma*8 = 4 and A_0 by
    # gamma*lam*4 = 1 (for env 1 only).
    nv = NV.copy()
    nv[1, 1] += 8.0
    adv, _ = gae(R, V, nv, TERM, TRUNC, GAMMA, LAM)
    expected = base.copy()
    expected[1, 1] += 4.0
    expected[0, 1] += 1.0
    np.testing.assert_allclose(adv, expected, atol=1e-15)
    # The (finite) next value at a termination is ignored, whatever it is.
    for garbage in (-1e9, 0.0, 1e9):
        nv = NV.copy()
        nv[1, 0] = garbage
        adv, _ = gae(R, V, nv, TERM, TRUNC, GAMMA, LAM)
        np.testing.assert_array_equal(adv, base)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("garbage", [np.nan, np.inf])
def test_gae_ignores_non_finite_next_value_at_termination(garbage: float) -> None:
    base, _ = gae(R, V, NV, TERM, TRUNC, GAMMA, LAM)
    nv = NV.copy()
    nv[1, 0] = garbage
    adv, _ = gae(R, V, nv, TERM, TRUNC, GAMMA, LAM)
    np.testing.assert_array_equal(adv, base)


def test_gae_nothing_crosses_episode_boundaries() -> None:
    base, _ = gae(R, V, NV, TERM, TRUNC, GAMMA, LAM)
    # Whatever happens after the boundary (t=2) must not reach t <= 1, in either env.
    r, v, nv = R.copy(), V.copy(), NV.copy()
    r[2] += [10.0, -7.0]
    v[2] += [3.0, 5.0]
    nv[2] += [-2.0, 9.0]
    adv, _ = gae(r, v, nv, TERM, TRUNC, GAMMA, LAM)
    np.testing.assert_array_equal(adv[:2], base[:2])
    assert not np.allclose(adv[2], base[2])
    # Without the boundary the same change does propagate back.
    no = np.zeros_like(TERM)
    a0, _ = gae(R, V, NV, no, no, GAMMA, LAM)
    a1, _ = gae(r, v, nv, no, no, GAMMA, LAM)
    assert np.all(a0[:2] != a1[:2])


def test_gae_hand_worked_k_columns() -> None:
    # Column 0 is the hand case, column 1 is the hand case with all rewards and values doubled
    # (GAE is linear in (r, V, V')), column 2 is zero.
    r = np.stack([R, 2 * R, 0 * R], axis=-1)
    v = np.stack([V, 2 * V, 0 * V], axis=-1)
    nv = np.stack([NV, 2 * NV, 0 * NV], axis=-1)
    adv, ret = gae(r, v, nv, TERM, TRUNC, GAMMA, LAM)
    assert adv.shape == (3, 2, 3)
    np.testing.assert_allclose(adv, np.stack([ADV, 2 * ADV, 0 * ADV], -1), atol=1e-15)
    np.testing.assert_allclose(ret, np.stack([RET, 2 * RET, 0 * RET], -1), atol=1e-15)


# --------------------------------------------------------------------------- random inputs
def _random_case(seed: int, t: int, n: int, k: int | None):
    rng = np.random.default_rng(seed)
    shape = (t, n) if k is None else (t, n, k)
    r = rng.normal(size=shape)
    v = rng.normal(size=shape)
    nv = rng.normal(size=shape)
    term = rng.random((t, n)) < 0.2
    trunc = (rng.random((t, n)) < 0.2) & ~term
    return r, v, nv, term, trunc


def _brute_force_gae(r, v, nv, term, trunc, gamma, lam):
    """A_t = sum_l (gamma*lam)^l delta_{t+l}, stopping after the step that ends the episode."""
    t_len, n = r.shape
    adv = np.zeros((t_len, n))
    for i in range(n):
        for t in range(t_len):
            total = 0.0
            for j in range(t, t_len):
                boot = 0.0 if term[j, i] else nv[j, i]
                delta = r[j, i] + gamma * boot - v[j, i]
                total += (gamma * lam) ** (j - t) * delta
                if term[j, i] or trunc[j, i]:
                    break
            adv[t, i] = total
    return adv


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    t=st.integers(1, 7),
    n=st.integers(1, 3),
    k=st.integers(1, 4),
    gamma=st.floats(0.0, 1.0),
    lam=st.floats(0.0, 1.0),
)
def test_gae_k_columns_equal_k_scalar_gaes(seed, t, n, k, gamma, lam) -> None:
    r, v, nv, term, trunc = _random_case(seed, t, n, k)
    adv, ret = gae(r, v, nv, term, trunc, gamma, lam)
    assert adv.shape == ret.shape == (t, n, k)
    np.testing.assert_allclose(ret, adv + v, rtol=0, atol=1e-12)
    for c in range(k):
        a_c, r_c = gae(r[..., c], v[..., c], nv[..., c], term, trunc, gamma, lam)
        assert a_c.shape == (t, n)
        np.testing.assert_allclose(adv[..., c], a_c, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ret[..., c], r_c, rtol=1e-12, atol=1e-12)
        ref = _brute_force_gae(r[..., c], v[..., c], nv[..., c], term, trunc, gamma, lam)
        np.testing.assert_allclose(a_c, ref, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("seed", range(5))
def test_gae_lambda_one_is_monte_carlo_return_minus_value(seed: int) -> None:
    # N=1, one episode that terminates at step T-1 (and nothing after it).
    rng = np.random.default_rng(seed)
    t_len, k, gamma = 9, 3, 0.9
    r = rng.normal(size=(t_len, 1, k))
    v = rng.normal(size=(t_len, 1, k))
    nv = np.concatenate([v[1:], rng.normal(size=(1, 1, k))])  # last one is ignored: terminated
    term = np.zeros((t_len, 1), dtype=bool)
    term[-1] = True
    trunc = np.zeros_like(term)
    adv, ret = gae(r, v, nv, term, trunc, gamma, 1.0)
    disc = gamma ** np.arange(t_len)
    for t in range(t_len):
        g = (disc[: t_len - t, None] * r[t:, 0]).sum(0)  # sum_l gamma^l r_{t+l}
        np.testing.assert_allclose(ret[t, 0], g, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(adv[t, 0], g - v[t, 0], rtol=1e-12, atol=1e-12)


def test_gae_lambda_one_with_termination_mid_rollout() -> None:
    # Episode 1 terminates at t=3; episode 2 (t=4..5) is cut by the end of the rollout.
    rng = np.random.default_rng(7)
    gamma = 0.8
    r = rng.normal(size=(6, 1))
    v = rng.normal(size=(6, 1))
    v_last = 0.37
    nv = np.concatenate([v[1:], [[v_last]]])
    term = np.zeros((6, 1), dtype=bool)
    term[3] = True
    _, ret = gae(r, v, nv, term, np.zeros_like(term), gamma, 1.0)
    for t in range(4):
        g = sum(gamma ** (j - t) * r[j, 0] for j in range(t, 4))
        assert ret[t, 0] == pytest.approx(g, abs=1e-12)
    # Episode 2 bootstraps from V(last obs).
    assert ret[5, 0] == pytest.approx(r[5, 0] + gamma * v_last, abs=1e-12)
    assert ret[4, 0] == pytest.approx(r[4, 0] + gamma * r[5, 0] + gamma**2 * v_last, abs=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_gae_lambda_zero_is_one_step_td_error(seed: int) -> None:
    r, v, nv, term, trunc = _random_case(seed, 8, 3, 2)
    adv, ret = gae(r, v, nv, term, trunc, 0.95, 0.0)
    td = r + 0.95 * np.where(term[..., None], 0.0, nv) - v
    np.testing.assert_allclose(adv, td, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(ret, td + v, rtol=1e-13, atol=1e-13)


def test_gae_gamma_zero_is_reward_minus_value() -> None:
    r, v, nv, term, trunc = _random_case(3, 5, 2, 2)
    adv, ret = gae(r, v, nv, term, trunc, 0.0, 0.9)
    np.testing.assert_allclose(adv, r - v, atol=1e-15)
    np.testing.assert_allclose(ret, r, atol=1e-15)


def test_gae_does_not_modify_inputs() -> None:
    r, v, nv, term, trunc = _random_case(11, 5, 2, 3)
    copies = [a.copy() for a in (r, v, nv, term, trunc)]
    gae(r, v, nv, term, trunc, 0.9, 0.9)
    for a, c in zip((r, v, nv, term, trunc), copies, strict=True):
        np.testing.assert_array_equal(a, c)


# --------------------------------------------------------------------------- shape errors
def test_gae_shape_errors() -> None:
    r, v, nv, term, trunc = _random_case(0, 4, 2, 3)
    with pytest.raises(ValueError):
        gae(r, v[..., :2], nv, term, trunc, 0.9, 0.9)
    with pytest.raises(ValueError):
        gae(r, v, nv[:3], term, trunc, 0.9, 0.9)
    with pytest.raises(ValueError):
        gae(r[..., 0], v, nv, term, trunc, 0.9, 0.9)
    with pytest.raises(ValueError):
        gae(r, v, nv, term[:3], trunc, 0.9, 0.9)
    with pytest.raises(ValueError):
        gae(r, v, nv, term.T, trunc, 0.9, 0.9)
    with pytest.raises(ValueError):
        gae(r, v, nv, term, trunc[..., None], 0.9, 0.9)


@pytest.mark.parametrize("bad", [(2,), (1, 2)])
def test_gae_rejects_broadcastable_truncated(bad: tuple[int, ...]) -> None:
    r, v, nv, term, _ = _random_case(0, 4, 2, 3)
    with pytest.raises(ValueError):
        gae(r, v, nv, term, np.zeros(bad, dtype=bool), 0.9, 0.9)


# --------------------------------------------------------------------------- next_state_values
def test_next_state_values_hand_worked() -> None:
    # values[t, n] as in the GAE hand case; last_values = V(obs after the last step) = [2, 4].
    # Both envs end at t=1: env 0 terminated (its final value, -7, is returned but unused by gae),
    # env 1 truncated with V(final obs) = 6. Everywhere else the final values (99) are not read.
    final = np.full((3, 2), 99.0)
    final[1] = [-7.0, 6.0]
    done = TERM | TRUNC
    nv = next_state_values(V, np.array([2.0, 4.0]), final, done)
    # t=0: V[1] = [4, 2];  t=1: final = [-7, 6];  t=2: last_values = [2, 4]
    np.testing.assert_array_equal(nv, [[4.0, 2.0], [-7.0, 6.0], [2.0, 4.0]])
    # Feeding it to gae reproduces the hand-worked advantages.
    adv, ret = gae(R, V, nv, TERM, TRUNC, GAMMA, LAM)
    np.testing.assert_allclose(adv, ADV, atol=1e-15)
    np.testing.assert_allclose(ret, RET, atol=1e-15)


def test_next_state_values_k_columns() -> None:
    # (T=2, N=2, K=2): done at (t=0, n=1) selects the whole K-vector of final values there.
    values = np.array([[[1.0, 10.0], [2.0, 20.0]], [[3.0, 30.0], [4.0, 40.0]]])
    last = np.array([[5.0, 50.0], [6.0, 60.0]])
    final = np.full_like(values, -1.0)
    final[0, 1] = [7.0, 70.0]
    done = np.array([[False, True], [False, False]])
    nv = next_state_values(values, last, final, done)
    expected = np.array([[[3.0, 30.0], [7.0, 70.0]], [[5.0, 50.0], [6.0, 60.0]]])
    np.testing.assert_array_equal(nv, expected)


def test_next_state_values_done_at_last_step_uses_final_value() -> None:
    values = np.array([[1.0], [2.0]])
    nv = next_state_values(
        values, np.array([3.0]), np.array([[8.0], [9.0]]), np.array([[False], [True]])
    )
    np.testing.assert_array_equal(nv, [[2.0], [9.0]])
