"""The step infos of envs stepped one by one, batched as Gymnasium's vector envs batch them:
one array per key (nested dicts alike) with a ``_key`` mask of the envs that gave it."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

_RESERVED_INFO = ("final_obs", "_final_obs", "episode", "_episode")


def add_info(infos: dict[str, Any], env_info: Mapping[str, Any], i: int, n: int) -> None:
    """Batch one env's info into ``infos`` with ``_key`` masks (as Gymnasium's vector envs)."""
    for key, value in env_info.items():
        if key in _RESERVED_INFO:
            continue
        array = infos.get(key)
        if isinstance(value, dict):
            if array is None:
                array = {}
            add_info(array, value, i, n)
        else:
            if array is None:
                if type(value) in (int, float, bool) or isinstance(value, np.number):
                    array = np.zeros(n, dtype=type(value))
                elif isinstance(value, np.ndarray):
                    array = np.zeros((n, *value.shape), dtype=value.dtype)
                else:
                    array = np.full(n, None, dtype=object)
            array[i] = value
        infos[key] = array
        mask_key = "_" + key
        mask = infos.get(mask_key)
        if mask is None:
            infos[mask_key] = mask = np.zeros(n, dtype=bool)
        mask[i] = True
