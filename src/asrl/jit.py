"""numba, loaded without the BLAS probe that costs a training process ~0.2 s at start-up.

When numba first compiles or loads a kernel, it imports ``numba.np.arraymath``, which imports
``scipy.linalg`` (where scipy is installed) only to learn whether BLAS is there. No kernel of
asrl's calls BLAS, and ``scipy.linalg`` is the largest import of a short run after torch. So the
modules that define kernels call ``load_numba()`` first: it imports ``numba.np.arraymath`` while
scipy cannot be found, then lets it be found again. What that changes in the process: numba's
``np.correlate`` and ``np.convolve`` use their own inner product instead of BLAS's; ``np.dot``
and ``np.linalg`` in your own numba code still import scipy when they are first compiled, as
they always do (``tests/test_jit.py``). Nothing is done if numba's module or ``scipy.linalg``
is already loaded.
"""

from __future__ import annotations

import importlib.abc
import sys

import numba

__all__ = ["load_numba", "numba"]


class _NoScipy(importlib.abc.MetaPathFinder):
    """An import finder under which ``scipy`` and its submodules are not found."""

    def find_spec(self, fullname: str, path: object, target: object = None) -> None:
        if fullname == "scipy" or fullname.startswith("scipy."):
            raise ImportError(f"{fullname}: not looked for while numba starts (asrl.jit)")
        return None


def load_numba() -> None:
    """Load numba's NumPy support without its scipy BLAS probe (idempotent)."""
    if "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
        return
    finder = _NoScipy()
    sys.meta_path.insert(0, finder)
    try:
        import numba.np.arraymath  # noqa: F401
    finally:
        sys.meta_path.remove(finder)
