"""Freeway (Atari 2600, through ALE) as a batched multi-reward env, on envpool.

Backend, chosen by measurement (``benchmarks/throughput.py``): envpool's Atari env runs ALE in
C++ threads with the standard preprocessing built in and returns each env's 128-byte RAM in
``info``, which the potential needs; ale-py's own vector env is about as fast but does not expose
the RAM, and Gymnasium's ``AtariPreprocessing`` steps one env at a time in Python (and needs
OpenCV). Preprocessing (Machado et al. 2018 / ALE v5): frame skip 4 with max-pooling over the
last two frames, 84 x 84 grayscale, 4 frames stacked, up to 30 no-op starts, sticky actions with
probability 0.25 (``sticky``), no life loss signal, rewards unclipped, a time limit of 27,000
agent steps (108,000 frames). Actions: ALE's minimal set, 0 no-op, 1 up, 2 down.

Observations: ``obs="pixels"`` (uint8 (4, 84, 84)) or ``obs="ram"`` (the RAM as float32 in
[0, 1], byte / 255). Rewards: original (+1 per crossing) and original + shaping with the
potential ``height`` = (RAM[14] - 6) / 171 clipped to [0, 1] (RAM[14] is the chicken's height: 6 at
the bottom, up 4 per UP step to about 177, back to 6 when it crosses), times ``scale``.

Same-step autoreset: envpool resets an env on the step after it ends; here those envs are
stepped once more at once (``env_id`` subset), so that ``step`` returns the new episode's first
observation and keeps the last one in ``info["final_obs"]``. envpool cannot snapshot ALE's
state, so a checkpointed Freeway run resumes on fresh episodes (not bit for bit).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from asrl.envs.core import MultiRewardVecEnv, episode_info
from asrl.envs.shaping import check_scale, check_time_limit

HEIGHT_RAM, HEIGHT_MIN, HEIGHT_MAX = 14, 6.0, 177.0
#: envpool takes seeds in [-INT32_MAX, INT32_MAX); ours (numpy's SeedSequence) span [0, 2**32)
INT32_MAX = 2**31 - 1
ACTIONS = ("noop", "up", "down")


def pool_seed(seed: int) -> int:
    """envpool's seed for ours: ``seed`` itself below ``INT32_MAX`` (so runs made before this
    mapping keep their episodes), folded into ``[0, INT32_MAX)`` above it."""
    seed = int(seed)
    if seed < 0:
        raise ValueError(f"Freeway: a seed must be non-negative, got {seed}")
    return seed % INT32_MAX


def chicken_height(ram: np.ndarray) -> np.ndarray:
    """The potential in [0, 1] from RAM rows (N, 128)."""
    h = ram[:, HEIGHT_RAM].astype(np.float64)
    return np.clip((h - HEIGHT_MIN) / (HEIGHT_MAX - HEIGHT_MIN), 0.0, 1.0)


class FreewayVecEnv(MultiRewardVecEnv):
    """Batched Freeway with rewards (original, original + height shaping).

    Args:
        num_envs: envs stepped together (one ALE each, in envpool's threads).
        seed: seed of the first reset (env i gets seed + i, envpool's rule).
        gamma: the shaping's discount.
        obs: ``"pixels"`` or ``"ram"``.
        sticky: probability of repeating the previous action (ALE v5: 0.25).
        noop_max: most no-ops at the start of an episode.
        frame_stack: frames stacked for pixels.
        scale: the potential's multiplier (default 1).
        max_episode_steps: time limit in agent steps (default 27,000).
        num_threads: envpool's threads (0: one per core).
    """

    def __init__(self, num_envs: int = 1, seed: int | None = None, gamma: float = 0.99,
                 obs: str = "pixels", sticky: float = 0.25, noop_max: int = 30,
                 frame_stack: int = 4, scale: float | None = None,
                 max_episode_steps: int | None = None, num_threads: int = 0) -> None:  # fmt: skip
        try:
            import envpool  # noqa: F401
        except ImportError as e:
            raise ImportError("Freeway needs the atari extra: pip install 'asrl[atari]'") from e
        if obs not in ("pixels", "ram"):
            raise ValueError(f"Freeway: obs must be 'pixels' or 'ram', got {obs!r}")
        if not 0.0 <= sticky < 1.0:
            raise ValueError(f"Freeway: sticky must be in [0, 1), got {sticky!r}")
        if not isinstance(frame_stack, int) or frame_stack < 1:
            raise ValueError(
                f"Freeway: frame_stack must be a positive integer, got {frame_stack!r}"
            )
        scale = check_scale("Freeway", scale)
        max_episode_steps = check_time_limit("Freeway", max_episode_steps)
        if isinstance(num_threads, bool) or not isinstance(num_threads, int) or num_threads < 0:
            raise ValueError(f"Freeway: num_threads must be an integer >= 0 (0: one per core), "
                             f"got {num_threads!r}")  # fmt: skip
        if not isinstance(noop_max, int) or isinstance(noop_max, bool) or noop_max < 0:
            raise ValueError(f"Freeway: noop_max must be an integer >= 0, got {noop_max!r}")
        self.name = "Freeway"
        self.options: dict[str, Any] = {"obs": obs, "sticky": sticky, "noop_max": noop_max,
                                        "frame_stack": frame_stack,
                                        "scale": None if scale == 1.0 else scale,
                                        "max_episode_steps": max_episode_steps}  # fmt: skip
        self.ram_obs = obs == "ram"
        space: spaces.Box = (spaces.Box(0.0, 1.0, (128,), np.float32) if self.ram_obs
                             else spaces.Box(0, 255, (frame_stack, 84, 84), np.uint8))  # fmt: skip
        super().__init__(num_envs, ("original", "height"), space, spaces.Discrete(3), gamma, seed)
        self.scale = scale
        self._kw = {"repeat_action_probability": float(sticky), "noop_max": int(noop_max),
                    "stack_num": frame_stack, "episodic_life": False, "reward_clip": False,
                    "max_episode_steps": 27_000 if max_episode_steps is None
                    else int(max_episode_steps),
                    "num_threads": num_threads}  # fmt: skip
        self._pool: Any = None
        self._pool_seed: int | None = None
        n = self.num_envs
        self._phi = np.zeros(n)
        self.ram = np.zeros((n, 128), dtype=np.uint8)
        self._pixels = np.zeros((n, frame_stack, 84, 84), dtype=np.uint8)
        self._init_episodes()

    def _obs(self, obs: np.ndarray, ram: np.ndarray) -> np.ndarray:
        return (ram.astype(np.float32) / 255.0) if self.ram_obs else obs

    def reset(self, *, seed: int | None = None,
              options: dict | None = None) -> tuple[np.ndarray, dict[str, Any]]:  # fmt: skip
        import envpool

        # a seeded reset starts the ALEs afresh (reproducible); an unseeded one continues them
        fresh = seed is not None or self._pool is None
        if seed is None:
            seed = self._default_seed or 0
        if fresh:
            if self._pool is not None:
                self._pool.close()
            self._pool = envpool.make("Freeway-v5", env_type="gymnasium", num_envs=self.num_envs,
                                      seed=pool_seed(seed), **self._kw)  # fmt: skip
            self._pool_seed = int(seed)
        obs, info = self._pool.reset()
        self._pixels = np.asarray(obs)
        self.ram[:] = info["ram"]
        self._phi = self.scale * chicken_height(self.ram)
        self._start_episodes()
        return self._obs(obs, self.ram), {}

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:  # fmt: skip
        self._check_reset()
        a = self._check_actions(actions)
        if ((a < 0) | (a > 2)).any():
            i = int(np.flatnonzero((a < 0) | (a > 2))[0])
            raise ValueError(f"{self.name}: action {a[i]} of env {i} is not in {{0, 1, 2}} "
                             "(no-op, up, down)")  # fmt: skip
        obs, r, term, trunc, info = self._pool.step(a.astype(np.int32))
        ram = np.asarray(info["ram"], dtype=np.uint8)
        term, trunc = np.asarray(term, bool), np.asarray(trunc, bool) & ~np.asarray(term, bool)
        r = np.asarray(r, dtype=np.float64)
        phi_next = np.where(term, 0.0, self.scale * chicken_height(ram))
        rewards = np.empty((self.num_envs, 2), dtype=np.float32)
        rewards[:, 0] = r
        rewards[:, 1] = r + self.gamma * phi_next - self._phi
        self._ep_ret += r
        self._ep_len += 1
        done = term | trunc
        out = self._obs(obs, ram)
        self._pixels = np.asarray(obs)
        final_obs = out.copy()
        done_ret = np.where(done, self._ep_ret, 0.0)  # Gymnasium's layout: 0 where not done
        done_len = np.where(done, self._ep_len, 0)
        self.ram[:] = ram
        self._phi = phi_next
        if done.any():
            ids = np.flatnonzero(done)
            o2, _, _, _, info2 = self._pool.step(np.zeros(ids.size, np.int32), env_id=ids)
            order = np.asarray(info2["env_id"])
            ram2 = np.asarray(info2["ram"], dtype=np.uint8)
            self.ram[order] = ram2
            out = out.copy()
            out[order] = self._obs(np.asarray(o2), ram2)
            self._pixels = self._pixels.copy()
            self._pixels[order] = np.asarray(o2)
            self._phi[order] = self.scale * chicken_height(ram2)
            self._ep_ret[ids] = 0.0
            self._ep_len[ids] = 0
        info_out: dict[str, Any] = {"final_obs": final_obs, "_final_obs": done}
        return out, rewards, term, trunc, episode_info(info_out, done, done_ret, done_len)

    def render_frame(self, i: int = 0, zoom: int = 3) -> np.ndarray:
        """The newest 84 x 84 grayscale frame of env ``i`` as RGB, ``zoom`` times enlarged."""
        if self._pool is None:
            raise RuntimeError(f"{self.name}: call reset() before render_frame()")
        gray = self._pixels[i, -1]
        return np.kron(np.repeat(gray[:, :, None], 3, axis=2), np.ones((zoom, zoom, 1), np.uint8))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None
