"""Fixtures the test files share."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest


@pytest.fixture
def break_update(monkeypatch: pytest.MonkeyPatch) -> Callable[..., Callable[[], None]]:
    """``break_update(cls, at, error=None, stats=None)``: the ``at``-th call of
    ``cls._update`` raises ``error``, or returns its statistics with ``stats`` written over them
    (a poisoned loss); returns a function that puts the real update back (as a crash fixed
    before a resume)."""

    def apply(cls: type, at: int, error: BaseException | None = None,
              stats: dict[str, Any] | None = None) -> Callable[[], None]:  # fmt: skip
        real, calls = cls._update, []  # type: ignore[attr-defined]

        def broken(self: Any, roll: Any) -> dict[str, Any]:
            calls.append(1)
            if len(calls) == at and error is not None:
                raise error
            out = real(self, roll)
            if len(calls) == at and stats:
                out.update(stats)
            return out

        monkeypatch.setattr(cls, "_update", broken)
        return lambda: monkeypatch.setattr(cls, "_update", real)

    return apply
