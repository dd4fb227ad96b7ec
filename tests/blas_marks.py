"""The compiled kernels' tests' one skip: ``needs_blas``.

Where numpy links a BLAS other than its bundled OpenBLAS (MKL, Accelerate, a system library)
there is no compiled path to compare: the numpy loops run instead, which ``test_numpy_mlp.py``,
``test_numpy_fisher.py`` and the methods' tests hold to torch. The skip cannot hide a broken
finder: ``test_compiled_critic.py``'s detection test fails wherever numpy reports its bundled
OpenBLAS and ``blas.find`` does not find it.
"""

from __future__ import annotations

import pytest

from asrl.kernels import blas

LIB = blas.find()
needs_blas = pytest.mark.skipif(LIB is None, reason="numpy links another BLAS: the numpy path runs")
