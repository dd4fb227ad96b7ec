"""``asrl eval``: load a run's checkpoint, play episodes, report the original return; optionally
record one episode as an animated GIF (classic control drawn by Gymnasium's own renderer with our
state copied in)."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from asrl.algos import METHODS
from asrl.envs import make
from asrl.envs.references import imports_needed
from asrl.experiments.run_dir import CHECKPOINT, CONFIG


def load_run_model(
    run_dir: str | os.PathLike[str], num_envs: int, seed: int, allow_import: bool = False,
    device: str = "cpu",
) -> tuple[Any, Any]:  # fmt: skip
    """The trained model of a run folder and a fresh env of ``num_envs`` copies to play it on.

    An env or a potential of the form ``module:attr`` imports ``module``: code chosen by
    whoever wrote the folder, so it is refused unless ``allow_import``. The model is put on
    ``device`` whatever it was trained on (a run trained on a GPU plays on a CPU).
    """
    d = Path(run_dir)
    if not (d / CONFIG).is_file():
        raise FileNotFoundError(f"{d} is not a run folder (no config.json)")
    try:
        cfg = json.loads((d / CONFIG).read_text())
    except ValueError as e:
        raise ValueError(f"{d}/config.json: not readable JSON ({e})") from None
    if not isinstance(cfg, dict) or not isinstance(cfg.get("env"), str):
        raise ValueError(f"{d}/config.json: no env id in it")
    method = cfg.get("method")
    if method not in METHODS:
        raise ValueError(f"{d}/config.json: unknown method {method!r}")
    config = cfg.get("config", {})
    options = cfg.get("env_options", {})
    for key, value, kind in (("config", config, dict), ("env_options", options, dict)):
        if not isinstance(value, kind):
            raise ValueError(f"{d}/config.json: {key} must be a mapping, got {value!r}")
    modules = imports_needed(cfg["env"], options)
    if modules and not allow_import:
        raise ValueError(
            f"{d}/config.json names an env or potentials that import the module(s) "
            f"{', '.join(repr(m) for m in modules)}; pass --allow-import if you trust whoever "
            "wrote the folder"
        )
    config_gamma = _number(d, "config.gamma", config.get("gamma", 0.99), float)
    n_train = _number(d, "num_envs", cfg.get("num_envs", 16), int)
    train_env = make(cfg["env"], num_envs=n_train, gamma=config_gamma, **options)
    model = METHODS[method].cls.load(d / CHECKPOINT, env=train_env, device=device,
                                     restore_env=False)  # fmt: skip
    train_env.close()
    return model, make(cfg["env"], num_envs=num_envs, seed=seed, gamma=config_gamma, **options)


def _number(d: Path, key: str, value: Any, kind: type) -> Any:
    """A config.json number (an int where ``kind`` is int), else an error naming the field."""
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or (kind is int and (value != int(value) or value < 1)):
        what = "a positive integer" if kind is int else "a finite number"
        raise ValueError(f"{d}/config.json: {key} must be {what}, got {value!r}")
    return kind(value)


def evaluate(
    run_dir: str | os.PathLike[str], episodes: int = 10, seed: int = 12345,
    deterministic: bool = True, max_steps: int = 1_000_000, allow_import: bool = False,
    device: str = "cpu",
) -> dict[str, Any]:  # fmt: skip
    """Play ``episodes`` episodes (one per env copy, from seeded resets); original returns.
    ``seed`` seeds the envs and, for a stochastic policy, its action noise."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    model, env = load_run_model(run_dir, episodes, seed, allow_import, device)
    model.predict_rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    returns = np.full(episodes, np.nan)
    lengths = np.zeros(episodes, dtype=np.int64)
    for _ in range(max_steps):
        obs, _, _, _, info = env.step(model.act(obs, deterministic=deterministic))
        if "episode" in info:
            for i in np.flatnonzero(info["_episode"] & np.isnan(returns)):
                returns[i] = info["episode"]["r"][i]
                lengths[i] = info["episode"]["l"][i]
        if not np.isnan(returns).any():
            break
    env.close()
    ended = ~np.isnan(returns)
    if not ended.any():
        raise ValueError(f"{run_dir}: no episode ended within {max_steps} steps")
    done = returns[ended]
    return {"episodes": int(done.size), "mean": float(done.mean()), "std": float(done.std()),
            "min": float(done.min()), "max": float(done.max()), "returns": done.tolist(),
            "lengths": lengths[ended].tolist()}  # fmt: skip


def check_gif_path(path: str | os.PathLike[str]) -> Path:
    """A path ending in ``.gif`` that is not a folder."""
    p = Path(path)
    if str(path).endswith(("/", os.sep)) or p.is_dir():
        raise ValueError(f"--gif {path}: a folder; give a file name ending in .gif")
    if p.suffix.lower() != ".gif":
        raise ValueError(f"--gif {path}: the file name must end in .gif")
    return p


def record_gif(
    run_dir: str | os.PathLike[str], path: str | os.PathLike[str], seed: int = 12345,
    deterministic: bool = True, fps: int = 30, max_frames: int = 2000,
    allow_import: bool = False, device: str = "cpu",
) -> int:  # fmt: skip
    """Record one episode as an animated GIF; returns the number of frames.

    Each frame shows the state the policy acts on; the episode's last (terminal) state is not
    drawn, since the vector env resets in the same step.
    """
    from PIL import Image

    check_gif_path(path)
    model, env = load_run_model(run_dir, 1, seed, allow_import, device)
    model.predict_rng = np.random.default_rng(seed)
    render = _renderer(env)
    obs, _ = env.reset(seed=seed)
    frames = []
    for _ in range(max_frames):
        frames.append(render())
        obs, _, term, trunc, _ = env.step(model.act(obs, deterministic=deterministic))
        if term[0] or trunc[0]:
            break
    env.close()
    images = [Image.fromarray(f) for f in frames]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps),
                   loop=0)  # fmt: skip
    return len(images)


def _renderer(env: Any) -> Callable[[], np.ndarray]:
    """A function () -> RGB frame of env copy 0."""
    frame_fn = getattr(env, "render_frame", None)
    if frame_fn is not None:  # envs that draw their own frames (the video games)
        return lambda: np.asarray(frame_fn(0))
    spec = getattr(env, "spec", None)
    if spec is None or not hasattr(env, "state") or not hasattr(spec, "gym_id"):
        raise ValueError(f"{env.name}: no GIF renderer for this env (GIFs are drawn for the "
                         "classic-control envs, Catcher and Freeway)")  # fmt: skip
    import gymnasium as gym

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # pygame draws off-screen, no display
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    g = gym.make(spec.gym_id, render_mode="rgb_array")
    g.reset(seed=0)

    def render() -> np.ndarray:
        # our state, their drawing
        g.unwrapped.state = np.array(env.state[0], dtype=np.float64)  # type: ignore[attr-defined]
        return np.asarray(g.render())

    return render
