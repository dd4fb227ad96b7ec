"""What each method is, without importing torch: ``asrl methods`` and the CLI's help read this
(``tests/algos/test_smoke.py`` checks it against the classes)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class MethodInfo:
    """One CLI method: its action spaces, whether it weighs several rewards, a line about it."""

    name: str
    actions: str
    """``discrete`` or ``discrete, continuous``."""
    multi_reward: bool
    about: str


BOTH = "discrete, continuous"
METHOD_INFO: dict[str, MethodInfo] = {m.name: m for m in (
    MethodInfo("trpo", BOTH, False, "TRPO on the original reward"),
    MethodInfo("ppo", BOTH, False, "PPO (clipped surrogate) on the original reward"),
    MethodInfo("a2c", BOTH, False, "A2C (synchronous advantage actor-critic)"),
    MethodInfo("acer", "discrete", False, "ACER (actor-critic with experience replay)"),
    MethodInfo("lsrh", BOTH, True, "TRPO on the mean of the reward columns"),
    MethodInfo("asr-selection", BOTH, True, "ASR: each update follows the best column"),
    MethodInfo("asr-shrinking", BOTH, True, "ASR: the columns' mix shrunk towards the original"),
    MethodInfo("asr-maxgrad", BOTH, True, "ASR: the mix that maximises the gradient"),
    MethodInfo("asr-heldout", BOTH, True,
               "ASR (beyond the paper): the mix that helps the original reward out of sample"),
    MethodInfo("ensemble-linear", BOTH, True, "one policy per column, mixture of their policies"),
    MethodInfo("ensemble-majority", "discrete", True, "one policy per column, majority vote"),
    MethodInfo("ensemble-rank", "discrete", True, "one policy per column, rank vote"),
)}  # fmt: skip
