"""The compiled float32 sums against numpy's own, to the bit (``asrl.kernels.pairwise``)."""

from __future__ import annotations

import numpy as np
import pytest

from asrl.kernels.pairwise import mean32, pairwise_sum32, row_sums32

LENGTHS = [1, 2, 7, 8, 9, 64, 127, 128, 129, 200, 1000, 4099, 4547, 17_000]


def values(n: int, seed: int = 0) -> np.ndarray:
    """Values over six decades, so that the order of the additions shows in the last bits."""
    rng = np.random.default_rng([seed, n])
    return (rng.normal(size=n) * 10 ** rng.uniform(-3, 3, n)).astype(np.float32)


@pytest.mark.parametrize("n", LENGTHS)
def test_sum_and_mean_are_numpys_to_the_bit(n: int) -> None:
    a = values(n)
    assert pairwise_sum32(a, 0, n) == a.sum()
    assert np.float32(mean32(a, n)) == a.mean()
    # a slice from an offset: the sum of a[lo:lo + m]
    lo, m = n // 3, n - n // 3
    assert pairwise_sum32(a, lo, m) == a[lo : lo + m].sum()


@pytest.mark.parametrize("n", LENGTHS)
@pytest.mark.parametrize("k", [1, 3])
def test_row_sums_are_numpys_to_the_bit(n: int, k: int) -> None:
    a = np.stack([values(n, seed) for seed in range(k)])
    np.testing.assert_array_equal(row_sums32(a), a.sum(1))
    # products first, as the conjugate gradient forms them: (r * r).sum(1)
    np.testing.assert_array_equal(row_sums32(a * a), (a * a).sum(1))


def test_a_naive_order_differs() -> None:
    """The test above can fail: adding these values in order gives another float32."""
    a = values(4547)
    naive = np.float32(0.0)
    for v in a:
        naive = np.float32(naive + v)
    assert naive != a.sum()
