"""asrl.jit: a process that trains loads no scipy.linalg (numba's BLAS probe is skipped), and
numba's np.dot still works in the same process afterwards."""

from __future__ import annotations

import subprocess
import sys

import pytest

TRAIN = """
import sys
import asrl
asrl.TRPO("CartPole", asrl.TRPOConfig(num_envs=2, batch_size=256), seed=0).learn(256)
print("scipy.linalg" in sys.modules)
"""

DOT_AFTER = (
    TRAIN
    + """
import numba, numpy as np
f = numba.njit(lambda a, b: np.dot(a, b))
a = np.arange(6.0).reshape(2, 3)
print(float(f(a, a.T).sum()))
"""
)


def _run(code: str) -> list[str]:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=240, check=True)  # fmt: skip
    return out.stdout.split()


@pytest.mark.slow
def test_training_loads_no_scipy_linalg_and_numba_dot_still_compiles() -> None:
    """One fresh process (it is the start-up being tested): after a short training run no
    scipy.linalg is loaded; then numba's np.dot compiles and computes a a^T for
    a = [[0, 1, 2], [3, 4, 5]], [[5, 14], [14, 50]]: 83 in all."""
    pytest.importorskip("scipy")
    assert _run(DOT_AFTER) == ["False", "83.0"]
