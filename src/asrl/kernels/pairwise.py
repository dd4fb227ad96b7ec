"""numpy's float32 sums, to the bit, inside compiled kernels.

numpy adds a float32 array (``a.sum()``, ``a.mean()``, each row of ``a.sum(1)``) pairwise: a
run of at most 128 values is summed with eight accumulators (in order below 8 values), a
longer one as the sum of its two halves, the first a multiple of 8. A compiled kernel that
adds the same values in the same order gives numpy's result to the bit, which lets it
replace a numpy computation without moving its numbers (``tests/test_pairwise.py``).
"""

from __future__ import annotations

import numpy as np

from asrl.jit import load_numba, numba

load_numba()


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _block_sum32(a: np.ndarray, lo: int, n: int) -> np.float32:
    """numpy's sum of at most 128 values: in order below 8, else eight accumulators."""
    if n < 8:
        res = np.float32(-0.0)
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r = np.empty(8, np.float32)
    for j in range(8):
        r[j] = a[lo + j]
    i = 8
    while i < n - (n % 8):
        for j in range(8):
            r[j] += a[lo + i + j]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@numba.njit(cache=True, nogil=True, error_model="numpy")
def pairwise_sum32(a: np.ndarray, lo: int, n: int) -> np.float32:
    """numpy's pairwise sum: above 128 values, the sum of the two halves (the first a multiple
    of 8), each summed so; evaluated with a stack (numba compiles no recursion here)."""
    nodes = np.empty((128, 3), np.int64)  # (lo, n, children summed?) of the pending nodes
    vals = np.empty(128, np.float32)
    top, nv = 0, 0
    nodes[0, 0], nodes[0, 1], nodes[0, 2] = lo, n, 0
    top = 1
    while top > 0:
        top -= 1
        at, size, done = nodes[top, 0], nodes[top, 1], nodes[top, 2]
        if size <= 128:
            vals[nv] = _block_sum32(a, at, size)
            nv += 1
        elif done:
            nv -= 1
            vals[nv - 1] = vals[nv - 1] + vals[nv]
        else:
            half = size // 2
            half -= half % 8
            nodes[top, 2] = 1
            nodes[top + 1, 0], nodes[top + 1, 1], nodes[top + 1, 2] = at + half, size - half, 0
            nodes[top + 2, 0], nodes[top + 2, 1], nodes[top + 2, 2] = at, half, 0
            top += 3
    return vals[0]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def mean32(a: np.ndarray, n: int) -> np.float32:
    """``a[:n].mean()`` of float32 values as numpy computes it: the sum pairwise (eight
    accumulators in blocks of up to 128, halves above), then divided in float32."""
    return np.float32(pairwise_sum32(a, 0, n) / np.float32(n))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def row_sums32(a: np.ndarray) -> np.ndarray:
    """``a.sum(1)`` of a C-contiguous float32 (K, P) array, as numpy computes it."""
    k, n = a.shape
    flat = a.reshape(k * n)
    out = np.empty(k, np.float32)
    for j in range(k):
        out[j] = pairwise_sum32(flat, j * n, n)
    return out
