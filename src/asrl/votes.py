"""The ensembles' votes: the behaviour policy mu(.|s) from K policies' action distributions
(pure functions, numpy; ``asrl.algos.ensemble`` trains the members, ``asrl.kernels`` samples
from the vote, and the compiled classic-control rollout computes the same votes step by step).

Every state's vote gives a preference p(a):

- linear: mu(a|s) = (1/K) sum_k pi_k(a|s);
- majority: p(a) = number of policies whose most probable action is a (a tie splits the vote);
- rank: each policy gives its actions Borda points m, m-1, ..., 1 from most to least probable
  (tied actions share the mean of their points), summed over policies;

and for majority and rank mu = softmax(p / tau).
"""

from __future__ import annotations

import numpy as np

VOTES = ("linear", "majority", "rank")
"""The votes, in the order of their codes (``VOTES.index(vote)``) in the compiled rollout."""


def behaviour_policy(probs: np.ndarray, vote: str, temperature: float = 1.0) -> np.ndarray:
    """mu(.|s) (B, A) from the members' action distributions ``probs`` (K, B, A)."""
    probs = np.asarray(probs)
    if vote == "linear":
        return probs.mean(0)  # type: ignore[no-any-return]
    if vote == "majority":
        best = probs == probs.max(-1, keepdims=True)
        prefs = (best / best.sum(-1, keepdims=True)).sum(0)
    elif vote == "rank":
        # 1-based ascending rank with ties averaged: 1 + #lower + (#equal - 1) / 2
        lower = (probs[..., None, :] < probs[..., :, None]).sum(-1)
        equal = (probs[..., None, :] == probs[..., :, None]).sum(-1)
        prefs = (1.0 + lower + (equal - 1) / 2.0).sum(0)
    else:
        raise ValueError(f"unknown vote {vote!r}; valid: {', '.join(VOTES)}")
    z = prefs.astype(probs.dtype) / temperature
    e = np.exp(z - z.max(-1, keepdims=True))
    return e / e.sum(-1, keepdims=True)  # type: ignore[no-any-return]
