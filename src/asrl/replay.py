"""A replay buffer of fixed-length trajectory segments (ACER's, after OpenAI Baselines' ``Buffer``).

Each ``put`` stores one rollout of T steps of N envs in a slot (oldest overwritten first); each
``sample`` draws, for every env column n, a random stored slot and takes column n of it, giving a
batch of N segments of T steps that each run in one env, in order, as Retrace needs. Capacity and
the replay threshold are counted in transitions over all envs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch


@dataclass
class Trajectories:
    """T steps of N envs with the behaviour policy's action distributions."""

    obs: np.ndarray  # (T + 1, N, *obs_shape): s_0 .. s_T, s_T the observation after the last step
    actions: np.ndarray  # (T, N) int64
    rewards: np.ndarray  # (T, N) float32
    terminated: np.ndarray  # (T, N) bool
    truncated: np.ndarray  # (T, N) bool
    mu: np.ndarray  # (T, N, A) float32: mu(.|s_t)
    final_obs: dict[tuple[int, int], np.ndarray] = field(default_factory=dict)  # at truncations

    @property
    def shape(self) -> tuple[int, int]:
        return self.actions.shape  # type: ignore[return-value]


class TrajectoryBuffer:
    """``slots`` segments of ``n_steps`` x ``num_envs`` transitions, in a ring."""

    _ARRAYS = ("obs", "actions", "rewards", "terminated", "truncated", "mu")

    def __init__(self, slots: int, n_steps: int, num_envs: int) -> None:
        if slots < 1:
            raise ValueError(f"a replay buffer needs at least one slot, got {slots}")
        self.slots, self.n_steps, self.num_envs = slots, n_steps, num_envs
        self.data: dict[str, np.ndarray] = {}
        self.finals: list[dict[tuple[int, int], np.ndarray]] = [{} for _ in range(slots)]
        self.next = 0
        self.filled = 0

    def __len__(self) -> int:
        """Transitions stored."""
        return self.filled * self.n_steps * self.num_envs

    def put(self, tr: Trajectories) -> None:
        if tr.shape != (self.n_steps, self.num_envs):
            raise ValueError(f"segment of shape {tr.shape}, buffer holds "
                             f"{(self.n_steps, self.num_envs)}")  # fmt: skip
        if not self.data:
            for name in self._ARRAYS:
                a = getattr(tr, name)
                self.data[name] = np.zeros((self.slots, *a.shape), dtype=a.dtype)
        for name in self._ARRAYS:
            self.data[name][self.next] = getattr(tr, name)
        self.finals[self.next] = {k: np.array(v) for k, v in tr.final_obs.items()}
        self.next = (self.next + 1) % self.slots
        self.filled = min(self.filled + 1, self.slots)

    def sample(self, rng: np.random.Generator) -> Trajectories:
        """Column n of slot ``idx[n]`` for each env column n, ``idx`` uniform over stored slots."""
        if not self.filled:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = rng.integers(0, self.filled, size=self.num_envs)
        cols = np.arange(self.num_envs)
        d = self.data
        # data[name][idx, :, cols] is (N, T, ...): move the env axis back behind time
        out = {name: np.moveaxis(d[name][idx, :, cols], 0, 1) for name in self._ARRAYS}
        finals = {(t, n): obs for n, s in enumerate(idx)
                  for (t, m), obs in self.finals[s].items() if m == n}  # fmt: skip
        return Trajectories(**out, final_obs=finals)

    # -- persistence: tensors, ints and lists only (torch.load(weights_only=True)) ---------------
    def state_dict(self) -> dict[str, Any]:
        finals = []
        for f in self.finals:
            keys = sorted(f)
            finals.append({"index": torch.tensor(keys, dtype=torch.int64).reshape(-1, 2),
                           "obs": torch.from_numpy(np.stack([f[k] for k in keys]))
                           if keys else None})  # fmt: skip
        return {"next": self.next, "filled": self.filled, "finals": finals,
                "data": {k: torch.from_numpy(v.copy()) for k, v in self.data.items()}}  # fmt: skip

    def load_state_dict(self, sd: dict[str, Any]) -> None:
        if len(sd["finals"]) != self.slots:
            raise ValueError(f"replay buffer state has {len(sd['finals'])} slots, "
                             f"this buffer {self.slots}")  # fmt: skip
        self.next, self.filled = int(sd["next"]), int(sd["filled"])
        self.data = {k: v.numpy().copy() for k, v in sd["data"].items()}
        self.finals = []
        for f in sd["finals"]:
            keys = [(int(t), int(n)) for t, n in f["index"].tolist()]
            obs = f["obs"].numpy() if f["obs"] is not None else []
            self.finals.append({k: np.array(o) for k, o in zip(keys, obs, strict=True)})


@dataclass(frozen=True)
class SegmentBatch:
    """A (T, N) batch of segments as one ACER training step takes it (``segment_batch``)."""

    x: np.ndarray
    """float32 ((T + 1) N + F, obs_dim): s_0 .. s_T of every env (row t N + n), then the F
    final observations of ``Trajectories.final_obs``, in its order."""
    actions: np.ndarray  # (T N,) int64
    rewards: np.ndarray  # (T, N) float32
    done: np.ndarray  # (T, N) bool: an episode ended (terminated or truncated)
    mu: np.ndarray  # (T N, A) float32
    boot_at: tuple[np.ndarray, np.ndarray]
    """The (t, n) of the time limits that bootstrap from V(final obs) (int64 arrays)."""
    boot_rows: np.ndarray
    """Their final observations' indices among the F (int64), ``boot_at``'s order."""


def segment_batch(tr: Trajectories, bootstrap_truncated: bool = True) -> SegmentBatch:
    """``tr`` flattened for a training step; with ``bootstrap_truncated`` every time limit that
    is not also a termination bootstraps from its final observation's value."""
    t, n = tr.shape
    keys = list(tr.final_obs)
    x = tr.obs.reshape((t + 1) * n, -1)
    if keys:
        x = np.concatenate([x, np.stack([tr.final_obs[k] for k in keys]).reshape(len(keys), -1)])
    boot = [(j, ti, ni) for j, (ti, ni) in enumerate(keys)
            if bootstrap_truncated and not tr.terminated[ti, ni]]  # fmt: skip
    idx = np.array(boot, dtype=np.int64).reshape(-1, 3)
    return SegmentBatch(
        x=x.astype(np.float32, copy=False), actions=tr.actions.reshape(-1).astype(np.int64),
        rewards=np.asarray(tr.rewards, dtype=np.float32), done=tr.terminated | tr.truncated,
        mu=tr.mu.reshape(t * n, -1).astype(np.float32, copy=False),
        boot_at=(idx[:, 1], idx[:, 2]), boot_rows=idx[:, 0],
    )  # fmt: skip
