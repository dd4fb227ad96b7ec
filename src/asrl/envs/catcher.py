"""Catcher (PyGame Learning Environment's rules and constants) as a batched multi-reward env.

PLE is not on PyPI, so the game is written here, after ``ple/games/catcher.py`` at 64 x 64 and
PLE's 30 frames per second (``dt`` = 1000/30 ms):

- fruit: a 4 x 4 square falling 0.00095 * 64 * dt = 2.03 px a frame; it (re)spawns centred at
  x in {8, 12, ..., 52}, y in {-4, -8, ..., -28} (above the screen), uniformly;
- paddle: 13 x 3, centre y = 58, starting at centre x = 25.5; each frame ``v = 0.9 (v + dx)`` with
  dx = -1.344 (left), +1.344 (right) or 0 (no-op), then x += v, clamped as PLE does (x <= 0 gives
  x = 0 and v = 0; x + 13 >= 64 gives x = 51 and v = 0: PLE clamps the centre as if it were the
  left edge);
- each frame, in PLE's order: a fruit at y >= 64 is missed (reward -1, a life lost, respawn);
  a fruit overlapping the paddle is caught (+1, respawn); then paddle and fruit move; when the
  last of the 3 lives goes, -5 more and the episode terminates (so the last miss is -6);
- a time limit (default 10,000 frames) truncates.

Actions in PLE's order: 0 left, 1 right, 2 no-op. Observations:

- ``obs="state"``: PLE's game state (player x, player velocity, fruit x, fruit y) scaled to
  [-1, 1]: both x by x / 64 * 2 - 1 (so they compare directly), the velocity by its bound
  0.9 * 1.344 / (1 - 0.9) = 12.096, fruit y from [-28, 64 + 2.03];
- ``obs="pixels"``: the 64 x 64 screen in grayscale (uint8; paddle 255, fruit 160 = the luma of
  PLE's (255, 120, 120)), ``frame_stack`` frames stacked on the first axis.

Potential (column ``distance``): 1 - |player_x - fruit_x| / 64, in [0, 1], times ``scale``
(the negative player-fruit distance, shifted to [0, 1] like every built-in potential).

Deviation: positions are floats; pygame's ``Rect`` holds integers, so PLE truncates the paddle
and fruit positions every frame (a paddle moving slower than 1 px a frame can stall there). The
screen draws each rectangle where it collides (PLE blits at the rectangle's centre).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from asrl.envs.core import MultiRewardVecEnv, SavableState, episode_info
from asrl.envs.shaping import check_scale, check_time_limit
from asrl.jit import load_numba, numba

load_numba()  # before the first kernel: numba without its scipy BLAS probe (asrl.jit)

njit = numba.njit(cache=True, nogil=True)

WIDTH = HEIGHT = 64
FRUIT_SIZE = 4
FALL = 0.00095 * HEIGHT * (1000.0 / 30.0)
PLAYER_SPEED = 0.021 * WIDTH
PADDLE_W, PADDLE_H = 13, 3
PADDLE_Y = HEIGHT - PADDLE_H - 3  # centre y, 58
PADDLE_X0 = WIDTH / 2 - PADDLE_W / 2  # 25.5
LIVES = 3
VEL_BOUND = 0.9 * PLAYER_SPEED / (1 - 0.9)
Y_MIN, Y_MAX = -28.0, HEIGHT + FALL
FRUIT_XS = np.arange(FRUIT_SIZE * 2, WIDTH - FRUIT_SIZE * 2, FRUIT_SIZE, dtype=np.float64)
FRUIT_YS = np.arange(FRUIT_SIZE, HEIGHT // 2, FRUIT_SIZE, dtype=np.float64)
PADDLE_GRAY, FRUIT_GRAY = 255, 160
ACTIONS = ("left", "right", "noop")


@njit
def _respawn(st: np.ndarray, i: int, u_x: float, u_y: float, xs: np.ndarray,
             ys: np.ndarray) -> None:  # fmt: skip
    st[i, 2] = xs[min(int(u_x * xs.shape[0]), xs.shape[0] - 1)]
    st[i, 3] = -ys[min(int(u_y * ys.shape[0]), ys.shape[0] - 1)]


@njit
def _collide(px: float, fx: float, fy: float) -> bool:
    # pygame.Rect.colliderect: strict overlap on both axes
    return (px - PADDLE_W / 2 < fx + FRUIT_SIZE / 2 and fx - FRUIT_SIZE / 2 < px + PADDLE_W / 2
            and PADDLE_Y - PADDLE_H / 2 < fy + FRUIT_SIZE / 2
            and fy - FRUIT_SIZE / 2 < PADDLE_Y + PADDLE_H / 2)  # fmt: skip


@njit
def _phi(st: np.ndarray, i: int, scale: float) -> float:
    return scale * (1.0 - abs(st[i, 0] - st[i, 2]) / WIDTH)


@njit
def _state_obs(st: np.ndarray, i: int, out: np.ndarray) -> None:
    out[0] = st[i, 0] / WIDTH * 2.0 - 1.0
    out[1] = st[i, 1] / VEL_BOUND
    out[2] = st[i, 2] / WIDTH * 2.0 - 1.0
    out[3] = (st[i, 3] - Y_MIN) / (Y_MAX - Y_MIN) * 2.0 - 1.0


@njit
def _fill(img: np.ndarray, cx: float, cy: float, w: int, h: int, value: int) -> None:
    left = int(np.floor(cx - w / 2 + 0.5))
    top = int(np.floor(cy - h / 2 + 0.5))
    for r in range(max(top, 0), min(top + h, HEIGHT)):
        for c in range(max(left, 0), min(left + w, WIDTH)):
            img[r, c] = value


@njit
def _draw(st: np.ndarray, i: int, img: np.ndarray) -> None:
    img[:, :] = 0
    _fill(img, st[i, 2], st[i, 3], FRUIT_SIZE, FRUIT_SIZE, FRUIT_GRAY)
    _fill(img, st[i, 0], PADDLE_Y, PADDLE_W, PADDLE_H, PADDLE_GRAY)


@njit
def _reset_row(st: np.ndarray, i: int, u_x: float, u_y: float, xs: np.ndarray,
               ys: np.ndarray) -> None:  # fmt: skip
    st[i, 0] = PADDLE_X0
    st[i, 1] = 0.0
    st[i, 4] = LIVES
    _respawn(st, i, u_x, u_y, xs, ys)


@njit
def _step_kernel(st: np.ndarray, actions: np.ndarray, u: np.ndarray, elapsed: np.ndarray,
                 max_steps: int, phi: np.ndarray, scale: float, gamma: float, xs: np.ndarray,
                 ys: np.ndarray, rewards: np.ndarray, term: np.ndarray, trunc: np.ndarray,
                 ep_ret: np.ndarray, ep_len: np.ndarray, done_ret: np.ndarray,
                 done_len: np.ndarray, final_phi: np.ndarray) -> int:  # fmt: skip
    for i in range(st.shape[0]):
        a = actions[i]
        if a < 0 or a > 2:
            return i
        dx = -PLAYER_SPEED if a == 0 else (PLAYER_SPEED if a == 1 else 0.0)
        r = 0.0
        if st[i, 3] >= HEIGHT:  # missed
            r -= 1.0
            st[i, 4] -= 1
            _respawn(st, i, u[i, 0], u[i, 1], xs, ys)
        if _collide(st[i, 0], st[i, 2], st[i, 3]):  # caught
            r += 1.0
            _respawn(st, i, u[i, 2], u[i, 3], xs, ys)
        v = (st[i, 1] + dx) * 0.9
        nx = st[i, 0] + v
        if nx <= 0.0:
            v, nx = 0.0, 0.0
        if nx + PADDLE_W >= WIDTH:
            v, nx = 0.0, WIDTH - PADDLE_W
        st[i, 0], st[i, 1] = nx, v
        st[i, 3] += FALL
        terminated = st[i, 4] <= 0
        if terminated:
            r -= 5.0
        elapsed[i] += 1
        truncated = elapsed[i] >= max_steps
        phi_next = 0.0 if terminated else _phi(st, i, scale)
        rewards[i, 0] = r
        rewards[i, 1] = r + gamma * phi_next - phi[i]
        final_phi[i] = phi_next
        phi[i] = phi_next
        ep_ret[i] += r
        ep_len[i] += 1
        term[i], trunc[i] = terminated, truncated
        if terminated or truncated:
            done_ret[i], done_len[i] = ep_ret[i], ep_len[i]
            ep_ret[i], ep_len[i] = 0.0, 0
            elapsed[i] = 0
    return -1


@njit
def _observe_state(st: np.ndarray, obs: np.ndarray) -> None:
    for i in range(st.shape[0]):
        _state_obs(st, i, obs[i])


@njit
def _observe_pixels(st: np.ndarray, frames: np.ndarray) -> None:
    for i in range(st.shape[0]):
        _draw(st, i, frames[i])


class CatcherVecEnv(SavableState, MultiRewardVecEnv):
    """Batched Catcher with rewards (original, original + distance shaping).

    Args:
        num_envs: envs stepped together.
        seed: seed of the first reset.
        gamma: the shaping's discount.
        obs: ``"state"`` (4 floats in [-1, 1]) or ``"pixels"`` (uint8 64 x 64 grayscale).
        frame_stack: frames stacked for ``obs="pixels"`` (first axis; 1 = one frame).
        scale: the potential's multiplier (default 1).
        max_episode_steps: the time limit (default 10,000 frames).
    """

    def __init__(self, num_envs: int = 1, seed: int | None = None, gamma: float = 0.99,
                 obs: str = "state", frame_stack: int = 1, scale: float | None = None,
                 max_episode_steps: int | None = None) -> None:  # fmt: skip
        if obs not in ("state", "pixels"):
            raise ValueError(f"Catcher: obs must be 'state' or 'pixels', got {obs!r}")
        if not isinstance(frame_stack, int) or frame_stack < 1:
            raise ValueError(
                f"Catcher: frame_stack must be a positive integer, got {frame_stack!r}"
            )
        if obs == "state" and frame_stack != 1:
            raise ValueError("Catcher: frame_stack applies to obs='pixels' only")
        scale = check_scale("Catcher", scale)
        max_episode_steps = check_time_limit("Catcher", max_episode_steps)
        steps = 10_000 if max_episode_steps is None else max_episode_steps
        self.name = "Catcher"
        self.options: dict[str, Any] = {"obs": obs, "frame_stack": frame_stack,
                                        "scale": None if scale == 1.0 else scale,
                                        "max_episode_steps": max_episode_steps}  # fmt: skip
        self.pixels = obs == "pixels"
        self.frame_stack = frame_stack
        if self.pixels:
            shape = (frame_stack, HEIGHT, WIDTH) if frame_stack > 1 else (HEIGHT, WIDTH)
            space: spaces.Box = spaces.Box(0, 255, shape=shape, dtype=np.uint8)
        else:
            space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        super().__init__(num_envs, ("original", "distance"), space, spaces.Discrete(3), gamma,
                         seed)  # fmt: skip
        self.scale = scale
        self.max_episode_steps = steps
        n = self.num_envs
        self.state = np.zeros((n, 5))  # player x, player v, fruit x, fruit y, lives
        self.elapsed = np.zeros(n, dtype=np.int64)
        self._phi = np.zeros(n)
        self._frames = np.zeros((n, frame_stack, HEIGHT, WIDTH), dtype=np.uint8)
        self._init_episodes()

    # -- observations ----------------------------------------------------------------------
    def _frame_obs(self) -> np.ndarray:
        return self._frames.copy() if self.frame_stack > 1 else self._frames[:, 0].copy()

    def _observe_rows(self) -> np.ndarray:
        n = self.num_envs
        if not self.pixels:
            out = np.empty((n, 4), dtype=np.float32)
            _observe_state(self.state, out)
            return out
        frame = np.empty((n, HEIGHT, WIDTH), dtype=np.uint8)
        _observe_pixels(self.state, frame)
        self._frames[:, :-1] = self._frames[:, 1:]
        self._frames[:, -1] = frame
        return self._frame_obs()

    def reset(self, *, seed: int | None = None,
              options: dict | None = None) -> tuple[np.ndarray, dict[str, Any]]:  # fmt: skip
        rng = self._seed_rng(seed)
        u = rng.random((self.num_envs, 2))
        for i in range(self.num_envs):
            _reset_row(self.state, i, u[i, 0], u[i, 1], FRUIT_XS, FRUIT_YS)
            self._phi[i] = _phi(self.state, i, self.scale)
        self.elapsed[:] = 0
        self._start_episodes()
        if self.pixels:
            frame = np.empty((self.num_envs, HEIGHT, WIDTH), dtype=np.uint8)
            _observe_pixels(self.state, frame)
            self._frames[:] = frame[:, None]
            return self._frame_obs(), {}
        return self._observe_rows(), {}

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:  # fmt: skip
        self._check_reset()
        a = self._check_actions(actions)
        n = self.num_envs
        assert self._rng is not None
        u = self._rng.random((n, 6))
        rewards = np.empty((n, 2), dtype=np.float32)
        term = np.empty(n, dtype=np.bool_)
        trunc = np.empty(n, dtype=np.bool_)
        done_ret = np.zeros(n)
        done_len = np.zeros(n, dtype=np.int64)
        final_phi = np.empty(n)
        bad = _step_kernel(self.state, a, u, self.elapsed, self.max_episode_steps, self._phi,
                           self.scale, self.gamma, FRUIT_XS, FRUIT_YS, rewards, term, trunc,
                           self._ep_ret, self._ep_len, done_ret, done_len, final_phi)  # fmt: skip
        if bad >= 0:
            self._needs_reset = True
            raise ValueError(f"{self.name}: action {a[bad]} of env {bad} is not in {{0, 1, 2}} "
                             "(left, right, no-op); call reset() to continue")  # fmt: skip
        obs = self._observe_rows()
        done = term | trunc
        final_obs = obs.copy()
        if done.any():
            for i in np.flatnonzero(done).tolist():
                _reset_row(self.state, i, u[i, 4], u[i, 5], FRUIT_XS, FRUIT_YS)
                self._phi[i] = _phi(self.state, i, self.scale)
            obs = self._reset_obs(obs, done)
        info: dict[str, Any] = {"final_obs": final_obs, "_final_obs": done}
        return obs, rewards, term, trunc, episode_info(info, done, done_ret, done_len)

    def _reset_obs(self, obs: np.ndarray, done: np.ndarray) -> np.ndarray:
        idx = np.flatnonzero(done)
        if not self.pixels:
            out = obs.copy()
            tmp = np.empty((self.num_envs, 4), dtype=np.float32)
            _observe_state(self.state, tmp)
            out[idx] = tmp[idx]
            return out
        frame = np.empty((self.num_envs, HEIGHT, WIDTH), dtype=np.uint8)
        _observe_pixels(self.state, frame)
        self._frames[idx] = frame[idx, None]
        return self._frame_obs()

    # -- rendering and state -----------------------------------------------------------------
    def render_frame(self, i: int = 0, zoom: int = 4) -> np.ndarray:
        """An RGB frame of env ``i`` (PLE's colours), ``zoom`` times enlarged."""
        img = np.zeros((HEIGHT, WIDTH), dtype=np.uint8)
        _draw(self.state, i, img)
        rgb = np.zeros((HEIGHT, WIDTH, 3), dtype=np.uint8)
        rgb[img == PADDLE_GRAY] = (255, 255, 255)
        rgb[img == FRUIT_GRAY] = (255, 120, 120)
        return np.kron(rgb, np.ones((zoom, zoom, 1), dtype=np.uint8))

    @property
    def lives(self) -> np.ndarray:
        return self.state[:, 4].astype(np.int64)

    def _state_arrays(self) -> dict[str, np.ndarray]:
        return {"state": self.state, "elapsed": self.elapsed, "phi": self._phi,
                "ep_ret": self._ep_ret, "ep_len": self._ep_len, "frames": self._frames}  # fmt: skip
